"""
A node's DDS reception threads above its own work: the planner's at ``SCHED_FIFO`` 2.

The planner plans at the normal priority; the threads that take its samples in (and, as
shared-memory listeners, must wake within Fast DDS's health check) do not wait for it.
Checked in a planner process of its own, thread by thread (``/proc/<pid>/task``).
"""
import os
import signal
import subprocess
import sys
import time

from conftest import may_use_fifo, thread_scheduling
import pytest
from sclerp_mpc_ros import scheduling
from sclerp_mpc_ros.nodes import base
from sclerp_mpc_ros.nodes.fake_panda import FakePandaNode
from sclerp_mpc_ros.nodes.keypoint_planner import KeypointPlannerNode
from sclerp_mpc_ros.nodes.kinematic_controller import KinematicControllerNode
from sclerp_mpc_ros.nodes.mpc import MpcNode
from sclerp_mpc_ros.tools import record

NORMAL = (os.SCHED_OTHER, 0)
PLANNER = ('import sys; from sclerp_mpc_ros.nodes.keypoint_planner import main; '
           'sys.exit(main())')


def test_the_planners_reception_threads_sit_below_the_mpc_and_above_the_normal():
    assert getattr(KeypointPlannerNode, 'REALTIME_PRIORITY', 0) == 0, 'planning stays normal'
    assert 0 < KeypointPlannerNode.RECEPTION_PRIORITY < MpcNode.REALTIME_PRIORITY
    assert KeypointPlannerNode.RECEPTION_PRIORITY < record.RECEPTION_PRIORITY


def test_the_recorder_and_the_probe_sit_below_the_1khz_pair():
    # the recorder (and bench_rates' status probe, at the same priorities) never preempts
    # the loop: every thread of it below the controller, the arm above the controller
    top = max(record.PRIORITY, record.RECEPTION_PRIORITY)
    assert FakePandaNode.REALTIME_PRIORITY > KinematicControllerNode.REALTIME_PRIORITY > top


def test_a_node_already_at_its_priority_raises_nothing(monkeypatch):
    def fail(_realtime):
        raise AssertionError('not to be called')
    monkeypatch.setattr(scheduling, 'raise_reception_threads', fail)
    assert base.raise_reception_threads(MpcNode) is None

    class Above:
        REALTIME_PRIORITY, RECEPTION_PRIORITY = 3, 2
    assert base.raise_reception_threads(Above) is None


def test_a_refusal_or_no_thread_is_reported_not_raised(monkeypatch):
    def refused(_realtime):
        raise PermissionError(1, 'Operation not permitted')
    monkeypatch.setattr(scheduling, 'raise_reception_threads', refused)
    reason = base.raise_reception_threads(KeypointPlannerNode)
    assert reason.startswith('cannot raise the DDS reception threads') and 'permitted' in reason
    monkeypatch.setattr(scheduling, 'raise_reception_threads', lambda _realtime: [])
    assert base.raise_reception_threads(KeypointPlannerNode) == (
        'no Fast DDS reception thread found to raise')


def test_the_planner_process_runs_only_its_reception_threads_at_fifo(ros_popen):
    if not may_use_fifo():
        pytest.skip('no permission for SCHED_FIFO here')
    process = ros_popen([sys.executable, '-c', PLANNER],
                        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    fifo = (os.SCHED_FIFO, KeypointPlannerNode.RECEPTION_PRIORITY)
    deadline = time.monotonic() + 60.0
    threads = {}
    while time.monotonic() < deadline and process.poll() is None:
        threads = thread_scheduling(process.pid)
        reception = [tuple(value) for name, *value in threads.values()
                     if scheduling.RECEPTION_THREAD.fullmatch(name)]
        if reception and all(value == fifo for value in reception):
            break
        time.sleep(0.2)
    process.send_signal(signal.SIGINT)
    out, _ = process.communicate(timeout=30)
    reception = {name: tuple(value) for name, *value in threads.values()
                 if scheduling.RECEPTION_THREAD.fullmatch(name)}
    others = {name: tuple(value) for name, *value in threads.values()
              if not scheduling.RECEPTION_THREAD.fullmatch(name)}
    assert any(name.startswith('dds.shm.') for name in reception), (threads, out)
    assert set(reception.values()) == {fifo}, (threads, out)
    assert threads[process.pid][1:] == NORMAL, 'the thread that plans'
    assert set(others.values()) == {NORMAL}, threads
