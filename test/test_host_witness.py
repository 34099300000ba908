"""
The host witness (tools/host_witness): a known stop is witnessed, and the coverage of spans.

The oracle of the stop: the witness process is stopped by SIGSTOP for a known time, which no
priority escapes; it must report one stall of about that length, inside the stop. The
coverage is checked against counting the covered milliseconds one by one.
"""
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
from sclerp_mpc_ros.tools import host_witness
from sclerp_mpc_ros.tools.host_witness import collect, HostWitness, Stall, Witnessed

MS = 1_000_000
FIFO_99 = 'import os; os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(99))'


def _witnessed(stalls):
    return Witnessed(stalls=tuple(stalls), wakes={}, cpu_seconds={}, seconds={}, priority={})


def test_a_stopped_witness_reports_the_stop_as_one_stall():
    # beside it, one whose threshold (100 ms) is longer than the stop: it reports none of it
    command = [sys.executable, '-m', host_witness.__name__, '--seconds', '3']
    processes = [subprocess.Popen(command + extra, stdout=subprocess.PIPE, text=True)
                 for extra in ([], ['--threshold-ms', '100'])]
    time.sleep(1.5)   # the interpreter's start and re-exec, then the loop
    stopped = time.time_ns()
    for process in processes:
        process.send_signal(signal.SIGSTOP)
    time.sleep(0.08)
    for process in processes:
        process.send_signal(signal.SIGCONT)
    resumed = time.time_ns()
    out, tolerant = (process.communicate(timeout=30)[0] for process in processes)
    assert [process.returncode for process in processes] == [0, 0]
    assert not [duration for _, duration in json.loads(tolerant)['stalls'] if duration > 40 * MS]
    stalls = [Stall(0, start, duration) for start, duration in json.loads(out)['stalls']]
    long = [stall for stall in stalls if stall.duration_ns > 40 * MS]
    assert len(long) == 1, stalls
    stall, = long
    # the stall lies inside the stop (give or take a period and the signals' delivery) and
    # lasts about as long (not less than the 80 ms slept, less the delivery of SIGSTOP)
    assert stopped - 5 * MS <= stall.start_ns and stall.end_ns <= resumed + 20 * MS
    assert stall.duration_ns >= 70 * MS


def test_an_unstopped_witness_counts_its_wakes_and_cost():
    with HostWitness(cpus=[0]) as witnessing:
        time.sleep(1.0)
    result = witnessing.result
    assert set(result.wakes) == {0}
    # every millisecond it did not spend in a stall is a wake-up (its start-up not counted)
    stalled = sum(stall.duration_ns for stall in result.on(0)) * 1e-9
    assert 0.5 * (result.seconds[0] - stalled) / 1e-3 <= result.wakes[0] \
        <= (result.seconds[0] - stalled) / 1e-3 + 1
    assert 0.0 < result.cpu_seconds[0] < result.seconds[0]
    permitted = subprocess.run([sys.executable, '-c', FIFO_99]).returncode == 0
    assert result.priority[0] == (os.sched_get_priority_max(os.SCHED_FIFO) if permitted
                                  else None)


def test_coverage_is_the_union_of_the_stalls_of_every_cpu():
    rng = np.random.default_rng(3)
    stalls = [Stall(int(rng.integers(2)), int(start) * MS, int(length) * MS)
              for start, length in zip(rng.integers(0, 200, 12), rng.integers(1, 30, 12))]
    witnessed = _witnessed(sorted(stalls, key=lambda s: s.start_ns))
    grid = np.zeros(300, dtype=bool)
    for stall in stalls:
        grid[stall.start_ns // MS:stall.end_ns // MS] = True
    for begin, end in ((0, 300), (10, 11), (50, 120), (199, 260), (250, 299)):
        assert witnessed.covered_ns(begin * MS, end * MS) == grid[begin:end].sum() * MS


def test_collect_orders_the_stalls_of_all_cpus_by_time():
    records = [{'cpu': 1, 'priority': 99, 'wakes': 10, 'seconds': 0.02, 'cpu_seconds': 0.001,
                'stalls': [[50, 3], [10, 4]]},
               {'cpu': 0, 'priority': None, 'wakes': 12, 'seconds': 0.02, 'cpu_seconds': 0.002,
                'stalls': [[30, 5]]}]
    result = collect(records)
    assert [(s.cpu, s.start_ns) for s in result.stalls] == [(1, 10), (0, 30), (1, 50)]
    assert result.on(0) == [Stall(0, 30, 5)] and result.priority == {1: 99, 0: None}
