"""
The soak's ROS client: sends the requests, follows the answers, the path and the TCP, counts.

:class:`SoakClient` runs on the soak's own node (``tools.ros_node.tool_node``) and spins it in
a thread with the EventsExecutor. It publishes one-keypoint requests on /sclerp/keypoints
(:meth:`SoakClient.send`), keeps the planner's answer to each (/sclerp/planner_status), the
latest latched /sclerp/path and the last /fake_panda/status, follows the TCP (/sclerp/ee_pose)
to the goal of the watched request with ``core.goal_monitor.GoalMonitor``, counts the
messages of :data:`RATE_TOPICS` in :data:`RATE_WINDOW` windows, and keeps every MPC twist and
TCP position with its receive time and stamp (``twists``, ``tcp``: gaps, steps, motion).
``tools/soak.py`` runs the schedule with it; rclpy and the message types are imported only
when a client is made.
"""
from __future__ import annotations

from collections import Counter
import sys
import threading
import time

import numpy as np
from sclerp_mpc_ros.core import metrics
from sclerp_mpc_ros.core.planning import PlannerStatus
from sclerp_mpc_ros.nodes import topics

RATE_WINDOW = 5.0
"""Length [s] of the windows the topic rates are counted in."""
RATE_TOPICS = (topics.JOINT_STATES, topics.TWIST)
"""Topics whose rates are counted: the arm's joint states and the MPC's twist."""


def answer_name(code: PlannerStatus | None) -> str:
    """Return the planner's answer as reported: its name, or UNANSWERED."""
    return 'UNANSWERED' if code is None else code.name


