"""
OSQP backend: ADMM on the whitened problem picks the active rows, an exact finish solves.

Per axis the QP ``min ½ zᵀH z + fᵀz, lower <= A z <= upper`` is whitened, ``w = Lᵀ z`` with
``H = L Lᵀ``, into the projection ``min ½ |w + q|², q = L⁻¹ f, lower <= M w <= upper`` with
``M = A L⁻ᵀ`` (cond(M) ≈ 15, against cond(H) ≈ 7e6). What stops ADMM is not the conditioning
but degeneracy: where the MPC saturates, many more rows are active than the 10 variables, and
dependent, so ADMM's tail is slow and OSQP's polish (equalities on a guessed, rank-deficient
set) fails (docs/math.md §4.6). So OSQP runs a short ADMM (warm-started from its last
iterate) and :func:`finish` solves the QP restricted to the rows it flags, exactly, adding any
row the answer violates; the answer is then optimal for the whole QP (a relaxation's certified
optimum that is feasible).
"""
from __future__ import annotations

import numpy as np
import osqp
from scipy.optimize import nnls
import scipy.sparse as sparse

from sclerp_mpc_ros.core.qp import QpBackend, QpSolution
from sclerp_mpc_ros.core.qp.problem import QpProblem

ADMM_ITERATIONS = 25
"""ADMM iterations per step (one OSQP termination check), warm-started from the last step."""

ADMM_BURSTS = 4
"""Bursts of :data:`ADMM_ITERATIONS` at most in one step (:meth:`Backend.solve`)."""

FINISH_ROUNDS = 10
"""Rounds of :func:`finish` (each adds the rows the last answer violated) before giving up."""

FEASIBILITY_TOLERANCE = 1e-10
"""A row is violated when ``M w`` leaves its (normalised) bound by more than this."""

CERTIFICATE_TOLERANCE = 1e-12
"""Relative duality gap under which a :func:`least_distance` answer is accepted."""

_FLAG_RELATIVE_DUAL = 1e-8
"""A row is flagged when its ADMM dual exceeds this times the largest dual (or 1)."""


def least_distance(m_rows: np.ndarray, bound: np.ndarray, start: np.ndarray,
                   distance: float) -> np.ndarray | None:
    """
    Return ``argmin |w - start|`` s.t. ``m_rows w <= bound``; None if not certified optimal.

    Lawson and Hanson's least-distance programme (Solving Least Squares Problems, ch. 23):
    with ``G = m_rows``, ``h = (bound - G start) / distance`` and ``v = (w - start) / distance``,
    the non-negative least squares ``min_{u >= 0} |E u - e|``, ``E = [-Gᵀ; -hᵀ]``,
    ``e = (0, .., 0, 1)``, has residual ``r = E u - e``; ``v = -r[:n] / r[n]`` and the
    multipliers are ``λ = u / |r[n]|`` (``v = -Gᵀλ``). The answer is accepted only with its
    certificate: ``G v <= h + tol`` and the duality gap ``λᵀ(h - G v)`` below ``tol (1 + |v|²)``
    (NNLS can be inexact where many rows are dependent, which is the case here).
    ``distance``, an estimate of ``|w - start|``, keeps ``|v|`` and ``r[n]`` of order 1.
    """
    if m_rows.shape[0] == 0:
        return start.copy()
    slack = (bound - m_rows @ start) / distance
    e_mat = np.vstack([-m_rows.T, -slack[None, :]])
    target = np.zeros(e_mat.shape[0])
    target[-1] = 1.0
    u, _ = nnls(e_mat, target, maxiter=50 * e_mat.shape[1])
    residual = e_mat @ u - target
    if abs(residual[-1]) < 1e-14:
        return None
    v = -residual[:-1] / residual[-1]
    remaining = slack - m_rows @ v
    tolerance = CERTIFICATE_TOLERANCE * (1.0 + v @ v)
    if remaining.min() < -FEASIBILITY_TOLERANCE / distance or \
            abs(u @ remaining) / abs(residual[-1]) > tolerance:
        return None
    return start + distance * v


