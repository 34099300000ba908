"""
Motion inside one MPC step (constant jerk) and the braking fallback of the MPC.

Over ``[t_i, t_i + dt]`` the MPC applies a constant jerk ``j`` from twist ``v_i`` and
acceleration ``a_i``; the functions here give the twist, its mean and its peak inside the
step, the twist-bound margin of the QP's tangent rows, and the braking jerk applied when the
QP's answer is not used (docs/math.md §4).
"""
from __future__ import annotations

import numpy as np

N_AXES = 6


def per_axis_bounds(linear: float, angular: float) -> np.ndarray:
    r"""
    Return per-axis bounds ``[vx vy vz wx wy wz]`` that guarantee two magnitude limits.

    A vector whose three components are each at most :math:`L/\sqrt 3` has a norm of at
    most ``L``; the bounds are rounded down to 1e-4 (the defaults of the parameter file and
    of :class:`~sclerp_mpc_ros.core.mpc.MpcConfig`, the same numbers).
    """
    return np.floor(np.array([linear] * 3 + [angular] * 3) / np.sqrt(3.0) * 1e4) / 1e4


def _tau_columns(tau):
    tau = np.asarray(tau, dtype=float)
    return tau if tau.ndim == 0 else tau[..., None]


def segment_at(twist0: np.ndarray, acceleration0: np.ndarray, jerk: np.ndarray,
               tau) -> tuple[np.ndarray, np.ndarray]:
    """
    Return twist and acceleration at ``tau`` after a sample, the jerk being constant.

    Parameters
    ----------
    twist0, acceleration0, jerk : np.ndarray
        (6,) at the start of the step and the applied jerk.
    tau : float or np.ndarray
        Time since the sample [s]; an array of shape (m,) gives (m, 6) outputs.

    Returns
    -------
    tuple of np.ndarray
        ``v = v0 + a0 τ + ½ j τ²`` and ``a = a0 + j τ``.

    """
    t = tau if isinstance(tau, float) else _tau_columns(tau)
    v0, a0, j = (np.asarray(x, dtype=float) for x in (twist0, acceleration0, jerk))
    return v0 + a0 * t + 0.5 * j * t * t, a0 + j * t


def segment_mean_twist(twist0: np.ndarray, acceleration0: np.ndarray, jerk: np.ndarray,
                       tau) -> np.ndarray:
    """
    Return the mean twist over [0, tau], ``(1/τ)∫v = v0 + a0 τ/2 + j τ²/6`` (v0 at τ = 0).

    ``tau`` times the mean is the exact displacement of each component over [0, tau].
    """
    t = tau if isinstance(tau, float) else _tau_columns(tau)
    return mean_twist(*(np.asarray(x, dtype=float) for x in (twist0, acceleration0, jerk)), t)


def mean_twist(v0, a0, j, t):
    """``v0 + a0 t/2 + j t²/6``, broadcast (plain arithmetic: compiled code calls it too)."""
    return v0 + 0.5 * a0 * t + j * t * t / 6.0


def segment_peak(twist0: np.ndarray, acceleration0: np.ndarray, jerk: np.ndarray,
                 dt: float) -> np.ndarray:
    """Return the (6,) maximum of |v(τ)| over τ in [0, dt] (exact: v is quadratic in τ)."""
    v0, a0, j = (np.asarray(x, dtype=float) for x in (twist0, acceleration0, jerk))
    v1 = v0 + a0 * dt + 0.5 * j * dt * dt
    peak = np.maximum(np.abs(v0), np.abs(v1))
    with np.errstate(divide='ignore', invalid='ignore'):
        tau_star = np.where(j != 0.0, -a0 / np.where(j != 0.0, j, 1.0), -1.0)
    inside = (tau_star > 0.0) & (tau_star < dt)
    v_star = v0 + 0.5 * a0 * np.where(inside, tau_star, 0.0)
    return np.where(inside, np.maximum(peak, np.abs(v_star)), peak)


