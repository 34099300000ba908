"""
``sclerp-mpc bringup``: process supervision with dummy children (no ROS node runs here).

A harness subprocess runs :func:`~sclerp_mpc_ros.tools.processes.supervise` (so real signals
reach it) over children that behave like nodes: one stops on SIGINT, one ignores SIGINT, one
exits 3 at once.
"""
from __future__ import annotations

import argparse
import json
import os
import queue
import re
import signal
import subprocess
import sys
import time

from conftest import ContextNode, read_lines, wait_for_line
import pytest
from sclerp_mpc_ros.core import params
from sclerp_mpc_ros.nodes import topics
from sclerp_mpc_ros.tools import bringup, common, processes
import yaml

POLITE = """import signal, sys, time
def stop(*_):
    print('polite got SIGINT', flush=True); sys.exit(0)
signal.signal(signal.SIGINT, stop)
print('ready', flush=True)
time.sleep(30)
"""
STUBBORN = """import signal, time
signal.signal(signal.SIGINT, signal.SIG_IGN)
print('ready', flush=True)
time.sleep(30)
"""
CRASH = "import sys; print('bad parameter', flush=True); sys.exit(3)"
HARNESS = """import json, sys
from sclerp_mpc_ros.tools.processes import supervise
sys.exit(supervise(json.loads(sys.argv[1]), grace=float(sys.argv[2]), term_grace=1.0,
                   **json.loads(sys.argv[3])))
"""


def _child(code: str) -> list[str]:
    return [sys.executable, '-c', code]


def _harness(ros_popen, commands: dict, grace: float = 0.5, **options):
    process = ros_popen([sys.executable, '-c', HARNESS, json.dumps(commands), str(grace),
                         json.dumps(options)], stdout=subprocess.PIPE, text=True)
    return process, read_lines(process)


def _rest(process, lines: queue.Queue, seen: list[str]) -> int:
    code = process.wait(timeout=15)
    while (line := lines.get(timeout=5)) is not None:
        seen.append(line)
    return code


def test_sigint_is_forwarded_death_reported_stubborn_terminated(ros_popen):
    commands = {'polite': _child(POLITE), 'stubborn': _child(STUBBORN),
                'crash': _child(CRASH)}
    process, lines = _harness(ros_popen, commands)
    seen: list[str] = []
    wait_for_line(lines, seen, r'^\[crash\] bad parameter$')
    report = wait_for_line(lines, seen, r'^\[bringup\] crash exited with code 3')
    assert 'still running' in report and 'polite' in report and 'stubborn' in report
    # the others keep running: both print 'ready' and are still alive
    wait_for_line(lines, seen, r'^\[polite\] ready$')
    wait_for_line(lines, seen, r'^\[stubborn\] ready$')
    time.sleep(0.2)
    assert process.poll() is None
    process.send_signal(signal.SIGINT)
    assert _rest(process, lines, seen) == 1, 'a node died: exit status 1'
    text = '\n'.join(seen)
    assert '[polite] polite got SIGINT' in text
    assert '[bringup] polite exited with code 0' in text
    assert re.search(r'\[bringup\] stubborn still running: sending SIGTERM', text)
    assert '[bringup] stubborn killed by SIGTERM' in text
    assert seen[-1] == '[bringup] all nodes stopped; exit status 1'


def test_clean_stop_by_sigterm_exits_143(ros_popen):
    process, lines = _harness(ros_popen, {'polite': _child(POLITE)}, grace=5.0)
    seen: list[str] = []
    wait_for_line(lines, seen, r'^\[polite\] ready$')
    process.send_signal(signal.SIGTERM)
    assert _rest(process, lines, seen) == 128 + signal.SIGTERM
    assert '[polite] polite got SIGINT' in seen, 'SIGTERM is forwarded as SIGINT first'
    assert not any('sending SIGTERM' in line for line in seen)


def test_children_die_with_a_killed_supervisor(ros_popen):
    process, lines = _harness(ros_popen, {'stubborn': _child(STUBBORN)})
    seen: list[str] = []
    line = wait_for_line(lines, seen, r'^\[bringup\] started stubborn \(pid \d+\)')
    pid = int(re.search(r'pid (\d+)', line).group(1))
    wait_for_line(lines, seen, r'^\[stubborn\] ready$')
    process.kill()
    process.wait(timeout=10)
    deadline = time.monotonic() + 5.0
    while time.monotonic() < deadline:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            break
        try:  # reaped by init; a zombie still answers kill(pid, 0)
            with open(f'/proc/{pid}/stat') as stat:
                if stat.read().split(')')[-1].split()[0] == 'Z':
                    break
        except FileNotFoundError:
            break
        time.sleep(0.05)
    else:
        os.kill(pid, signal.SIGKILL)
        pytest.fail('the child outlived its SIGKILL-ed supervisor')


