"""Normal equations and hat-matrix diagonals from a Jacobian formed block by block.

Any parametrization with ``residuals(theta, rows)`` and ``jacobian(theta, rows)``
(shapes (k, dims) and (k, dims, u) for the points ``rows``) can use these;
memory stays bounded by :data:`CHUNK` points whatever the size of the problem.

Examples
--------
>>> [(b.start, b.stop) for b in point_blocks(70000)]
[(0, 32768), (32768, 65536), (65536, 70000)]
"""
from __future__ import annotations

import numpy as np


# Points per block when a Jacobian is formed, so memory stays bounded.
CHUNK = 1 << 15


def point_blocks(n: int):
    """Slices of at most :data:`CHUNK` points covering ``range(n)``."""
    return (slice(i, min(i + CHUNK, n)) for i in range(0, n, CHUNK))


class PointDerivatives:
    """Derivatives of transformed points for a parametrization whose residuals are
    ``v = q_c - T_c(p_c)`` in centred coordinates: ``T(x) = mu_q + T_c(x - mu_p)``, so
    ``d T(x) / d theta = -J(x - mu_p)`` with :meth:`jacobian_at` (``J`` at the base)."""

    def point_jacobian(self, X: np.ndarray) -> np.ndarray:
        """``d T(x) / d theta`` at the base for points ``X``, shape (n, 3, n_params);
        coordinates a plane model passes through (helmert2d heights) have zero rows."""
        X = np.asarray(X, dtype=float)
        J = -self.jacobian_at(np.zeros(self.n_params), X - self.mu_p)
        if J.shape[1] < 3:
            J = np.concatenate([J, np.zeros((len(X), 3 - J.shape[1], J.shape[2]))], axis=1)
        return J

    def translation_jacobian(self) -> np.ndarray:
        """``d t / d theta`` (3, n_params), analytic: ``t = T(0)``. Far from the origin
        the rotation and scale carry the lever arm exactly, as finite differences do not."""
        return self.point_jacobian(np.zeros((1, 3)))[0]


def dense_normal_equations(param, theta, weights):
    """``N = J^T P J``, ``g = J^T P v`` and ``v^T P v`` from the Jacobian, block by block."""
    n, u = len(param.pc), param.n_params
    w = np.ones(n) if weights is None else weights
    N, g, cost = np.zeros((u, u)), np.zeros(u), 0.0
    for rows in point_blocks(n):
        J = param.jacobian(theta, rows)
        d = J.shape[1]
        J = J.reshape(-1, u)
        wr = np.repeat(w[rows], d) if w.ndim == 1 else w[rows][:, :d].reshape(-1)
        v = param.residuals(theta, rows).reshape(-1)
        Jw = J * wr[:, None]
        N += Jw.T @ J
        g += Jw.T @ v
        cost += float(wr @ (v * v))
    return N, g, cost
