r"""
A new path adopted from the MPC's current desired pose: the start gap, the splice, re-plans.

A path is planned from the desired pose ``x_0`` the MPC had when planning began; by the time
it is set the desired pose is ``x_c`` (the arm moved on meanwhile). The **start gap** is
``x_c`` relative to ``x_0``: the distance of the TCP points [m] and the rotation angle of
``x_0^* x_c`` [rad] (:func:`start_gap`). Within ``max_start_gap`` the path is **spliced**
(:func:`splice_path`): with the correction ``c = x_c x_0^*`` (base frame),

.. math:: x'_i = \exp\big(w_i \log c\big)\, x_i,\qquad
          w_i = 1 - \sigma(\ell_i / \ell_b),\quad \sigma(u) = 10u^3 - 15u^4 + 6u^5

(:func:`~sclerp_mpc_ros.core.screw_maps.exp`, :func:`~sclerp_mpc_ros.core.screw_maps.log`),
so ``x'_0 = x_c`` exactly and ``x'_i = x_i`` from the blend's end on. ``σ`` is the quintic
smoothstep (``σ'``, ``σ''`` zero at both ends: the weight is C2 in ``ℓ``). The weight fades
with the path's **progress** ``ℓ_i``, not with time (:func:`progress`): a path starts at
rest, and a correction faded over a time would move the reference back by the gap while the
path has hardly moved (measured: 3-55 mm of backtrack, worse than none). ``ℓ_i`` sums the
steps of the path in units of ``max_start_gap`` (the larger of position and angle), and the
blend ends at ``ℓ_b = k u`` with ``u`` the gap in the same units and ``k`` the ``blend``
(at most the whole path). The correction then changes at most ``1.875 / k`` as fast as the
path progresses (``max σ' = 15/8``): with ``k >= 2`` the spliced path never runs back along
the planned one. A path without progress (one sample, or at rest) becomes ``x_c`` held.

Beyond ``max_start_gap`` the path is refused (:class:`StartGapError`): the current motion
goes on. The planner re-plans when the desired pose moved by more than a fraction of that gap while
planning (:class:`ReplanPolicy`), from where it will be after the re-plan: along the path
the MPC follows (:func:`predicted_on_path`), else at the desired twist
(:func:`predicted_start`).
"""
from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

from sclerp_mpc_ros.core import dual_quaternion as dq
from sclerp_mpc_ros.core import screw_maps as sm
from sclerp_mpc_ros.core.errors import SclerpMpcError
from sclerp_mpc_ros.core.metrics import pose_errors
from sclerp_mpc_ros.core.sclerp import path_from_poses, SampledPath


class StartGapError(SclerpMpcError):
    """A path whose first pose is farther than ``max_start_gap`` from the desired pose."""


@dataclass(frozen=True)
class StartGap:
    """The desired pose relative to a path's first pose: ``position`` [m], ``angle`` [rad]."""

    position: float
    angle: float

    def within(self, position: float, angle: float) -> bool:
        """Whether both parts are at most ``position`` [m] and ``angle`` [rad]."""
        return self.position <= position and self.angle <= angle

    def units(self, position: float, angle: float) -> float:
        """Return the gap in units of ``position`` [m] and ``angle`` [rad], the larger part."""
        return max(self.position / position, self.angle / angle)

    def __str__(self) -> str:
        """Return the gap as ``12.3 mm, 0.0456 rad``."""
        return f'{self.position * 1e3:.1f} mm, {self.angle:.4f} rad'


def start_gap(current: np.ndarray, first: np.ndarray) -> StartGap:
    """Return the gap of the desired pose ``current`` from a path's ``first`` pose (8,)."""
    position, angle = pose_errors(np.asarray(current, dtype=float),
                                  np.asarray(first, dtype=float))
    return StartGap(float(position), float(angle))


def _positive(name: str, value: float) -> None:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0.0):
        raise ValueError(f'{name} must be finite and > 0, got {value!r}')


@dataclass(frozen=True)
class SpliceConfig:
    """
    How far a new path may start from the desired pose, and how it is joined to it.

    ``max_position`` [m] and ``max_angle`` [rad]: the largest start gap spliced (beyond:
    refused); ``blend``: the splice fades over ``blend`` times the gap of path progress
    (>= 2: the spliced path never runs back along the planned one).
    """

    max_position: float = 0.1
    max_angle: float = 0.4
    blend: float = 3.0

    def __post_init__(self) -> None:
        """Refuse non-positive or non-finite values and a blend below 2."""
        for name in ('max_position', 'max_angle', 'blend'):
            _positive(f'SpliceConfig.{name}', getattr(self, name))
        if self.blend < 2.0:
            raise ValueError(f'SpliceConfig.blend must be >= 2, got {self.blend!r}')


