"""One tracking loop: the MPC node's use of MpcTracker and simulate() give the same motion."""
import numpy as np
import pytest
from sclerp_mpc_ros.core import dual_quaternion as dq
from sclerp_mpc_ros.core import params
from sclerp_mpc_ros.core.keypoints import parse_keypoints
from sclerp_mpc_ros.core.mpc import MpcStatus, TwistMpc
from sclerp_mpc_ros.core.sclerp import path_from_poses
from sclerp_mpc_ros.core.simulation import MPC_COLUMNS, simulate
from sclerp_mpc_ros.core.tracker import MpcTracker

DES = slice(MPC_COLUMNS.index('des_x'), MPC_COLUMNS.index('des_qw') + 1)


def node_loop(path_poses, start, config, ticks):
    """
    Drive a tracker the way nodes/mpc.py does: seed, path message, catch-up on the grid.

    The timer callbacks come late by a varying number of periods (1, 2 or 3 steps each):
    the motion must not depend on how the steps are grouped.
    """
    tracker = MpcTracker(TwistMpc(config))
    tracker.seed(start)                                     # _on_ee_pose
    tracker.set_path(path_from_poses(path_poses, config.period))   # _on_path
    t0, segments, next_poses = 12.5, [], []
    tick = 0
    while tick < ticks:
        for _ in range(min(1 + tick % 3, ticks - tick)):    # one _on_timer callback
            segment, result = tracker.step(t0 + tick * config.period)
            assert result.status == MpcStatus.SOLVED
            segments.append(segment)
            next_poses.append(tracker.pose)
            tick += 1
    return segments, np.array(next_poses)


def test_node_loop_and_simulation_give_the_same_desired_poses():
    values = params.load_parameters()
    keypoints = parse_keypoints({'frame_id': 'panda_link0', 'keypoints': [
        {'position': [0.40, 0.10, 0.40], 'orientation': [1.0, 0.0, 0.0, 0.0]},
        {'position': [0.35, -0.10, 0.45], 'orientation': [0.9238795, -0.3826834, 0.0, 0.0],
         'duration': 0.3}]})
    run = simulate(keypoints, values, 4.0)
    assert run.metrics['reached']
    config = params.mpc_config(values['mpc'])
    start = run.path.poses[0]
    segments, next_poses = node_loop(run.path.poses, start, config, len(run.mpc_rows))
    position, quaternion = dq.to_position_quaternion_xyzw(next_poses)
    np.testing.assert_allclose(np.hstack((position, quaternion)), run.mpc_rows[:, DES],
                               rtol=0.0, atol=1e-9)
    # each segment starts where the last ended, at the MPC's pose of the previous tick
    for before, after in zip(segments[:-1], segments[1:]):
        np.testing.assert_allclose(after.pose, before.pose_at(config.period), atol=1e-12)
        assert after.start_time - before.start_time == pytest.approx(config.period)
    np.testing.assert_allclose(segments[0].pose, start, atol=0.0)


def test_abort_holds_the_pose_and_seed_restarts_the_path():
    config = params.mpc_config(params.load_parameters()['mpc'])
    start = dq.from_position_quaternion_xyzw([0.3, 0.0, 0.5], [1.0, 0.0, 0.0, 0.0])
    goal = dq.from_position_quaternion_xyzw([0.4, 0.0, 0.5], [1.0, 0.0, 0.0, 0.0])
    poses = dq.sclerp(start, goal, np.linspace(0.0, 1.0, 30))
    tracker = MpcTracker(TwistMpc(config))
    with pytest.raises(RuntimeError):
        tracker.step(0.0)
    tracker.seed(start)
    tracker.set_path(path_from_poses(poses, config.period))
    for tick in range(10):
        tracker.step(tick * config.period)
    assert tracker.tracking and tracker.path_index == 10
    tracker.abort()
    assert not tracker.tracking
    for tick in range(10, 200):
        segment, _ = tracker.step(tick * config.period)
    np.testing.assert_allclose(segment.twist, 0.0, atol=1e-9)       # braked to rest, held
    np.testing.assert_allclose(tracker.reference, 0.0)
    here = tracker.pose
    assert 0.0 < dq.translation(here)[0] - 0.3 < 0.1
    tracker.seed(here)
    np.testing.assert_allclose(tracker.mpc.state.twist, 0.0)
    assert tracker.path_index == 0
