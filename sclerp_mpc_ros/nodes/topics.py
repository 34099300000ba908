"""
Topic names and QoS profiles of the cascade: the one place the nodes and tools take them from.

Control streams (twist, desired trajectory, joint commands, joint states) are best effort with
a history of one: a late subscriber gets the newest sample, never a queue of old commands.
The path and the planner's status are reliable and transient local, so a node that starts
late still receives the last path, and a client learns whether the planner is ready.
"""
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

KEYPOINTS = '/sclerp/keypoints'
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

CONTROL_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                         reliability=ReliabilityPolicy.BEST_EFFORT,
                         durability=DurabilityPolicy.VOLATILE)
"""Newest sample only; a lost sample is replaced by the next one within a period."""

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

# Every topic, its type and the QoS its publisher offers (used by the recorder and tests).
TOPIC_TYPES = {
    KEYPOINTS: ('geometry_msgs/msg/PoseArray', EVENT_QOS),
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
}
