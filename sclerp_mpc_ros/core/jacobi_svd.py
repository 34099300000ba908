r"""
Thin singular value decomposition of a small matrix by one-sided Jacobi rotations (compiled).

For ``A`` (m, n) with ``m >= n`` (the controller's 8×7 task Jacobian), Hestenes' method
rotates pairs of columns of ``W = A V`` until they are orthogonal (the rotated pair's squared
norms become ``|w_i|² - t w_iᵀw_j`` and ``|w_j|² + t w_iᵀw_j``, so one dot product a pair):

.. math:: \begin{bmatrix} w_i' & w_j' \end{bmatrix} =
          \begin{bmatrix} w_i & w_j \end{bmatrix}
          \begin{bmatrix} c & s \\ -s & c \end{bmatrix},\quad
          \zeta = \frac{w_j^\top w_j - w_i^\top w_i}{2\, w_i^\top w_j},\quad
          t = \frac{\operatorname{sign}\zeta}{|\zeta| + \sqrt{1 + \zeta^2}},\quad
          c = \frac{1}{\sqrt{1 + t^2}},\ s = c\,t,

the same rotation applied to ``V`` (from the identity). At convergence ``A V = U Σ`` with
``σ_k = |w_k|`` and ``u_k = w_k / σ_k``. A pair counts as orthogonal when ``|w_iᵀ w_j| <=
ε |w_i| |w_j|``; the method is accurate to machine precision relative to each singular
value (Demmel and Veselić, "Jacobi's method is more accurate than QR", 1992). On the 1 kHz
path it replaces LAPACK's ``gesdd``, whose work-space query, copies and allocations cost
more than the arithmetic at this size (docs/benchmarks.md).
"""
from __future__ import annotations

import math

import numba
import numpy as np

from sclerp_mpc_ros.core.kernel_types import FLOAT, MATRIX

ORTHOGONALITY = 1e-15
"""``ε``: the relative size of ``w_iᵀ w_j`` below which a column pair counts as orthogonal."""

MAX_SWEEPS = 40
"""Sweeps over all column pairs at most (6 to 10 are typical for an 8×7 matrix)."""


@numba.njit(numba.types.Tuple((FLOAT[:, ::1], FLOAT[::1], FLOAT[:, ::1]))(MATRIX), cache=True)
def thin_svd(a: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """
    Return ``(U (m, n), σ (n,), Vᵀ (n, n))`` with ``A = U diag(σ) Vᵀ``, ``σ`` descending.

    The interface of ``numpy.linalg.svd(a, full_matrices=False)`` for ``m >= n``; signs of
    singular vector pairs may differ from LAPACK's. A column ``u_k`` of a zero singular value
    is left zero. Raises ``ValueError`` if ``m < n`` or an entry is not finite.
    """
    m, n = a.shape
    if m < n:
        raise ValueError('thin_svd needs at least as many rows as columns')
    w = np.ascontiguousarray(a.T).copy()   # row k: column k of A V
    v = np.eye(n)                          # row k: column k of V
    frobenius = 0.0
    for k in range(n):
        for r in range(m):
            if not math.isfinite(w[k, r]):
                raise ValueError('thin_svd needs finite entries')
            frobenius += w[k, r] * w[k, r]
    negligible = ORTHOGONALITY * ORTHOGONALITY * frobenius   # |w|^2 of a numerically zero column
    norms = np.empty(n)   # |w_k|^2, recomputed each sweep, updated exactly by each rotation
    for _ in range(MAX_SWEEPS):
        for k in range(n):
            norms[k] = (w[k] * w[k]).sum()
        rotated = False
        for i in range(n - 1):
            for j in range(i + 1, n):
                alpha, beta = norms[i], norms[j]
                if alpha <= negligible or beta <= negligible:
                    continue
                gamma = 0.0
                for r in range(m):
                    gamma += w[i, r] * w[j, r]
                if abs(gamma) <= ORTHOGONALITY * math.sqrt(alpha * beta):
                    continue
                rotated = True
                zeta = (beta - alpha) / (2.0 * gamma)
                t = math.copysign(1.0, zeta) / (abs(zeta) + math.sqrt(1.0 + zeta * zeta))
                c = 1.0 / math.sqrt(1.0 + t * t)
                s = c * t
                for r in range(m):
                    wi, wj = w[i, r], w[j, r]
                    w[i, r] = c * wi - s * wj
                    w[j, r] = s * wi + c * wj
                for r in range(n):
                    vi, vj = v[i, r], v[j, r]
                    v[i, r] = c * vi - s * vj
                    v[j, r] = s * vi + c * vj
                norms[i] = alpha - t * gamma   # |w_i'|^2 and |w_j'|^2 of the rotated pair
                norms[j] = beta + t * gamma
        if not rotated:
            break
    sigma = np.empty(n)
    for k in range(n):
        sigma[k] = math.sqrt((w[k] * w[k]).sum())
    order = np.argsort(-sigma)
    u = np.zeros((m, n))
    vt = np.empty((n, n))
    s_sorted = np.empty(n)
    for col in range(n):
        k = order[col]
        s_sorted[col] = sigma[k]
        vt[col] = v[k]
        if sigma[k] > 0.0:
            u[:, col] = w[k] / sigma[k]
    return u, s_sorted, vt
