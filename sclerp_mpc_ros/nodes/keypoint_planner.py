"""
keypoint_planner: keypoints on /sclerp/keypoints -> timed ScLERP path on /sclerp/path.

The path starts at the current desired pose of the MPC (/sclerp/desired_pose, 111 Hz), so
that a request during a motion replans from where the reference is; the MPC publishes it from
the moment it has seeded itself on the measured TCP pose. Each request is planned for the arm
(:func:`~sclerp_mpc_ros.core.planning.plan_request`): from the measured joint state
(/joint_states) the path is followed through the arm's kinematics with the controller's
redundancy resolution, and timed inside the joint and Cartesian limits. A request that fails
(values, frame, reach, joint ranges, singularities, refused durations) is refused before any
motion with an ERROR log and an ERROR status on /sclerp/planner_status naming the keypoint and
the joint; the current motion goes on. Warnings (a stretched duration, the long screw taken)
are logged and sent as a WARN status.

Status protocol (latched, so a client that starts late reads it): every status carries
``ready`` and, for an answer, ``request`` = the request's header stamp [ns]. The planner
says ``WAITING`` (WARN) until it has a desired pose and a joint state, then ``READY`` (OK);
each request is answered by ``PLANNED`` (OK, or WARN with warnings) or ``REFUSED`` (ERROR).
A request that repeats the stamp of the last one (a client resending because it heard no
answer) is not planned again: the last answer is published again.
"""
from __future__ import annotations

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Pose, PoseArray, PoseStamped
from rclpy.serialization import deserialize_message
from sclerp_mpc_ros.core.controller import KinematicController
from sclerp_mpc_ros.core.keypoints import KeypointError, make_keypoint
from sclerp_mpc_ros.core.kinematics import PANDA_JOINT_NAMES, PandaKinematics
from sclerp_mpc_ros.core.params import planning_configs
from sclerp_mpc_ros.core.planning import Plan, plan_request
from sclerp_mpc_ros.core.workspace import check_reachable, UnreachableError
from sclerp_mpc_ros.nodes import topics
from sclerp_mpc_ros.nodes.base import CascadeNode, run
from sclerp_mpc_ros.nodes.conversions import fill_pose, joint_values, pose_arrays, pose_to_dq
from sclerp_mpc_ros.nodes.diagnostics import ERROR, OK, stamp_ns, status_array, WARN
from sensor_msgs.msg import JointState


