"""The four nodes in one process, over real DDS, in a MultiThreadedExecutor of their own."""
import math
import os
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Pose, PoseArray
from nav_msgs.msg import Path
import numpy as np
import pytest
import rclpy
from rclpy.parameter import Parameter
from rclpy.qos import ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from ros_cascade import Cascade, commands_legal, offset_goal, PATIENCE
from sclerp_mpc_ros.core import dual_quaternion as dq
from sclerp_mpc_ros.core import params
from sclerp_mpc_ros.core.parameter_schema import ParameterError
from sclerp_mpc_ros.nodes import topics
from sclerp_mpc_ros.nodes.conversions import fill_pose, pose_to_dq
from sclerp_mpc_ros.nodes.executors import MultiThreadedExecutor
from sclerp_mpc_ros.nodes.fake_panda import FakePandaNode
from sclerp_mpc_ros.nodes.keypoint_planner import KeypointPlannerNode
from sclerp_mpc_ros.nodes.kinematic_controller import KinematicControllerNode
from sclerp_mpc_ros.nodes.mpc import last_grid_point, MpcNode
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

LIMITS = params.load_parameters()['mpc']


@pytest.fixture
def cascade():
    running = Cascade()
    yield running
    running.close()


def twist_inside_limits(twists, stamps):
    """Every twist inside the bound, and its finite differences over the 9 ms samples too."""
    twists = np.array(twists)
    assert np.all(np.abs(twists) <= np.array(LIMITS['twist_limit']) * (1 + 1e-9))
    periods = np.diff(stamps)
    regular = np.abs(periods - 0.009) < 1e-6   # consecutive MPC steps, no lost sample
    acceleration = np.diff(twists, axis=0) / 0.009
    assert np.all(np.abs(acceleration[regular]) <=
                  np.array(LIMITS['acceleration_limit']) * (1 + 1e-6))
    return True


def test_the_mpc_steps_on_its_timer_schedule():
    """The grid point is the timer's last nominal call at or before now, whatever the lag."""
    rng = np.random.default_rng(7)
    period = 9_000_000
    for _ in range(2000):
        now = int(rng.integers(10**15, 2 * 10**15))
        next_call = now + int(rng.integers(-5 * period, 2 * period))
        point = last_grid_point(now, next_call, period)
        assert now - period < point <= now
        assert (point - next_call) % period == 0
    # a callback that runs 3 ms after its nominal call steps the tick of that call
    assert last_grid_point(103_000_000, 109_000_000, period) == 100_000_000
    assert last_grid_point(100_000_000, 100_000_000, period) == 100_000_000


def test_keypoints_in_arm_on_goal_twists_inside_limits(cascade):
    start = cascade.wait_until_up()
    goal = offset_goal(start, [0.12, -0.1, -0.08], turn=0.6)
    assert cascade.reach(goal, PATIENCE * 20.0), 'arm did not reach the goal'
    assert len(cascade.twists) > 50
    assert twist_inside_limits(*cascade.twist_log())
    fake = cascade.nodes[FakePandaNode]
    assert commands_legal(fake), (fake.arm.violations, fake.missed_commands)


def test_robot_model_diagnostics_and_the_planned_path_are_on_the_graph(cascade):
    start = cascade.wait_until_up()
    seen = {}
    probe = cascade.probe
    for topic, kind, qos in ((topics.ROBOT_DESCRIPTION, String, topics.LATCHED_QOS),
                             (topics.PLANNED_PATH, Path, topics.LATCHED_QOS),
                             (topics.KEYPOINT_MARKERS, MarkerArray, topics.LATCHED_QOS),
                             (topics.DIAGNOSTICS, DiagnosticArray, 10)):
        probe.create_subscription(kind, topic, lambda m, t=topic: seen.setdefault(t, []).append(m),
                                  qos)
    goal = offset_goal(start, [0.05, 0.05, 0.0])
    cascade.send([goal])
    assert cascade.wait_for(lambda: topics.PLANNED_PATH in seen and len(
        {s.name for m in seen.get(topics.DIAGNOSTICS, []) for s in m.status}) == 4, 10.0), seen
    assert '<robot name="panda"' in seen[topics.ROBOT_DESCRIPTION][0].data
    path = seen[topics.PLANNED_PATH][-1]
    assert path.header.frame_id == 'panda_link0' and len(path.poses) > 10
    assert np.linalg.norm(dq.translation(pose_to_dq(path.poses[-1].pose))
                          - dq.translation(goal)) < 1e-9
    markers = seen[topics.KEYPOINT_MARKERS][-1].markers
    assert markers[0].action == markers[0].DELETEALL and len(markers) == 3
    names = {s.name for m in seen[topics.DIAGNOSTICS] for s in m.status}
    nodes = ('fake_panda', 'kinematic_controller', 'mpc', 'keypoint_planner')
    assert names == {f'sclerp_mpc_ros: {n}' for n in nodes}


