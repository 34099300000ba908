"""
``sclerp-mpc bringup``: the four nodes as supervised processes (no ``ros2 launch`` needed).

Each node runs its console script with ``--ros-args --params-file FILE``, FILE being the
installed config merged with the ``--params`` files (validated first). Output lines are
forwarded with a ``[node]`` prefix; SIGINT/SIGTERM are forwarded as SIGINT, then SIGTERM
and SIGKILL after grace periods; a node that dies is reported and the others keep running.
With ``--affinity auto`` (the default) the kinematic_controller runs alone on the last CPU
and the other nodes on the rest (:func:`cpu_plan`).

Exit status: 0 every node exited by itself with status 0; 1 a node failed (could not
start, exited non-zero or was killed before the stop, or ignored SIGINT and had to be
terminated); 128 + N stopped cleanly by signal N (130 Ctrl-C, 143 SIGTERM); 2 bad input.
"""
from __future__ import annotations

import argparse
from collections.abc import Mapping, Sequence
import os
from pathlib import Path
import signal
import subprocess
import sys
import tempfile
import threading
import time
from typing import TextIO

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2
PACKAGE = 'sclerp_mpc_ros'
NODES = ('fake_panda', 'kinematic_controller', 'mpc', 'keypoint_planner')
"""Start order: the arm first, the planner (which waits for a request) last."""
PR_SET_PDEATHSIG = 1


def child_environment(base: Mapping[str, str] | None = None) -> dict[str, str]:
    """
    Return the nodes' environment.

    DDS on this machine unless the user set a discovery range, Fast DDS unless the user
    chose another RMW, unbuffered Python output.
    """
    env = dict(os.environ if base is None else base)
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    env.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
    env['PYTHONUNBUFFERED'] = '1'
    return env


def node_executable(name: str) -> list[str]:
    """
    Return how to start node ``name``.

    Its console script next to ``sys.executable`` (venv/bin), else the ament layout
    ``<prefix>/lib/sclerp_mpc_ros/<name>``, else the interpreter running the node
    module's ``main``.
    """
    for candidate in (Path(sys.executable).parent / name,
                      Path(sys.prefix) / 'lib' / PACKAGE / name):
        if candidate.is_file() and os.access(candidate, os.X_OK):
            return [str(candidate)]
    return [sys.executable, '-c',
            f'import sys; from {PACKAGE}.nodes.{name} import main; sys.exit(main())']


def node_commands(params_file: str | Path, nodes: Sequence[str] = NODES) -> dict[str, list[str]]:
    """``{node: argv}`` of the nodes with the standard ROS arguments."""
    return {name: [*node_executable(name), '--ros-args', '--params-file', str(params_file)]
            for name in nodes}


def write_effective_parameters(values: Mapping[str, Mapping], folder: str | Path) -> Path:
    """Write validated ``values`` as a ROS parameter file in ``folder``; return its path."""
    from sclerp_mpc_ros.core import params
    from sclerp_mpc_ros.tools import outputs
    path = Path(folder) / 'sclerp_mpc_params.yaml'
    outputs.write_yaml(path, params.to_parameter_document(values))
    return path


CONTROLLER = 'kinematic_controller'


def cpu_plan(nodes: Sequence[str], available: Sequence[int] | None = None
             ) -> dict[str, frozenset[int]]:
    """
    Return the CPUs of each process with ``--affinity auto``: the controller gets one alone.

    The controller answers every joint state within the arm's 1 ms period; sharing its CPU
    with the arm (which preempts it at SCHED_FIFO every millisecond), the MPC and a recorder
    makes it late (docs/benchmarks.md). With two or more CPUs it runs on the last one and
    every other process (the other nodes, ``'others'``: a recorder) on the rest; with one CPU
    nothing is pinned (an empty plan).
    """
    cpus = sorted(os.sched_getaffinity(0) if available is None else available)
    if len(cpus) < 2 or CONTROLLER not in nodes:
        return {}
    alone, rest = frozenset(cpus[-1:]), frozenset(cpus[:-1])
    return {name: alone if name == CONTROLLER else rest for name in (*nodes, 'others')}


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

    def setup() -> None:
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
        self.reader: threading.Thread | None = None

    @property
    def alive(self) -> bool:
        return self.process is not None and self.returncode is None


