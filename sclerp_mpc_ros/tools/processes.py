"""
Child processes supervised as launch does: output forwarded, signals escalated, respawned.

:func:`supervise` runs ``{name: argv}`` (``sclerp-mpc bringup`` runs the nodes with it; any
commands will do). Each child's output lines are forwarded with a ``[name]`` prefix;
SIGINT/SIGTERM are forwarded as SIGINT, then SIGTERM and SIGKILL after grace periods; a child
that dies is reported and the others keep running. With ``respawn`` a child that exits before
the stop is started again, with the same command, environment and CPUs, after
``respawn_delay`` seconds (launch's ``respawn``/``respawn_delay``); a child that exits
:data:`RESPAWN_LIMIT` times in a row within :data:`QUICK_EXIT` seconds of its start (bad
parameters, say) is given up on.

Exit status: 0 every child exited by itself with status 0; 1 a child failed (could not
start, exited non-zero or was killed before the stop, also when it was restarted, or ignored
SIGINT and had to be terminated); 128 + N stopped cleanly by signal N (130 Ctrl-C, 143
SIGTERM).
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
import os
import signal
import subprocess
import sys
import threading
import time
from typing import TextIO

from sclerp_mpc_ros.middleware import apply_dds_defaults
from sclerp_mpc_ros.tools.common import EXIT_FAILED, EXIT_OK

PR_SET_PDEATHSIG = 1
RESPAWN_DELAY = 1.0
"""Seconds between a child's exit and its restart (launch's respawn_delay)."""
QUICK_EXIT = 10.0
"""A run shorter than this [s] is a quick exit."""
RESPAWN_LIMIT = 3
"""Quick exits in a row after which a child is not restarted again."""


def child_environment(base: Mapping[str, str] | None = None) -> dict[str, str]:
    """
    Return the nodes' environment.

    The cascade's DDS defaults (:mod:`~sclerp_mpc_ros.middleware`) where the user set none,
    Fast DDS unless the user chose another RMW, unbuffered Python output.
    """
    env = dict(os.environ if base is None else base)
    apply_dds_defaults(env)
    env.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
    env['PYTHONUNBUFFERED'] = '1'
    return env


def stop_process(process: subprocess.Popen, name: str, timeout: float) -> int:
    """
    Stop ``process`` with SIGINT, kill it after ``timeout`` [s]; return its exit status.

    A process killed is reported on stderr as ``name``.
    """
    if process.poll() is None:
        process.send_signal(signal.SIGINT)
        try:
            process.wait(timeout)
        except subprocess.TimeoutExpired:
            print(f'{name} did not stop in {timeout} s: killed', file=sys.stderr)
            process.kill()
            process.wait()
    return process.returncode


def _child_setup(cpus: frozenset[int] | None):
    """
    Return the preexec function of a child: SIGTERM if the supervisor dies, its CPUs.

    Linux only (``prctl``, ``sched_setaffinity``); elsewhere nothing is set.
    """
    if not sys.platform.startswith('linux'):
        return None
    try:
        import ctypes
        prctl = ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        prctl = None
    parent = os.getpid()

    def setup() -> None:  # takes no lock: a respawn forks while the output readers run
        if prctl is not None:
            prctl(PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
            if os.getppid() != parent:  # the supervisor died before prctl
                os._exit(1)
        if cpus:
            os.sched_setaffinity(0, cpus)
    return setup


class _Child:
    def __init__(self, name: str, argv: Sequence[str]) -> None:
        self.name, self.argv = name, list(argv)
        self.process: subprocess.Popen | None = None
        self.returncode: int | None = None
        self.started = 0.0
        self.restart_at: float | None = None  # monotonic time of a pending respawn
        self.quick_exits = 0                  # exits in a row within QUICK_EXIT of the start

    @property
    def alive(self) -> bool:
        return self.process is not None and self.returncode is None


class Supervisor:
    """
    Runs ``commands`` as child processes; see :func:`supervise`.

    Each child runs in its own process group (a terminal Ctrl-C reaches only the supervisor,
    which forwards it once) and dies with the supervisor (PR_SET_PDEATHSIG) even if the
    supervisor is killed with SIGKILL. With ``respawn`` a child that exits before the stop is
    started again ``respawn_delay`` seconds later, unless it exited ``respawn_limit`` times in a
    row within ``quick_exit`` seconds of its start.
    """

    def __init__(self, commands: Mapping[str, Sequence[str]], *,
                 env: Mapping[str, str] | None = None, grace: float = 5.0,
                 term_grace: float = 2.0, out: TextIO | None = None,
                 poll: float = 0.05, tag: str = 'bringup',
                 affinity: Mapping[str, frozenset[int]] | None = None,
                 respawn: bool = False, respawn_delay: float = RESPAWN_DELAY,
                 quick_exit: float = QUICK_EXIT, respawn_limit: int = RESPAWN_LIMIT) -> None:
        self.children = [_Child(name, argv) for name, argv in commands.items()]
        self.respawn, self.respawn_delay = respawn, respawn_delay
        self.quick_exit, self.respawn_limit = quick_exit, respawn_limit
        self.readers: list[threading.Thread] = []
        self.affinity = dict(affinity or {})
        self.env = child_environment(env)
        self.grace, self.term_grace, self.poll = grace, term_grace, poll
        self.out = out if out is not None else sys.stdout
        self.tag = tag
        self.lock = threading.Lock()
        self.stop_signal: int | None = None
        self.signal_count = 0
        self.failed = False

    # -------------------------------------------------------------------- output
    def say(self, text: str) -> None:
        self._write(f'[{self.tag}] {text}\n')

    def _write(self, text: str) -> None:
        with self.lock:
            self.out.write(text)
            self.out.flush()

    def _forward(self, child: _Child) -> None:
        prefix = f'[{child.name}] '
        for raw in child.process.stdout:
            self._write(prefix + raw.decode('utf-8', errors='replace').rstrip('\r\n') + '\n')

    # ------------------------------------------------------------------- signals
    def request_stop(self, signum: int, _frame=None) -> None:
        """Signal handler: the first signal starts the stop, a further one escalates it."""
        self.signal_count += 1
        if self.stop_signal is None:
            self.stop_signal = signum

    def _send(self, child: _Child, signum: int) -> None:
        try:
            os.killpg(child.process.pid, signum)
        except (ProcessLookupError, PermissionError):
            try:
                child.process.send_signal(signum)
            except ProcessLookupError:
                pass

    # ----------------------------------------------------------------------- run
    def _spawn(self, child: _Child, verb: str = 'started') -> bool:
        """Start ``child``'s process (its command, the environment, its CPUs); say so."""
        try:
            child.process = subprocess.Popen(
                child.argv, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT, env=self.env, process_group=0,
                preexec_fn=_child_setup(self.affinity.get(child.name)))
        except OSError as error:
            self.failed = True
            child.process = None
            self.say(f'{child.name} failed to start: {error}')
            return False
        child.returncode, child.started = None, time.monotonic()
        self.say(f'{verb} {child.name} (pid {child.process.pid}): ' + ' '.join(child.argv))
        return True

    def _read(self, child: _Child) -> None:
        reader = threading.Thread(target=self._forward, args=(child,),
                                  name=f'output-{child.name}', daemon=True)
        reader.start()
        self.readers.append(reader)

    def start(self) -> None:
        started = [child for child in self.children if self._spawn(child)]
        # Readers after every first fork: no thread runs while those children are forked.
        for child in started:
            self._read(child)

    def _respawn_note(self, child: _Child, after: float) -> str:
        """Schedule ``child``'s restart, or give it up; the words that say which."""
        child.quick_exits = child.quick_exits + 1 if after < self.quick_exit else 0
        if child.quick_exits >= self.respawn_limit:
            return (f'; not restarted: it exited {child.quick_exits} times in a row within '
                    f'{self.quick_exit:g} s of its start')
        child.restart_at = time.monotonic() + self.respawn_delay
        return f'; restarting it in {self.respawn_delay:g} s'

    def _reap(self) -> None:
        for child in self.children:
            if not child.alive:
                continue
            code = child.process.poll()
            if code is None:
                continue
            child.returncode = code
            after = time.monotonic() - child.started
            how = (f'killed by {signal.Signals(-code).name}' if code < 0
                   else f'exited with code {code}')
            if self.stop_signal is None:
                if code != 0:
                    self.failed = True
                others = [c.name for c in self.children if c.alive]
                rest = f'; still running: {", ".join(others)}' if others else ''
                note = self._respawn_note(child, after) if self.respawn else ''
                self.say(f'{child.name} {how} after {after:.1f} s{rest}{note}')
            else:
                self.say(f'{child.name} {how}')

    def _restarts(self) -> None:
        """Start the children whose restart is due; once stopping, cancel the pending ones."""
        now = time.monotonic()
        for child in self.children:
            if child.restart_at is None:
                continue
            if self.stop_signal is not None:
                child.restart_at = None
                self.say(f'{child.name} not restarted: stopping')
            elif now >= child.restart_at:
                child.restart_at = None
                if self._spawn(child, 'restarted'):
                    self._read(child)

    def run(self) -> int:
        """Start the children and wait until all of them have exited; the exit status."""
        self.start()
        phase, deadline = 0, 0.0  # 0 running, 1 SIGINT sent, 2 SIGTERM sent, 3 SIGKILL
        escalated_at = 0
        while True:
            self._reap()
            self._restarts()
            alive = [c for c in self.children if c.alive]
            if not alive and all(c.restart_at is None for c in self.children):
                break
            now = time.monotonic()
            if self.stop_signal is not None and phase == 0:
                self.say(f'{signal.Signals(self.stop_signal).name} received: stopping '
                         f'{", ".join(c.name for c in alive)} (SIGINT, SIGTERM after '
                         f'{self.grace:g} s, SIGKILL {self.term_grace:g} s later)')
                for child in alive:
                    self._send(child, signal.SIGINT)
                phase, deadline, escalated_at = 1, now + self.grace, self.signal_count
            elif phase in (1, 2) and (now >= deadline or self.signal_count > escalated_at):
                escalated_at = self.signal_count
                signum = signal.SIGTERM if phase == 1 else signal.SIGKILL
                self.failed = True
                self.say(f'{", ".join(c.name for c in alive)} still running: '
                         f'sending {signum.name}')
                for child in alive:
                    self._send(child, signum)
                phase, deadline = phase + 1, now + self.term_grace
            time.sleep(self.poll)
        for reader in self.readers:
            reader.join(timeout=2.0)
        if self.failed:
            code = EXIT_FAILED
        elif self.stop_signal is not None:
            code = 128 + int(self.stop_signal)
        else:
            code = EXIT_OK
        self.say(f'all nodes stopped; exit status {code}')
        return code


