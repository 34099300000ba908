r"""
The desired motion of the MPC: its reference along the path window, and between two ticks.

**Between two ticks.** Over ``[t_i, t_i + dt]`` the MPC applies a constant jerk ``j`` from
twist ``v_i`` and acceleration ``a_i`` (jerk-input double integrator, eq:state space), so
inside the step, per axis,

.. math:: v(\tau) = v_i + a_i \tau + \tfrac12 j \tau^2,\quad a(\tau) = a_i + j \tau .

The desired TCP point follows the linear part exactly (its velocity *is* the MPC's twist),
and the orientation turns with the mean angular velocity of the step so far:

.. math:: p(\tau) = p_i + \tau v_i + \tfrac{\tau^2}{2} a_i + \tfrac{\tau^3}{6} j,\qquad
          R(\tau) = \exp\big(\tau\, \bar\omega(\tau)\big) R_i,\quad
          \bar\omega(\tau) = \omega_i + \tfrac12 \alpha_i \tau + \tfrac16 j_\omega \tau^2 .

(The angular velocity is exactly ``ω(τ)`` when the axis of ``ω`` does not change inside the
step.) The MPC's next desired pose ``x_d[i+1]`` is this same expression at ``tau = dt``, so
the 1 kHz controller that follows :meth:`MotionSegment.sample` never sees a jump at a tick.

**Along the window.** The MPC's displacement is the integral of its twist, per axis; its
pose reference (:func:`displacement_reference`) is therefore continuous along the window:
the first pose's rotation vector relative to the desired pose, then the small rotations
between consecutive window poses added up, so a window spanning more than half a turn does
not wrap (docs/math.md).
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
import math

import numba
import numpy as np

from sclerp_mpc_ros.core import dual_quaternion as dq
from sclerp_mpc_ros.core import screw_maps as sm
from sclerp_mpc_ros.core.kernel_types import FLOAT, VECTOR
from sclerp_mpc_ros.core.sclerp import rotation_turns
from sclerp_mpc_ros.core.segment import mean_twist, segment_at, segment_mean_twist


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
        """
        Desired pose ``tau`` [s] after ``start_time`` (point: the twist's integral).

        ``R(τ) = exp(τ ω̄(τ)) R_i`` and ``p(τ) = p_i + τ v̄(τ)`` with the step's mean twist
        ``[v̄; ω̄]`` over ``[0, τ]`` (:func:`pose_after`).
        """
        return pose_after(self.pose, segment_mean_twist(self.twist, self.acceleration,
                                                        self.jerk, tau), float(tau))

    def sample(self, tau: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Desired pose, twist and acceleration ``tau`` seconds after ``start_time``."""
        twist, acceleration = segment_at(self.twist, self.acceleration, self.jerk, tau)
        return self.pose_at(tau), twist, acceleration

    def twist_at(self, tau: float) -> np.ndarray:
        """Desired twist ``tau`` seconds after ``start_time`` [m/s, rad/s] (point)."""
        return segment_at(self.twist, self.acceleration, self.jerk, tau)[0]

    def feedforward(self, tau: float, period: float) -> np.ndarray:
        r"""
        Mean desired twist over the control period that starts at ``tau`` [m/s, rad/s].

        The controller's command is held for one ``period`` ``h`` (zero-order hold), so the
        feed-forward that moves the arm from ``x_d(τ)`` to ``x_d(τ + h)`` in that period is the
        mean twist ``v(τ) + a(τ) h/2 + j h²/6``, not the twist at its start (which lags by
        ``a h / 2`` and leaves a tracking error ``≈ a h / 2K`` while accelerating). It is the
        displacement over ``[τ, τ + h]`` over ``h``: ``((τ + h) v̄(τ + h) - τ v̄(τ)) / h`` with
        the means ``v̄`` from the start of the step.
        """
        return self.reference(tau, period)[1]

    def reference(self, tau: float, period: float) -> tuple[np.ndarray, np.ndarray]:
        """
        Return :meth:`pose_at` ``tau`` and :meth:`feedforward` over ``[τ, τ + period]``.

        One compiled evaluation of the mean twists for both (:func:`reference_kernel`): the
        controller's reference per joint state.
        """
        return reference_kernel(self.pose, self.twist, self.acceleration, self.jerk,
                                float(tau), float(period))


@numba.njit(FLOAT[::1](VECTOR, VECTOR, FLOAT), cache=True)
def pose_after(pose: np.ndarray, mean: np.ndarray, tau: float) -> np.ndarray:
    """
    Return the pose ``tau`` [s] into a step from its start ``pose`` and mean twist ``mean``.

    ``R(τ) = exp(τ ω̄) R_i`` (the unit quaternion of the rotation vector ``τ ω̄``) and
    ``p(τ) = p_i + τ v̄``; compiled, in the scalar component arithmetic of
    :mod:`dual_quaternion` (the same functions: :mod:`kernel_types`).
    """
    parts = (pose[0], pose[1], pose[2], pose[3], pose[4], pose[5], pose[6], pose[7])
    px, py, pz = dq.translation_parts(parts)
    wx, wy, wz = tau * mean[3], tau * mean[4], tau * mean[5]   # rotation vector so far
    theta = math.sqrt(wx * wx + wy * wy + wz * wz)
    half_sinc = sm.half_sinc(theta)
    turn = (math.cos(0.5 * theta), half_sinc * wx, half_sinc * wy, half_sinc * wz)
    rotation = dq.quat_mul_parts(turn, (parts[0], parts[1], parts[2], parts[3]))
    out = dq.pose_parts(rotation, (px + tau * mean[0], py + tau * mean[1], pz + tau * mean[2]))
    return np.array(out)


@numba.njit(numba.types.UniTuple(FLOAT[::1], 2)(VECTOR, VECTOR, VECTOR, VECTOR, FLOAT, FLOAT),
            cache=True)
def reference_kernel(pose, twist, acceleration, jerk, tau, period):
    """
    :meth:`MotionSegment.reference`, compiled: ``(x_d(τ), feed-forward [m/s, rad/s])``.

    The feed-forward is ``((τ + h) v̄(τ + h) - τ v̄(τ)) / h`` with the means ``v̄`` from the
    start of the step (:func:`~sclerp_mpc_ros.core.segment.mean_twist`).
    """
    mean = mean_twist(twist, acceleration, jerk, tau)
    after = mean_twist(twist, acceleration, jerk, tau + period)
    return pose_after(pose, mean, tau), ((tau + period) * after - tau * mean) / period


def plan_segments(first: MotionSegment, jerks: np.ndarray,
                  period: float) -> tuple[MotionSegment, ...]:
    """
    Return the MPC's planned motion: ``first`` and the steps after it with ``jerks[1:]``.

    ``jerks`` (m, 6) are the planned jerks of the moves (:attr:`MpcResult.planned_jerks`,
    ``jerks[0]`` is ``first.jerk``); step ``k + 1`` starts ``period`` [s] after step ``k``,
    in the state where step ``k`` ends (pose, twist and acceleration), so the plan is the
    same continuous motion a controller gets from the MPC's steps as long as they come on
    time, and the one it follows when they are late (the QP kept it inside the limits).
    """
    segments = [first]
    for jerk in np.asarray(jerks, dtype=float)[1:]:
        last = segments[-1]
        twist, acceleration = segment_at(last.twist, last.acceleration, last.jerk, period)
        segments.append(MotionSegment(last.start_time + period, last.pose_at(period), twist,
                                      acceleration, jerk))
    return tuple(segments)


def plan_step(plan: Sequence[MotionSegment], t: float) -> MotionSegment:
    """Return the step of ``plan`` (equal steps, :func:`plan_segments`) covering ``t`` [s]."""
    if len(plan) == 1:
        return plan[0]
    k = int((t - plan[0].start_time) // (plan[1].start_time - plan[0].start_time))
    return plan[min(max(k, 0), len(plan) - 1)]


def displacement_reference(pose: np.ndarray, window_poses: np.ndarray,
                           expected: np.ndarray | None = None,
                           positions: np.ndarray | None = None,
                           turns: np.ndarray | None = None) -> np.ndarray:
    r"""
    Return the MPC's (np, 6) pose reference ``[Δp; φ]`` of the window poses.

    Relative to the desired pose ``pose``, base axes, continuous along the window:

    .. math:: Δp_k = p_k - p_d,\qquad φ_1 = \log(R_1 R_d^T),\quad
              φ_k = φ_{k-1} + \log(R_k R_{k-1}^T),

    the MPC's displacement ``d = ∫ξ`` per axis (``log`` the rotation vector, of the shorter
    rotation). Each increment is the rotation between two path samples, far below half a
    turn, so the reference does not wrap where the window turns by more than π.

    ``expected`` (3,), if given, is where ``φ_1`` is expected to be (the last tick's
    reference of the same path sample, less the MPC's rotation since): of the rotation
    vectors of ``R_1 R_d^T``, ``(θ + 2πn) u``, the nearest to it is taken, so the reference
    stays continuous in time too while the desired pose lags the path by more than π.

    ``positions`` (np, 3) and ``turns`` (np, 3), if given, are the window poses' positions
    and :func:`~sclerp_mpc_ros.core.sclerp.rotation_turns` along their path
    (``SampledPath.positions`` and ``SampledPath.turns`` of the window's rows, computed once
    per path): then ``φ_k = φ_1 + turns_k - turns_1``, the same sum.
    """
    window_poses = np.asarray(window_poses, dtype=float)
    if positions is None:
        positions = dq.translation(window_poses)
    if turns is None:
        turns = rotation_turns(window_poses)
    first = sm.displacement(pose, window_poses[0])[3:]
    if expected is not None:
        first = _nearest_turn(first, np.asarray(expected, dtype=float))
    reference = np.empty((len(window_poses), 6))
    reference[:, :3] = positions - dq.translation(pose)
    reference[:, 3:] = first + (turns - turns[0])
    return reference


def _nearest_turn(phi: np.ndarray, expected: np.ndarray) -> np.ndarray:
    """Return the rotation vector ``(θ + 2πn) u`` of the same rotation nearest ``expected``."""
    theta = float(np.linalg.norm(phi))
    if theta > 1e-9:
        axis = phi / theta
    else:
        size = float(np.linalg.norm(expected))
        if size == 0.0:
            return phi
        axis, theta = expected / size, 0.0
    turns = np.round((float(axis @ expected) - theta) / (2.0 * np.pi))
    return phi + 2.0 * np.pi * turns * axis
