"""
``sclerp-mpc send-keypoints FILE.yaml``: publish a keypoint file to the running planner.

The file is validated like ``simulate`` does (frame = the planner's ``base_frame``), sent as
one ``geometry_msgs/PoseArray`` on ``/sclerp/keypoints`` (reliable, volatile) once the
planner's subscription is matched and its status (/sclerp/planner_status, latched) says it
is ready. The planner answers the request by its stamp (PLANNED or REFUSED, with the reason);
unanswered, the same request is sent again after 2 s, then after twice the wait before, up
to 16 s (the planner plans a stamp once; a large request takes it seconds to plan).
PoseArray has no durations: the planner times every segment of a topic request with its
nominal speeds, so ``duration`` entries are ignored (with a warning); ``--timed`` sends them
instead, as a ``MultiDOFJointTrajectory`` on /sclerp/timed_keypoints (every keypoint needs
one). ``--wait`` then waits
for the planner's new ``/sclerp/path`` (stamped at or after the request), lets its duration
elapse and follows ``/sclerp/ee_pose`` until the TCP holds within 1 mm / 0.005 rad of the
last keypoint for 0.2 s. ``--action`` sends the keypoints as one goal to the planner's
FollowKeypoints action server instead, with their durations if every keypoint has one, and
follows it to its result (:mod:`~sclerp_mpc_ros.tools.send_action`).

Exit status: 0 planned (with ``--wait``: reached; with ``--action``: succeeded), 1 no ready
planner, no answer or not reached before the deadline (``--action``: aborted or canceled),
2 bad file or parameters, 3 refused by the planner (``--action``: the goal rejected).
"""
from __future__ import annotations

import sys
import time

import numpy as np

from sclerp_mpc_ros.tools.common import add_namespace_argument, EXIT_BAD_INPUT, EXIT_FAILED
from sclerp_mpc_ros.tools.common import EXIT_INTERRUPTED, EXIT_OK, positive_float, tool_main

EXIT_REFUSED = 3
MATCH_SETTLE_S = 0.5
"""Wait after the first matched subscriber, for the others (e.g. a recorder) to match."""
RESEND_S, RESEND_MAX_S = 2.0, 16.0
"""
Unanswered for ``RESEND_S`` [s], the request goes again (same stamp: the planner plans it
once); each wait after that is twice the one before, at most ``RESEND_MAX_S``: the planner
answers nothing while it plans (38-46 s for 10,000 keypoints over DDS on the 2-core machine of
docs/safety.md case 6c), and every copy of a large request is one more for it to read.
"""


def timed_message(keypoints, stamp=None):
    """
    Build the timed request (``MultiDOFJointTrajectory``) of keypoints that all have durations.

    One point per keypoint, its TCP pose as the one transform, ``time_from_start`` the sum of
    the durations so far.
    """
    from geometry_msgs.msg import Transform
    from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

    from sclerp_mpc_ros.nodes.conversions import fill_transform
    message = MultiDOFJointTrajectory()
    message.header.frame_id = keypoints.frame_id
    if stamp is not None:
        message.header.stamp = stamp
    message.joint_names = ['tcp']
    elapsed = 0.0
    for keypoint in keypoints.keypoints:
        elapsed += keypoint.duration
        point = MultiDOFJointTrajectoryPoint()
        point.transforms = [fill_transform(Transform(), keypoint.pose)]
        point.time_from_start.sec, nanosec = divmod(round(elapsed * 1e9), 10**9)
        point.time_from_start.nanosec = nanosec
        message.points.append(point)
    return message


