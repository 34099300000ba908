"""
What a recording is missing of a stream: holes in the header stamps.

The recorder (``tools/record.py``) keeps one :class:`StreamGaps` per recorded topic. On a
stream (the cascade's periodic, stamped topics) a **hole** is a step of the recorded header
stamps more than :data:`HOLE_PERIODS` times the stream's period (the median of its first
:data:`PERIOD_SAMPLES` steps): the publisher was silent, or what it sent did not reach the bag.

The middleware's own count (the reader's *message lost* event) is not used: with the
EventsExecutor, taking that event deadlocks the recorder against Fast DDS's receive thread in
the rmw_fastrtps of these wheels (an AB-BA lock order between the reader and the rmw event
mutex, fixed upstream in ros2/rmw_fastrtps pull request 890, 2026): under load, where samples
are lost, the recorder froze and ignored SIGINT (docs/tools.md).

Header stamps are read from the serialised CDR without deserialising the message: every
stamped message of the cascade starts with ``std_msgs/Header``, whose ``stamp`` (int32
``sec``, uint32 ``nanosec``) follows the 4-byte encapsulation header.
"""
from __future__ import annotations

import statistics

HOLE_PERIODS = 5.0
"""A stamp step longer than this many periods of the stream is a hole."""
PERIOD_SAMPLES = 20
"""Stamp steps from which a stream's period is taken (their median)."""
REPORTED_HOLE = 0.05
"""Holes at least this long [s] are also reported while recording (one line each)."""

_CDR_LITTLE_ENDIAN = (b'\x00\x01', b'\x00\x03')   # CDR_LE and PL_CDR_LE encapsulations


def header_stamp_ns(data: bytes | memoryview) -> int | None:
    """
    Return the ``header.stamp`` [ns] of a serialised stamped message, None if unreadable.

    ``data`` is the CDR of a message whose first field is a ``std_msgs/Header`` (what a raw
    subscription hands over). Only little-endian encapsulations are read.
    """
    if len(data) < 12 or bytes(data[:2]) not in _CDR_LITTLE_ENDIAN:
        return None
    sec = int.from_bytes(data[4:8], 'little', signed=True)
    nanosec = int.from_bytes(data[8:12], 'little')
    return sec * 10**9 + nanosec


class StreamGaps:
    """
    The gaps of one recorded topic (see the module).

    Attributes
    ----------
    holes : int
        Stamp steps longer than :data:`HOLE_PERIODS` periods (streams only).
    largest : float
        The longest stamp step [s] of the stream (0 before two stamps).
    period : float | None
        The stream's period [s] (None until :data:`PERIOD_SAMPLES` steps were seen).

    """

    def __init__(self, stream: bool) -> None:
        """Watch a topic; only a ``stream`` (periodic, stamped) is checked for holes."""
        self.stream = stream
        self.holes = 0
        self.largest = 0.0
        self.period: float | None = None
        self._steps: list[float] = []
        self._last_ns: int | None = None

    def stamp(self, stamp_ns: int | None) -> float | None:
        """
        Take the header stamp [ns] of the next recorded message; return a hole's length [s].

        Stamps that go backwards or repeat (a restarted publisher, a resent message) restart
        the comparison without counting a hole.
        """
        if not self.stream or stamp_ns is None or stamp_ns <= 0:
            return None
        last, self._last_ns = self._last_ns, stamp_ns
        if last is None or stamp_ns <= last:
            return None
        step = (stamp_ns - last) * 1e-9
        self.largest = max(self.largest, step)
        if self.period is None:
            self._steps.append(step)
            if len(self._steps) >= PERIOD_SAMPLES:
                self.period = statistics.median(self._steps)
            return None
        if step > HOLE_PERIODS * self.period:
            self.holes += 1
            return step
        return None

    def summary(self) -> str:
        """One line: for a stream, its holes and longest stamp step; else 'not a stream'."""
        if not self.stream:
            return 'not a stream'
        period = 'period unknown' if self.period is None else f'period {1e3 * self.period:.2f} ms'
        return (f'{self.holes} stamp holes > {HOLE_PERIODS:g} periods ({period}), '
                f'longest stamp step {1e3 * self.largest:.1f} ms')
