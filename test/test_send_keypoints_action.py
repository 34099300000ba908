"""
``sclerp-mpc send-keypoints --action`` against the four nodes as processes, over DDS.

The planner spins the executor it runs with (rclpy's EventsExecutor): the goal succeeds with
feedback printed (exit 0), a keypoint out of reach is rejected with the reason (exit 3).
"""
import subprocess

from conftest import python_module
from sclerp_mpc_ros.core import params
from sclerp_mpc_ros.tools.bringup import node_commands


def test_send_keypoints_action_against_the_nodes_as_processes(ros_popen, tmp_path):
    commands = node_commands(params.default_config_path())
    logs = {}
    for name in ('fake_panda', 'kinematic_controller', 'mpc', 'keypoint_planner'):
        logs[name] = tmp_path / f'{name}.log'
        with logs[name].open('w') as log:
            ros_popen(commands[name], stdout=log, stderr=subprocess.STDOUT)
    good = tmp_path / 'good.yaml'
    good.write_text('frame_id: panda_link0\nkeypoints:\n'
                    '  - {position: [0.35, 0.05, 0.45], orientation: [1, 0, 0, 0], '
                    'duration: 1.5}\n')
    far = tmp_path / 'far.yaml'
    far.write_text('frame_id: panda_link0\nkeypoints:\n'
                   '  - {position: [1.5, 0.0, 0.4], orientation: [1, 0, 0, 0]}\n')
    cli = python_module('sclerp_mpc_ros.tools.cli', 'send-keypoints', '--action')
    run = ros_popen([*cli, '--timeout', '60', str(good)], stdout=subprocess.PIPE,
                    stderr=subprocess.PIPE, text=True)
    out, err = run.communicate(timeout=120)
    assert run.returncode == 0, out + err + logs['keypoint_planner'].read_text()
    assert 'accepted' in out and 'feedback: 100.0 % SETTLING' in out and 'reached:' in out
    run = ros_popen([*cli, '--timeout', '20', str(far)], stdout=subprocess.PIPE,
                    stderr=subprocess.PIPE, text=True)
    out, err = run.communicate(timeout=60)
    assert run.returncode == 3, out + err
    assert 'the planner rejected the goal:' in err and 'no reason received' not in err
