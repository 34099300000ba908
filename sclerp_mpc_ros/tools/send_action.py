"""
``sclerp-mpc send-keypoints FILE --action``: the keypoints as one FollowKeypoints goal.

Once the planner's action server (/sclerp/follow_keypoints) is there and its status says it
is ready, the goal goes to it: the keypoints as a PoseArray stamped then and, when every
keypoint has a duration, their times from the start (their running sums; none: the
planner's nominal speeds). Feedback is printed at each tenth
of the progress and at each change of status; the result at the end. A rejected goal is
explained by the planner's REFUSED status for the goal's stamp (/sclerp/planner_status).
At the deadline or on Ctrl-C the goal is canceled (the MPC brakes to rest) before the exit.

Exit status: 0 the TCP settled on the last keypoint (SUCCEEDED), 1 aborted, canceled, no
server or no result before the deadline, 3 rejected (as for a refused topic request).
"""
from __future__ import annotations

import itertools
import sys
import time

from sclerp_mpc_ros.tools.common import EXIT_FAILED, EXIT_INTERRUPTED, EXIT_OK

EXIT_REJECTED = 3
REFUSAL_WAIT_S = 2.0
"""How long a rejected goal waits for the planner's REFUSED status (the reason) [s]."""
CANCEL_WAIT_S = 5.0
"""How long a canceled goal waits for its result [s]."""


def goal_message(keypoints, durations: list[float | None]):
    """
    Build the FollowKeypoints goal of ``keypoints`` (a PoseArray) and their durations [s].

    ``time_from_start`` [s] is sent when every keypoint has a duration (their running sums),
    else left empty (the caller refuses a mix). :meth:`ActionRequest.run` stamps the goal
    when it sends it.
    """
    from sclerp_mpc_interfaces.action import FollowKeypoints
    goal = FollowKeypoints.Goal(keypoints=keypoints)
    if all(d is not None for d in durations):
        goal.time_from_start = list(itertools.accumulate(durations))
    return goal