def test_respawn_restarts_a_killed_node_and_gives_up_on_one_that_fails_at_once(ros_popen):
    process, lines = _harness(ros_popen, {'polite': _child(POLITE), 'crash': _child(CRASH)},
                              respawn=True, respawn_delay=0.2)
    seen: list[str] = []
    line = wait_for_line(lines, seen, r'^\[bringup\] started polite \(pid \d+\)')
    first = int(re.search(r'pid (\d+)', line).group(1))
    wait_for_line(lines, seen, r'^\[polite\] ready$')
    wait_for_line(lines, seen, r'^\[bringup\] crash exited with code 3 .*; not restarted: it '
                  r'exited 3 times in a row within 10 s of its start$')
    os.kill(first, signal.SIGKILL)
    wait_for_line(lines, seen, r'^\[bringup\] polite killed by SIGKILL .*restarting it in 0.2 s$')
    line = wait_for_line(lines, seen, r'^\[bringup\] restarted polite \(pid \d+\)')
    assert int(re.search(r'pid (\d+)', line).group(1)) != first
    later: list[str] = []   # the restarted node's own 'ready'
    wait_for_line(lines, later, r'^\[polite\] ready$')
    process.send_signal(signal.SIGINT)
    assert _rest(process, lines, later) == 1, 'a node died: exit status 1'
    text = '\n'.join(seen + later)
    assert text.count('[bringup] restarted crash') == 2      # started 3 times, then given up
    assert text.count('[crash] bad parameter') == 3
    assert '[polite] polite got SIGINT' in later and 'restarted' not in ''.join(later)


def test_exit_status_without_signals(capsys):
    ok = {'a': _child('pass'), 'b': _child('print("hello")')}
    assert processes.supervise(ok, install_signal_handlers=False) == 0
    out = capsys.readouterr().out
    assert '[b] hello' in out and '[bringup] b exited with code 0' in out
    failing = {'a': _child('pass'), 'b': _child('import sys; sys.exit(3)')}
    assert processes.supervise(failing, install_signal_handlers=False) == 1
    missing = {'a': ['/nonexistent/node_executable']}
    assert processes.supervise(missing, install_signal_handlers=False) == 1
    assert 'a failed to start' in capsys.readouterr().out


def test_cpu_plan_gives_the_1khz_pair_a_cpu_each(capsys):
    plan = bringup.cpu_plan(bringup.NODES, available=[0, 1, 2, 3])
    assert plan == {'kinematic_controller': {3}, 'fake_panda': {2}}   # the rest not pinned
    assert bringup.cpu_plan(bringup.NODES, available=[0, 1]) == {
        'kinematic_controller': {1}, 'fake_panda': {0}}
    assert bringup.cpu_plan(['kinematic_controller', 'mpc'], available=[0, 1]) == {
        'kinematic_controller': {1}}
    assert bringup.cpu_plan(bringup.NODES, available=[5]) == {}      # one CPU: not pinned
    assert bringup.cpu_plan(['fake_panda', 'mpc'], available=[0, 1]) == {}
    # the supervisor starts each child on its CPUs, the others where it runs itself
    cpus = sorted(os.sched_getaffinity(0))
    if len(cpus) < 2:
        pytest.skip('one CPU: nothing to pin')
    plan = bringup.cpu_plan(bringup.NODES)
    children = {name: _child('import os; print(sorted(os.sched_getaffinity(0)))')
                for name in ('kinematic_controller', 'fake_panda', 'mpc')}
    assert processes.supervise(children, install_signal_handlers=False, affinity=plan) == 0
    out = capsys.readouterr().out
    assert f'[kinematic_controller] {[cpus[-1]]}' in out
    assert f'[fake_panda] {[cpus[-2]]}' in out
    assert f'[mpc] {cpus}' in out