def keypoint_message(keypoints, stamp=None):
    """Build the ``PoseArray`` of a :class:`~sclerp_mpc_ros.core.keypoints.KeypointList`."""
    from geometry_msgs.msg import Pose, PoseArray

    from sclerp_mpc_ros.core import dual_quaternion as dq
    message = PoseArray()
    message.header.frame_id = keypoints.frame_id
    if stamp is not None:
        message.header.stamp = stamp
    poses = np.array([k.pose for k in keypoints.keypoints]).reshape(-1, 8)
    positions, quaternions = dq.to_position_quaternion_xyzw(poses)
    for p, q in zip(np.atleast_2d(positions), np.atleast_2d(quaternions)):
        pose = Pose()
        pose.position.x, pose.position.y, pose.position.z = (float(v) for v in p)
        (pose.orientation.x, pose.orientation.y, pose.orientation.z,
         pose.orientation.w) = (float(v) for v in q)
        message.poses.append(pose)
    return message


def _load(args):
    from sclerp_mpc_ros.core import params
    from sclerp_mpc_ros.core.parameter_schema import ParameterError
    from sclerp_mpc_ros.core.keypoints import KeypointError, load_keypoints
    try:
        values = params.load_parameters(args.params or [])
        keypoints = load_keypoints(args.keypoints, values['keypoint_planner']['base_frame'])
    except (ParameterError, KeypointError, FileNotFoundError) as error:
        raise ValueError(str(error)) from None
    if not keypoints.keypoints:
        raise ValueError(f'{args.keypoints} has no keypoints')
    return keypoints, values


def command_send_keypoints(args) -> int:
    """Validate, publish once matched, optionally wait for the TCP to reach the goal."""
    try:
        keypoints, values = _load(args)
    except ValueError as error:
        print(f'error: {error}', file=sys.stderr)
        return EXIT_BAD_INPUT
    for warning in keypoints.warnings:
        print(f'warning: {warning}', file=sys.stderr)
    timed = [i for i, k in enumerate(keypoints.keypoints) if k.duration is not None]
    untimed = [i for i, k in enumerate(keypoints.keypoints) if k.duration is None]
    if args.timed and untimed:
        print(f'error: --timed needs a duration for every keypoint; keypoints {untimed} have '
              'none', file=sys.stderr)
        return EXIT_BAD_INPUT
    if args.action and timed and untimed:
        print(f'error: --action sends the durations of every keypoint or of none; keypoints '
              f'{untimed} have none', file=sys.stderr)
        return EXIT_BAD_INPUT
    if timed and not (args.timed or args.action):
        print(f'warning: durations of keypoints {timed} are not sent (PoseArray has none; '
              '--timed sends them); the planner times topic requests with its nominal speeds',
              file=sys.stderr)

    from sclerp_mpc_ros.tools.ros_node import tool_node
    try:
        with tool_node('sclerp_send_keypoints', args.namespace) as node:
            if args.action:
                from sclerp_mpc_ros.tools.send_action import ActionRequest, goal_message
                request = ActionRequest(node, time.monotonic() + args.timeout, MATCH_SETTLE_S,
                                        args.namespace)
                return request.run(goal_message(keypoint_message(keypoints),
                                                [k.duration for k in keypoints.keypoints]))
            client = _PlannerClient(node, keypoints.keypoints[-1].pose,
                                    values['keypoint_planner']['sample_period'],
                                    time.monotonic() + args.timeout, args.timed, args.namespace)
            status = client.wait_ready(args.min_subscribers)
            if status == EXIT_OK:
                build = timed_message if args.timed else keypoint_message
                status = client.request(build(keypoints, node.get_clock().now().to_msg()))
            if status == EXIT_OK and args.wait:
                status = client.wait_reached()
            return status
    except KeyboardInterrupt:
        return EXIT_INTERRUPTED