class ActionRequest:
    """The client side of one goal: send, print the feedback, wait for the result."""

    def __init__(self, node, deadline: float, settle: float, namespace: str = '') -> None:
        """
        Act from ``node`` until ``deadline`` (monotonic seconds), on the cascade in ``namespace``.

        ``settle`` [s]: the wait between finding a ready planner and sending the goal.
        """
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.action import ActionClient
        from rclpy.executors import SingleThreadedExecutor
        from sclerp_mpc_interfaces.action import FollowKeypoints

        from sclerp_mpc_ros.nodes import topics
        self.node, self.deadline, self.settle, self.topics = node, deadline, settle, topics
        self.executor = SingleThreadedExecutor(context=node.context)
        self.executor.add_node(node)
        self.action = topics.in_namespace(topics.FOLLOW_KEYPOINTS, namespace)
        self.client = ActionClient(node, FollowKeypoints, self.action)
        self.answers: dict[str, str] = {}   # request stamp [ns] -> the REFUSED detail
        self.ready = False
        self.status_topic = topics.in_namespace(topics.PLANNER_STATUS, namespace)
        node.create_subscription(DiagnosticArray, self.status_topic, self._on_status,
                                 topics.LATCHED_STATUS_QOS)
        self.printed: tuple[int, str] | None = None

    def _on_status(self, array) -> None:
        from sclerp_mpc_ros.nodes.diagnostics import first_status
        _, name, values = first_status(array)
        self.ready = values.get(self.topics.PLANNER_READY) == 'True'
        request = values.get(self.topics.PLANNER_REQUEST)
        if name == 'REFUSED' and request is not None:
            self.answers[request] = values.get('detail', '')

    def _on_feedback(self, message) -> None:
        feedback = message.feedback
        shown = (int(feedback.progress * 10), feedback.status)
        if shown == self.printed:
            return
        self.printed = shown
        p = feedback.current_pose.pose.position
        print(f'feedback: {feedback.progress * 100:5.1f} % {feedback.status}, TCP at '
              f'[{p.x:.4f}, {p.y:.4f}, {p.z:.4f}] m', flush=True)

    def _spin_until(self, done, until: float) -> bool:
        """Spin until ``done()`` (True) or the monotonic time ``until`` (False)."""
        while not done():
            if time.monotonic() >= until:
                return False
            self.executor.spin_once(timeout_sec=0.05)
        return True

    def run(self, goal) -> int:
        """Send ``goal`` and follow it to its result; return the exit status."""
        topic = self.action
        if not self._spin_until(self.client.server_is_ready, self.deadline):
            print(f'error: no action server {topic} (is the keypoint_planner running, same '
                  'ROS_DOMAIN_ID?)', file=sys.stderr)
            return EXIT_FAILED
        if not self._spin_until(lambda: self.ready, self.deadline):
            print('error: the planner is not ready (no desired pose or joint state: are the '
                  'mpc and the arm running?)', file=sys.stderr)
            return EXIT_FAILED
        # The server learns of this client's response readers at about the same time: give
        # the discovery a moment, or the answer to the goal can go to no one.
        settle = time.monotonic() + self.settle
        self._spin_until(lambda: time.monotonic() >= settle, self.deadline)
        goal.keypoints.header.stamp = self.node.get_clock().now().to_msg()
        sent = self.client.send_goal_async(goal, feedback_callback=self._on_feedback)
        print(f'sent a goal of {len(goal.keypoints.poses)} keypoints to {topic}', flush=True)
        try:
            return self._follow(goal, sent)
        except KeyboardInterrupt:
            # an accepted goal is canceled: the arm brakes to rest
            if self._spin_until(sent.done, time.monotonic() + CANCEL_WAIT_S) and \
                    sent.result().accepted:
                self._cancel(sent.result())
            return EXIT_INTERRUPTED

    def _follow(self, goal, sent) -> int:
        """Wait for the answer to the goal, then for its result; the exit status."""
        from sclerp_mpc_ros.nodes.conversions import stamp_ns
        if not self._spin_until(sent.done, self.deadline):
            print('error: no answer to the goal', file=sys.stderr)
            return EXIT_FAILED
        handle = sent.result()
        if not handle.accepted:
            request = str(stamp_ns(goal.keypoints.header.stamp))
            self._spin_until(lambda: request in self.answers,
                             time.monotonic() + REFUSAL_WAIT_S)
            reason = self.answers.get(request, 'no reason received on '
                                      f'{self.status_topic}')
            print(f'error: the planner rejected the goal: {reason}', file=sys.stderr)
            return EXIT_REJECTED
        print('accepted', flush=True)
        result = handle.get_result_async()
        if not self._spin_until(result.done, self.deadline):
            print('error: no result before the deadline: canceling', file=sys.stderr)
            self._cancel(handle)
            return EXIT_FAILED
        return self._report(result.result())

    def _cancel(self, handle) -> None:
        """Cancel the goal and wait a moment for its result (the arm brakes to rest)."""
        result = handle.get_result_async()
        handle.cancel_goal_async()
        if self._spin_until(result.done, time.monotonic() + CANCEL_WAIT_S):
            self._report(result.result())

    def _report(self, response) -> int:
        """Print the result; EXIT_OK if it succeeded."""
        from action_msgs.msg import GoalStatus
        result = response.result
        errors = (f' (last error {result.final_position_error * 1e3:.3f} mm, '
                  f'{result.final_orientation_error:.2e} rad)')
        if response.status == GoalStatus.STATUS_SUCCEEDED:
            print(result.message, flush=True)
            return EXIT_OK
        state = {GoalStatus.STATUS_ABORTED: 'aborted',
                 GoalStatus.STATUS_CANCELED: 'canceled'}.get(response.status,
                                                             f'status {response.status}')
        print(f'error: goal {state}: {result.message}{errors}', file=sys.stderr)
        return EXIT_FAILED
