"""The yardstick for time: TOPP-RA on a measured path, checked against closed-form profiles."""
import math

import numpy as np
import pytest
from sclerp_mpc_ros.core import dual_quaternion as dq
from sclerp_mpc_ros.core import screw_maps as sm
from sclerp_mpc_ros.core.keypoints import Keypoint
from sclerp_mpc_ros.core.optimality import dwell_time, optimal_time, requested_speed_caps

IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])
V, A = 0.9814, 7.5055
FREE_JOINTS = np.full(7, 1e3)
TWIST = np.array([V, V, V, 1.4433, 1.4433, 1.4433])
ACCELERATION = np.array([A, A, A, 14.4337, 14.4337, 14.4337])


def line(length, samples=3001):
    """TCP poses along x (no rotation) and joint positions that trace a line with them."""
    sigma = np.linspace(0.0, length, samples)
    p = np.column_stack([0.3 + sigma, np.zeros_like(sigma), 0.5 + np.zeros_like(sigma)])
    poses = dq.from_rotation_translation(np.broadcast_to(IDENTITY, (samples, 4)), p)
    q = np.outer(sigma, np.ones(7) / math.sqrt(7.0))
    return q, poses


def bang(v0, v1, a):
    """Time and distance to change the speed from ``v0`` to ``v1`` at acceleration ``a``."""
    return abs(v1 - v0) / a, abs(v1 ** 2 - v0 ** 2) / (2 * a)


def test_a_line_takes_the_trapezoid_of_the_cartesian_limits():
    q, poses = line(0.3)
    t_ramp, d_ramp = bang(0.0, V, A)
    expected = 2 * t_ramp + (0.3 - 2 * d_ramp) / V
    assert optimal_time(q, poses, FREE_JOINTS, FREE_JOINTS, TWIST, ACCELERATION) \
        == pytest.approx(expected, rel=5e-3)


def test_a_speed_cap_on_half_of_the_line_slows_that_half_only():
    q, poses = line(0.3)
    caps = np.full((len(q), 2), np.inf)
    caps[len(q) // 2:, 0] = 0.5
    t_up, d_up = bang(0.0, V, A)
    t_down, d_down = bang(V, 0.5, A)
    t_stop, d_stop = bang(0.5, 0.0, A)
    expected = (t_up + t_down + (0.15 - d_up - d_down) / V     # first half: up, cruise, down
                + (0.15 - d_stop) / 0.5 + t_stop)              # second: cruise at 0.5, stop
    capped = optimal_time(q, poses, FREE_JOINTS, FREE_JOINTS, TWIST, ACCELERATION,
                          speed_caps=caps)
    assert capped == pytest.approx(expected, rel=5e-3)
    # without any cap the result is the one of the limits
    none = np.full((len(q), 2), np.inf)
    assert optimal_time(q, poses, FREE_JOINTS, FREE_JOINTS, TWIST, ACCELERATION,
                        speed_caps=none) == pytest.approx(
        optimal_time(q, poses, FREE_JOINTS, FREE_JOINTS, TWIST, ACCELERATION), rel=1e-3)


def test_the_joint_limits_bind_where_they_are_the_slower():
    q, poses = line(0.3)
    joint_speed = 0.2 / math.sqrt(7.0)        # |dq/ds| = 1 / sqrt(7) per joint: 0.2 m/s
    t_ramp, d_ramp = bang(0.0, 0.2, A)
    expected = 2 * t_ramp + (0.3 - 2 * d_ramp) / 0.2
    assert optimal_time(q, poses, np.full(7, joint_speed), FREE_JOINTS, TWIST, ACCELERATION,
                        held=0.5) == pytest.approx(expected + 0.5, rel=5e-3)


def test_an_untimed_segment_is_capped_at_the_nominal_speed_a_timed_one_is_not():
    q, poses = line(0.3)
    keypoints = (Keypoint(poses[1500], duration=0.4), Keypoint(poses[-1]))
    caps = requested_speed_caps(poses, keypoints, 0.5, 1.0)
    assert np.all(np.isinf(caps[:1500])) and np.all(np.isinf(caps[:, 1]))
    np.testing.assert_allclose(caps[1501:, 0], 0.5, rtol=1e-9)
    assert requested_speed_caps(poses, (Keypoint(poses[-1], duration=1.0),), 0.5, 1.0) is None


def test_a_rotation_dominated_segment_is_capped_on_its_angular_speed():
    angles = np.linspace(0.0, 2.0, 2001)                  # 2 rad about z, TCP fixed
    r = np.column_stack([np.cos(angles / 2), 0 * angles, 0 * angles, np.sin(angles / 2)])
    poses = dq.from_rotation_translation(r, np.broadcast_to([0.3, 0.0, 0.5], (len(r), 3)))
    caps = requested_speed_caps(poses, (Keypoint(poses[-1]),), 0.5, 1.0)
    assert np.all(np.isinf(caps[:, 0]))
    np.testing.assert_allclose(caps[:, 1], 1.0, rtol=1e-6)


def test_on_a_screw_the_tcp_cap_is_the_nominal_progress_along_its_helix():
    # a screw about the z axis through the origin: the TCP at radius 0.4 climbs 0.5 m while
    # turning 0.5 rad, so the translation (chord / 0.5 m/s) dominates the nominal time
    start = dq.from_rotation_translation(IDENTITY, np.array([0.4, 0.0, 0.2]))
    h = 0.5 * dq.twist_to_dq(np.array([0.0, 0.0, 0.5, 0.0, 0.0, 0.5]), np.zeros(3))
    poses = np.array([dq.mul(sm.exp(tau * h), start) for tau in np.linspace(0.0, 1.0, 4001)])
    chord = np.linalg.norm(dq.translation(poses[-1]) - dq.translation(poses[0]))
    helix = math.hypot(0.5, 0.4 * 0.5)
    caps = requested_speed_caps(poses, (Keypoint(poses[-1]),), 0.5, 1.0)
    assert chord / 0.5 > 0.5 / 1.0
    np.testing.assert_allclose(caps[:, 0], 0.5 * helix / chord, rtol=1e-5)


def test_dwells_are_repeated_keypoints_with_a_duration():
    a = dq.from_rotation_translation(IDENTITY, np.array([0.3, 0.0, 0.5]))
    b = dq.from_rotation_translation(IDENTITY, np.array([0.4, 0.0, 0.5]))
    keypoints = (Keypoint(a), Keypoint(a, duration=0.5), Keypoint(b, duration=1.0),
                 Keypoint(b, duration=0.25))
    assert dwell_time(keypoints) == pytest.approx(0.75)