class _PlannerClient:
    """The ROS side of ``send-keypoints``: readiness, request and answer, goal monitor."""

    def __init__(self, node, goal: np.ndarray, sample_period: float, deadline: float,
                 timed: bool = False, namespace: str = '') -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PoseArray, PoseStamped
        from rclpy.executors import SingleThreadedExecutor
        from trajectory_msgs.msg import MultiDOFJointTrajectory

        from sclerp_mpc_ros.core.goal_monitor import GoalMonitor
        from sclerp_mpc_ros.nodes import topics
        self.node, self.topics, self.deadline = node, topics, deadline
        self.sample_period = sample_period
        self.executor = SingleThreadedExecutor(context=node.context)
        self.executor.add_node(node)
        self.name = {name: topics.in_namespace(name, namespace)
                     for name in (topics.KEYPOINTS, topics.TIMED_KEYPOINTS, topics.EE_POSE,
                                  topics.PATH, topics.PLANNER_STATUS)}
        self.topic = self.name[topics.TIMED_KEYPOINTS if timed else topics.KEYPOINTS]
        self.publisher = node.create_publisher(
            MultiDOFJointTrajectory if timed else PoseArray, self.topic, topics.EVENT_QOS)
        self.monitor = GoalMonitor(goal)
        self.reached = False
        self.sent_ns: int | None = None
        self.ready = False
        self.answers: list[tuple[str, dict[str, str]]] = []
        node.create_subscription(PoseStamped, self.name[topics.EE_POSE], self._on_pose,
                                 topics.CONTROL_QOS)
        node.create_subscription(PoseArray, self.name[topics.PATH], self._on_path,
                                 topics.LATCHED_QOS)
        node.create_subscription(DiagnosticArray, self.name[topics.PLANNER_STATUS],
                                 self._on_status, topics.LATCHED_STATUS_QOS)

    def _on_pose(self, message) -> None:
        p, q = message.pose.position, message.pose.orientation
        if self.monitor.update((p.x, p.y, p.z), (q.x, q.y, q.z, q.w), time.monotonic()):
            self.reached = True

    def _on_path(self, message) -> None:
        from sclerp_mpc_ros.nodes.conversions import stamp_ns
        stamp = stamp_ns(message.header.stamp)
        if (self.sent_ns is not None and (stamp >= self.sent_ns or stamp == 0)
                and self.monitor.active_from is None):
            self.monitor.active_from = (time.monotonic() + self.sample_period
                                        * max(0, len(message.poses) - 1))
            print(f'path of {len(message.poses)} samples received', flush=True)

    def _on_status(self, array) -> None:
        from sclerp_mpc_ros.nodes.diagnostics import first_status
        from sclerp_mpc_ros.core.planning import PlannerStatus
        _, name, values = first_status(array)
        self.ready = values.get(self.topics.PLANNER_READY) == 'True'
        if (self.sent_ns is not None
                and values.get(self.topics.PLANNER_REQUEST) == str(self.sent_ns)):
            self.answers.append((PlannerStatus.parse(name), values))

    def _spin_until(self, done, on_deadline, every=None) -> bool:
        """
        Spin until ``done()``, calling ``every()`` each turn.

        At the deadline, print the error ``on_deadline`` (a text, or a function that makes it)
        and return False.
        """
        while not done():
            if time.monotonic() >= self.deadline:
                text = on_deadline() if callable(on_deadline) else on_deadline
                print(f'error: {text}', file=sys.stderr)
                return False
            if every is not None:
                every()
            self.executor.spin_once(timeout_sec=0.05)
        return True

    def wait_ready(self, min_subscribers: int) -> int:
        """Wait for ``min_subscribers`` on the keypoint topic and a ready planner."""
        topic = self.topic
        if not self._spin_until(
                lambda: self.publisher.get_subscription_count() >= min_subscribers,
                f'no subscriber on {topic} (is the keypoint_planner running, same '
                'ROS_DOMAIN_ID?)'):
            return EXIT_FAILED
        if not self._spin_until(lambda: self.ready,
                                'the planner is not ready (no desired pose or joint state: '
                                'are the mpc and the arm running?)'):
            return EXIT_FAILED
        # Other subscribers (a recorder) are discovered at about the same time: give them
        # a moment, so that the request is in the bag too.
        settle = min(time.monotonic() + MATCH_SETTLE_S, self.deadline)
        self._spin_until(lambda: time.monotonic() >= settle, '')
        return EXIT_OK

    def request(self, message) -> int:
        """Send ``message`` until the planner answers it (by its stamp); the exit status."""
        from sclerp_mpc_ros.core.planning import PlannerStatus
        from sclerp_mpc_ros.nodes.conversions import stamp_ns
        self.sent_ns = stamp_ns(message.header.stamp)
        self.publisher.publish(message)
        count = len(getattr(message, 'poses', None) or getattr(message, 'points', None))
        print(f'sent {count} keypoints in {message.header.frame_id} on {self.topic}',
              flush=True)
        wait = [RESEND_S]
        resend_at = [time.monotonic() + RESEND_S]

        def resend():
            if time.monotonic() >= resend_at[0]:
                self.publisher.publish(message)
                wait[0] = min(2.0 * wait[0], RESEND_MAX_S)
                resend_at[0] = time.monotonic() + wait[0]
        if not self._spin_until(lambda: self.answers, 'no answer from the planner',
                                every=resend):
            return EXIT_FAILED
        code, values = self.answers[0]
        detail = values.get('detail')
        if code is not PlannerStatus.PLANNED:
            print(f'error: the planner refused the keypoints: {detail}', file=sys.stderr)
            return EXIT_REFUSED
        print(f'planned: {values.get("duration")} s' + (f' ({detail})' if detail else ''),
              flush=True)
        return EXIT_OK

    def wait_reached(self) -> int:
        """Wait until the TCP holds the goal after the new path's duration."""
        def failure():
            position_error, angle = self.monitor.last_error
            seen = (f'last error {position_error * 1e3:.3f} mm, {angle:.4f} rad'
                    if self.monitor.samples else f'no new {self.name[self.topics.PATH]}'
                    if self.monitor.active_from is None else
                    f'no message on {self.name[self.topics.EE_POSE]}')
            return f'goal not reached in time ({seen})'
        if not self._spin_until(lambda: self.reached, failure):
            return EXIT_FAILED
        position_error, angle = self.monitor.last_error
        print(f'reached: {position_error * 1e3:.3f} mm, {angle:.2e} rad from the last '
              'keypoint', flush=True)
        return EXIT_OK


