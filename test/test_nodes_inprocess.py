"""The four nodes in one process, over real DDS, in a MultiThreadedExecutor of their own."""
import os
import threading
import time

from geometry_msgs.msg import Pose, PoseArray, PoseStamped, TwistStamped
import numpy as np
import pytest
import rclpy

from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions

from sclerp_mpc_ros.core import dual_quaternion as dq
from sclerp_mpc_ros.core import params
from sclerp_mpc_ros.nodes import topics
from sclerp_mpc_ros.nodes.conversions import fill_pose, pose_to_dq, twist_to_array
from sclerp_mpc_ros.nodes.executors import MultiThreadedExecutor
from sclerp_mpc_ros.nodes.fake_panda import FakePandaNode
from sclerp_mpc_ros.nodes.keypoint_planner import KeypointPlannerNode
from sclerp_mpc_ros.nodes.kinematic_controller import KinematicControllerNode
from sclerp_mpc_ros.nodes.mpc import MpcNode

LIMITS = params.load_parameters()['mpc']


class Cascade:
    """The four nodes and a probe node spinning in a daemon thread of their own context."""

    def __init__(self, overrides=None):
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=int(os.environ['ROS_DOMAIN_ID']),
                   signal_handler_options=SignalHandlerOptions.NO)
        overrides = overrides or {}
        self.nodes = [cls(context=self.context,
                          parameter_overrides=overrides.get(cls, []))
                      for cls in (FakePandaNode, KinematicControllerNode, MpcNode,
                                  KeypointPlannerNode)]
        self.probe = rclpy.create_node('probe', context=self.context)
        self.twists, self.ee = [], []
        self.lock = threading.Lock()
        self.probe.create_subscription(TwistStamped, topics.TWIST, self._on_twist,
                                       topics.CONTROL_QOS)
        self.probe.create_subscription(PoseStamped, topics.EE_POSE, self._on_ee,
                                       topics.CONTROL_QOS)
        self.keypoints = self.probe.create_publisher(PoseArray, topics.KEYPOINTS,
                                                     topics.EVENT_QOS)
        self.executor = MultiThreadedExecutor(num_threads=4, context=self.context)
        for node in self.nodes + [self.probe]:
            self.executor.add_node(node)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    def _on_twist(self, message):
        with self.lock:
            self.twists.append(twist_to_array(message.twist))

    def _on_ee(self, message):
        with self.lock:
            self.ee.append(pose_to_dq(message.pose))

    def wait_for(self, predicate, timeout):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return True
            time.sleep(0.01)
        return False

    def send(self, poses, frame='panda_link0'):
        planner = self.nodes[3]
        assert self.wait_for(lambda: self.keypoints.get_subscription_count() > 0
                             and planner._desired_pose is not None, 10.0), 'cascade not up'
        message = PoseArray()
        message.header.frame_id = frame
        message.poses = [fill_pose(Pose(), x) for x in poses]
        self.keypoints.publish(message)

    def on_goal(self, goal, tol_p=1e-3, tol_r=5e-3):
        with self.lock:
            if not self.ee:
                return False
            x = self.ee[-1]
        return (np.linalg.norm(dq.translation(x) - dq.translation(goal)) <= tol_p
                and dq.rotation_angle(dq.mul(dq.conj(goal), x)) <= tol_r)

    def close(self):
        self.executor.shutdown(timeout_sec=2.0)
        for node in self.nodes + [self.probe]:
            node.destroy_node()
        rclpy.try_shutdown(context=self.context)


@pytest.fixture
def cascade():
    running = Cascade()
    yield running
    running.close()


def twist_inside_limits(twists):
    limit = np.array(LIMITS['twist_limit'])
    return np.all(np.abs(np.array(twists)) <= limit * (1 + 1e-9))


def test_keypoints_in_arm_on_goal_twists_inside_limits(cascade):
    assert cascade.wait_for(lambda: len(cascade.ee) > 10, 10.0), 'no /sclerp/ee_pose'
    start = cascade.ee[-1]
    turn = np.array([np.cos(0.3), 0.0, 0.0, np.sin(0.3)])   # 0.6 rad about base z
    goal = dq.from_rotation_translation(dq.quat_mul(turn, dq.rotation(start)),
                                        dq.translation(start) + [0.12, -0.1, -0.08])
    cascade.send([goal])
    assert cascade.wait_for(lambda: cascade.on_goal(goal), 20.0), 'arm did not reach the goal'
    assert len(cascade.twists) > 50
    assert twist_inside_limits(cascade.twists)
    fake = cascade.nodes[0]
    assert fake.arm.total_violations == 0, (fake.arm.violations, fake.missed_commands)


def test_bad_keypoints_are_refused_and_change_nothing(cascade):
    assert cascade.wait_for(lambda: len(cascade.ee) > 10, 10.0)
    planner = cascade.nodes[3]
    start = cascade.ee[-1]
    cascade.send([start], frame='world')
    assert cascade.wait_for(lambda: planner.rejections == 1, 5.0)
    time.sleep(0.3)
    assert cascade.on_goal(start, tol_p=1e-6, tol_r=1e-6)


def test_invalid_parameters_are_refused_at_start_and_at_run_time():
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(os.environ['ROS_DOMAIN_ID']),
               signal_handler_options=SignalHandlerOptions.NO)
    try:
        with pytest.raises((params.ParameterError, ValueError)):
            MpcNode(context=context,
                    parameter_overrides=[Parameter('solver', value='quadprog')])
        with pytest.raises((params.ParameterError, ValueError)):
            MpcNode(context=context, parameter_overrides=[
                Parameter('twist_limit', value=[1.0, 1.0, 1.0, 1.0, 1.0, -1.0])])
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
