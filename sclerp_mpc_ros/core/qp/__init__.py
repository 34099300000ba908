"""
QP backends of the MPC behind one small interface, one module per solver.

A backend is set up once from the constant part of a :class:`~.problem.QpProblem` (the
per-axis Hessians and constraint rows) and then, every step, updated with the step's vectors,
warm-started (or not) and solved. Each solver is imported only when its backend is made.
"""
from __future__ import annotations

from dataclasses import dataclass
import importlib

import numpy as np

from sclerp_mpc_ros.core.qp.problem import build_qp, QpModel, QpProblem

BACKENDS = {'daqp': 'sclerp_mpc_ros.core.qp.daqp_', 'osqp': 'sclerp_mpc_ros.core.qp.osqp_'}
"""Solver name -> module defining ``Backend``."""

__all__ = ['BACKENDS', 'build_qp', 'make_backend', 'QpBackend', 'QpModel', 'QpProblem',
           'QpSolution']


@dataclass(frozen=True)
class QpSolution:
    """
    Answer of :meth:`QpBackend.solve`.

    Attributes
    ----------
    z : np.ndarray or None
        (6, nc) solution, None when the solver did not solve.
    iterations : int
        Solver iterations (summed over the axes where the solver runs per axis).

    """

    z: np.ndarray | None
    iterations: int


class QpBackend:
    """
    Interface of a QP backend: set up once, then update + warm start + solve each step.

    Subclasses implement :meth:`solve`, :meth:`reset` and, if they keep an iterate,
    :meth:`discard`.
    """

    name = ''

    def __init__(self, problem: QpProblem) -> None:
        """Set the solver up on ``problem``'s Hessians and constraint rows (kept for good)."""
        self.hessian = problem.hessian
        self.constraints = problem.constraints

    def solve(self, problem: QpProblem, warm: bool = True) -> QpSolution:
        """Update the vectors of ``problem``, warm start from the last answer or not, solve."""
        raise NotImplementedError

    def reset(self) -> None:
        """Forget everything from earlier solves: the next solve starts cold."""
        raise NotImplementedError

    def discard(self) -> None:
        """Do not warm start from the last answer: the MPC did not use it (fallback)."""


def make_backend(name: str, problem: QpProblem) -> QpBackend:
    """
    Return the backend ``name`` ('daqp' or 'osqp') set up on ``problem``.

    Raises
    ------
    ValueError
        If ``name`` is not one of :data:`BACKENDS`.

    """
    if name not in BACKENDS:
        raise ValueError(f'QP solver must be one of {tuple(BACKENDS)}, got {name!r}')
    return importlib.import_module(BACKENDS[name]).Backend(problem)
