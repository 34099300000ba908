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
import math
import struct

import numba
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


_BYTES = numba.types.Array(numba.uint8, 1, 'C', readonly=True)
_DOUBLES = numba.types.Array(numba.float64, 1, 'C', readonly=True, aligned=False)
_ORDER = numba.types.Array(numba.int64, 1, 'C', readonly=True)
_DECODED, _TRUNCATED, _NEW_NAMES = range(3)


@numba.njit(numba.uint32(_BYTES, numba.int64), cache=True)
def _u32(raw, at):
    """Little-endian ``uint32`` at byte ``at``."""
    return (numba.uint32(raw[at]) | numba.uint32(raw[at + 1]) << 8
            | numba.uint32(raw[at + 2]) << 16 | numba.uint32(raw[at + 3]) << 24)


@numba.njit(numba.types.Tuple((numba.int64, numba.int64, numba.int64, numba.int64[::1],
                               numba.float64[:, ::1], numba.boolean[::1]))(
    _BYTES, _DOUBLES, _BYTES, _ORDER, numba.int64), cache=True)
def _decode_kernel(raw, doubles, names, order, count):
    """
    Read a serialized JointState whose names are the bytes ``names`` (compiled, 1 kHz).

    ``raw`` is the message's bytes and ``doubles`` the same bytes from the end of the
    encapsulation header as doubles (every double of the message is one of them: doubles are
    8-aligned in the payload). Returns ``(code, stamp [ns], names_start, sizes (3,), values
    (3, m), finite (3,))``: ``code`` ``_DECODED``, ``_TRUNCATED`` or ``_NEW_NAMES`` (the
    names are not ``names``; they start at payload offset ``names_start``); per field of
    :attr:`JointStateEncoder.FIELDS` its number of values, the values in ``order`` (of the
    ``count`` names) if it has ``count`` of them, and whether those are all finite.
    """
    size = raw.size
    values = np.zeros((3, order.size))
    sizes = np.zeros(3, dtype=np.int64)
    finite = np.ones(3, dtype=np.bool_)
    if size < HEADER + 12:
        return _TRUNCATED, 0, 0, sizes, values, finite
    sec = np.int64(_u32(raw, HEADER))
    if sec >= 2 ** 31:
        sec -= 2 ** 32   # int32
    stamp = sec * 10 ** 9 + np.int64(_u32(raw, HEADER + 4))
    offset = 8 + 4 + np.int64(_u32(raw, HEADER + 8))   # after frame_id
    offset += (-offset) % 4
    names_start = offset
    if names.size == 0 or HEADER + offset + names.size > size:
        return _NEW_NAMES, stamp, names_start, sizes, values, finite
    for k in range(names.size):
        if raw[HEADER + offset + k] != names[k]:
            return _NEW_NAMES, stamp, names_start, sizes, values, finite
    offset += names.size
    for field in range(3):
        offset += (-offset) % 4
        if HEADER + offset + 4 > size:
            return _TRUNCATED, stamp, names_start, sizes, values, finite
        sizes[field] = _u32(raw, HEADER + offset)
        offset += 4
        if sizes[field]:
            offset += (-offset) % 8
            if HEADER + offset + 8 * sizes[field] > size:
                return _TRUNCATED, stamp, names_start, sizes, values, finite
            if sizes[field] == count:
                first = offset // 8
                for k in range(order.size):
                    value = doubles[first + order[k]]
                    values[field, k] = value
                    finite[field] = finite[field] and math.isfinite(value)
            offset += 8 * sizes[field]
    return _DECODED, stamp, names_start, sizes, values, finite


class JointStateDecoder:
    """
    Read stamp, names and arrays of serialized JointStates.

    The names of consecutive messages are usually the same bytes: they are decoded once and
    the mapping onto ``wanted`` (the order the caller needs) is kept until they change. The
    rest is one compiled pass over the bytes (:func:`_decode_kernel`).
    """

    def __init__(self, wanted: Sequence[str]) -> None:
        self._wanted = list(wanted)
        self._names_bytes = np.empty(0, dtype=np.uint8)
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
        raw = np.frombuffer(data, np.uint8)
        doubles = np.frombuffer(data, '<f8', max(0, len(data) - HEADER) // 8, HEADER)
        decoded = self._scan(raw, doubles)
        if decoded[0] == _NEW_NAMES:
            self._set_names(data, decoded[2])
            decoded = self._scan(raw, doubles)
        code, stamp = decoded[:2]
        if code == _TRUNCATED:
            raise CdrError('truncated JointState')
        sizes, values, finite = decoded[3:]
        fields = {}
        for index, field in enumerate(JointStateEncoder.FIELDS):
            if not sizes[index]:
                continue
            if self._order is None:
                missing = [name for name in self._wanted if name not in self._names]
                raise ValueError(f'joints {missing} missing from {self._names}')
            if sizes[index] != len(self._names):
                raise ValueError(f'{len(self._names)} joint names but {sizes[index]} {field} '
                                 'values')
            if not finite[index]:
                raise ValueError(f'non-finite joint {field} {values[index].tolist()}')
            fields[field] = values[index]
        return stamp, fields

    def _scan(self, raw: np.ndarray, doubles: np.ndarray) -> tuple:
        order = self._order if self._order is not None else _NO_ORDER
        return _decode_kernel(raw, doubles, self._names_bytes, order, len(self._names))

    def _set_names(self, data: bytes, names_start: int) -> None:
        """Decode the names at payload offset ``names_start`` and map them onto ``wanted``."""
        try:
            (count,) = U32.unpack_from(data, HEADER + names_start)
            names, offset = [], names_start + 4
            for _ in range(count):
                offset = align(offset, 4)
                (length,) = U32.unpack_from(data, HEADER + offset)
                end = HEADER + offset + 4 + length
                if end > len(data):
                    raise CdrError('truncated JointState: names')
                names.append(data[HEADER + offset + 4:end - 1].decode('utf-8'))
                offset += 4 + length
        except struct.error as error:
            raise CdrError(f'truncated JointState: {error}') from None
        index = {name: k for k, name in enumerate(names)}
        missing = [name for name in self._wanted if name not in index]
        self._names_bytes = np.frombuffer(data[HEADER + names_start:HEADER + offset], np.uint8)
        self._names = names
        self._order = (None if missing else
                       np.array([index[name] for name in self._wanted], dtype=np.int64))


_NO_ORDER = np.empty(0, dtype=np.int64)