class Supervisor:
    """
    Runs ``commands`` as child processes; see :func:`supervise`.

    Each child runs in its own process group (a terminal Ctrl-C reaches only the supervisor,
    which forwards it once) and dies with the supervisor (PR_SET_PDEATHSIG) even if the
    supervisor is killed with SIGKILL.
    """

    def __init__(self, commands: Mapping[str, Sequence[str]], *,
                 env: Mapping[str, str] | None = None, grace: float = 5.0,
                 term_grace: float = 2.0, out: TextIO | None = None,
                 poll: float = 0.05, tag: str = 'bringup',
                 affinity: Mapping[str, frozenset[int]] | None = None) -> None:
        self.children = [_Child(name, argv) for name, argv in commands.items()]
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
    def start(self) -> None:
        for child in self.children:
            try:
                child.process = subprocess.Popen(
                    child.argv, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                    stderr=subprocess.STDOUT, env=self.env, process_group=0,
                    preexec_fn=_child_setup(self.affinity.get(child.name)))
            except OSError as error:
                self.failed = True
                self.say(f'{child.name} failed to start: {error}')
                continue
            child.started = time.monotonic()
            self.say(f'started {child.name} (pid {child.process.pid}): '
                     + ' '.join(child.argv))
        # Readers after every fork: no thread runs while a child is being forked.
        for child in self.children:
            if child.process is not None:
                child.reader = threading.Thread(target=self._forward, args=(child,),
                                                name=f'output-{child.name}', daemon=True)
                child.reader.start()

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
                self.say(f'{child.name} {how} after {after:.1f} s{rest}')
            else:
                self.say(f'{child.name} {how}')

    def run(self) -> int:
        """Start the children and wait until all of them have exited; the exit status."""
        self.start()
        phase, deadline = 0, 0.0  # 0 running, 1 SIGINT sent, 2 SIGTERM sent, 3 SIGKILL
        escalated_at = 0
        while True:
            self._reap()
            alive = [c for c in self.children if c.alive]
            if not alive:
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
        for child in self.children:
            if child.reader is not None:
                child.reader.join(timeout=2.0)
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
              affinity: Mapping[str, frozenset[int]] | None = None) -> int:
    """
    Run ``{name: argv}`` as supervised child processes until all have exited.

    SIGINT and SIGTERM (handlers installed for the call when ``install_signal_handlers``
    and in the main thread) stop the children: SIGINT to each, SIGTERM to those still
    running after ``grace`` seconds, SIGKILL ``term_grace`` seconds later; a second signal
    skips the current wait. Returns the exit status described in the module docstring.
    """
    supervisor = Supervisor(commands, env=env, grace=grace, term_grace=term_grace, out=out,
                            poll=poll, affinity=affinity)
    previous = {}
    if install_signal_handlers and threading.current_thread() is threading.main_thread():
        previous = {s: signal.signal(s, supervisor.request_stop)
                    for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        return supervisor.run()
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


def command_bringup(args) -> int:
    """Validate the parameters, write the effective file, supervise the nodes."""
    from sclerp_mpc_ros.core import params
    try:
        values = params.load_parameters(args.params or [])
    except (params.ParameterError, FileNotFoundError) as error:
        print(f'error: {error}', file=sys.stderr)
        return EXIT_BAD_INPUT
    with tempfile.TemporaryDirectory(prefix='sclerp_mpc_bringup_') as folder:
        params_file = write_effective_parameters(values, folder)
        if args.write_params:
            Path(args.write_params).write_text(params_file.read_text(encoding='utf-8'),
                                               encoding='utf-8')
        env = child_environment()
        nodes = args.nodes or NODES
        plan = cpu_plan(nodes) if args.affinity == 'auto' else {}
        pinned = ', '.join(f'{name} {sorted(plan[name])}' for name in nodes if name in plan)
        print(f'[bringup] parameters: {params.default_config_path()}'
              + ''.join(f' + {p}' for p in args.params or []) + f' -> {params_file}; '
              f'ROS_AUTOMATIC_DISCOVERY_RANGE={env["ROS_AUTOMATIC_DISCOVERY_RANGE"]} '
              f'ROS_DOMAIN_ID={env.get("ROS_DOMAIN_ID", "0")} '
              f'RMW_IMPLEMENTATION={env["RMW_IMPLEMENTATION"]}; '
              f'CPUs: {pinned or "not pinned"}', flush=True)
        return supervise(node_commands(params_file, nodes), env=env, grace=args.grace,
                         affinity=plan)


def _non_negative(text: str) -> float:
    value = float(text)
    if not 0.0 <= value < float('inf'):
        raise argparse.ArgumentTypeError(f'must be >= 0, got {text}')
    return value


def register(subparsers) -> None:
    """Add ``bringup`` to the sub-commands of ``sclerp-mpc``."""
    parser = subparsers.add_parser('bringup', help='start and supervise the four nodes',
                                   description=__doc__.split('\n\n')[1])
    parser.add_argument('--params', action='append', metavar='FILE',
                        help='parameter YAML merged over the installed config (repeatable)')
    parser.add_argument('--nodes', nargs='+', choices=NODES, metavar='NODE',
                        help=f'start only these nodes (default: all of {", ".join(NODES)})')
    parser.add_argument('--grace', type=_non_negative, default=5.0, metavar='S',
                        help='seconds between the forwarded SIGINT and SIGTERM (default 5)')
    parser.add_argument('--affinity', choices=('auto', 'none'), default='auto',
                        help='auto: the kinematic_controller alone on the last CPU, the '
                             'other nodes on the rest (with 2 or more CPUs); none: no pinning')
    parser.add_argument('--write-params', metavar='FILE',
                        help='also save the effective parameter file here')
    parser.set_defaults(run=command_bringup)


def main(argv: list[str] | None = None) -> int:
    """``python -m sclerp_mpc_ros.tools.bringup`` (the same as ``sclerp-mpc bringup``)."""
    from sclerp_mpc_ros.tools import cli
    return cli.main(['bringup', *(sys.argv[1:] if argv is None else argv)])


if __name__ == '__main__':
    sys.exit(main())
