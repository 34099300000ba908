"""
Jerk-input twist MPC with a pose correction (paper eq:state space ... eq:constraints).

The model is the paper's double integrator (eq:state space) on the 6-vector twist
``[vx, vy, vz, wx, wy, wz]`` (end-effector point velocity and angular velocity, base axes) with
the JERK as input, discretised exactly with a zero-order hold on the jerk, and put in velocity
(incremental) form as eq:sate1 / eq:sate2. The decision variable is ``ΔU`` (eq:delta_U), the
change of jerk over the control horizon; after ``nc`` moves the jerk is held constant.

Deviations from the paper, all from docs/conventions.md (see docs/math.md §4):

* the twist, acceleration and jerk are bounded exactly as linear constraints on ``ΔU`` built
  from the prediction matrices (points 1 and 2), not through ``Φ⁺``;
* the twist is bounded through the tangent rows ``|v_k ± a_k dt/2| <= v_qp`` so that the
  continuous-time twist, quadratic inside a step, stays inside the configured limit
  (:func:`twist_bound_margin`);
* the cost has a pose-error term on the integrated twist (point 4), so the desired pose lands
  on the last keypoint even when the reference twist is far over the limits;
* the cost is on plain ``ΔU`` (point 5, no Laguerre functions).

The 6 axes decouple (diagonal weights, box bounds), so the QP is solved as 6 independent
``nc``-variable problems sharing one set of prediction matrices built for a single axis; the
6-axis matrices of the paper come from the same builder (:func:`prediction_matrices`).

Layout: the model, the prediction matrices and the QP of a step are in
:mod:`sclerp_mpc_ros.core.qp.problem`, the solvers behind one interface in
:mod:`sclerp_mpc_ros.core.qp` (one module each, imported only when chosen), the motion inside
a step and the braking fallback in :mod:`sclerp_mpc_ros.core.segment`; their public names are
re-exported here.
"""

from dataclasses import dataclass
from dataclasses import field
import enum
import time

import numpy as np

from sclerp_mpc_ros.core.qp import BACKENDS, make_backend, QpModel, QpProblem
from sclerp_mpc_ros.core.qp.problem import (  # noqa: F401 (re-exported)
    augment_velocity_form, double_integrator, incremental_state, jerk_prediction,
    prediction_matrices, triple_integrator)
from sclerp_mpc_ros.core.segment import (  # noqa: F401 (re-exported)
    braking_jerk, N_AXES, per_axis_bounds, segment_at, segment_mean_twist, segment_peak,
    twist_bound_margin)

SOLVERS = tuple(BACKENDS)

# Relative tolerance with which a solver's answer must satisfy the (normalised) constraints.
CONSTRAINT_TOLERANCE = 1e-9

# the Panda's Cartesian magnitude limits [m/s, rad/s, ...], per axis
_DEFAULT_TWIST_LIMIT = per_axis_bounds(1.7, 2.5)
_DEFAULT_ACCELERATION_LIMIT = per_axis_bounds(13.0, 25.0)
_DEFAULT_JERK_LIMIT = per_axis_bounds(6500.0, 12500.0)
_DEFAULT_TWIST_WEIGHT = np.full(6, 30.0)
_DEFAULT_POSE_WEIGHT = np.full(6, 1.0e4)
_DEFAULT_JERK_RATE_WEIGHT = np.full(6, 1.0e-5)


class MpcStatus(enum.IntEnum):
    """Outcome of one :meth:`TwistMpc.step`, reported on the diagnostics topic."""

    SOLVED = 0
    FALLBACK_NOT_SOLVED = 1
    FALLBACK_TIME_BUDGET = 2
    FALLBACK_INVALID_INPUT = 3
    FALLBACK_CONSTRAINT_VIOLATION = 4


def _vector6(name: str, value, positive: bool = True) -> np.ndarray:
    """Return ``value`` as a finite float (6,) array, or raise ValueError naming ``name``."""
    try:
        array = np.array(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f'{name} must be 6 numbers, got {value!r}') from None
    if array.shape != (N_AXES,):
        raise ValueError(f'{name} must have shape (6,), got {value!r}')
    if not np.all(np.isfinite(array)):
        raise ValueError(f'{name} must be finite, got {value!r}')
    if positive and not np.all(array > 0.0):
        raise ValueError(f'{name} must be > 0, got {value!r}')
    if not positive and not np.all(array >= 0.0):
        raise ValueError(f'{name} must be >= 0, got {value!r}')
    return array