class SoakClient:
    """The soak's ROS node: requests, answers, path, TCP goal monitor, arm status, counts."""

    def __init__(self, node, base_frame: str, priority: int = 0) -> None:
        """
        Subscribe on ``node`` and spin it in a thread of its own.

        ``priority`` > 0: that thread at ``SCHED_FIFO`` ``priority`` and the DDS reception
        threads at ``record.reception_priority`` of it, as the recorder's: receive times
        that are the wire's, not those of a process the machine's other work starves.
        """
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PoseArray, PoseStamped, TwistStamped
        from rclpy.experimental import EventsExecutor
        from rclpy.qos import HistoryPolicy, QoSProfile
        from sensor_msgs.msg import JointState
        self.node, self.base_frame = node, base_frame
        self.publisher = node.create_publisher(PoseArray, topics.KEYPOINTS, topics.EVENT_QOS)
        self.ready = False
        self.goals: dict[int, np.ndarray] = {}          # request stamp [ns] -> goal
        self.answers: dict[int, tuple[str, float]] = {}  # stamp -> (code, duration [s])
        # (time.monotonic() [s], header stamp [ns], twist (6,) / TCP position (3,)) per message
        self.twists: list[tuple[float, int, np.ndarray]] = []
        self.tcp: list[tuple[float, int, np.ndarray]] = []
        self.path: tuple[int, np.ndarray] | None = None  # stamp [ns], last pose of the path
        self.arm: tuple[str, dict[str, str]] = ('', {})
        self.counts = {name: Counter() for name in RATE_TOPICS}
        self.watched: int | None = None   # the request whose goal the monitor follows
        self.monitor = None
        self._reached_by = None           # the monitor that saw its goal reached
        self._last_stamp = 0
        deep = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                          reliability=topics.STREAM_QOS.reliability)  # like the recorder's
        node.create_subscription(JointState, topics.JOINT_STATES, self._on_joint_state, deep,
                                 raw=True)
        node.create_subscription(TwistStamped, topics.TWIST, self._on_twist, deep)
        node.create_subscription(DiagnosticArray, topics.PLANNER_STATUS, self._on_planner,
                                 topics.LATCHED_STATUS_QOS)
        node.create_subscription(DiagnosticArray, topics.FAKE_PANDA_STATUS, self._on_arm,
                                 topics.EVENT_QOS)
        node.create_subscription(PoseArray, topics.PATH, self._on_path, topics.LATCHED_QOS)
        node.create_subscription(PoseStamped, topics.EE_POSE, self._on_pose, topics.CONTROL_QOS)
        self.executor = EventsExecutor(context=node.context)
        self.executor.add_node(node)
        self._spinning, self._priority = True, priority
        self._thread = threading.Thread(target=self._spin, name='soak-client', daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        if self._priority > 0:
            from sclerp_mpc_ros.scheduling import raise_priority
            from sclerp_mpc_ros.tools import record
            refused = raise_priority(self._priority)   # this thread only
            if refused is None:
                record.raise_reception_threads(self._priority)
            else:
                print(f'soak client: {refused}; at the normal priority', file=sys.stderr)
        while self._spinning:
            self.executor.spin_once(timeout_sec=0.05)

    def close(self) -> None:
        """Stop spinning."""
        self._spinning = False
        self._thread.join(timeout=5.0)
        self.executor.shutdown()

    def _on_joint_state(self, _message: bytes) -> None:
        self.counts[topics.JOINT_STATES][int(time.monotonic() // RATE_WINDOW)] += 1

    def _on_twist(self, message) -> None:
        from sclerp_mpc_ros.nodes.conversions import stamp_ns, twist_to_array
        now = time.monotonic()
        self.counts[topics.TWIST][int(now // RATE_WINDOW)] += 1
        self.twists.append((now, stamp_ns(message.header.stamp), twist_to_array(message.twist)))

    def _on_planner(self, array) -> None:
        from sclerp_mpc_ros.nodes.diagnostics import first_status
        _, name, values = first_status(array)
        code = PlannerStatus.parse(name)
        self.ready = self.ready or values.get(topics.PLANNER_READY) == 'True'
        request = values.get(topics.PLANNER_REQUEST)
        if request is None or int(request) not in self.goals or int(request) in self.answers:
            return
        duration = float(values.get('duration', 'nan'))
        self.answers[int(request)] = (code, duration)
        if int(request) == self.watched and code is PlannerStatus.PLANNED and \
                self.monitor is not None:
            self.monitor.active_from = time.monotonic() + duration

    def _on_arm(self, array) -> None:
        from sclerp_mpc_ros.nodes.diagnostics import first_status
        _, message, values = first_status(array)
        self.arm = (message, values)

    def _on_path(self, message) -> None:
        from sclerp_mpc_ros.nodes.conversions import pose_to_dq, stamp_ns
        if message.poses:
            self.path = (stamp_ns(message.header.stamp), pose_to_dq(message.poses[-1]))

    def _on_pose(self, message) -> None:
        from sclerp_mpc_ros.nodes.conversions import stamp_ns
        monitor = self.monitor
        p, q = message.pose.position, message.pose.orientation
        self.tcp.append((time.monotonic(), stamp_ns(message.header.stamp),
                         np.array([p.x, p.y, p.z])))
        if monitor is not None and monitor.update((p.x, p.y, p.z), (q.x, q.y, q.z, q.w),
                                                  time.monotonic()):
            self._reached_by = monitor

    @property
    def reached(self) -> bool:
        """Whether the TCP has held the watched request's goal (GoalMonitor)."""
        return self.monitor is not None and self._reached_by is self.monitor

    def send(self, goal: np.ndarray, watch: bool) -> int:
        """Publish a one-keypoint request for ``goal``; with ``watch`` follow the TCP to it."""
        from geometry_msgs.msg import Pose, PoseArray

        from sclerp_mpc_ros.nodes.conversions import fill_pose, time_from_ns
        from sclerp_mpc_ros.core.goal_monitor import GoalMonitor
        stamp = max(self.node.get_clock().now().nanoseconds, self._last_stamp + 1)
        self._last_stamp = stamp
        message = PoseArray(poses=[fill_pose(Pose(), goal)])
        message.header.frame_id, message.header.stamp = self.base_frame, time_from_ns(stamp)
        self.goals[stamp] = goal
        if watch:
            self.monitor, self.watched = GoalMonitor(goal), stamp
        self.publisher.publish(message)
        return stamp

    def tally(self, stamps: list[int]) -> dict[str, int]:
        """Count the requests ``stamps`` planned, refused and not answered (yet)."""
        codes = [answer_name(self.answers.get(s, (None,))[0]) for s in stamps]
        return {key.lower(): codes.count(key) for key in ('PLANNED', 'REFUSED', 'UNANSWERED')}

    def path_is(self, stamp: int) -> bool:
        """Whether the latest path was planned after request ``stamp`` and ends on its goal."""
        if self.path is None:
            return False
        position, angle = metrics.pose_errors(self.path[1], self.goals[stamp])
        return bool(self.path[0] > stamp and position < 1e-6 and angle < 1e-6)
