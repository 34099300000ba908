"""
No motion without a request, and one arm (docs/safety.md, cases 19-21), over real DDS.

In one process (test/ros_cascade.py): a rogue /joint_states publisher, a gain far too small
and then restored. As processes (test/conftest.py ``ros_popen``): the kinematic_controller
killed mid-motion and started again.
"""
import signal
import threading
import time

from conftest import ContextNode, wait_for
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Pose, PoseArray, PoseStamped
import numpy as np
import pytest
from rclpy.parameter import Parameter
from ros_cascade import Cascade, commands_legal, offset_goal, PATIENCE
from sclerp_mpc_ros.core import dual_quaternion as dq
from sclerp_mpc_ros.core import params
from sclerp_mpc_ros.core.joint_limits import PANDA_JOINT_NAMES
from sclerp_mpc_ros.core.supervisor import FAULTS
from sclerp_mpc_ros.core.tracker import Loss
from sclerp_mpc_ros.nodes import topics
from sclerp_mpc_ros.nodes.conversions import fill_pose, pose_to_dq
from sclerp_mpc_ros.nodes.fake_panda import FakePandaNode
from sclerp_mpc_ros.nodes.joint_state_cdr import JointStateDecoder
from sclerp_mpc_ros.nodes.kinematic_controller import KinematicControllerNode
from sclerp_mpc_ros.nodes.mpc import MpcNode
from sclerp_mpc_ros.tools.bringup import node_commands
from sensor_msgs.msg import JointState

FAULT_NAMES = {mode.name for mode in FAULTS}
REST = 1e-3
"""The issue's bound on the joint speed of an arm at rest [rad/s]."""


@pytest.fixture
def cascade():
    running = Cascade()
    yield running
    running.close()


def arm_speed(fake):
    return float(np.max(np.abs(fake.arm.dq)))


def start_rogue(node, positions):
    """Publish /joint_states from ``node`` at 200 Hz, ``positions()`` + 0.3 rad, own stamps."""
    rogue = node.create_publisher(JointState, topics.JOINT_STATES, topics.STREAM_QOS)
    stop, first = threading.Event(), []

    def publish():
        while not stop.is_set():
            message = JointState(name=list(PANDA_JOINT_NAMES),
                                 position=(positions() + 0.3).tolist(), velocity=[0.0] * 7)
            message.header.stamp = node.get_clock().now().to_msg()
            rogue.publish(message)
            first or first.append(time.monotonic())
            time.sleep(0.005)
    thread = threading.Thread(target=publish, daemon=True)
    thread.start()

    def end():
        stop.set()
        thread.join(timeout=2.0)
        node.destroy_publisher(rogue)
    return first, end


def test_a_rogue_joint_states_publisher_gives_an_error_the_arm_rests_until_a_request(cascade):
    cascade.wait_until_up()
    fake = cascade.nodes[FakePandaNode]
    controller = cascade.nodes[KinematicControllerNode]
    mpc = cascade.nodes[MpcNode]
    here = fake.arm.q.copy()
    first, end = start_rogue(cascade.probe, lambda: fake.arm.q)
    try:
        assert cascade.wait_for(lambda: FAULT_NAMES & set(cascade.status_messages(
            'kinematic_controller')), 5.0), 'no ERROR status'
        assert cascade.wait_for(lambda: Loss.CONTROLLER_FAULT in mpc._tracker.suspended
                                and Loss.MULTIPLE_PUBLISHERS in mpc._tracker.suspended, 5.0)
        cascade.send([offset_goal(cascade.last_ee(), [0.1, 0.0, 0.0])])   # refused
        cascade.wait_for(lambda: False, 1.0)
        assert arm_speed(fake) < REST and np.max(np.abs(fake.arm.q - here)) < 1e-9
    finally:
        end()
    # the rogue gone, the fault clears after a quiet second: still no motion without a request
    assert cascade.wait_for(lambda: controller._supervisor.fault is None, 10.0)
    assert cascade.wait_for(lambda: not mpc._tracker.suspended, 5.0)
    cascade.wait_for(lambda: False, 0.5)
    assert arm_speed(fake) < REST and np.max(np.abs(fake.arm.q - here)) < 1e-9
    assert commands_legal(fake)