def register(subparsers) -> None:
    """Add ``send-keypoints`` to the sub-commands of ``sclerp-mpc``."""
    parser = subparsers.add_parser('send-keypoints',
                                   help='send a keypoint file to the running planner',
                                   description=__doc__.split('\n\n')[1])
    parser.add_argument('keypoints', help='keypoint YAML file')
    how = parser.add_mutually_exclusive_group()
    how.add_argument('--timed', action='store_true',
                     help='send the durations: a MultiDOFJointTrajectory on '
                          '/sclerp/timed_keypoints (every keypoint needs a duration)')
    how.add_argument('--action', action='store_true',
                     help='send one goal to the FollowKeypoints action server '
                          '/sclerp/follow_keypoints (with the durations if every keypoint '
                          'has one), print its feedback, wait for its result')
    parser.add_argument('--wait', action='store_true',
                        help='wait until the TCP holds the last keypoint for 0.2 s')
    parser.add_argument('--min-subscribers', type=int, default=1, metavar='N',
                        help='wait for N matched subscribers of the keypoint topic (the '
                             'planner, plus a recorder that must record the request)')
    parser.add_argument('--timeout', type=positive_float, default=30.0, metavar='S',
                        help='deadline for matching the planner and, with --wait or '
                             '--action, for reaching the goal [s] (default 30)')
    parser.add_argument('--params', action='append', metavar='FILE',
                        help='parameter YAML the nodes run with (base_frame check; '
                             'repeatable)')
    add_namespace_argument(parser, 'send to the planner')
    parser.set_defaults(run=command_send_keypoints)


def main(argv: list[str] | None = None) -> int:
    """``python -m sclerp_mpc_ros.tools.send_keypoints`` (= ``sclerp-mpc send-keypoints``)."""
    return tool_main(register, 'send-keypoints', argv)


if __name__ == '__main__':
    sys.exit(main())
