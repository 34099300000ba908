"""One tracking loop: the MPC node's use of MpcTracker and simulate() give the same motion."""
import numpy as np
import pytest
from sclerp_mpc_ros.core import dual_quaternion as dq
from sclerp_mpc_ros.core import params
from sclerp_mpc_ros.core import screw_maps as sm
from sclerp_mpc_ros.core.keypoints import parse_keypoints
from sclerp_mpc_ros.core.mpc import MpcStatus, TwistMpc
from sclerp_mpc_ros.core.sclerp import path_from_poses
from sclerp_mpc_ros.core.simulation import MPC_COLUMNS, simulate
from sclerp_mpc_ros.core.tracker import Loss, LOST_SAMPLES, MpcTracker, REST_HOLD, REST_SPEED
from sclerp_mpc_ros.core.tracker import WatchConfig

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
    poses = sm.sclerp(start, goal, np.linspace(0.0, 1.0, 30))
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


def moving_tracker(config):
    """Return a tracker seeded at rest at x = 0.3 m on a 0.1 m path along x, 10 steps in."""
    start = dq.from_position_quaternion_xyzw([0.3, 0.0, 0.5], [1.0, 0.0, 0.0, 0.0])
    goal = dq.from_position_quaternion_xyzw([0.4, 0.0, 0.5], [1.0, 0.0, 0.0, 0.0])
    watch = WatchConfig(lag_position=0.005, lag_angle=0.02, timeout=0.1)
    tracker = MpcTracker(TwistMpc(config), watch)
    assert tracker.measure(0.0, start) == Loss.NONE and tracker.active    # the seed
    assert tracker.settling                               # until the arm is seen at rest
    assert tracker.measure(0.01, start) == Loss.NONE and not tracker.settling
    tracker.set_path(path_from_poses(sm.sclerp(start, goal, np.linspace(0.0, 1.0, 30)),
                                     config.period))
    for tick in range(10):
        segment, _ = tracker.step(tick * config.period)
    return tracker, segment


def shifted(pose, dx):
    return dq.from_rotation_translation(dq.rotation(pose), dq.translation(pose) + [dx, 0, 0])


def test_the_tcp_out_of_tolerance_for_three_samples_aborts_and_reseeds_on_it():
    config = params.mpc_config(params.load_parameters()['mpc'])
    tracker, segment = moving_tracker(config)
    t = segment.start_time + 0.004
    desired = segment.pose_at(0.004)
    # inside the tolerance, or out for fewer than LOST_SAMPLES in a row: nothing
    for k, dx in enumerate([0.0049, -0.006, -0.006, 0.0, -0.006, -0.006]):
        assert tracker.measure(t + k * 1e-4, shifted(desired, dx)) == Loss.NONE
    assert tracker.tracking and tracker.losses == 0
    arm = shifted(desired, -0.006)
    assert LOST_SAMPLES == 3
    assert tracker.measure(t + 0.001, arm) == Loss.TRACKING_LOST
    assert not tracker.tracking and tracker.active and tracker.loss == Loss.TRACKING_LOST
    np.testing.assert_allclose(tracker.pose, arm)        # re-seeded at rest on the TCP
    np.testing.assert_allclose(tracker.mpc.state.twist, 0.0)
    segment, _ = tracker.step(t + 0.002)
    np.testing.assert_allclose(segment.pose, arm)
    np.testing.assert_allclose(segment.twist, 0.0)
    # settling: each measured pose re-seeds until two in a row show the arm at rest
    braking = shifted(arm, 0.002)                        # 2 mm in 10 ms: 0.2 m/s
    assert tracker.measure(t + 0.011, braking) == Loss.NONE and tracker.settling
    np.testing.assert_allclose(tracker.pose, braking)
    rested = shifted(braking, REST_SPEED * 0.01 * 0.9)
    assert tracker.measure(t + 0.021, rested) == Loss.NONE and not tracker.settling
    np.testing.assert_allclose(tracker.pose, rested)
    assert tracker.measure(t + 0.031, shifted(rested, 0.004)) == Loss.NONE   # compared now
    np.testing.assert_allclose(tracker.pose, rested)
    tracker.set_path(None)                               # a new request clears the name
    assert tracker.loss == Loss.NONE and tracker.losses == 1


