"""
Rates and period jitter of the cascade over DDS: the four nodes as processes on this machine.

For each executor of the node processes (``SCLERP_MPC_EXECUTOR``: events, single) the bench
runs ``sclerp-mpc demo`` (bringup + recorder + the default keypoints + stop) and reads the bag:
the rate of /joint_states (1 kHz nominal) and /sclerp/twist (111.1 Hz nominal) over the
recording, and the p50/p99/max of the receive-time period. The recorder runs as a fifth
process, as in every recorded run; a status probe in the bench process witnesses the status
latency (:class:`StatusProbe`), and a host witness per CPU (``tools.host_witness``) the
machine's stalls, against which the loop's misses are set.
"""
from __future__ import annotations

import os
from pathlib import Path
import sys
import tempfile
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
from rclpy.executors import SingleThreadedExecutor
from sclerp_mpc_ros.core import params
from sclerp_mpc_ros.nodes import topics
from sclerp_mpc_ros.nodes.base import EXECUTOR_VARIABLE
from sclerp_mpc_ros.nodes.conversions import stamp_ns
from sclerp_mpc_ros.scheduling import raise_priority
from sclerp_mpc_ros.tools import bag, record
from sclerp_mpc_ros.tools.bag_metadata import BagError
from sclerp_mpc_ros.tools.demo import run_demo
from sclerp_mpc_ros.tools.host_witness import HostWitness, THRESHOLD_NS, Witnessed
from sclerp_mpc_ros.tools.ros_node import tool_node
from sclerp_mpc_ros.tools.subscription_taker import receive_time_ns

WARM_UP = 1.0
"""Seconds at the start of each recorded topic left out (process start-up)."""
PROBE_PRIORITY = record.PRIORITY
"""SCHED_FIFO priority of the status probe's thread and of the DDS threads it starts, the
recorder's: above every normal process, below the 1 kHz pair (the controller's 5, the arm's
10); its DDS reception threads, which stamp the receive times, at the recorder's
``record.RECEPTION_PRIORITY`` (4, above the MPC's step)."""
STATUS_LATENCY_TARGET = 0.020
"""Every status change on the wire within this [s] (issue 11)."""
LATE_NAMED = 4
"""How many late changes of a run the table names (the largest first)."""
NOMINAL = {topics.JOINT_STATES: 1000.0, topics.TWIST: 1.0 / 0.009,
           topics.JOINT_VELOCITY_COMMAND: 1000.0}
HOST_SHARE = 0.5
"""A gap or a late status is the machine's when witnessed stalls cover this share of it."""
ARM_COUNTERS = {'command_gaps_over_5ms': 'a gap > 5 ms', 'joint_limit_violations': 'a violation'}
"""The arm's counters (/fake_panda/status) whose increases are set against the stalls."""


def _largest(data, key: str) -> int:
    values = bag.diagnostic_values(data, key)
    return int(values.max()) if values.size else 0


def _last(data, key: str) -> str:
    """Return the last recorded value of ``key`` (a counter over the whole run), or ``-``."""
    values = bag.diagnostic_values(data, key)
    return f'{values[-1]:.0f}' if values.size else '-'


def _answered(data) -> dict:
    """
    Share of joint states answered by a command with their stamp, and the command gaps.

    Counted in the operating window: from :data:`WARM_UP` after the first joint state (the
    processes' start-up), or from the first command if it came later (the recorder and the
    arm may be up well before the controller answers at all), to the stop, the controller's
    first STOPPING status (the end of the bag without one): from then on the controller
    brakes, sends zero and, by design, repeats the zero command ``LINGER`` later
    (nodes.base.run), and the nodes leave one by one; the spans of that sequence are no loop
    period. ``gaps``: receive periods of the commands over 5 ms in that window.
    """
    states = data.topic(topics.JOINT_STATES)
    commands = data.topic(topics.JOINT_VELOCITY_COMMAND)
    begin = max(states.receive_ns[0] + WARM_UP * 1e9, commands.receive_ns[0])
    end = bag.first_status_ns(data, 'kinematic_controller', 'STOPPING')
    end = np.inf if end is None else end
    steady = (states.receive_ns >= begin) & (states.receive_ns < end)
    answered = np.isin(states.stamp_ns[steady], commands.stamp_ns)
    window = (commands.receive_ns >= states.receive_ns[steady][0]) & (commands.receive_ns < end)
    receive = commands.receive_ns[window]
    gap = np.nonzero(np.diff(receive) > 5e6)[0]
    return {'share': float(answered.mean()), 'gaps': len(gap),
            'gap_spans': list(zip(receive[gap].tolist(), receive[gap + 1].tolist()))}


