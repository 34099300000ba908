r"""
The TCP's own motion, measured: poses by forward kinematics, twists and their derivatives.

Poses are unit dual quaternions (core order, quaternions ``[w, x, y, z]``) of the TCP in the
base frame (``panda_link0``); twists are ``[vx, vy, vz, wx, wy, wz]`` of the TCP point in base
axes [m/s, rad/s], from the poses at their sample times [s].
"""
from __future__ import annotations

import numpy as np

from sclerp_mpc_ros.core import dual_quaternion as dq
from sclerp_mpc_ros.core.signals import max_ratio, time_derivative


def tcp_poses(kinematics, joint_positions: np.ndarray) -> np.ndarray:
    """
    TCP poses by forward kinematics of joint positions.

    Parameters
    ----------
    kinematics : ArmKinematics
        The arm model (its ``fk(q)``, TCP frame in the base frame).
    joint_positions : np.ndarray, shape (N, 7)
        Joint positions [rad].

    Returns
    -------
    np.ndarray, shape (N, 8)
        Unit dual quaternions of the TCP in the base frame.

    """
    q = np.asarray(joint_positions, dtype=float).reshape(-1, 7)
    return np.array([kinematics.fk(row) for row in q]).reshape(-1, 8)


def _rotation_vectors(r: np.ndarray) -> np.ndarray:
    """Rotation vectors ``theta * axis`` [rad] of unit quaternions ``[w, x, y, z]``."""
    r = np.where(r[..., :1] < 0.0, -r, r)
    s = np.linalg.norm(r[..., 1:], axis=-1)
    angle = 2.0 * np.arctan2(s, r[..., 0])
    with np.errstate(divide='ignore', invalid='ignore'):
        factor = np.where(s > 1e-12, angle / np.where(s > 1e-12, s, 1.0), 2.0 / r[..., 0])
    return factor[..., None] * r[..., 1:]


def tcp_twists(times: np.ndarray, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    r"""
    Twist of the TCP from consecutive poses, ``(midpoint times, twists)``.

    Between samples ``k-1`` and ``k`` (:math:`\Delta t_k = t_k - t_{k-1}`):

    .. math:: \dot p = \frac{p_k - p_{k-1}}{\Delta t_k},\qquad
              \omega = \frac{\log(R_k R_{k-1}^T)}{\Delta t_k},

    with ``log`` the rotation vector (base axes) of the relative rotation, computed on the
    quaternions as ``r_k r_{k-1}^*``. Each twist ``[p_dot, omega]`` [m/s, rad/s] is placed at
    the middle of its interval, :math:`(t_{k-1} + t_k) / 2`. Samples with
    :math:`\Delta t \le 0` are dropped.
    """
    times = np.asarray(times, dtype=float)
    poses = np.asarray(poses, dtype=float).reshape(-1, 8)
    keep = np.concatenate(([True], np.diff(times) > 0.0)) if len(times) else np.zeros(0, bool)
    times, poses = times[keep], poses[keep]
    if len(times) < 2:
        return np.zeros(0), np.zeros((0, 6))
    step = np.diff(times)
    p = dq.translation(poses)
    r = dq.rotation(poses)
    linear = np.diff(p, axis=0) / step[:, None]
    relative = dq.quat_mul(r[1:], dq.quat_conj(r[:-1]))
    angular = _rotation_vectors(relative) / step[:, None]
    return times[:-1] + step / 2, np.concatenate((linear, angular), axis=1)


def tcp_derivative_ratios(times: np.ndarray, poses: np.ndarray, twist_limit: np.ndarray,
                          acceleration_limit: np.ndarray,
                          jerk_limit: np.ndarray) -> tuple[float, float, float]:
    """
    Largest ``|value| / limit`` of the TCP's own twist, acceleration and jerk.

    The twist is :func:`tcp_twists` of the FK poses; its acceleration and jerk are further
    :func:`time_derivative` s. Each ratio is the largest over the 6 axes and all samples of
    ``|value| / limit`` against the per-axis Cartesian limits (``mpc.twist_limit``,
    ``acceleration_limit``, ``jerk_limit``). At 1 kHz this is what the arm's TCP did, whatever
    the MPC commanded.
    """
    t_v, twist = tcp_twists(times, poses)
    t_a, acceleration = time_derivative(t_v, twist)
    _, jerk = time_derivative(t_a, acceleration)
    return (max_ratio(twist, twist_limit), max_ratio(acceleration, acceleration_limit),
            max_ratio(jerk, jerk_limit))
