"""
What a full ROS install uses: the launch file, the RViz config, package.xml.

On this venv there is no launch_ros: the launch file is then checked by reading it (its nodes
and parameter file); where launch_ros is installed it is also built.
"""
import ast
import importlib.util
from pathlib import Path
import xml.etree.ElementTree as ElementTree

import pytest
from sclerp_mpc_ros.core import params
from sclerp_mpc_ros.nodes import topics
from sclerp_mpc_ros.tools import bringup
import yaml

ROOT = Path(__file__).resolve().parent.parent
LAUNCH = ROOT / 'launch' / 'sclerp_mpc.launch.py'


def test_the_launch_file_starts_the_four_nodes_with_the_yaml():
    tree = ast.parse(LAUNCH.read_text(encoding='utf-8'))
    constants = {node.targets[0].id: ast.literal_eval(node.value) for node in tree.body
                 if isinstance(node, ast.Assign) and isinstance(node.targets[0], ast.Name)}
    assert constants['NODES'] == bringup.NODES and constants['PACKAGE'] == 'sclerp_mpc_ros'
    text = LAUNCH.read_text(encoding='utf-8')
    assert "'config', 'sclerp_mpc.yaml'" in text and 'parameters=[params_file]' in text
    assert "'ROS_AUTOMATIC_DISCOVERY_RANGE', default_value='LOCALHOST'" in text
    assert "DeclareLaunchArgument('namespace', default_value=''" in text
    assert "namespace=LaunchConfiguration('namespace')" in text
    setup = (ROOT / 'setup.py').read_text(encoding='utf-8')
    assert "glob('launch/*.launch.py')" in setup and "glob('rviz/*.rviz')" in setup
    share = params.default_config_path().parent.parent      # installed, else the source tree
    assert (share / 'launch' / LAUNCH.name).is_file() and (share / 'rviz').is_dir()


def test_the_launch_file_builds_where_launch_ros_exists():
    pytest.importorskip('launch_ros')
    spec = importlib.util.spec_from_file_location('sclerp_launch', LAUNCH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    description = module.generate_launch_description()
    from launch_ros.actions import Node
    nodes = [a for a in description.entities if isinstance(a, Node)]
    assert len(nodes) == 4


def test_the_rviz_config_shows_the_cascade_topics():
    config = yaml.safe_load((ROOT / 'rviz' / 'sclerp_mpc.rviz').read_text(encoding='utf-8'))
    manager = config['Visualization Manager']
    assert manager['Global Options']['Fixed Frame'] == 'panda_link0'
    shown = {d['Topic']['Value'] if 'Topic' in d else d.get('Description Topic', {}).get('Value')
             for d in manager['Displays']}
    assert {topics.ROBOT_DESCRIPTION, topics.PLANNED_PATH, topics.KEYPOINT_MARKERS,
            topics.DESIRED_POSE, topics.EE_POSE} <= shown


def test_package_xml_declares_what_the_code_imports():
    root = ElementTree.parse(ROOT / 'package.xml').getroot()
    assert root.get('format') == '3'
    depends = {e.text for e in root.iter('exec_depend')}
    for package in ('rclpy', 'ament_index_python', 'diagnostic_msgs', 'geometry_msgs',
                    'nav_msgs', 'sensor_msgs', 'std_msgs', 'std_srvs', 'trajectory_msgs',
                    'visualization_msgs', 'python3-rosbags-pip', 'pinocchio', 'action_msgs',
                    'sclerp_mpc_interfaces'):
        assert package in depends, package
    # no key that rosdep cannot resolve in any ROS 2 distribution
    assert 'example-robot-data' not in depends


def test_the_interface_package_is_an_interface_package_of_the_action():
    folder = ROOT / 'interfaces' / 'sclerp_mpc_interfaces'
    root = ElementTree.parse(folder / 'package.xml').getroot()
    assert root.get('format') == '3' and root.findtext('name') == 'sclerp_mpc_interfaces'
    assert root.findtext('member_of_group') == 'rosidl_interface_packages'
    assert root.find('export').findtext('build_type') == 'ament_cmake'
    assert '"action/FollowKeypoints.action"' in (folder / 'CMakeLists.txt').read_text()
    from sclerp_mpc_interfaces.action import FollowKeypoints   # built by make setup
    assert set(FollowKeypoints.Goal.get_fields_and_field_types()) == {'keypoints',
                                                                      'time_from_start'}
