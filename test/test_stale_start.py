"""
A request during a motion is adopted from the MPC's then-current desired pose, over DDS.

docs/safety.md case 23. The four nodes as processes (test/conftest.py ``ros_popen``), the
planner as test/slow_planner.py: the node itself, its ``plan_request`` made to sleep first
for the plans the test queues, as a large request or a loaded machine makes a plan late,
while the arm moves on along the first path. In one process (test/ros_cascade.py) a plan
takes 2 s and starves the loop: not what is tested here.
"""
from pathlib import Path
import sys
import threading
import time

from conftest import ContextNode, wait_for
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Pose, PoseArray, PoseStamped
import numpy as np
import pytest
from ros_cascade import offset_goal, PATIENCE
from sclerp_mpc_ros.core import dual_quaternion as dq
from sclerp_mpc_ros.core import params
from sclerp_mpc_ros.nodes import topics
from sclerp_mpc_ros.nodes.conversions import fill_pose, pose_to_dq
from sclerp_mpc_ros.tools.bringup import node_commands

SPEED = 0.06
"""Nominal TCP speed [m/s] of the planner here: the arm moves 60 mm in 1 s of planning."""
BACK_TOLERANCE = 2e-3
"""How far [m] the TCP may fall back from the new goal after it was sent."""
SLOW_PLANNER = Path(__file__).with_name('slow_planner.py')


class Probe(ContextNode):
    """Measured TCP poses, desired poses and statuses (with their values) as they arrive."""

    def __init__(self):
        super().__init__('stale_start_probe')
        self.lock = threading.Lock()
        self.ee, self.statuses, self.desired = [], [], None
        node = self.node
        node.create_subscription(PoseStamped, topics.EE_POSE, self._on_ee, topics.CONTROL_QOS)
        node.create_subscription(PoseStamped, topics.DESIRED_POSE, self._on_desired,
                                 topics.CONTROL_QOS)
        node.create_subscription(DiagnosticArray, topics.MPC_STATUS, self._on_status,
                                 topics.EVENT_QOS)
        node.create_subscription(DiagnosticArray, topics.PLANNER_STATUS, self._on_status,
                                 topics.LATCHED_STATUS_QOS)
        self.keypoints = node.create_publisher(PoseArray, topics.KEYPOINTS, topics.EVENT_QOS)
        self.path = node.create_publisher(PoseArray, topics.PATH, topics.LATCHED_QOS)
        self.spin()

    def _on_ee(self, message):
        with self.lock:
            self.ee.append((time.monotonic(), pose_to_dq(message.pose)))

    def _on_desired(self, message):
        self.desired = pose_to_dq(message.pose)   # one assignment: no lock

    def _on_status(self, message):
        with self.lock:
            self.statuses += [(time.monotonic(), s.name, s.message,
                               {kv.key: kv.value for kv in s.values}) for s in message.status]

    def last_ee(self):
        with self.lock:
            return self.ee[-1][1] if self.ee else None

    def poses_since(self, since):
        with self.lock:
            return np.array([x for t, x in self.ee if t >= since])

    def status(self, name, codes, since):
        """Return ``(code, values)`` of the first status of ``name`` among ``codes`` since."""
        with self.lock:
            return next(((code, values) for t, who, code, values in self.statuses
                         if who == name and code in codes and t >= since), None)

    def last_status(self, name, code):
        with self.lock:
            return next((values for _, who, c, values in reversed(self.statuses)
                         if who == name and c == code), None)

    def publish(self, publisher, poses):
        """Publish the poses as a PoseArray; return its stamp [ns] (as a status names it)."""
        message = PoseArray()
        message.header.frame_id = 'panda_link0'
        stamp = self.node.get_clock().now()
        message.header.stamp = stamp.to_msg()
        message.poses = [fill_pose(Pose(), x) for x in poses]
        publisher.publish(message)
        return stamp.nanoseconds

    def refusal(self, stamp, since):
        """
        Return the values of an mpc status since ``since`` naming the path ``stamp`` refused.

        The PATH_REFUSED status itself, or a later step status that repeats the refusal (the
        one message can be lost to a starved subscriber).
        """
        with self.lock:
            return next((values for t, who, _, values in self.statuses
                         if who == 'mpc' and t >= since
                         and values.get('refused_path_stamp') == str(stamp)), None)


def start_cascade(ros_popen, tmp_path, max_replans, delay):
    """Start the four nodes as processes (the planner's second plan ``delay`` s late), a probe."""
    override = tmp_path / 'planner.yaml'
    override.write_text(f'keypoint_planner:\n  ros__parameters:\n    nominal_linear_speed: '
                        f'{SPEED}\n    max_replans: {max_replans}\n')
    config = params.default_config_path()
    commands = node_commands(config, ('fake_panda', 'kinematic_controller', 'mpc'))
    commands['keypoint_planner'] = [sys.executable, str(SLOW_PLANNER), f'0,{delay}',
                                    '--ros-args', '--params-file', str(config),
                                    '--params-file', str(override)]
    for command in commands.values():
        ros_popen(command)
    probe = Probe()
    if not wait_for(lambda: probe.last_ee() is not None and probe.desired is not None
                    and probe.keypoints.get_subscription_count() > 0
                    and probe.status('keypoint_planner', ('READY',), 0.0), 30.0 * PATIENCE):
        probe.close()
        pytest.fail('cascade not up')
    return probe


def position(x):
    return dq.translation(x)


SPLICE_ATTEMPTS = 3
"""Scenarios tried until the desired pose moved while the late plan was made (the splice)."""


