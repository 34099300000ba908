"""``request_cpu_wakeup_latency``: the 1 kHz pair asks PM QoS for awake CPUs and holds it."""
import os
import subprocess
import sys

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


def test_the_request_writes_zero_microseconds_and_stays_open(tmp_path):
    device = tmp_path / 'cpu_dma_latency'
    device.write_bytes(b'\xff' * 4)
    subprocess.run([sys.executable, '-c', SCRIPT, str(device)], check=True, timeout=120)
    assert device.read_bytes() == (0).to_bytes(4, sys.byteorder, signed=True)


def test_only_the_real_time_pair_asks(tmp_path):
    device = tmp_path / 'cpu_dma_latency'
    assert FakePandaNode.REALTIME_PRIORITY > 0 and KinematicControllerNode.REALTIME_PRIORITY > 0
    assert base.request_cpu_wakeup_latency(MpcNode, str(device)) is None
    assert not device.exists() and base._cpu_latency_request == []


def test_a_missing_device_is_reported_not_raised(tmp_path):
    reason = base.request_cpu_wakeup_latency(FakePandaNode, str(tmp_path / 'none' / 'device'))
    assert reason.startswith('cannot keep the CPUs awake') and 'No such file' in reason
    assert base._cpu_latency_request == []


def test_a_refused_write_closes_the_device_and_is_reported():
    open_before = len(os.listdir('/proc/self/fd'))
    reason = base.request_cpu_wakeup_latency(FakePandaNode, '/dev/full')   # write: ENOSPC
    assert reason.startswith('cannot keep the CPUs awake') and 'No space left' in reason
    assert base._cpu_latency_request == [] and len(os.listdir('/proc/self/fd')) == open_before
