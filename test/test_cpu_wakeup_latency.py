"""``request_cpu_wakeup_latency``: asked for, the 1 kHz pair holds PM QoS awake CPUs."""
import os
import subprocess
import sys

import pytest
from sclerp_mpc_ros.nodes import base
from sclerp_mpc_ros.nodes.fake_panda import FakePandaNode
from sclerp_mpc_ros.nodes.kinematic_controller import KinematicControllerNode
from sclerp_mpc_ros.nodes.mpc import MpcNode

# Its own interpreter: the request is held by a module-level descriptor for the process's life.
SCRIPT = """
import os, sys
from sclerp_mpc_ros.nodes import base
from sclerp_mpc_ros.nodes.kinematic_controller import KinematicControllerNode
device = sys.argv[1]
assert base.request_cpu_wakeup_latency(KinematicControllerNode, device) is None
assert base.request_cpu_wakeup_latency(KinematicControllerNode, device) is None  # held once
descriptor, = base._cpu_latency_request
assert os.readlink(f'/proc/self/fd/{descriptor}') == os.path.realpath(device)  # still open
"""


@pytest.fixture
def asked(monkeypatch):
    monkeypatch.setenv(base.AWAKE_CPUS_VARIABLE, '1')


def _device(tmp_path):
    device = tmp_path / 'cpu_dma_latency'
    device.write_bytes(b'\xff' * 4)
    return device


def test_asked_for_the_request_writes_zero_microseconds_and_stays_open(tmp_path):
    device = _device(tmp_path)
    env = {**os.environ, base.AWAKE_CPUS_VARIABLE: '1'}
    subprocess.run([sys.executable, '-c', SCRIPT, str(device)], check=True, timeout=120,
                   env=env)
    assert device.read_bytes() == (0).to_bytes(4, sys.byteorder, signed=True)


@pytest.mark.parametrize('value', [None, '0'])
def test_not_asked_for_nothing_is_written(tmp_path, monkeypatch, value):
    if value is None:
        monkeypatch.delenv(base.AWAKE_CPUS_VARIABLE, raising=False)
    else:
        monkeypatch.setenv(base.AWAKE_CPUS_VARIABLE, value)
    device = _device(tmp_path)
    assert base.request_cpu_wakeup_latency(FakePandaNode, str(device)) is None
    assert device.read_bytes() == b'\xff' * 4 and base._cpu_latency_request == []


def test_another_value_is_reported_and_changes_nothing(tmp_path, monkeypatch):
    monkeypatch.setenv(base.AWAKE_CPUS_VARIABLE, 'yes')
    device = _device(tmp_path)
    reason = base.request_cpu_wakeup_latency(FakePandaNode, str(device))
    assert reason.startswith(f'{base.AWAKE_CPUS_VARIABLE} must be 0 or 1') and "'yes'" in reason
    assert device.read_bytes() == b'\xff' * 4 and base._cpu_latency_request == []


def test_only_the_real_time_pair_asks(tmp_path, asked):
    device = _device(tmp_path)
    assert FakePandaNode.KEEPS_CPUS_AWAKE and KinematicControllerNode.KEEPS_CPUS_AWAKE
    assert MpcNode.REALTIME_PRIORITY > 0, 'the MPC runs at SCHED_FIFO but has no 1 kHz loop'
    assert base.request_cpu_wakeup_latency(MpcNode, str(device)) is None
    assert device.read_bytes() == b'\xff' * 4 and base._cpu_latency_request == []


def test_a_missing_device_is_reported_not_raised(tmp_path, asked):
    reason = base.request_cpu_wakeup_latency(FakePandaNode, str(tmp_path / 'none' / 'device'))
    assert reason.startswith('cannot keep the CPUs awake') and 'No such file' in reason
    assert base._cpu_latency_request == []


def test_a_refused_write_closes_the_device_and_is_reported(asked):
    open_before = len(os.listdir('/proc/self/fd'))
    reason = base.request_cpu_wakeup_latency(FakePandaNode, '/dev/full')   # write: ENOSPC
    assert reason.startswith('cannot keep the CPUs awake') and 'No space left' in reason
    assert base._cpu_latency_request == [] and len(os.listdir('/proc/self/fd')) == open_before
