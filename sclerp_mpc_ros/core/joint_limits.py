"""
Joint limits of the Franka Emika Panda.

The real arm checks the commanded joint velocity at every period ``dt`` with the finite
differences ``a[k] = (v[k] - v[k-1]) / dt`` and ``j[k] = (a[k] - a[k-1]) / dt`` against the
limits below (docs/conventions.md, manufacturer's control-parameters page) and stops with a
reflex when one is exceeded; a motion must start at ``v = a = 0``. Commands that keep them are
shaped by :class:`~sclerp_mpc_ros.core.joint_shaper.JointVelocityShaper`.

A period without a command is bridged as the Franka Control Interface bridges a lost packet
("FCI assumes a constant acceleration model", libfranka ``rate_limiting.h``):
:func:`bridged_velocity`, for at most :data:`BRIDGED_PERIODS`, then the velocity is held. The
fake arm applies this model and the controller, after a joint state it did not answer,
continues its shaper by it (docs/math.md §5.7).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

N_JOINTS = 7
PANDA_JOINT_NAMES = tuple(f'panda_joint{i}' for i in range(1, 8))
"""The Panda's arm joints, base to tip: the order of ``q`` and of every joint vector."""
READY_POSE = np.array([0.0, -np.pi / 4, 0.0, -3 * np.pi / 4, 0.0, np.pi / 2, np.pi / 4])
"""The Panda's ready posture [rad] (read-only)."""
READY_POSE.setflags(write=False)
BRIDGED_PERIODS = 3
"""Periods a missing command is bridged by the constant-acceleration model; then held."""


def _limit_vector(name: str, value, positive: bool) -> np.ndarray:
    """Validate one 7-vector of limits and return a read-only float copy."""
    array = np.array(value, dtype=float)
    if array.shape != (N_JOINTS,):
        raise ValueError(f'{name} must have shape ({N_JOINTS},), got {array.shape}')
    if not np.all(np.isfinite(array)):
        raise ValueError(f'{name} must be finite, got {array}')
    if positive and not np.all(array > 0.0):
        raise ValueError(f'{name} must be > 0, got {array}')
    array.setflags(write=False)
    return array


@dataclass(frozen=True)
class JointLimits:
    """
    Per-joint limits of a 7-joint arm.

    Attributes
    ----------
    position_min, position_max : np.ndarray, shape (7,)
        Joint position range [rad], ``position_min < position_max``.
    velocity : np.ndarray, shape (7,)
        Bound on ``|q_dot|`` [rad/s].
    acceleration : np.ndarray, shape (7,)
        Bound on ``|q_ddot|`` [rad/s^2].
    jerk : np.ndarray, shape (7,)
        Bound on ``|q_dddot|`` [rad/s^3].

    Raises
    ------
    ValueError
        If a vector is not of shape (7,), not finite, a rate bound is not positive or a
        position range is empty.

    """

    position_min: np.ndarray
    position_max: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    jerk: np.ndarray

    def __post_init__(self) -> None:
        for name in ('position_min', 'position_max'):
            object.__setattr__(self, name, _limit_vector(name, getattr(self, name), False))
        for name in ('velocity', 'acceleration', 'jerk'):
            object.__setattr__(self, name, _limit_vector(name, getattr(self, name), True))
        if not np.all(self.position_min < self.position_max):
            raise ValueError(f'position_min {self.position_min} must be < position_max '
                             f'{self.position_max}')

    def scaled(self, factor: float) -> 'JointLimits':
        """
        Return limits with velocity, acceleration and jerk bounds times ``factor``.

        The position range stays the same.
        """
        if not (np.isfinite(factor) and factor > 0.0):
            raise ValueError(f'factor must be finite and > 0, got {factor}')
        return JointLimits(self.position_min, self.position_max, factor * self.velocity,
                           factor * self.acceleration, factor * self.jerk)


def bridged_velocity(command: np.ndarray, acceleration: np.ndarray, periods: int,
                     limits: JointLimits, dt: float) -> np.ndarray:
    """
    Return the velocity [rad/s] the arm applies ``periods`` periods after ``command`` was due.

    ``v = command + periods clip(acceleration) dt`` (the command signal continued at its own
    acceleration [rad/s²], clipped to the limit), zero for a joint whose velocity would change
    sign, clipped to the velocity limit. ``periods`` <= :data:`BRIDGED_PERIODS` (the caller
    holds the velocity after that).
    """
    bridged = command + periods * dt * np.clip(acceleration, -limits.acceleration,
                                               limits.acceleration)
    bridged[bridged * command < 0.0] = 0.0
    return np.clip(bridged, -limits.velocity, limits.velocity)


PANDA_JOINT_LIMITS = JointLimits(
    position_min=[-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973],
    position_max=[2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973],
    velocity=[2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61],
    acceleration=[15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0],
    jerk=[7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0],
)
"""Manufacturer limits of the Panda joints (docs/conventions.md table)."""
