"""
Soak and storms: the whole stack over DDS for minutes, a request every 2 s, bursts of 50 in 1 s.

``sclerp-mpc bringup`` runs the four nodes as processes (CPUs as ``--affinity auto`` plans
them); the client (``soak_client.SoakClient``) runs in this process, not pinned, like the
demo's recorder. Every :data:`REQUEST_PERIOD` it sends a new random request,
one keypoint near the ready pose (:func:`random_goal`); ``bursts`` times, evenly spread, it
sends :data:`BURST_SIZE` distinct requests within :data:`BURST_LENGTH` and then sends
nothing until the planner has answered the last one: the latched /sclerp/path must then be
that request's (stamped after it, ending on its goal) and the TCP must hold its goal
(``core.goal_monitor.GoalMonitor``: 1 mm, 5 mrad, 0.2 s). Every :data:`RSS_PERIOD` the VmRSS of
the bringup and of its node processes is read from /proc (a process gone before the stop is
a crash); /joint_states and /sclerp/twist (the MPC) are counted in
``soak_client.RATE_WINDOW`` windows; the last /fake_panda/status gives the arm's violation
counters. bench/bench_soak.py (``make soak``) reports the figures and checks the targets.
"""
from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from contextlib import ExitStack
import os
from pathlib import Path
import subprocess
import sys
import tempfile
import time

import numpy as np
from scipy.spatial.transform import Rotation

from sclerp_mpc_ros.core import dual_quaternion as dq
from sclerp_mpc_ros.core import params
from sclerp_mpc_ros.core.planning import PlannerStatus
from sclerp_mpc_ros.nodes import topics
from sclerp_mpc_ros.tools.bringup import NODES
from sclerp_mpc_ros.tools.processes import child_environment, stop_process
from sclerp_mpc_ros.tools.soak_client import answer_name, RATE_WINDOW, SoakClient

REQUEST_PERIOD = 2.0
"""Seconds between two regular requests."""
BURST_SIZE, BURST_LENGTH = 50, 1.0
"""Requests in a burst and the time [s] they are sent in."""
RSS_PERIOD = 2.0
"""Seconds between two RSS samples."""
GOAL_OFFSET = np.array([0.15, 0.20, 0.15])
"""Half-widths [m] of the box of goal positions about the ready TCP position."""
GOAL_YAW, GOAL_TILT = np.pi / 3.0, 0.25
"""Largest turn about the base z axis and tilt about x and y [rad] of a goal orientation."""
LAST_SCALE = 0.5
"""The last request of a burst is drawn this much nearer the ready pose (rarely refused)."""
READY_TIMEOUT, ANSWER_TIMEOUT, SETTLE_TIMEOUT = 60.0, 30.0, 15.0
"""Longest waits [s]: stack ready, answer to a burst's last request, settling after its path."""
STOP_TIMEOUT = 20.0
"""Seconds the bringup may take to stop after SIGINT before it is killed."""


def random_goal(rng: np.random.Generator, ready: np.ndarray, scale: float = 1.0) -> np.ndarray:
    r"""
    Return a random goal pose (8,) near the ready TCP pose ``ready``, in the base frame.

    Position :math:`p = p_{ready} + s\,u \odot o`, :math:`u \sim U[-1, 1]^3`, ``o`` =
    :data:`GOAL_OFFSET`; orientation :math:`R = R_z(\psi) R_x(\alpha) R_y(\beta) R_{ready}`
    (base-frame rotations), :math:`\psi \sim s\,U[\pm` :data:`GOAL_YAW` :math:`]`,
    :math:`\alpha, \beta \sim s\,U[\pm` :data:`GOAL_TILT` :math:`]`; ``s`` = ``scale``.
    """
    position, quaternion = dq.to_position_quaternion_xyzw(ready)
    yaw, tilt_x, tilt_y = scale * rng.uniform(-1.0, 1.0, 3) * [GOAL_YAW, GOAL_TILT, GOAL_TILT]
    rotation = (Rotation.from_euler('z', yaw) * Rotation.from_euler('x', tilt_x)
                * Rotation.from_euler('y', tilt_y) * Rotation.from_quat(quaternion))
    return dq.from_position_quaternion_xyzw(
        position + scale * rng.uniform(-1.0, 1.0, 3) * GOAL_OFFSET, rotation.as_quat())


