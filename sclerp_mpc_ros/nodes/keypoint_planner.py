"""
keypoint_planner: keypoints on /sclerp/keypoints -> timed ScLERP path on /sclerp/path.

Requests: a ``geometry_msgs/PoseArray`` on /sclerp/keypoints (no durations: timed by the
nominal speeds), or a timed request, a ``trajectory_msgs/MultiDOFJointTrajectory`` on
/sclerp/timed_keypoints whose points hold one transform each (the keypoint) and their
``time_from_start`` (strictly increasing; the durations between them).

The path starts at the current desired pose of the MPC (/sclerp/desired_pose, 111 Hz), so
that a request during a motion replans from where the reference is; the MPC publishes it from
the moment it has seeded itself on the measured TCP pose. Planning takes time (50 ms to
seconds), during which the arm moves on: after planning the newest desired pose is taken
again, and if it moved farther than ``replan_fraction`` of ``max_start_gap`` from the start
used, the request is planned again, from where the desired pose will be after the re-plan:
as many MPC periods on along the last path published as the last plan took, its end if it
ends before (:func:`~sclerp_mpc_ros.core.splice.predicted_on_path`), or, when the desired pose
is not on that path, the MPC's desired twist now, /sclerp/twist, held for as long
(:func:`~sclerp_mpc_ros.core.splice.predicted_start`), at most ``max_replans`` times, and
not again after a re-plan that did not halve the gap
(:class:`~sclerp_mpc_ros.core.splice.ReplanPolicy`). A start that then moved farther than
``max_start_gap`` is refused (the MPC would refuse the path: the client hears it here, with
the request's stamp); a nearer one is published, and the MPC splices the path onto its
desired pose. The answer says how far the start moved and how many re-plans it took.
Each request is planned for the arm
(:func:`~sclerp_mpc_ros.core.planning.plan_request`): from the measured joint state
(/joint_states; it and the desired pose at most ``INPUT_MAX_AGE`` old) the path is followed
through the arm's kinematics with the controller's redundancy resolution, and timed inside
the joint and Cartesian limits. A request that fails
(values, frame, reach, joint ranges, singularities, refused durations) is refused before any
motion with an ERROR log and an ERROR status on /sclerp/planner_status naming the keypoint and
the joint; the current motion goes on. Warnings (a stretched duration, the long screw taken)
are logged and sent as a WARN status. For RViz, each planned request is also latched as a
``nav_msgs/Path`` (/sclerp/planned_path) and its keypoints as markers
(/sclerp/keypoint_markers).

Status protocol (latched, so a client that starts late reads it): every status carries
``ready`` and, for an answer, ``request`` = the request's header stamp [ns]. The planner
says ``WAITING`` (WARN) until it has a desired pose and a joint state, then ``READY`` (OK);
each request is answered by ``PLANNED`` (OK, or WARN with warnings) or ``REFUSED`` (ERROR).
A request that repeats the stamp of the last one (a client resending because it heard no
answer) is not planned again: the last answer is published again.

The same requests come as goals of the FollowKeypoints action server /sclerp/follow_keypoints
(:mod:`~sclerp_mpc_ros.nodes.follow_keypoints`): planned and answered by the same
:meth:`KeypointPlannerNode.answer`, then watched to their end (feedback, result, cancel).
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Pose, PoseArray, PoseStamped, TwistStamped
from nav_msgs.msg import Path
import numpy as np
import rclpy
from sclerp_mpc_ros.core.controller import KinematicController
from sclerp_mpc_ros.core.keypoints import durations_from_times, Keypoint, KeypointError
from sclerp_mpc_ros.core.keypoints import make_keypoint
from sclerp_mpc_ros.core.params import arm_kinematics, planning_configs, replan_policy
from sclerp_mpc_ros.core.planning import check_keypoint_count, joint_state_at, Plan, plan_request
from sclerp_mpc_ros.core.planning import PlannerStatus
from sclerp_mpc_ros.core.splice import predicted_on_path, predicted_start, start_gap
from sclerp_mpc_ros.core.splice import StartGap, StartGapError
from sclerp_mpc_ros.nodes import topics
from sclerp_mpc_ros.nodes.base import CascadeNode, ignore_message, run
from sclerp_mpc_ros.nodes.conversions import fill_pose, joint_values, pose_arrays, pose_to_dq
from sclerp_mpc_ros.nodes.conversions import stamp_ns, twist_to_array
from sclerp_mpc_ros.nodes.diagnostics import ERROR, OK, status_array, WARN
from sclerp_mpc_ros.nodes.follow_keypoints import FollowKeypointsServer, Planned
from sclerp_mpc_ros.nodes.topics import relative
from sclerp_mpc_ros.nodes.visualization import keypoint_markers, path_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Header
from trajectory_msgs.msg import MultiDOFJointTrajectory
from visualization_msgs.msg import MarkerArray

READINESS_PERIOD = 0.1
"""Period [s] at which the planner looks for its first joint state and desired pose."""
INPUT_MAX_AGE = 0.5
"""Oldest joint state or desired pose [s] a request is planned from."""


@dataclass(frozen=True)
class Planning:
    """How a request was planned: how far the start ``moved``, ``replans``, ``seconds``."""

    moved: StartGap
    """The newest desired pose relative to the path's first pose, after the last plan."""
    replans: int
    seconds: float
    """Wall time from the first plan's start to the last one's end [s]."""