def _in_stalls(witnessed: Witnessed, spans) -> int:
    """Count the ``(begin_ns, end_ns)`` spans that witnessed stalls cover by :data:`HOST_SHARE`."""
    return sum(witnessed.covered_ns(begin, end) >= HOST_SHARE * (end - begin)
               for begin, end in spans)


def _arm_windows(data, witnessed: Witnessed) -> dict[str, tuple[int, int]]:
    """
    Count, per arm counter, the status windows (100 ms) in which it grew, and those with a stall.

    A window runs from one /fake_panda/status header stamp to the next (the arm's clock);
    "with a stall": a witnessed stall of either CPU overlaps it.
    """
    status = data.topic(topics.FAKE_PANDA_STATUS)
    if status is None or len(status) < 2:
        return {}
    out = {}
    for key in ARM_COUNTERS:
        values = np.array([float(message.get('fake_panda', {}).get(key, 'nan'))
                           for message in status.diagnostics])
        grew = np.nonzero(np.diff(values) > 0)[0]
        out[key] = (len(grew), sum(witnessed.covered_ns(int(status.stamp_ns[i]),
                                                        int(status.stamp_ns[i + 1])) > 0
                                   for i in grew))
    return out


def _skipped_ticks(data, witnessed: Witnessed) -> tuple[int, int]:
    """
    Count the arm's skipped ticks (holes in the /joint_states stamps), and those with a stall.

    The arm stamps each state on its tick grid and publishes one per timer call, so a timer
    call 1.5 periods late or more leaves a hole of a stamp or more. A hole from the state
    stamped ``s0`` to the next ``s1`` is the machine's when a witnessed stall overlaps
    ``[s0 - 1 ms, s1]`` (the state ``s0`` may itself have gone out late).
    """
    stamps = data.topic(topics.JOINT_STATES).stamp_ns
    holes = np.nonzero(np.diff(stamps) > 1.5e6)[0]
    return len(holes), sum(witnessed.covered_ns(int(stamps[i]) - 1_000_000, int(stamps[i + 1])) > 0
                           for i in holes)


def _late_changes_in_stalls(changes: bag.StatusChanges, witnessed: Witnessed) -> tuple[int, int]:
    """Count the changes over the target, and those whose way stalls cover by HOST_SHARE."""
    spans = [(int(changed), int(changed + latency * 1e9))
             for name, latencies in changes.latency.items()
             for changed, latency in zip(changes.changed_ns[name], latencies)
             if latency > STATUS_LATENCY_TARGET]
    return len(spans), _in_stalls(witnessed, spans)


def measure(executor: str) -> dict:
    """Run the demo with ``executor`` in the node processes; rates and jitter per topic."""
    os.environ[EXECUTOR_VARIABLE] = executor
    os.environ.setdefault('ROS_DOMAIN_ID', str(60 + os.getpid() % 40))
    try:
        return _demo_figures()
    finally:
        os.environ.pop(EXECUTOR_VARIABLE, None)


