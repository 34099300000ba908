"""
``sclerp-mpc send-keypoints FILE.yaml``: publish a keypoint file to the running planner.

The file is validated like ``simulate`` does (frame = the planner's ``base_frame``), sent as
one ``geometry_msgs/PoseArray`` on ``/sclerp/keypoints`` (reliable, volatile) once the
planner's subscription is matched. PoseArray has no durations: the planner times every
segment of a topic request with its nominal speeds, so ``duration`` entries are ignored
(with a warning). ``--wait`` then waits for the planner's new ``/sclerp/path`` (stamped at
or after the request), lets its duration elapse and follows ``/sclerp/ee_pose`` until the
TCP holds within 1 mm / 0.005 rad of the last keypoint for 0.2 s.

Exit status: 0 sent (with ``--wait``: reached), 1 no planner matched or not reached before
the deadline, 2 bad file or parameters.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2
HOLD_S = 0.2
"""How long the TCP must stay within the goal tolerances."""
MATCH_SETTLE_S = 0.5
"""Wait after the first matched subscriber, for the others (e.g. a recorder) to match."""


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


class GoalMonitor:
    """
    Whether TCP poses have stayed within the goal tolerances for :data:`HOLD_S`.

    Poses count only from :attr:`active_from` on (monotonic seconds; the end of the path
    that answers the request), so a TCP that starts on the goal is not "reached" at once.
    """

    def __init__(self, goal: np.ndarray, hold: float = HOLD_S) -> None:
        self.goal, self.hold = goal, hold
        self.active_from: float | None = None
        self.inside_since: float | None = None
        self.last_error = (float('nan'), float('nan'))
        self.samples = 0

    def update(self, position, quaternion_xyzw, now: float) -> bool:
        """Feed one pose received at ``now`` (monotonic seconds); True once reached."""
        if self.active_from is None or now < self.active_from:
            return False
        from sclerp_mpc_ros.core import dual_quaternion as dq
        from sclerp_mpc_ros.core import metrics
        pose = dq.from_position_quaternion_xyzw(np.asarray(position, dtype=float),
                                                np.asarray(quaternion_xyzw, dtype=float)
                                                / np.linalg.norm(quaternion_xyzw))
        position_error, angle = metrics.pose_errors(pose, self.goal)
        self.last_error = (float(position_error), float(angle))
        self.samples += 1
        inside = (position_error <= metrics.POSITION_TOLERANCE
                  and angle <= metrics.ORIENTATION_TOLERANCE)
        if not inside:
            self.inside_since = None
            return False
        if self.inside_since is None:
            self.inside_since = now
        return now - self.inside_since >= self.hold


def _load(args):
    from sclerp_mpc_ros.core import params
    from sclerp_mpc_ros.core.keypoints import KeypointError, load_keypoints
    try:
        values = params.load_parameters(args.params or [])
        keypoints = load_keypoints(args.keypoints, values['keypoint_planner']['base_frame'])
    except (params.ParameterError, KeypointError, FileNotFoundError) as error:
        raise ValueError(str(error)) from None
    if not keypoints.keypoints:
        raise ValueError(f'{args.keypoints} has no keypoints')
    return keypoints, values


def command_send_keypoints(args) -> int:
    """Validate, publish once matched, optionally wait for the TCP to reach the goal."""
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    try:
        keypoints, values = _load(args)
    except ValueError as error:
        print(f'error: {error}', file=sys.stderr)
        return EXIT_BAD_INPUT
    for warning in keypoints.warnings:
        print(f'warning: {warning}', file=sys.stderr)
    timed = [i for i, k in enumerate(keypoints.keypoints) if k.duration is not None]
    if timed:
        print(f'warning: durations of keypoints {timed} are not sent (PoseArray has none); '
              'the planner times topic requests with its nominal speeds', file=sys.stderr)

    from rclpy.duration import Duration
    from rclpy.executors import SingleThreadedExecutor

    from sclerp_mpc_ros.nodes import topics
    from sclerp_mpc_ros.tools.ros_node import tool_node
    deadline = time.monotonic() + args.timeout
    try:
        with tool_node('sclerp_send_keypoints') as node:
            executor = SingleThreadedExecutor(context=node.context)
            executor.add_node(node)
            from geometry_msgs.msg import PoseArray, PoseStamped
            publisher = node.create_publisher(PoseArray, topics.KEYPOINTS, topics.EVENT_QOS)
            monitor = GoalMonitor(keypoints.keypoints[-1].pose)
            reached, sent_ns = [], []
            sample_period = values['keypoint_planner']['sample_period']
            if args.wait:
                def on_pose(message):
                    p, q = message.pose.position, message.pose.orientation
                    if monitor.update((p.x, p.y, p.z), (q.x, q.y, q.z, q.w), time.monotonic()):
                        reached.append(True)

                def on_path(message):
                    stamp = message.header.stamp.sec * 10**9 + message.header.stamp.nanosec
                    if sent_ns and (stamp >= sent_ns[0] or stamp == 0):
                        if monitor.active_from is None:
                            monitor.active_from = (time.monotonic() + sample_period
                                                   * max(0, len(message.poses) - 1))
                            print(f'path of {len(message.poses)} samples received', flush=True)
                node.create_subscription(PoseStamped, topics.EE_POSE, on_pose, topics.CONTROL_QOS)
                node.create_subscription(PoseArray, topics.PATH, on_path, topics.LATCHED_QOS)

            # The planner plans from the MPC's desired pose: wait until the cascade is up.
            ready = []
            readiness = node.create_subscription(PoseStamped, topics.DESIRED_POSE,
                                                 lambda _: ready.append(True), topics.CONTROL_QOS)
            while publisher.get_subscription_count() < args.min_subscribers or not ready:
                if time.monotonic() >= deadline:
                    missing = (f'no subscriber on {topics.KEYPOINTS} (is the keypoint_planner '
                               'running, same ROS_DOMAIN_ID?)'
                               if publisher.get_subscription_count() < args.min_subscribers else
                               f'no {topics.DESIRED_POSE} (is the mpc running and seeded?)')
                    print(f'error: {missing} within {args.timeout:g} s', file=sys.stderr)
                    return EXIT_FAILED
                executor.spin_once(timeout_sec=0.05)
            node.destroy_subscription(readiness)
            # Other subscribers (a recorder) are discovered at about the same time: give them
            # a moment, so that the request is in the bag too.
            settle = min(time.monotonic() + MATCH_SETTLE_S, deadline)
            while time.monotonic() < settle:
                executor.spin_once(timeout_sec=0.05)
            now = node.get_clock().now()
            message = keypoint_message(keypoints, now.to_msg())
            sent_ns.append(now.nanoseconds)
            publisher.publish(message)
            remaining = max(0.1, deadline - time.monotonic())
            acked = publisher.wait_for_all_acked(Duration(seconds=min(remaining, 5.0)))
            print(f'sent {len(message.poses)} keypoints in {message.header.frame_id} on '
                  f'{topics.KEYPOINTS}' + ('' if acked else ' (not acknowledged yet)'),
                  flush=True)
            if not args.wait:
                return EXIT_OK
            while not reached:
                if time.monotonic() >= deadline:
                    position_error, angle = monitor.last_error
                    seen = (f'last error {position_error * 1e3:.3f} mm, {angle:.4f} rad'
                            if monitor.samples else
                            f'no new {topics.PATH}: request rejected? see the planner log'
                            if monitor.active_from is None else f'no message on {topics.EE_POSE}')
                    print(f'error: goal not reached within {args.timeout:g} s ({seen})',
                          file=sys.stderr)
                    return EXIT_FAILED
                executor.spin_once(timeout_sec=0.05)
            position_error, angle = monitor.last_error
            print(f'reached: {position_error * 1e3:.3f} mm, {angle:.2e} rad from the last '
                  'keypoint', flush=True)
            return EXIT_OK
    except KeyboardInterrupt:
        return 130


def _positive(text: str) -> float:
    value = float(text)
    if not 0.0 < value < float('inf'):
        raise argparse.ArgumentTypeError(f'must be finite and > 0, got {text}')
    return value


def register(subparsers) -> None:
    """Add ``send-keypoints`` to the sub-commands of ``sclerp-mpc``."""
    parser = subparsers.add_parser('send-keypoints',
                                   help='send a keypoint file to the running planner',
                                   description=__doc__.split('\n\n')[1])
    parser.add_argument('keypoints', help='keypoint YAML file')
    parser.add_argument('--wait', action='store_true',
                        help='wait until the TCP holds the last keypoint for 0.2 s')
    parser.add_argument('--min-subscribers', type=int, default=1, metavar='N',
                        help='wait for N matched subscribers of the keypoint topic (the '
                             'planner, plus a recorder that must record the request)')
    parser.add_argument('--timeout', type=_positive, default=30.0, metavar='S',
                        help='deadline for matching the planner and, with --wait, for '
                             'reaching the goal [s] (default 30)')
    parser.add_argument('--params', action='append', metavar='FILE',
                        help='parameter YAML the nodes run with (base_frame check; '
                             'repeatable)')
    parser.set_defaults(run=command_send_keypoints)


def main(argv: list[str] | None = None) -> int:
    """``python -m sclerp_mpc_ros.tools.send_keypoints`` (= ``sclerp-mpc send-keypoints``)."""
    from sclerp_mpc_ros.tools import cli
    return cli.main(['send-keypoints', *(sys.argv[1:] if argv is None else argv)])


if __name__ == '__main__':
    sys.exit(main())
