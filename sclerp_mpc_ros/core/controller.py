r"""
Inner kinematic control law of the Panda (eq:pose_error, eq:inner_control_law).

The error is the paper's ``e = 1 - x_d* x`` (eq:pose_error) with its own Jacobian
``J_e = -H+8(x_d*) J`` (docs/conventions.md, point 3: the paper's ``H-8(x_d) C8 J`` is the
Jacobian of ``1 - x* x_d``). The law

.. math:: \dot q = -J_e^{\dagger} \big(K\,\mathrm{vec}_8(e)
          + \tfrac12 \mathrm{vec}_8(x_d^* \xi_d x)\big)

gives ``e_dot = -K e`` on the reachable directions; the second term is the feed-forward of the
desired motion ``x_d_dot = 1/2 xi_d x_d``. ``J_e^dagger`` is an SVD damped inverse of the six task
singular values with Nakamura-Hanafusa damping. The command passes through the
:class:`~sclerp_mpc_ros.core.joint_shaper.JointVelocityShaper`, so joint velocity, acceleration
and jerk limits hold at the control rate. Derivation: docs/math.md §5.

Safety (docs/safety.md): approaching a singularity (the smallest task singular value
``sigma_6`` of ``J_e`` falling below ``singularity_slowdown``) the law's velocity is scaled down
by one common factor, to zero at ``singularity_halt``; moving away is never scaled. The status of
each step is a :class:`ControllerStatus`.
"""
from __future__ import annotations

import math

import numba
import numpy as np

from sclerp_mpc_ros.core import dual_quaternion as dq
from sclerp_mpc_ros.core.controller_types import ControllerConfig, ControllerOutput
from sclerp_mpc_ros.core.controller_types import ControllerStatus, TRACKING_ERROR_PERIODS
from sclerp_mpc_ros.core.jacobi_svd import thin_svd
from sclerp_mpc_ros.core.joint_shaper import JointVelocityShaper, shape_kernel
from sclerp_mpc_ros.core.kernel_types import FLAGS, FLOAT, MATRIX, TENSOR, VECTOR
from sclerp_mpc_ros.core.kinematics import ArmKinematics, compiled_hamilton_plus
from sclerp_mpc_ros.core.kinematics import pose_jacobian_columns, twist_map
from sclerp_mpc_ros.core.redundancy import null_space_velocity, NullSpaceTerm
from sclerp_mpc_ros.core.serial_chain import frame_kinematics

TASK_RANK = 6
"""Rank of the error Jacobian away from singularities (unit dual quaternions form a 6-manifold)."""

UNIT_TOLERANCE = 1e-6
"""Tolerance on ``|r|^2 - 1`` and ``r . d`` for a desired pose to count as a unit DQ."""

_NO_TWIST = np.zeros(6)
_NO_XI = np.zeros(8)
_NO_COLUMN = np.zeros(0)   # pose_jacobian_columns without the eighth column

SINGULARITY_PROBE_STEP = 1e-4
"""Joint-space step [rad] along the law's velocity direction that probes ``d sigma_6``."""


def _finite_vector(name: str, value, size: int) -> np.ndarray:
    array = np.asarray(value, dtype=float)
    if array.shape != (size,):
        raise ValueError(f'{name} must have shape ({size},), got {array.shape}')
    # a finite sum of squares proves every entry finite (one dot product instead of two
    # calls); only on overflow or a non-finite entry is the entrywise test needed
    if not math.isfinite(array @ array) and not np.isfinite(array).all():
        raise ValueError(f'{name} must be finite, got {array}')
    return array


@numba.njit(numba.types.UniTuple(FLOAT, 2)(VECTOR), cache=True)
def unit_errors(x: np.ndarray) -> tuple[float, float]:
    """``(| |r|^2 - 1 |, |r . d|)`` of a pose ``x`` (8,): zero for a unit dual quaternion."""
    norm = x[0] * x[0] + x[1] * x[1] + x[2] * x[2] + x[3] * x[3]
    dual = x[0] * x[4] + x[1] * x[5] + x[2] * x[6] + x[3] * x[7]
    return abs(norm - 1.0), abs(dual)


