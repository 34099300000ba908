# sclerp_mpc_ros parameters, one file for the four nodes and `sclerp-mpc simulate`.
# Vectors are [vx, vy, vz, wx, wy, wz] (base frame, m/s and rad/s and their derivatives).
# Limits are per-axis box bounds: the Franka Panda magnitude limits divided by sqrt(3)
# (rounded down), which guarantees |v| <= 1.7 m/s, |w| <= 2.5 rad/s, and so on.
# Joint limits (joint_position_min/max, joint_velocity/acceleration/jerk_limit) are per joint
# of joint_names: the Panda's manufacturer values (core/joint_limits.py PANDA_JOINT_LIMITS);
# config/robots/fr3.yaml sets those of an FR3.

keypoint_planner:
  ros__parameters:
    base_frame: panda_link0  # frame of keypoints, path and poses
    sample_period: 0.009  # path sample period [s], equal to mpc.period
    nominal_linear_speed: 0.5  # TCP speed [m/s] that times a keypoint segment without a duration
    nominal_angular_speed: 1.0  # rotation speed [rad/s] that times a segment without a duration
    blend_position: 0.005  # corner blend tolerance [m]: the TCP passes a keypoint within it (0 with blend_angle 0: stop exactly at each keypoint)
    blend_angle: 0.02  # corner blend tolerance [rad]
    timing: nominal  # segments without a duration: nominal speeds (slowed where the limits need it) or fastest (time-optimal)
    infeasible_durations: stretch  # a duration the joint/Cartesian limits cannot meet: stretch (warning) or refuse
    screw_choice: feasible  # short screw infeasible, long one feasible: feasible takes the long one (warning), short refuses
    velocity_margin: 0.95  # fraction of the shaped joint and Cartesian velocity limits the timing uses
    acceleration_margin: 0.88  # fraction of the shaped joint and Cartesian acceleration limits the timing uses
    joint_margin: 0.03  # distance the planned joint path keeps from every joint limit [rad]
    max_keypoints: 1000  # largest number of keypoints in one request (more are refused)
    workspace_box: [-0.95, -0.95, 0.05, 0.95, 0.95, 1.3]  # box [x_min, y_min, z_min, x_max, y_max, z_max] in the base frame [m] that every path sample of the TCP must stay inside (z_min: above the table)
    keep_out_boxes: []  # boxes [x_min, y_min, z_min, x_max, y_max, z_max, ...] in the base frame [m], 6 numbers a box, that no keypoint, path sample of the TCP or link may enter (empty: none)
    table_height: 0.0  # top of the table, z in the base frame [m] (0: the plane the arm stands on): no link but panda_link0 and panda_link1 may reach below it
    replan_fraction: 0.5  # after planning, a desired pose that moved farther than this fraction of max_start_gap from the start used is planned from again
    max_replans: 2  # most re-plans of one request from a newer desired pose (0: none); a start still farther than max_start_gap after them is refused
    # copies of the mpc's bounds and of the controller's robot model, joint limits, hold_safe_acceleration and redundancy parameters: must be equal
    max_start_gap: [0.1, 0.4]
    twist_limit: [0.9814, 0.9814, 0.9814, 1.4433, 1.4433, 1.4433]
    acceleration_limit: [7.5055, 7.5055, 7.5055, 14.4337, 14.4337, 14.4337]
    jerk_limit: [3752.7767, 3752.7767, 3752.7767, 7216.8783, 7216.8783, 7216.8783]
    robot_description_file: ''
    joint_names: [panda_joint1, panda_joint2, panda_joint3, panda_joint4, panda_joint5, panda_joint6, panda_joint7]
    joint_position_min: [-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973]
    joint_position_max: [2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973]
    joint_velocity_limit: [2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61]
    joint_acceleration_limit: [15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0]
    joint_jerk_limit: [7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0]
    hold_safe_acceleration: true
    tcp_frame: panda_hand_tcp
    null_space_gain: 1.0  # null-space joint motion per unit of the path joint motion [rad/rad] (joint-limit avoidance and posture pull; 0: off)
    joint_limit_band: 0.4  # distance inside each joint limit where the avoidance acts [rad]
    posture_weight: 0.1  # weight of the pull toward rest_posture
    rest_posture: [0.0, -0.7853981633974483, 0.0, -2.356194490192345, 0.0, 1.5707963267948966, 0.7853981633974483]  # rest posture of the null-space pull [rad]
    use_sim_time: false  # take the time from /clock (declared by rclpy itself)