class KeypointPlannerNode(CascadeNode):
    """Plans a path for every valid keypoint request."""

    def __init__(self, **kwargs) -> None:
        super().__init__('keypoint_planner',
                         dynamic=frozenset({'nominal_linear_speed', 'nominal_angular_speed'}),
                         **kwargs)
        self._config, controller_config, self._mpc_config = planning_configs(self.values)
        self._controller = KinematicController(PandaKinematics(self.values['tcp_frame']),
                                               controller_config)
        self._desired_pose: PoseStamped | None = None  # converted when a request comes
        self._joint_state: bytes | None = None   # serialized: decoded only for a request
        self._publisher = self.create_publisher(PoseArray, topics.PATH, topics.LATCHED_QOS)
        self._status_pub = self.create_publisher(DiagnosticArray, topics.PLANNER_STATUS,
                                                 topics.LATCHED_STATUS_QOS)
        self._ready = False
        self._last_request_ns: int | None = None
        self._last_answer: DiagnosticArray | None = None
        # 1 kHz on a machine the 1 kHz loop shares: keep the bytes, decode on a request
        self.create_subscription(JointState, topics.JOINT_STATES, self._on_joint_state,
                                 topics.CONTROL_QOS, raw=True)
        self.create_subscription(PoseArray, topics.KEYPOINTS, self._on_keypoints,
                                 topics.EVENT_QOS)
        self.create_subscription(PoseStamped, topics.DESIRED_POSE, self._on_desired_pose,
                                 topics.CONTROL_QOS)
        self.requests = 0
        self.rejections = 0
        self._publish_status(WARN, 'WAITING', 'no desired pose and joint state yet')

    def on_parameters_changed(self) -> None:
        """Apply new nominal speeds from the next request on."""
        self._config = planning_configs(self.values)[0]

    def _on_desired_pose(self, message: PoseStamped) -> None:
        self._desired_pose = message
        if not self._ready:
            self._announce_ready()

    def _on_joint_state(self, message: bytes) -> None:
        self._joint_state = message
        if not self._ready:
            self._announce_ready()

    def _announce_ready(self) -> None:
        if self._desired_pose is not None and self._joint_state is not None:
            self._ready = True
            self._publish_status(OK, 'READY', 'desired pose and joint state received')

    def plan(self, message: PoseArray) -> Plan:
        """
        Validate a request and plan it for the arm; returns the plan or raises KeypointError.

        Durations cannot travel in a PoseArray: topic requests are timed by the nominal
        speeds.
        """
        base_frame = self.values['base_frame']
        if message.header.frame_id != base_frame:
            raise KeypointError(
                f'frame_id {message.header.frame_id!r} is not the base frame {base_frame!r}')
        if self._desired_pose is None:
            raise KeypointError('no current desired pose yet (/sclerp/desired_pose): '
                                'is the mpc running?')
        if self._joint_state is None:
            raise KeypointError('no joint state yet (/joint_states): is the arm running?')
        state = deserialize_message(self._joint_state, JointState)
        try:
            q0 = joint_values(state.name, state.position, PANDA_JOINT_NAMES)
        except ValueError as error:
            raise KeypointError(f'joint state unusable: {error}') from None
        start = pose_to_dq(self._desired_pose.pose)
        keypoints = []
        for index, pose in enumerate(message.poses):
            position, quaternion = pose_arrays(pose)
            keypoint, warning = make_keypoint(position, quaternion, name=f'keypoint {index}')
            if warning:
                self.get_logger().warning(warning)
            keypoints.append(keypoint)
        plan = plan_request(q0, keypoints, self._config, self._controller, self._mpc_config,
                            start=start)
        try:
            check_reachable(plan.path.poses)
        except UnreachableError as error:
            raise KeypointError(str(error)) from None
        return plan

    def _on_keypoints(self, message: PoseArray) -> None:
        request = stamp_ns(message.header.stamp)
        if request != 0 and request == self._last_request_ns:
            if self._last_answer is not None:   # a resent request: answer it again
                self._status_pub.publish(self._last_answer)
            return
        self._last_request_ns = request
        self.requests += 1
        self.get_logger().info(f'request of {len(message.poses)} keypoints received')
        try:
            plan = self.plan(message)
        except KeypointError as error:
            self.rejections += 1
            self.get_logger().error(f'keypoints refused, current motion unchanged: {error}')
            self._last_answer = self._publish_status(ERROR, 'REFUSED', str(error), request)
            return
        for warning in plan.warnings:
            self.get_logger().warning(warning)
        path = plan.path
        out = PoseArray()
        out.header.stamp = self.get_clock().now().to_msg()
        out.header.frame_id = self.values['base_frame']
        out.poses = [fill_pose(Pose(), x) for x in path.poses]
        self._publisher.publish(out)
        self.get_logger().info(
            f'path of {len(message.poses)} keypoints: {len(path.times)} samples, '
            f'{path.duration:.3f} s')
        self._last_answer = self._publish_status(
            WARN if plan.warnings else OK, 'PLANNED', '; '.join(plan.warnings), request,
            duration=f'{path.duration:.3f}')

    def _publish_status(self, level: bytes, code: str, detail: str,
                        request: int | None = None, **values) -> DiagnosticArray:
        """Publish (latched) and return a status; ``request``: the answered stamp [ns]."""
        values = {'detail': detail, topics.PLANNER_READY: self._ready,
                  'requests': self.requests, 'rejections': self.rejections, **values}
        if request is not None:
            values[topics.PLANNER_REQUEST] = request
        array = status_array('keypoint_planner', level, code, values,
                             self.get_clock().now().to_msg())
        self._status_pub.publish(array)
        return array


def main(args: list[str] | None = None) -> int:
    """Entry point of ``ros2 run sclerp_mpc_ros keypoint_planner``."""
    return run(KeypointPlannerNode, args)