def second_request_while_moving(probe, at, sign=1.0):
    """
    Send A -> A + 0.2 m x; ``at`` [m] on the way, A + 0.3 m x (its first plan is the late one).

    ``sign`` -1 goes along -x (a second scenario comes back). Returns the planner's answer
    ``(code, values)``, when the second request was sent, the second goal and the first.
    """
    start = probe.last_ee()
    first = offset_goal(start, [sign * 0.2, 0.0, 0.0])
    goal = offset_goal(start, [sign * 0.3, 0.0, 0.0])
    probe.publish(probe.keypoints, [first])
    assert wait_for(lambda: sign * (position(probe.last_ee())[0] - position(start)[0]) > at,
                    20.0 * PATIENCE), 'the first request did not move the arm'
    sent = time.monotonic()
    probe.publish(probe.keypoints, [goal])
    assert wait_for(lambda: probe.status('keypoint_planner', ('PLANNED', 'REFUSED'), sent),
                    20.0 * PATIENCE), 'no answer to the second request'
    return probe.status('keypoint_planner', ('PLANNED', 'REFUSED'), sent), sent, goal, first


def on(probe, goal, tolerance=1e-3):
    return np.linalg.norm(position(probe.last_ee()) - position(goal)) < tolerance


@pytest.mark.parametrize('max_replans, delay, at', [(2, 1.0, 0.1), (0, 0.3, 0.16)],
                         ids=['the planner re-plans', 'the mpc splices'])
def test_a_request_during_a_motion_never_heads_back(ros_popen, tmp_path, max_replans, delay,
                                                    at):
    """
    A request during a motion never heads back.

    A late plan: sent 100 mm before the end of the first path, 1 s late, the start moves
    60-100 mm (beyond half of max_start_gap) and the planner re-plans from the newest desired
    pose (max_replans 2); sent 40 mm before the end, 0.3 s late, it moves 18-40 mm however
    long the plan takes on a loaded machine, and the MPC splices the path planned from the
    stale pose onto its desired pose (max_replans 0). The TCP's progress toward the new goal
    never falls by more than BACK_TOLERANCE; without the splice it falls by the gap.
    """
    probe = start_cascade(ros_popen, tmp_path, max_replans, delay)
    try:
        for attempt in range(SPLICE_ATTEMPTS):   # out along +x, back along -x, ...
            (code, values), sent, goal, _ = second_request_while_moving(probe, at,
                                                                        (-1.0) ** attempt)
            assert code == 'PLANNED', values
            assert wait_for(lambda: on(probe, goal), 30.0 * PATIENCE), 'the goal was not reached'
            if max_replans or float(values['start_moved_m']) > 0.01:
                break
            # the first motion had ended before the planner took the request (a planner
            # starved for seconds on a loaded machine): no stale start to splice; again
        else:
            pytest.fail(f'in {SPLICE_ATTEMPTS} attempts the first motion always ended before '
                        'the planner took the second request: the splice was not exercised')
        poses = probe.poses_since(sent)
        toward = -np.linalg.norm(position(poses) - position(goal), axis=1)
        back = float(np.max(np.maximum.accumulate(toward) - toward))
        mpc = probe.last_status('mpc', 'SOLVED')
        gap = float(mpc['start_gap_m'])
        moved = float(values['start_moved_m'])
        print(f'\nmax_replans {max_replans}, plan {delay} s late: {values["replans"]} re-plans '
              f'in {values["planning_s"]} s, the start moved {moved * 1e3:.1f} mm meanwhile; '
              f'the MPC spliced a start gap of {gap * 1e3:.2f} mm; the TCP fell back '
              f'{back * 1e3:.2f} mm')
        if max_replans:
            assert int(values['replans']) >= 1 and moved < 0.1
        else:
            assert values['replans'] == '0' and 0.01 < gap < 0.05
        assert mpc['path_refusals'] == '0' and back < BACK_TOLERANCE
    finally:
        probe.close()


def test_a_start_too_stale_is_refused_by_the_planner_and_the_mpc(ros_popen, tmp_path):
    """
    A start too stale is refused by the planner, and by the MPC.

    Planned 2.5 s late with no re-plan, sent 20 mm on the first path: the start moved more
    than max_start_gap (at least 150 mm) meanwhile: REFUSED,
    the first motion goes on to its goal. At rest, a path past the planner whose first pose
    is 0.2 m from the desired pose: the MPC refuses it (PATH_REFUSED) and nothing moves.
    """
    probe = start_cascade(ros_popen, tmp_path, 0, 2.5)
    try:
        (code, values), _, _, first = second_request_while_moving(probe, 0.02)
        assert code == 'REFUSED' and 'more than max_start_gap' in values['detail'], values
        print(f'\nplanned 2.5 s late: {values["detail"]}')
        assert wait_for(lambda: on(probe, first), 30.0 * PATIENCE), 'the first goal was lost'
        time.sleep(0.5)
        here, asked = probe.last_ee(), time.monotonic()
        stamp = probe.publish(probe.path, [offset_goal(probe.desired, [0.0, 0.2, 0.0])] * 2)
        assert wait_for(lambda: probe.refusal(stamp, asked), 5.0 * PATIENCE)
        refused = probe.refusal(stamp, asked)
        assert 'more than max_start_gap' in refused['last_refusal'], refused
        time.sleep(1.0)
        poses = probe.poses_since(asked)
        assert np.max(np.linalg.norm(position(poses) - position(here), axis=1)) < 1e-5
    finally:
        probe.close()
