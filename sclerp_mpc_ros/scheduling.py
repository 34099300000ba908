"""
Scheduling priority of a process whose loop, or whose answers, have a deadline.

Linux sets the policy per thread, and a new thread inherits it from the
thread that creates it: called before ``rclpy.init``, :func:`raise_priority` reaches the DDS
threads that receive the other processes' messages too, not only the thread that spins.
Used by the nodes (``nodes.base.raise_priority``: the arm, the controller and the MPC
at ``SCHED_FIFO`` 10, 5 and 3) and the recorder (``sclerp-mpc record
--priority``).
"""
from __future__ import annotations

import os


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