def smoothstep(u: np.ndarray) -> np.ndarray:
    """Quintic smoothstep ``σ(u) = 10u³ - 15u⁴ + 6u⁵`` of ``u`` clipped to [0, 1]."""
    u = np.clip(np.asarray(u, dtype=float), 0.0, 1.0)
    return u * u * u * (10.0 + u * (-15.0 + 6.0 * u))


def progress(poses: np.ndarray, config: SpliceConfig) -> np.ndarray:
    r"""
    Return the progress ``ℓ_i`` along ``poses`` (N, 8) in units of ``max_start_gap``.

    .. math:: \ell_0 = 0,\qquad \ell_i = \ell_{i-1} + \max\Big(
              \frac{\|p_i - p_{i-1}\|}{\Delta p_{max}},
              \frac{\|\log(R_i R_{i-1}^T)\|}{\Delta\theta_{max}}\Big)
    """
    poses = np.asarray(poses, dtype=float).reshape(-1, 8)
    ell = np.zeros(len(poses))
    if len(poses) > 1:
        step = sm.displacement(poses[:-1], poses[1:])
        ell[1:] = np.cumsum(np.maximum(np.linalg.norm(step[:, :3], axis=1) / config.max_position,
                                       np.linalg.norm(step[:, 3:], axis=1) / config.max_angle))
    return ell


def splice_weights(poses: np.ndarray, gap: StartGap, config: SpliceConfig) -> np.ndarray:
    """
    Return the weights ``w_i = 1 - σ(ℓ_i / ℓ_b)`` of the correction along ``poses`` (N, 8).

    ``ℓ_b = min(blend · u, ℓ_{N-1})``, ``u = max(gap.position / max_position, gap.angle /
    max_angle)``: 1 at the first sample, 0 from the blend's end on (the last sample at the
    latest); all 1 for a path without progress, 0 after its first move for no gap.
    """
    ell = progress(poses, config)
    if ell[-1] <= 0.0:
        return np.ones(len(ell))
    units = gap.units(config.max_position, config.max_angle)
    end = min(config.blend * units, ell[-1])
    if end <= 0.0:   # no gap: nothing to fade (1 where the path has not moved yet)
        return (ell <= 0.0).astype(float)
    return 1.0 - smoothstep(ell / end)


def splice_path(path: SampledPath, current: np.ndarray, config: SpliceConfig
                ) -> tuple[SampledPath, StartGap]:
    """
    Return ``path`` spliced onto the desired pose ``current`` (8,), and the start gap.

    Raises
    ------
    StartGapError
        The gap exceeds ``max_start_gap``; the message names both.

    """
    current = np.asarray(current, dtype=float)
    gap = start_gap(current, path.poses[0])
    if not gap.within(config.max_position, config.max_angle):
        raise StartGapError(
            f'the path starts {gap} from the desired pose, more than max_start_gap '
            f'[{config.max_position} m, {config.max_angle} rad]: it was planned from a stale '
            'desired pose')
    weights = splice_weights(path.poses, gap, config)
    kept = int(np.argmin(weights > 0.0)) if weights[-1] == 0.0 else len(weights)
    poses = np.array(path.poses, dtype=float)
    h = sm.log(dq.mul(current, dq.conj(path.poses[0])))
    poses[:kept] = dq.mul(sm.exp(weights[:kept, None] * h), poses[:kept])
    poses[0] = current   # exactly the desired pose (the product above: to rounding)
    # the reference twists change up to the step into the first sample kept, no further
    head = path_from_poses(poses[:kept + 1], path.sample_period)
    spliced = SampledPath(
        times=path.times, poses=poses,
        reference_twists=np.concatenate((head.reference_twists,
                                         path.reference_twists[kept + 1:])),
        twists=np.concatenate((head.twists, path.twists[kept + 1:])))
    return spliced, gap