def position(pose):
    return dq.translation(pose)


def test_a_gain_far_too_small_loses_the_tracking_and_a_restored_gain_does_not_jump(cascade):
    start = cascade.wait_until_up()
    controller = cascade.nodes[KinematicControllerNode]
    fake = cascade.nodes[FakePandaNode]
    mpc = cascade.nodes[MpcNode]
    # without feed-forward a gain of 1e-6 leaves the arm where it is (with it, the arm would
    # follow the desired twist open loop, and end as near the goal as the machine's timing
    # lets it): the desired pose goes to the goal, the TCP stays, the MPC must notice
    assert all(result.successful for result in controller.set_parameters(
        [Parameter('gain', value=1e-6), Parameter('feedforward', value=False)]))
    goal = offset_goal(start, [0.1, 0.05, 0.0])
    cascade.send([goal])
    # (deadlines scaled: once, in a slow phase of make test, the MPC took the path 5.9 s after
    # the planner published it, and had not lost the tracking 4 s later)
    assert cascade.wait_for(lambda: 'TRACKING_LOST' in cascade.status_messages('mpc'),
                            PATIENCE * 10.0)
    assert cascade.wait_for(lambda: arm_speed(fake) < REST, PATIENCE * 10.0)
    cascade.wait_for(lambda: False, 0.3)
    stopped = cascade.last_ee()
    # the desired pose was re-seeded on the TCP: within arm_tolerance of it
    tolerance = params.load_parameters()['mpc']['arm_tolerance'][0]
    gap = np.linalg.norm(position(mpc._tracker.pose) - position(stopped))
    assert gap <= tolerance
    assert all(result.successful for result in controller.set_parameters(
        [Parameter('gain', value=50.0), Parameter('feedforward', value=True)]))
    cascade.wait_for(lambda: False, 1.0)
    moved = float(np.linalg.norm(position(cascade.last_ee()) - position(stopped)))
    print(f'\ngain restored: the TCP moved {moved * 1e3:.2f} mm (gap {gap * 1e3:.2f} mm)')
    assert moved <= gap + 1e-4            # it closes the gap to the desired pose, no more
    assert np.linalg.norm(position(cascade.last_ee()) - position(goal)) > 0.02   # not the goal
    assert commands_legal(fake)


# ---------------------------------------------------------------- as processes
class Probe(ContextNode):
    """Joint speeds, TCP poses and statuses of the running cascade; sends keypoints."""

    def __init__(self) -> None:
        super().__init__('restart_probe')
        self.lock = threading.Lock()
        self.speeds, self.ee, self.statuses = [], [], []
        self.q = np.zeros(7)
        decoder = JointStateDecoder(PANDA_JOINT_NAMES)

        def on_state(data):
            _, values = decoder.decode(data)
            with self.lock:
                self.q = values['position']
                self.speeds.append((time.monotonic(), float(np.max(np.abs(values['velocity'])))))
        self.node.create_subscription(JointState, topics.JOINT_STATES, on_state,
                                      topics.CONTROL_QOS, raw=True)
        self.node.create_subscription(PoseStamped, topics.EE_POSE, self._on_ee,
                                      topics.CONTROL_QOS)
        self.node.create_subscription(DiagnosticArray, topics.MPC_STATUS, self._on_status,
                                      topics.EVENT_QOS)
        self.node.create_subscription(DiagnosticArray, topics.PLANNER_STATUS, self._on_status,
                                      topics.LATCHED_STATUS_QOS)
        self.keypoints = self.node.create_publisher(PoseArray, topics.KEYPOINTS,
                                                    topics.EVENT_QOS)
        self.spin()

    def _on_ee(self, message):
        with self.lock:
            self.ee.append((time.monotonic(), pose_to_dq(message.pose)))

    def _on_status(self, message):
        with self.lock:
            self.statuses += [(time.monotonic(), s.name, s.message) for s in message.status]

    def first(self, name, codes, since):
        """Return the arrival time [s, monotonic] of the first of ``codes`` from ``name``."""
        with self.lock:
            return next((t for t, who, code in self.statuses
                         if who == name and code in codes and t >= since), None)

    def codes(self, name, since=0.0):
        with self.lock:
            return [code for t, who, code in self.statuses if who == name and t >= since]

    def max_speed(self, since):
        with self.lock:
            return max((v for t, v in self.speeds if t >= since), default=float('nan'))

    def last_ee(self):
        with self.lock:
            return self.ee[-1][1] if self.ee else None

    def send(self, goal):
        message = PoseArray()
        message.header.frame_id = 'panda_link0'
        message.poses = [fill_pose(Pose(), goal)]
        self.keypoints.publish(message)