def twist_bound_margin(dt: float, acceleration_limit: np.ndarray,
                       jerk_limit: np.ndarray) -> np.ndarray:
    """
    Return the (6,) tightening of the twist bound in the QP's tangent rows.

    The QP bounds ``|v_k ± a_k dt/2| <= v_max - margin`` at every predicted sample. Inside a
    step the twist is quadratic in τ: where it is concave it lies below its tangents at both
    ends, each of which stays inside ``v_max`` over half the step, and where it is convex it
    peaks at a sample, so the continuous-time twist stays inside ``v_max`` (docs/math.md §4).
    The margin keeps every such sample state brakeable at ``j_max``: from ``v = v_max -
    |a| dt/2`` with ``a`` pointing outwards the largest jerk overshoots by ``a²/(2 j_max)``,
    which the tangent row pays for only up to ``|a| dt/2``; hence
    ``margin = max(0, a_max²/(2 j_max) - a_max dt/2)``, zero when ``j_max dt >= a_max``.
    """
    acc = np.asarray(acceleration_limit, dtype=float)
    jerk = np.asarray(jerk_limit, dtype=float)
    return np.maximum(0.0, acc * acc / (2.0 * jerk) - 0.5 * acc * dt)


# --------------------------------------------------------------------------------------------
# Braking fallback
# --------------------------------------------------------------------------------------------

def _brake_axis(v: float, a: float, v_max: float, a_max: float, j_max: float,
                dt: float) -> float:
    """Return one braking jerk for one axis (see :func:`braking_jerk`)."""
    dt2 = dt * dt

    def admissible(u: float, v0: float, a0: float) -> bool:
        a1 = a0 + u * dt
        if abs(u) > j_max or abs(a1) > a_max:
            return False
        return float(segment_peak(np.array([v0]), np.array([a0]), np.array([u]), dt)[0]) \
            <= v_max

    # Dead-beat to rest in two steps, when admissible.
    u1 = -v / dt2 - 1.5 * a / dt
    u2 = v / dt2 + 0.5 * a / dt
    v1 = v + a * dt + 0.5 * u1 * dt2
    a1 = a + u1 * dt
    if admissible(u1, v, a) and admissible(u2, v1, a1):
        return u1
    # Otherwise decelerate along a(v) = -min(a_max, sqrt(j_max v)) (ramp-out jerk j_max/2),
    # in the direction of the velocity reached if the acceleration were removed at max jerk.
    stop = v + a * abs(a) / (2.0 * j_max)
    sign = 1.0 if stop > 0.0 or (stop == 0.0 and v >= 0.0) else -1.0
    vs, as_ = sign * v, sign * a
    target = -min(a_max, np.sqrt(j_max * max(vs, 0.0)))
    # Do not cross zero velocity within the step by more than the dead-beat can absorb.
    target = max(target, -2.0 * max(vs, 0.0) / dt - as_, -a_max)
    u = float(np.clip((target - as_) / dt, -j_max, j_max))
    if not admissible(u, vs, as_):
        # Strongest admissible inward jerk: keeps the overshoot smallest.
        u = max(-j_max, (-a_max - as_) / dt)
    return sign * u


def braking_jerk(state, config) -> np.ndarray:
    """
    Return a (6,) jerk for one step that brings the twist towards rest within the limits.

    Per axis: a two-step dead-beat to ``v = a = 0`` when that stays inside the limits, else a
    deceleration along ``a = -min(a_max, sqrt(j_max |v|))``. Jerk, acceleration (at the step end;
    it is linear in between) and the continuous twist over the step (exact quadratic peak) stay
    inside ``config``'s limits from any state that can still be braked, i.e.
    ``|v| + a²/(2 j_max) <= v_max`` when ``a`` points away from zero.

    Parameters
    ----------
    state : MotionState
        Twist, acceleration at t_i (the jerk field is not used).
    config : MpcConfig
        Limits and period.

    Returns
    -------
    np.ndarray
        (6,) jerk to apply over [t_i, t_{i+1}].

    """
    return np.array([
        _brake_axis(float(state.twist[k]), float(state.acceleration[k]),
                    float(config.twist_limit[k]), float(config.acceleration_limit[k]),
                    float(config.jerk_limit[k]), config.period)
        for k in range(N_AXES)])
