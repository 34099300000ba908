<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>sclerp_mpc_ros</name>
  <version>0.1.0</version>
  <description>
    Screw-linear interpolation through keypoints, a jerk-bounded dual-quaternion MPC on the
    end-effector twist and a 1 kHz kinematic controller for the Franka Emika Panda.
  </description>
  <maintainer email="dev@sclerp-mpc.invalid">sclerp_mpc_ros developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>action_msgs</exec_depend>
  <!-- the FollowKeypoints action: interfaces/sclerp_mpc_interfaces, in this repository -->
  <exec_depend>sclerp_mpc_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>pinocchio</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <!-- No rosdep keys for these (rosdep install would abort on them): pip install
       example-robot-data daqp osqp toppra ruckig numba, pinned in requirements/requirements.txt,
       which `make setup` installs. On a ROS install the URDF is also found in the ROS
       package example-robot-data through AMENT_PREFIX_PATH. -->

  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
