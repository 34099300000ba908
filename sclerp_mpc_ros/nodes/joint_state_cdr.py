"""
sensor_msgs/JointState in its serialized (CDR) form, for the two 1 kHz loops.

At 1 kHz, rclpy's conversion of each JointState into a Python message (names, three arrays)
and back costs more than the control law's arithmetic (docs/benchmarks.md). The controller
and the arm therefore subscribe with ``raw=True`` and read the CDR bytes directly, and publish
bytes made from a fixed layout; ``rclpy.serialization`` is the oracle in the tests.

Layout (XCDR1, little endian; alignment relative to the payload after the 4-byte
encapsulation header): ``int32 sec, uint32 nanosec, string frame_id, sequence<string> name,
sequence<double> position, velocity, effort``; a string is ``uint32 length`` (with the NUL)
and its bytes, 4-aligned; a sequence is ``uint32 count`` and its elements, doubles 8-aligned.
(Fast CDR may add padding after the last field; readers ignore it.)
"""
from __future__ import annotations

from collections.abc import Sequence
import struct

import numpy as np
from sclerp_mpc_ros.core.errors import SclerpMpcError

ENCAPSULATION = b'\x00\x01\x00\x00'
"""CDR, little endian."""
HEADER = len(ENCAPSULATION)
"""Bytes before the payload; CDR alignment counts from its end."""
U32 = struct.Struct('<I')
TIME = struct.Struct('<iI')
"""``int32 sec, uint32 nanosec``: a builtin_interfaces Time or Duration."""


class CdrError(SclerpMpcError):
    """The bytes are not the little-endian CDR of the message expected (truncated, other)."""


def align(offset: int, size: int) -> int:
    """Offset into the payload rounded up to ``size``."""
    return offset + (-offset) % size


def string_bytes(text: str) -> bytes:
    """Return a CDR string: ``uint32`` length (with the NUL), the UTF-8 bytes, the NUL."""
    data = text.encode('utf-8') + b'\x00'
    return U32.pack(len(data)) + data


class JointStateEncoder:
    """
    Serialized JointStates with fixed names and frame: only the stamp and the values change.

    Parameters
    ----------
    names
        Joint names, in the order of the values.
    fields
        Which of ``position``, ``velocity``, ``effort`` carry values (the others are empty).
    frame_id
        ``header.frame_id``.

    """

    FIELDS = ('position', 'velocity', 'effort')

    def __init__(self, names: Sequence[str], fields: Sequence[str],
                 frame_id: str = '') -> None:
        unknown = set(fields) - set(self.FIELDS)
        if unknown:
            raise ValueError(f'unknown JointState fields {sorted(unknown)}')
        self._count = len(names)
        payload = bytearray(8)  # the stamp, filled per message
        payload += string_bytes(frame_id)
        payload += b'\x00' * ((-len(payload)) % 4)
        payload += U32.pack(len(names))
        for name in names:
            payload += string_bytes(name)
            payload += b'\x00' * ((-len(payload)) % 4)
        self._slices = []
        for field in self.FIELDS:
            payload += b'\x00' * ((-len(payload)) % 4)
            filled = field in fields
            payload += U32.pack(self._count if filled else 0)
            if filled:
                payload += b'\x00' * ((-len(payload)) % 8)
                start = HEADER + len(payload)
                self._slices.append(slice(start, start + 8 * self._count))
                payload += b'\x00' * (8 * self._count)
        self._template = bytearray(ENCAPSULATION + payload)

    def encode(self, stamp_ns: int, *values: np.ndarray) -> bytes:
        """Return the message stamped ``stamp_ns`` [ns] with ``values``, one per field."""
        if len(values) != len(self._slices):
            raise ValueError(f'{len(self._slices)} value arrays expected, got {len(values)}')
        buffer = self._template
        sec, nanosec = divmod(int(stamp_ns), 10**9)
        TIME.pack_into(buffer, HEADER, sec, nanosec)
        for where, array in zip(self._slices, values):
            array = np.asarray(array, dtype='<f8')
            if array.shape != (self._count,):
                raise ValueError(f'{self._count} values expected, got shape {array.shape}')
            buffer[where] = array.tobytes()
        return bytes(buffer)


class JointStateDecoder:
    """
    Read stamp, names and arrays of serialized JointStates.

    The names of consecutive messages are usually the same bytes: they are decoded once and
    the mapping onto ``wanted`` (the order the caller needs) is kept until they change.
    """

    def __init__(self, wanted: Sequence[str]) -> None:
        self._wanted = list(wanted)
        self._names_bytes: bytes | None = None
        self._order: np.ndarray | None = None
        self._names: list[str] = []

    def decode(self, data: bytes) -> tuple[int, dict[str, np.ndarray]]:
        """
        Return ``(stamp [ns], {field: values in the wanted order})`` of one message.

        Fields with no values are left out. Raises :class:`CdrError` on bytes that are not a
        little-endian CDR JointState and ``ValueError`` when a wanted joint is missing, the
        lengths differ or a value is not finite.
        """
        if data[:2] != ENCAPSULATION[:2]:
            raise CdrError(f'not little-endian CDR (encapsulation {bytes(data[:4])!r})')
        try:
            sec, nanosec = TIME.unpack_from(data, HEADER)
            offset = 8
            (length,) = U32.unpack_from(data, HEADER + offset)
            offset = align(offset + 4 + length, 4)
            names_start = offset
            known = self._names_bytes
            if known is not None and data[HEADER + offset:HEADER + offset + len(known)] == known:
                offset += len(known)   # the names of the last message (count included)
            else:
                (count,) = U32.unpack_from(data, HEADER + offset)
                offset += 4
                for _ in range(count):
                    offset = align(offset, 4)
                    (length,) = U32.unpack_from(data, HEADER + offset)
                    offset += 4 + length
                self._set_names(bytes(data[HEADER + names_start:HEADER + offset]), count)
            fields = {}
            for field in JointStateEncoder.FIELDS:
                offset = align(offset, 4)
                (size,) = U32.unpack_from(data, HEADER + offset)
                offset += 4
                if size:
                    offset = align(offset, 8)
                    if HEADER + offset + 8 * size > len(data):
                        raise CdrError('truncated JointState')
                    values = np.frombuffer(data, '<f8', size, HEADER + offset)
                    offset += 8 * size
                    fields[field] = self._reorder(values, field)
        except struct.error as error:
            raise CdrError(f'truncated JointState: {error}') from None
        return sec * 10**9 + nanosec, fields

    def _set_names(self, names_bytes: bytes, count: int) -> None:
        names, offset = [], 4
        for _ in range(count):
            offset = align(offset, 4)
            (length,) = U32.unpack_from(names_bytes, offset)
            names.append(names_bytes[offset + 4:offset + 3 + length].decode('utf-8'))
            offset += 4 + length
        index = {name: k for k, name in enumerate(names)}
        missing = [name for name in self._wanted if name not in index]
        self._names_bytes, self._names = names_bytes, names
        self._order = (None if missing else
                       np.array([index[name] for name in self._wanted], dtype=int))

    def _reorder(self, values: np.ndarray, field: str) -> np.ndarray:
        if self._order is None:
            missing = [name for name in self._wanted if name not in self._names]
            raise ValueError(f'joints {missing} missing from {self._names}')
        if len(values) != len(self._names):
            raise ValueError(f'{len(self._names)} joint names but {len(values)} {field} values')
        out = values[self._order]
        if not np.isfinite(out @ out) and not np.isfinite(out).all():
            raise ValueError(f'non-finite joint {field} {out.tolist()}')
        return out
