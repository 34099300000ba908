"""
Screw maps of unit dual quaternions: log, exp, power, ScLERP and twist integration.

Conventions (docs/conventions.md), on the algebra of :mod:`~sclerp_mpc_ros.core.dual_quaternion`:

* ``x`` and ``-x`` are the same pose; before a logarithm the sign is chosen so that
  ``r_w >= 0`` (the shorter rotation);
* ``log`` and ``exp`` are the screw maps: for a rotation angle theta in [0, pi], dual angle
  ``theta + eps d`` and screw axis ``l + eps m``, ``log x = 1/2 (theta l + eps (d l + theta m))``.
  ``vec6(2 log x) = [omega; v]`` equals Pinocchio's ``log6`` (angular, linear) of the same
  transform, and ``exp`` matches ``exp6``;
* below a rotation angle of ``_SMALL_ANGLE`` = 1e-3 rad every angle coefficient is its Taylor
  series, so no map is ever NaN;
* the integration twist (base frame) is ``xi = omega + eps (p_dot + p x omega)``, so that
  ``x_dot = 1/2 xi x`` and ``x[i] = exp(dt xi / 2) x[i-1]`` for a constant twist (eq:error).

Every function accepts a single element or a stack of them (leading axes broadcast), as the
algebra does; a single pose runs in scalar arithmetic (the 1 kHz path).
"""
from __future__ import annotations

import math

import numpy as np
from sclerp_mpc_ros.core.dual_quaternion import (
    conj, cross_parts, join_components, mul, pose_parts, quat_conj, quat_mul, shortest,
    split_components, translation, translation_parts, twist_parts, twist_to_dq)

# Below this rotation angle [rad] the screw maps switch to their Taylor series.
_SMALL_ANGLE = 1e-3


# ------------------------------------------------------------------ angle coefficients
def _xp(value):
    """``math`` for a scalar, ``numpy`` for an array."""
    return math if isinstance(value, float) else np


def _coefficient(theta, series, exact):
    """
    Evaluate a screw-map coefficient of the angle theta [rad].

    ``series(theta)`` (a Taylor polynomial) below ``_SMALL_ANGLE``, ``exact(theta, xp)``
    above, with ``xp`` the ``math`` module for a float and ``numpy`` for an array: each
    formula is written once and serves a single pose (fast, on the 1 kHz path) and a stack.
    """
    if isinstance(theta, float) or np.ndim(theta) == 0:
        theta = float(theta)
        return series(theta) if theta < _SMALL_ANGLE else exact(theta, math)
    small = theta < _SMALL_ANGLE
    return np.where(small, series(theta), exact(np.where(small, 1.0, theta), np))


def _rotvec_factor_series(t):
    return 2.0 * (1.0 + t * t / 24.0 + 7.0 * t ** 4 / 5760.0)


def _rotvec_factor_exact(t, xp):
    return t / xp.sin(0.5 * t)


def _rotvec_parts(r):
    """
    Return the rotation vector ``theta l`` of unit quaternion components with ``r_w >= 0``.

    Also returns theta. ``theta = 2 atan2(|r_v|, r_w)`` in [0, pi];
    ``theta l = (theta / sin(theta/2)) r_v`` with the series
    ``2 (1 + theta^2/24 + 7 theta^4/5760)`` for a small angle.
    """
    rw, rx, ry, rz = r
    xp = _xp(rw)
    atan2 = math.atan2 if xp is math else np.arctan2
    theta = 2.0 * atan2(xp.sqrt(rx * rx + ry * ry + rz * rz), rw)
    factor = _coefficient(theta, _rotvec_factor_series, _rotvec_factor_exact)
    return (factor * rx, factor * ry, factor * rz), theta


