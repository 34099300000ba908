r"""
Redundancy resolution of the 7-joint arm: joint-limit avoidance and a rest-posture pull.

The pose task has rank 6, so one joint-space direction, the unit null vector ``n`` of the error
Jacobian ``J_e`` (its seventh right singular vector), moves the joints without moving the TCP
(the elbow's self-motion). The controller adds along it

.. math:: \dot q_N = k_N\, \|\dot q_{ff}\|\; n\, n^T g(q),

with ``q_ff`` the feed-forward joint velocity of the desired motion and ``g`` the descent
direction of the secondary objective (dimensionless, per joint):

.. math:: g_i = -\frac{\max(0, q_i - (q_{max,i} - b))}{b}
               + \frac{\max(0, (q_{min,i} + b) - q_i)}{b}
               - w_p \frac{q_i - q_{rest,i}}{(q_{max,i} - q_{min,i}) / 2},

where ``b`` is the activation band [rad] inside each limit and ``w_p`` the posture weight. The
rate is proportional to the path's own joint speed, so the redundancy resolution is
*geometric*: the joint path ``q(s)`` of a path does not depend on its timing (the feasibility
check and the time-optimal timing rest on that), and an arm at rest holds its joints still.
``n n^T`` does not depend on the sign of ``n``. Derivation: docs/math.md §6.2.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import math

import numba
import numpy as np

from sclerp_mpc_ros.core.joint_limits import JointLimits, PANDA_JOINT_LIMITS
from sclerp_mpc_ros.core.kernel_types import FLOAT, MATRIX, VECTOR

READY_POSTURE = (0.0, -math.pi / 4, 0.0, -3 * math.pi / 4, 0.0, math.pi / 2, math.pi / 4)
"""The Panda's ready pose [rad], the default rest posture."""


@dataclass(frozen=True)
class RedundancyConfig:
    """
    Parameters of the null-space term.

    Attributes
    ----------
    gain
        ``k_N``: null-space joint motion per unit of the path's joint motion [rad/rad]; 0
        turns the term off (minimum-norm inverse only).
    limit_band
        ``b`` [rad]: distance inside each position limit where the avoidance acts.
    posture_weight
        ``w_p``: weight of the pull toward ``rest_posture``.
    rest_posture
        (7,) [rad].
    limits
        The joint limits whose position range is avoided.

    """

    gain: float = 1.0
    limit_band: float = 0.4
    posture_weight: float = 0.1
    rest_posture: tuple = READY_POSTURE
    limits: JointLimits = field(default=PANDA_JOINT_LIMITS)

    def __post_init__(self) -> None:
        for name in ('gain', 'posture_weight'):
            value = getattr(self, name)
            if isinstance(value, bool) or not (isinstance(value, (int, float))
                                               and math.isfinite(value) and value >= 0.0):
                raise ValueError(f'{name} must be a finite number >= 0, got {value!r}')
        band = self.limit_band
        if isinstance(band, bool) or not (isinstance(band, (int, float))
                                          and math.isfinite(band) and band > 0.0):
            raise ValueError(f'limit_band must be a finite number > 0, got {band!r}')
        rest = np.asarray(self.rest_posture, dtype=float)
        if rest.shape != (7,) or not np.all(np.isfinite(rest)):
            raise ValueError(f'rest_posture must be 7 finite numbers, got {self.rest_posture!r}')
        if np.any(rest < self.limits.position_min) or np.any(rest > self.limits.position_max):
            raise ValueError(f'rest_posture {rest.tolist()} is outside the joint ranges')
        object.__setattr__(self, 'rest_posture', tuple(float(v) for v in rest))


@numba.njit(FLOAT[::1](VECTOR, MATRIX), cache=True)
def descent_direction(q: np.ndarray, joints: np.ndarray) -> np.ndarray:
    """
    Return ``g(q)`` (7,), the descent direction of the module's equation (compiled).

    ``joints`` holds the rows ``(q_min + b, q_max - b, 1 / b, w_p / half range, rest
    posture)`` (5, 7) of :class:`NullSpaceTerm`.
    """
    g = np.empty(q.size)
    for i in range(q.size):
        # max(0, (q_min + b) - q) - max(0, q - (q_max - b)) = clip(q, q_min + b, q_max - b) - q
        clipped = min(max(q[i], joints[0, i]), joints[1, i])
        g[i] = (clipped - q[i]) * joints[2, i] - (q[i] - joints[4, i]) * joints[3, i]
    return g


@numba.njit(FLOAT[::1](VECTOR, VECTOR, FLOAT, MATRIX, FLOAT), cache=True)
def null_space_velocity(q: np.ndarray, null_vector: np.ndarray, task_speed: float,
                        joints: np.ndarray, gain: float) -> np.ndarray:
    """``q̇_N = k_N |q̇_ff| n nᵀ g(q)`` [rad/s] (7,) (compiled; ``joints`` as in descent)."""
    if gain == 0.0 or task_speed == 0.0:
        return np.zeros(q.size)
    projection = (null_vector * descent_direction(q, joints)).sum()   # n^T g(q)
    return (gain * task_speed * projection) * null_vector


class NullSpaceTerm:
    """The null-space joint velocity of :mod:`redundancy` for one configuration."""

    def __init__(self, config: RedundancyConfig | None = None) -> None:
        self.config = RedundancyConfig() if config is None else config
        limits = self.config.limits
        band = self.config.limit_band
        half_range = 0.5 * (limits.position_max - limits.position_min)
        # rows per joint: q_min + b, q_max - b, 1 / b, w_p / half range, rest posture
        self.joints = np.ascontiguousarray(np.stack([
            limits.position_min + band, limits.position_max - band, np.full(7, 1.0 / band),
            self.config.posture_weight / half_range, np.asarray(self.config.rest_posture,
                                                                dtype=float)]))
        self.gain = float(self.config.gain)

    def descent(self, q: np.ndarray) -> np.ndarray:
        """``g(q)``, the descent direction of the secondary objective (7,)."""
        return descent_direction(np.asarray(q, dtype=float), self.joints)

    def velocity(self, q: np.ndarray, null_vector: np.ndarray, task_speed: float) -> np.ndarray:
        """``q̇_N = k_N |q̇_ff| n nᵀ g(q)`` [rad/s] (7,); ``task_speed = |q̇_ff|`` [rad/s]."""
        return null_space_velocity(q, null_vector, task_speed, self.joints, self.gain)