def validate_unit_pose(name: str, value) -> np.ndarray:
    """
    Check that ``value`` is a finite unit dual quaternion ``(8,)`` and return it as floats.

    Raises
    ------
    ValueError
        If the shape is wrong, an entry is not finite, or ``| |r|^2 - 1 |`` or ``|r . d|``
        exceeds :data:`UNIT_TOLERANCE` (:func:`unit_errors`).

    """
    x = _finite_vector(name, value, 8)
    norm_error, dual_error = unit_errors(x)
    if norm_error > UNIT_TOLERANCE or dual_error > UNIT_TOLERANCE:
        raise ValueError(f'{name} is not a unit dual quaternion (| |r|^2 - 1 | = {norm_error:.3g},'
                         f' |r . d| = {dual_error:.3g}): {x}')
    return x


def _validated(q, x_desired, twist_desired) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Check the law's inputs in order: ``q`` (7,), a unit ``x_d`` (8,), a twist (6,)."""
    return (_finite_vector('q', q, 7), validate_unit_pose('x_desired', x_desired),
            _finite_vector('twist_desired', twist_desired, 6))


@numba.njit(numba.boolean(VECTOR, VECTOR, VECTOR), cache=True)
def _step_inputs_valid(q, x_d, twist):
    """Return whether :func:`_validated` would pass, in one compiled call (the 1 kHz path)."""
    if q.size != 7 or x_d.size != 8 or twist.size != 6:
        return False
    for values in (q, x_d, twist):
        for value in values:
            if not math.isfinite(value):
                return False
    norm_error, dual_error = unit_errors(x_d)
    return norm_error <= UNIT_TOLERANCE and dual_error <= UNIT_TOLERANCE


def error_jacobian(x_desired: np.ndarray, pose_jacobian: np.ndarray) -> np.ndarray:
    r"""
    Jacobian of the error ``e = 1 - x_d* x`` (eq:pose_error) for a fixed ``x_d``.

    .. math:: \mathrm{vec}_8(\dot e) = -H^+_8(x_d^*) J \dot q = J_e \dot q

    Parameters
    ----------
    x_desired : np.ndarray, shape (8,)
        Desired pose.
    pose_jacobian : np.ndarray, shape (8, 7)
        ``J`` with ``vec8(x_dot) = J q_dot`` (:meth:`ArmKinematics.pose_jacobian`).

    """
    jacobian = dq.hamilton_plus(dq.conj(x_desired)) @ pose_jacobian
    jacobian *= -1.0
    return jacobian


@numba.njit(FLOAT(FLOAT, FLOAT, FLOAT), cache=True)
def damping_factor(min_singular_value: float, damping: float, threshold: float) -> float:
    r"""
    Squared damping ``lambda^2`` of the inverse (Nakamura-Hanafusa style).

    .. math:: \lambda^2 = \lambda_{max}^2 (1 - (\sigma_{min}/\epsilon)^2)
              \text{ if } \sigma_{min} < \epsilon, \text{ else } 0
    """
    if min_singular_value >= threshold:
        return 0.0
    ratio = min_singular_value / threshold
    return damping * damping * (1.0 - ratio * ratio)


_C8_DIAGONAL = np.ascontiguousarray(np.diagonal(dq.C8))   # vec8(x*) = x * _C8_DIAGONAL


@numba.njit(numba.types.Tuple((FLOAT[::1], FLOAT[::1], FLOAT, FLOAT[::1], FLOAT[::1],
                               FLOAT[::1], FLOAT[:, ::1]))(
    VECTOR, VECTOR, MATRIX, VECTOR, VECTOR, FLOAT, FLOAT), cache=True)