def test_the_stop_service_brakes_inside_the_limits_and_holds(cascade):
    start = cascade.wait_until_up()
    goal = offset_goal(start, [0.2, 0.3, -0.1], turn=0.8)
    # 0.37 m at 0.05 m/s, about 8 s: the stop lands in the motion even when this one-process
    # cascade answers the service seconds late (seen on loaded machines: at 0.5 m/s the stop
    # came at the goal, at 0.1 m/s 1.5 mm before it)
    planner = cascade.nodes[KeypointPlannerNode]
    assert all(result.successful for result in planner.set_parameters(
        [Parameter('nominal_linear_speed', value=0.05),
         Parameter('nominal_angular_speed', value=0.1)]))
    client = cascade.probe.create_client(Trigger, topics.STOP)
    assert client.wait_for_service(timeout_sec=5.0)
    cascade.send([goal])
    assert cascade.wait_for(lambda: np.max(np.abs(cascade.twists[-1][:3])) > 0.02, PATIENCE * 10.0)
    assert client.wait_for_service(timeout_sec=5.0)
    future = client.call_async(Trigger.Request())
    assert cascade.wait_for(future.done, PATIENCE * 5.0)
    assert future.result().success and 'braking to rest' in future.result().message
    fake = cascade.nodes[FakePandaNode]
    assert cascade.wait_for(cascade.settled, PATIENCE * 10.0), 'not at rest on the desired pose'
    held = cascade.last_ee()
    cascade.wait_for(lambda: False, 0.5)
    # holds: only the last of the feedback's convergence (< 0.1 mm)
    assert np.linalg.norm(dq.translation(cascade.last_ee()) - dq.translation(held)) < 1e-4
    # stopped short: the request is sent at 0.02 m/s, early in an 8 s motion; 5 mm is five
    # times the on-goal tolerance
    assert np.linalg.norm(dq.translation(held) - dq.translation(goal)) > 0.005
    assert twist_inside_limits(*cascade.twist_log())
    assert commands_legal(fake)
    assert cascade.nodes[MpcNode].stops == 1
    # the next request starts where it stopped
    cascade.send([goal])
    assert cascade.wait_for(lambda: cascade.on_goal(goal), PATIENCE * 60.0), \
        'the next request failed'


FORWARD_CONTROLLER = [Parameter('command_type', value='float64_multi_array'),
                      Parameter('command_topic', value='/forward_velocity_controller/commands')]


def test_the_cascade_drives_a_forward_velocity_controller_interface():
    """Float64MultiArray commands in joint order, as ros2_control's controller takes them."""
    from ros_cascade import SLOW
    running = Cascade(overrides={cls: SLOW[cls] + FORWARD_CONTROLLER
                                 for cls in (FakePandaNode, KinematicControllerNode)})
    try:
        start = running.wait_until_up()
        goal = offset_goal(start, [0.1, -0.05, -0.05], turn=0.4)
        running.send([goal])
        assert running.wait_for(lambda: running.on_goal(goal), PATIENCE * 20.0), 'goal not reached'
        fake = running.nodes[FakePandaNode]
        assert fake.rejected_commands == 0
        (kind,) = {kind for _, kinds in running.probe.get_topic_names_and_types()
                   for kind in kinds if _ == '/forward_velocity_controller/commands'}
        assert kind == 'std_msgs/msg/Float64MultiArray'
        # bad arrays are refused and move nothing
        publisher = running.probe.create_publisher(
            Float64MultiArray, '/forward_velocity_controller/commands', topics.STREAM_QOS)
        running.remove(KinematicControllerNode)
        # at rest for a while: a command still on its way can follow a moment of rest
        assert running.wait_for(lambda: np.max(np.abs(fake.arm.dq)) < 1e-9, PATIENCE * 5.0,
                                hold=0.3)
        q = fake.arm.q.copy()
        assert running.wait_for(lambda: publisher.get_subscription_count() > 0, PATIENCE * 5.0)
        for data in ([0.1] * 6, [0.1, 0.0, math.nan, 0.0, 0.0, 0.0, 0.0]):
            publisher.publish(Float64MultiArray(data=data))
            running.wait_for(lambda: False, 0.05)
        assert running.wait_for(lambda: fake.rejected_commands == 2, PATIENCE * 5.0)
        assert np.max(np.abs(fake.arm.q - q)) < 1e-9
    finally:
        running.close()


