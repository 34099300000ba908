"""
ROS environment of the test session.

The cascade's DDS defaults (sclerp_mpc_ros.middleware: ROS_AUTOMATIC_DISCOVERY_RANGE
LOCALHOST; a value the user set, e.g. SUBNET, is kept) and a ROS_DOMAIN_ID of the tests' own,
derived from the pid in 1..100, so parallel sessions and other agents' nodes never see each
other. Every subprocess gets this environment through :func:`ros_env` / the ``ros_popen``
fixture.

Every test of a module that imports ROS at its top (:func:`imports_ros`) carries the ``ros``
marker, as do the tests marked so in other modules; when ``-m`` deselects ``ros`` those
modules are not even imported, so ``pytest -m "not ros"`` loads no rclpy.
"""
from __future__ import annotations

import ast
import functools
import os
from pathlib import Path
import queue
import re
import subprocess
import sys
import threading
import time

from _pytest.mark.expression import Expression
import pytest
from sclerp_mpc_ros.middleware import apply_dds_defaults, dds_defaults, DEFAULTED_VARIABLE

DOMAIN_ID = 1 + os.getpid() % 100
ROS_IMPORTS = ('rclpy', 'launch', 'launch_ros', 'ros_cascade', 'sclerp_mpc_ros.nodes')
"""Modules that need ROS (with any ``*_msgs`` package); the package's nodes import rclpy."""


