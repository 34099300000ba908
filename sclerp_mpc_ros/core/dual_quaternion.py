"""
Unit dual quaternions for rigid motions: algebra, Hamilton operators, twists, conversions.

Conventions (docs/conventions.md):

* a quaternion is ``[w, x, y, z]``; a dual quaternion ``x = r + eps d`` is the 8-vector
  ``vec8(x) = [r_w, r_x, r_y, r_z, d_w, d_x, d_y, d_z]``; a pose is ``x = r + eps 1/2 p r``;
* ``x`` and ``-x`` are the same pose; :func:`shortest` picks the representative with
  ``r_w >= 0`` (the shorter rotation);
* the integration twist (base frame) is ``xi = omega + eps (p_dot + p x omega)``, so that
  ``x_dot = 1/2 xi x`` (:func:`twist_to_dq`, :func:`dq_to_twist`).

The screw maps (log, exp, ScLERP, integration of a twist) are in
:mod:`~sclerp_mpc_ros.core.screw_maps`, built on this algebra.

Every function accepts a single element (shape ``(8,)`` / ``(4,)`` / ``(3,)``) or a stack of
them (leading axes broadcast), so that the planner can sample a whole path in one call.
Quaternions in ``[x, y, z, w]`` order exist only at the ROS and Pinocchio boundary, through
:func:`from_position_quaternion_xyzw` and :func:`to_position_quaternion_xyzw`.
"""
from __future__ import annotations

import numpy as np

C8 = np.diag([1.0, -1.0, -1.0, -1.0, 1.0, -1.0, -1.0, -1.0])
"""Conjugation matrix: ``vec8(x*) = C8 vec8(x)``."""

IDENTITY = np.array([1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
"""The identity pose ``1``."""


# ------------------------------------------------------------------------- components
def split_components(x: np.ndarray):
    """
    Components of ``x`` on its last axis: Python floats for one element, arrays for a stack.

    The ``*_parts`` functions (here and in :mod:`~sclerp_mpc_ros.core.screw_maps`) take and
    return such tuples, so each formula is written once and runs in scalar arithmetic for a
    single pose (the 1 kHz path) and vectorised for a stack.
    """
    return x.tolist() if x.ndim == 1 else tuple(np.moveaxis(x, -1, 0))


def join_components(parts, batched: bool) -> np.ndarray:
    """Inverse of :func:`split_components`: stack components (broadcast if ``batched``)."""
    if not batched:
        return np.array(parts, dtype=float)
    return np.stack(np.broadcast_arrays(*parts), axis=-1)


def quat_mul_parts(a, b):
    """Hamilton product of quaternion components ``(w, x, y, z)``."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw)


def cross_parts(a, b):
    """Cross product of 3-vector components."""
    return (a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0])


def translation_parts(x):
    """Position ``p = 2 d r*`` of pose components (8)."""
    rw, rx, ry, rz, dw, dx, dy, dz = x
    _, px, py, pz = quat_mul_parts((dw, dx, dy, dz), (rw, -rx, -ry, -rz))
    return (2.0 * px, 2.0 * py, 2.0 * pz)


def pose_parts(r, p):
    """Pose components ``r + eps 1/2 p r`` of a unit quaternion and a position."""
    dw, dx, dy, dz = quat_mul_parts((0.0, p[0], p[1], p[2]), r)
    return (r[0], r[1], r[2], r[3], 0.5 * dw, 0.5 * dx, 0.5 * dy, 0.5 * dz)


SCALAR_FUNCTIONS = (quat_mul_parts, translation_parts, pose_parts)
"""The component arithmetic that compiled code calls too (its modules register these with
numba's ``register_jitable``; this module stays free of numba, for the tools)."""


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
    return np.stack(np.broadcast_arrays(*quat_mul_parts(*parts)), axis=-1)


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
    return np.stack(np.broadcast_arrays(*cross_parts(*parts)), axis=-1)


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
    return join_components(translation_parts(split_components(x)), x.ndim > 1)


def rotation_angle(x: np.ndarray) -> np.ndarray:
    """Rotation angle theta in [0, pi] of the pose (the shorter rotation) [rad]."""
    r = shortest(x)[..., :4]
    return 2.0 * np.arctan2(np.sqrt(np.sum(r[..., 1:] ** 2, axis=-1)), r[..., 0])


def vec6(h: np.ndarray) -> np.ndarray:
    """Imaginary parts ``[h_x, h_y, h_z, h'_x, h'_y, h'_z]`` of a (pure) dual quaternion."""
    return np.concatenate((h[..., 1:4], h[..., 5:8]), axis=-1)


def pure(primary: np.ndarray, dual: np.ndarray) -> np.ndarray:
    """Pure dual quaternion ``primary + eps dual`` from two 3-vectors."""
    zeros = np.zeros(primary.shape[:-1] + (1,))
    return np.concatenate((zeros, primary, zeros, dual), axis=-1)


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
    """
    ``H+8(x)`` with ``vec8(x y) = H+8(x) vec8(y)`` (a single float 8-vector).

    Written for numpy and numba alike: the 1 kHz kernels compile this same function
    (:data:`~sclerp_mpc_ros.core.kinematics.compiled_hamilton_plus`).
    """
    return (_HAMILTON_PLUS_OPERATOR @ np.ascontiguousarray(x)).reshape(8, 8)


def hamilton_minus(x: np.ndarray) -> np.ndarray:
    """``H-8(x)`` with ``vec8(y x) = H-8(x) vec8(y)`` (a single float 8-vector; as above)."""
    return (_HAMILTON_MINUS_OPERATOR @ np.ascontiguousarray(x)).reshape(8, 8)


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
    return join_components(twist_parts(split_components(twist), split_components(p)),
                           twist.ndim > 1 or p.ndim > 1)


def twist_parts(twist, p):
    """:func:`twist_to_dq` of components: ``[p_dot; omega]`` (6) and the point ``p`` (3)."""
    vx, vy, vz, wx, wy, wz = twist
    pxw = cross_parts(p, (wx, wy, wz))
    return (0.0, wx, wy, wz, 0.0, vx + pxw[0], vy + pxw[1], vz + pxw[2])


def dq_to_twist(xi: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Inverse of :func:`twist_to_dq`: ``[p_dot; omega]`` with ``p_dot = xi_dual - p x omega``."""
    w = xi[..., 1:4]
    return np.concatenate((xi[..., 5:8] - _cross(p, w), w), axis=-1)


# ------------------------------------------------------------------------- conversions
def from_position_quaternion_xyzw(position, quaternion_xyzw) -> np.ndarray:
    """Pose from a position [m] and a unit quaternion in ROS order ``[x, y, z, w]``."""
    q = np.asarray(quaternion_xyzw, dtype=float)
    r = np.concatenate((q[..., 3:4], q[..., :3]), axis=-1)
    return from_rotation_translation(r, np.asarray(position, dtype=float))


def to_position_quaternion_xyzw(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Position [m] and quaternion in ROS order ``[x, y, z, w]`` (``w >= 0``) of a pose."""
    x = shortest(np.asarray(x, dtype=float))
    parts = split_components(x)
    batched = x.ndim > 1
    return (join_components(translation_parts(parts), batched),
            join_components((parts[1], parts[2], parts[3], parts[0]), batched))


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
