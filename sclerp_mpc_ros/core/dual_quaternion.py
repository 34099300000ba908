"""
Unit dual quaternions for rigid motions: algebra, screw log/exp, Hamilton operators.

Conventions (docs/conventions.md):

* a quaternion is ``[w, x, y, z]``; a dual quaternion ``x = r + eps d`` is the 8-vector
  ``vec8(x) = [r_w, r_x, r_y, r_z, d_w, d_x, d_y, d_z]``; a pose is ``x = r + eps 1/2 p r``;
* ``x`` and ``-x`` are the same pose; before a logarithm the sign is chosen so that
  ``r_w >= 0`` (the shorter rotation);
* ``log`` and ``exp`` are the screw maps: for a rotation angle theta in [0, pi], dual angle
  ``theta + eps d`` and screw axis ``l + eps m``, ``log x = 1/2 (theta l + eps (d l + theta m))``.
  ``vec6(2 log x) = [omega; v]`` equals Pinocchio's ``log6`` (angular, linear) of the same
  transform, and ``exp`` matches ``exp6``;
* the integration twist (base frame) is ``xi = omega + eps (p_dot + p x omega)``, so that
  ``x_dot = 1/2 xi x`` and ``x[i] = exp(dt xi / 2) x[i-1]`` for a constant twist (eq:error).

Every function accepts a single element (shape ``(8,)`` / ``(4,)`` / ``(3,)``) or a stack of
them (leading axes broadcast), so that the planner can sample a whole path in one call.
Quaternions in ``[x, y, z, w]`` order exist only at the ROS and Pinocchio boundary, through
:func:`from_position_quaternion_xyzw` and :func:`to_position_quaternion_xyzw`.
"""
from __future__ import annotations

import math

import numpy as np

# Below this rotation angle [rad] the screw maps switch to their Taylor series.
_SMALL_ANGLE = 1e-3

C8 = np.diag([1.0, -1.0, -1.0, -1.0, 1.0, -1.0, -1.0, -1.0])
"""Conjugation matrix: ``vec8(x*) = C8 vec8(x)``."""