def _resolve_kernel(x, p, twist_jacobian, x_d, xi, damping, threshold):
    """
    Apply the damped inverse of ``J_e`` to the error and the feed-forward (compiled).

    Inputs: the measured pose ``x`` (8,), its translation ``p`` [m] and twist Jacobian ``J6``
    (6, 7) (the chain pass), the desired pose ``x_d`` and the desired integration twist
    ``xi_d`` (8,), the damping and its threshold (:func:`damping_factor`).

    Returns ``(x, e, sigma_6, Δq_e, q̇_ff, n, H+8(x_d*))``: the measured pose (the
    representative next to ``x_d``), ``vec8(e)``, the smallest task singular value, the joint
    displacement ``-J_e^+ e`` that removes the error, the feed-forward joint velocity ``-J_e^+
    1/2 vec8(x_d* ξ_d x)``, the unit null vector ``n`` of ``J_e`` and the operator of the
    error. One product ``H+8(x_d*) [J | 1/2 H-8(x) ξ_d | x]`` gives ``-J_e``, the
    feed-forward's right-hand side and ``vec8(x_d* x)``; the SVD (:func:`thin_svd`) is that
    of ``-J_e`` (same singular values and null vector; ``-J_e^+ = (-J_e)^+``).
    """
    jacobian = pose_jacobian_columns(x, p, twist_jacobian, xi)   # [J | 1/2 H-8(x) xi_d]
    sign = 1.0
    if x[0] * x_d[0] + x[1] * x_d[1] + x[2] * x_d[2] + x[3] * x_d[3] < 0.0:
        # x ~ -x: take the representative next to x_d, so that e is small near the goal.
        sign = -1.0
    columns = np.empty((8, 9))
    columns[:, :8] = sign * jacobian
    columns[:, 8] = sign * x
    h_plus = compiled_hamilton_plus(x_d * _C8_DIAGONAL)   # vec8(x_d* y) = h_plus vec8(y)
    product = h_plus @ columns                      # [-J_e | rhs of the feed-forward | x_d* x]
    error = -product[:, 8]
    error[0] += 1.0                                 # e = 1 - x_d* x
    rhs = np.empty((8, 2))
    rhs[:, 0] = error
    rhs[:, 1] = product[:, 7]
    u, s, vt = thin_svd(product[:, :7])
    s = s[:TASK_RANK]
    sigma_min = s[TASK_RANK - 1]
    lam2 = damping_factor(sigma_min, damping, threshold)
    inverse = s / (s * s + lam2) if lam2 > 0.0 else 1.0 / s
    # columns: -J_e^+ e (joint displacement that removes the error) and -J_e^+ feed-forward
    projected = np.ascontiguousarray(u[:, :TASK_RANK].T) @ rhs
    solved = np.ascontiguousarray(vt[:TASK_RANK].T) @ (projected * inverse.reshape(TASK_RANK, 1))
    return (sign * x, error, sigma_min, solved[:, 0].copy(), solved[:, 1].copy(),
            vt[TASK_RANK].copy(), h_plus)


@numba.njit(FLOAT(VECTOR, VECTOR), cache=True)
def feedback_scale(displacement: np.ndarray, inverse_linear_distance: np.ndarray) -> float:
    """
    Compute the common factor c in (0, 1] of the error feedback ``K c dq`` (docs/math.md §5.4).

    Per joint the feedback speed ``K |dq_i|`` is limited by the speed ``sqrt(2 a_i
    (|dq_i| - a_i / (2 K^2)))`` from which the joint can still stop within ``|dq_i|`` at
    the deceleration ``a_i`` (the square-root law, linear below ``|dq_i| = l_i = a_i /
    K^2``); one factor for all joints keeps the direction of the correction. With ``m_i =
    |dq_i| / l_i`` the joint's ratio is ``sqrt(2 m_i - 1) / m_i`` for ``m_i > 1``, which
    falls as ``m_i`` grows, so the smallest ratio is that of ``m = max_i m_i``.
    ``inverse_linear_distance`` is ``1 / l_i`` [1/rad].
    """
    m = np.max(np.abs(displacement) * inverse_linear_distance)
    return 1.0 if m <= 1.0 else math.sqrt(2.0 * m - 1.0) / m


