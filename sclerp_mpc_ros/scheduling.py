"""
Scheduling priority of a process whose loop, or whose answers, have a deadline.

Linux sets the policy per thread, and a new thread inherits it from the
thread that creates it: called before ``rclpy.init``, :func:`raise_priority` reaches the DDS
threads that receive the other processes' messages too, not only the thread that spins.
Used by the nodes (``nodes.base.raise_priority``: the arm, the controller and the MPC
at ``SCHED_FIFO`` 10, 5 and 3; the planner's DDS reception threads only, at 2) and the
recorder (``sclerp-mpc record --priority``), which raise their DDS reception threads by
name (:func:`raise_reception_threads`).
"""
from __future__ import annotations

from collections.abc import Callable
import os
from pathlib import Path
import re

RECEPTION_THREAD = re.compile(r'dds\.(shm|udp|tcp)\.\d+')
"""Fast DDS's names of its transports' reception threads, one per port
(``dds.shm.<port>``, ``dds.udp.<port>``, ``dds.tcp.<port>``). Its other threads (timed
events, the shared-memory watchdog, asynchronous writers) are not among them."""


def raise_priority(realtime: int = 0) -> str | None:
    """
    Run the calling thread, and the threads it starts, at ``SCHED_FIFO``.

    ``realtime`` > 0 asks for ``SCHED_FIFO`` at that priority (1-99); zero changes nothing.
    Returns the reason when the permission is missing (not root, no ``CAP_SYS_NICE``) or
    the platform has no such call: the process then runs at the normal priority and its
    caller says so.
    """
    try:
        if realtime > 0:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(realtime))
    except (OSError, AttributeError) as error:
        return f'cannot raise the process priority: {error}'
    return None


def raise_threads(named: Callable[[str], bool], realtime: int) -> list[str]:
    """
    Run this process's threads whose name ``named`` accepts at ``SCHED_FIFO`` ``realtime``.

    A thread's name is its ``/proc/self/task/<tid>/comm`` (15 characters at most). Returns
    the names of the threads raised; Linux only. Raises ``OSError`` without the permission.
    """
    raised = []
    for task in Path('/proc/self/task').iterdir():
        try:
            name = (task / 'comm').read_text(encoding='utf-8').strip()
        except FileNotFoundError:   # the thread ended meanwhile
            continue
        if named(name):
            os.sched_setscheduler(int(task.name), os.SCHED_FIFO, os.sched_param(realtime))
            raised.append(name)
    return raised


def raise_reception_threads(realtime: int) -> list[str]:
    """
    Run this process's DDS reception threads (:data:`RECEPTION_THREAD`) at ``SCHED_FIFO``.

    A reception thread takes each sample in as it comes (and stamps its reception time); as
    a shared-memory listener it must also wake within Fast DDS's health check, or a peer
    that opens its port sleeps with every publisher of the peer waiting (docs/nodes.md,
    "Middleware"). Called once they exist (after the node is created). Returns the names
    raised; raises ``OSError`` without the permission.
    """
    return raise_threads(lambda name: RECEPTION_THREAD.fullmatch(name) is not None, realtime)


def reception_threads_refusal(realtime: int) -> str | None:
    """
    :func:`raise_reception_threads`, reporting instead of raising: None once they run at it.

    Else the reason: the permission is missing, or no such thread was found (another
    middleware than Fast DDS), for the caller to log as a warning.
    """
    try:
        raised = raise_reception_threads(realtime)
    except OSError as error:
        return f'cannot raise the DDS reception threads: {error}'
    return None if raised else 'no Fast DDS reception thread found to raise'
