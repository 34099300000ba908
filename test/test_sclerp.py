"""ScLERP path: screw motion, reference twists, bi-invariance, keypoints, sampled windows."""
import numpy as np
import pinocchio as pin
import pytest

from sclerp_mpc_ros.core import dual_quaternion as dq
from sclerp_mpc_ros.core import screw_maps as sm
from sclerp_mpc_ros.core.keypoints import Keypoint
from sclerp_mpc_ros.core.sclerp import path_from_poses, PlannerConfig
from sclerp_mpc_ros.core.screw_path import build_path, nominal_length, PathSettings

STOP = PathSettings(nominal_linear_speed=0.5, nominal_angular_speed=1.0, blend_position=0.0,
                    blend_angle=0.0)
DT = 0.009


def random_pose(rng):
    return dq.from_se3(pin.SE3(pin.exp3(rng.normal(size=3)), rng.uniform(-0.5, 0.5, size=3)))


def same_pose(a, b, tol=1e-9):
    return np.allclose(a, b, atol=tol) or np.allclose(a, -b, atol=tol)


def segment_samples(path, steps):
    """``s`` of ``steps[k] + 1`` evenly spaced samples of each segment k (shared ends once)."""
    s = [np.zeros(1)]
    for segment, count in zip(path.segments, steps):
        s.append(segment.s0 + segment.length * np.arange(1, count + 1) / count)
    return np.concatenate(s)


def test_the_path_is_pinocchios_screw_motion():
    rng = np.random.default_rng(1)
    xa, xb = random_pose(rng), random_pose(rng)
    path = build_path(xa, [Keypoint(xb)], STOP)
    ma, mb = dq.to_se3(xa), dq.to_se3(xb)
    nu = pin.log6(ma.inverse() * mb)
    for fraction in (0.0, 0.26, 0.5, 1.0):
        expected = ma * pin.exp6(nu * fraction)
        got = dq.to_se3(path.pose(fraction * path.length)[0])
        np.testing.assert_allclose(got.homogeneous, expected.homogeneous, atol=1e-9)


def test_reference_twist_is_constant_per_segment_and_reproduces_the_path():
    rng = np.random.default_rng(2)
    x0, k1, k2 = (random_pose(rng) for _ in range(3))
    path = build_path(x0, [Keypoint(k1), Keypoint(k2)], STOP)
    sampled = path_from_poses(path.pose(segment_samples(path, (34, 23))), DT)
    first, second = 34, 57   # the keypoints' samples: 34, then 23 more
    np.testing.assert_allclose(sampled.reference_twists[1:first + 1],
                               np.repeat(sampled.reference_twists[1:2], first, axis=0),
                               atol=1e-9)
    np.testing.assert_allclose(sampled.reference_twists[first + 1:],
                               np.repeat(sampled.reference_twists[-1:], second - first, axis=0),
                               atol=1e-9)
    # exp(dt xi_r / 2) x[i-1] = x[i]   (eq:xi_r inverts eq:error)
    rebuilt = dq.mul(sm.exp(0.5 * DT * sampled.reference_twists[1:]), sampled.poses[:-1])
    for got, expected in zip(rebuilt, sampled.poses[1:]):
        assert same_pose(got, expected)
    np.testing.assert_array_equal(sampled.twists[0], np.zeros(6))


def test_keypoints_are_on_the_path():
    rng = np.random.default_rng(3)
    x0 = random_pose(rng)
    keypoints = [Keypoint(random_pose(rng)) for _ in range(3)]
    path = build_path(x0, keypoints, STOP)
    for index, keypoint in enumerate(keypoints):
        assert same_pose(path.pose(path.keypoint_s[index])[0], keypoint.pose, tol=1e-12)
    assert path.keypoint_s[2] == path.length
    # every keypoint is a stop when the blend tolerance is zero
    assert [s for s, _ in path.stops] == [0.0] + [path.keypoint_s[k] for k in range(3)]