class StatusProbe:
    """
    An independent subscriber of the status topics in this (otherwise idle) bench process.

    It keeps ``(receive time [ns], header stamp [ns], {status name: {key: value}})`` per
    message (the receive time: the middleware's reception timestamp, taken by the DDS thread
    as the sample comes in, as ``ros2 bag record`` takes it), the input of
    ``bag.change_latencies``: a second witness of the status latency besides the recorder,
    which takes the 1 kHz streams too and lags under load. It runs at
    ``SCHED_FIFO`` :data:`PROBE_PRIORITY`, as a cell's safety monitor would: what it measures
    is the statuses' way on the wire, not how long the planner, the MPC or the recorder kept
    a normal process from the CPU (at the MPC's former niceness, -10, changes at the start
    of a motion, with both CPUs saturated, reached it up to 23 ms after they were sent).
    """

    TOPICS = (topics.MPC_STATUS, topics.PLANNER_STATUS, topics.FAKE_PANDA_STATUS)

    def __init__(self) -> None:
        self.received: list[tuple[int, int, dict]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._ready = threading.Event()

    def __enter__(self) -> 'StatusProbe':
        self._thread.start()
        self._ready.wait(10.0)
        return self

    def __exit__(self, *_exc) -> None:
        self._stop.set()
        self._thread.join(10.0)

    def _take(self, message: DiagnosticArray, info: dict) -> None:
        # received on the wire: the DDS thread's reception time, as the recorder takes it
        self.received.append((receive_time_ns(info, time.time_ns),
                              stamp_ns(message.header.stamp),
                              {s.name: {kv.key: kv.value for kv in s.values}
                               for s in message.status}))

    def _spin(self) -> None:
        # this thread only (Linux sets it per thread), and the DDS threads it starts; not
        # permitted: the probe runs at the normal priority
        refused = raise_priority(PROBE_PRIORITY)
        with tool_node('bench_status_probe') as node:
            for name in self.TOPICS:
                node.create_subscription(DiagnosticArray, name, self._take,
                                         topics.TOPIC_TYPES[name][1])
            if refused is None:   # the reception threads stamp the receive time, as the recorder's
                record.raise_reception_threads(PROBE_PRIORITY)
            executor = SingleThreadedExecutor(context=node.context)
            executor.add_node(node)
            self._ready.set()
            while not self._stop.is_set():
                executor.spin_once(timeout_sec=0.1)
            executor.shutdown()


def _demo_figures() -> dict:
    """One demo run and the figures of its bag (the ``failed`` reason if it has none)."""
    keypoints = params.default_config_path().parent / 'keypoints_default.yaml'
    with tempfile.TemporaryDirectory() as folder, StatusProbe() as probe:
        with HostWitness() as witness:
            status = run_demo(str(keypoints), Path(folder), [], timeout=40.0)
        try:
            data = bag.read_bag(Path(folder) / 'bag', [*NOMINAL, topics.MPC_STATUS,
                                                       topics.FAKE_PANDA_STATUS,
                                                       topics.PLANNER_STATUS])
        except BagError as error:
            return {'status': status, 'failed': f'demo exit {status}, {error}'}
        if any(data.topic(name) is None or len(data.topic(name)) < 2 for name in NOMINAL):
            return {'status': status, 'failed': f'demo exit {status}, a stream not recorded'}
        out = {'status': status,
               'step_us': bag.diagnostic_values(data, 'step_us'),
               'publish_us': bag.diagnostic_values(data, 'publish_us'),
               'solve_us': bag.diagnostic_values(data, 'solve_us'),
               'violations': _largest(data, 'joint_limit_violations'),
               'missed_violations': _largest(data, 'violations_at_missed_commands'),
               'late_violations': _largest(data, 'violations_after_late_ticks'),
               'late_ticks': _largest(data, 'late_ticks'),
               'held': _largest(data, 'missed_commands'),
               'arm_p99': _last(data, 'command_period_p99_ms'),
               'arm_longest': _last(data, 'command_period_max_ms'),
               'arm_gaps': _last(data, 'command_gaps_over_5ms'),
               'answered': _answered(data),
               'status_latency': bag.status_change_latencies(data),
               'probe_latency': bag.change_latencies(probe.received),
               'send_latency': bag.change_latencies(
                   (stamp, stamp, message) for _, stamp, message in probe.received),
               'witnessed': witness.result}
        out['host'] = {'recorder_gaps': _in_stalls(witness.result,
                                                   out['answered']['gap_spans']),
                       'arm': _arm_windows(data, witness.result),
                       'skipped_ticks': _skipped_ticks(data, witness.result),
                       'late_changes': _late_changes_in_stalls(out['probe_latency'],
                                                               witness.result)}
        for name, nominal in NOMINAL.items():
            receive = data.topic(name).receive_ns * 1e-9
            steady = receive >= receive[0] + WARM_UP   # the processes' start-up excluded
            receive = receive[steady]
            period = np.diff(receive) * 1e3
            stamps = data.topic(name).stamp_ns[steady]
            duration = receive[-1] - receive[0]
            out[name] = {
                'rate': (len(receive) - 1) / duration, 'nominal': nominal,
                'count': len(receive), 'duration': duration,
                'p50': float(np.percentile(period, 50)), 'p99': float(np.percentile(period, 99)),
                'max': float(period.max()),
                'stamp_rate': (len(stamps) - 1) / ((stamps[-1] - stamps[0]) * 1e-9)}
    return out


def run(report: list[str]) -> None:
    """Append the rate table to ``report``."""
    report += ['## Rates over DDS (four node processes + recorder, 2 cores)', '',
               'From the bag of one `sclerp-mpc demo` run per executor of the node processes; '
               'three runs with the EventsExecutor (the default) show the run-to-run spread; '
               'rate = messages / recording time (receive times, the first second of each '
               'topic left out), deviation from nominal, receive-period percentiles (at the '
               'recorder: its own scheduling is in them). The arm runs at SCHED_FIFO 10 and the '
               'controller at SCHED_FIFO 5, each on a CPU of its own, the MPC at SCHED_FIFO 3, '
               'the recorder at SCHED_FIFO 1 (record --priority; its DDS reception threads at 4, '
               'record.RECEPTION_PRIORITY), the planner and the '
               'recorder unpinned (nodes/base.raise_priority, '
               'bringup.cpu_plan).', '',
               '| executor | topic | rate [Hz] | vs nominal | p50 [ms] | p99 [ms] | max [ms] |',
               '|---|---|---|---|---|---|---|']
    in_process, loop, statuses, hosts = [], [], [], []
    for executor in ('events', 'events', 'events', 'single'):
        figures = measure(executor)
        if 'failed' in figures:   # reported, not hidden: the run did not complete
            report.append(f'| {executor} | (run failed: {figures["failed"]}) | | | | | |')
            loop.append(f'| {executor} | (run failed) | | | | | | | | | | |')
            in_process.append(f'| {executor} | (run failed) | | | | | |')
            statuses.append(f'| {executor} | (run failed) | | | | | | |')
            hosts.append(f'| {executor} | (run failed) | | | | | | | |')
            continue
        for name, nominal in NOMINAL.items():
            f = figures[name]
            report.append(f'| {executor} | `{name}` | {f["rate"]:.1f} | '
                          f'{100.0 * (f["rate"] / nominal - 1.0):+.1f} % | {f["p50"]:.2f} | '
                          f'{f["p99"]:.2f} | {f["max"]:.1f} |')
        step, solve = figures['step_us'], figures['solve_us']
        loop.append(f'| {executor} | {100.0 * figures["answered"]["share"]:.2f} % | '
                    f'{figures[topics.JOINT_VELOCITY_COMMAND]["p99"]:.2f} | '
                    f'{figures["answered"]["gaps"]} | {figures["arm_p99"]} | '
                    f'{figures["arm_longest"]} | {figures["arm_gaps"]} | {figures["held"]} | '
                    f'{figures["violations"]} | {figures["missed_violations"]} | '
                    f'{figures["late_ticks"]} | {figures["late_violations"]} |')
        in_process.append(
            f'| {executor} | {np.nanpercentile(step, 50):.0f} | '
            f'{np.nanpercentile(figures["publish_us"], 50):.0f} | {np.nanmax(step):.0f} | '
            f'{np.percentile(solve, 50):.0f} | {np.percentile(solve, 99):.0f} | '
            f'{np.max(solve):.0f} |')
        statuses.append(_status_row(executor, figures))
        hosts.append(_host_row(executor, figures))
    report += ['', 'Inside the running processes (from /sclerp/mpc_status in the same bags): the '
               "controller's wall time per joint state (median of its 100 ms windows, and the "
               'largest median), of which the publish of the command (Fast DDS: to the arm over '
               'shared memory, to the recorder and the probe over UDP), and the MPC solve time, '
               'in µs. Compare the controller with the isolated node callback above (at the '
               "loop's cadence): the other core is shared by four more processes and the DDS "
               'threads.', '',
               '| executor | controller step p50 | of which publish p50 | controller step max | '
               'MPC solve p50 | MPC solve p99 | MPC solve max |', '|---|---|---|---|---|---|---|',
               *in_process, '',
               'The 1 kHz loop in the same bags: joint states answered by a command with their '
               'stamp (as recorded: a recorder that drops commands lowers it), the command '
               'receive period p99 and the gaps over 5 ms at the recorder (its own lag '
               "included; the answers and the gaps from the first second's end, or the first "
               "command if later, to the stop, the controller's first STOPPING: its last zero "
               'command is repeated later by design, and the nodes leave) and at the arm (the '
               'spans between commands in periods of its own clock, from /fake_panda/status: '
               'what a real arm would see, the whole run), the ticks the arm '
               'held for want of a new command (its own count), and the ticks over a joint '
               'limit as the strict arm counts them (every tick, against the velocity applied '
               'before), of which at a missed or late command or in the two ticks after one; '
               "the ticks the arm's own timer came late for (the fake arm's scheduling: it "
               'bridges them as lost commands) and the violations in them and the 3 ticks after.',
               '', '| executor | answered | recorder: command p99 [ms] | recorder: gaps > 5 ms | '
               'arm: command p99 [ms] | arm: longest [ms] | arm: gaps > 5 ms | held by the arm | '
               'arm violations | of which at missed or late commands | late ticks of the arm | '
               'violations after them |',
               '|---|---|---|---|---|---|---|---|---|---|---|---|', *loop, '',
               'Status changes in the same runs: per node, the changes of its status code '
               "seen, and their latency: the status's `changed_ns` (when the node decided the "
               'change) to the header stamp (when it was sent: what a node holds back, e.g. '
               "the controller's 10 ms rate limit), and to the receive time at a subscriber "
               "(with what was lost on the way and the subscriber's own lag): an independent "
               f'probe in the bench process that takes only the statuses (`SCHED_FIFO` '
               f'{PROBE_PRIORITY}, below the 1 kHz pair; its DDS reception threads at '
               f"{record.RECEPTION_PRIORITY}, as the recorder's), and the recorder. Left out "
               '(`bag.change_latencies`): a change sent '
               'before the subscriber had received anything of that status, which it got in the '
               'transient-local history replayed when it matched the publisher late (the '
               "planner's READY, sent while discovery was still going on). "
               f'Target: every change on the wire within {1e3 * STATUS_LATENCY_TARGET:.0f} ms.',
               '', '| executor | changes seen by the probe | sent: max [ms] | probe: p50 [ms] | '
               'probe: max [ms] | probe: over the target | recorder: p50 [ms] | '
               'recorder: max [ms] | replayed at a late match: probe / recorder |',
               '|---|---|---|---|---|---|---|---|---|', *statuses, '',
               'The machine in the same runs (`sclerp_mpc_ros.tools.host_witness`, what '
               'cyclictest measures): on each CPU a process that only sleeps 1 ms at a time at '
               '`SCHED_FIFO` 99, above every thread of the cascade, so that only the kernel and '
               'the host (a virtual CPU the hypervisor does not run) can make it wake late; its '
               f'wake-ups later than {1e-6 * THRESHOLD_NS:.1f} ms (stalls), per '
               'CPU, those over 2 ms, the longest, and its own cost. Set against the '
               "cascade's misses: the recorder's command gaps over 5 ms and the late status "
               f'changes at the probe that witnessed stalls cover by at least {HOST_SHARE:.0%} '
               '(either CPU: with the arm on one and the controller on the other, either '
               "stalled stops the loop); the arm's skipped ticks (holes in its /joint_states "
               'stamps: its timer came 1.5 periods late or more) with a stall from the state '
               "before the hole to the one after; and the arm's 100 ms status windows in which "
               'its count of command gaps over 5 ms or of violations grew, with those in which '
               'a stall overlaps.', '',
               f'| executor | witness stalls > {1e-6 * THRESHOLD_NS:.1f} ms per '
               'CPU | of which > 2 ms | longest per CPU [ms] | witness cost [% of a CPU] | '
               "recorder gaps > 5 ms in stalls | arm's skipped ticks with a stall | "
               + ' | '.join(f'arm windows with {what}: with a stall'
                            for what in ARM_COUNTERS.values())
               + ' | late status changes in stalls |',
               '|---|---|---|---|---|---|---|---|---|---|', *hosts, '']


def _host_row(executor: str, figures: dict) -> str:
    """Return the row of the witnessed stalls of one run and the misses they cover."""
    witnessed, host = figures['witnessed'], figures['host']
    cpus = sorted(witnessed.wakes)
    if any(witnessed.priority[cpu] is None for cpu in cpus):
        return f'| {executor} | (no SCHED_FIFO for the witness: no evidence) | | | | | | | | |'

    def per_cpu(value) -> str:
        return ' / '.join(value(cpu) for cpu in cpus)

    longest = per_cpu(lambda cpu: '{:.1f}'.format(
        1e-6 * max((stall.duration_ns for stall in witnessed.on(cpu)), default=0)))
    cost = per_cpu(lambda cpu: '{:.1f}'.format(
        100.0 * witnessed.cpu_seconds[cpu] / witnessed.seconds[cpu]))
    arm = ' | '.join('{} / {}'.format(*host['arm'].get(key, ('-', '-'))) for key in ARM_COUNTERS)
    return (f'| {executor} | {per_cpu(lambda cpu: str(len(witnessed.on(cpu))))} | '
            f'{per_cpu(lambda cpu: str(sum(s.duration_ns > 2e6 for s in witnessed.on(cpu))))} | '
            f'{longest} | {cost} | {host["recorder_gaps"]} of {figures["answered"]["gaps"]} | '
            '{1} of {0} | '.format(*host['skipped_ticks'])
            + f'{arm} | {host["late_changes"][1]} of {host["late_changes"][0]} |')


def _every_ms(changes: bag.StatusChanges) -> np.ndarray:
    return np.concatenate([np.zeros(0), *changes.latency.values()]) * 1e3


def _late(changes: bag.StatusChanges) -> str:
    """Count the changes over the target, and name their nodes and latencies [ms]."""
    late = sorted(((value, name) for name, values in changes.latency.items()
                   for value in values if value > STATUS_LATENCY_TARGET), reverse=True)
    named = ', '.join(f'{name} {1e3 * value:.0f}' for value, name in late[:LATE_NAMED])
    more = ', …' if len(late) > LATE_NAMED else ''
    return f'{len(late)} ({named}{more})' if late else '0'


def _status_row(executor: str, figures: dict) -> str:
    """Return a status-latency row of one run."""
    probe_changes, recorder_changes = figures['probe_latency'], figures['status_latency']
    probe, recorder = _every_ms(probe_changes), _every_ms(recorder_changes)
    sent = _every_ms(figures['send_latency'])
    counts = ', '.join(f'{name} {len(values)}'
                       for name, values in sorted(probe_changes.latency.items()))
    replayed = (f'{sum(probe_changes.replayed.values())} / '
                f'{sum(recorder_changes.replayed.values())}')
    if not probe.size:
        return f'| {executor} | none seen | | | | | | | {replayed} |'
    return (f'| {executor} | {counts} | {sent.max() if sent.size else float("nan"):.1f} | '
            f'{np.percentile(probe, 50):.1f} | {probe.max():.1f} | {_late(probe_changes)} | '
            f'{np.percentile(recorder, 50) if recorder.size else float("nan"):.1f} | '
            f'{recorder.max() if recorder.size else float("nan"):.1f} | {replayed} |')


if __name__ == '__main__':
    lines: list[str] = []
    run(lines)
    print('\n'.join(lines))
    sys.exit(0)
