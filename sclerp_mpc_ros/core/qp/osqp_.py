"""
OSQP backend (ADMM + polish, verified by the MPC): one block-diagonal problem for the 6 axes.

The variables are whitened, ``w = Lᵀ z`` with ``H = L Lᵀ``: without it cond(H) ~ 1e9 and ADMM
neither converges nor polishes (docs/math.md §4.6). When OSQP's own polish fails, the active
set guessed from the ADMM iterate is solved as a KKT system (:meth:`Backend.polish`).
"""
from __future__ import annotations

import numpy as np
import osqp
import scipy.sparse as sparse

from sclerp_mpc_ros.core.qp import QpBackend, QpSolution
from sclerp_mpc_ros.core.qp.problem import QpProblem


class Backend(QpBackend):
    """OSQP set up once on the whitened block-diagonal problem; warm start from the shift."""

    name = 'osqp'

    def __init__(self, problem: QpProblem) -> None:
        """Factor the Hessians and set OSQP up on the whitened rows."""
        super().__init__(problem)
        n_axes, m, n_c = problem.constraints.shape
        self._n_axes, self._m, self._n_c = n_axes, m, n_c
        self._white = [np.linalg.inv(np.linalg.cholesky(h)) for h in self.hessian]
        self._chol_t = [np.linalg.cholesky(h).T for h in self.hessian]
        a_mat = sparse.block_diag(
            [sparse.csc_matrix(c @ w.T) for c, w in zip(self.constraints, self._white)],
            format='csc')
        self._osqp = osqp.OSQP()
        self._osqp.setup(sparse.eye(n_axes * n_c, format='csc'), np.zeros(n_axes * n_c),
                         a_mat, -np.ones(n_axes * m), np.ones(n_axes * m), verbose=False,
                         polishing=True, eps_abs=1e-6, eps_rel=1e-6, max_iter=10000,
                         polish_refine_iter=10, warm_starting=True, adaptive_rho=True)
        self.reset()

    def reset(self) -> None:
        """Zero the primal and dual iterates used for the warm start."""
        self._z_prev = np.zeros((self._n_axes, self._n_c))
        self._y_prev = np.zeros(self._n_axes * self._m)

    def discard(self) -> None:
        """Do not warm start from the last answer."""
        self.reset()

    def solve(self, problem: QpProblem, warm: bool = True) -> QpSolution:
        """Solve the 6 axes at once; warm start from the shifted last solution and duals."""
        n_axes, n_c, m = self._n_axes, self._n_c, self._m
        solver = self._osqp
        q = np.concatenate([w @ problem.f[k] for k, w in enumerate(self._white)])
        solver.update(q=q, l=problem.lower.reshape(-1), u=problem.upper.reshape(-1))
        if warm:
            shifted = np.hstack([self._z_prev[:, 1:], np.zeros((n_axes, 1))])
            x0 = np.concatenate([lt @ shifted[k] for k, lt in enumerate(self._chol_t)])
            solver.warm_start(x=x0, y=self._y_prev)
        else:
            solver.warm_start(x=np.zeros(n_axes * n_c), y=np.zeros(n_axes * m))
        result = solver.solve(raise_error=False)
        iterations = int(result.info.iter)
        if result.info.status_val != osqp.SolverStatus.OSQP_SOLVED or result.x is None:
            return QpSolution(None, iterations)
        self._y_prev = np.array(result.y, copy=True)
        w = np.array(result.x).reshape(n_axes, n_c)
        z = np.array([white.T @ w[k] for k, white in enumerate(self._white)])
        if result.info.status_polish != 1:
            z = self.polish(z, self._y_prev.reshape(n_axes, m), problem)
        self._z_prev = z
        return QpSolution(z, iterations)

    def polish(self, z: np.ndarray, y: np.ndarray, problem: QpProblem) -> np.ndarray:
        """
        Solve the KKT system on the active set guessed from an ADMM iterate, per axis.

        OSQP's own polish often fails on this ill-conditioned QP (cond(H) ~ 1e9); the result
        is verified against every constraint by the MPC either way.
        """
        polished = z.copy()
        for k in range(self._n_axes):
            rows = self.constraints[k] @ z[k]
            upper, lower = problem.upper[k], problem.lower[k]
            near_up = (upper - rows < 1e-5) | (y[k] > 1e-9)
            near_lo = (rows - lower < 1e-5) | (y[k] < -1e-9)
            active = near_up | near_lo
            a_act = self.constraints[k][active]
            b_act = np.where(near_up, upper, lower)[active]
            n_act = a_act.shape[0]
            kkt = np.block([[self.hessian[k], a_act.T],
                            [a_act, np.zeros((n_act, n_act))]])
            rhs = np.concatenate([-problem.f[k], b_act])
            solution = np.linalg.lstsq(kkt, rhs, rcond=None)[0]
            polished[k] = solution[:self._n_c]
        return polished