def test_nominal_length_is_the_max_of_distance_and_angle():
    xa = dq.IDENTITY
    xb = dq.from_position_quaternion_xyzw([0.3, 0.0, 0.4], [0.0, 0.0, np.sin(0.1), np.cos(0.1)])
    assert nominal_length(xa, xb, STOP) == pytest.approx(max(0.5 / 0.5, 0.2 / 1.0))
    xc = dq.from_position_quaternion_xyzw([0.01, 0, 0], [np.sin(1.0), 0, 0, np.cos(1.0)])
    assert nominal_length(xa, xc, STOP) == pytest.approx(2.0)
    assert nominal_length(xa, xc, STOP, long_way=True) == pytest.approx(2 * np.pi - 2.0)
    # a duration becomes the ceiling nominal length / duration; none: the nominal speeds
    path = build_path(xa, [Keypoint(xb, duration=0.1), Keypoint(xc)], STOP)
    assert path.ceiling(np.array([0.5]))[0] == pytest.approx(1.0 / 0.1)
    assert path.ceiling(np.array([path.length]))[0] == 1.0


def test_zero_length_segments_are_dropped_and_an_empty_list_is_at_rest():
    rng = np.random.default_rng(4)
    x0, k1 = random_pose(rng), random_pose(rng)
    path = build_path(x0, [Keypoint(x0), Keypoint(k1, 0.09), Keypoint(-k1)], STOP)
    assert len(path.segments) == 1 and list(path.keypoint_s) == [1]
    rest = build_path(x0, [], STOP)
    assert rest.length == 0.0 and same_pose(rest.pose(0.3)[0], x0)
    sampled = path_from_poses(rest.pose(np.zeros(1)), DT)
    poses, twists = sampled.window(0, 5)
    assert poses.shape == (5, 8) and np.all(twists == 0)


def test_antipodal_keypoint_takes_the_short_way():
    rng = np.random.default_rng(5)
    x0, k1 = random_pose(rng), random_pose(rng)
    a = build_path(x0, [Keypoint(k1)], STOP)
    b = build_path(x0, [Keypoint(-k1)], STOP)
    s = np.linspace(0.0, a.length, 23)
    for pa, pb in zip(a.pose(s), b.pose(s)):
        assert same_pose(pa, pb)
    angles = dq.rotation_angle(dq.mul(dq.conj(a.pose(s[:-1])), a.pose(s[1:])))
    assert np.all(angles <= np.pi / len(angles) + 1e-9)


@pytest.mark.parametrize('seed', range(5))
def test_bi_invariance(seed):
    rng = np.random.default_rng(100 + seed)
    x0 = random_pose(rng)
    keypoints = [Keypoint(random_pose(rng), d) for d in (0.2, None, 0.35)]
    t, s = random_pose(rng), random_pose(rng)

    def moved(x, right):
        return dq.mul(dq.mul(t, x), right)

    # at the same fraction of each segment, the path moves with any T and S
    base = build_path(x0, keypoints, STOP)
    other = build_path(moved(x0, s), [Keypoint(moved(k.pose, s), k.duration)
                                      for k in keypoints], STOP)
    steps = (7, 5, 9)
    for got, pose in zip(other.pose(segment_samples(other, steps)),
                         base.pose(segment_samples(base, steps))):
        assert same_pose(got, moved(pose, s), tol=1e-8)
    # the nominal lengths (and so the timing) are invariant under T and a TCP rotation S
    s_rot = dq.from_rotation_translation(dq.rotation(s), np.zeros(3))
    rotated = build_path(moved(x0, s_rot), [Keypoint(moved(k.pose, s_rot), k.duration)
                                            for k in keypoints], STOP)
    assert rotated.length == pytest.approx(base.length, rel=1e-12)
    grid = np.linspace(0.0, base.length, 31)
    for got, pose in zip(rotated.pose(grid), base.pose(grid)):
        assert same_pose(got, moved(pose, s_rot), tol=1e-8)


def test_window_holds_the_goal_past_the_end():
    rng = np.random.default_rng(6)
    geometry = build_path(random_pose(rng), [Keypoint(random_pose(rng))], STOP)
    path = path_from_poses(geometry.pose(segment_samples(geometry, (5,))), DT)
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
    with pytest.raises(ValueError, match='velocity_margin'):
        PlannerConfig(velocity_margin=1.5)
    with pytest.raises(ValueError, match='screw_choice'):
        PlannerConfig(screw_choice='longest')
    with pytest.raises(ValueError, match='blend_position and blend_angle'):
        PathSettings(blend_position=0.0, blend_angle=0.02)
