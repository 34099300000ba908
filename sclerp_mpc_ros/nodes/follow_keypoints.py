"""
The planner's FollowKeypoints action server, /sclerp/follow_keypoints.

A goal is a request like one on the topics: ``keypoints`` (a PoseArray, its frame the base
frame, its stamp naming the request in /sclerp/planner_status) and ``time_from_start``
(empty: the nominal speeds; else one strictly increasing time [s] per keypoint, as a timed
request's). The goal callback hands it to the planner's one request path
(:meth:`~sclerp_mpc_ros.nodes.keypoint_planner.KeypointPlannerNode.answer`): a request the
topics refuse is rejected (nothing moves; the reason is logged and published as REFUSED on
the planner's status), a planned one is published on /sclerp/path and accepted. Then, every
:data:`FEEDBACK_PERIOD`, the MPC statuses and measured TCP poses queued since the last take
are taken (from the planner's unspun input node, like the joint states) and fed to a
:class:`~sclerp_mpc_ros.core.goal_monitor.FollowWatch`; feedback carries the progress, the
newest TCP pose and MOVING / SETTLING. The goal ends SUCCEEDED when the TCP holds the last
keypoint within the tolerances (every pose published over the hold, not one a tick),
ABORTED when the MPC loses the tracking, a newer request (goal or topic) is planned, or the
deadline passes, CANCELED after a cancel: the MPC's /sclerp/stop service brakes the arm to
rest inside the limits.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
import numpy as np
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.action.server import ServerGoalHandle
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.task import Future
from sclerp_mpc_interfaces.action import FollowKeypoints
from sclerp_mpc_ros.core.goal_monitor import Ending, FollowWatch, Outcome
from sclerp_mpc_ros.core.keypoints import durations_from_times, KeypointError
from sclerp_mpc_ros.nodes import topics
from sclerp_mpc_ros.nodes.base import ignore_message, take_queued
from sclerp_mpc_ros.nodes.conversions import pose_arrays
from sclerp_mpc_ros.nodes.diagnostics import first_status
from sclerp_mpc_ros.nodes.topics import relative
from std_srvs.srv import Trigger

FEEDBACK_PERIOD = 0.1
"""Period [s] of the feedback and of the watch of an accepted goal."""
STATUS_QUEUE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                              reliability=ReliabilityPolicy.RELIABLE,
                              durability=DurabilityPolicy.VOLATILE)
"""The MPC statuses (about 111 Hz) kept between two takes, every :data:`FEEDBACK_PERIOD`."""
POSE_QUEUE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=50,
                            reliability=ReliabilityPolicy.BEST_EFFORT,
                            durability=DurabilityPolicy.VOLATILE)
"""The TCP poses (``ee_pose_period``, 100 Hz by default) kept between two takes: the hold of
the goal is tested on each of them, so a TCP passing through the tolerance between two takes
does not count as held (best effort, as the controller publishes them)."""


@dataclass(frozen=True)
class Planned:
    """A planned request: path's last pose (unit dual quaternion), its samples, stamp [ns]."""

    goal: np.ndarray
    samples: int
    path_stamp: int


def goal_targets(goal: FollowKeypoints.Goal) -> list[tuple]:
    """Return ``(position, quaternion xyzw, duration or None)`` per keypoint of a goal."""
    poses, times = goal.keypoints.poses, list(goal.time_from_start)
    if times and len(times) != len(poses):
        raise KeypointError(f'{len(times)} times for {len(poses)} keypoints (one per '
                            'keypoint, or none)')
    durations = durations_from_times(times) if times else [None] * len(poses)
    return [(*pose_arrays(pose), duration) for pose, duration in zip(poses, durations)]


def _take_queued(subscription) -> list:
    """Take every message queued in ``subscription`` (of a node never spun), oldest first."""
    return [message for message, _ in take_queued(subscription)]


@dataclass
class _Goal:
    """An accepted goal: its handle, its watch, the stop call of a cancel, its ending."""

    handle: ServerGoalHandle
    watch: FollowWatch
    stopping: Future | None = None
    ending: Ending | None = None