def rss_mb(pid: int) -> float | None:
    """Return the resident set size (VmRSS) of process ``pid`` [MB], None once it is gone."""
    try:
        for line in Path(f'/proc/{pid}/status').read_text().splitlines():
            if line.startswith('VmRSS:'):
                return int(line.split()[1]) / 1024.0
    except (OSError, ValueError):
        return None
    return None


def node_processes(parent: int) -> dict[str, int]:
    """Return ``{node: pid}`` of the children of ``parent`` whose command names a node."""
    found = {}
    for entry in Path('/proc').iterdir():
        if not entry.name.isdigit():
            continue
        try:
            ppid = int((entry / 'stat').read_text().rsplit(')', 1)[1].split()[1])
            argv = (entry / 'cmdline').read_bytes().split(b'\0')
        except (OSError, IndexError, ValueError):
            continue
        if ppid != parent:
            continue
        words = ' '.join(a.decode(errors='replace') for a in argv[:3])
        for name in NODES:
            if f'/{name} ' in f'{words} ' or f'nodes.{name} ' in f'{words} ':
                found[name] = int(entry.name)
    return found


class _Soak:
    """One soak run: schedule, RSS samples, crash watch, figures."""

    def __init__(self, client: SoakClient, bringup: subprocess.Popen, nodes: dict[str, int],
                 ready_pose: np.ndarray, seed: int) -> None:
        self.client, self.bringup = client, bringup
        self.pids = {'bringup': bringup.pid, **nodes}
        self.ready_pose, self.rng = ready_pose, np.random.default_rng(seed)
        self.rss: dict[str, list[tuple[float, float]]] = {name: [] for name in self.pids}
        self.crashes: list[str] = []
        self.start = time.monotonic()
        self.next_sample = self.start
        self.regular: list[int] = []
        self.reached = 0

    def sample(self) -> None:
        """Sample every process's RSS when due; a process gone before the stop is a crash."""
        now = time.monotonic()
        if now < self.next_sample:
            return
        self.next_sample = now + RSS_PERIOD
        for name, pid in self.pids.items():
            value = rss_mb(pid)
            if value is None and name not in self.crashes:
                self.crashes.append(name)
            elif value is not None:
                self.rss[name].append((now - self.start, value))

    def wait(self, done, timeout: float) -> bool:
        """Sample while waiting until ``done()`` or ``timeout`` [s]; whether it came."""
        end = time.monotonic() + timeout
        while not done():
            if time.monotonic() >= end:
                return False
            self.sample()
            time.sleep(0.02)
        return True

    def burst(self, size: int = BURST_SIZE) -> dict:
        """Send ``size`` requests within :data:`BURST_LENGTH`; whether the last one won."""
        client, begin = self.client, time.monotonic()
        stamps = []
        for index in range(size):
            time.sleep(max(0.0, begin + index * BURST_LENGTH / size - time.monotonic()))
            last = index == size - 1
            goal = random_goal(self.rng, self.ready_pose, LAST_SCALE if last else 1.0)
            stamps.append(client.send(goal, watch=last))
        result = {'at_s': round(begin - self.start, 1),
                  'sent_in_s': round(time.monotonic() - begin, 3)}
        self.wait(lambda: stamps[-1] in client.answers, ANSWER_TIMEOUT)
        code, duration = client.answers.get(stamps[-1], (None, 0.0))
        path = code is PlannerStatus.PLANNED and self.wait(
            lambda: client.path_is(stamps[-1]), 5.0)
        reached = path and self.wait(lambda: client.reached, duration + SETTLE_TIMEOUT)
        position, angle = client.monitor.last_error
        result.update({'last': answer_name(code), 'path': path and client.path_is(stamps[-1]),
                       'reached': reached, 'error_mm': position * 1e3, 'error_mrad': angle * 1e3,
                       **client.tally(stamps)})
        result['won'] = result['path'] and reached
        return result

    def run(self, duration: float, bursts: int) -> dict:
        """
        Run the schedule for ``duration`` [s] from now; the figures of the run.

        The bursts are due at ``duration (k + 1) / (bursts + 1)``; a burst whose wait ran late
        delays the next one, and the run goes on until every burst has been sent.
        """
        times = [self.start + duration * (k + 1) / (bursts + 1) for k in range(bursts)]
        end, next_request, results = self.start + duration, self.start, []
        while time.monotonic() < end or times:
            if times and time.monotonic() >= times[0]:
                times.pop(0)
                self._count_reached()
                results.append(self.burst())
                next_request = time.monotonic()
            elif time.monotonic() >= next_request:
                self._count_reached()
                goal = random_goal(self.rng, self.ready_pose)
                self.regular.append(self.client.send(goal, watch=True))
                next_request += REQUEST_PERIOD
            self.sample()
            time.sleep(0.02)
        self.wait(lambda: all(s in self.client.answers for s in self.regular), 2.0)
        self._count_reached()
        self.next_sample = 0.0
        self.sample()
        requests = {'sent': len(self.regular), **self.client.tally(self.regular),
                    'reached': self.reached}
        return {'duration_s': round(time.monotonic() - self.start, 1), 'requests': requests,
                'bursts': results, 'crashes': self.crashes, 'rss_samples': self.rss}

    def _count_reached(self) -> None:
        """Count the watched regular request whose goal the TCP reached."""
        if self.regular and self.client.watched == self.regular[-1] and self.client.reached:
            self.reached += 1


