"""
A witness of the machine's stalls, per CPU (what ``cyclictest`` measures).

On each CPU a process only sleeps 1 ms at a time at the top real-time priority and says
when it woke late. Pinned to its CPU at ``SCHED_FIFO`` 99, the witness is preempted by no
thread of the cascade (the arm's 10, the controller's 5, the DDS threads): only the kernel
(interrupts, a non-preemptible section) and the host (a virtual CPU that the hypervisor
does not run) can keep it from waking on time. A wake-up ``d`` late therefore says that for
about ``d`` no thread of the guest ran on that CPU in user space: the time a stalled 1 kHz
loop would have needed was not the cascade's to have. ``make bench`` runs one beside each
demo (bench/bench_rates.py) to tell the loop's own misses from the machine's.

Without the permission for ``SCHED_FIFO`` the witness runs at the normal priority and says
so (``priority`` None): it then also witnesses the cascade's own load, and is no evidence.

Its cost: a wake-up per millisecond and CPU (``cpu_seconds`` in the result, about 1–3 % of a
CPU on the 2-core machine of docs/benchmarks.md), taken before the 1 kHz pair.

Run one by hand: ``python -m sclerp_mpc_ros.tools.host_witness --cpu 0 --seconds 60``.
"""
from __future__ import annotations

import argparse
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
import json
import os
from pathlib import Path
import signal
import subprocess
import sys
import tempfile
import time

PERIOD_NS = 1_000_000
"""The witness's sleep [ns]: one wake-up per millisecond, the 1 kHz loop's period."""
THRESHOLD_NS = 500_000
"""
A wake-up later than this [ns] is recorded as a stall (the idle machine: p99 0.05 ms).

A third of what makes the arm skip a tick (its timer 1.5 periods late): a stall that
joins the arm's own latency is caught too.
"""


@dataclass(frozen=True)
class Stall:
    """``duration_ns`` from ``start_ns`` (wall clock, ns) in which ``cpu`` ran no witness."""

    cpu: int
    start_ns: int
    duration_ns: int

    @property
    def end_ns(self) -> int:
        return self.start_ns + self.duration_ns


@dataclass(frozen=True)
class Witnessed:
    """
    What the witnesses saw: their stalls, wake-ups and cost, per CPU.

    ``priority``: the ``SCHED_FIFO`` priority each ran at (None: refused, normal priority).
    """

    stalls: tuple[Stall, ...]
    wakes: dict[int, int]
    cpu_seconds: dict[int, float]
    seconds: dict[int, float]
    priority: dict[int, int | None]

    def on(self, cpu: int) -> list[Stall]:
        """Return the stalls of ``cpu``."""
        return [stall for stall in self.stalls if stall.cpu == cpu]

    def covered_ns(self, begin_ns: int, end_ns: int) -> int:
        """
        Return how much of ``[begin_ns, end_ns]`` [ns] lies in a stall of any CPU.

        The union over the CPUs: with the arm on one CPU and the controller on the other,
        either stalled stops the loop.
        """
        spans = sorted((max(s.start_ns, begin_ns), min(s.end_ns, end_ns)) for s in self.stalls
                       if s.start_ns < end_ns and s.end_ns > begin_ns)
        covered, reach = 0, begin_ns
        for start, end in spans:
            start = max(start, reach)
            if end > start:
                covered += end - start
                reach = end
        return covered