def predicted_start(newest: np.ndarray, twist: np.ndarray, horizon: float) -> np.ndarray:
    r"""
    Return where the desired pose will be after a re-plan: ``exp(h xi / 2) x_n`` (8,).

    ``newest`` ``x_n`` is the desired pose now, ``twist`` the MPC's desired twist now
    ``[p_dot; omega]`` [m/s, rad/s] (base axes, at the TCP point: ``xi`` its integration twist,
    :func:`~sclerp_mpc_ros.core.dual_quaternion.twist_to_dq`), ``horizon`` ``h`` [s] the time
    the re-plan will take (the last plan's). Exact for a motion of constant twist; at rest
    (the old motion ended) ``x_n`` itself; for any other motion the MPC splices the rest
    (:func:`splice_path`).
    """
    newest = np.asarray(newest, dtype=float)
    xi = dq.twist_to_dq(np.asarray(twist, dtype=float), dq.translation(newest))
    return dq.mul(sm.exp(0.5 * float(horizon) * xi), newest)


def predicted_on_path(newest: np.ndarray, path_poses: np.ndarray, horizon: float,
                      period: float, tolerance: tuple[float, float]) -> np.ndarray | None:
    """
    Return where the desired pose will be after a re-plan, along the path it follows (8,).

    The MPC follows the path's samples, one a ``period`` [s]: from the sample nearest to
    ``newest`` (by :func:`start_gap` in units of ``tolerance`` = (position [m], angle [rad]),
    the larger part), ``round(horizon / period)`` samples on, or the last sample if the path
    ends before (the motion stops there, where :func:`predicted_start`'s constant twist would
    overshoot). None when no sample is within ``tolerance``: the desired pose is not on that
    path (spliced away from it, or the path was dropped).
    """
    poses = np.asarray(path_poses, dtype=float)
    position, angle = pose_errors(poses, np.asarray(newest, dtype=float))
    units = np.maximum(position / tolerance[0], angle / tolerance[1])
    nearest = int(np.argmin(units))
    if units[nearest] > 1.0:
        return None
    return poses[min(nearest + int(round(horizon / period)), len(poses) - 1)].copy()


@dataclass(frozen=True)
class ReplanPolicy:
    """
    When the planner plans a request again (from :func:`predicted_start`).

    After each plan the planner takes the newest desired pose: if it moved farther than
    ``fraction`` of ``max_position`` or of ``max_angle`` (the MPC's ``max_start_gap``) from
    the start used, and fewer than ``max_replans`` re-plans were made, it re-plans; not
    again after a re-plan that did not halve the gap (it would not converge). After the
    last plan, a start that moved more than ``max_start_gap`` is refused (the MPC would
    refuse the path).
    """

    max_position: float = 0.1
    max_angle: float = 0.4
    fraction: float = 0.5
    max_replans: int = 2

    def __post_init__(self) -> None:
        """Refuse non-positive limits, a fraction outside (0, 1], a negative count."""
        for name in ('max_position', 'max_angle', 'fraction'):
            _positive(f'ReplanPolicy.{name}', getattr(self, name))
        if self.fraction > 1.0:
            raise ValueError(f'ReplanPolicy.fraction must be <= 1, got {self.fraction!r}')
        if isinstance(self.max_replans, bool) or not (isinstance(self.max_replans, int)
                                                      and self.max_replans >= 0):
            raise ValueError(f'ReplanPolicy.max_replans must be an integer >= 0, got '
                             f'{self.max_replans!r}')

    def replan(self, moved: StartGap, replans: int, before: StartGap | None = None) -> bool:
        """
        Whether to plan again after ``replans`` re-plans, the start having ``moved``.

        ``before``: how far it moved during the plan before (None after the first plan).
        """
        if replans >= self.max_replans or moved.units(self.max_position, self.max_angle) \
                <= self.fraction:
            return False
        return before is None or moved.units(self.max_position, self.max_angle) <= \
            0.5 * before.units(self.max_position, self.max_angle)

    def check(self, moved: StartGap, replans: int, seconds: float) -> None:
        """Raise :class:`StartGapError` if the start ``moved`` beyond ``max_start_gap``."""
        if not moved.within(self.max_position, self.max_angle):
            raise StartGapError(
                f'the desired pose moved {moved} while planning ({replans} re-plans, '
                f'{seconds:.3f} s), more than max_start_gap [{self.max_position} m, '
                f'{self.max_angle} rad]: the path would start from a stale pose; send the '
                'request again')