def supervise(commands: Mapping[str, Sequence[str]], *, env: Mapping[str, str] | None = None,
              grace: float = 5.0, term_grace: float = 2.0, out: TextIO | None = None,
              install_signal_handlers: bool = True, poll: float = 0.05,
              affinity: Mapping[str, frozenset[int]] | None = None, respawn: bool = False,
              respawn_delay: float = RESPAWN_DELAY, quick_exit: float = QUICK_EXIT,
              respawn_limit: int = RESPAWN_LIMIT) -> int:
    """
    Run ``{name: argv}`` as supervised child processes until all have exited.

    SIGINT and SIGTERM (handlers installed for the call when ``install_signal_handlers``
    and in the main thread) stop the children: SIGINT to each, SIGTERM to those still
    running after ``grace`` seconds, SIGKILL ``term_grace`` seconds later; a second signal
    skips the current wait. ``respawn``: see :class:`Supervisor`. Returns the exit status
    described in the module docstring.
    """
    supervisor = Supervisor(commands, env=env, grace=grace, term_grace=term_grace, out=out,
                            poll=poll, affinity=affinity, respawn=respawn,
                            respawn_delay=respawn_delay, quick_exit=quick_exit,
                            respawn_limit=respawn_limit)
    previous = {}
    if install_signal_handlers and threading.current_thread() is threading.main_thread():
        previous = {s: signal.signal(s, supervisor.request_stop)
                    for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        return supervisor.run()
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