def test_effective_parameters_and_node_commands(tmp_path, monkeypatch):
    override = tmp_path / 'override.yaml'
    override.write_text('mpc:\n  ros__parameters:\n    control_horizon: 7\n')
    values = params.load_parameters([override])
    path = bringup.write_effective_parameters(values, tmp_path)
    document = yaml.safe_load(path.read_text())
    assert document['mpc']['ros__parameters']['control_horizon'] == 7
    assert params.load_parameters([path]) == values
    commands = bringup.node_commands(path)
    assert list(commands) == list(bringup.NODES)
    for argv in commands.values():
        assert argv[-3:] == ['--ros-args', '--params-file', str(path)]
    in_left = bringup.node_commands(path, ['mpc'], '/left')['mpc']
    assert in_left[-5:] == ['--ros-args', '--params-file', str(path), '-r', '__ns:=/left']
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'SUBNET')
    monkeypatch.delenv('RMW_IMPLEMENTATION', raising=False)
    env = processes.child_environment()
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'SUBNET', 'a user setting wins'
    assert env['RMW_IMPLEMENTATION'] == 'rmw_fastrtps_cpp'
    monkeypatch.delenv('ROS_AUTOMATIC_DISCOVERY_RANGE')
    assert processes.child_environment()['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'


def test_bad_parameters_exit_2(tmp_path, capsys):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('mpc:\n  ros__parameters:\n    control_horizon: -1\n')
    assert bringup.main(['--params', str(bad)]) == 2
    assert 'control_horizon' in capsys.readouterr().err


def test_namespaces_are_checked_as_ros_checks_them(capsys):
    assert [common.ros_namespace(text) for text in ('left', '/left', '/robot1/left', '/')] == \
        ['/left', '/left', '/robot1/left', '']
    assert topics.in_namespace(topics.JOINT_STATES, '/left') == '/left/joint_states'
    assert topics.in_namespace(topics.DIAGNOSTICS, '/left') == topics.DIAGNOSTICS
    assert topics.in_namespace(topics.PATH, '') == topics.PATH
    for bad in ('/a//b', '/left/', '/1x', 'le ft'):
        with pytest.raises(argparse.ArgumentTypeError):
            common.ros_namespace(bad)
        assert bringup.main(['--namespace', bad]) == 2        # argparse: nothing started
        assert 'namespace' in capsys.readouterr().err


# ------------------------------------------------------------------- send-keypoints
KEYPOINT_FILE = """frame_id: panda_link0
keypoints:
  - {position: [0.40, 0.0, 0.40], orientation: [1.0, 0.0, 0.0, 0.0], duration: 1.0}
  - {position: [0.45, 0.1, 0.40], orientation: [1.0, 0.0, 0.0, 0.0]}
"""
PATH_SAMPLES = 56  # 55 * 0.009 s = 0.495 s


class PlannerStub(ContextNode):
    """
    Stand in for the planner, the MPC and the arm, in a private Context.

    The TCP (and the MPC's desired pose) sits on the goal from the start and an old path is
    latched; the planner's status says READY (latched). A keypoint request is answered, by
    its stamp, with a new path and PLANNED, or (``refuse``) with REFUSED; the first
    ``ignore`` requests are not answered at all (a lost message).
    """

    def __init__(self, goal=(0.45, 0.1, 0.40), refuse=False, ignore=0) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import Pose, PoseArray, PoseStamped
        from rclpy.executors import SingleThreadedExecutor

        from sclerp_mpc_ros.nodes import topics
        from sclerp_mpc_ros.nodes.conversions import stamp_ns
        from sclerp_mpc_ros.nodes.diagnostics import ERROR, OK, status_array
        super().__init__('planner_stub')
        self.requests: list = []
        self.received_at: list[float] = []   # time.monotonic() of each request
        status = self.node.create_publisher(DiagnosticArray, topics.PLANNER_STATUS,
                                            topics.LATCHED_STATUS_QOS)

        def say(level, code, **values):
            status.publish(status_array('keypoint_planner', level, code,
                                        {topics.PLANNER_READY: True, **values},
                                        self.node.get_clock().now().to_msg()))
        say(OK, 'READY')
        self.path_sent_at: float | None = None
        self.path = self.node.create_publisher(PoseArray, topics.PATH, topics.LATCHED_QOS)
        self.ee = self.node.create_publisher(PoseStamped, topics.EE_POSE, topics.CONTROL_QOS)
        self.desired = self.node.create_publisher(PoseStamped, topics.DESIRED_POSE,
                                                  topics.CONTROL_QOS)
        old = PoseArray()
        old.header.stamp.sec = 1  # long ago: not the answer to a request
        old.poses = [Pose() for _ in range(3)]
        self.path.publish(old)
        self.pose = PoseStamped()
        self.pose.pose.position.x, self.pose.pose.position.y, self.pose.pose.position.z = goal
        self.pose.pose.orientation.x = 1.0
        self.pose.pose.orientation.w = 0.0

        def on_request(message):
            self.requests.append(message)
            self.received_at.append(time.monotonic())
            request = {topics.PLANNER_REQUEST: stamp_ns(message.header.stamp)}
            if len(self.requests) <= ignore:
                return
            if refuse:
                say(ERROR, 'REFUSED', detail='keypoint 1: panda_joint4 below its range',
                    **request)
                return
            answer = PoseArray()
            answer.header.frame_id = message.header.frame_id
            answer.header.stamp = self.node.get_clock().now().to_msg()
            answer.poses = [message.poses[-1]] * PATH_SAMPLES
            self.path.publish(answer)
            self.path_sent_at = time.monotonic()
            say(OK, 'PLANNED', duration=0.495, **request)
        self.node.create_subscription(PoseArray, topics.KEYPOINTS, on_request,
                                      topics.EVENT_QOS)
        self.node.create_timer(0.005, lambda: self.ee.publish(self.pose))
        self.node.create_timer(0.009, lambda: self.desired.publish(self.pose))
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.start(self._spin)

    def _spin(self) -> None:
        while not self._stop.is_set():
            self.executor.spin_once(timeout_sec=0.05)


@pytest.fixture
def planner_stub():
    stub = PlannerStub()
    yield stub
    stub.close()


def _send(ros_popen, *args):
    from conftest import python_module
    return ros_popen(python_module('sclerp_mpc_ros.tools.send_keypoints', *args),
                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


@pytest.mark.ros
def test_send_keypoints_waits_for_the_new_path_and_the_goal(tmp_path, ros_popen,
                                                            planner_stub):
    keypoints = tmp_path / 'keypoints.yaml'
    keypoints.write_text(KEYPOINT_FILE)
    process = _send(ros_popen, keypoints, '--wait', '--timeout', '20')
    out, err = process.communicate(timeout=30)
    ended = time.monotonic()
    assert process.returncode == 0, (out, err)
    assert 'durations of keypoints [0] are not sent' in err
    assert 'sent 2 keypoints in panda_link0' in out and 'reached:' in out
    (request,) = planner_stub.requests
    assert request.header.frame_id == 'panda_link0'
    last = request.poses[-1]
    assert (last.position.x, last.position.y, last.position.z) == pytest.approx(
        (0.45, 0.1, 0.40))
    assert (last.orientation.x, last.orientation.w) == pytest.approx((1.0, 0.0))
    # on the goal from the start, but reached only after the new path's duration + 0.2 s
    assert ended - planner_stub.path_sent_at >= (PATH_SAMPLES - 1) * 0.009 + 0.2


@pytest.mark.ros
def test_send_keypoints_resends_an_unanswered_request_ever_less_often(tmp_path, ros_popen):
    from sclerp_mpc_ros.tools.send_keypoints import RESEND_S
    keypoints = tmp_path / 'keypoints.yaml'
    keypoints.write_text(KEYPOINT_FILE)
    stub = PlannerStub(ignore=2)
    try:
        process = _send(ros_popen, keypoints, '--timeout', '30')
        out, err = process.communicate(timeout=40)
    finally:
        stub.close()
    assert process.returncode == 0, (out, err)
    assert 'planned: 0.495 s' in out
    first, second, third = stub.requests   # the same request three times: the same stamp
    assert first.header.stamp == second.header.stamp == third.header.stamp
    # sent again after 2 s, then after 4 s (twice the wait before): a sender can be late,
    # never early, so only the second wait's lower bound is checked (0.5 s for the reception)
    assert stub.received_at[2] - stub.received_at[1] >= 2.0 * RESEND_S - 0.5


@pytest.mark.ros
def test_send_keypoints_reports_a_refusal(tmp_path, ros_popen):
    keypoints = tmp_path / 'keypoints.yaml'
    keypoints.write_text(KEYPOINT_FILE)
    stub = PlannerStub(refuse=True)
    try:
        process = _send(ros_popen, keypoints, '--wait', '--timeout', '20')
        _, err = process.communicate(timeout=30)
    finally:
        stub.close()
    assert process.returncode == 3
    assert 'refused the keypoints: keypoint 1: panda_joint4 below its range' in err
    assert len(stub.requests) == 1


@pytest.mark.ros
def test_send_keypoints_without_planner_times_out(tmp_path, ros_popen):
    keypoints = tmp_path / 'keypoints.yaml'
    keypoints.write_text(KEYPOINT_FILE)
    began = time.monotonic()
    process = _send(ros_popen, keypoints, '--timeout', '1')
    _, err = process.communicate(timeout=20)
    assert process.returncode == 1
    assert 'no subscriber on /sclerp/keypoints' in err
    assert time.monotonic() - began < 10


def test_send_keypoints_rejects_bad_files(tmp_path, capsys):
    from sclerp_mpc_ros.tools import send_keypoints
    bad = tmp_path / 'bad.yaml'
    bad.write_text('frame_id: world\nkeypoints:\n  - {position: [0, 0, 0], '
                   'orientation: [0, 0, 0, 1]}\n')
    assert send_keypoints.main([str(bad)]) == 2
    assert 'base frame' in capsys.readouterr().err
    bad.write_text('frame_id: panda_link0\nkeypoints:\n  - {position: [0, 0], '
                   'orientation: [0, 0, 0, 1]}\n')
    assert send_keypoints.main([str(bad)]) == 2
    bad.write_text('frame_id: panda_link0\nkeypoints: []\n')
    assert send_keypoints.main([str(bad)]) == 2
    assert 'no keypoints' in capsys.readouterr().err
    assert send_keypoints.main([str(tmp_path / 'missing.yaml')]) == 2