@numba.njit(numba.types.Tuple((FLOAT[::1], FLOAT[::1], FLOAT[::1], FLOAT, FLOAT[:, ::1]))(
    VECTOR, VECTOR, VECTOR, MATRIX, VECTOR, VECTOR, VECTOR, FLOAT, FLOAT, FLOAT, VECTOR,
    MATRIX, FLOAT), cache=True)
def _law_kernel(q, x, p, twist_jacobian, x_d, p_d, twist, damping, threshold, gain,
                inverse_linear_distance, null_joints, null_gain):
    """
    eq:inner_control_law after the chain pass (compiled, the 1 kHz path).

    ``q̇ = K c Δq_e + q̇_ff + q̇_N``: :func:`_resolve_kernel` with the desired twist ``[p_dot;
    omega]`` (6,) at ``p_d`` [m] as ``xi_d = M(p_d) twist``, :func:`feedback_scale` and the
    null-space term at the feed-forward's joint speed (a geometric resolution,
    :func:`~sclerp_mpc_ros.core.redundancy.null_space_velocity`). Returns ``(q̇ [rad/s], x,
    e, sigma_6, H+8(x_d*))``.
    """
    xi = twist_map(p_d) @ np.ascontiguousarray(twist)
    x, error, sigma_min, displacement, feedforward, null_vector, h_plus = _resolve_kernel(
        x, p, twist_jacobian, x_d, xi, damping, threshold)
    reference = (gain * feedback_scale(displacement, inverse_linear_distance)) * displacement
    reference += feedforward
    reference += null_space_velocity(q, null_vector, math.sqrt(feedforward @ feedforward),
                                     null_joints, null_gain)
    return reference, x, error, sigma_min, h_plus


@numba.njit(FLOAT(VECTOR, VECTOR, FLOAT, MATRIX, TENSOR, MATRIX, MATRIX, MATRIX, VECTOR,
                  numba.int64, FLOAT, FLOAT), cache=True)
def singularity_scale(q, reference, sigma, h_plus, rotations, translations, axes,
                      frame_rotation, frame_translation, frame_joints, sigma_slow, sigma_halt):
    """
    Return the factor ``s`` of the law's velocity near a singularity (``sigma < sigma_slow``).

    ``s = clip((sigma - sigma_halt) / (sigma_slow - sigma_halt), 0, 1)`` if the motion along
    ``reference`` [rad/s] decreases ``sigma_6``, else 1 (leaving is allowed). The rate is the
    forward difference of ``sigma_6`` over :data:`SINGULARITY_PROBE_STEP` rad along the
    direction of ``reference``: one more pass of the chain (the
    :class:`~sclerp_mpc_ros.core.serial_chain.SerialChain` arguments) and an SVD of
    ``H+8(x_d*) J`` at the probe (the sign of ``x`` and of ``J_e`` does not change singular
    values).
    """
    speed = math.sqrt((reference * reference).sum())
    if speed < 1e-12:
        return 1.0
    probe = q + (SINGULARITY_PROBE_STEP / speed) * reference
    x, p, twist_jacobian = frame_kinematics(probe, rotations, translations, axes,
                                            frame_rotation, frame_translation, frame_joints)
    jacobian = pose_jacobian_columns(x, p, twist_jacobian, _NO_COLUMN)
    probed = thin_svd(np.ascontiguousarray(h_plus) @ jacobian)[1][TASK_RANK - 1]
    if probed >= sigma:
        return 1.0
    return min(1.0, max(0.0, (sigma - sigma_halt) / (sigma_slow - sigma_halt)))


