"""
Log calls for the control loops: rclpy's message path without rclpy's caller lookup.

rclpy's ``Logger.log`` finds its caller with ``inspect`` on every call, a throttled one
included (the source line of each frame, the file's module among ``sys.modules``): on this
machine 0.4 ms a call and 20-40 ms the first time at each call site (docs/nodes.md), which
stalls a 1 kHz loop for as many ticks. :class:`LoopLog` hands the message to the same rcutils
call that rclpy's logger ends in (the console, /rosout and the log file, under the node's
logger name, if the logger is enabled for the severity), at most once per ``period`` per key,
and costs about a microsecond when it holds a message back. The caller named in the record
is the key (rcutils prints it only when a console format asks for it).
"""
from __future__ import annotations

import time

from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.impl.rcutils_logger import RcutilsLogger
from rclpy.logging import LoggingSeverity

PERIOD = 1.0
"""Default shortest interval [s] between two messages of one key."""


class LoopLog:
    """Throttled logging for the control loops of a node (see the module)."""

    def __init__(self, logger: RcutilsLogger) -> None:
        self._logger = logger
        self._sent: dict[str, float] = {}

    def info(self, key: str, message: str, period: float = PERIOD) -> bool:
        """:meth:`log` at INFO."""
        return self.log(LoggingSeverity.INFO, key, message, period)

    def warning(self, key: str, message: str, period: float = PERIOD) -> bool:
        """:meth:`log` at WARN."""
        return self.log(LoggingSeverity.WARN, key, message, period)

    def error(self, key: str, message: str, period: float = PERIOD) -> bool:
        """:meth:`log` at ERROR."""
        return self.log(LoggingSeverity.ERROR, key, message, period)

    def log(self, severity: LoggingSeverity, key: str, message: str,
            period: float = PERIOD) -> bool:
        """
        Log ``message`` unless ``key`` was logged less than ``period`` [s] ago.

        Returns whether it was logged (False too when the logger is not enabled for
        ``severity``).
        """
        now = time.monotonic()
        if now - self._sent.get(key, float('-inf')) < period:
            return False
        self._sent[key] = now
        if not self._logger.is_enabled_for(severity):
            return False
        _rclpy.rclpy_logging_rcutils_log(severity, self._logger.name, message, key, __file__, 0)
        return True