def _rotvec_of_unit_quat(r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return the rotation vector of a unit quaternion with ``r_w >= 0``, and theta."""
    w, theta = _rotvec_parts(split_components(r))
    return join_components(w, r.ndim > 1), theta


def _half_sinc_series(t):
    return 0.5 - t * t / 48.0 + t ** 4 / 3840.0


def _half_sinc_exact(t, xp):
    return xp.sin(0.5 * t) / t


def half_sinc(theta: float) -> float:
    """``sin(θ/2) / θ`` of one angle [rad] >= 0: :func:`unit_quat_parts`' coefficient."""
    return (_half_sinc_series(theta) if theta < _SMALL_ANGLE
            else math.sin(0.5 * theta) / theta)


SCALAR_FUNCTIONS = (half_sinc, _half_sinc_series)
"""Plain scalar arithmetic that compiled code calls too (registered with numba's
``register_jitable`` by the compiled modules; this module stays free of numba)."""


def unit_quat_parts(w, theta):
    """
    Return the unit quaternion ``cos(theta/2) + sin(theta/2) l`` of a rotation vector.

    The rotation vector is ``w = theta l`` (components), ``theta = |w|``.
    """
    half_sinc = _coefficient(theta, _half_sinc_series, _half_sinc_exact)
    return (_xp(theta).cos(0.5 * theta), half_sinc * w[0], half_sinc * w[1], half_sinc * w[2])


# ------------------------------------------------------------------------------ screw maps
def _log_c2_series(t):
    return 1.0 / 12.0 + t * t / 720.0 + t ** 4 / 30240.0


def _log_c2_exact(t, xp):
    return (1.0 - 0.5 * t / xp.tan(0.5 * t)) / (t * t)


def log(x: np.ndarray) -> np.ndarray:
    r"""
    Screw logarithm of a unit dual quaternion, a pure dual quaternion.

    .. math:: \log x = \tfrac12 (\theta l + \varepsilon (d l + \theta m))
              = \tfrac12 (\omega + \varepsilon v),\quad v = V(\omega)^{-1} p

    with ``V`` the left Jacobian of SO(3), ``V^{-1} = I - 1/2 [w]x + c2 [w]x^2`` and
    ``c2 = (1 - (theta/2) cot(theta/2)) / theta^2`` (series ``1/12 + theta^2/720`` near 0).
    The sign rule ``r_w >= 0`` is applied first, so theta is in [0, pi]. Never NaN.
    """
    x = shortest(np.asarray(x, dtype=float))
    return join_components(_log_parts(split_components(x)), x.ndim > 1)


def _log_parts(x):
    """:func:`log` of pose components with ``r_w >= 0``."""
    w, theta = _rotvec_parts(x[:4])
    p = translation_parts(x)
    c2 = _coefficient(theta, _log_c2_series, _log_c2_exact)
    wxp = cross_parts(w, p)
    wxwxp = cross_parts(w, wxp)
    v = [p[k] - 0.5 * wxp[k] + c2 * wxwxp[k] for k in range(3)]
    return (0.0, 0.5 * w[0], 0.5 * w[1], 0.5 * w[2], 0.0, 0.5 * v[0], 0.5 * v[1], 0.5 * v[2])


def screw_log(x: np.ndarray, long_way: bool = False) -> np.ndarray:
    r"""
    :func:`log` of one screw between the two that join the same poses, a pure DQ.

    ``x`` and ``-x`` are one pose, so two screw motions reach it: the short one
    (``r_w >= 0``, angle ``θ`` in [0, π], :func:`log`) and the long one, about the same axis
    line the other way round, ``θ' = θ - 2π`` (rotation vector ``(θ - 2π) l``, translation
    ``V(ω')⁻¹ p`` as in :func:`log`). ``exp(screw_log(x, True)) = x`` up to sign. A pure
    translation (``θ = 0``) has no long screw: both are the same.
    """
    x = shortest(np.asarray(x, dtype=float))
    if not long_way:
        return log(x)
    w, theta = _rotvec_of_unit_quat(x[:4])
    if theta < _SMALL_ANGLE:
        return log(x)
    w_long = w * ((theta - 2.0 * math.pi) / theta)
    t = 2.0 * math.pi - theta
    p = translation(x)
    wxp = np.cross(w_long, p)
    v = p - 0.5 * wxp + _log_c2_exact(t, math) * np.cross(w_long, wxp)
    return 0.5 * np.concatenate(([0.0], w_long, [0.0], v))


def _exp_a1_series(t):
    return 0.5 - t * t / 24.0 + t ** 4 / 720.0


def _exp_a1_exact(t, xp):
    return (1.0 - xp.cos(t)) / (t * t)


def _exp_a2_series(t):
    return 1.0 / 6.0 - t * t / 120.0 + t ** 4 / 5040.0


def _exp_a2_exact(t, xp):
    return (t - xp.sin(t)) / (t * t * t)


def exp(h: np.ndarray) -> np.ndarray:
    r"""
    Screw exponential of a pure dual quaternion ``h = 1/2 (omega + eps v)``, a unit pose.

    .. math:: r = \cos\tfrac{\theta}{2} + \sin\tfrac{\theta}{2} l,\quad
              p = V(\omega) v,\quad x = r + \varepsilon \tfrac12 p r

    with ``V = I + (1 - cos theta)/theta^2 [w]x + (theta - sin theta)/theta^3 [w]x^2``
    (Taylor series near theta = 0). The inverse of :func:`log` on pure dual quaternions.
    """
    h = np.asarray(h, dtype=float)
    return join_components(_exp_parts(split_components(h)), h.ndim > 1)


def _exp_parts(h):
    """:func:`exp` of pure dual-quaternion components (8)."""
    w = (2.0 * h[1], 2.0 * h[2], 2.0 * h[3])
    v = (2.0 * h[5], 2.0 * h[6], 2.0 * h[7])
    theta = _xp(w[0]).sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    a1 = _coefficient(theta, _exp_a1_series, _exp_a1_exact)
    a2 = _coefficient(theta, _exp_a2_series, _exp_a2_exact)
    wxv = cross_parts(w, v)
    wxwxv = cross_parts(w, wxv)
    p = [v[k] + a1 * wxv[k] + a2 * wxwxv[k] for k in range(3)]
    return pose_parts(unit_quat_parts(w, theta), p)


def power(x: np.ndarray, tau: np.ndarray | float) -> np.ndarray:
    """Screw power ``x^tau = exp(tau log x)``: a fraction tau of the screw motion of ``x``."""
    tau = np.asarray(tau, dtype=float)
    return exp(tau[..., None] * log(x))


def sclerp(xa: np.ndarray, xb: np.ndarray, tau: np.ndarray | float) -> np.ndarray:
    r"""
    Screw linear interpolation (eq:sclerp_equation, eq:x_d).

    .. math:: \mathrm{ScLERP}(x_a, x_b; \tau) = x_a (x_a^* x_b)^{\tau}

    The sign rule is applied to the relative pose ``xa* xb``, so antipodal representatives of
    ``xb`` give the same (shorter) screw motion. ``tau`` may be an array of samples.
    """
    return mul(xa, power(mul(conj(xa), xb), tau))


# --------------------------------------------------------------------- motion over time
def integrate(x: np.ndarray, twist: np.ndarray, dt: float) -> np.ndarray:
    """
    One step of ``x_dot = 1/2 xi x`` with the twist held: ``exp(dt xi / 2) x`` (eq:error).

    ``twist`` is the 6-vector ``[p_dot; omega]`` at the pose's own point ``p(x)``.
    """
    x = np.asarray(x, dtype=float)
    twist = np.asarray(twist, dtype=float)
    if x.ndim > 1 or twist.ndim > 1:
        xi = twist_to_dq(twist, translation(x))
        return mul(exp(0.5 * dt * xi), x)
    half = 0.5 * dt
    xi = twist_parts(twist.tolist(), translation_parts(x.tolist()))
    return mul(np.array(_exp_parts([half * c for c in xi])), x)


def reference_twist(x_prev: np.ndarray, x_next: np.ndarray, dt: float) -> np.ndarray:
    """C0 reference twist ``xi_r = (2/dt) log(x[i] x*[i-1])`` (eq:xi_r), a pure DQ."""
    return (2.0 / dt) * log(mul(x_next, conj(x_prev)))


def displacement(x_from: np.ndarray, x_to: np.ndarray) -> np.ndarray:
    """
    Pose of ``x_to`` relative to ``x_from`` as ``[p_to - p_from; rotation vector]``.

    The rotation vector is that of ``r_to r_from*`` (base-frame axes, [rad]). This is the
    6-vector whose time derivative is the twist ``[p_dot; omega]`` to first order, used by
    the MPC's pose-correction term.
    """
    r_rel = shortest(quat_mul(x_to[..., :4], quat_conj(x_from[..., :4])))
    w, _ = _rotvec_of_unit_quat(r_rel)
    return np.concatenate((translation(x_to) - translation(x_from), w), axis=-1)
