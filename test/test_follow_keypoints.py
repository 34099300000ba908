"""
The planner's FollowKeypoints action server over DDS: result, feedback, rejection, cancel.

One cascade in one process (test/ros_cascade.py), an rclpy ActionClient on its probe. The
client tool against the nodes as processes: test_send_keypoints_action.py.
"""
import math
import time

from action_msgs.msg import GoalStatus
from geometry_msgs.msg import Pose
import numpy as np
import pytest
from rclpy.action import ActionClient
from rclpy.parameter import Parameter
from ros_cascade import Cascade, commands_legal, offset_goal, PATIENCE
from sclerp_mpc_interfaces.action import FollowKeypoints
from sclerp_mpc_ros.core import dual_quaternion as dq
from sclerp_mpc_ros.core import metrics
from sclerp_mpc_ros.nodes import topics
from sclerp_mpc_ros.nodes.conversions import fill_pose, pose_to_dq, stamp_ns
from sclerp_mpc_ros.nodes.fake_panda import FakePandaNode
from sclerp_mpc_ros.nodes.keypoint_planner import KeypointPlannerNode
from sclerp_mpc_ros.nodes.mpc import MpcNode


@pytest.fixture(scope='module')
def cascade():
    running = Cascade()
    running.client = ActionClient(running.probe, FollowKeypoints, topics.FOLLOW_KEYPOINTS)
    yield running
    running.client.destroy()
    running.close()


def set_speeds(cascade, linear, angular):
    """Set the planner's nominal speeds [m/s, rad/s] (the timing of goals without times)."""
    planner = cascade.nodes[KeypointPlannerNode]
    assert all(result.successful for result in planner.set_parameters(
        [Parameter('nominal_linear_speed', value=linear),
         Parameter('nominal_angular_speed', value=angular)]))


def make_goal(cascade, poses, times=()):
    """Return a goal of unit dual quaternions in the base frame, stamped now."""
    goal = FollowKeypoints.Goal(time_from_start=list(times))
    goal.keypoints.header.frame_id = 'panda_link0'
    goal.keypoints.header.stamp = cascade.probe.get_clock().now().to_msg()
    goal.keypoints.poses = [fill_pose(Pose(), x) for x in poses]
    return goal


def send(cascade, goal, feedback=None):
    """Send ``goal``; return its handle once answered."""
    assert cascade.client.wait_for_server(timeout_sec=10.0)
    future = cascade.client.send_goal_async(
        goal, feedback_callback=None if feedback is None else
        lambda message: feedback.append(message.feedback))
    assert cascade.wait_for(future.done, PATIENCE * 10.0), 'goal not answered'
    return future.result()


def result_of(cascade, handle, timeout):
    """Return the (status, result) of an accepted goal."""
    future = handle.get_result_async()
    assert cascade.wait_for(future.done, timeout), 'no result'
    return future.result().status, future.result().result


def test_an_accepted_goal_succeeds_with_feedback_and_the_final_error_measured(cascade):
    start = cascade.wait_until_up()
    set_speeds(cascade, 0.25, 0.5)
    goal = offset_goal(start, [0.04, -0.05, 0.03], turn=0.3)
    feedback = []
    handle = send(cascade, make_goal(cascade, [goal]), feedback)
    assert handle.accepted
    status, result = result_of(cascade, handle, PATIENCE * 30.0)
    answered = time.monotonic()
    assert status == GoalStatus.STATUS_SUCCEEDED, result.message
    assert result.success and result.message.startswith('reached')
    assert result.final_position_error <= metrics.POSITION_TOLERANCE
    assert result.final_orientation_error <= metrics.ORIENTATION_TOLERANCE
    # the oracle: the probe's own TCP poses. The result's errors are those of the last pose
    # the server took, one the probe received too, within the server's take before the result
    # (a starved one-process cascade can move the arm on after it: so not a pose after it)
    errors = np.array([metrics.pose_errors(x, goal) for x in cascade.ee_since(answered - 1.0)])
    assert errors.size, 'no TCP pose received before the result'
    gaps = np.abs(errors - [result.final_position_error, result.final_orientation_error])
    assert np.min(np.max(gaps / [2e-4, 1e-3], axis=1)) <= 1.0, (gaps, result)
    # and the arm ends on the goal: at rest, by the probe's own pose
    assert cascade.wait_for(cascade.settled, PATIENCE * 10.0), 'not at rest'
    position, angle = metrics.pose_errors(cascade.last_ee(), goal)
    assert position <= metrics.POSITION_TOLERANCE and angle <= metrics.ORIENTATION_TOLERANCE
    progress = [f.progress for f in feedback]
    assert progress and progress == sorted(progress) and 0.0 <= progress[0]
    assert progress[-1] == 1.0 and feedback[-1].status == 'SETTLING'
    assert {f.status for f in feedback} <= {'MOVING', 'SETTLING'}
    last = pose_to_dq(feedback[-1].current_pose.pose)
    assert feedback[-1].current_pose.header.frame_id == 'panda_link0'
    assert metrics.pose_errors(last, goal)[0] < 0.01   # the TCP near the goal at the end