def start_cascade(ros_popen):
    """Start the four nodes as processes and a probe; return (processes, commands, probe)."""
    commands = node_commands(params.default_config_path())
    processes = {name: ros_popen(commands[name]) for name in
                 ('fake_panda', 'kinematic_controller', 'mpc', 'keypoint_planner')}
    probe = Probe()
    if not wait_for(lambda: probe.last_ee() is not None and probe.keypoints
                    .get_subscription_count() > 0 and 'READY' in probe.codes(
                        'keypoint_planner'), 60.0):
        probe.close()
        pytest.fail('cascade not up')
    wait_for(lambda: False, 1.0)
    return processes, commands, probe


def moving_fast(probe):
    probe.send(offset_goal(probe.last_ee(), [0.15, 0.15, -0.1]))
    return wait_for(lambda: probe.max_speed(time.monotonic() - 0.05) > 0.5, 15.0)


def test_a_rogue_publisher_mid_motion_gives_an_error_and_the_arm_rests(ros_popen):
    _, _, probe = start_cascade(ros_popen)
    try:
        assert moving_fast(probe)
        first, end = start_rogue(probe.node, lambda: probe.q)
        try:
            assert wait_for(lambda: probe.first('kinematic_controller', FAULT_NAMES, 0.0), 5.0)
            error = probe.first('kinematic_controller', FAULT_NAMES, 0.0)
            assert wait_for(lambda: probe.max_speed(time.monotonic() - 0.1) < REST, 5.0)
            rested = time.monotonic()
            wait_for(lambda: False, 1.0)
            speed = probe.max_speed(rested)
            codes = sorted(set(probe.codes('kinematic_controller', first[0])))
            print(f'\nrogue publisher mid-motion: ERROR {1e3 * (error - first[0]):.0f} ms after '
                  f'its first sample; controller {codes}; then max joint speed {speed:.1e} '
                  'rad/s over 1 s')
            assert speed < REST
        finally:
            end()
    finally:
        probe.close()


def test_a_killed_and_restarted_controller_leaves_the_arm_at_rest_until_a_new_request(
        ros_popen):
    processes, commands, probe = start_cascade(ros_popen)
    try:
        assert moving_fast(probe)
        killed = time.monotonic()
        processes['kinematic_controller'].send_signal(signal.SIGKILL)   # no safe stop
        processes['kinematic_controller'].wait(timeout=10)
        assert wait_for(lambda: 'ARM_SILENT' in probe.codes('mpc', killed), 5.0)
        assert wait_for(lambda: probe.max_speed(time.monotonic() - 0.1) < REST, 5.0)
        restarted = time.monotonic()
        ros_popen(commands['kinematic_controller'])
        assert wait_for(lambda: probe.codes('kinematic_controller', restarted), 30.0)
        up = time.monotonic()
        wait_for(lambda: False, 3.0)
        speed = probe.max_speed(up)
        print(f'\nrestarted controller: max joint speed {speed:.2e} rad/s over 3 s; '
              f'controller {sorted(set(probe.codes("kinematic_controller", up)))}, '
              f'mpc {sorted(set(probe.codes("mpc", restarted)))}')
        assert speed < REST
        here = probe.last_ee()
        goal = offset_goal(here, [-0.1, -0.05, 0.05])
        probe.send(goal)                                     # a new request moves it
        asked = time.monotonic()
        assert wait_for(lambda: np.linalg.norm(position(probe.last_ee()) - position(goal))
                        < 1e-3, 60.0), ('the new request was not carried out',
                                        probe.codes('kinematic_controller', asked),
                                        probe.codes('mpc', asked)[-20:])
    finally:
        probe.close()
