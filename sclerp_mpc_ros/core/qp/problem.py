"""
The MPC's quadratic programme: prediction matrices, one plain problem per step, save/replay.

:class:`QpModel` builds, once per configuration, the per-axis Hessians and constraint rows
of :class:`~sclerp_mpc_ros.core.mpc.TwistMpc` from the model (:func:`double_integrator`,
:func:`triple_integrator`, :func:`prediction_matrices`); :meth:`QpModel.problem` fills in
the vectors of one step. The resulting :class:`QpProblem` is plain arrays: it can be saved
to an ``.npz`` file and solved again offline by any backend (:func:`..qp.make_backend`), so
a failing step from a run can be reproduced.

Per axis ``k`` the problem in the scaled variable ``z = ΔU / j_max`` is::

    min ½ zᵀ H[k] z + f[k]ᵀ z   s.t.  lower[k] <= A[k] z <= upper[k]
"""
from __future__ import annotations

from dataclasses import dataclass
import os

import numpy as np

N_AXES = 6
_FIELDS = ('hessian', 'f', 'constraints', 'lower', 'upper', 'scale')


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


def move_steps(n_pred: int, n_ctrl: int, blocking: bool = True) -> tuple[int, ...]:
    r"""
    Return the prediction steps at which the ``nc`` jerk changes act.

    Without blocking they are the paper's first ``nc`` steps ``0 .. nc-1`` (eq:delta_U), and the
    jerk is held over the remaining ``np - nc`` steps. With blocking they spread over the
    horizon with growing gaps, ``k_m = m + round((0.8 np - nc) (m / (nc - 1))^2)``
    (``0, 1, 2, 3, 5, 8, 12, 18, 27, 39`` for nc 10, np 50): the same number of free moves,
    but the prediction can plan a deceleration deep in the window instead of holding one jerk
    over its last 40 steps, which made the MPC leave a reference it could follow (overshoot
    to its twist bound while cruising at 0.95 of it, docs/math.md §4.3).
    """
    if not blocking or n_ctrl == 1 or 0.8 * n_pred <= n_ctrl:
        return tuple(range(n_ctrl))
    extra = 0.8 * n_pred - n_ctrl
    return tuple(m + int(round(extra * (m / (n_ctrl - 1)) ** 2)) for m in range(n_ctrl))


def _steps(moves) -> tuple[int, ...]:
    return tuple(range(moves)) if isinstance(moves, (int, np.integer)) else tuple(moves)


def prediction_matrices(a: np.ndarray, b: np.ndarray, c: np.ndarray, n_pred: int,
                        moves) -> tuple[np.ndarray, np.ndarray]:
    """
    Return F and Φ of eq:1_1_7, ``Y = F ξ[i] + Φ ΔU``.

    Parameters
    ----------
    a, b, c : np.ndarray
        Augmented model (:func:`augment_velocity_form`).
    n_pred : int
        np, predicted samples i+1 .. i+np.
    moves : int or sequence of int
        nc (the moves act at steps 0 .. nc-1, the paper's ΔU) or the steps ``k_m`` at which
        each move acts (:func:`move_steps`); Δu = 0 at every other step.

    Returns
    -------
    tuple of np.ndarray
        F (np·ny, nξ) with block rows ``C A^k`` and Φ (np·ny, nc·nu), block ``(k, m)`` equal
        to ``C A^(k-k_m) B`` for k >= k_m.

    """
    steps = _steps(moves)
    n_y, n_u = c.shape[0], b.shape[1]
    f_mat = np.zeros((n_pred * n_y, a.shape[0]))
    phi = np.zeros((n_pred * n_y, len(steps) * n_u))
    markov = []  # C A^k B, k = 0 .. np-1
    power = np.eye(a.shape[0])
    for k in range(n_pred):
        markov.append(c @ power @ b)
        power = power @ a
        f_mat[k * n_y:(k + 1) * n_y] = c @ power
    for k in range(n_pred):
        for m, step in enumerate(steps):
            if k >= step:
                phi[k * n_y:(k + 1) * n_y, m * n_u:(m + 1) * n_u] = markov[k - step]
    return f_mat, phi


def incremental_state(a_m: np.ndarray, b_m: np.ndarray, c_m: np.ndarray, x_m: np.ndarray,
                      u_prev: np.ndarray) -> np.ndarray:
    """
    Return ``ξ_aug[i] = [x_m[i] - x_m[i-1]; C_m x_m[i]]`` from the state and last input.

    The previous state is recovered exactly, ``x_m[i-1] = A_m⁻¹ (x_m[i] - B_m u[i-1])``.
    """
    previous = np.linalg.solve(a_m, x_m - b_m @ u_prev)
    return np.concatenate([x_m - previous, c_m @ x_m])


