"""
The four nodes in one process, over real DDS, for the rclpy integration tests.

Each :class:`Cascade` has its own Context (and the session's ROS_DOMAIN_ID, see conftest),
spins a :class:`~sclerp_mpc_ros.nodes.executors.MultiThreadedExecutor` in a daemon thread,
and has a probe node that records what the tests look at.
"""
import bisect
import os
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Pose, PoseArray, PoseStamped, TwistStamped
import numpy as np
import rclpy
from rclpy.parameter import Parameter
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from sclerp_mpc_ros.core import dual_quaternion as dq
from sclerp_mpc_ros.nodes import topics
from sclerp_mpc_ros.nodes.conversions import fill_pose, pose_to_dq, twist_to_array
from sclerp_mpc_ros.nodes.executors import MultiThreadedExecutor
from sclerp_mpc_ros.nodes.fake_panda import FakePandaNode
from sclerp_mpc_ros.nodes.keypoint_planner import KeypointPlannerNode
from sclerp_mpc_ros.nodes.kinematic_controller import KinematicControllerNode
from sclerp_mpc_ros.nodes.mpc import MpcNode
from sensor_msgs.msg import JointState

NODE_CLASSES = (FakePandaNode, KinematicControllerNode, MpcNode, KeypointPlannerNode)
PATIENCE = 3.0
"""Factor on the deadlines of the asserted waits, which end as soon as their condition holds:
a one-process cascade runs at a fraction of its rate on a loaded 2-core machine."""
CONTROL_PERIOD = 0.003
"""
Period [s] of the arm and the controller in one process (a third of their rate).

Four nodes and a probe share one Python interpreter here: at 1 kHz the loop misses samples
(the arm then integrates the held command) and the joint-limit checks count what is load, not
control. The multi-process test (test_nodes_multiprocess) runs the real rates.
"""
SLOW = {FakePandaNode: [Parameter('period', value=CONTROL_PERIOD)],
        KinematicControllerNode: [Parameter('period', value=CONTROL_PERIOD),
                                  Parameter('joint_jump_tolerance', value=0.05)],
        MpcNode: [Parameter('arm_lag_tolerance', value=[1.0, 3.0]),
                  Parameter('max_start_gap', value=[0.5, 1.0])],
        KeypointPlannerNode: [Parameter('max_start_gap', value=[0.5, 1.0])]}
"""
The reduced rate of the arm and the controller, and an MPC that lets the arm lag its desired
pose by up to 1 m, 3 rad (default 0.1 m, 0.5 rad): in this one-process cascade the
controller often finds the MPC's segment stale (MPC_SILENT) under load and brakes, the arm
then lags by more than 0.1 m and the MPC would abort the path (TRACKING_LOST). The default
tolerances are tested over DDS with the nodes as processes (test_no_motion_without_request).
Likewise a joint-state jump tolerance of 0.05 rad (default 0.01): a stall of tens of ms of
this one process lets the controller's shaper run on while the arm holds its velocity; the
command that comes after is a velocity step, and the next state 0.02 rad off what the last
one's velocity predicts was seen once in 30 runs on a loaded machine (POSITION_JUMP). The
check itself is tested in test_supervisor.
And a new path may start up to 0.5 m, 1 rad from the MPC's desired pose (default 0.1 m,
0.4 rad; the planner's copy alike): here a path reached the MPC 375 ms after the planner
published it, its start then 179 mm behind a fast motion (the MPC splices it onto its desired
pose, docs/safety.md case 23). The default is tested with the nodes as processes
(test_stale_start).
"""