_VALID, _LIMITED, _AT_BOUND = 1, 2, 4   # bits of _step_kernel's flags


@numba.njit(numba.types.Tuple((FLOAT[::1], FLOAT[::1], FLAGS, FLAGS, FLOAT[::1], FLOAT[::1],
                               FLOAT, FLOAT[::1], FLOAT, FLOAT, numba.int64))(
    VECTOR, VECTOR, VECTOR, TENSOR, MATRIX, MATRIX, MATRIX, VECTOR, numba.int64, FLOAT, FLOAT,
    FLOAT, VECTOR, MATRIX, FLOAT, FLOAT, FLOAT, VECTOR, VECTOR, MATRIX, FLOAT), cache=True)
def _step_kernel(q, x_d, twist, rotations, translations, axes, frame_rotation,
                 frame_translation, frame_joints, damping, threshold, gain,
                 inverse_linear_distance, null_joints, null_gain, sigma_slow, sigma_halt,
                 velocity, acceleration, constants, dt):
    """
    One control period in one compiled call: the chain, the law, the singularity scale, the shaper.

    :func:`~sclerp_mpc_ros.core.serial_chain.frame_kinematics` at ``q``, :func:`_law_kernel`
    toward ``x_d`` with the twist ``twist`` (zero without feed-forward), the law's velocity
    times :func:`singularity_scale` below ``sigma_slow``, and the shaper's step
    (:func:`~sclerp_mpc_ros.core.joint_shaper.shape_kernel`) from its state ``velocity``,
    ``acceleration``, after :func:`_step_inputs_valid`. Returns the shaper's ``(v_new
    [rad/s], a_new, limited, at_bound)``, ``(x, e, sigma_6, q̇_ref [rad/s], scale, |e|)`` and
    the flags ``_VALID`` (else nothing was computed: the outputs are zeros), ``_LIMITED`` and
    ``_AT_BOUND`` (some joint limited, at its position cap).
    """
    if not _step_inputs_valid(q, x_d, twist):
        zero, none = np.zeros(q.size), np.zeros(q.size, dtype=np.bool_)
        return zero, zero, none, none, np.zeros(8), np.zeros(8), 0.0, zero, 0.0, 0.0, 0
    x, p, twist_jacobian = frame_kinematics(q, rotations, translations, axes, frame_rotation,
                                            frame_translation, frame_joints)
    p_d = np.array(dq.translation_parts((x_d[0], x_d[1], x_d[2], x_d[3], x_d[4], x_d[5],
                                         x_d[6], x_d[7])))
    reference, x, error, sigma_min, h_plus = _law_kernel(
        q, x, p, twist_jacobian, x_d, p_d, twist, damping, threshold, gain,
        inverse_linear_distance, null_joints, null_gain)
    scale = 1.0
    if sigma_min < sigma_slow:
        scale = singularity_scale(q, reference, sigma_min, h_plus, rotations, translations, axes,
                                  frame_rotation, frame_translation, frame_joints, sigma_slow,
                                  sigma_halt)
    target = reference * scale if scale < 1.0 else reference
    v_new, a_new, limited, at_bound = shape_kernel(velocity, acceleration, target, q, constants,
                                                   dt)
    flags = _VALID | (_LIMITED if limited.any() else 0) | (_AT_BOUND if at_bound.any() else 0)
    return (v_new, a_new, limited, at_bound, x, error, sigma_min, reference, scale,
            math.sqrt(error @ error), flags)