def output_maps(a_m: np.ndarray, b_m: np.ndarray, c_out: np.ndarray, n_pred: int,
                moves) -> tuple[np.ndarray, np.ndarray]:
    """Return (G, Φ) with ``Y = G [x_m; u_prev] + Φ ΔU`` for one output of a plant."""
    a_aug, b_aug, c_aug = augment_velocity_form(a_m, b_m, c_out)
    f_mat, phi = prediction_matrices(a_aug, b_aug, c_aug, n_pred, moves)
    n_x, n_u = a_m.shape[0], b_m.shape[1]
    # ξ_aug is linear in [x_m; u_prev]: build its matrix column by column.
    basis = np.eye(n_x + n_u)
    to_aug = np.column_stack([
        incremental_state(a_m, b_m, c_out, col[:n_x], col[n_x:]) for col in basis.T])
    return f_mat @ to_aug, phi


def jerk_prediction(n_pred: int, moves) -> tuple[np.ndarray, np.ndarray]:
    """
    Return (g, L) with jerk ``u[i+k] = g[k] u[i-1] + (L ΔU)[k]``, k = 0 .. np-1, one axis.

    ``u[i+k] = u[i-1] + Σ_{k_m <= k} Δu_m``: the jerk changes at the move steps only and
    stays at its last value after the last one (``moves`` as in :func:`prediction_matrices`).
    """
    steps = np.array(_steps(moves))
    lower = (np.arange(n_pred)[:, None] >= steps[None, :]).astype(float)
    return np.ones(n_pred), lower


def constraint_rows(n_pred: int, moves) -> np.ndarray:
    """
    Return the rows of ``[v + a dt/2 (np); v - a dt/2 (np); a (np); jerk (nc)]`` the QP keeps.

    Two sets are dropped because other rows imply them exactly, so the feasible set (and the
    solution) is unchanged while the rows that are active together at a saturated solution
    halve (docs/math.md §4.4):

    * ``v_k - a_k dt/2`` for ``k >= 2`` equals ``v_{k-1} + a_{k-1} dt/2`` (with the jerk ``j``
      constant over the step, ``v_k = v_{k-1} + a_{k-1} dt + j dt²/2`` and
      ``a_k = a_{k-1} + j dt``); ``v_1 - a_1 dt/2 = v_0 + a_0 dt/2`` depends on the state only
      and is kept;
    * ``a_k`` where the jerk does not change at sample ``k`` (``k`` not a move step, ``k < np``):
      ``a`` is linear over ``k-1 .. k+1``, so ``|a_k| <= a_max`` follows from its neighbours;
      the acceleration rows kept are those at the move steps ``k_m`` (m >= 1) and at ``np``.
    """
    n_ctrl = len(_steps(moves))
    kinks = sorted(set(_steps(moves)[1:]) | {n_pred})
    return np.concatenate([np.arange(n_pred), [n_pred],
                           2 * n_pred + np.array(kinks) - 1,
                           3 * n_pred + np.arange(n_ctrl)]).astype(int)


# --------------------------------------------------------------------------------------------
# The problem of one step
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class QpProblem:
    """
    The 6 decoupled QPs of one MPC step (axis ``k`` is row ``k`` of every array).

    Attributes
    ----------
    hessian : np.ndarray
        (6, nc, nc) ``H``.
    f : np.ndarray
        (6, nc) linear term.
    constraints : np.ndarray
        (6, m, nc) ``A``, rows normalised by their limits (the m rows of
        :func:`constraint_rows`).
    lower, upper : np.ndarray
        (6, m) bounds on ``A z``.
    scale : np.ndarray
        (6,) the jerk change of the first move is ``scale * z[:, 0]``.

    """

    hessian: np.ndarray
    f: np.ndarray
    constraints: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    scale: np.ndarray

    def violated(self, z: np.ndarray, tolerance: float) -> bool:
        """Return True if ``z`` (6, nc) leaves a bound by more than ``tolerance``."""
        for k in range(N_AXES):
            rows = self.constraints[k] @ z[k]
            if np.any(rows > self.upper[k] + tolerance) or \
                    np.any(rows < self.lower[k] - tolerance):
                return True
        return False

    def save(self, path: str | os.PathLike) -> None:
        """Write the problem to an ``.npz`` file (:meth:`load` reads it back)."""
        np.savez(path, **{name: getattr(self, name) for name in _FIELDS})

    @classmethod
    def load(cls, path: str | os.PathLike) -> 'QpProblem':
        """Read a problem written by :meth:`save`."""
        with np.load(path) as data:
            return cls(**{name: np.array(data[name]) for name in _FIELDS})


