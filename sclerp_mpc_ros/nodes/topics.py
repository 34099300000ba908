"""
Topic names and QoS profiles of the cascade: the one place the nodes and tools take them from.

Control streams (twist, desired trajectory, joint commands, joint states) have a history of
one: a late subscriber gets the newest sample, never a queue of old commands. Their
publishers offer reliable delivery (any subscriber matches), the cascade subscribes best effort.
The path and the planner's status are reliable and transient local, so a node that starts
late still receives the last path, and a client learns whether the planner is ready.
"""
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

KEYPOINTS = '/sclerp/keypoints'
TIMED_KEYPOINTS = '/sclerp/timed_keypoints'
PATH = '/sclerp/path'
TWIST = '/sclerp/twist'
REFERENCE_TWIST = '/sclerp/reference_twist'
DESIRED_POSE = '/sclerp/desired_pose'
DESIRED_TRAJECTORY = '/sclerp/desired_trajectory'
MPC_STATUS = '/sclerp/mpc_status'
PLANNER_STATUS = '/sclerp/planner_status'
EE_POSE = '/sclerp/ee_pose'
JOINT_VELOCITY_COMMAND = '/joint_velocity_command'
JOINT_STATES = '/joint_states'
FAKE_PANDA_STATUS = '/fake_panda/status'
DIAGNOSTICS = '/diagnostics'
ROBOT_DESCRIPTION = '/robot_description'
PLANNED_PATH = '/sclerp/planned_path'
KEYPOINT_MARKERS = '/sclerp/keypoint_markers'
STOP = '/sclerp/stop'
"""std_srvs/Trigger service of the mpc: brake to rest inside the limits and hold."""
FOLLOW_KEYPOINTS = '/sclerp/follow_keypoints'
"""sclerp_mpc_interfaces/FollowKeypoints action server of the planner (feedback, cancel)."""


CONTROL_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                         reliability=ReliabilityPolicy.BEST_EFFORT,
                         durability=DurabilityPolicy.VOLATILE)
"""
What the cascade's subscribers of a control stream ask: the newest sample only, best effort
(a lost sample is replaced by the next one within a period; nothing waits for an ack).
"""

STREAM_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
"""
What the control-stream publishers offer: reliable, so that a subscriber asking for reliable
delivery (rclpy's default ``create_subscription(..., 10)``, many tools) matches too. With a
best-effort subscriber the link stays best effort; a history of one never blocks the writer.
"""


LATCHED_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
"""The last path, delivered to late joiners."""

EVENT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                       reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)
"""Requests and status: every message counts (keypoints, diagnostics)."""

LATCHED_STATUS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                                reliability=ReliabilityPolicy.RELIABLE,
                                durability=DurabilityPolicy.TRANSIENT_LOCAL)
"""The planner's last statuses, delivered to late joiners too (readiness, answers)."""

PLANNER_READY, PLANNER_REQUEST = 'ready', 'request'
"""
Keys of every planner status: ``ready`` (``True`` once the planner has a desired pose and a
joint state to plan from) and ``request`` (the header stamp [ns] of the request answered).
"""

# Every topic, its type and the QoS its subscribers ask (the recorder's; ``offered_qos`` gives
# the publisher's).
TOPIC_TYPES = {
    KEYPOINTS: ('geometry_msgs/msg/PoseArray', EVENT_QOS),
    TIMED_KEYPOINTS: ('trajectory_msgs/msg/MultiDOFJointTrajectory', EVENT_QOS),
    PATH: ('geometry_msgs/msg/PoseArray', LATCHED_QOS),
    TWIST: ('geometry_msgs/msg/TwistStamped', CONTROL_QOS),
    REFERENCE_TWIST: ('geometry_msgs/msg/TwistStamped', CONTROL_QOS),
    DESIRED_POSE: ('geometry_msgs/msg/PoseStamped', CONTROL_QOS),
    DESIRED_TRAJECTORY: ('trajectory_msgs/msg/MultiDOFJointTrajectory', CONTROL_QOS),
    MPC_STATUS: ('diagnostic_msgs/msg/DiagnosticArray', EVENT_QOS),
    PLANNER_STATUS: ('diagnostic_msgs/msg/DiagnosticArray', LATCHED_STATUS_QOS),
    EE_POSE: ('geometry_msgs/msg/PoseStamped', CONTROL_QOS),
    JOINT_VELOCITY_COMMAND: ('sensor_msgs/msg/JointState', CONTROL_QOS),
    JOINT_STATES: ('sensor_msgs/msg/JointState', CONTROL_QOS),
    FAKE_PANDA_STATUS: ('diagnostic_msgs/msg/DiagnosticArray', EVENT_QOS),
    DIAGNOSTICS: ('diagnostic_msgs/msg/DiagnosticArray', EVENT_QOS),
    ROBOT_DESCRIPTION: ('std_msgs/msg/String', LATCHED_QOS),
    PLANNED_PATH: ('nav_msgs/msg/Path', LATCHED_QOS),
    KEYPOINT_MARKERS: ('visualization_msgs/msg/MarkerArray', LATCHED_QOS),
}


def offered_qos(requested: QoSProfile) -> QoSProfile:
    """Return the QoS a publisher offers for a topic whose subscribers ask ``requested``."""
    return STREAM_QOS if requested == CONTROL_QOS else requested


def in_namespace(name: str, namespace: str = '') -> str:
    """
    Return the full name of the cascade's ``name`` (a constant above) in ``namespace``.

    ``'/left'`` + ``'/joint_states'`` is ``'/left/joint_states'``, what a node started with
    ``-r __ns:=/left`` resolves :func:`relative` names to; the root namespace (``''`` or
    ``'/'``) and /diagnostics (absolute) leave ``name`` as it is.
    """
    if name == DIAGNOSTICS or namespace in ('', '/'):
        return name
    return namespace.rstrip('/') + name


def relative(name: str) -> str:
    """
    Return the name a node creates its endpoint with: ``name`` without its leading slash.

    The constants above are the names in the root namespace, as the tools, the bags and the
    tests see them; the nodes use them relative, so a namespace (``--ros-args -r
    __ns:=/left``, launch's ``PushRosNamespace``) moves the whole cascade to ``/left/...``
    and two arms can run side by side. /diagnostics stays absolute, as diagnostic
    aggregators expect.
    """
    return name if name == DIAGNOSTICS else name.lstrip('/')
