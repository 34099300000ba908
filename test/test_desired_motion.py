"""The MPC's desired motion: a continuous rotation reference, and the segment's velocity."""
import dataclasses

import numpy as np
import pytest
from sclerp_mpc_ros.core import dual_quaternion as dq
from sclerp_mpc_ros.core import params
from sclerp_mpc_ros.core import screw_maps as sm
from sclerp_mpc_ros.core.desired_motion import displacement_reference, MotionSegment
from sclerp_mpc_ros.core.keypoints import parse_keypoints
from sclerp_mpc_ros.core.mpc import TwistMpc
from sclerp_mpc_ros.core.sclerp import path_from_poses
from sclerp_mpc_ros.core.segment import segment_mean_twist
from sclerp_mpc_ros.core.tracker import MpcTracker

TOOL_DOWN = dq.from_position_quaternion_xyzw([0.4, 0.0, 0.4], [1.0, 0.0, 0.0, 0.0])


def turned(angle):
    """Return the tool-down pose at TOOL_DOWN's point turned by ``angle`` about base z."""
    half = 0.5 * angle
    return dq.from_position_quaternion_xyzw(
        [0.4, 0.0, 0.4], [np.cos(half), np.sin(half), 0.0, 0.0])


def z_angle(pose):
    """Angle about the base z axis of a pose turned from TOOL_DOWN about z (in (-pi, pi])."""
    return sm.displacement(TOOL_DOWN, pose)[..., 5]


def test_displacement_reference_is_continuous_beyond_half_a_turn():
    angles = np.linspace(0.1, 4.5, 50)                 # 258 deg along the window
    poses = np.array([turned(a) for a in angles])
    poses[:, :] = dq.mul(dq.from_position_quaternion_xyzw([0.0, 0.1, 0.0], [0, 0, 0, 1.0]),
                         poses)                        # and a translation
    reference = displacement_reference(TOOL_DOWN, poses)
    np.testing.assert_allclose(reference[:, 5], angles, atol=1e-12)
    np.testing.assert_allclose(reference[:, 3:5], 0.0, atol=1e-12)
    np.testing.assert_allclose(reference[:, :3],
                               dq.translation(poses) - dq.translation(TOOL_DOWN), atol=1e-15)
    # inside half a turn it is the plain displacement
    near = poses[:10]
    np.testing.assert_allclose(displacement_reference(TOOL_DOWN, near)[:, 5],
                               sm.displacement(TOOL_DOWN, near)[:, 5], atol=1e-12)


