"""
The four nodes of the cascade: ``ros2 launch sclerp_mpc_ros sclerp_mpc.launch.py``.

Arguments: ``[params_file:=FILE] [fake_arm:=false] [namespace:=NS]``. The nodes take the
installed ``config/sclerp_mpc.yaml`` (or ``params_file``), as ``sclerp-mpc bringup`` starts
them in a venv. DDS discovery stays on this
machine unless ``ROS_AUTOMATIC_DISCOVERY_RANGE`` is set already (e.g. SUBNET). With
``fake_arm:=false`` the fake_panda is not started: a real arm (ros2_control, see docs/nodes.md)
publishes /joint_states and takes the commands. ``namespace`` (or an enclosing
``PushRosNamespace``) moves the whole cascade: the nodes use relative topic names, so
``namespace:=left`` gives /left/sclerp/path, /left/joint_states, ...
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, SetEnvironmentVariable
from launch.conditions import IfCondition
from launch.substitutions import EnvironmentVariable, LaunchConfiguration
from launch_ros.actions import Node

PACKAGE = 'sclerp_mpc_ros'
NODES = ('fake_panda', 'kinematic_controller', 'mpc', 'keypoint_planner')


def generate_launch_description() -> LaunchDescription:
    """Return the four nodes, their parameter file and the DDS default."""
    default = os.path.join(get_package_share_directory(PACKAGE), 'config', 'sclerp_mpc.yaml')
    params_file = LaunchConfiguration('params_file')
    actions = [
        DeclareLaunchArgument('params_file', default_value=default,
                              description='ROS parameter file of the four nodes'),
        DeclareLaunchArgument('fake_arm', default_value='true',
                              description='start fake_panda (false: a real arm)'),
        DeclareLaunchArgument('namespace', default_value='',
                              description='namespace of the four nodes and their topics'),
        SetEnvironmentVariable('ROS_AUTOMATIC_DISCOVERY_RANGE', EnvironmentVariable(
            'ROS_AUTOMATIC_DISCOVERY_RANGE', default_value='LOCALHOST')),
    ]
    for name in NODES:
        condition = IfCondition(LaunchConfiguration('fake_arm')) if name == 'fake_panda' else None
        actions.append(Node(package=PACKAGE, executable=name, name=name, output='screen',
                            namespace=LaunchConfiguration('namespace'),
                            parameters=[params_file], condition=condition))
    return LaunchDescription(actions)