def test_a_silent_arm_stops_the_steps_until_a_measured_pose_reseeds():
    config = params.mpc_config(params.load_parameters()['mpc'])
    tracker, segment = moving_tracker(config)
    assert tracker.measure(segment.start_time, segment.pose) == Loss.NONE
    last = segment.start_time
    assert tracker.check_silence(last + 0.1) == Loss.NONE              # on the timeout
    assert tracker.check_silence(last + 0.1001) == Loss.NONE           # seen once
    assert tracker.check_silence(last + 0.1002) == Loss.ARM_SILENT     # twice in a row
    assert not tracker.active and not tracker.tracking
    assert tracker.check_silence(last + 0.5) == Loss.NONE              # once
    here = shifted(segment.pose, 0.03)                                # the arm moved on
    assert tracker.measure(last + 3.0, here) == Loss.NONE
    assert tracker.active and tracker.settling and tracker.loss == Loss.ARM_SILENT
    np.testing.assert_allclose(tracker.pose, here)
    tracker.measure(last + 3.01, here)
    assert not tracker.settling
    assert tracker.measure(last + 2.9, here) == Loss.STAMP_BACKWARDS  # refused, lost
    assert tracker.settling and tracker.loss == Loss.STAMP_BACKWARDS


def test_a_suspended_tracker_is_not_reseeded_until_resumed():
    config = params.mpc_config(params.load_parameters()['mpc'])
    tracker, segment = moving_tracker(config)
    tracker.suspend(Loss.MULTIPLE_PUBLISHERS)
    tracker.suspend(Loss.CONTROLLER_FAULT)
    assert tracker.losses == 2 and not tracker.active and not tracker.tracking
    assert tracker.measure(1.0, segment.pose) == Loss.NONE and not tracker.active
    tracker.resume(Loss.MULTIPLE_PUBLISHERS)
    assert tracker.measure(1.01, segment.pose) == Loss.NONE and not tracker.active
    tracker.resume(Loss.CONTROLLER_FAULT)
    assert tracker.suspended == frozenset()
    assert tracker.measure(1.02, segment.pose) == Loss.NONE and tracker.active
    with pytest.raises(ValueError):
        WatchConfig(timeout=0.0)


def test_an_arm_at_rest_short_of_a_desired_pose_at_rest_is_lost_and_reseeded():
    config = params.mpc_config(params.load_parameters()['mpc'])
    watch = WatchConfig()                              # lag 0.1 m, rest 0.005 m
    start = dq.from_position_quaternion_xyzw([0.3, 0.0, 0.5], [1.0, 0.0, 0.0, 0.0])
    tracker = MpcTracker(TwistMpc(config), watch)
    tracker.measure(0.0, start)
    tracker.measure(0.01, start)
    assert not tracker.settling
    t = 0.02
    for tick in range(5):                              # the desired pose holds at start
        tracker.step(t + tick * config.period)
    # 4 mm short at rest: inside; 6 mm short but still moving (1 mm per sample): not lost
    short = shifted(start, -0.004)
    for k in range(5):
        assert tracker.measure(t + 0.01 * k, short) == Loss.NONE
    for k in range(5, 10):
        assert tracker.measure(t + 0.01 * k, shifted(start, -0.006 - 0.001 * k)) == Loss.NONE
    # stopped 20 mm short: lost once both have rested for REST_HOLD, re-seeded there
    stopped = shifted(start, -0.02)
    times = t + 0.01 * np.arange(10, 80)
    losses = [tracker.measure(time, stopped) for time in times]
    lost = losses.index(Loss.TRACKING_LOST)
    assert set(losses[:lost]) == {Loss.NONE}
    resting = times[1]                                   # the second sample shows the rest
    assert times[lost] - resting >= REST_HOLD > times[lost - 1] - resting
    np.testing.assert_allclose(tracker.pose, stopped)
    assert watch.rest_position < 0.02 < watch.lag_position