@dataclass(frozen=True)
class MpcConfig:
    """
    Parameters of :class:`TwistMpc`; all 6-vectors are per axis ``[vx..wz]``.

    The limits are per-axis symmetric box bounds (the paper's eq:constraints); the default
    limits are the Franka Panda magnitudes divided by √3, which guarantees the magnitudes.

    Attributes
    ----------
    period : float
        MPC sampling time dt [s].
    control_horizon : int
        nc, number of free jerk changes.
    prediction_horizon : int
        np, number of predicted samples (>= nc).
    twist_limit : np.ndarray
        (6,) [m/s, rad/s], bound on the continuous-time twist.
    acceleration_limit : np.ndarray
        (6,) [m/s², rad/s²].
    jerk_limit : np.ndarray
        (6,) [m/s³, rad/s³].
    twist_weight : np.ndarray
        (6,) Q of eq:cost on the twist tracking error [1/(m/s)², 1/(rad/s)²].
    pose_weight : np.ndarray
        (6,) weight of the pose-correction term [1/m², 1/rad²] (CONVENTIONS point 4).
    jerk_rate_weight : np.ndarray
        (6,) R of eq:cost on ΔU [1/(m/s³)², 1/(rad/s³)²].
    solver : str
        'daqp' (dual active set, exact) or 'osqp' (ADMM + exact finish, verified).
    time_budget : float or None
        [s]; a QP solve slower than this is discarded for the braking fallback.
    move_blocking : bool
        Spread the nc jerk changes over the horizon (:func:`~.qp.problem.move_steps`)
        instead of the paper's first nc steps.

    """

    period: float = 0.009
    control_horizon: int = 10
    prediction_horizon: int = 50
    twist_limit: np.ndarray = field(default_factory=lambda: _DEFAULT_TWIST_LIMIT.copy())
    acceleration_limit: np.ndarray = field(
        default_factory=lambda: _DEFAULT_ACCELERATION_LIMIT.copy())
    jerk_limit: np.ndarray = field(default_factory=lambda: _DEFAULT_JERK_LIMIT.copy())
    twist_weight: np.ndarray = field(default_factory=lambda: _DEFAULT_TWIST_WEIGHT.copy())
    pose_weight: np.ndarray = field(default_factory=lambda: _DEFAULT_POSE_WEIGHT.copy())
    jerk_rate_weight: np.ndarray = field(
        default_factory=lambda: _DEFAULT_JERK_RATE_WEIGHT.copy())
    solver: str = 'daqp'
    time_budget: float | None = None
    move_blocking: bool = True

    def __post_init__(self) -> None:
        """Validate every field and convert the 6-vectors to float arrays."""
        period = self.period
        if isinstance(period, bool) or not isinstance(period, (int, float, np.floating)) \
                or not np.isfinite(period) or period <= 0.0:
            raise ValueError(f'period must be a finite float > 0, got {period!r}')
        object.__setattr__(self, 'period', float(period))
        for name in ('control_horizon', 'prediction_horizon'):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f'{name} must be an integer >= 1, got {value!r}')
            object.__setattr__(self, name, int(value))
        if self.control_horizon > self.prediction_horizon:
            raise ValueError(
                f'control_horizon must be <= prediction_horizon, got '
                f'{self.control_horizon!r} > {self.prediction_horizon!r}')
        for name in ('twist_limit', 'acceleration_limit', 'jerk_limit', 'pose_weight',
                     'jerk_rate_weight'):
            object.__setattr__(self, name, _vector6(name, getattr(self, name)))
        object.__setattr__(
            self, 'twist_weight', _vector6('twist_weight', self.twist_weight, positive=False))
        if not isinstance(self.move_blocking, bool):
            raise ValueError(f'move_blocking must be a bool, got {self.move_blocking!r}')
        if self.solver not in SOLVERS:
            raise ValueError(f'solver must be one of {SOLVERS}, got {self.solver!r}')
        budget = self.time_budget
        if budget is not None:
            if isinstance(budget, bool) or not isinstance(budget, (int, float, np.floating)) \
                    or not np.isfinite(budget) or budget <= 0.0:
                raise ValueError(f'time_budget must be None or a float > 0, got {budget!r}')
            object.__setattr__(self, 'time_budget', float(budget))
        for array in (self.twist_limit, self.acceleration_limit, self.jerk_limit,
                      self.twist_weight, self.pose_weight, self.jerk_rate_weight):
            array.setflags(write=False)
        margin = twist_bound_margin(self.period, self.acceleration_limit, self.jerk_limit)
        if not np.all(self.twist_limit - margin > 0.0):
            raise ValueError(
                f'twist_limit {self.twist_limit!r} leaves no room after the in-step margin '
                f'{margin!r} (see twist_bound_margin)')

    @property
    def qp_twist_limit(self) -> np.ndarray:
        """Return the (6,) bound on ``|v_k ± a_k dt/2|`` at the predicted samples."""
        return self.twist_limit - twist_bound_margin(
            self.period, self.acceleration_limit, self.jerk_limit)