def witness(cpu: int | None, stop_after_s: float | None = None,
            threshold_ns: int = THRESHOLD_NS) -> dict:
    """
    Sleep :data:`PERIOD_NS` at a time on ``cpu`` until SIGTERM/SIGINT (or ``stop_after_s``).

    Each wake-up is due one period after the last due time; one later than ``threshold_ns``
    is a stall ``[due, woken]`` (wall clock), and the next is due one period after it
    woke. Returns ``{'cpu', 'priority', 'wakes', 'seconds', 'cpu_seconds', 'stalls':
    [[start_ns, duration_ns], …]}``.
    """
    if cpu is not None:
        os.sched_setaffinity(0, {cpu})
    priority: int | None = os.sched_get_priority_max(os.SCHED_FIFO)
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except OSError:
        priority = None
    stopping = []
    for number in (signal.SIGTERM, signal.SIGINT):
        signal.signal(number, lambda *_: stopping.append(True))
    wall_offset = time.time_ns() - time.monotonic_ns()
    began = due = time.monotonic_ns()
    deadline = None if stop_after_s is None else began + int(stop_after_s * 1e9)
    stalls, wakes = [], 0
    while not stopping and (deadline is None or due < deadline):
        due += PERIOD_NS
        ahead = due - time.monotonic_ns()
        if ahead > 0:
            time.sleep(ahead * 1e-9)
        woken = time.monotonic_ns()
        wakes += 1
        if woken - due > threshold_ns:
            stalls.append([due + wall_offset, woken - due])
            due = woken
    return {'cpu': cpu, 'priority': priority, 'wakes': wakes,
            'seconds': (time.monotonic_ns() - began) * 1e-9,
            'cpu_seconds': time.process_time(), 'stalls': stalls}


class HostWitness:
    """
    One :func:`witness` process per CPU of this machine for the time of a ``with`` block.

    ``result`` (a :class:`Witnessed`) is set on leaving the block. The processes get the
    environment as it is; they touch no DDS.
    """

    def __init__(self, cpus: Iterable[int] | None = None,
                 threshold_ns: int = THRESHOLD_NS) -> None:
        self.cpus = sorted(os.sched_getaffinity(0) if cpus is None else cpus)
        self.threshold_ns = int(threshold_ns)
        self.result: Witnessed | None = None
        self._folder = tempfile.TemporaryDirectory(prefix='host_witness_')
        self._processes: list[tuple[int, subprocess.Popen, Path]] = []

    def __enter__(self) -> 'HostWitness':
        for cpu in self.cpus:
            out = Path(self._folder.name) / f'cpu{cpu}.json'
            self._processes.append((cpu, subprocess.Popen(
                [sys.executable, '-m', __name__, '--cpu', str(cpu), '--out', str(out),
                 '--threshold-ms', str(self.threshold_ns * 1e-6)]), out))
        return self

    def __exit__(self, *_exc) -> None:
        try:
            for _, process, _ in self._processes:
                process.send_signal(signal.SIGTERM)
            records = []
            for cpu, process, out in self._processes:
                process.wait(timeout=30)
                if process.returncode != 0 or not out.exists():
                    raise RuntimeError(f'the witness of CPU {cpu} failed '
                                       f'(exit {process.returncode})')
                records.append(json.loads(out.read_text(encoding='utf-8')))
            self.result = collect(records)
        finally:
            for _, process, _ in self._processes:
                if process.poll() is None:
                    process.kill()
            self._folder.cleanup()


def collect(records: Sequence[dict]) -> Witnessed:
    """Return the :class:`Witnessed` of :func:`witness` results (one per CPU)."""
    return Witnessed(
        stalls=tuple(sorted((Stall(record['cpu'], int(start), int(duration))
                             for record in records for start, duration in record['stalls']),
                            key=lambda stall: stall.start_ns)),
        wakes={record['cpu']: record['wakes'] for record in records},
        cpu_seconds={record['cpu']: record['cpu_seconds'] for record in records},
        seconds={record['cpu']: record['seconds'] for record in records},
        priority={record['cpu']: record['priority'] for record in records})


def main(argv: list[str] | None = None) -> int:
    """Witness one CPU; write the result as JSON to ``--out`` (or print it)."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--cpu', type=int, default=None, help='pin to this CPU (default: not)')
    parser.add_argument('--seconds', type=float, default=None,
                        help='stop after this long (default: at SIGTERM or SIGINT)')
    parser.add_argument('--out', default=None, help='JSON file (default: standard output)')
    parser.add_argument('--threshold-ms', type=float, default=THRESHOLD_NS * 1e-6,
                        help='a wake-up later than this [ms] is a stall (default: %(default)s)')
    args = parser.parse_args(argv)
    result = json.dumps(witness(args.cpu, args.seconds, round(args.threshold_ms * 1e6)))
    if args.out is None:
        print(result)
    else:
        Path(args.out).write_text(result, encoding='utf-8')
    return 0


if __name__ == '__main__':
    sys.exit(main())