class FollowKeypointsServer:
    """The action server on ``node``; ``inputs``: the planner's node that is never spun."""

    def __init__(self, node: Node, inputs: Node,
                 answer: Callable[..., Planned | None], period: float) -> None:
        """``answer``: the planner's request path; ``period``: the MPC's and the path's [s]."""
        self._node, self._answer, self._period = node, answer, period
        self._server = ActionServer(node, FollowKeypoints, relative(topics.FOLLOW_KEYPOINTS),
                                    self._execute, goal_callback=self._on_goal,
                                    handle_accepted_callback=self._on_accepted,
                                    cancel_callback=self._on_cancel)
        self._stop = node.create_client(Trigger, relative(topics.STOP))
        self._poses = inputs.create_subscription(PoseStamped, relative(topics.EE_POSE),
                                                 ignore_message, POSE_QUEUE_QOS)
        self._statuses = inputs.create_subscription(
            DiagnosticArray, relative(topics.MPC_STATUS), ignore_message, STATUS_QUEUE_QOS)
        self._timer = node.create_timer(FEEDBACK_PERIOD, self._tick)
        self._timer.cancel()
        self._planned: Planned | None = None
        self._current: _Goal | None = None
        self._ending: dict[bytes, _Goal] = {}   # by goal id: ended, its result not yet set
        self._pose = PoseStamped()

    def destroy(self) -> None:
        """Destroy the action server (its goals end with the node)."""
        self._server.destroy()

    def _now(self) -> float:
        return self._node.get_clock().now().nanoseconds * 1e-9

    # ------------------------------------------------------------------ goal life
    def _on_goal(self, goal: FollowKeypoints.Goal) -> GoalResponse:
        """Plan the goal as a request: accepted if planned (its path is out), else rejected."""
        self._planned = self._answer(goal.keypoints.header, lambda: goal_targets(goal),
                                     len(goal.keypoints.poses))
        return GoalResponse.REJECT if self._planned is None else GoalResponse.ACCEPT

    def _on_accepted(self, handle: ServerGoalHandle) -> None:
        """Watch the goal just planned, from its path's publication on."""
        planned, self._planned = self._planned, None
        _take_queued(self._statuses)   # what is queued so far is the previous motion's
        _take_queued(self._poses)
        watch = FollowWatch(planned.goal, planned.samples, self._period, planned.path_stamp,
                            self._now())
        self._current = _Goal(handle, watch)
        self._timer.reset()

    def replace(self, request: int) -> None:
        """Abort the current goal: a newer request (stamp ``request`` [ns]) was planned."""
        if self._current is not None:
            self._finish(self._current.watch.end(
                Outcome.ABORTED, f'replaced by a newer request (stamp {request} ns)'))

    def _on_cancel(self, handle: ServerGoalHandle) -> CancelResponse:
        """Cancel the current goal: call /sclerp/stop (the MPC brakes inside the limits)."""
        current = self._current
        if current is None or current.handle is not handle:
            return CancelResponse.REJECT
        if not self._stop.service_is_ready():
            self._finish(current.watch.end(
                Outcome.ABORTED, f'cancel requested, but no {topics.STOP} service (the mpc)'))
            return CancelResponse.ACCEPT
        current.stopping = self._stop.call_async(Trigger.Request())
        current.watch.stopping = True
        return CancelResponse.ACCEPT

    def _execute(self, handle: ServerGoalHandle) -> FollowKeypoints.Result:
        """Set the state of an ended goal and return its result."""
        ending = self._ending.pop(bytes(handle.goal_id.uuid)).ending
        if ending.outcome is Outcome.SUCCEEDED:
            handle.succeed()
        elif ending.outcome is Outcome.CANCELED:
            handle.canceled()
        else:
            handle.abort()
        return FollowKeypoints.Result(success=ending.outcome is Outcome.SUCCEEDED,
                                      message=ending.message,
                                      final_position_error=ending.position_error,
                                      final_orientation_error=ending.orientation_error)

    def _finish(self, ending: Ending) -> None:
        """
        End the current goal with ``ending``: execute it now, which sets its result.

        The goal stays ACCEPTED (or CANCELING) while the arm moves and is executed only at
        its end: an execute callback that waited for the end would be a coroutine that
        rclpy 7.1.6's Python executors resume at every turn of their loop (a busy loop).
        """
        current, self._current = self._current, None
        self._timer.cancel()
        if current is not None:
            current.ending = ending
            self._ending[bytes(current.handle.goal_id.uuid)] = current
            current.handle.execute()

    # ------------------------------------------------------------------- the watch
    def _tick(self) -> None:
        """Feed the watch the new MPC statuses and TCP pose; end the goal or send feedback."""
        current = self._current
        if current is None:
            self._timer.cancel()
            return
        watch, now = current.watch, self._now()
        for array in _take_queued(self._statuses):   # the mpc's and the controller's, one each
            name, message, values = first_status(array)
            if name == 'mpc':
                watch.mpc_status(message, values, now)
        poses = _take_queued(self._poses)
        for pose in poses:
            p, q = pose.pose.position, pose.pose.orientation
            watch.tcp_pose((p.x, p.y, p.z), (q.x, q.y, q.z, q.w), now)
        self._pose = poses[-1] if poses else self._pose   # the feedback's: the newest
        if current.stopping is not None and current.stopping.done():
            response = current.stopping.result()
            watch.end(Outcome.CANCELED, f'canceled: {response.message}')
        ending = watch.check(now)
        if ending is not None:
            self._finish(ending)
            return
        current.handle.publish_feedback(FollowKeypoints.Feedback(
            progress=watch.progress, current_pose=self._pose, status=watch.status))