@dataclass(frozen=True)
class MotionState:
    """Twist, acceleration and last jerk, each (6,), at one sample time."""

    twist: np.ndarray
    acceleration: np.ndarray
    jerk: np.ndarray

    def __post_init__(self) -> None:
        """Convert to finite float (6,) arrays or raise ValueError."""
        for name in ('twist', 'acceleration', 'jerk'):
            array = _finite6(name, getattr(self, name))
            array.setflags(write=False)
            object.__setattr__(self, name, array)


def _finite6(name: str, value) -> np.ndarray:
    try:
        array = np.array(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f'{name} must be 6 numbers, got {value!r}') from None
    if array.shape != (N_AXES,) or not np.all(np.isfinite(array)):
        raise ValueError(f'{name} must be a finite (6,) vector, got {value!r}')
    return array


@dataclass(frozen=True)
class MpcResult:
    """
    Output of one :meth:`TwistMpc.step` from t_i to t_{i+1}.

    Attributes
    ----------
    twist : np.ndarray
        (6,) twist at the end of the step, t_{i+1} (ξ[i+1] of eq:error).
    acceleration : np.ndarray
        (6,) acceleration at t_{i+1}.
    jerk : np.ndarray
        (6,) jerk applied, constant over [t_i, t_{i+1}].
    status : MpcStatus
        SOLVED or the reason for the braking fallback.
    iterations : int
        Solver iterations (summed over the 6 axis problems for DAQP).
    solve_time : float
        Wall time of the QP solve [s].
    start : MotionState
        The MPC's state at t_i, where the step started (twist, acceleration, last jerk).
    problem : QpProblem or None
        The QP of the step (None for invalid input); ``problem.save`` keeps it for replay.
    planned_jerks : np.ndarray or None
        (m, 6) the jerks the QP planned for the steps from t_i on, one per step, ``m = nc``
        (row 0 is ``jerk``): ``j_k = j_{i-1} + Σ_{k_m <= k} ΔU_m`` (eq:delta_U, the moves at
        their steps ``k_m``, :func:`~sclerp_mpc_ros.core.qp.problem.jerk_prediction`). A
        fallback plans its braking jerk for the step only (``m = 1``).

    """

    twist: np.ndarray
    acceleration: np.ndarray
    jerk: np.ndarray
    status: MpcStatus
    iterations: int
    solve_time: float
    start: MotionState | None = None
    problem: QpProblem | None = None
    planned_jerks: np.ndarray | None = None


