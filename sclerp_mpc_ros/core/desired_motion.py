r"""
The desired motion between two MPC ticks: the MPC's own continuous-time solution.

Over ``[t_i, t_i + dt]`` the MPC applies a constant jerk ``j`` from twist ``v_i`` and
acceleration ``a_i`` (jerk-input double integrator, eq:state space), so inside the step

.. math:: v(\tau) = v_i + a_i \tau + \tfrac12 j \tau^2,\quad a(\tau) = a_i + j \tau,

and the desired pose is integrated with the step-mean twist (eq:error)

.. math:: x_d(\tau) = \exp\big(\tfrac{\tau}{2} \bar\xi(\tau)\big)\, x_d[i],\quad
          \bar v(\tau) = \tfrac1\tau \int_0^\tau v = v_i + \tfrac12 a_i \tau
          + \tfrac16 j \tau^2 .

The MPC's next desired pose ``x_d[i+1]`` is this same expression at ``tau = dt``, so the
1 kHz controller that follows :meth:`MotionSegment.sample` never sees a jump at a tick.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sclerp_mpc_ros.core import dual_quaternion as dq
from sclerp_mpc_ros.core.segment import segment_at, segment_mean_twist


@dataclass(frozen=True)
class MotionSegment:
    """
    One MPC step of desired motion, all in the base frame.

    Attributes
    ----------
    start_time
        ``t_i`` [s].
    pose
        ``x_d[i]``, unit dual quaternion of the desired TCP pose at ``t_i``.
    twist, acceleration, jerk
        ``v_i``, ``a_i`` and the constant jerk over the step, 6-vectors
        ``[vx, vy, vz, wx, wy, wz]`` [m/s, rad/s and their derivatives].

    """

    start_time: float
    pose: np.ndarray
    twist: np.ndarray
    acceleration: np.ndarray
    jerk: np.ndarray

    @classmethod
    def at_rest(cls, start_time: float, pose: np.ndarray) -> 'MotionSegment':
        """Return a segment that holds ``pose`` with zero twist, acceleration and jerk."""
        zero = np.zeros(6)
        return cls(start_time, np.asarray(pose, dtype=float), zero, zero, zero)

    def pose_at(self, tau: float) -> np.ndarray:
        """Desired pose ``tau`` seconds after ``start_time``."""
        mean = segment_mean_twist(self.twist, self.acceleration, self.jerk, tau)
        return dq.integrate(self.pose, mean, tau)

    def sample(self, tau: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Desired pose, twist and acceleration ``tau`` seconds after ``start_time``."""
        twist, acceleration = segment_at(self.twist, self.acceleration, self.jerk, tau)
        return self.pose_at(tau), twist, acceleration


def displacement_reference(pose: np.ndarray, window_poses: np.ndarray) -> np.ndarray:
    """
    Return the MPC's (np, 6) pose reference ``[Δp; rotation vector]`` of the window poses.

    Relative to the desired pose ``pose`` (base axes), as the MPC's displacement ``d = ∫ξ``.
    """
    return dq.displacement(pose, window_poses)