@pytest.mark.parametrize('case', ['times do not increase', 'NaN position', 'one time short'])
def test_a_bad_goal_is_rejected_with_the_reason_and_nothing_moves(cascade, case):
    start = cascade.wait_until_up()
    # at rest for a while: the first test of the module meets the cascade's start, whose
    # last correction (tens of µm/s from the MPC) can pass through rest for an instant
    assert cascade.wait_for(cascade.settled, PATIENCE * 10.0, hold=1.0)
    here = cascade.last_ee()
    first, second = offset_goal(start, [0.03, 0.0, 0.0]), offset_goal(start, [0.03, 0.03, 0.0])
    goal = make_goal(cascade, [first, second], [1.0, 2.0])
    expected = {'times do not increase': 'keypoint 1: time_from_start 1.000000 s does not '
                                         'increase',
                'NaN position': 'keypoint 0 position must be finite',
                'one time short': '1 times for 2 keypoints'}[case]
    if case == 'times do not increase':
        goal.time_from_start = [1.0, 1.0]
    elif case == 'NaN position':
        goal.keypoints.poses[0].position.x = math.nan
    else:
        goal.time_from_start = [1.0]
    planner = cascade.nodes[KeypointPlannerNode]
    rejections = planner.rejections
    twists_before = len(cascade.twist_log()[0])
    assert not send(cascade, goal).accepted
    assert planner.rejections == rejections + 1
    request = str(stamp_ns(goal.keypoints.header.stamp))
    assert cascade.wait_for(lambda: any(
        code == 'REFUSED' and values.get('request') == request
        for code, values in cascade.status_details('keypoint_planner')), PATIENCE * 5.0)
    detail = next(values['detail'] for code, values in cascade.status_details('keypoint_planner')
                  if values.get('request') == request)
    assert expected in detail
    cascade.wait_for(lambda: False, 0.5)
    # the MPC commanded nothing since; the arm is at rest where it was (held at rest for a
    # while: a starved one-process cascade can catch the arm mid-correction at one instant)
    twists = cascade.twist_log()[0][twists_before:]
    assert twists and np.max(np.abs(twists)) < 1e-9
    assert cascade.wait_for(cascade.settled, PATIENCE * 5.0, hold=0.2)
    assert np.linalg.norm(dq.translation(cascade.last_ee()) - dq.translation(here)) < 1e-4


def test_cancel_stops_the_motion_inside_the_limits_and_ends_canceled(cascade):
    start = cascade.wait_until_up()
    set_speeds(cascade, 0.05, 0.1)   # 0.25 m, about 5 s: the cancel lands in the motion
    goal = offset_goal(start, [0.0, 0.2, -0.15])
    fake, mpc = cascade.nodes[FakePandaNode], cascade.nodes[MpcNode]
    stops = mpc.stops
    handle = send(cascade, make_goal(cascade, [goal]))
    assert handle.accepted
    assert cascade.wait_for(lambda: np.max(np.abs(cascade.twists[-1][:3])) > 0.02,
                            PATIENCE * 10.0)
    cancel = handle.cancel_goal_async()
    assert cascade.wait_for(cancel.done, PATIENCE * 5.0)
    assert len(cancel.result().goals_canceling) == 1
    status, result = result_of(cascade, handle, PATIENCE * 10.0)
    assert status == GoalStatus.STATUS_CANCELED and not result.success
    assert 'braking to rest' in result.message
    assert mpc.stops == stops + 1
    assert cascade.wait_for(cascade.settled, PATIENCE * 10.0), 'not at rest'
    held = cascade.last_ee()
    assert np.linalg.norm(dq.translation(held) - dq.translation(goal)) > 0.005   # short of it
    assert commands_legal(fake)


def test_a_newer_goal_aborts_the_older_and_is_followed(cascade):
    start = cascade.wait_until_up()
    set_speeds(cascade, 0.05, 0.1)
    older = send(cascade, make_goal(cascade, [offset_goal(start, [0.2, 0.0, -0.1])]))
    assert older.accepted
    assert cascade.wait_for(lambda: np.max(np.abs(cascade.twists[-1][:3])) > 0.02,
                            PATIENCE * 10.0)
    set_speeds(cascade, 0.25, 0.5)
    goal = offset_goal(start, [0.0, 0.05, 0.0])
    newer = send(cascade, make_goal(cascade, [goal]))
    assert newer.accepted
    status, result = result_of(cascade, older, PATIENCE * 5.0)
    assert status == GoalStatus.STATUS_ABORTED and 'replaced by a newer request' in result.message
    status, result = result_of(cascade, newer, PATIENCE * 30.0)
    assert status == GoalStatus.STATUS_SUCCEEDED, result.message
    assert result.final_position_error <= metrics.POSITION_TOLERANCE
    # the arm ends on the newer goal: at rest, by the probe's own TCP pose (a starved one-process
    # cascade can still swing about it for a moment after the hold: the rest is waited for)
    assert cascade.wait_for(cascade.settled, PATIENCE * 10.0), 'not at rest'
    assert float(metrics.pose_errors(cascade.last_ee(), goal)[0]) <= metrics.POSITION_TOLERANCE


def test_an_empty_goal_succeeds_where_the_arm_is_and_nothing_moves(cascade):
    cascade.wait_until_up()
    assert cascade.wait_for(cascade.settled, PATIENCE * 10.0)
    here = cascade.last_ee()
    handle = send(cascade, make_goal(cascade, []))
    assert handle.accepted      # as on the topic: an empty request holds the pose
    status, result = result_of(cascade, handle, PATIENCE * 10.0)
    assert status == GoalStatus.STATUS_SUCCEEDED, result.message
    assert np.linalg.norm(dq.translation(cascade.last_ee()) - dq.translation(here)) < 1e-4