IDENTITY = np.array([1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
"""The identity pose ``1``."""


# ------------------------------------------------------------------------- components
def _split(x: np.ndarray):
    """
    Components of ``x`` on its last axis: Python floats for one element, arrays for a stack.

    The ``_*_parts`` functions below take and return such tuples, so each formula is written
    once and runs in scalar arithmetic for a single pose (the 1 kHz path) and vectorised for
    a stack.
    """
    return x.tolist() if x.ndim == 1 else tuple(np.moveaxis(x, -1, 0))


def _join(parts, batched: bool) -> np.ndarray:
    """Inverse of :func:`_split`: stack components (broadcast if ``batched``) on a last axis."""
    if not batched:
        return np.array(parts, dtype=float)
    return np.stack(np.broadcast_arrays(*parts), axis=-1)


def _xp(value):
    """``math`` for a scalar, ``numpy`` for an array."""
    return math if isinstance(value, float) else np


def _quat_mul_parts(a, b):
    """Hamilton product of quaternion components ``(w, x, y, z)``."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw)


def _cross_parts(a, b):
    """Cross product of 3-vector components."""
    return (a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0])


def _translation_parts(x):
    """Position ``p = 2 d r*`` of pose components (8)."""
    rw, rx, ry, rz, dw, dx, dy, dz = x
    _, px, py, pz = _quat_mul_parts((dw, dx, dy, dz), (rw, -rx, -ry, -rz))
    return (2.0 * px, 2.0 * py, 2.0 * pz)


def _pose_parts(r, p):
    """Pose components ``r + eps 1/2 p r`` of a unit quaternion and a position."""
    dw, dx, dy, dz = _quat_mul_parts((0.0, p[0], p[1], p[2]), r)
    return (r[0], r[1], r[2], r[3], 0.5 * dw, 0.5 * dx, 0.5 * dy, 0.5 * dz)


# --------------------------------------------------------------------------- quaternions
def _bilinear_matrix(product, n: int, m: int) -> np.ndarray:
    """
    Return ``T`` with ``product(a, b) == T @ outer(a, b).ravel()`` for 1-D ``a``, ``b``.

    Built from the batched ``product`` on basis vectors, so the single-element fast path of
    :func:`quat_mul`, :func:`mul` and :func:`_cross` is the same maths, not a second copy.
    """
    a = np.repeat(np.eye(n), m, axis=0)
    b = np.tile(np.eye(m), (n, 1))
    return np.asarray(product(a, b)).T.copy()


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of quaternions ``[w, x, y, z]`` (broadcast over leading axes)."""
    if a.ndim == 1 and b.ndim == 1:
        return _QUAT_PRODUCT @ np.outer(a, b).ravel()
    return _quat_mul(a, b)


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    parts = [a[..., k] for k in range(4)], [b[..., k] for k in range(4)]
    return np.stack(np.broadcast_arrays(*_quat_mul_parts(*parts)), axis=-1)


def quat_conj(q: np.ndarray) -> np.ndarray:
    """Quaternion conjugate ``q* = [w, -x, -y, -z]``."""
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product on the last axis (faster than ``np.cross`` for small arrays)."""
    if a.ndim == 1 and b.ndim == 1:
        return _CROSS_PRODUCT @ np.outer(a, b).ravel()
    return _batched_cross(a, b)


def _batched_cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    parts = [a[..., k] for k in range(3)], [b[..., k] for k in range(3)]
    return np.stack(np.broadcast_arrays(*_cross_parts(*parts)), axis=-1)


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
    w, theta = _rotvec_parts(_split(r))
    return _join(w, r.ndim > 1), theta


def _half_sinc_series(t):
    return 0.5 - t * t / 48.0 + t ** 4 / 3840.0


def _half_sinc_exact(t, xp):
    return xp.sin(0.5 * t) / t


def _unit_quat_parts(w, theta):
    """
    Return the unit quaternion ``cos(theta/2) + sin(theta/2) l`` of a rotation vector.

    The rotation vector is ``w = theta l`` (components), ``theta = |w|``.
    """
    half_sinc = _coefficient(theta, _half_sinc_series, _half_sinc_exact)
    return (_xp(theta).cos(0.5 * theta), half_sinc * w[0], half_sinc * w[1], half_sinc * w[2])


# ---------------------------------------------------------------------- dual quaternions
def mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Dual-quaternion product ``a b = ra rb + eps (ra db + da rb)``."""
    if a.ndim == 1 and b.ndim == 1:
        return _DQ_PRODUCT @ np.outer(a, b).ravel()
    return _mul(a, b)


def _mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ra, da = a[..., :4], a[..., 4:]
    rb, db = b[..., :4], b[..., 4:]
    return np.concatenate((quat_mul(ra, rb), quat_mul(ra, db) + quat_mul(da, rb)), axis=-1)


_QUAT_PRODUCT = _bilinear_matrix(_quat_mul, 4, 4)
_CROSS_PRODUCT = _bilinear_matrix(_batched_cross, 3, 3)
_DQ_PRODUCT = _bilinear_matrix(_mul, 8, 8)


def conj(x: np.ndarray) -> np.ndarray:
    """Dual-quaternion conjugate ``x* = r* + eps d*``, i.e. ``C8 vec8(x)``."""
    return x * np.diagonal(C8)


def norm(x: np.ndarray) -> np.ndarray:
    """
    Dual norm ``||x|| = sqrt(x x*)`` as the pair ``[|r|, (r . d) / |r|]`` (primary, dual).

    A unit dual quaternion has norm ``[1, 0]``.
    """
    r, d = x[..., :4], x[..., 4:]
    nr = np.sqrt(np.sum(r * r, axis=-1))
    return np.stack((nr, np.sum(r * d, axis=-1) / nr), axis=-1)


def normalize(x: np.ndarray) -> np.ndarray:
    """
    Nearest unit dual quaternion: ``r <- r / |r|``, ``d <- d / |r|`` minus its part along ``r``.

    Raises
    ------
    ValueError
        If the primary part is (numerically) zero: such an 8-vector is no pose.

    """
    x = np.asarray(x, dtype=float)
    r, d = x[..., :4], x[..., 4:]
    nr = np.sqrt(np.sum(r * r, axis=-1, keepdims=True))
    if np.any(~np.isfinite(nr)) or np.any(nr < 1e-12):
        raise ValueError(f'cannot normalise a dual quaternion with primary norm {nr.ravel()}')
    r = r / nr
    d = d / nr
    d = d - np.sum(r * d, axis=-1, keepdims=True) * r
    return np.concatenate((r, d), axis=-1)


def shortest(x: np.ndarray) -> np.ndarray:
    """Return the representative of the pose ``x ~ -x`` whose primary real part is >= 0."""
    if x.ndim == 1:
        return x * (-1.0 if x[0] < 0.0 else 1.0)
    return x * np.where(x[..., :1] < 0.0, -1.0, 1.0)


def from_rotation_translation(r: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Pose ``x = r + eps 1/2 p r`` from a unit quaternion ``r`` [w, x, y, z] and ``p`` [m]."""
    p_quat = np.concatenate((np.zeros(p.shape[:-1] + (1,)), p), axis=-1)
    return np.concatenate((r, 0.5 * quat_mul(p_quat, r)), axis=-1)


def rotation(x: np.ndarray) -> np.ndarray:
    """Primary part ``r`` of the pose (unit quaternion [w, x, y, z])."""
    return x[..., :4]


def translation(x: np.ndarray) -> np.ndarray:
    """Position ``p = 2 d r*`` of the pose [m], a 3-vector."""
    return _join(_translation_parts(_split(x)), x.ndim > 1)


def vec6(h: np.ndarray) -> np.ndarray:
    """Imaginary parts ``[h_x, h_y, h_z, h'_x, h'_y, h'_z]`` of a (pure) dual quaternion."""
    return np.concatenate((h[..., 1:4], h[..., 5:8]), axis=-1)


def pure(primary: np.ndarray, dual: np.ndarray) -> np.ndarray:
    """Pure dual quaternion ``primary + eps dual`` from two 3-vectors."""
    zeros = np.zeros(primary.shape[:-1] + (1,))
    return np.concatenate((zeros, primary, zeros, dual), axis=-1)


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
    return _join(_log_parts(_split(x)), x.ndim > 1)


def _log_parts(x):
    """:func:`log` of pose components with ``r_w >= 0``."""
    w, theta = _rotvec_parts(x[:4])
    p = _translation_parts(x)
    c2 = _coefficient(theta, _log_c2_series, _log_c2_exact)
    wxp = _cross_parts(w, p)
    wxwxp = _cross_parts(w, wxp)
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
    return _join(_exp_parts(_split(h)), h.ndim > 1)


def _exp_parts(h):
    """:func:`exp` of pure dual-quaternion components (8)."""
    w = (2.0 * h[1], 2.0 * h[2], 2.0 * h[3])
    v = (2.0 * h[5], 2.0 * h[6], 2.0 * h[7])
    theta = _xp(w[0]).sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    a1 = _coefficient(theta, _exp_a1_series, _exp_a1_exact)
    a2 = _coefficient(theta, _exp_a2_series, _exp_a2_exact)
    wxv = _cross_parts(w, v)
    wxwxv = _cross_parts(w, wxv)
    p = [v[k] + a1 * wxv[k] + a2 * wxwxv[k] for k in range(3)]
    return _pose_parts(_unit_quat_parts(w, theta), p)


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


# ------------------------------------------------------------------- Hamilton operators
def _hamilton4_plus(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q
    return np.array([[w, -x, -y, -z], [x, w, -z, y], [y, z, w, -x], [z, -y, x, w]])


def _hamilton4_minus(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q
    return np.array([[w, -x, -y, -z], [x, w, z, -y], [y, -z, w, x], [z, y, -x, w]])


def _hamilton8(h4, x: np.ndarray) -> np.ndarray:
    hr = h4(x[:4])
    out = np.zeros((8, 8))
    out[:4, :4] = hr
    out[4:, 4:] = hr
    out[4:, :4] = h4(x[4:])
    return out


def _linear_operator(h4) -> np.ndarray:
    """
    Matrix ``S`` (64, 8) with ``_hamilton8(h4, x).ravel() == S @ x`` (the map is linear in x).

    Built once, so that ``H(x)`` costs one matrix product instead of an entry-by-entry build.
    """
    operator = np.stack([_hamilton8(h4, basis).ravel() for basis in np.eye(8)], axis=1)
    operator.setflags(write=False)
    return operator


_HAMILTON_PLUS_OPERATOR = _linear_operator(_hamilton4_plus)
_HAMILTON_MINUS_OPERATOR = _linear_operator(_hamilton4_minus)


def hamilton_plus(x: np.ndarray) -> np.ndarray:
    """``H+8(x)`` with ``vec8(x y) = H+8(x) vec8(y)`` (a single 8-vector)."""
    return (_HAMILTON_PLUS_OPERATOR @ np.asarray(x, dtype=float)).reshape(8, 8)


def hamilton_minus(x: np.ndarray) -> np.ndarray:
    """``H-8(x)`` with ``vec8(y x) = H-8(x) vec8(y)`` (a single 8-vector)."""
    return (_HAMILTON_MINUS_OPERATOR @ np.asarray(x, dtype=float)).reshape(8, 8)


def adjoint(x: np.ndarray, h: np.ndarray) -> np.ndarray:
    """Adjoint ``Ad(x) h = x h x*`` (eq:adj_transf): a twist of frame x expressed in the base."""
    return mul(mul(x, h), conj(x))


# ------------------------------------------------------------------------------- twists
def twist_to_dq(twist: np.ndarray, p: np.ndarray) -> np.ndarray:
    """
    Integration twist ``xi = omega + eps (p_dot + p x omega)`` of a 6-vector twist.

    ``twist = [vx, vy, vz, wx, wy, wz]``: the velocity of the point ``p`` [m/s] and the angular
    velocity [rad/s], both in base-frame axes (geometry_msgs/Twist order).
    """
    twist = np.asarray(twist, dtype=float)
    p = np.asarray(p, dtype=float)
    return _join(_twist_parts(_split(twist), _split(p)), twist.ndim > 1 or p.ndim > 1)


def _twist_parts(twist, p):
    """:func:`twist_to_dq` of components: ``[p_dot; omega]`` (6) and the point ``p`` (3)."""
    vx, vy, vz, wx, wy, wz = twist
    pxw = _cross_parts(p, (wx, wy, wz))
    return (0.0, wx, wy, wz, 0.0, vx + pxw[0], vy + pxw[1], vz + pxw[2])


def dq_to_twist(xi: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Inverse of :func:`twist_to_dq`: ``[p_dot; omega]`` with ``p_dot = xi_dual - p x omega``."""
    w = xi[..., 1:4]
    return np.concatenate((xi[..., 5:8] - _cross(p, w), w), axis=-1)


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
    xi = _twist_parts(twist.tolist(), _translation_parts(x.tolist()))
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


def rotation_angle(x: np.ndarray) -> np.ndarray:
    """Rotation angle theta in [0, pi] of the pose (the shorter rotation) [rad]."""
    r = shortest(x)[..., :4]
    return 2.0 * np.arctan2(np.sqrt(np.sum(r[..., 1:] ** 2, axis=-1)), r[..., 0])


# ------------------------------------------------------------------------- conversions
def from_position_quaternion_xyzw(position, quaternion_xyzw) -> np.ndarray:
    """Pose from a position [m] and a unit quaternion in ROS order ``[x, y, z, w]``."""
    q = np.asarray(quaternion_xyzw, dtype=float)
    r = np.concatenate((q[..., 3:4], q[..., :3]), axis=-1)
    return from_rotation_translation(r, np.asarray(position, dtype=float))


def to_position_quaternion_xyzw(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Position [m] and quaternion in ROS order ``[x, y, z, w]`` (``w >= 0``) of a pose."""
    x = shortest(np.asarray(x, dtype=float))
    parts = _split(x)
    batched = x.ndim > 1
    return (_join(_translation_parts(parts), batched),
            _join((parts[1], parts[2], parts[3], parts[0]), batched))


def from_se3(transform) -> np.ndarray:
    """Pose of a ``pinocchio.SE3`` (rotation matrix and translation)."""
    import pinocchio as pin
    q = pin.Quaternion(transform.rotation).coeffs()  # x, y, z, w
    return from_position_quaternion_xyzw(np.array(transform.translation), np.array(q))


def to_se3(x: np.ndarray):
    """``pinocchio.SE3`` of a unit dual quaternion."""
    import pinocchio as pin
    p, q = to_position_quaternion_xyzw(x)
    return pin.SE3(pin.Quaternion(q[3], q[0], q[1], q[2]).toRotationMatrix(), p)
