"""
Executors for running several cascade nodes in one process.

rclpy 7.1.6's ``MultiThreadedExecutor`` re-yields a ready task that waits in the thread
pool's queue, and re-submits it at once (ros2/rclpy#1452, fixed upstream by ros2/rclpy#1547
after this release): its spin thread then loops holding the GIL while the workers wait, and
1 kHz callbacks fall to a few hertz. :class:`MultiThreadedExecutor` below is rclpy's with that
one behaviour changed: a task already submitted and not yet started is not submitted again,
and the spin thread yields the GIL instead.
"""
from __future__ import annotations

import time

from rclpy.executors import ConditionReachedException, ExternalShutdownException
from rclpy.executors import MultiThreadedExecutor as _RclpyMultiThreadedExecutor
from rclpy.executors import ShutdownException, TimeoutException
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

InvalidHandle = _rclpy.InvalidHandle

QUEUED_TASK_BACKOFF = 1e-4
"""Time [s] the spin thread sleeps when the only ready work is already queued."""


class MultiThreadedExecutor(_RclpyMultiThreadedExecutor):
    """rclpy's MultiThreadedExecutor without the re-submission of queued tasks."""

    def _spin_once_impl(self, timeout_sec=None, wait_condition=lambda: False) -> None:
        try:
            handler, _, _ = self.wait_for_ready_callbacks(timeout_sec, None, wait_condition)
        except (ExternalShutdownException, ShutdownException, TimeoutException,
                ConditionReachedException):
            return
        for future in [f for f in self._futures if f.done()]:
            self._futures.remove(future)
            try:
                future.result()  # raise any exception of a callback, as rclpy does
            except InvalidHandle:
                pass  # its node was destroyed while the callback ran: nothing to report
        if any(future is handler for future in self._futures):
            time.sleep(QUEUED_TASK_BACKOFF)  # queued, not started: let a worker take it
            return
        self._executor.submit(handler)
        self._futures.append(handler)

    def shutdown(self, timeout_sec: float | None = None) -> bool:
        """
        Shut down, then collect the callbacks that ended with an error meanwhile.

        A callback that was running when its node was destroyed ends with ``InvalidHandle``;
        it is collected here (and logged nowhere) instead of being reported by the garbage
        collector as an exception that was never retrieved.
        """
        done = super().shutdown(timeout_sec)
        self._executor.shutdown(wait=True)   # no callback runs after this
        for future in self._futures:
            if future.done():
                try:
                    future.result()
                except InvalidHandle:
                    pass  # retrieved: its node was destroyed
        with self._tasks_lock:
            tasks = [task for task, _, _ in self._tasks]
        for task in tasks:
            if task.done():
                try:
                    task.result()
                except InvalidHandle:
                    pass
        return done
