"""
kinematic_controller: eq:inner_control_law on every /joint_states sample (1 kHz).

The loop is clocked by the arm, as on the real Panda: each joint state is answered with one
velocity command, stamped with the state's stamp. The desired pose and twist are the MPC's segment
(/sclerp/desired_trajectory) evaluated at the current time. Without a segment, or with one
older than ``TRAJECTORY_TIMEOUT``, the joints are brought to rest by the jerk-limited shaper;
on SIGINT/SIGTERM the node brakes the same way and sends a zero command last.
"""
from __future__ import annotations

from geometry_msgs.msg import PoseStamped
import numpy as np
from sclerp_mpc_ros.core.controller import KinematicController
from sclerp_mpc_ros.core.desired_motion import MotionSegment
from sclerp_mpc_ros.core.kinematics import PANDA_JOINT_NAMES, PandaKinematics
from sclerp_mpc_ros.core.params import controller_config
from sclerp_mpc_ros.nodes import topics
from sclerp_mpc_ros.nodes.base import CascadeNode, run
from sclerp_mpc_ros.nodes.conversions import fill_pose, joint_values, trajectory_to_segment
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import MultiDOFJointTrajectory

TRAJECTORY_TIMEOUT = 0.03
"""A desired segment older than this [s] (about 3 MPC periods) is stale: brake."""
REST_VELOCITY = 1e-6
"""Joint speed [rad/s] below which a braking stop is complete."""
STOP_DEADLINE = 2.0
"""Longest a stop may wait for joint states to brake with [s]."""


class KinematicControllerNode(CascadeNode):
    """Tracks the MPC's desired pose with the Panda's joints."""

    def __init__(self, **kwargs) -> None:
        super().__init__('kinematic_controller', dynamic=frozenset({'gain', 'feedforward'}),
                         **kwargs)
        self._kinematics = PandaKinematics(self.values['tcp_frame'])
        self._controller = KinematicController(self._kinematics,
                                               controller_config(self.values))
        self._segment: MotionSegment | None = None
        self._seeded = False
        self._stopping = False
        self._stop_started = 0.0
        self._zero = np.zeros(len(PANDA_JOINT_NAMES))
        self._command = JointState()
        self._command.name = list(PANDA_JOINT_NAMES)
        self._pose = PoseStamped()
        self._pose.header.frame_id = self.values['base_frame']
        self._command_pub = self.create_publisher(JointState, topics.JOINT_VELOCITY_COMMAND,
                                                  topics.CONTROL_QOS)
        self._pose_pub = self.create_publisher(PoseStamped, topics.EE_POSE, topics.CONTROL_QOS)
        self.create_subscription(JointState, topics.JOINT_STATES, self._on_joint_state,
                                 topics.CONTROL_QOS)
        self.create_subscription(MultiDOFJointTrajectory, topics.DESIRED_TRAJECTORY,
                                 self._on_trajectory, topics.CONTROL_QOS)
        self.create_timer(0.1, self._check_stop_deadline)

    def on_parameters_changed(self) -> None:
        """Apply a new gain or feed-forward switch: same shaper state, no jump in the command."""
        shaper = self._controller.shaper
        velocity, acceleration = shaper.velocity.copy(), shaper.acceleration.copy()
        self._controller = KinematicController(self._kinematics,
                                               controller_config(self.values))
        self._controller.shaper.reset(velocity=velocity, acceleration=acceleration)

    def _on_trajectory(self, message: MultiDOFJointTrajectory) -> None:
        try:
            self._segment = trajectory_to_segment(message)
        except ValueError as error:
            self.get_logger().error(f'desired trajectory refused: {error}',
                                    throttle_duration_sec=1.0)

    def _on_joint_state(self, message: JointState) -> None:
        try:
            q = joint_values(message.name, message.position, PANDA_JOINT_NAMES)
        except ValueError as error:
            self.get_logger().error(f'joint state refused: {error}', throttle_duration_sec=1.0)
            return
        if not self._seeded:
            self._controller.reset(q)
            self._seeded = True
        now = self.get_clock().now()
        t = now.nanoseconds * 1e-9
        segment = self._segment
        if self._stopping or segment is None or t - segment.start_time > TRAJECTORY_TIMEOUT:
            command = self._controller.shaper.step(self._zero, q)
            pose = self._kinematics.fk(q)
        else:
            pose_d, twist_d, _ = segment.sample(t - segment.start_time)
            output = self._controller.step(q, pose_d, twist_d)
            command, pose = output.velocity_command, output.pose
        stamp = message.header.stamp  # the answer to this state: the arm checks by it
        self._publish(command, stamp)
        self._pose.header.stamp = stamp
        fill_pose(self._pose.pose, pose)
        self._pose_pub.publish(self._pose)
        if self._stopping and np.max(np.abs(command)) < REST_VELOCITY:
            self._publish(self._zero, stamp)
            self.finished = True

    def _publish(self, command: np.ndarray, stamp) -> None:
        self._command.header.stamp = stamp
        self._command.velocity = command.tolist()
        self._command_pub.publish(self._command)

    def request_stop(self) -> None:
        """Brake inside the joint limits, then send zero and finish."""
        self._stopping = True
        self._stop_started = self.get_clock().now().nanoseconds * 1e-9
        if not self._seeded:
            self.finished = True

    def _check_stop_deadline(self) -> None:
        if not self._stopping:
            return
        if self.get_clock().now().nanoseconds * 1e-9 - self._stop_started > STOP_DEADLINE:
            self._publish(self._zero, self.get_clock().now().to_msg())
            self.finished = True


def main(args: list[str] | None = None) -> int:
    """Entry point of ``ros2 run sclerp_mpc_ros kinematic_controller``."""
    return run(KinematicControllerNode, args)
