r"""
Figures of sampled signals against their limits: finite differences and held ticks.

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
    number of ticks in which each kind exceeded :data:`JOINT_TOLERANCE` times its limit;
    ``held_ticks`` the ticks without a new sample.
    """

    velocity_ratio: float
    acceleration_ratio: float
    jerk_ratio: float
    violations: dict[str, int]
    held_ticks: int


def held_signal(ticks: np.ndarray, values: np.ndarray) -> np.ndarray:
    """
    Per-tick signal of samples at integer ticks: a tick without a sample holds the last one.

    ``ticks`` must be increasing; the result has ``ticks[-1] - ticks[0] + 1`` rows.
    """
    ticks = np.asarray(ticks, dtype=np.int64)
    values = np.asarray(values, dtype=float)
    if len(ticks) == 0:
        return values[:0]
    index = np.searchsorted(ticks, np.arange(ticks[0], ticks[-1] + 1), side='right') - 1
    return values[index]


def joint_signal_figures(velocities: np.ndarray, period: float,
                         limits: JointLimits = PANDA_JOINT_LIMITS,
                         ticks: np.ndarray | None = None,
                         from_rest: bool = True) -> JointFigures:
    r"""
    Joint velocity, acceleration and jerk ratios of a joint velocity signal, libfranka-style.

    The arm checks its joint velocity signal every tick of ``period`` ``dt`` [s] (1 ms):

    .. math:: a_k = \frac{v_k - v_{k-1}}{dt},\qquad j_k = \frac{a_k - a_{k-1}}{dt}

    against its limits (:data:`PANDA_JOINT_LIMITS`, rad/s, rad/s², rad/s³). A tick without
    a sample (one a recorder lost) holds the last one (``v_k = v_{k-1}``), and the next
    sample is checked against the held one over one tick: conservative, since the arm
    bridges a lost command with constant acceleration (:mod:`fake_arm`) and counts its own
    violations.

    Parameters
    ----------
    velocities : np.ndarray, shape (N, 7)
        Joint velocity samples [rad/s] (the commands, or what the arm applied).
    period : float
        Tick ``dt`` [s].
    limits : JointLimits
        Velocity, acceleration and jerk bounds per joint.
    ticks : np.ndarray, shape (N,), optional
        Integer tick of each sample (increasing); a gap of ``n`` ticks holds the previous
        sample ``n - 1`` times. Default: one sample per tick.
    from_rest : bool
        The signal starts from ``v = a = 0`` before the first sample (a motion's start);
        otherwise the first sample has no predecessor and only its velocity is checked.

    """
    velocities = np.asarray(velocities, dtype=float).reshape(-1, len(limits.velocity))
    if ticks is None:
        ticks = np.arange(len(velocities))
    ticks = np.asarray(ticks, dtype=np.int64)
    signal = held_signal(ticks, velocities)
    held = len(signal) - len(velocities)
    if from_rest:
        signal = np.concatenate((np.zeros((2, signal.shape[1])), signal))
        acceleration = np.diff(signal, axis=0) / period
        jerk = np.diff(acceleration, axis=0) / period
        acceleration = acceleration[1:]
        signal = signal[2:]
    else:
        acceleration = np.diff(signal, axis=0) / period
        jerk = np.diff(acceleration, axis=0) / period
    counted = {}
    for name, values, bound in (('velocity', signal, limits.velocity),
                                ('acceleration', acceleration, limits.acceleration),
                                ('jerk', jerk, limits.jerk)):
        counted[name] = int(np.count_nonzero(np.any(np.abs(values) > JOINT_TOLERANCE * bound,
                                                    axis=1))) if len(values) else 0
    return JointFigures(velocity_ratio=max_ratio(signal, limits.velocity),
                        acceleration_ratio=max_ratio(acceleration, limits.acceleration),
                        jerk_ratio=max_ratio(jerk, limits.jerk), violations=counted,
                        held_ticks=int(held))
