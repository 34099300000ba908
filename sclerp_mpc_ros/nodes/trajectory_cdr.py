"""
trajectory_msgs/MultiDOFJointTrajectory in its serialized (CDR) form: the MPC's desired plan.

The MPC publishes its plan every 9 ms and the controller takes each one; rclpy's conversion
of the message (five points of a transform, a twist and an acceleration each) to and from
Python objects cost the MPC about a quarter of its CPU. Both sides therefore use bytes of the
standard layout (any subscriber reads them as the message; ``rclpy.serialization`` is the
oracle in the tests), with the content of :func:`~sclerp_mpc_ros.nodes.conversions.
plan_to_trajectory` and the checks of :func:`~sclerp_mpc_ros.nodes.conversions.
trajectory_to_plan`.

Layout (XCDR1, little endian, alignment relative to the payload after the 4-byte
encapsulation header, as in :mod:`~sclerp_mpc_ros.nodes.joint_state_cdr`): ``int32 sec,
uint32 nanosec, string frame_id, sequence<string> joint_names, sequence<point> points``; a
point is ``sequence<Transform> transforms`` (7 doubles: translation, rotation x y z w),
``sequence<Twist> velocities``, ``sequence<Twist> accelerations`` (6 doubles each) and
``int32 sec, uint32 nanosec time_from_start``.
"""
from __future__ import annotations

from collections.abc import Sequence
import struct

import numpy as np
from sclerp_mpc_ros.core import dual_quaternion as dq
from sclerp_mpc_ros.core.desired_motion import MotionSegment
from sclerp_mpc_ros.nodes.conversions import plan_states, points_to_plan, TRAJECTORY_POINTS
from sclerp_mpc_ros.nodes.joint_state_cdr import align, CdrError, ENCAPSULATION, HEADER
from sclerp_mpc_ros.nodes.joint_state_cdr import string_bytes, TIME, U32

_POINT_DOUBLES = 7 + 6 + 6


class _Writer:
    """CDR payload written field by field, aligned relative to its start."""

    def __init__(self) -> None:
        self.buffer = bytearray(ENCAPSULATION)

    def _pad(self, size: int) -> None:
        self.buffer += b'\x00' * ((-(len(self.buffer) - HEADER)) % size)

    def u32(self, value: int) -> None:
        self._pad(4)
        self.buffer += U32.pack(value)

    def time(self, nanoseconds: int) -> None:
        self._pad(4)
        self.buffer += TIME.pack(*divmod(int(nanoseconds), 1_000_000_000))

    def string(self, text: str) -> None:
        self._pad(4)
        self.buffer += string_bytes(text)

    def doubles(self, values: np.ndarray) -> None:
        self._pad(8)
        self.buffer += np.asarray(values, dtype='<f8').tobytes()


def encode_plan(plan: Sequence[MotionSegment], period: float, frame_id: str,
                joint_name: str = 'tcp') -> bytes:
    """Return :func:`~sclerp_mpc_ros.nodes.conversions.plan_to_trajectory` as CDR bytes."""
    states = plan_states(plan, period)
    positions, quaternions = dq.to_position_quaternion_xyzw(np.array([s[0] for s in states]))
    writer = _Writer()
    writer.time(round(plan[0].start_time * 1e9))
    writer.string(frame_id)
    writer.u32(1)
    writer.string(joint_name)
    writer.u32(len(states))
    for k, (_, twist, acceleration) in enumerate(states):
        writer.u32(1)
        writer.doubles(np.concatenate((positions[k], quaternions[k])))
        writer.u32(1)
        writer.doubles(twist)
        writer.u32(1)
        writer.doubles(acceleration)
        writer.time(round(k * period * 1e9))
    return bytes(writer.buffer)


def decode_plan(data: bytes) -> tuple[MotionSegment, ...]:
    """
    Return the plan of a serialized desired trajectory (as ``trajectory_to_plan`` does).

    Raises
    ------
    CdrError
        Bytes that are not a little-endian CDR MultiDOFJointTrajectory (truncated).
    ValueError
        The checks of ``trajectory_to_plan``: fewer than two points, a point without exactly
        one transform, velocity and acceleration, unequal steps, non-finite values.

    """
    if data[:2] != ENCAPSULATION[:2]:
        raise CdrError(f'not little-endian CDR (encapsulation {bytes(data[:4])!r})')
    view = memoryview(data)[HEADER:]
    try:
        sec, nanosec = TIME.unpack_from(view, 0)
        (length,) = U32.unpack_from(view, 8)
        offset = align(12 + length, 4)
        (names,) = U32.unpack_from(view, offset)
        offset += 4
        for _ in range(names):
            offset = align(offset, 4)
            (length,) = U32.unpack_from(view, offset)
            offset += 4 + length
        offset = align(offset, 4)
        (count,) = U32.unpack_from(view, offset)
        offset += 4
        values = np.empty((count, _POINT_DOUBLES))
        times = np.empty(count)
        for k in range(count):
            start = 0
            for size in (7, 6, 6):
                offset = align(offset, 4)
                (elements,) = U32.unpack_from(view, offset)
                if elements != 1:
                    raise ValueError(TRAJECTORY_POINTS)
                offset = align(offset + 4, 8)
                if offset + 8 * size > len(view):
                    raise CdrError('truncated MultiDOFJointTrajectory')
                values[k, start:start + size] = np.frombuffer(view, '<f8', size, offset)
                offset += 8 * size
                start += size
            offset = align(offset, 4)
            point_sec, point_nanosec = TIME.unpack_from(view, offset)
            offset += 8
            times[k] = point_sec + point_nanosec * 1e-9
    except struct.error as error:
        raise CdrError(f'truncated MultiDOFJointTrajectory: {error}') from None
    if count < 2:
        raise ValueError(TRAJECTORY_POINTS)
    return points_to_plan(sec + nanosec * 1e-9, times, values[:, :7], values[:, 7:13],
                          values[:, 13:])
