"""
Keypoints: parsing and validation shared by the YAML tools and the ROS keypoint topic.

A keypoint file is::

    frame_id: panda_link0
    keypoints:
      - {position: [x, y, z], orientation: [qx, qy, qz, qw], duration: 1.5}   # duration optional

Positions are in metres in ``frame_id``; orientations are unit quaternions in ROS order
``[x, y, z, w]``; ``duration`` [s] is the time of the segment that ends at this keypoint.
Every check raises :class:`KeypointError` (a ``ValueError``) naming the keypoint and the value;
nothing is partially accepted.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
import math
from pathlib import Path

import numpy as np
from sclerp_mpc_ros.core import dual_quaternion as dq
from sclerp_mpc_ros.core.errors import SclerpMpcError
import yaml

QUATERNION_NORM_TOLERANCE = 1e-2
"""A quaternion whose norm is off by more than this is rejected; less is normalised."""
QUATERNION_WARN_TOLERANCE = 1e-6
"""Normalising a norm off by more than this is reported (below: rounding of the text)."""
SAFE_LOADER = getattr(yaml, 'CSafeLoader', yaml.SafeLoader)
"""PyYAML's safe loader in C (libyaml) where the wheel has it: a file of 10,000 keypoints
loads in 1.1 s instead of 5.1 s; the same documents, the same errors (``yaml.YAMLError``)."""


class KeypointError(SclerpMpcError):
    """A keypoint request that cannot be executed; the message says which value is wrong."""


@dataclass(frozen=True)
class Keypoint:
    """One target pose (unit dual quaternion, base frame) and its optional segment duration."""

    pose: np.ndarray
    duration: float | None = None


@dataclass(frozen=True)
class KeypointList:
    """Validated keypoints in ``frame_id``, and the warnings raised while validating them."""

    frame_id: str
    keypoints: tuple[Keypoint, ...]
    warnings: tuple[str, ...] = ()


def _finite_vector(value, size: int, what: str) -> np.ndarray:
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise KeypointError(f'{what} must be a list of {size} numbers, got {value!r}') from None
    if array.shape != (size,):
        raise KeypointError(f'{what} must be a list of {size} numbers, got {value!r}')
    if not np.all(np.isfinite(array)):
        raise KeypointError(f'{what} must be finite, got {array.tolist()}')
    return array


def _unit_quaternions(q: np.ndarray, names) -> tuple[np.ndarray, np.ndarray]:
    """
    Normalise the quaternions ``q`` (N, 4), ``[x, y, z, w]``; ``names(k)`` names row ``k``.

    Returns the unit quaternions and the rows whose norm was off by more than
    ``QUATERNION_WARN_TOLERANCE``. Raises :class:`KeypointError` for the first row that is
    the zero quaternion or whose norm is off by more than ``QUATERNION_NORM_TOLERANCE``.
    """
    norms = np.linalg.norm(q, axis=1)
    bad = np.flatnonzero((norms < 1e-9) | (np.abs(norms - 1.0) > QUATERNION_NORM_TOLERANCE))
    if bad.size:
        k = int(bad[0])
        if norms[k] < 1e-9:
            raise KeypointError(f'{names(k)} orientation is the zero quaternion {q[k].tolist()}')
        raise KeypointError(
            f'{names(k)} orientation {q[k].tolist()} has norm {norms[k]:.6g}, more than '
            f'{QUATERNION_NORM_TOLERANCE} from 1: not a rotation')
    return q / norms[:, None], np.flatnonzero(np.abs(norms - 1.0) > QUATERNION_WARN_TOLERANCE)


def make_keypoint(position, orientation_xyzw, duration=None,
                  name: str = 'keypoint') -> tuple[Keypoint, str | None]:
    """
    Validate one keypoint given as position [m] and quaternion ``[x, y, z, w]``.

    Returns
    -------
    tuple
        The keypoint and a warning (or None) when the quaternion was normalised.

    Raises
    ------
    KeypointError
        Non-finite values, a zero quaternion, a quaternion norm off by more than
        ``QUATERNION_NORM_TOLERANCE``, or a non-positive / non-finite duration.

    """
    p = _finite_vector(position, 3, f'{name} position')
    q = _finite_vector(orientation_xyzw, 4, f'{name} orientation')
    unit, normalised = _unit_quaternions(q[None], lambda _: name)
    if duration is not None:
        if isinstance(duration, bool) or not isinstance(duration, (int, float)):
            raise KeypointError(f'{name} duration must be a number of seconds, got {duration!r}')
        if not math.isfinite(duration) or duration <= 0.0:
            raise KeypointError(f'{name} duration must be finite and > 0 s, got {duration!r}')
        duration = float(duration)
    warning = None
    if normalised.size:
        warning = f'{name} orientation had norm {np.linalg.norm(q):.9g}; normalised'
    return Keypoint(pose=dq.from_position_quaternion_xyzw(p, unit[0]), duration=duration), warning


def make_poses(positions, orientations_xyzw, name: str = 'pose') -> np.ndarray:
    """
    Validate N poses at once (a path as it arrives): positions [m] and ``[x, y, z, w]``.

    The same checks as :func:`make_keypoint`, vectorised; the first bad row is named
    ``f'{name} {k}'``. Returns the unit dual quaternions, shape (N, 8).

    Raises
    ------
    KeypointError
        Shapes other than (N, 3) and (N, 4), non-finite values, a zero quaternion or a
        quaternion norm off by more than ``QUATERNION_NORM_TOLERANCE``.

    """
    p = np.asarray(positions, dtype=float)
    q = np.asarray(orientations_xyzw, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3 or q.shape != (len(p), 4):
        raise KeypointError(f'{name}s must be (N, 3) positions and (N, 4) quaternions, got '
                            f'{p.shape} and {q.shape}')
    for values, what in ((p, 'position'), (q, 'orientation')):
        bad = np.flatnonzero(~np.all(np.isfinite(values), axis=1))
        if bad.size:
            k = int(bad[0])
            raise KeypointError(f'{name} {k} {what} must be finite, got {values[k].tolist()}')
    unit, _ = _unit_quaternions(q, lambda k: f'{name} {k}')
    return dq.from_position_quaternion_xyzw(p, unit)


def durations_from_times(times: Sequence[float]) -> list[float]:
    """
    Return each keypoint's duration [s] from the times it is to be reached at [s].

    ``times[i]`` counts from the request (a timed request's ``time_from_start``); keypoint
    ``i``'s duration is the time since keypoint ``i - 1`` (the first: since the request).
    The times must be finite and increase strictly from 0.
    """
    durations, previous = [], 0.0
    for index, time in enumerate(times):
        if not math.isfinite(time):
            raise KeypointError(f'keypoint {index}: time_from_start {time} s is not finite')
        if not time > previous:
            raise KeypointError(f'keypoint {index}: time_from_start {time:.6f} s does not '
                                f'increase (the one before: {previous:.6f} s)')
        durations.append(time - previous)
        previous = time
    return durations


def parse_keypoints(data, expected_frame: str | None = None) -> KeypointList:
    """
    Validate a keypoint document (the parsed YAML mapping).

    Parameters
    ----------
    data
        Mapping with ``frame_id`` (str) and ``keypoints`` (list of mappings).
    expected_frame
        When given, ``frame_id`` must equal it (the planner's ``base_frame``).

    """
    if not isinstance(data, Mapping):
        raise KeypointError(f'a keypoint file must be a mapping, got {type(data).__name__}')
    unknown = set(data) - {'frame_id', 'keypoints'}
    if unknown:
        raise KeypointError(f'unknown keys in keypoint file: {sorted(unknown)}')
    frame_id = data.get('frame_id')
    if not isinstance(frame_id, str) or not frame_id:
        raise KeypointError(f'frame_id must be a non-empty string, got {frame_id!r}')
    if expected_frame is not None and frame_id != expected_frame:
        raise KeypointError(f'frame_id {frame_id!r} is not the base frame {expected_frame!r}')
    entries = data.get('keypoints')
    if entries is None:
        entries = []
    if not isinstance(entries, Sequence) or isinstance(entries, (str, bytes)):
        raise KeypointError(f'keypoints must be a list, got {type(entries).__name__}')
    keypoints, warnings = [], []
    for index, entry in enumerate(entries):
        name = f'keypoint {index}'
        if not isinstance(entry, Mapping):
            raise KeypointError(f'{name} must be a mapping, got {entry!r}')
        extra = set(entry) - {'position', 'orientation', 'duration'}
        if extra:
            raise KeypointError(f'{name} has unknown keys {sorted(extra)}')
        for key in ('position', 'orientation'):
            if key not in entry:
                raise KeypointError(f'{name} has no {key}')
        keypoint, warning = make_keypoint(entry['position'], entry['orientation'],
                                          entry.get('duration'), name)
        keypoints.append(keypoint)
        if warning:
            warnings.append(warning)
    return KeypointList(frame_id=frame_id, keypoints=tuple(keypoints), warnings=tuple(warnings))


def load_keypoints(path: str | Path, expected_frame: str | None = None) -> KeypointList:
    """Read and validate a keypoint YAML file; I/O and YAML errors become KeypointError."""
    try:
        text = Path(path).read_text(encoding='utf-8')
        data = yaml.load(text, Loader=SAFE_LOADER)
    except OSError as error:
        raise KeypointError(f'cannot read keypoint file {path}: {error}') from None
    except yaml.YAMLError as error:
        raise KeypointError(f'keypoint file {path} is not valid YAML: {error}') from None
    return parse_keypoints(data, expected_frame)