def timed_targets(message: MultiDOFJointTrajectory) -> list[tuple]:
    """
    Return ``(position, quaternion xyzw, duration)`` per point of a timed request.

    Each point holds one transform (the TCP's pose in the base frame) and its
    ``time_from_start``; a keypoint's duration is the time since the one before (the first:
    since the request). Times must increase strictly
    (:func:`~sclerp_mpc_ros.core.keypoints.durations_from_times`).
    """
    if not message.points:
        raise KeypointError('timed request without points')
    for index, point in enumerate(message.points):
        if len(point.transforms) != 1:
            raise KeypointError(f'keypoint {index}: {len(point.transforms)} transforms, '
                                'one (the TCP pose) expected')
    durations = durations_from_times([p.time_from_start.sec + p.time_from_start.nanosec * 1e-9
                                      for p in message.points])
    targets = []
    for point, duration in zip(message.points, durations):
        t, r = point.transforms[0].translation, point.transforms[0].rotation
        targets.append(([t.x, t.y, t.z], [r.x, r.y, r.z, r.w], duration))
    return targets


def request_targets(message: PoseArray | MultiDOFJointTrajectory) -> list[tuple]:
    """Return ``(position, quaternion xyzw, duration or None)`` per keypoint of a request."""
    if isinstance(message, MultiDOFJointTrajectory):
        return timed_targets(message)
    return [(*pose_arrays(pose), None) for pose in message.poses]


