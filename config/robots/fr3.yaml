# A Franka Research 3 (FR3) instead of the Panda: a parameter file over the installed one,
# e.g. `sclerp-mpc simulate KEYPOINTS --params config/robots/fr3.yaml --params my_urdf.yaml`.
# The `/**` section reaches every node that has the parameter (the planner and the fake arm
# hold copies of the controller's robot model and joint limits; they must agree).
#
# robot_description_file is yours to set (the default, empty, is the Panda's URDF, which has
# no fr3_* joints): an FR3 URDF comes from Franka's franka_description package, e.g.
#   xacro .../franka_description/robots/fr3/fr3.urdf.xacro > .../urdf/fr3.urdf   (with the
#   hand, for fr3_hand_tcp), and the planner's collision model wants an SRDF ../srdf/fr3.srdf
#   beside urdf/fr3.urdf (the disabled collision pairs, e.g. from franka_fr3_moveit_config).
#
# Joint limits: Franka's FCI documentation, "Control Interface Specification and Robot Limits",
# section "Limits for Franka Research 3 (FR3)", joint-space limits (q_min, q_max, dq_max,
# ddq_max, dddq_max):
#   https://frankarobotics.github.io/docs/robot_specifications.html
#   (source: github.com/frankarobotics/docs, source/control-parameters-joint-fr3.csv)
# Not modelled: the FR3's position-based velocity limits (lower speeds near a position limit,
# same page); the shaper brakes each joint before its position limit at the acceleration
# limit instead. The mpc's Cartesian bounds stay the defaults: Franka's Cartesian limits bind
# its Cartesian interfaces, and this package commands joint velocities.
/**:
  ros__parameters:
    # robot_description_file: /path/to/fr3.urdf
    joint_names: [fr3_joint1, fr3_joint2, fr3_joint3, fr3_joint4, fr3_joint5, fr3_joint6, fr3_joint7]
    base_frame: fr3_link0
    tcp_frame: fr3_hand_tcp
    joint_position_min: [-2.9007, -1.8361, -2.9007, -3.0770, -2.8763, 0.4398, -3.0508]
    joint_position_max: [2.9007, 1.8361, 2.9007, -0.1169, 2.8763, 4.6216, 3.0508]
    joint_velocity_limit: [2.62, 2.62, 2.62, 2.62, 5.26, 4.18, 5.26]
    joint_acceleration_limit: [10.0, 10.0, 10.0, 10.0, 10.0, 10.0, 10.0]
    joint_jerk_limit: [5000.0, 5000.0, 5000.0, 5000.0, 5000.0, 5000.0, 5000.0]