mpc:
  ros__parameters:
    base_frame: panda_link0  # frame of twists and poses
    period: 0.009  # MPC period [s]
    control_horizon: 10  # nc, control moves
    prediction_horizon: 50  # np, predicted steps (>= nc)
    twist_limit: [0.9814, 0.9814, 0.9814, 1.4433, 1.4433, 1.4433]  # per-axis |twist| bound [vx vy vz wx wy wz] in m/s, rad/s (default: Panda magnitude limit / sqrt(3))
    acceleration_limit: [7.5055, 7.5055, 7.5055, 14.4337, 14.4337, 14.4337]  # per-axis |acceleration| bound in m/s^2, rad/s^2 (magnitude / sqrt(3))
    jerk_limit: [3752.7767, 3752.7767, 3752.7767, 7216.8783, 7216.8783, 7216.8783]  # per-axis |jerk| bound in m/s^3, rad/s^3 (magnitude / sqrt(3))
    twist_weight: [30.0, 30.0, 30.0, 30.0, 30.0, 30.0]  # Q: weight of twist tracking (eq:cost)
    pose_weight: [10000.0, 10000.0, 10000.0, 10000.0, 10000.0, 10000.0]  # weight of the pose-correction term (pose error to the path)
    jerk_rate_weight: [1.0e-05, 1.0e-05, 1.0e-05, 1.0e-05, 1.0e-05, 1.0e-05]  # R: weight of the jerk increments
    solver: daqp  # QP solver
    move_blocking: true  # spread the control_horizon jerk changes over the prediction horizon (false: the first control_horizon steps, as in the paper)
    time_budget: 0.005  # QP solve time [s] over which the mpc node brakes instead (simulate ignores it)
    arm_tolerance: [0.005, 0.02]  # [position m, angle rad]: the TCP at rest farther than this from a desired pose at rest for 0.5 s aborts the path and re-seeds the desired pose on the TCP (TRACKING_LOST)
    arm_lag_tolerance: [0.1, 0.5]  # [position m, angle rad]: the same for the TCP farther than this from the moving desired pose for 3 samples
    arm_timeout: 1.0  # no measured TCP pose for this long [s] aborts the path and stops the steps until one comes (ARM_SILENT)
    max_start_gap: [0.1, 0.4]  # [position m, angle rad]: a new path whose first pose is farther than this from the mpc's desired pose (planned from a stale one) is refused; nearer, it is spliced onto it
    start_blend: 3.0  # a spliced path joins the planned one after this many start gaps of progress (in units of max_start_gap; >= 2: it never runs back)
    use_sim_time: false  # take the time from /clock (declared by rclpy itself)

