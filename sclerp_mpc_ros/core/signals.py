r"""
Figures of sampled signals against their limits: finite differences, unobserved ticks.

The joint velocity signal is checked as the arm checks it, every tick of its period:
``a_k = (v_k - v_{k-1}) / dt``, ``j_k = (a_k - a_{k-1}) / dt`` against the joint limits
(rad/s, rad/s², rad/s³); twists (6-vectors ``[vx, vy, vz, wx, wy, wz]``, m/s and rad/s in base
axes) are differentiated at their own sample times. Used by :mod:`metrics` and
:mod:`tcp_motion`.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sclerp_mpc_ros.core.joint_limits import JointLimits, PANDA_JOINT_LIMITS

JOINT_TOLERANCE = 1.0 + 1e-9
"""A joint value counts as a violation above this times its limit (as the fake arm)."""


def max_ratio(values: np.ndarray, limit: np.ndarray) -> float:
    """Largest ``|value| / limit`` over all samples and axes (0 without samples)."""
    values = np.asarray(values, dtype=float)
    return float(np.max(np.abs(values) / limit)) if values.size else 0.0


def derivative_ratios(twists: np.ndarray, period: float, twist_limit: np.ndarray,
                      acceleration_limit: np.ndarray,
                      jerk_limit: np.ndarray) -> tuple[float, float, float]:
    r"""
    Largest ``|value| / limit`` over samples and axes of a uniformly sampled twist.

    Acceleration and jerk are the first and second finite differences,
    :math:`a_k = (v_k - v_{k-1}) / T` and :math:`j_k = (a_k - a_{k-1}) / T` with the sample
    period ``T`` [s]. Used for the MPC's commanded twist (``mpc_command``).

    Returns
    -------
    tuple of float
        Twist, acceleration and jerk ratios (dimensionless; 0 without samples).

    """
    twists = np.asarray(twists, dtype=float).reshape(-1, 6)
    acceleration = np.diff(twists, axis=0) / period
    jerk = np.diff(acceleration, axis=0) / period
    return (max_ratio(twists, twist_limit), max_ratio(acceleration, acceleration_limit),
            max_ratio(jerk, jerk_limit))


def time_derivative(times: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    r"""
    Finite difference of samples at (possibly uneven) times, at the interval midpoints.

    :math:`\dot y_{k-1/2} = (y_k - y_{k-1}) / (t_k - t_{k-1})` at :math:`(t_{k-1}+t_k)/2`.
    """
    times = np.asarray(times, dtype=float)
    values = np.asarray(values, dtype=float)
    if len(times) < 2:
        return np.zeros(0), np.zeros((0,) + values.shape[1:])
    step = np.diff(times)
    return times[:-1] + step / 2, np.diff(values, axis=0) / step[:, None]


@dataclass(frozen=True)
class JointFigures:
    """
    The joint velocity signal as the arm checks it (see :func:`joint_signal_figures`).

    Ratios are the largest ``|value| / limit`` over joints and ticks; ``violations`` the
    number of ticks (or holes, see :func:`joint_signal_figures`) in which each kind exceeded
    :data:`JOINT_TOLERANCE` times its limit; ``unobserved_ticks`` the ticks without a sample.
    """

    velocity_ratio: float
    acceleration_ratio: float
    jerk_ratio: float
    violations: dict[str, int]
    unobserved_ticks: int


BISECTION_STEPS = 60
"""Halvings of the bracket of :func:`smallest_step` (2^-60 of it: below float resolution)."""


def smallest_step(before: np.ndarray | None, mean: np.ndarray, after: np.ndarray | None,
                  count: int) -> np.ndarray:
    r"""
    Least largest step of a sequence through ``count`` unknowns of a given mean, per column.

    The unknowns :math:`a_1..a_n` (``n = count``) have the mean ``mean``; ``before``
    (:math:`a_0`) and ``after`` (:math:`a_{n+1}`), where known, precede and follow them. The
    result is :math:`\min \max_i |a_{i+1} - a_i|` over the steps that touch an unknown (a
    linear programme in one dimension). With one end known, :math:`2 |\bar a - a_0| / (n + 1)`
    (the sum of a sequence with steps of at most ``d`` from :math:`a_0` spans
    :math:`n a_0 \pm d\, n (n + 1) / 2`); with both, the smallest ``d`` at which
    :math:`n \bar a` lies between the sums of the lower and the upper envelopes
    :math:`\max / \min(a_0 \mp i d,\ a_{n+1} \mp (n + 1 - i) d)`, found by bisection (the
    sums are monotone in ``d``; every sum between them is reached, the set being convex);
    with neither, 0.
    """
    mean = np.asarray(mean, dtype=float)
    if before is None and after is None:
        return np.zeros_like(mean)
    if before is None or after is None:
        known = before if after is None else after
        return 2.0 * np.abs(mean - known) / (count + 1)
    i = np.arange(1, count + 1)[:, None]
    total = count * mean
    low = np.abs(after - before) / (count + 1)            # the ends alone need this
    high = np.maximum(np.abs(mean - before), np.abs(mean - after))   # a_i = mean suffices
    high = np.maximum(high, low)
    for _ in range(BISECTION_STEPS):
        step = 0.5 * (low + high)
        upper = np.minimum(before + i * step, after + (count + 1 - i) * step).sum(axis=0)
        lower = np.maximum(before - i * step, after - (count + 1 - i) * step).sum(axis=0)
        feasible = (lower <= total) & (total <= upper)
        high = np.where(feasible, step, high)
        low = np.where(feasible, low, step)
    return high


def joint_signal_figures(velocities: np.ndarray, period: float,
                         limits: JointLimits = PANDA_JOINT_LIMITS,
                         ticks: np.ndarray | None = None,
                         from_rest: bool = True) -> JointFigures:
    r"""
    Joint velocity, acceleration and jerk ratios of a joint velocity signal, libfranka-style.

    The arm checks its joint velocity signal every tick of ``period`` ``dt`` [s] (1 ms):

    .. math:: a_k = \frac{v_k - v_{k-1}}{dt},\qquad j_k = \frac{a_k - a_{k-1}}{dt}

    against its limits (:data:`PANDA_JOINT_LIMITS`, rad/s, rad/s², rad/s³). Ticks without a
    sample (a hole: samples a recorder lost, or ticks the arm's late timer stepped without
    publishing) are not guessed: over a hole of ``n`` ticks between the samples ``v_p`` and
    ``v_q`` the figures are the least that every signal through the samples must reach,
    the mean acceleration ``|v_q - v_p| / (n dt)`` and the least largest jerk
    (:func:`smallest_step` of the accelerations, between ``a_p`` and ``a_{q+1}`` where those
    are observed); a hole counts as one violation of a kind that it proves. So every
    violation counted is one the samples show; the arm counts its own, on every tick.

    Parameters
    ----------
    velocities : np.ndarray, shape (N, 7)
        Joint velocity samples [rad/s] (the commands, or what the arm applied).
    period : float
        Tick ``dt`` [s].
    limits : JointLimits
        Velocity, acceleration and jerk bounds per joint.
    ticks : np.ndarray, shape (N,), optional
        Integer tick of each sample (strictly increasing, else ``ValueError``); a gap of
        ``n`` ticks is a hole of ``n - 1`` unobserved ticks. Default: one sample per tick.
    from_rest : bool
        The signal starts from ``v = a = 0`` before the first sample (a motion's start);
        otherwise the first sample has no predecessor and only its velocity is checked.

    """
    velocities = np.asarray(velocities, dtype=float).reshape(-1, len(limits.velocity))
    ticks = (np.arange(len(velocities)) if ticks is None
             else np.asarray(ticks, dtype=np.int64))
    if ticks.shape != (len(velocities),) or np.any(np.diff(ticks) <= 0):
        raise ValueError(f'{len(velocities)} increasing ticks expected, one per sample')
    if from_rest and len(ticks):
        ticks = np.concatenate((ticks[:1] - 2, ticks[:1] - 1, ticks))
        velocities = np.concatenate((np.zeros((2, velocities.shape[1])), velocities))
    figures = {'velocity': [max_ratio(velocities, limits.velocity)]}
    counted = {'velocity': _over(velocities, limits.velocity)}
    # the observed terms: a_k of ticks k - 1, k, j_k of ticks k - 2, k - 1, k
    after_one = np.diff(ticks) == 1
    acceleration = np.diff(velocities, axis=0) / period
    jerk = np.diff(acceleration, axis=0) / period
    observed_jerk = after_one[1:] & after_one[:-1]
    figures['acceleration'] = [max_ratio(acceleration[after_one], limits.acceleration)]
    figures['jerk'] = [max_ratio(jerk[observed_jerk], limits.jerk)]
    counted['acceleration'] = _over(acceleration[after_one], limits.acceleration)
    counted['jerk'] = _over(jerk[observed_jerk], limits.jerk)
    for p in np.flatnonzero(~after_one):
        span = int(ticks[p + 1] - ticks[p])
        mean = acceleration[p] / span   # (v_q - v_p) / (n dt)
        before = acceleration[p - 1] if p >= 1 and after_one[p - 1] else None
        after = acceleration[p + 1] if p + 1 < len(after_one) and after_one[p + 1] else None
        least_jerk = smallest_step(before, mean, after, span) / period
        for name, value, bound in (('acceleration', mean, limits.acceleration),
                                   ('jerk', least_jerk, limits.jerk)):
            figures[name].append(max_ratio(value, bound))
            counted[name] += _over(value[None], bound)
    unobserved = int(ticks[-1] - ticks[0] + 1 - len(ticks)) if len(ticks) else 0
    return JointFigures(velocity_ratio=max(figures['velocity']),
                        acceleration_ratio=max(figures['acceleration']),
                        jerk_ratio=max(figures['jerk']), violations=counted,
                        unobserved_ticks=unobserved)


def _over(values: np.ndarray, bound: np.ndarray) -> int:
    """Rows of ``values`` with a joint over :data:`JOINT_TOLERANCE` times its bound."""
    values = np.asarray(values, dtype=float)
    if not values.size:
        return 0
    return int(np.count_nonzero(np.any(np.abs(values) > JOINT_TOLERANCE * bound, axis=1)))