class QpModel:
    """
    The constant part of the MPC's QP for one configuration, and the vectors of each step.

    Per axis::

        min  w_v |V(z) - ξ_r|² + w_p |D(z) - d_r|² + r j_max² |z|²
        s.t. |V(z) ± A(z) dt/2| <= v_qp (np samples), |A(z)| <= a_max (np),
             |J(z)| <= j_max (nc)

    with ``V``, ``A``, ``D``, ``J`` the predicted twist, acceleration, displacement and jerk
    (affine in z). Every row is normalised by its limit; the rows other rows imply are
    dropped (:func:`constraint_rows`).
    """

    def __init__(self, config) -> None:
        """Build the prediction matrices and the per-axis Hessians and rows of ``config``."""
        self.config = config
        dt, n_p, n_c = config.period, config.prediction_horizon, config.control_horizon
        self.n_p, self.n_c = n_p, n_c
        a_m, b_m, c_m = double_integrator(dt, 1)
        c_acc = np.array([[0.0, 1.0]])
        a_d, b_d = triple_integrator(dt, 1)
        c_d = np.array([[1.0, 0.0, 0.0]])
        # Affine maps from [v, a, u_prev] (and [d=0, v, a, u_prev]) to the np predictions.
        self.moves = move_steps(n_p, n_c, config.move_blocking)
        g_v, phi_v = output_maps(a_m, b_m, c_m, n_p, self.moves)
        g_a, phi_a = output_maps(a_m, b_m, c_acc, n_p, self.moves)
        g_d, phi_d = output_maps(a_d, b_d, c_d, n_p, self.moves)
        g_d = g_d[:, 1:]  # the displacement is zero at t_i
        g_u, phi_u = jerk_prediction(n_p, self.moves)
        # Constraint rows: v + a dt/2 (np), v - a dt/2 (np), a (np), jerk (at the nc move
        # steps; it is constant in between and after the last), of which constraint_rows are
        # kept. Free responses on [v, a, u_prev] and Φ blocks:
        half = 0.5 * dt
        self._g = np.vstack([g_v + half * g_a, g_v - half * g_a, g_a, g_d])   # (4 np, 3)
        moved = list(self.moves)
        self._g_u = g_u[moved]
        self._phi_v, self._phi_d = phi_v, phi_d
        self._rows = constraint_rows(n_p, self.moves)
        phi_rows = np.vstack([phi_v + half * phi_a, phi_v - half * phi_a, phi_a,
                              phi_u[moved]])[self._rows]
        j_max = config.jerk_limit
        self.scale = j_max.copy()                       # Δu = j_max z
        v_qp = config.qp_twist_limit
        self._row_limits = np.vstack([
            np.tile(v_qp, (2 * n_p, 1)), np.tile(config.acceleration_limit, (n_p, 1)),
            np.tile(j_max, (n_c, 1))])[self._rows]      # (m, 6)
        self.n_rows = len(self._rows)
        w_v, w_p, r = config.twist_weight, config.pose_weight, config.jerk_rate_weight
        hessians, constraints = [], []
        for k in range(N_AXES):
            s = self.scale[k]
            pv, pd = phi_v * s, phi_d * s
            hessians.append(2.0 * (w_v[k] * pv.T @ pv + w_p[k] * pd.T @ pd
                                   + r[k] * s * s * np.eye(n_c)))
            constraints.append(phi_rows * s / self._row_limits[:, k:k + 1])
        self.hessian = np.ascontiguousarray(hessians)           # (6, nc, nc)
        self.constraints = np.ascontiguousarray(constraints)    # (6, m, nc)

    def problem(self, state, twist_reference: np.ndarray,
                displacement_reference: np.ndarray) -> QpProblem:
        """
        Return the QP of the step from ``state`` (a MotionState at t_i).

        ``twist_reference`` and ``displacement_reference`` are (np, 6), as in
        :meth:`~sclerp_mpc_ros.core.mpc.TwistMpc.step`.
        """
        n_p = self.n_p
        basis = np.vstack([state.twist, state.acceleration, state.jerk])   # (3, 6)
        free = self._g @ basis                                              # (4 np, 6)
        d_free = free[3 * n_p:]
        v_free = 0.5 * (free[:n_p] + free[n_p:2 * n_p])
        u_free = np.outer(self._g_u, state.jerk)                            # (nc, 6)
        cfg = self.config
        err_v = cfg.twist_weight * (v_free - twist_reference)
        err_d = cfg.pose_weight * (d_free - displacement_reference)
        f = 2.0 * (self._phi_v.T @ err_v + self._phi_d.T @ err_d) * self.scale   # (nc, 6)
        free_rows = np.vstack([free[:3 * n_p], u_free])[self._rows] / self._row_limits
        lower, upper = -1.0 - free_rows, 1.0 - free_rows
        return QpProblem(self.hessian, np.ascontiguousarray(f.T), self.constraints,
                         np.ascontiguousarray(lower.T), np.ascontiguousarray(upper.T),
                         self.scale)


def build_qp(config, state, twist_reference: np.ndarray,
             displacement_reference: np.ndarray) -> QpProblem:
    """
    Return the QP of one MPC step (builds a :class:`QpModel`; the MPC keeps its own).

    Parameters
    ----------
    config : MpcConfig
        Horizons, limits, weights.
    state : MotionState
        Twist, acceleration and last jerk at t_i.
    twist_reference, displacement_reference : np.ndarray
        (np, 6) references of :meth:`~sclerp_mpc_ros.core.mpc.TwistMpc.step`.

    Returns
    -------
    QpProblem
        The problem; ``QpProblem.save`` / ``QpProblem.load`` round-trip it.

    """
    return QpModel(config).problem(state, twist_reference, displacement_reference)