def finish(m_mat: np.ndarray, q: np.ndarray, lower: np.ndarray, upper: np.ndarray,
           w: np.ndarray, y: np.ndarray) -> np.ndarray | None:
    """
    Return the solution of ``min ½ |w + q|², lower <= M w <= upper`` from an ADMM iterate.

    The rows whose dual ``y`` flags them (``y > 0`` upper, ``y < 0`` lower) are kept as
    one-sided inequalities and the restricted problem is solved by :func:`least_distance`;
    rows the answer violates by more than :data:`FEASIBILITY_TOLERANCE` are added, for at most
    :data:`FINISH_ROUNDS` rounds. The restricted problem relaxes the whole one, so its certified
    optimum, once feasible, is the optimum. The distance scale of :func:`least_distance` is
    ``|w + q|`` of the ADMM iterate, else 1, else ``|w + q| / 10``: the first whose answer is
    certified (on the bench loop the first fails in about 1 step in 1000). None if no scale
    is certified or the rounds run out.
    """
    scale = max(1.0, float(np.max(np.abs(y))))
    distance = max(float(np.linalg.norm(w + q)), 1e-6)
    on_upper = y > _FLAG_RELATIVE_DUAL * scale
    on_lower = y < -_FLAG_RELATIVE_DUAL * scale
    for _ in range(FINISH_ROUNDS):
        rows = np.vstack([m_mat[on_upper], -m_mat[on_lower]])
        bound = np.concatenate([upper[on_upper], -lower[on_lower]])
        for scale_distance in (distance, 1.0, 0.1 * distance):   # the first certified
            solution = least_distance(rows, bound, -q, scale_distance)
            if solution is not None:
                break
        else:
            return None
        value = m_mat @ solution
        over = (value > upper + FEASIBILITY_TOLERANCE) & ~on_upper
        under = (value < lower - FEASIBILITY_TOLERANCE) & ~on_lower
        if not (over.any() or under.any()):
            return solution
        on_upper |= over
        on_lower |= under
    return None


class Backend(QpBackend):
    """OSQP set up once on the whitened block-diagonal problem of the 6 axes, then finished."""

    name = 'osqp'

    def __init__(self, problem: QpProblem) -> None:
        """Factor the Hessians and set OSQP up on the whitened rows ``M = A L⁻ᵀ``."""
        super().__init__(problem)
        n_axes, m, n_c = problem.constraints.shape
        self._n_axes, self._m, self._n_c = n_axes, m, n_c
        self._inv_chol = np.array([np.linalg.inv(np.linalg.cholesky(h)) for h in self.hessian])
        self._white_rows = np.array([a @ inv.T for a, inv in
                                     zip(self.constraints, self._inv_chol)])
        self._osqp = osqp.OSQP()
        self._osqp.setup(
            sparse.eye(n_axes * n_c, format='csc'), np.zeros(n_axes * n_c),
            sparse.block_diag([sparse.csc_matrix(rows) for rows in self._white_rows],
                              format='csc'),
            -np.ones(n_axes * m), np.ones(n_axes * m), verbose=False, polishing=False,
            eps_abs=1e-3, eps_rel=1e-3, max_iter=ADMM_ITERATIONS,
            check_termination=ADMM_ITERATIONS, warm_starting=True, adaptive_rho=True)
        self.reset()

    def reset(self) -> None:
        """Zero OSQP's primal and dual iterates: the next solve starts cold."""
        self._osqp.warm_start(x=np.zeros(self._n_axes * self._n_c),
                              y=np.zeros(self._n_axes * self._m))

    def discard(self) -> None:
        """Do not warm start from the last iterate."""
        self.reset()

    def solve(self, problem: QpProblem, warm: bool = True) -> QpSolution:
        """
        Run ADMM on the 6 axes at once, then :func:`finish` each axis.

        An axis the finish cannot certify gets another :data:`ADMM_ITERATIONS` iterations
        (continuing from the iterate), for at most :data:`ADMM_BURSTS` bursts.
        """
        q = np.einsum('kij,kj->ki', self._inv_chol, problem.f)
        self._osqp.update(q=q.reshape(-1), l=problem.lower.reshape(-1),
                          u=problem.upper.reshape(-1))
        if not warm:
            self.reset()
        z = np.empty((self._n_axes, self._n_c))
        todo = list(range(self._n_axes))
        iterations = 0
        for _ in range(ADMM_BURSTS):
            result = self._osqp.solve(raise_error=False)
            iterations += int(result.info.iter)
            if result.x is None or result.y is None or not (
                    np.all(np.isfinite(result.x)) and np.all(np.isfinite(result.y))):
                return QpSolution(None, iterations)
            w_admm = np.reshape(result.x, (self._n_axes, self._n_c))
            y_admm = np.reshape(result.y, (self._n_axes, self._m))
            for k in list(todo):
                w = finish(self._white_rows[k], q[k], problem.lower[k], problem.upper[k],
                           w_admm[k], y_admm[k])
                if w is not None:
                    z[k] = self._inv_chol[k].T @ w
                    todo.remove(k)
            if not todo:
                return QpSolution(z, iterations)
        return QpSolution(None, iterations)
