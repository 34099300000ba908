"""ScLERP planner: screw path, timing, sampling, bi-invariance, keypoints."""
import numpy as np
import pinocchio as pin
import pytest

from sclerp_mpc_ros.core import dual_quaternion as dq
from sclerp_mpc_ros.core.keypoints import Keypoint
from sclerp_mpc_ros.core.sclerp import plan_path, PlannerConfig, segment_duration

CONFIG = PlannerConfig(sample_period=0.009, nominal_linear_speed=0.5, nominal_angular_speed=1.0)


def random_pose(rng):
    return dq.from_se3(pin.SE3.Random() if rng is None else pin.SE3(
        pin.exp3(rng.normal(size=3)), rng.uniform(-0.5, 0.5, size=3)))


def same_pose(a, b, tol=1e-9):
    return np.allclose(a, b, atol=tol) or np.allclose(a, -b, atol=tol)


def test_samples_follow_pinocchio_screw_motion():
    rng = np.random.default_rng(1)
    xa, xb = random_pose(rng), random_pose(rng)
    path = plan_path(xa, [Keypoint(xb, duration=0.45)], CONFIG)
    assert len(path.times) == 51
    ma, mb = dq.to_se3(xa), dq.to_se3(xb)
    nu = pin.log6(ma.inverse() * mb)
    for k in (0, 13, 25, 50):
        expected = ma * pin.exp6(nu * (k / 50))
        got = dq.to_se3(path.poses[k])
        np.testing.assert_allclose(got.homogeneous, expected.homogeneous, atol=1e-9)


def test_reference_twist_is_constant_per_segment_and_reproduces_the_path():
    rng = np.random.default_rng(2)
    x0, k1, k2 = (random_pose(rng) for _ in range(3))
    path = plan_path(x0, [Keypoint(k1, 0.3), Keypoint(k2, 0.2)], CONFIG)
    first, second = path.keypoint_indices
    assert (first, second) == (34, 57)
    np.testing.assert_allclose(path.reference_twists[1:first + 1],
                               np.repeat(path.reference_twists[1:2], first, axis=0), atol=1e-9)
    np.testing.assert_allclose(path.reference_twists[first + 1:],
                               np.repeat(path.reference_twists[-1:], second - first, axis=0),
                               atol=1e-9)
    # exp(dt xi_r / 2) x[i-1] = x[i]   (eq:xi_r inverts eq:error)
    rebuilt = dq.mul(dq.exp(0.5 * CONFIG.sample_period * path.reference_twists[1:]),
                     path.poses[:-1])
    for got, expected in zip(rebuilt, path.poses[1:]):
        assert same_pose(got, expected)
    np.testing.assert_array_equal(path.twists[0], np.zeros(6))


def test_keypoints_are_samples_exactly():
    rng = np.random.default_rng(3)
    x0 = random_pose(rng)
    keypoints = [Keypoint(random_pose(rng)) for _ in range(3)]
    path = plan_path(x0, keypoints, CONFIG)
    for keypoint, index in zip(keypoints, path.keypoint_indices):
        assert same_pose(path.poses[index], keypoint.pose, tol=1e-15)
    assert path.keypoint_indices[-1] == len(path.times) - 1


def test_default_duration_is_max_of_distance_and_angle_and_rounds_up():
    xa = dq.IDENTITY
    xb = dq.from_position_quaternion_xyzw([0.3, 0.0, 0.4], [0.0, 0.0, np.sin(0.1), np.cos(0.1)])
    assert segment_duration(xa, xb, CONFIG) == pytest.approx(max(0.5 / 0.5, 0.2 / 1.0))
    xc = dq.from_position_quaternion_xyzw([0.01, 0, 0], [np.sin(1.0), 0, 0, np.cos(1.0)])
    assert segment_duration(xa, xc, CONFIG) == pytest.approx(2.0)
    path = plan_path(xa, [Keypoint(xb, duration=0.1)], CONFIG)
    assert len(path.times) - 1 == 12  # ceil(0.1 / 0.009)


def test_zero_length_segments_are_dropped_and_empty_list_is_at_rest():
    rng = np.random.default_rng(4)
    x0, k1 = random_pose(rng), random_pose(rng)
    path = plan_path(x0, [Keypoint(x0), Keypoint(k1, 0.09), Keypoint(-k1)], CONFIG)
    assert len(path.times) == 11 and path.keypoint_indices == (10,)
    rest = plan_path(x0, [], CONFIG)
    assert len(rest.times) == 1 and np.all(rest.twists == 0)
    poses, twists = rest.window(0, 5)
    assert poses.shape == (5, 8) and np.all(twists == 0)


def test_antipodal_keypoint_takes_the_short_way():
    rng = np.random.default_rng(5)
    x0, k1 = random_pose(rng), random_pose(rng)
    a = plan_path(x0, [Keypoint(k1, 0.2)], CONFIG)
    b = plan_path(x0, [Keypoint(-k1, 0.2)], CONFIG)
    for pa, pb in zip(a.poses, b.poses):
        assert same_pose(pa, pb)
    angles = dq.rotation_angle(dq.mul(dq.conj(a.poses[:-1]), a.poses[1:]))
    assert np.all(angles <= np.pi / len(angles) + 1e-9)


@pytest.mark.parametrize('seed', range(5))
def test_bi_invariance(seed):
    rng = np.random.default_rng(100 + seed)
    x0 = random_pose(rng)
    keypoints = [Keypoint(random_pose(rng), d) for d in (0.2, None, 0.35)]
    t, s = random_pose(rng), random_pose(rng)
    # fixed durations: the path is bi-invariant
    fixed = [Keypoint(k.pose, 0.27) for k in keypoints]
    base = plan_path(x0, fixed, CONFIG)
    moved = plan_path(dq.mul(dq.mul(t, x0), s),
                      [Keypoint(dq.mul(dq.mul(t, k.pose), s), k.duration) for k in fixed],
                      CONFIG)
    assert len(moved.times) == len(base.times)
    for got, pose in zip(moved.poses, base.poses):
        assert same_pose(got, dq.mul(dq.mul(t, pose), s), tol=1e-8)
    # default durations: invariant under any base change T and a TCP rotation S
    s_rot = dq.from_rotation_translation(dq.rotation(s), np.zeros(3))
    base = plan_path(x0, keypoints, CONFIG)
    moved = plan_path(dq.mul(dq.mul(t, x0), s_rot),
                      [Keypoint(dq.mul(dq.mul(t, k.pose), s_rot), k.duration)
                       for k in keypoints], CONFIG)
    assert len(moved.times) == len(base.times)
    for got, pose in zip(moved.poses, base.poses):
        assert same_pose(got, dq.mul(dq.mul(t, pose), s_rot), tol=1e-8)


def test_window_holds_the_goal_past_the_end():
    rng = np.random.default_rng(6)
    path = plan_path(random_pose(rng), [Keypoint(random_pose(rng), 0.045)], CONFIG)
    poses, twists = path.window(3, 4)
    np.testing.assert_array_equal(poses[-1], path.goal)
    assert len(path.times) == 6
    np.testing.assert_array_equal(twists[:2], path.twists[4:6])
    np.testing.assert_array_equal(twists[2:], np.zeros((2, 6)))


def test_invalid_config_is_refused():
    with pytest.raises(ValueError, match='sample_period'):
        PlannerConfig(sample_period=0.0)
    with pytest.raises(ValueError, match='nominal_linear_speed'):
        PlannerConfig(nominal_linear_speed=float('nan'))