kinematic_controller:
  ros__parameters:
    base_frame: panda_link0  # frame of poses
    period: 0.001  # control period [s]
    gain: 50.0  # K of eq:inner_control_law [1/s]
    robot_description_file: ''  # path of the arm's URDF (empty: the Panda of example-robot-data); published on /robot_description by the kinematic_controller
    joint_names: [panda_joint1, panda_joint2, panda_joint3, panda_joint4, panda_joint5, panda_joint6, panda_joint7]  # the seven revolute arm joints of the URDF, base to tip, in the order of q and of the joint vectors (other joints, e.g. fingers, are locked)
    joint_position_min: [-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973]  # lower joint position limits [rad], per joint of joint_names (default: the Panda's manufacturer values), each < joint_position_max
    joint_position_max: [2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973]  # upper joint position limits [rad], per joint
    joint_velocity_limit: [2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61]  # bound on |joint velocity| [rad/s], per joint (the shaper keeps a margin inside it)
    joint_acceleration_limit: [15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0]  # bound on |joint acceleration| [rad/s^2], per joint
    joint_jerk_limit: [7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0]  # bound on |joint jerk| [rad/s^3], per joint
    hold_safe_acceleration: true  # shape the commands within joint accelerations of at most joint_jerk_limit x period (half the Panda's limits at 1 kHz), so that the arm holding a command when the next is lost stays inside its jerk limit (false: the full limits, faster where the joint accelerations bind; for a link that loses no command)
    tcp_frame: panda_hand_tcp  # controlled frame of the URDF
    feedforward: true  # add the desired twist as feed-forward
    tracking_tolerance: 0.0025  # |vec8(e)| above which, for 20 periods, the status is TRACKING_ERROR (about half the position error [m] plus half the angle [rad])
    engage_tolerance: [0.01, 0.05]  # [position m, angle rad]: a desired pose farther than this from the TCP is not taken up (DESIRED_POSE_FAR: brake; the mpc re-seeds)
    joint_jump_tolerance: 0.01  # joint-state positions farther than this [rad] from the last state moved by its velocity are refused (POSITION_JUMP)
    command_type: joint_state  # joint velocity command message: joint_state (sensor_msgs/JointState, stamped with the joint state it answers) or float64_multi_array (std_msgs/Float64MultiArray in joint order, for ros2_control's JointGroupVelocityController)
    command_topic: joint_velocity_command  # topic of the joint velocity commands (relative: in the node namespace; e.g. /forward_velocity_controller/commands)
    ee_pose_period: 0.01  # period of /sclerp/ee_pose [s] (at most one per joint state; the arm metrics use /joint_states)
    null_space_gain: 1.0  # null-space joint motion per unit of the path joint motion [rad/rad] (joint-limit avoidance and posture pull; 0: off)
    joint_limit_band: 0.4  # distance inside each joint limit where the avoidance acts [rad]
    posture_weight: 0.1  # weight of the pull toward rest_posture
    rest_posture: [0.0, -0.7853981633974483, 0.0, -2.356194490192345, 0.0, 1.5707963267948966, 0.7853981633974483]  # rest posture of the null-space pull [rad]
    use_sim_time: false  # take the time from /clock (declared by rclpy itself)

fake_panda:
  ros__parameters:
    period: 0.001  # integration period [s]
    initial_positions: [0.0, -0.7853981633974483, 0.0, -2.356194490192345, 0.0, 1.5707963267948966, 0.7853981633974483]  # joint positions at start [rad], inside the joint position limits
    reflex: false  # stop like the real arm when a limit is violated
    joint_names: [panda_joint1, panda_joint2, panda_joint3, panda_joint4, panda_joint5, panda_joint6, panda_joint7]  # names of the joints in /joint_states and in the commands: kinematic_controller.joint_names
    joint_position_min: [-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973]  # kinematic_controller.joint_position_min
    joint_position_max: [2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973]  # kinematic_controller.joint_position_max
    joint_velocity_limit: [2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61]  # kinematic_controller.joint_velocity_limit
    joint_acceleration_limit: [15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0]  # kinematic_controller.joint_acceleration_limit
    joint_jerk_limit: [7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0]  # kinematic_controller.joint_jerk_limit
    command_type: joint_state  # joint velocity command message: joint_state (sensor_msgs/JointState, stamped with the joint state it answers) or float64_multi_array (std_msgs/Float64MultiArray in joint order, for ros2_control's JointGroupVelocityController)
    command_topic: joint_velocity_command  # topic of the joint velocity commands (relative: in the node namespace; e.g. /forward_velocity_controller/commands)
    use_sim_time: false  # take the time from /clock (declared by rclpy itself)