def test_a_timed_request_keeps_its_durations_and_bad_times_are_refused(cascade):
    from sclerp_mpc_ros.core.keypoints import Keypoint, KeypointList
    from sclerp_mpc_ros.tools.send_keypoints import timed_message
    from trajectory_msgs.msg import MultiDOFJointTrajectory
    start = cascade.wait_until_up()
    goal = offset_goal(start, [0.04, -0.03, 0.02])
    publisher = cascade.probe.create_publisher(MultiDOFJointTrajectory, topics.TIMED_KEYPOINTS,
                                               topics.EVENT_QOS)
    assert cascade.wait_for(lambda: publisher.get_subscription_count() > 0, PATIENCE * 5.0)
    bad = timed_message(KeypointList('panda_link0', (Keypoint(goal, 1.0), Keypoint(start, 1.0))))
    bad.points[1].time_from_start = bad.points[0].time_from_start
    publisher.publish(bad)
    assert cascade.wait_for(lambda: 'REFUSED' in cascade.status_messages('keypoint_planner'),
                            5.0)
    assert 'does not increase' in cascade.status_details('keypoint_planner')[-1][1]['detail']
    publisher.publish(timed_message(KeypointList('panda_link0', (Keypoint(goal, 1.5),))))
    assert cascade.wait_for(lambda: 'PLANNED' in cascade.status_messages('keypoint_planner'),
                            10.0)
    planned = cascade.status_details('keypoint_planner')[-1][1]
    assert float(planned['duration']) == pytest.approx(1.5, abs=0.02), planned  # 2 samples
    assert cascade.wait_for(lambda: cascade.on_goal(goal), PATIENCE * 10.0)


def test_a_gain_far_too_small_shows_the_tracking_error_status(cascade):
    start = cascade.wait_until_up()
    controller = cascade.nodes[KinematicControllerNode]
    for name, value in (('feedforward', False), ('gain', 1e-6)):
        assert controller.set_parameters([Parameter(name, value=value)])[0].successful
    cascade.send([offset_goal(start, [0.1, 0.05, 0.0])])
    assert cascade.wait_for(lambda: 'TRACKING_ERROR' in cascade.status_messages(
        'kinematic_controller'), 10.0)
    details = [v for code, v in cascade.status_details('kinematic_controller')
               if code == 'TRACKING_ERROR']
    assert details and details[-1]['status'] == 'TRACKING_ERROR'
    assert float(details[-1]['tracking_error_m']) > 0.004      # the error, in the status


def test_replanning_mid_motion_stays_inside_the_limits(cascade):
    start = cascade.wait_until_up()
    first = offset_goal(start, [0.15, 0.15, -0.1], turn=0.8)
    second = offset_goal(start, [0.1, -0.2, 0.05], turn=-0.5)
    cascade.send([first])
    planner = cascade.nodes[KeypointPlannerNode]
    assert cascade.wait_for(lambda: np.max(np.abs(cascade.twists[-1][:3])) > 0.15, PATIENCE * 10.0)
    cascade.send([second])          # while moving fast toward the first goal
    assert cascade.wait_for(lambda: planner.requests == 2, PATIENCE * 5.0)
    assert cascade.wait_for(lambda: cascade.on_goal(second), PATIENCE * 20.0), \
        'did not reach the second'
    assert twist_inside_limits(*cascade.twist_log())
    assert commands_legal(cascade.nodes[FakePandaNode])


def test_bad_keypoints_are_refused_and_change_nothing(cascade):
    start = cascade.wait_until_up()
    planner = cascade.nodes[KeypointPlannerNode]
    cascade.send([start], frame='world')
    assert cascade.wait_for(lambda: planner.rejections == 1, PATIENCE * 5.0)
    cascade.wait_for(lambda: False, 0.3)
    assert cascade.on_goal(start, tol_p=1e-6, tol_r=1e-6)


