r"""
The geometric ScLERP path through the keypoints, before any timing.

Between consecutive keypoints ``x_a`` and ``x_b`` the path is one screw motion
(eq:sclerp_equation) ``x(\tau) = x_a \exp(\tau \log(x_a^* x_b))``; ``\log`` takes the short
screw (``r_w >= 0``) or, where the feasibility check asks for it, the long one (the same axis,
the rotation the other way round: :func:`~sclerp_mpc_ros.core.screw_maps.screw_log`).

The path parameter ``s`` is the *nominal time* [s]: segment ``k`` spans ``ℓ_k`` in ``s``, its
duration at the nominal speeds, ``ℓ_k = max(|Δp| / v_nom, θ / ω_nom)``, and ``τ = (s - s_k) /
ℓ_k``. A requested duration ``T_k`` becomes the ceiling ``ṡ <= ℓ_k / T_k`` of the timing
(:mod:`~sclerp_mpc_ros.core.timing`); without one the ceiling is 1 (the nominal speeds), or
none with the fastest timing.

Corners. Where the screw twist jumps at a keypoint, the path is blended over ``s_K ± β`` by the
quadratic de Casteljau curve of ScLERPs (bi-invariant, like ScLERP itself)

.. math:: B(u) = \mathrm{ScLERP}(\mathrm{ScLERP}(A, K, u), \mathrm{ScLERP}(K, C, u), u),
          \quad u = (s - s_K + β) / 2β,

with ``A = x(s_K - β)``, ``K`` the keypoint, ``C = x(s_K + β)``. Its tangent at ``u = 0`` is
``2 \log(A^* K) = 2 (β / ℓ_in) \log(x_a^* K)``, so per unit ``s`` the path is C1 across the blend.
``β`` is the largest (at most half of either segment) whose middle point ``B(1/2)`` stays within
the blend tolerance of ``K`` in position and rotation angle; the TCP passes the keypoint there. A
tolerance of zero, a dwell (a repeated keypoint with a duration) and the ends of the path are
*stops*: the timing brings the path to rest there.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
import math

import numpy as np

from sclerp_mpc_ros.core import dual_quaternion as dq
from sclerp_mpc_ros.core import screw_maps as sm
from sclerp_mpc_ros.core.keypoints import Keypoint

ZERO_LENGTH_POSITION = 1e-9
"""Segments shorter than this [m] ..."""
ZERO_LENGTH_ANGLE = 1e-9
"""... and turning less than this [rad] are zero-length: dropped, or a dwell with a duration."""
SMOOTH_JUNCTION = 1e-6
"""Relative jump of the screw twist per unit ``s`` below which a keypoint needs no blend."""
_BLEND_BISECTIONS = 30


@dataclass(frozen=True)
class PathSettings:
    """
    How the keypoints become a geometric path.

    Attributes
    ----------
    nominal_linear_speed, nominal_angular_speed
        [m/s], [rad/s]: ``ℓ_k = max(|Δp| / v_nom, θ / ω_nom)``.
    blend_position, blend_angle
        Blend tolerance at a corner [m], [rad]; both zero: stop exactly at each keypoint.
    fastest
        Keypoints without a duration get no speed ceiling (time-optimal) instead of the
        nominal speeds.

    """

    nominal_linear_speed: float = 0.5
    nominal_angular_speed: float = 1.0
    blend_position: float = 0.005
    blend_angle: float = 0.02
    fastest: bool = False

    def __post_init__(self) -> None:
        for name in ('nominal_linear_speed', 'nominal_angular_speed'):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0.0):
                raise ValueError(f'{name} must be finite and > 0, got {value!r}')
        for name in ('blend_position', 'blend_angle'):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0.0):
                raise ValueError(f'{name} must be finite and >= 0, got {value!r}')
        if (self.blend_position == 0.0) != (self.blend_angle == 0.0):
            raise ValueError('blend_position and blend_angle must be both zero (stop at '
                             'every keypoint) or both > 0')


@dataclass(frozen=True)
class ScrewSegment:
    """
    One screw motion ``x(s) = x_a exp(((s - s0) / length) h)``, ``h = log(x_a* x_b)``.

    ``keypoint`` is the index (in the request) of the keypoint it ends at; ``ceiling`` the
    bound on ``ṡ`` (``inf``: none); ``long_way`` tells which screw ``h`` is; ``timed``
    whether the ceiling comes from a requested duration (``length / duration``: the timing
    may raise it, so that the duration is met with the starts and stops).
    """

    start: np.ndarray
    log: np.ndarray
    s0: float
    length: float
    ceiling: float
    keypoint: int
    long_way: bool
    timed: bool = False

    def pose(self, s: np.ndarray) -> np.ndarray:
        """Poses (n, 8) at path parameters ``s`` (n,) inside the segment."""
        tau = (np.asarray(s, dtype=float) - self.s0) / self.length
        return dq.mul(np.broadcast_to(self.start, tau.shape + (8,)),
                      sm.exp(tau[..., None] * self.log))

    def spatial_twist(self) -> np.ndarray:
        """Screw twist per unit ``s`` in the base frame, ``Ad(x_a) 2h / ℓ`` (constant)."""
        return dq.adjoint(self.start, 2.0 * self.log / self.length)


@dataclass(frozen=True)
class Blend:
    """The de Casteljau curve of ScLERPs from ``a`` over ``k`` to ``c`` on ``[s0, s0 + width]``."""

    a: np.ndarray
    k: np.ndarray
    c: np.ndarray
    s0: float
    width: float
    keypoint: int

    def pose(self, s: np.ndarray) -> np.ndarray:
        """Poses (n, 8) at path parameters ``s`` (n,) inside the blend."""
        u = (np.asarray(s, dtype=float) - self.s0) / self.width
        return _de_casteljau(self.a, self.k, self.c, u)


def _de_casteljau(a: np.ndarray, k: np.ndarray, c: np.ndarray, u) -> np.ndarray:
    u = np.asarray(u, dtype=float)
    first = sm.sclerp(a, k, u)
    second = sm.sclerp(k, c, u)
    if first.ndim == 1:
        return sm.sclerp(first, second, u)
    relative = dq.mul(dq.conj(first), second)
    return dq.mul(first, sm.exp(u[..., None] * sm.log(relative)))


@dataclass(frozen=True)
class GeometricPath:
    """
    The untimed path: pieces in order of ``s``, the stops, where each keypoint is passed.

    Attributes
    ----------
    pieces
        :class:`ScrewSegment` and :class:`Blend` objects covering ``[0, length]``.
    piece_starts
        (n,) ``s`` at which each piece takes over (a segment after a blend starts at its
        blend's end).
    stops
        ``(s, dwell [s])`` where the path must be at rest, in increasing ``s``: the start
        (dwell 0), hard corners, dwells, the end.
    keypoint_s
        ``s`` at which each kept keypoint is passed (the middle of its blend), by request index.
    segments
        The screw segments (before blending), one per kept keypoint.

    """

    pieces: tuple
    piece_starts: np.ndarray
    stops: tuple[tuple[float, float], ...]
    keypoint_s: dict[int, float]
    segments: tuple[ScrewSegment, ...]
    start: np.ndarray

    @property
    def length(self) -> float:
        """Total nominal time ``s`` of the path [s]."""
        return self.stops[-1][0]

    def pose(self, s) -> np.ndarray:
        """Poses (n, 8) at path parameters ``s`` (n,), clipped to ``[0, length]``."""
        s = np.clip(np.atleast_1d(np.asarray(s, dtype=float)), 0.0, self.length)
        out = np.empty(s.shape + (8,))
        if not self.pieces:
            out[:] = self.start
            return out
        index = _interval(self.piece_starts, s)
        for k in np.unique(index):
            rows = index == k
            out[rows] = self.pieces[k].pose(s[rows])
        return out

    def ceiling(self, s, boost: float = 1.0) -> np.ndarray:
        """
        Bound on ``ṡ`` at path parameters ``s`` (the segment's; inf: none).

        The ceilings of segments timed by a requested duration are multiplied by ``boost``.
        """
        s = np.atleast_1d(np.asarray(s, dtype=float))
        if not self.segments:
            return np.full(s.shape, np.inf)
        ceilings = np.array([seg.ceiling * (boost if seg.timed else 1.0)
                             for seg in self.segments])
        return ceilings[_interval(np.array([seg.s0 for seg in self.segments]), s)]

    def requested_time(self, s_a: float, s_b: float) -> float | None:
        """
        Time [s] the request asks for ``[s_a, s_b]``, or None if no segment there is timed.

        Timed segments count their duration, the others their time at their ceiling (the
        nominal speeds), both in proportion to their part of the span.
        """
        total, timed = 0.0, False
        for seg in self.segments:
            overlap = min(s_b, seg.s0 + seg.length) - max(s_a, seg.s0)
            if overlap > 0.0:
                total += overlap / seg.ceiling
                timed = timed or seg.timed
        return total if timed else None

    def segment_of(self, s: float) -> ScrewSegment:
        """Return the screw segment whose span contains ``s``."""
        starts = np.array([seg.s0 for seg in self.segments])
        return self.segments[int(_interval(starts, np.array([s]))[0])]


def _interval(starts: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Index of the interval ``[starts[k], starts[k+1])`` holding each ``s`` (clipped)."""
    return np.clip(np.searchsorted(starts, s, side='right') - 1, 0, len(starts) - 1)


def _is_zero_length(xa: np.ndarray, xb: np.ndarray) -> bool:
    relative = dq.mul(dq.conj(xa), xb)
    return (float(np.linalg.norm(dq.translation(relative))) < ZERO_LENGTH_POSITION
            and float(dq.rotation_angle(relative)) < ZERO_LENGTH_ANGLE)


def nominal_length(xa: np.ndarray, xb: np.ndarray, settings: PathSettings,
                   long_way: bool = False) -> float:
    """``ℓ = max(|p_b - p_a| / v_nom, θ / ω_nom)`` [s]; ``θ`` of the chosen screw."""
    distance = float(np.linalg.norm(dq.translation(xb) - dq.translation(xa)))
    angle = float(dq.rotation_angle(dq.mul(dq.conj(xa), xb)))
    if long_way:
        angle = 2.0 * math.pi - angle
    return max(distance / settings.nominal_linear_speed, angle / settings.nominal_angular_speed)


def _segments(start: np.ndarray, keypoints: Sequence[Keypoint], settings: PathSettings,
              long_way: frozenset[int]):
    """Screw segments and dwells ``(keypoint index, s, duration)`` of the request."""
    segments, dwells = [], []
    current, s = start, 0.0
    for index, keypoint in enumerate(keypoints):
        target = keypoint.pose
        if _is_zero_length(current, target):
            if keypoint.duration is not None:
                dwells.append((index, s, keypoint.duration))
            continue
        flip = index in long_way
        length = nominal_length(current, target, settings, flip)
        if keypoint.duration is not None:
            ceiling = length / keypoint.duration
        else:
            ceiling = math.inf if settings.fastest else 1.0
        relative = dq.mul(dq.conj(current), target)
        segments.append(ScrewSegment(start=current, log=sm.screw_log(relative, flip), s0=s,
                                     length=length, ceiling=ceiling, keypoint=index,
                                     long_way=flip, timed=keypoint.duration is not None))
        s += length
        current = target
    return segments, dwells


def _blend_width(before: ScrewSegment, after: ScrewSegment, keypoint: np.ndarray,
                 settings: PathSettings, limit_in: float, limit_out: float) -> float:
    """Largest half width ``β`` whose blend middle is within the tolerance of the keypoint."""
    lo, hi = 0.0, min(limit_in, limit_out)
    p_k = dq.translation(keypoint)

    def inside(beta: float) -> bool:
        a = before.pose(np.array([before.s0 + before.length - beta]))[0]
        c = after.pose(np.array([after.s0 + beta]))[0]
        middle = _de_casteljau(a, keypoint, c, 0.5)
        position = float(np.linalg.norm(dq.translation(middle) - p_k))
        angle = float(dq.rotation_angle(dq.mul(dq.conj(keypoint), middle)))
        return position <= settings.blend_position and angle <= settings.blend_angle

    if inside(hi):
        return hi
    for _ in range(_BLEND_BISECTIONS):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if inside(mid) else (lo, mid)
    return lo


def build_path(start: np.ndarray, keypoints: Sequence[Keypoint],
               settings: PathSettings | None = None,
               long_way: frozenset[int] = frozenset()) -> GeometricPath:
    """
    Join ``start`` and the keypoints by screw motions, blended at the corners.

    Parameters
    ----------
    start
        (8,) start pose (the current desired pose).
    keypoints
        The request; zero-length keypoints are dropped, or are dwells when they have a
        duration.
    settings
        Nominal speeds, blend tolerance, fastest timing.
    long_way
        Request indices of the keypoints whose segment takes the long screw.

    """
    settings = PathSettings() if settings is None else settings
    start = dq.normalize(np.asarray(start, dtype=float))
    segments, dwells = _segments(start, keypoints, settings, frozenset(long_way))
    stops = {0.0: 0.0}
    for _, s, duration in dwells:
        stops[s] = stops.get(s, 0.0) + duration
    total = segments[-1].s0 + segments[-1].length if segments else 0.0
    stops[total] = stops.get(total, 0.0)
    blend = settings.blend_position > 0.0
    keypoint_s = {seg.keypoint: seg.s0 + seg.length for seg in segments}
    # half widths: each blend uses at most half of either neighbouring segment
    widths = [0.0] * len(segments)
    for k in range(len(segments) - 1):
        before, after = segments[k], segments[k + 1]
        s_k = after.s0
        jump = np.linalg.norm(before.spatial_twist() - after.spatial_twist())
        scale = max(np.linalg.norm(before.spatial_twist()), np.linalg.norm(after.spatial_twist()))
        if jump <= SMOOTH_JUNCTION * scale or s_k in stops and stops[s_k] > 0.0:
            continue
        if not blend:
            stops[s_k] = 0.0
            continue
        widths[k] = _blend_width(before, after, before.pose(np.array([s_k]))[0], settings,
                                 0.5 * before.length, 0.5 * after.length)
        if widths[k] <= 0.0:
            stops[s_k] = 0.0
    pieces, starts = [], []
    for k, seg in enumerate(segments):
        beta = widths[k - 1] if k > 0 else 0.0
        if beta > 0.0:
            a = segments[k - 1].pose(np.array([seg.s0 - beta]))[0]
            c = seg.pose(np.array([seg.s0 + beta]))[0]
            pieces.append(Blend(a=a, k=seg.start, c=c, s0=seg.s0 - beta, width=2.0 * beta,
                                keypoint=segments[k - 1].keypoint))
            starts.append(seg.s0 - beta)
        pieces.append(seg)
        starts.append(seg.s0 + beta)
    return GeometricPath(pieces=tuple(pieces), piece_starts=np.array(starts),
                         stops=tuple(sorted(stops.items())), keypoint_s=keypoint_s,
                         segments=tuple(segments), start=start)
