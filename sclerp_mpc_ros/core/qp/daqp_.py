"""DAQP backend (dual active set, exact): one DAQP model per axis, warm-started active set."""
from __future__ import annotations

import daqp
import numpy as np

from sclerp_mpc_ros.core.qp import QpBackend, QpSolution
from sclerp_mpc_ros.core.qp.problem import QpProblem


class Backend(QpBackend):
    """Six DAQP models set up once; the active set of the last solve is the warm start."""

    name = 'daqp'

    def __init__(self, problem: QpProblem) -> None:
        """Set up one DAQP model per axis on the Hessian and the normalised rows."""
        super().__init__(problem)
        n_axes, m, n_c = problem.constraints.shape
        self._m = m
        zeros_f = np.zeros(n_c)
        ones = np.ones(m)
        self._models = []
        for k in range(n_axes):
            model = daqp.Model()
            model.settings = {'primal_tol': 1e-11, 'iter_limit': 1000}
            exitflag, _ = model.setup(self.hessian[k], zeros_f, self.constraints[k],
                                      ones, -ones, np.zeros(m, dtype=np.int32))
            if exitflag < 0:
                raise RuntimeError(f'DAQP setup failed with exitflag {exitflag}')
            self._models.append(model)

    def solve(self, problem: QpProblem, warm: bool = True) -> QpSolution:
        """Solve the axes in turn; None as soon as one axis is not solved."""
        z = np.empty(problem.f.shape)
        iterations = 0
        for k, model in enumerate(self._models):
            if warm:
                model.update(f=problem.f[k], bupper=problem.upper[k], blower=problem.lower[k])
            else:
                model.update(f=problem.f[k], bupper=problem.upper[k], blower=problem.lower[k],
                             sense=np.zeros(self._m, dtype=np.int32))
            x, _, exitflag, info = model.solve()
            iterations += int(info['iterations'])
            if exitflag != 1:
                return QpSolution(None, iterations)
            z[k] = x
        return QpSolution(z, iterations)

    def reset(self) -> None:
        """Clear the active sets."""
        cold = np.zeros(self._m, dtype=np.int32)
        for model in self._models:
            model.update(sense=cold)
