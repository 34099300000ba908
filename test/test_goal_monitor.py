"""The watch of one FollowKeypoints goal (core/goal_monitor.py), without ROS."""
import pytest
from sclerp_mpc_ros.core import dual_quaternion as dq
from sclerp_mpc_ros.core.goal_monitor import FollowWatch, GoalMonitor, HOLD_S, Outcome
from sclerp_mpc_ros.core.goal_monitor import SETTLE_TIMEOUT
from sclerp_mpc_ros.core.keypoints import durations_from_times, KeypointError

GOAL_POSITION, GOAL_QUATERNION = [0.4, 0.1, 0.3], [1.0, 0.0, 0.0, 0.0]   # x, y, z, w
GOAL = dq.from_position_quaternion_xyzw(GOAL_POSITION, GOAL_QUATERNION)
STAMP = 1_700_000_000_123_456_789
PERIOD = 0.009


def step(tick, path_stamp=STAMP, last_loss='NONE'):
    """Return the values of an MPC step status."""
    return {'path_tick': str(tick), 'path_stamp': str(path_stamp), 'last_loss': last_loss}


def watch(samples=101):
    return FollowWatch(GOAL, samples, PERIOD, STAMP, now=10.0)


def test_progress_follows_the_steps_on_this_path_and_the_hold_decides_success():
    follow = watch()
    follow.mpc_status('SOLVED', step(500, path_stamp=0), 10.0)   # holding, before the path
    assert not follow.engaged and follow.progress == 0.0
    follow.mpc_status('SOLVED', step(50), 10.5)
    assert follow.engaged and follow.progress == pytest.approx(0.5)
    assert follow.status == 'MOVING'
    follow.tcp_pose(GOAL_POSITION, GOAL_QUATERNION, 10.6)   # on the goal early: not counted
    assert follow.ending is None and follow.monitor.samples == 0
    follow.mpc_status('SOLVED', step(100), 11.0)
    assert follow.progress == 1.0 and follow.status == 'SETTLING'
    near = [0.4, 0.1, 0.3 + 0.5e-3]   # 0.5 mm off: inside the 1 mm tolerance
    for t in (11.0, 11.1, 11.25):   # held 0.25 s
        follow.tcp_pose(near, GOAL_QUATERNION, t)
    ending = follow.check(11.3)
    assert ending.outcome is Outcome.SUCCEEDED
    assert ending.position_error == pytest.approx(0.5e-3, abs=1e-9)
    assert ending.orientation_error == pytest.approx(0.0, abs=1e-6)


def test_a_loss_aborts_only_after_this_path_was_taken():
    follow = watch()
    follow.mpc_status('TRACKING_LOST', {'detail': 'the previous motion'}, 10.0)
    follow.mpc_status('SOLVED', step(7, path_stamp=0, last_loss='TRACKING_LOST'), 10.01)
    assert follow.ending is None    # the previous motion's loss, before this path
    follow.mpc_status('SOLVED', step(1), 10.02)
    follow.mpc_status('ARM_SILENT', {'detail': 'no measured TCP pose for 0.1 s'}, 10.1)
    ending = follow.check(10.2)
    assert ending.outcome is Outcome.ABORTED
    assert ending.message == ('the mpc aborted the motion: ARM_SILENT (no measured TCP pose '
                              'for 0.1 s)')


def test_a_loss_seen_only_as_last_loss_aborts_too():
    follow = watch()
    follow.mpc_status('SOLVED', step(3), 10.0)
    follow.mpc_status('SOLVED', step(0, path_stamp=0, last_loss='SINGULARITY_HALT'), 10.1)
    assert follow.ending.outcome is Outcome.ABORTED and 'SINGULARITY_HALT' in follow.ending.message


def test_the_path_dropped_aborts_unless_a_stop_was_asked_for():
    follow = watch()
    follow.mpc_status('SOLVED', step(3), 10.0)
    follow.stopping = True
    follow.mpc_status('SOLVED', step(3, path_stamp=0), 10.1)
    assert follow.ending is None
    follow.end(Outcome.CANCELED, 'canceled')
    follow.mpc_status('TRACKING_LOST', {}, 10.2)   # the first ending stays
    assert follow.ending.outcome is Outcome.CANCELED
    other = watch()
    other.mpc_status('SOLVED', step(3), 10.0)
    other.mpc_status('SOLVED', step(3, path_stamp=0), 10.1)
    assert other.ending.outcome is Outcome.ABORTED and 'dropped the path' in other.ending.message


def test_a_goal_not_reached_is_aborted_after_the_duration_and_the_settle_timeout():
    follow = watch(samples=101)   # 100 periods: 0.9 s
    deadline = 10.0 + 100 * PERIOD + SETTLE_TIMEOUT
    assert follow.check(deadline - 1e-6) is None
    ending = follow.check(deadline + 1e-6)
    assert ending.outcome is Outcome.ABORTED
    assert 'the mpc did not reach the end of the path (last status none)' in ending.message


def test_the_monitor_needs_the_hold_inside_both_tolerances():
    monitor = GoalMonitor(GOAL)
    monitor.active_from = 0.0
    turned = [0.0, 0.0, 0.003, 0.9999955]   # 6 mrad about z: out of the 5 mrad
    assert not any(monitor.update(GOAL_POSITION, turned, t) for t in (0.0, 0.1, 0.3))
    assert not monitor.update(GOAL_POSITION, GOAL_QUATERNION, 0.4)
    assert monitor.update(GOAL_POSITION, GOAL_QUATERNION, 0.4 + HOLD_S)


def test_times_from_start_become_durations_and_must_increase_and_be_finite():
    assert durations_from_times([0.5, 1.75, 3.75]) == pytest.approx([0.5, 1.25, 2.0])
    with pytest.raises(KeypointError, match='keypoint 1: time_from_start 0.500000 s does not'):
        durations_from_times([0.5, 0.5])
    with pytest.raises(KeypointError, match='keypoint 0: time_from_start nan s is not finite'):
        durations_from_times([float('nan')])


def test_the_path_refused_by_the_mpc_aborts_with_its_reason():
    follow = watch()
    refusal = {'detail': 'the path starts 120.0 mm, 0.1000 rad from the desired pose',
               'path_refusals': '1'}
    follow.mpc_status('PATH_REFUSED', {**refusal, 'refused_path_stamp': str(STAMP + 1)}, 10.0)
    assert follow.ending is None                    # another path's refusal
    follow.mpc_status('PATH_REFUSED', {**refusal, 'refused_path_stamp': str(STAMP)}, 10.1)
    assert follow.ending.outcome is Outcome.ABORTED
    assert follow.ending.message == f'the mpc refused the path: {refusal["detail"]}'


def test_a_refusal_whose_own_status_was_lost_is_learnt_from_the_next_step_status():
    follow = watch()
    why = 'the path starts 120.0 mm, 0.1000 rad from the desired pose'
    follow.mpc_status('SOLVED', {'path_stamp': '0', 'path_refusals': '1',
                                 'refused_path_stamp': str(STAMP + 1), 'last_refusal': why},
                      10.0)
    assert follow.ending is None                    # another path's refusal
    follow.mpc_status('SOLVED', {'path_stamp': '0', 'path_refusals': '2',
                                 'refused_path_stamp': str(STAMP), 'last_refusal': why}, 10.1)
    assert follow.ending.outcome is Outcome.ABORTED
    assert follow.ending.message == f'the mpc refused the path: {why}'