class KinematicController:
    """
    eq:inner_control_law with the error of eq:pose_error, feed-forward and joint-limit shaping.

    Parameters
    ----------
    kinematics : ArmKinematics
        Kinematics of the controlled frame.
    config : ControllerConfig
        Gains, damping, limits.

    """

    def __init__(self, kinematics: ArmKinematics, config: ControllerConfig | None = None
                 ) -> None:
        if not isinstance(kinematics, ArmKinematics):
            raise TypeError(f'kinematics must be a ArmKinematics, got {kinematics!r}')
        config = ControllerConfig() if config is None else config
        if not isinstance(config, ControllerConfig):
            raise TypeError(f'config must be a ControllerConfig, got {config!r}')
        self._kinematics = kinematics
        self._config = config
        limits = config.command_limits
        self._shaper = JointVelocityShaper(limits, config.period,
                                           margin=config.shaper_margin,
                                           position_margin=config.position_margin)
        self._gain = float(config.gain)
        self._damping = float(config.damping)
        self._threshold = float(config.singular_value_threshold)
        self._feedforward = config.feedforward
        # Deceleration [rad/s^2] per joint that the error feedback may ask for (sqrt law).
        deceleration = (config.feedback_deceleration_fraction * config.shaper_margin
                        * np.asarray(limits.acceleration))
        self._inverse_linear_distance = (self._gain * self._gain) / deceleration
        self._sigma_slow = float(config.singularity_slowdown)
        self._sigma_halt = float(config.singularity_halt)
        self._null_space = NullSpaceTerm(config.redundancy)
        self._tolerance = float(config.tracking_tolerance)
        self._out_of_tolerance = 0      # consecutive periods above the tolerance

    @property
    def config(self) -> ControllerConfig:
        """Return the configuration."""
        return self._config

    @property
    def kinematics(self) -> ArmKinematics:
        """Return the kinematics model."""
        return self._kinematics

    @property
    def shaper(self) -> JointVelocityShaper:
        """Return the joint-velocity shaper, whose state is the last command."""
        return self._shaper

    def reset(self, q, velocity=None) -> None:
        """
        Re-seed the shaper from the measured state, so that the next command does not jump.

        Parameters
        ----------
        q : array_like, shape (7,)
            Measured joint positions [rad] (validated).
        velocity : array_like, shape (7,), optional
            Measured joint velocities [rad/s]; zero by default, clipped to the velocity limit
            (measurement noise near the limit). Acceleration is taken as zero.

        Raises
        ------
        ValueError
            If ``q`` or ``velocity`` is not a finite (7,) vector.

        """
        _finite_vector('q', q, 7)
        if velocity is not None:
            bound = self._config.joint_limits.velocity
            velocity = np.clip(_finite_vector('velocity', velocity, 7), -bound, bound)
        self._shaper.reset(velocity=velocity)
        self._out_of_tolerance = 0

    def velocity_reference(self, q, x_desired, twist_desired):
        """
        Return the law's joint velocity before shaping, with its intermediate values.

        Returns
        -------
        tuple
            ``(q_dot [rad/s] (7,), pose (8,), error (8,), min_singular_value)``.

        """
        return self._law(*_validated(q, x_desired, twist_desired))

    def step(self, q, x_desired, twist_desired) -> ControllerOutput:
        """
        One control period: the law, then the joint-limit shaper.

        Parameters
        ----------
        q : array_like, shape (7,)
            Measured joint positions [rad].
        x_desired : array_like, shape (8,)
            Desired TCP pose, a unit dual quaternion (base ``panda_link0``).
        twist_desired : array_like, shape (6,)
            Desired twist ``[p_dot; omega]`` [m/s, rad/s], base axes, at the desired pose's
            point; used by the feed-forward term.

        Raises
        ------
        ValueError
            If an input has the wrong shape, is not finite or ``x_desired`` is not unit; checked
            before any arithmetic or state change.

        """
        q = np.asarray(q, dtype=float)
        x_d = np.asarray(x_desired, dtype=float)
        twist = np.asarray(twist_desired, dtype=float)
        if q.ndim != 1 or x_d.ndim != 1 or twist.ndim != 1:
            _validated(q, x_d, twist)   # raises the ValueError that names the input
        chain, shaper = self._kinematics.chain, self._shaper
        velocity, acceleration, constants, dt = shaper.kernel_state
        null_space = self._null_space
        result = _step_kernel(
            q, x_d, twist if self._feedforward else _NO_TWIST, chain.rotations,
            chain.translations, chain.axes, chain.frame_rotation, chain.frame_translation,
            chain.frame_joints, self._damping, self._threshold, self._gain,
            self._inverse_linear_distance, null_space.joints, null_space.gain,
            self._sigma_slow, self._sigma_halt, velocity, acceleration, constants, dt)
        x, error, sigma_min, reference, scale, error_norm, flags = result[4:]
        if not flags & _VALID:
            _validated(q, x_d, twist)   # raises the ValueError that names the input
        shaper.commit(*result[:4])
        status = ControllerStatus.OK
        if scale <= 0.0:
            status = ControllerStatus.SINGULARITY_HALT
        elif flags & _AT_BOUND:
            status = ControllerStatus.JOINT_BOUND
        elif scale < 1.0:
            status = ControllerStatus.SINGULARITY_SLOWDOWN
        if self._tracking_error(error_norm) and status == ControllerStatus.OK:
            status = ControllerStatus.TRACKING_ERROR
        return ControllerOutput(velocity_command=result[0].copy(), pose=x, error=error,
                                min_singular_value=sigma_min, limited=bool(flags & _LIMITED),
                                velocity_reference=reference, status=status,
                                singularity_scale=scale)

    def _tracking_error(self, size: float) -> bool:
        """Count the periods out of tolerance (hysteresis: back in below half of it)."""
        if size > self._tolerance:
            self._out_of_tolerance += 1
        elif size < 0.5 * self._tolerance or self._out_of_tolerance < TRACKING_ERROR_PERIODS:
            self._out_of_tolerance = 0
        return self._out_of_tolerance >= TRACKING_ERROR_PERIODS

    def _resolve(self, q: np.ndarray, x_d: np.ndarray):
        """:func:`_resolve_kernel` at ``q`` without feed-forward (validated inputs)."""
        x, j6 = self._kinematics.twist_jacobian_unchecked(q)
        return _resolve_kernel(x, self._kinematics.translation, j6, x_d, _NO_XI,
                               self._damping, self._threshold)[:6]

    def _law(self, q: np.ndarray, x_d: np.ndarray, twist: np.ndarray):
        """eq:inner_control_law on validated inputs (:func:`_law_kernel`)."""
        x, j6 = self._kinematics.twist_jacobian_unchecked(q)
        null_space = self._null_space
        reference, x, error, sigma_min, _ = _law_kernel(
            q, x, self._kinematics.translation, j6, x_d, dq.translation(x_d),
            twist if self._feedforward else _NO_TWIST, self._damping, self._threshold,
            self._gain, self._inverse_linear_distance, null_space.joints, null_space.gain)
        return reference, x, error, sigma_min

    def step_toward(self, q, x_target) -> tuple[np.ndarray, float, float]:
        """
        Joint displacement that moves the TCP onto ``x_target``, with the same redundancy.

        The geometric form of the law, used along a path by the feasibility check: the
        Gauss-Newton step ``Δq_e = -J_e^+ e`` that removes the pose error, plus the null-space
        term of :class:`~sclerp_mpc_ros.core.redundancy.NullSpaceTerm` at the step's own
        size, ``k_N |Δq_e| n nᵀ g(q)``. No feed-forward, no shaping, no state change.

        Returns
        -------
        tuple
            ``(Δq [rad] (7,), sigma_6 of J_e at q [1/rad], |vec8(e)| at q)``; the error
            norm is about half the position error [m] plus half the angle [rad].

        """
        q = _finite_vector('q', q, 7)
        x_d = validate_unit_pose('x_target', x_target)
        _, error, sigma_min, displacement, _, null_vector = self._resolve(q, x_d)
        step = displacement + self._null_space.velocity(q, null_vector,
                                                        math.sqrt(displacement @ displacement))
        return step, sigma_min, math.sqrt(error @ error)