class TwistMpc:
    """
    Jerk-input MPC on the 6-vector twist with a pose-correction term.

    The per-axis QPs are those of :class:`~sclerp_mpc_ros.core.qp.problem.QpModel`, solved
    by the backend ``config.solver`` (:func:`~sclerp_mpc_ros.core.qp.make_backend`); every
    answer is verified against the constraints before it is used.
    """

    def __init__(self, config: MpcConfig) -> None:
        """Build the prediction matrices, the per-axis QPs and the solver workspace once."""
        if not isinstance(config, MpcConfig):
            raise ValueError(f'config must be an MpcConfig, got {config!r}')
        self.config = config
        self._n_p, self._n_c = config.prediction_horizon, config.control_horizon
        self.model = QpModel(config)
        # jerk of the steps 0 .. nc-1 from the moves ΔU (the planned_jerks of a result)
        self._plan_map = jerk_prediction(self._n_c, self.model.moves)[1]
        rest = MotionState(np.zeros(N_AXES), np.zeros(N_AXES), np.zeros(N_AXES))
        shape = (self._n_p, N_AXES)
        self.backend = make_backend(
            config.solver, self.model.problem(rest, np.zeros(shape), np.zeros(shape)))
        self.reset()

    # -- state ---------------------------------------------------------------------------

    def reset(self, state: MotionState | None = None) -> None:
        """
        Set the state at t_i (rest by default) and forget the warm start.

        Raises
        ------
        ValueError
            If the state is not a MotionState within the configured limits.

        """
        if state is None:
            zero = np.zeros(N_AXES)
            state = MotionState(zero, zero, zero)
        if not isinstance(state, MotionState):
            raise ValueError(f'state must be a MotionState, got {state!r}')
        cfg = self.config
        for name, value, limit in (('twist', state.twist, cfg.twist_limit),
                                   ('acceleration', state.acceleration, cfg.acceleration_limit),
                                   ('jerk', state.jerk, cfg.jerk_limit)):
            if np.any(np.abs(value) > limit * (1.0 + CONSTRAINT_TOLERANCE)):
                raise ValueError(f'state {name} {value!r} exceeds the limit {limit!r}')
        self._state = state
        self.backend.reset()

    @property
    def state(self) -> MotionState:
        """Return the current (twist, acceleration, last jerk) at t_i."""
        return self._state

    # -- the step ------------------------------------------------------------------------

    def step(self, twist_reference: np.ndarray, displacement_reference: np.ndarray,
             warm_start: bool = True) -> MpcResult:
        """
        Advance from t_i to t_{i+1}; return the twist and acceleration at t_{i+1}.

        Parameters
        ----------
        twist_reference : np.ndarray
            (np, 6) reference twist at ticks i+1 .. i+np.
        displacement_reference : np.ndarray
            (np, 6) path pose at ticks i+1 .. i+np relative to the current desired pose,
            ``[Δp; rotation vector]`` in base axes, continuous along the window
            (:func:`~sclerp_mpc_ros.core.desired_motion.displacement_reference`).
        warm_start : bool
            Start from the previous active set / solution (default) or cold.

        Returns
        -------
        MpcResult
            The step; on any fallback the braking jerk of :func:`braking_jerk` is applied.

        """
        shape = (self._n_p, N_AXES)
        try:
            twist_ref = np.asarray(twist_reference, dtype=float)
            disp_ref = np.asarray(displacement_reference, dtype=float)
            valid = (twist_ref.shape == shape and disp_ref.shape == shape
                     and np.all(np.isfinite(twist_ref)) and np.all(np.isfinite(disp_ref)))
        except (TypeError, ValueError):
            valid = False
        if not valid:
            return self._fallback(MpcStatus.FALLBACK_INVALID_INPUT, 0, 0.0, None)
        problem = self.model.problem(self._state, twist_ref, disp_ref)
        start = time.perf_counter()
        solution = self.backend.solve(problem, warm_start)
        solve_time = time.perf_counter() - start
        z, iterations = solution.z, solution.iterations
        if z is None or not np.all(np.isfinite(z)):
            return self._fallback(MpcStatus.FALLBACK_NOT_SOLVED, iterations, solve_time,
                                  problem)
        budget = self.config.time_budget
        if budget is not None and solve_time > budget:
            return self._fallback(MpcStatus.FALLBACK_TIME_BUDGET, iterations, solve_time,
                                  problem)
        # Verify every constraint (normalised rows) before accepting the answer.
        if problem.violated(z, CONSTRAINT_TOLERANCE):
            return self._fallback(MpcStatus.FALLBACK_CONSTRAINT_VIOLATION, iterations,
                                  solve_time, problem)
        planned = self._state.jerk + self._plan_map @ (problem.scale[:, None] * z).T
        return self._advance(planned, MpcStatus.SOLVED, iterations, solve_time, problem)

    def _advance(self, planned: np.ndarray, status: MpcStatus, iterations: int,
                 solve_time: float, problem: QpProblem | None) -> MpcResult:
        """Apply the first of the ``planned`` (m, 6) jerks over the step to t_{i+1}."""
        start = self._state
        jerk = planned[0]
        twist, acceleration = segment_at(start.twist, start.acceleration, jerk,
                                         self.config.period)
        self._state = MotionState(twist, acceleration, jerk)
        return MpcResult(self._state.twist, self._state.acceleration, self._state.jerk,
                         status, iterations, solve_time, start, problem, planned)

    def _fallback(self, status: MpcStatus, iterations: int, solve_time: float,
                  problem: QpProblem | None) -> MpcResult:
        """Apply the braking jerk of :func:`braking_jerk` and advance to t_{i+1}."""
        jerk = braking_jerk(self._state, self.config)
        self.backend.discard()
        return self._advance(jerk[None], status, iterations, solve_time, problem)