def test_planner_says_ready_and_answers_a_resent_request_once(cascade):
    start = cascade.wait_until_up()
    planner = cascade.nodes[KeypointPlannerNode]
    assert cascade.wait_for(
        lambda: 'READY' in cascade.status_messages('keypoint_planner'), PATIENCE * 5.0)
    request = PoseArray()
    request.header.frame_id = 'panda_link0'
    request.header.stamp = cascade.probe.get_clock().now().to_msg()
    request.poses = [fill_pose(Pose(), offset_goal(start, [0.05, 0.0, 0.0]))]
    stamp = str(request.header.stamp.sec * 10**9 + request.header.stamp.nanosec)
    cascade.send_raw(request)
    cascade.send_raw(request)           # a client that heard no answer sends it again

    def answers():
        return [(code, values) for code, values in cascade.status_details('keypoint_planner')
                if values.get('request') == stamp]
    assert cascade.wait_for(lambda: len(answers()) == 2, PATIENCE * 10.0), answers()
    assert [code for code, _ in answers()] == ['PLANNED', 'PLANNED']
    assert all(values['ready'] == 'True' for _, values in answers())
    assert planner.requests == 1        # planned once


def test_a_default_qos_subscriber_receives_the_joint_states():
    """Receive the arm's joint states with rclpy's default (reliable) subscription."""
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(os.environ['ROS_DOMAIN_ID']),
               signal_handler_options=SignalHandlerOptions.NO)
    executor = MultiThreadedExecutor(num_threads=2, context=context)
    try:
        arm = FakePandaNode(context=context)
        listener = rclpy.create_node('listener', context=context)
        stamps = []
        listener.create_subscription(JointState, '/joint_states',
                                     lambda m: stamps.append(m.header.stamp.nanosec), 10)
        for node in (arm, listener):
            executor.add_node(node)
        deadline = time.monotonic() + 5.0
        while len(stamps) < 200 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        assert len(stamps) >= 200, 'a reliable subscriber matched nothing'
        qos = listener.get_publishers_info_by_topic('/joint_states')[0].qos_profile
        assert qos.reliability == ReliabilityPolicy.RELIABLE   # (the graph does not tell depth)
    finally:
        executor.shutdown(timeout_sec=2.0)
        rclpy.try_shutdown(context=context)


def test_invalid_parameters_are_refused_at_start_and_at_run_time():
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(os.environ['ROS_DOMAIN_ID']),
               signal_handler_options=SignalHandlerOptions.NO)
    try:
        with pytest.raises((ParameterError, ValueError)):
            MpcNode(context=context,
                    parameter_overrides=[Parameter('solver', value='quadprog')])
        with pytest.raises((ParameterError, ValueError)):
            MpcNode(context=context, parameter_overrides=[
                Parameter('twist_limit', value=[1.0, 1.0, 1.0, 1.0, 1.0, -1.0])])
        with pytest.raises((ParameterError, ValueError)):
            KinematicControllerNode(context=context,
                                    parameter_overrides=[Parameter('gain', value='high')])
        controller = KinematicControllerNode(context=context)
        result = controller.set_parameters([Parameter('gain', value=-3.0)])[0]
        assert not result.successful and 'gain' in result.reason
        assert controller.values['gain'] == 50.0
        assert controller.set_parameters([Parameter('gain', value=20.0)])[0].successful
        assert controller.values['gain'] == 20.0
        result = controller.set_parameters([Parameter('period', value=0.002)])[0]
        assert not result.successful
        controller.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


def test_in_a_namespace_the_whole_cascade_runs_there():
    """Relative names: in /left the cascade moves the arm as at the root, and nothing is at it."""
    cascade = Cascade(namespace='/left')
    try:
        at_root = []
        cascade.probe.create_subscription(JointState, topics.JOINT_STATES, at_root.append,
                                          topics.CONTROL_QOS)
        start = cascade.wait_until_up()
        goal = offset_goal(start, [0.05, 0.05, 0.0])
        assert cascade.reach(goal, PATIENCE * 20.0), 'no motion in /left'
        names = {name for name, _ in cascade.probe.get_topic_names_and_types()}
        assert {'/left/joint_states', '/left/sclerp/path', '/left/joint_velocity_command',
                '/left/sclerp/mpc_status', '/left/robot_description'} <= names, names
        assert topics.DIAGNOSTICS in names   # absolute: the aggregator's topic
        strays = {n for n in names if n.startswith('/sclerp') or n in (
            topics.JOINT_VELOCITY_COMMAND, topics.ROBOT_DESCRIPTION, topics.FAKE_PANDA_STATUS)}
        assert not strays and not at_root, (strays, len(at_root))
        assert cascade.nodes[MpcNode].get_service_names_and_types_by_node(
            'mpc', '/left') and any(name == '/left/sclerp/stop' for name, _ in
                                    cascade.probe.get_service_names_and_types())
    finally:
        cascade.close()
