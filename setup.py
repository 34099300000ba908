"""ament_python set-up of sclerp_mpc_ros (colcon on a ROS install, pip in the local venv)."""
from glob import glob

from setuptools import find_packages, setup

package_name = 'sclerp_mpc_ros'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'bench']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml') + glob('config/*.xml')),
        ('share/' + package_name + '/config/motions', glob('config/motions/*.yaml')),
        ('share/' + package_name + '/config/robots', glob('config/robots/*.yaml')),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
        ('share/' + package_name + '/rviz', glob('rviz/*.rviz')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='sclerp_mpc_ros developers',
    maintainer_email='dev@sclerp-mpc.invalid',
    description='ScLERP keypoint planner, jerk-bounded twist MPC and Panda kinematic control.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'keypoint_planner = sclerp_mpc_ros.nodes.keypoint_planner:main',
            'mpc = sclerp_mpc_ros.nodes.mpc:main',
            'kinematic_controller = sclerp_mpc_ros.nodes.kinematic_controller:main',
            'fake_panda = sclerp_mpc_ros.nodes.fake_panda:main',
            'sclerp-mpc = sclerp_mpc_ros.tools.cli:main',
        ],
    },
)