def memory(samples: dict[str, list], warm_up: float) -> dict[str, dict]:
    """Per process: RSS [MB] at the first sample after ``warm_up`` [s], at the end, growth."""
    out = {}
    for name, series in samples.items():
        steady = [(t, value) for t, value in series if t >= warm_up]
        if len(steady) < 2:
            continue
        t, values = np.array(steady).T
        out[name] = {'warm': values[0], 'end': values[-1], 'max': float(values.max()),
                     'growth': values[-1] - values[0],
                     'slope_per_min': float(np.polyfit(t / 60.0, values, 1)[0])}
    return out


def rates(counts: dict[str, Counter], begin: float, end: float) -> dict[str, dict]:
    """Mean and lowest rate [Hz] of the whole ``RATE_WINDOW`` windows in [begin, end]."""
    first, last = int(np.ceil(begin / RATE_WINDOW)), int(end // RATE_WINDOW)
    out = {}
    for name, counter in counts.items():
        windows = [counter[k] / RATE_WINDOW for k in range(first, last)] or [float('nan')]
        out[name] = {'mean': float(np.mean(windows)), 'min': float(np.min(windows))}
    return out


def logged(path: Path) -> dict[str, dict[str, int]]:
    """Count the WARN and ERROR lines of each node in a bringup log (``[node] [LEVEL] ...``)."""
    counts: dict[str, dict[str, int]] = {name: {'WARN': 0, 'ERROR': 0} for name in NODES}
    for line in path.read_text(encoding='utf-8', errors='replace').splitlines():
        words = line.split(maxsplit=2)
        if len(words) > 1 and words[0][1:-1] in counts and words[1][1:-1] in ('WARN', 'ERROR'):
            counts[words[0][1:-1]][words[1][1:-1]] += 1
    return counts


class Stack:
    """
    The stack as processes and a :class:`SoakClient` on a node of this process, once ready.

    ``sclerp-mpc bringup`` with ``params_files`` (YAML merged over the installed config),
    its output in ``log``; entered when the planner is ready, the client connected and every
    node process up (:data:`READY_TIMEOUT`). On exit the client stops and the bringup is
    stopped with SIGINT: ``exit_code`` is its exit status (130: stopped by the SIGINT).
    ``values``: the effective parameters; ``ready_pose``: the TCP at the arm's initial joints;
    ``priority``: the client's (:class:`SoakClient`).
    """

    def __init__(self, log: Path, params_files: Sequence[Path] = (), priority: int = 0) -> None:
        self.log, self.params_files, self.priority = log, list(params_files), priority
        self.values = params.load_parameters(self.params_files)
        planner = self.values['keypoint_planner']
        self.ready_pose = params.arm_kinematics(planner, 'keypoint_planner').fk(
            np.array(self.values['fake_panda']['initial_positions']))
        self.exit_code: int | None = None
        self.nodes: dict[str, int] = {}
        self._exits = ExitStack()

    def __enter__(self) -> 'Stack':
        from sclerp_mpc_ros.tools.ros_node import tool_node
        os.environ.setdefault('ROS_DOMAIN_ID', str(60 + os.getpid() % 40))
        with ExitStack() as exits:
            log = exits.enter_context(open(self.log, 'w'))
            command = [sys.executable, '-m', 'sclerp_mpc_ros.tools.cli', 'bringup']
            for path in self.params_files:
                command += ['--params', str(path)]
            self.bringup = subprocess.Popen(command, env=child_environment(), stdout=log,
                                            stderr=subprocess.STDOUT)
            exits.callback(self._stop)
            node = exits.enter_context(tool_node('sclerp_soak'))
            self.client = SoakClient(node, self.values['keypoint_planner']['base_frame'],
                                     self.priority)
            exits.callback(self.client.close)
            self._wait_until_ready()
            self._exits = exits.pop_all()
        return self

    def __exit__(self, *_exc) -> None:
        self._exits.close()

    def _stop(self) -> None:
        self.exit_code = stop_process(self.bringup, 'bringup', STOP_TIMEOUT)

    def _wait_until_ready(self) -> None:
        client, deadline = self.client, time.monotonic() + READY_TIMEOUT
        while not (client.ready and client.publisher.get_subscription_count() >= 1
                   and len(node_processes(self.bringup.pid)) == len(NODES)):
            if time.monotonic() > deadline or self.bringup.poll() is not None:
                raise RuntimeError(f'the stack was not ready within {READY_TIMEOUT:g} s '
                                   f'(see {self.log})')
            time.sleep(0.1)
        self.nodes = node_processes(self.bringup.pid)

    def arm_counters(self) -> dict:
        """Return the arm's last status and its violation counters (-1: not reported)."""
        message, values = self.client.arm
        return {'status': message, **{key: int(values.get(key, -1)) for key in (
            'joint_limit_violations', 'violations_at_missed_commands', 'missed_commands')}}


def measure(duration: float, bursts: int | None = None, warm_up: float | None = None,
            logs: str | None = None, seed: int = 0) -> dict:
    """
    Bring the stack up, run the soak for ``duration`` [s], stop it; the figures.

    Defaults: one burst a minute, at least three; a warm-up of 30 s, at most a quarter of the
    run; bringup.log in ``logs`` (default a temporary folder). The installed parameters.
    """
    bursts = max(3, int(duration // 60) - 1) if bursts is None else bursts
    warm_up = min(30.0, duration / 4) if warm_up is None else warm_up
    with tempfile.TemporaryDirectory(prefix='sclerp_soak_') as scratch:
        folder = Path(logs or scratch)
        folder.mkdir(parents=True, exist_ok=True)
        with Stack(folder / 'bringup.log') as stack:
            run = _Soak(stack.client, stack.bringup, stack.nodes, stack.ready_pose, seed)
            figures = run.run(duration, bursts)
            figures['rates_hz'] = rates(stack.client.counts, run.start + warm_up,
                                        run.start + figures['duration_s'])
            figures['rss_mb'] = memory(figures.pop('rss_samples'), warm_up)
            time.sleep(0.3)   # the arm's status comes every 0.1 s
            figures['arm'] = stack.arm_counters()
        figures['logged'] = logged(folder / 'bringup.log')
    values = stack.values
    nominal = {topics.JOINT_STATES: 1.0 / values['fake_panda']['period'],
               topics.TWIST: 1.0 / values['mpc']['period']}
    for name, rate in figures['rates_hz'].items():
        rate['nominal'] = nominal[name]
    return {**figures, 'bringup_exit': stack.exit_code, 'warm_up_s': warm_up}
