"""
Jerk-input twist MPC with a pose correction (paper eq:state space ... eq:constraints).

The model is the paper's double integrator (eq:state space) on the 6-vector twist
``[vx, vy, vz, wx, wy, wz]`` (end-effector point velocity and angular velocity, base axes) with
the JERK as input, discretised exactly with a zero-order hold on the jerk, and put in velocity
(incremental) form as eq:sate1 / eq:sate2. The decision variable is ``ΔU`` (eq:delta_U), the
change of jerk over the control horizon; after ``nc`` moves the jerk is held constant.

Deviations from the paper, all from shared/CONVENTIONS.md (see docs/math.md §4):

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
"""

from dataclasses import dataclass
from dataclasses import field
import enum
import time

import daqp
import numpy as np
import osqp
import scipy.sparse as sparse

N_AXES = 6
SOLVERS = ('daqp', 'osqp')

# Relative tolerance with which a solver's answer must satisfy the (normalised) constraints.
CONSTRAINT_TOLERANCE = 1e-9

_DEFAULT_TWIST_LIMIT = np.array([1.7, 1.7, 1.7, 2.5, 2.5, 2.5]) / np.sqrt(3.0)
_DEFAULT_ACCELERATION_LIMIT = np.array([13.0, 13.0, 13.0, 25.0, 25.0, 25.0]) / np.sqrt(3.0)
_DEFAULT_JERK_LIMIT = np.array([6500.0, 6500.0, 6500.0, 12500.0, 12500.0, 12500.0]) / np.sqrt(3.0)
_DEFAULT_TWIST_WEIGHT = np.full(6, 1.0)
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
        'daqp' (dual active set, exact) or 'osqp' (ADMM + polish, verified).
    time_budget : float or None
        [s]; a QP solve slower than this is discarded for the braking fallback.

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

    """

    twist: np.ndarray
    acceleration: np.ndarray
    jerk: np.ndarray
    status: MpcStatus
    iterations: int
    solve_time: float


# --------------------------------------------------------------------------------------------
# Model and prediction matrices (one place for each)
# --------------------------------------------------------------------------------------------

def double_integrator(dt: float,
                      n_axes: int = N_AXES) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """
    Return the exact ZOH discretisation of eq:state space with jerk input.

    State ``x_m = [ξ; ξ̇]`` (twist, acceleration), input the jerk.

    Parameters
    ----------
    dt : float
        Sampling time [s].
    n_axes : int
        Number of axes (6 for the paper's model, 1 for one decoupled axis).

    Returns
    -------
    tuple of np.ndarray
        ``A = [[I, dt I], [0, I]]``, ``B = [[dt²/2 I], [dt I]]``, ``C_m = [I, 0]``.

    """
    eye = np.eye(n_axes)
    zero = np.zeros((n_axes, n_axes))
    a_m = np.block([[eye, dt * eye], [zero, eye]])
    b_m = np.vstack([0.5 * dt ** 2 * eye, dt * eye])
    c_m = np.hstack([eye, zero])
    return a_m, b_m, c_m


def triple_integrator(dt: float, n_axes: int = N_AXES) -> tuple[np.ndarray, np.ndarray]:
    """
    Return the exact ZOH model of ``[d; ξ; ξ̇]`` with jerk input (d = ∫ξ, the displacement).

    Parameters
    ----------
    dt : float
        Sampling time [s].
    n_axes : int
        Number of axes.

    Returns
    -------
    tuple of np.ndarray
        ``A`` (3n, 3n) and ``B`` (3n, n): per step ``d += dt v + dt²/2 a + dt³/6 j``.

    """
    eye = np.eye(n_axes)
    zero = np.zeros((n_axes, n_axes))
    a_d = np.block([[eye, dt * eye, 0.5 * dt ** 2 * eye],
                    [zero, eye, dt * eye],
                    [zero, zero, eye]])
    b_d = np.vstack([dt ** 3 / 6.0 * eye, 0.5 * dt ** 2 * eye, dt * eye])
    return a_d, b_d


def augment_velocity_form(a_m: np.ndarray, b_m: np.ndarray,
                          c_m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """
    Return the incremental model of eq:sate1 / eq:sate2.

    State ``ξ_aug = [Δx_m; y]`` with ``y = C_m x_m``, input ``Δu``.

    Parameters
    ----------
    a_m, b_m, c_m : np.ndarray
        Plant ``x_m[i+1] = A_m x_m[i] + B_m u[i]``, output ``y = C_m x_m``.

    Returns
    -------
    tuple of np.ndarray
        ``A = [[A_m, 0], [C_m A_m, I]]``, ``B = [[B_m], [C_m B_m]]``, ``C = [0, I]``.

    """
    n_x, n_y = a_m.shape[0], c_m.shape[0]
    a_aug = np.block([[a_m, np.zeros((n_x, n_y))], [c_m @ a_m, np.eye(n_y)]])
    b_aug = np.vstack([b_m, c_m @ b_m])
    c_aug = np.hstack([np.zeros((n_y, n_x)), np.eye(n_y)])
    return a_aug, b_aug, c_aug


def prediction_matrices(a: np.ndarray, b: np.ndarray, c: np.ndarray, n_pred: int,
                        n_ctrl: int) -> tuple[np.ndarray, np.ndarray]:
    """
    Return F and Φ of eq:1_1_7, ``Y = F ξ[i] + Φ ΔU``.

    Parameters
    ----------
    a, b, c : np.ndarray
        Augmented model (:func:`augment_velocity_form`).
    n_pred : int
        np, predicted samples i+1 .. i+np.
    n_ctrl : int
        nc, moves ΔU = [Δu[i] .. Δu[i+nc-1]]; Δu = 0 afterwards.

    Returns
    -------
    tuple of np.ndarray
        F (np·ny, nξ) with block rows ``C A^k`` and Φ (np·ny, nc·nu), block ``(k, m)`` equal
        to ``C A^(k-m) B`` for k >= m.

    """
    n_y, n_u = c.shape[0], b.shape[1]
    f_mat = np.zeros((n_pred * n_y, a.shape[0]))
    phi = np.zeros((n_pred * n_y, n_ctrl * n_u))
    markov = []  # C A^k B, k = 0 .. np-1
    power = np.eye(a.shape[0])
    for k in range(n_pred):
        markov.append(c @ power @ b)
        power = power @ a
        f_mat[k * n_y:(k + 1) * n_y] = c @ power
    for k in range(n_pred):
        for m in range(min(k + 1, n_ctrl)):
            phi[k * n_y:(k + 1) * n_y, m * n_u:(m + 1) * n_u] = markov[k - m]
    return f_mat, phi


def incremental_state(a_m: np.ndarray, b_m: np.ndarray, c_m: np.ndarray, x_m: np.ndarray,
                      u_prev: np.ndarray) -> np.ndarray:
    """
    Return ``ξ_aug[i] = [x_m[i] - x_m[i-1]; C_m x_m[i]]`` from the state and last input.

    The previous state is recovered exactly, ``x_m[i-1] = A_m⁻¹ (x_m[i] - B_m u[i-1])``.
    """
    previous = np.linalg.solve(a_m, x_m - b_m @ u_prev)
    return np.concatenate([x_m - previous, c_m @ x_m])


def _output_maps(a_m: np.ndarray, b_m: np.ndarray, c_out: np.ndarray, n_pred: int,
                 n_ctrl: int) -> tuple[np.ndarray, np.ndarray]:
    """Return (G, Φ) with ``Y = G [x_m; u_prev] + Φ ΔU`` for one output of a plant."""
    a_aug, b_aug, c_aug = augment_velocity_form(a_m, b_m, c_out)
    f_mat, phi = prediction_matrices(a_aug, b_aug, c_aug, n_pred, n_ctrl)
    n_x, n_u = a_m.shape[0], b_m.shape[1]
    # ξ_aug is linear in [x_m; u_prev]: build its matrix column by column.
    basis = np.eye(n_x + n_u)
    to_aug = np.column_stack([
        incremental_state(a_m, b_m, c_out, col[:n_x], col[n_x:]) for col in basis.T])
    return f_mat @ to_aug, phi


def jerk_prediction(n_pred: int, n_ctrl: int) -> tuple[np.ndarray, np.ndarray]:
    """
    Return (g, L) with jerk ``u[i+k] = g[k] u[i-1] + (L ΔU)[k]``, k = 0 .. np-1, one axis.

    ``u = u[i-1] + cumsum(ΔU)``; after nc moves the jerk stays at ``u[i+nc-1]``.
    """
    lower = np.tril(np.ones((n_pred, n_ctrl)))
    return np.ones(n_pred), lower


# --------------------------------------------------------------------------------------------
# Motion inside a step
# --------------------------------------------------------------------------------------------

def _tau_columns(tau):
    tau = np.asarray(tau, dtype=float)
    return tau if tau.ndim == 0 else tau[..., None]


def segment_at(twist0: np.ndarray, acceleration0: np.ndarray, jerk: np.ndarray,
               tau) -> tuple[np.ndarray, np.ndarray]:
    """
    Return twist and acceleration at ``tau`` after a sample, the jerk being constant.

    Parameters
    ----------
    twist0, acceleration0, jerk : np.ndarray
        (6,) at the start of the step and the applied jerk.
    tau : float or np.ndarray
        Time since the sample [s]; an array of shape (m,) gives (m, 6) outputs.

    Returns
    -------
    tuple of np.ndarray
        ``v = v0 + a0 τ + ½ j τ²`` and ``a = a0 + j τ``.

    """
    t = tau if isinstance(tau, float) else _tau_columns(tau)
    v0, a0, j = (np.asarray(x, dtype=float) for x in (twist0, acceleration0, jerk))
    return v0 + a0 * t + 0.5 * j * t * t, a0 + j * t


def segment_mean_twist(twist0: np.ndarray, acceleration0: np.ndarray, jerk: np.ndarray,
                       tau) -> np.ndarray:
    """
    Return the mean twist over [0, tau], ``(1/τ)∫v = v0 + a0 τ/2 + j τ²/6`` (v0 at τ = 0).

    ``tau`` times the mean is the exact displacement of each component over [0, tau].
    """
    t = tau if isinstance(tau, float) else _tau_columns(tau)
    v0, a0, j = (np.asarray(x, dtype=float) for x in (twist0, acceleration0, jerk))
    return v0 + 0.5 * a0 * t + j * t * t / 6.0


def segment_peak(twist0: np.ndarray, acceleration0: np.ndarray, jerk: np.ndarray,
                 dt: float) -> np.ndarray:
    """Return the (6,) maximum of |v(τ)| over τ in [0, dt] (exact: v is quadratic in τ)."""
    v0, a0, j = (np.asarray(x, dtype=float) for x in (twist0, acceleration0, jerk))
    v1 = v0 + a0 * dt + 0.5 * j * dt * dt
    peak = np.maximum(np.abs(v0), np.abs(v1))
    with np.errstate(divide='ignore', invalid='ignore'):
        tau_star = np.where(j != 0.0, -a0 / np.where(j != 0.0, j, 1.0), -1.0)
    inside = (tau_star > 0.0) & (tau_star < dt)
    v_star = v0 + 0.5 * a0 * np.where(inside, tau_star, 0.0)
    return np.where(inside, np.maximum(peak, np.abs(v_star)), peak)


def twist_bound_margin(dt: float, acceleration_limit: np.ndarray,
                       jerk_limit: np.ndarray) -> np.ndarray:
    """
    Return the (6,) tightening of the twist bound in the QP's tangent rows.

    The QP bounds ``|v_k ± a_k dt/2| <= v_max - margin`` at every predicted sample. Inside a
    step the twist is quadratic in τ: where it is concave it lies below its tangents at both
    ends, each of which stays inside ``v_max`` over half the step, and where it is convex it
    peaks at a sample, so the continuous-time twist stays inside ``v_max`` (docs/math.md §4).
    The margin keeps every such sample state brakeable at ``j_max``: from ``v = v_max -
    |a| dt/2`` with ``a`` pointing outwards the largest jerk overshoots by ``a²/(2 j_max)``,
    which the tangent row pays for only up to ``|a| dt/2``; hence
    ``margin = max(0, a_max²/(2 j_max) - a_max dt/2)``, zero when ``j_max dt >= a_max``.
    """
    acc = np.asarray(acceleration_limit, dtype=float)
    jerk = np.asarray(jerk_limit, dtype=float)
    return np.maximum(0.0, acc * acc / (2.0 * jerk) - 0.5 * acc * dt)


# --------------------------------------------------------------------------------------------
# Braking fallback
# --------------------------------------------------------------------------------------------

def _brake_axis(v: float, a: float, v_max: float, a_max: float, j_max: float,
                dt: float) -> float:
    """Return one braking jerk for one axis (see :func:`braking_jerk`)."""
    dt2 = dt * dt

    def admissible(u: float, v0: float, a0: float) -> bool:
        a1 = a0 + u * dt
        if abs(u) > j_max or abs(a1) > a_max:
            return False
        return float(segment_peak(np.array([v0]), np.array([a0]), np.array([u]), dt)[0]) \
            <= v_max

    # Dead-beat to rest in two steps, when admissible.
    u1 = -v / dt2 - 1.5 * a / dt
    u2 = v / dt2 + 0.5 * a / dt
    v1 = v + a * dt + 0.5 * u1 * dt2
    a1 = a + u1 * dt
    if admissible(u1, v, a) and admissible(u2, v1, a1):
        return u1
    # Otherwise decelerate along a(v) = -min(a_max, sqrt(j_max v)) (ramp-out jerk j_max/2),
    # in the direction of the velocity reached if the acceleration were removed at max jerk.
    stop = v + a * abs(a) / (2.0 * j_max)
    sign = 1.0 if stop > 0.0 or (stop == 0.0 and v >= 0.0) else -1.0
    vs, as_ = sign * v, sign * a
    target = -min(a_max, np.sqrt(j_max * max(vs, 0.0)))
    # Do not cross zero velocity within the step by more than the dead-beat can absorb.
    target = max(target, -2.0 * max(vs, 0.0) / dt - as_, -a_max)
    u = float(np.clip((target - as_) / dt, -j_max, j_max))
    if not admissible(u, vs, as_):
        # Strongest admissible inward jerk: keeps the overshoot smallest.
        u = max(-j_max, (-a_max - as_) / dt)
    return sign * u


def braking_jerk(state: MotionState, config: MpcConfig) -> np.ndarray:
    """
    Return a (6,) jerk for one step that brings the twist towards rest within the limits.

    Per axis: a two-step dead-beat to ``v = a = 0`` when that stays inside the limits, else a
    deceleration along ``a = -min(a_max, sqrt(j_max |v|))``. Jerk, acceleration (at the step end;
    it is linear in between) and the continuous twist over the step (exact quadratic peak) stay
    inside ``config``'s limits from any state that can still be braked, i.e.
    ``|v| + a²/(2 j_max) <= v_max`` when ``a`` points away from zero.

    Parameters
    ----------
    state : MotionState
        Twist, acceleration at t_i (the jerk field is not used).
    config : MpcConfig
        Limits and period.

    Returns
    -------
    np.ndarray
        (6,) jerk to apply over [t_i, t_{i+1}].

    """
    return np.array([
        _brake_axis(float(state.twist[k]), float(state.acceleration[k]),
                    float(config.twist_limit[k]), float(config.acceleration_limit[k]),
                    float(config.jerk_limit[k]), config.period)
        for k in range(N_AXES)])


# --------------------------------------------------------------------------------------------
# The MPC
# --------------------------------------------------------------------------------------------

class TwistMpc:
    """
    Jerk-input MPC on the 6-vector twist with a pose-correction term.

    Per axis the QP in the scaled variable ``z = ΔU / j_max`` (``nc`` entries) is::

        min  w_v |V(z) - ξ_r|² + w_p |D(z) - d_r|² + r j_max² |z|²
        s.t. |V(z) ± A(z) dt/2| <= v_qp (np samples), |A(z)| <= a_max (np),
             |J(z)| <= j_max (nc)

    with ``V``, ``A``, ``D``, ``J`` the predicted twist, acceleration, displacement and jerk
    (affine in z, from :func:`prediction_matrices`). Every row is normalised by its limit.
    """

    def __init__(self, config: MpcConfig) -> None:
        """Build the prediction matrices, the per-axis QPs and the solver workspace once."""
        if not isinstance(config, MpcConfig):
            raise ValueError(f'config must be an MpcConfig, got {config!r}')
        self.config = config
        dt, n_p, n_c = config.period, config.prediction_horizon, config.control_horizon
        self._n_p, self._n_c = n_p, n_c
        a_m, b_m, c_m = double_integrator(dt, 1)
        c_acc = np.array([[0.0, 1.0]])
        a_d, b_d = triple_integrator(dt, 1)
        c_d = np.array([[1.0, 0.0, 0.0]])
        # Affine maps from [v, a, u_prev] (and [d=0, v, a, u_prev]) to the np predictions.
        g_v, phi_v = _output_maps(a_m, b_m, c_m, n_p, n_c)
        g_a, phi_a = _output_maps(a_m, b_m, c_acc, n_p, n_c)
        g_d, phi_d = _output_maps(a_d, b_d, c_d, n_p, n_c)
        g_d = g_d[:, 1:]  # the displacement is zero at t_i
        g_u, phi_u = jerk_prediction(n_p, n_c)
        # Constraint rows: v + a dt/2 (np), v - a dt/2 (np), a (np), jerk (nc moves; the tail
        # jerk equals the nc-th). Free responses on [v, a, u_prev] and Φ blocks:
        half = 0.5 * dt
        self._g = np.vstack([g_v + half * g_a, g_v - half * g_a, g_a, g_d])   # (4 np, 3)
        self._g_u = g_u[:n_c]
        self._phi_v, self._phi_a, self._phi_d = phi_v, phi_a, phi_d
        self._phi_u = phi_u[:n_c]
        phi_rows = np.vstack([phi_v + half * phi_a, phi_v - half * phi_a, phi_a, self._phi_u])
        j_max = config.jerk_limit
        self._scale = j_max.copy()                      # Δu = j_max z
        v_qp = config.qp_twist_limit
        self._row_limits = np.vstack([
            np.tile(v_qp, (2 * n_p, 1)), np.tile(config.acceleration_limit, (n_p, 1)),
            np.tile(j_max, (n_c, 1))])                  # (3 np + nc, 6)
        self._n_rows = 3 * n_p + n_c
        w_v, w_p, r = config.twist_weight, config.pose_weight, config.jerk_rate_weight
        self._hessians = []
        self._constraints = []
        for k in range(N_AXES):
            s = self._scale[k]
            pv, pd = phi_v * s, phi_d * s
            hessian = 2.0 * (w_v[k] * pv.T @ pv + w_p[k] * pd.T @ pd
                             + r[k] * s * s * np.eye(n_c))
            rows = phi_rows * s / self._row_limits[:, k:k + 1]
            self._hessians.append(np.ascontiguousarray(hessian))
            self._constraints.append(np.ascontiguousarray(rows))
        self._setup_solver()
        self.reset()

    # -- solver workspaces ---------------------------------------------------------------

    def _setup_solver(self) -> None:
        n_c, m = self._n_c, self._n_rows
        zeros_f = np.zeros(n_c)
        ones = np.ones(m)
        if self.config.solver == 'daqp':
            self._daqp = []
            for k in range(N_AXES):
                model = daqp.Model()
                model.settings = {'primal_tol': 1e-11, 'iter_limit': 1000}
                exitflag, _ = model.setup(self._hessians[k], zeros_f, self._constraints[k],
                                          ones, -ones, np.zeros(m, dtype=np.int32))
                if exitflag < 0:
                    raise RuntimeError(f'DAQP setup failed with exitflag {exitflag}')
                self._daqp.append(model)
        else:
            # Whitened variables w = Lᵀ z with H = L Lᵀ: without it cond(H) ~ 1e9 and ADMM
            # neither converges nor polishes (docs/math.md §4.6).
            self._white = [np.linalg.inv(np.linalg.cholesky(h)) for h in self._hessians]
            self._chol_t = [np.linalg.cholesky(h).T for h in self._hessians]
            a_mat = sparse.block_diag(
                [sparse.csc_matrix(c @ w.T) for c, w in zip(self._constraints, self._white)],
                format='csc')
            self._osqp = osqp.OSQP()
            self._osqp.setup(sparse.eye(N_AXES * n_c, format='csc'), np.zeros(N_AXES * n_c),
                             a_mat, -np.ones(N_AXES * m), np.ones(N_AXES * m), verbose=False,
                             polishing=True, eps_abs=1e-6, eps_rel=1e-6, max_iter=10000,
                             polish_refine_iter=10, warm_starting=True, adaptive_rho=True)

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
        self._z_prev = np.zeros((N_AXES, self._n_c))
        self._y_prev = np.zeros(N_AXES * self._n_rows)
        if cfg.solver == 'daqp':
            cold = np.zeros(self._n_rows, dtype=np.int32)
            for model in self._daqp:
                model.update(sense=cold)

    @property
    def state(self) -> MotionState:
        """Return the current (twist, acceleration, last jerk) at t_i."""
        return self._state

    # -- the step ------------------------------------------------------------------------

    def _qp_vectors(self, twist_reference: np.ndarray, displacement_reference: np.ndarray):
        """Return (f (6, nc), lower, upper (2np+nc, 6)) of the per-axis QPs."""
        st = self._state
        n_p = self._n_p
        basis = np.vstack([st.twist, st.acceleration, st.jerk])       # (3, 6)
        free = self._g @ basis                                         # (4 np, 6)
        d_free = free[3 * n_p:]
        v_free = 0.5 * (free[:n_p] + free[n_p:2 * n_p])
        u_free = np.outer(self._g_u, st.jerk)                          # (nc, 6)
        cfg = self.config
        err_v = cfg.twist_weight * (v_free - twist_reference)
        err_d = cfg.pose_weight * (d_free - displacement_reference)
        f = 2.0 * (self._phi_v.T @ err_v + self._phi_d.T @ err_d) * self._scale   # (nc, 6)
        free_rows = np.vstack([free[:3 * n_p], u_free]) / self._row_limits
        return f.T, -1.0 - free_rows, 1.0 - free_rows

    def _solve(self, f, lower, upper, warm: bool):
        """Return (z (6, nc) or None, iterations)."""
        n_c, m = self._n_c, self._n_rows
        if self.config.solver == 'daqp':
            z = np.empty((N_AXES, n_c))
            iterations = 0
            for k, model in enumerate(self._daqp):
                if warm:
                    model.update(f=f[k], bupper=upper[:, k], blower=lower[:, k])
                else:
                    model.update(f=f[k], bupper=upper[:, k], blower=lower[:, k],
                                 sense=np.zeros(m, dtype=np.int32))
                x, _, exitflag, info = model.solve()
                iterations += int(info['iterations'])
                if exitflag != 1:
                    return None, iterations
                z[k] = x
            return z, iterations
        solver = self._osqp
        q = np.concatenate([w @ f[k] for k, w in enumerate(self._white)])
        solver.update(q=q, l=lower.T.reshape(-1), u=upper.T.reshape(-1))
        if warm:
            shifted = np.hstack([self._z_prev[:, 1:], np.zeros((N_AXES, 1))])
            x0 = np.concatenate([lt @ shifted[k] for k, lt in enumerate(self._chol_t)])
            solver.warm_start(x=x0, y=self._y_prev)
        else:
            solver.warm_start(x=np.zeros(N_AXES * n_c), y=np.zeros(N_AXES * m))
        result = solver.solve(raise_error=False)
        iterations = int(result.info.iter)
        if result.info.status_val != osqp.SolverStatus.OSQP_SOLVED or result.x is None:
            return None, iterations
        self._y_prev = np.array(result.y, copy=True)
        w = np.array(result.x).reshape(N_AXES, n_c)
        z = np.array([white.T @ w[k] for k, white in enumerate(self._white)])
        if result.info.status_polish != 1:
            z = self._polish(z, self._y_prev.reshape(N_AXES, m), f, lower, upper)
        return z, iterations

    def _polish(self, z: np.ndarray, y: np.ndarray, f: np.ndarray, lower: np.ndarray,
                upper: np.ndarray) -> np.ndarray:
        """
        Solve the KKT system on the active set guessed from an ADMM iterate, per axis.

        OSQP's own polish often fails on this ill-conditioned QP (cond(H) ~ 1e9); the result
        is verified against every constraint by the caller either way.
        """
        polished = z.copy()
        for k in range(N_AXES):
            rows = self._constraints[k] @ z[k]
            near_up = (upper[:, k] - rows < 1e-5) | (y[k] > 1e-9)
            near_lo = (rows - lower[:, k] < 1e-5) | (y[k] < -1e-9)
            active = near_up | near_lo
            a_act = self._constraints[k][active]
            b_act = np.where(near_up, upper[:, k], lower[:, k])[active]
            n_act = a_act.shape[0]
            kkt = np.block([[self._hessians[k], a_act.T],
                            [a_act, np.zeros((n_act, n_act))]])
            rhs = np.concatenate([-f[k], b_act])
            solution = np.linalg.lstsq(kkt, rhs, rcond=None)[0]
            polished[k] = solution[:self._n_c]
        return polished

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
            ``[Δp; rotation vector]`` in base axes.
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
            return self._fallback(MpcStatus.FALLBACK_INVALID_INPUT, 0, 0.0)
        f, lower, upper = self._qp_vectors(twist_ref, disp_ref)
        start = time.perf_counter()
        z, iterations = self._solve(f, lower, upper, warm_start)
        solve_time = time.perf_counter() - start
        if z is None or not np.all(np.isfinite(z)):
            return self._fallback(MpcStatus.FALLBACK_NOT_SOLVED, iterations, solve_time)
        budget = self.config.time_budget
        if budget is not None and solve_time > budget:
            return self._fallback(MpcStatus.FALLBACK_TIME_BUDGET, iterations, solve_time)
        # Verify every constraint (normalised rows) before accepting the answer.
        for k in range(N_AXES):
            rows = self._constraints[k] @ z[k]
            if np.any(rows > upper[:, k] + CONSTRAINT_TOLERANCE) or \
                    np.any(rows < lower[:, k] - CONSTRAINT_TOLERANCE):
                return self._fallback(MpcStatus.FALLBACK_CONSTRAINT_VIOLATION, iterations,
                                      solve_time)
        self._z_prev = z
        jerk = self._state.jerk + self._scale * z[:, 0]
        return self._advance(jerk, MpcStatus.SOLVED, iterations, solve_time)

    def _advance(self, jerk: np.ndarray, status: MpcStatus, iterations: int,
                 solve_time: float) -> MpcResult:
        twist, acceleration = segment_at(self._state.twist, self._state.acceleration, jerk,
                                         self.config.period)
        self._state = MotionState(twist, acceleration, jerk)
        return MpcResult(self._state.twist, self._state.acceleration, self._state.jerk,
                         status, iterations, solve_time)

    def _fallback(self, status: MpcStatus, iterations: int, solve_time: float) -> MpcResult:
        """Apply the braking jerk of :func:`braking_jerk` and advance to t_{i+1}."""
        jerk = braking_jerk(self._state, self.config)
        self._z_prev = np.zeros((N_AXES, self._n_c))
        self._y_prev = np.zeros(N_AXES * self._n_rows)
        return self._advance(jerk, status, iterations, solve_time)