class KeypointPlannerNode(CascadeNode):
    """Plans a path for every valid keypoint request."""

    RECEPTION_PRIORITY = 2
    """
    ``SCHED_FIFO`` of its DDS reception threads only (``nodes.base.raise_reception_threads``),
    below the MPC (3): planning stays at the normal priority, and the listeners of its
    shared-memory ports wake in time while it plans or a busy machine starves it.
    """

    def __init__(self, **kwargs) -> None:
        super().__init__('keypoint_planner',
                         dynamic=frozenset({'nominal_linear_speed', 'nominal_angular_speed'}),
                         **kwargs)
        self._config, controller_config, self._mpc_config = planning_configs(self.values)
        self._replan = replan_policy(self.values)
        self._controller = KinematicController(arm_kinematics(self.values, self.get_name()),
                                               controller_config)
        self._desired_pose: PoseStamped | None = None
        self._path_poses: np.ndarray | None = None   # (n, 8) of the last path published
        self._desired_twist: TwistStamped | None = None   # where a re-plan will start
        self._joint_state: JointState | None = None
        self._publisher = self.create_publisher(PoseArray, relative(topics.PATH),
                                                topics.LATCHED_QOS)
        self._path_view = self.create_publisher(Path, relative(topics.PLANNED_PATH),
                                                topics.LATCHED_QOS)
        self._markers = self.create_publisher(MarkerArray, relative(topics.KEYPOINT_MARKERS),
                                              topics.LATCHED_QOS)
        self._status_pub = self.create_publisher(DiagnosticArray, relative(topics.PLANNER_STATUS),
                                                 topics.LATCHED_STATUS_QOS)
        self._last_request_ns: int | None = None
        self._last_answer: DiagnosticArray | None = None
        self.create_subscription(PoseArray, relative(topics.KEYPOINTS), self._on_keypoints,
                                 topics.EVENT_QOS)
        self.create_subscription(MultiDOFJointTrajectory, relative(topics.TIMED_KEYPOINTS),
                                 self._on_keypoints, topics.EVENT_QOS)
        # The 1 kHz joint states and the 111 Hz desired pose are only needed for a request:
        # their subscriptions belong to a node that no executor spins, so that no message
        # wakes this process; the newest sample is taken from DDS when needed.
        self._inputs = rclpy.create_node(f'{self.get_name()}_inputs', context=self.context,
                                         namespace=self.get_namespace(),
                                         start_parameter_services=False)
        self._joint_states = self._inputs.create_subscription(
            JointState, relative(topics.JOINT_STATES), ignore_message, topics.CONTROL_QOS)
        self._desired_poses = self._inputs.create_subscription(
            PoseStamped, relative(topics.DESIRED_POSE), ignore_message, topics.CONTROL_QOS)
        self._desired_twists = self._inputs.create_subscription(
            TwistStamped, relative(topics.TWIST), ignore_message, topics.CONTROL_QOS)
        self._readiness = self.create_timer(READINESS_PERIOD, self._take_inputs)
        self.requests = 0
        self.rejections = 0
        self._follow = FollowKeypointsServer(self, self._inputs, self.answer,
                                             self._mpc_config.period)
        self._publish_status(WARN, PlannerStatus.WAITING, 'no desired pose and joint state yet')

    def on_parameters_changed(self) -> None:
        """Apply new nominal speeds from the next request on."""
        self._config = planning_configs(self.values)[0]

    def destroy_node(self) -> None:
        """Destroy the action server and the input node too."""
        self._follow.destroy()
        self._inputs.destroy_node()
        super().destroy_node()

    @property
    def ready(self) -> bool:
        """Whether a desired pose and a joint state have come (what a request plans from)."""
        return self._desired_pose is not None and self._joint_state is not None

    def _take_inputs(self) -> None:
        """Take the newest joint state, desired pose and twist from DDS, if new ones came."""
        for subscription, name in ((self._joint_states, '_joint_state'),
                                   (self._desired_poses, '_desired_pose'),
                                   (self._desired_twists, '_desired_twist')):
            taken = subscription.handle.take_message(subscription.msg_type, False)
            if taken is not None:
                setattr(self, name, taken[0])
        if self.ready and not self._readiness.is_canceled():
            self._readiness.cancel()
            self._publish_status(OK, PlannerStatus.READY, 'desired pose and joint state received')

    def _newest_inputs(self) -> tuple[np.ndarray, np.ndarray]:
        """
        Take the newest inputs: the joint state ``q0`` (7,) [rad] and the desired pose (8,).

        Raises KeypointError when one is missing, older than ``INPUT_MAX_AGE`` or unusable.
        """
        self._take_inputs()
        for sample, topic, what in ((self._desired_pose, topics.DESIRED_POSE, 'the mpc'),
                                    (self._joint_state, topics.JOINT_STATES, 'the arm')):
            if sample is None:
                raise KeypointError(f'no message on {topic} yet: is {what} running?')
            age = self._age(sample)
            if age > INPUT_MAX_AGE:
                raise KeypointError(f'the last message on {topic} is {age:.3f} s old: is '
                                    f'{what} running?')
        state = self._joint_state
        try:
            q0 = joint_values(state.name, state.position,
                              self._controller.kinematics.joint_names)
        except ValueError as error:
            raise KeypointError(f'joint state unusable: {error}') from None
        return q0, pose_to_dq(self._desired_pose.pose)

    def plan(self, frame_id: str, targets: list[tuple]
             ) -> tuple[Plan, list[Keypoint], Planning]:
        """
        Validate a request and plan it for the arm; the plan, the keypoints, how it went.

        ``targets``: ``(position [m], quaternion xyzw, duration [s] or None)`` per keypoint in
        ``frame_id`` (:func:`request_targets`); no duration: timed by the nominal speeds.
        Planned from the newest desired pose (the joint path from the joint state the arm
        will have there, :func:`~sclerp_mpc_ros.core.planning.joint_state_at`), and again,
        from where it will be after the re-plan, while it moved too far meanwhile
        (:class:`~sclerp_mpc_ros.core.splice.ReplanPolicy`); KeypointError for a refused
        request, a start still too stale included.
        """
        base_frame = self.values['base_frame']
        if frame_id != base_frame:
            raise KeypointError(f'frame_id {frame_id!r} is not the base frame {base_frame!r}')
        q0, start = self._newest_inputs()
        keypoints = []
        for index, (position, quaternion, duration) in enumerate(targets):
            keypoint, warning = make_keypoint(position, quaternion, duration,
                                              name=f'keypoint {index}')
            if warning:
                self.get_logger().warning(warning)
            keypoints.append(keypoint)
        began, replans, before = time.monotonic(), 0, None
        while True:
            planned_at = time.monotonic()
            q_start = joint_state_at(start, q0, self._controller, self._config)
            plan = plan_request(q_start, keypoints, self._config, self._controller,
                                self._mpc_config, start=start)
            self._take_inputs()   # the newest desired pose, however old (a starved process)
            moved = start_gap(pose_to_dq(self._desired_pose.pose), start)
            if not self._replan.replan(moved, replans, before):
                break
            replans += 1
            (q0, newest), before = self._newest_inputs(), moved
            start = self._predicted_start(newest, time.monotonic() - planned_at)
            self.get_logger().info(f'the desired pose moved {moved} while planning: '
                                   f're-plan {replans} from where it will be after it')
        planning = Planning(moved, replans, time.monotonic() - began)
        try:
            self._replan.check(moved, replans, planning.seconds)
        except StartGapError as error:
            raise KeypointError(str(error)) from None
        return plan, keypoints, planning

    def _predicted_start(self, newest: np.ndarray, horizon: float) -> np.ndarray:
        """
        Return where the desired pose ``newest`` will be ``horizon`` [s] on (a re-plan's start).

        Along the last path published if the desired pose is on it (within ``replan_fraction``
        of ``max_start_gap``: the MPC follows it, and stops at its end), else at the MPC's
        desired twist (core.splice).
        """
        policy = self._replan
        if self._path_poses is not None:
            start = predicted_on_path(newest, self._path_poses, horizon, self._mpc_config.period,
                                      (policy.fraction * policy.max_position,
                                       policy.fraction * policy.max_angle))
            if start is not None:
                return start
        return predicted_start(newest, self._twist_now(), horizon)

    def _twist_now(self) -> np.ndarray:
        """Return the MPC's newest desired twist (6,) [m/s, rad/s]; zero if none is fresh."""
        message = self._desired_twist
        if message is None or self._age(message) > INPUT_MAX_AGE:
            return np.zeros(6)
        return twist_to_array(message.twist)

    def _age(self, message) -> float:
        """Return the age [s] of a stamped message on this node's clock."""
        return (self.now_ns() - stamp_ns(message.header.stamp)) * 1e-9

    def _on_keypoints(self, message: PoseArray | MultiDOFJointTrajectory) -> None:
        """Plan a topic request (PoseArray or timed) once per stamp and answer it."""
        request = stamp_ns(message.header.stamp)
        if request != 0 and request == self._last_request_ns:
            if self._last_answer is not None:   # a resent request: answer it again
                self._status_pub.publish(self._last_answer)
            return
        count = len(message.points if isinstance(message, MultiDOFJointTrajectory)
                    else message.poses)
        self.answer(message.header, lambda: request_targets(message), count)

    def answer(self, header: Header, targets: Callable[[], list[tuple]], count: int
               ) -> Planned | None:
        """
        Plan a request of ``count`` keypoints, publish its path and answer it on the status.

        The one path of every request (the topics' and the action's): ``header`` names the
        frame and the request (its stamp), ``targets()`` gives the keypoints
        (:meth:`plan`) or raises KeypointError. A planned request replaces the motion (and
        aborts the action goal that followed it); a refused one changes nothing. Returns
        what was published, or None when refused.
        """
        request = stamp_ns(header.stamp)
        self._last_request_ns = request
        self.requests += 1
        self.get_logger().info(f'request of {count} keypoints received')
        try:
            check_keypoint_count(count, self._config)   # before the poses are converted
            plan, keypoints, planning = self.plan(header.frame_id, targets())
        except KeypointError as error:
            self.rejections += 1
            self.get_logger().error(f'keypoints refused, current motion unchanged: {error}')
            self._last_answer = self._publish_status(ERROR, PlannerStatus.REFUSED, str(error),
                                                     request)
            return None
        for warning in plan.warnings:
            self.get_logger().warning(warning)
        path = plan.path
        now = self.get_clock().now()
        frame = self.values['base_frame']
        out = PoseArray()
        out.header.stamp = now.to_msg()
        out.header.frame_id = frame
        out.poses = [fill_pose(Pose(), x) for x in path.poses]
        self._follow.replace(request)
        self._publisher.publish(out)
        self._path_poses = path.poses   # where a re-plan of the next request predicts along
        self._path_view.publish(path_message(path.poses, path.times, frame, now.nanoseconds))
        self._markers.publish(keypoint_markers([fill_pose(Pose(), k.pose) for k in keypoints],
                                               frame, now.nanoseconds))
        moved = planning.moved
        self.get_logger().info(
            f'path of {count} keypoints: {len(path.times)} samples, {path.duration:.3f} s; '
            f'planned in {planning.seconds:.3f} s with {planning.replans} re-plans, the '
            f'desired pose moved {moved} meanwhile')
        self._last_answer = self._publish_status(
            WARN if plan.warnings else OK, PlannerStatus.PLANNED, '; '.join(plan.warnings),
            request, duration=f'{path.duration:.3f}', replans=planning.replans,
            planning_s=f'{planning.seconds:.3f}', start_moved_m=f'{moved.position:.6f}',
            start_moved_rad=f'{moved.angle:.6f}')
        # the path ends on the last keypoint (an empty request: where the motion is)
        return Planned(path.poses[-1], len(path.times), now.nanoseconds)

    def _publish_status(self, level: bytes, code: PlannerStatus, detail: str,
                        request: int | None = None, **values) -> DiagnosticArray:
        """Publish (latched) and return a status; ``request``: the answered stamp [ns]."""
        values = {'detail': detail, topics.PLANNER_READY: self.ready,
                  'requests': self.requests, 'rejections': self.rejections, **values}
        if request is not None:
            values[topics.PLANNER_REQUEST] = request
        array = status_array('keypoint_planner', level, code.name, values,
                             self.get_clock().now().to_msg())
        self.report_status(self._status_pub, array)
        return array


def main(args: list[str] | None = None) -> int:
    """Entry point of ``ros2 run sclerp_mpc_ros keypoint_planner``."""
    return run(KeypointPlannerNode, args)