class Cascade:
    """The four nodes and a probe node, spinning in a daemon thread of their own context."""

    def __init__(self, overrides=None, nodes=NODE_CLASSES, namespace=''):
        """
        Start ``nodes`` with ``SLOW`` merged with ``overrides`` ({class: [Parameter]}).

        ``namespace`` (e.g. ``'/left'``): the nodes run in it, the probe listens there.
        """
        self.namespace = namespace
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=int(os.environ['ROS_DOMAIN_ID']),
                   signal_handler_options=SignalHandlerOptions.NO)
        self.overrides = {**SLOW, **(overrides or {})}
        self.executor = MultiThreadedExecutor(num_threads=4, context=self.context)
        self.nodes = {}
        for cls in nodes:
            self.add(cls)
        self.probe = rclpy.create_node('probe', context=self.context)
        self.lock = threading.Lock()
        self.twists, self.twist_stamps, self.ee, self.statuses = [], [], [], []
        self.ee_times = []   # time.monotonic() of each TCP pose's reception
        self.commands, self.command_stamps = [], []
        self.desired = None
        ns = self.namespace
        self.probe.create_subscription(TwistStamped, ns + topics.TWIST, self._on_twist,
                                       topics.CONTROL_QOS)
        self.probe.create_subscription(PoseStamped, ns + topics.EE_POSE, self._on_ee,
                                       topics.CONTROL_QOS)
        self.probe.create_subscription(PoseStamped, ns + topics.DESIRED_POSE, self._on_desired,
                                       topics.CONTROL_QOS)
        # a deep queue, like a recorder's: the probe itself should not drop commands
        deep = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                          reliability=ReliabilityPolicy.BEST_EFFORT)
        self.probe.create_subscription(JointState, ns + topics.JOINT_VELOCITY_COMMAND,
                                       self._on_command, deep)
        for topic in (topics.MPC_STATUS, topics.FAKE_PANDA_STATUS, topics.PLANNER_STATUS):
            self.probe.create_subscription(DiagnosticArray, ns + topic, self._on_status,
                                           topics.EVENT_QOS)
        self.keypoints = self.probe.create_publisher(PoseArray, ns + topics.KEYPOINTS,
                                                     topics.EVENT_QOS)
        self.path = self.probe.create_publisher(PoseArray, ns + topics.PATH, topics.LATCHED_QOS)
        self.executor.add_node(self.probe)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    def add(self, cls):
        """Create a node of ``cls`` (with its overrides) and spin it."""
        node = cls(context=self.context, parameter_overrides=self.overrides.get(cls, []),
                   namespace=self.namespace or None)
        self.nodes[cls] = node
        self.executor.add_node(node)
        return node

    def remove(self, cls):
        """Stop spinning and destroy the node of ``cls`` (a node that dies)."""
        node = self.nodes.pop(cls)
        self.executor.remove_node(node)
        time.sleep(0.05)          # let callbacks already handed to a worker finish
        node.destroy_node()

    def _on_twist(self, message):
        with self.lock:
            self.twists.append(twist_to_array(message.twist))
            self.twist_stamps.append(message.header.stamp.sec + message.header.stamp.nanosec
                                     * 1e-9)

    def _on_ee(self, message):
        with self.lock:
            self.ee.append(pose_to_dq(message.pose))
            self.ee_times.append(time.monotonic())

    def _on_desired(self, message):
        self.desired = pose_to_dq(message.pose)   # one assignment: no lock

    def _on_command(self, message):
        with self.lock:
            self.commands.append(np.array(message.velocity))
            self.command_stamps.append(message.header.stamp.sec
                                       + message.header.stamp.nanosec * 1e-9)

    def _on_status(self, message):
        with self.lock:
            for status in message.status:
                self.statuses.append((status.name, status.message,
                                      {kv.key: kv.value for kv in status.values}))

    def twist_log(self):
        """Return copies of the twists and their stamps, taken together (under the lock)."""
        with self.lock:
            return list(self.twists), list(self.twist_stamps)

    def status_messages(self, name):
        """Named status codes reported so far by node ``name``."""
        with self.lock:
            return [message for node, message, _ in self.statuses if node == name]

    def wait_for(self, predicate, timeout, hold=0.0):
        """
        Poll ``predicate`` until it holds (True) or ``timeout`` [s] passes (False).

        With ``hold`` [s] it must hold at every poll for that long without a break: a
        starved one-process cascade can look at rest for a moment (the arm ramps itself to
        rest on stale commands) and then move again when the commands resume.
        """
        deadline = time.monotonic() + timeout
        since = None
        while time.monotonic() < deadline:
            now = time.monotonic()
            if not predicate():
                since = None
            elif since is None and hold <= 0.0:
                return True
            elif since is None:
                since = now
            elif now - since >= hold:
                return True
            time.sleep(0.01)
        return False

    def wait_until_up(self, timeout=15.0):
        """Wait until the planner has a desired pose to plan from and the TCP is published."""
        planner = self.nodes[KeypointPlannerNode]
        assert self.wait_for(lambda: self.keypoints.get_subscription_count() > 0
                             and planner._desired_pose is not None and len(self.ee) > 5,
                             timeout), 'cascade not up'
        return self.last_ee()

    def send(self, poses, frame='panda_link0'):
        """Publish keypoints (unit dual quaternions) as a PoseArray."""
        message = PoseArray()
        message.header.frame_id = frame
        message.poses = [fill_pose(Pose(), x) for x in poses]
        self.keypoints.publish(message)

    def send_path(self, poses, frame='panda_link0'):
        """Publish a path (unit dual quaternions every MPC period) past the planner."""
        message = PoseArray()
        message.header.frame_id = frame
        message.header.stamp = self.probe.get_clock().now().to_msg()
        message.poses = [fill_pose(Pose(), x) for x in poses]
        self.path.publish(message)

    def status_details(self, name):
        """``(code, values)`` of every status reported so far by node ``name``."""
        with self.lock:
            return [(message, values) for node, message, values in self.statuses
                    if node == name]

    def send_raw(self, message):
        """Publish a PoseArray as given (for bad input)."""
        self.keypoints.publish(message)

    def ee_since(self, since):
        """Return the measured TCP poses received since ``since`` (time.monotonic [s])."""
        with self.lock:
            first = bisect.bisect_left(self.ee_times, since)
            return self.ee[first:]

    def last_ee(self):
        """Return the newest measured TCP pose."""
        with self.lock:
            return self.ee[-1]

    def on_goal(self, goal, tol_p=1e-3, tol_r=5e-3):
        """Whether the newest TCP pose is within the tolerances of ``goal``."""
        with self.lock:
            if not self.ee:
                return False
            x = self.ee[-1]
        return (np.linalg.norm(dq.translation(x) - dq.translation(goal)) <= tol_p
                and dq.rotation_angle(dq.mul(dq.conj(goal), x)) <= tol_r)

    def reach(self, goal, timeout, attempts=3):
        """
        Send ``goal`` and wait until the TCP is on it; whether it got there.

        Sent again (at most ``attempts`` times) once the cascade has settled when the MPC
        aborted the motion on the way: a stall of this one process on a loaded machine (the
        arm rests short on stale commands, the MPC's watch sees it: TRACKING_LOST) is not
        what the callers test. ``timeout`` [s] is per attempt.
        """
        mpc = self.nodes[MpcNode]
        for _ in range(attempts):
            aborts = mpc.aborts
            self.send([goal])
            if not self.wait_for(lambda: self.on_goal(goal) or mpc.aborts > aborts, timeout):
                return False
            if self.on_goal(goal):
                return True
            if not self.wait_for(self.settled, timeout):
                return False
        return False

    def settled(self, tol_p=5e-5):
        """
        Whether the MPC is at rest, the arm too, and the TCP on the MPC's desired pose.

        All three: the arm also comes to rest where it is when its commands go stale (a
        starved one-process cascade), and then moves again when they resume.
        """
        with self.lock:
            resting = bool(self.twists) and np.max(np.abs(self.twists[-1])) < 1e-9
        fake = self.nodes[FakePandaNode]
        desired = self.desired
        return (resting and desired is not None and np.max(np.abs(fake.arm.dq)) < 1e-6
                and self.on_goal(desired, tol_p, 10 * tol_p))

    def close(self):
        """Shut the executor down and destroy everything."""
        self.executor.shutdown(timeout_sec=2.0)
        self.thread.join(timeout=2.0)
        for node in list(self.nodes.values()) + [self.probe]:
            node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def commands_legal(fake) -> bool:
    """
    Whether every command the arm received was inside its limits (``fake``: FakePandaNode).

    The arm counts every period strictly, a missed command included: a miss while the joints
    accelerate is a jerk step (``missed_command_violations``). Four nodes in one process at a
    third of the rate miss commands now and then; what is checked here is the commands. The
    multi-process demo and ``make bench`` report the full count.
    """
    arm = fake.arm
    return arm.total_violations == arm.missed_command_violations


def offset_goal(start, offset, turn=0.0):
    """``start`` moved by ``offset`` [m] and turned by ``turn`` [rad] about the base z axis."""
    rotation = np.array([np.cos(turn / 2), 0.0, 0.0, np.sin(turn / 2)])
    return dq.from_rotation_translation(dq.quat_mul(rotation, dq.rotation(start)),
                                        dq.translation(start) + np.asarray(offset))