def test_a_window_over_half_a_turn_turns_the_desired_pose_the_right_way():
    """Keypoints 0 -> 120 -> 240 deg about z, 0.05 s each: the window spans 240 deg."""
    values = params.load_parameters()
    keypoints = parse_keypoints({'frame_id': 'panda_link0', 'keypoints': [
        {'position': [0.4, 0.0, 0.4], 'orientation': [0.5, np.sqrt(0.75), 0.0, 0.0],
         'duration': 0.05},
        {'position': [0.4, 0.0, 0.4], 'orientation': [-0.5, np.sqrt(0.75), 0.0, 0.0],
         'duration': 0.05}]})
    # sampled at the requested durations (ScLERP at a constant rate, no joint timing)
    # the reference is far over the limits (not timed by the planner): the study's twist weight
    config = dataclasses.replace(params.mpc_config(values['mpc']), twist_weight=np.ones(6))
    first, second = (kp.pose for kp in keypoints.keypoints)
    tau = np.arange(1, 7) / 6.0        # ceil(0.05 / 0.009) = 6 steps a segment
    path = path_from_poses(np.concatenate([TOOL_DOWN[None], sm.sclerp(TOOL_DOWN, first, tau),
                                           sm.sclerp(first, second, tau)]), config.period)
    assert z_angle(path.poses[len(path.poses) // 2]) > 0.0     # the path turns +z
    tracker = MpcTracker(TwistMpc(config))
    tracker.seed(TOOL_DOWN)
    tracker.set_path(path)
    turned_by, history = 0.0, []
    for tick in range(int(4.0 / config.period)):
        segment, _ = tracker.step(tick * config.period)
        turned_by += sm.displacement(segment.pose, tracker.pose)[5]
        history.append((turned_by, segment.twist[5]))
    history = np.array(history)
    # +240 deg the whole way (the old reference turned -120 deg at once): never backwards
    # until the settling overshoot on the goal, which stays tiny
    on_the_way = history[:, 0] < 4.0 * np.pi / 3.0 - 1e-3
    assert on_the_way[:100].all() and np.all(history[on_the_way, 1] >= -1e-9)
    assert history[:, 0].max() < 4.0 * np.pi / 3.0 + 1e-2
    assert turned_by == pytest.approx(4.0 * np.pi / 3.0, abs=1e-6)
    assert abs(sm.displacement(path.goal, tracker.pose)[5]) < 1e-6


def random_segment(rng, config):
    limits = (config.twist_limit, config.acceleration_limit, config.jerk_limit)
    twist, acceleration, jerk = (rng.uniform(-1.0, 1.0, 6) * limit for limit in limits)
    pose = dq.from_position_quaternion_xyzw(
        [0.4, -0.2, 0.5], dq.normalize(np.concatenate((rng.normal(size=4), [0, 0, 0, 0])))[
            [1, 2, 3, 0]])
    return MotionSegment(3.0, pose, twist, acceleration, jerk)


@pytest.mark.parametrize('seed', range(5))
def test_the_desired_point_moves_with_the_mpc_twist(seed):
    config = params.mpc_config(params.load_parameters()['mpc'])
    segment = random_segment(np.random.default_rng(seed), config)
    h = 1e-6
    for tau in np.linspace(h, config.period - h, 7):
        _, twist, _ = segment.sample(tau)
        velocity = (dq.translation(segment.pose_at(tau + h))
                    - dq.translation(segment.pose_at(tau - h))) / (2.0 * h)
        np.testing.assert_allclose(velocity, twist[:3], rtol=0.0, atol=1e-7)
        omega = sm.displacement(segment.pose_at(tau - h), segment.pose_at(tau + h))[3:] / (2 * h)
        # the mean angular velocity: exact up to the change of the axis inside the step
        np.testing.assert_allclose(omega, twist[3:], rtol=0.0, atol=2e-3)
    # at the tick the pose is the MPC's model, d = ∫ v exactly
    mean = segment_mean_twist(segment.twist, segment.acceleration, segment.jerk, config.period)
    np.testing.assert_allclose(
        dq.translation(segment.pose_at(config.period)) - dq.translation(segment.pose),
        config.period * mean[:3], rtol=0.0, atol=1e-15)


def test_a_constant_axis_turn_has_the_exact_angular_velocity():
    config = params.mpc_config(params.load_parameters()['mpc'])
    axis = np.array([0.0, 0.6, 0.8])
    segment = MotionSegment(0.0, TOOL_DOWN, np.concatenate(([0.3, 0, 0], 0.5 * axis)),
                            np.concatenate(([2.0, 0, 0], 7.0 * axis)),
                            np.concatenate(([-900.0, 0, 0], -2000.0 * axis)))
    h = 1e-6
    for tau in np.linspace(h, config.period - h, 5):
        omega = sm.displacement(segment.pose_at(tau - h), segment.pose_at(tau + h))[3:] / (2 * h)
        np.testing.assert_allclose(omega, segment.sample(tau)[1][3:], rtol=0.0, atol=1e-7)


def test_the_path_s_turns_give_the_same_reference_as_the_window_s_own():
    """SampledPath.turns (computed once per path) against the increments of the window."""
    rng = np.random.default_rng(4)
    poses = [turned(0.0)]
    for _ in range(160):                       # 3.4 rad about a tilted axis, and a line
        step = sm.exp(dq.pure(0.5 * 0.02 * np.array([0.3, 0.2, 1.0]),
                              0.5 * 0.002 * np.array([1.0, 0.0, 0.3])))
        poses.append(dq.normalize(dq.mul(step, poses[-1])))
    path = path_from_poses(np.array(poses), 0.009)
    assert np.linalg.norm(path.turns[-1]) > np.pi     # beyond half a turn
    for index in (0, 37, 90, 140, 170):               # the last ones past the end
        pose = dq.normalize(path.poses[min(index, 160)] + 1e-3 * rng.normal(size=8))
        expected = rng.normal(size=3)
        window, _ = path.window(index, 50)
        rows = path.window_rows(index, 50)
        np.testing.assert_allclose(
            displacement_reference(pose, window, expected, path.positions[rows],
                                   path.turns[rows]),
            displacement_reference(pose, window, expected), rtol=0, atol=1e-13)