@functools.lru_cache(maxsize=None)
def imports_ros(path: Path) -> bool:
    """Return whether test module ``path`` imports one of :data:`ROS_IMPORTS` at its top."""
    if not (path.name.startswith('test_') and path.suffix == '.py'):
        return False
    names = []
    for node in ast.parse(path.read_text(encoding='utf-8')).body:
        if isinstance(node, ast.Import):
            names += [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.append(node.module)
    return any(name.split('.')[0].endswith('_msgs')
               or any(name == root or name.startswith(f'{root}.') for root in ROS_IMPORTS)
               for name in names)


def _ros_deselected(config: pytest.Config) -> bool:
    """Return whether the ``-m`` expression rejects a test whose one mark is ``ros``."""
    expression = config.getoption('markexpr')
    return bool(expression) and not Expression.compile(expression).evaluate(
        lambda name, **_: name == 'ros')


def pytest_ignore_collect(collection_path, config):
    """Skip importing a ROS test module when ``-m`` deselects ``ros``."""
    if imports_ros(Path(collection_path)) and _ros_deselected(config):
        return True
    return None


def pytest_itemcollected(item):
    """Mark every test of a ROS test module ``ros``."""
    if imports_ros(Path(item.path)):
        item.add_marker(pytest.mark.ros)


def ros_env(**extra: str) -> dict[str, str]:
    """Return the environment for a subprocess that touches DDS (plus ``extra``)."""
    env = dict(os.environ)
    apply_dds_defaults(env)
    env['ROS_DOMAIN_ID'] = os.environ.get('ROS_DOMAIN_ID', str(DOMAIN_ID))
    env.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
    env['PYTHONUNBUFFERED'] = '1'
    env.update(extra)
    return env


def may_use_fifo() -> bool:
    """Whether a process started from here may run at ``SCHED_FIFO`` (root, CAP_SYS_NICE)."""
    probe = subprocess.run(['python3', '-c', 'import os; os.sched_setscheduler('
                            '0, os.SCHED_FIFO, os.sched_param(1))'], capture_output=True)
    return probe.returncode == 0


def thread_scheduling(pid: int) -> dict[int, tuple[str, int, int]]:
    """``{thread id: (name, policy, priority)}`` of every thread of ``pid`` (``/proc``)."""
    out = {}
    for task in Path(f'/proc/{pid}/task').iterdir():
        tid = int(task.name)
        try:
            out[tid] = ((task / 'comm').read_text().strip(), os.sched_getscheduler(tid),
                        os.sched_getparam(tid).sched_priority)
        except (FileNotFoundError, ProcessLookupError):   # the thread ended meanwhile
            continue
    return out


def python_module(module: str, *args: str) -> list[str]:
    """``python -m module args`` with the test interpreter (the venv's)."""
    return [sys.executable, '-m', module, *map(str, args)]


@pytest.fixture(scope='session', autouse=True)
def ros_environment():
    """Set the session's DDS defaults (where unset) and domain id in ``os.environ``."""
    with pytest.MonkeyPatch.context() as patch:
        defaults = apply_dds_defaults(dict(os.environ))   # marked, as the tools' parents do
        for name in (*dds_defaults(), DEFAULTED_VARIABLE):
            if name in defaults and defaults[name] != os.environ.get(name):
                patch.setenv(name, defaults[name])
        patch.setenv('ROS_DOMAIN_ID', str(DOMAIN_ID))
        if 'RMW_IMPLEMENTATION' not in os.environ:
            patch.setenv('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
        yield ros_env()


@pytest.fixture
def ros_popen():
    """
    Start subprocesses with the :func:`ros_env` environment.

    Call it as ``ros_popen(argv, **popen_kwargs)``.

    Processes still running at the end of the test are killed (by their pid) and reaped.
    """
    started: list[subprocess.Popen] = []

    def start(argv, **kwargs):
        kwargs.setdefault('env', ros_env())
        process = subprocess.Popen(argv, **kwargs)
        started.append(process)
        return process

    yield start
    for process in started:
        if process.poll() is None:
            process.kill()
        try:
            process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            pass
        for stream in (process.stdout, process.stderr):
            if stream is not None:
                stream.close()


class ContextNode:
    """
    A node in a private rclpy Context, with a background thread that the subclass starts.

    The publishers and stubs of the tool tests share this set-up and tear-down.
    """

    def __init__(self, name: str) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.signals import SignalHandlerOptions
        self._rclpy = rclpy
        self.context = Context()
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node(name, context=self.context,
                                      start_parameter_services=False)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self, target) -> None:
        """Run ``target`` (a loop that checks ``self._stop``) in a daemon thread."""
        self._thread = threading.Thread(target=target, daemon=True)
        self._thread.start()

    def spin(self) -> None:
        """Spin the node (a SingleThreadedExecutor, with a timeout) in the daemon thread."""
        from rclpy.executors import SingleThreadedExecutor
        executor = SingleThreadedExecutor(context=self.context)
        executor.add_node(self.node)

        def loop() -> None:
            while not self._stop.is_set():
                executor.spin_once(timeout_sec=0.05)
        self.start(loop)

    def close(self) -> None:
        """Stop the thread, destroy the node, shut the context down."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
        self.node.destroy_node()
        self._rclpy.try_shutdown(context=self.context)


def wait_for(predicate, timeout: float) -> bool:
    """Poll ``predicate`` every 20 ms until it holds (True) or ``timeout`` [s] passes."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.02)
    return False


def read_lines(process) -> 'queue.Queue':
    """Collect the text lines of ``process.stdout`` in a queue (None after the last one)."""
    lines: queue.Queue = queue.Queue()

    def read():
        for line in process.stdout:
            lines.put(line.rstrip('\n'))
        lines.put(None)
    threading.Thread(target=read, daemon=True).start()
    return lines


def wait_for_line(lines: 'queue.Queue', seen: list, pattern: str, timeout: float = 15.0) -> str:
    """Return the first line (seen, or arriving within ``timeout``) matching the regex."""
    for line in seen:
        if re.search(pattern, line):
            return line
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            line = lines.get(timeout=max(0.01, deadline - time.monotonic()))
        except queue.Empty:
            break
        if line is None:
            break
        seen.append(line)
        if re.search(pattern, line):
            return line
    pytest.fail(f'no line matching {pattern!r} in {timeout} s; output: {seen}')
