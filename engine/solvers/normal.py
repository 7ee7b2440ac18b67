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

from collections.abc import Iterator
from typing import TYPE_CHECKING, Protocol

import numpy as np

if TYPE_CHECKING:
    from ..transform import Transform

# Points per block when a Jacobian is formed, so memory stays bounded.
CHUNK = 1 << 15

Rows = slice | np.ndarray  # the points a residual or Jacobian block is taken for


class LinearModel(Protocol):
    """What an adjustment's statistics (:func:`coordfit.engine.stats.adjust`) and the normal
    equations read of a linear(ised) model: its residuals and Jacobian blocks at the
    points they are taken at. The site calibration's vertical adjustment is one, with
    no transformation of points."""

    @property
    def n_params(self) -> int: ...
    pc: np.ndarray          # centred source coordinates (n, 3)
    @property
    def jacobian_pc(self) -> np.ndarray: ...  # where the Jacobian is taken (pc, or corrected)

    def residuals(self, theta: np.ndarray, rows: Rows = slice(None)) -> np.ndarray: ...
    def jacobian(self, theta: np.ndarray, rows: Rows = slice(None)) -> np.ndarray: ...
    def jacobian_at(self, theta: np.ndarray, pc: np.ndarray) -> np.ndarray: ...
    def base_blocks(self) -> np.ndarray: ...


class Linearisation(LinearModel, Protocol):
    """What the statistics use of a model's linearisation at its estimate, and nothing
    more: both parametrizations (:class:`~coordfit.engine.solvers.gauss_newton.
    SimilarityParametrization`, :class:`~coordfit.engine.solvers.affine.AffineParametrization`)
    provide it, so :mod:`coordfit.engine.stats` needs no solver's internals."""

    mu_p: np.ndarray        # the centroid of the source points
    @property
    def base(self) -> Transform: ...  # the estimate linearised about (theta = 0)
    extent: float           # the largest centred coordinate (the lever arm of an angle)

    def transform(self, theta: np.ndarray) -> Transform: ...
    def point_jacobian(self, X: np.ndarray) -> np.ndarray: ...
    def take_jacobian_at(self, pc: np.ndarray) -> None: ...
    def step_effect(self, step: np.ndarray) -> float: ...  # a step's largest point motion
    def step_limits(self) -> tuple[float, float]: ...  # a negligible step, the rounding


def point_blocks(n: int) -> Iterator[slice]:
    """Slices of at most :data:`CHUNK` points covering ``range(n)``."""
    return (slice(i, min(i + CHUNK, n)) for i in range(0, n, CHUNK))


class PointDerivatives:
    """Derivatives of transformed points for a parametrization whose residuals are
    ``v = q_c - T_c(p_c)`` in centred coordinates: ``T(x) = mu_q + T_c(x - mu_p)``, so
    ``d T(x) / d theta = -J(x - mu_p)`` with :meth:`jacobian_at` (``J`` at the base)."""

    n_params: int
    pc: np.ndarray
    mu_p: np.ndarray
    _base_blocks: np.ndarray | None = None
    _jacobian_pc: np.ndarray | None = None

    def jacobian_at(self, theta: np.ndarray, pc: np.ndarray) -> np.ndarray:
        raise NotImplementedError  # each parametrization's own

    @property
    def jacobian_pc(self) -> np.ndarray:
        """The centred source points at which the Jacobian is taken: the points themselves,
        or the corrected ones of a Gauss-Helmert estimate (:meth:`take_jacobian_at`)."""
        return self.pc if self._jacobian_pc is None else self._jacobian_pc

    def take_jacobian_at(self, pc: np.ndarray) -> None:
        """Take the Jacobian (``jacobian``, the statistics) at the centred points ``pc``."""
        self._jacobian_pc = np.asarray(pc, dtype=float)

    def base_blocks(self) -> np.ndarray:
        """The Jacobian's coefficient blocks at the base (:func:`affine_blocks` at
        ``theta = 0``), formed once: every statistic is taken there."""
        if self._base_blocks is None:
            self._base_blocks = affine_blocks(self, np.zeros(self.n_params))
        return self._base_blocks

    def point_jacobian(self, X: np.ndarray) -> np.ndarray:
        """``d T(x) / d theta`` at the base for points ``X``, shape (n, 3, n_params);
        coordinates a plane model passes through (helmert2d heights) have zero rows."""
        X = np.asarray(X, dtype=float)
        G = self.base_blocks()  # J(x) = G_0 + sum_j x_j G_j (affine in the centred point)
        _, dims, u = G.shape
        J = -(G[0] + ((X - self.mu_p) @ G[1:].reshape(3, dims * u)).reshape(len(X), dims, u))
        if J.shape[1] < 3:
            J = np.concatenate([J, np.zeros((len(X), 3 - J.shape[1], J.shape[2]))], axis=1)
        return J

    def translation_jacobian(self) -> np.ndarray:
        """``d t / d theta`` (3, n_params), analytic: ``t = T(0)``. Far from the origin
        the rotation and scale carry the lever arm exactly, as finite differences do not."""
        return self.point_jacobian(np.zeros((1, 3)))[0]


_ORIGIN_AND_UNITS = np.vstack([np.zeros(3), np.eye(3)])
_ORIGIN_AND_UNITS.flags.writeable = False


def affine_blocks(param: LinearModel | PointDerivatives, theta: np.ndarray) -> np.ndarray:
    """The Jacobian's coefficient blocks: ``J_k = G_0 + sum_j p_kj G_j`` for the centred
    source point ``p_k`` (every model here is affine in it), shape (4, dims, u)."""
    J = param.jacobian_at(theta, _ORIGIN_AND_UNITS)
    return np.concatenate([J[:1], J[1:] - J[:1]])


def moment_normal_matrix(param: LinearModel, theta: np.ndarray, weights: np.ndarray | None,
                         blocks: np.ndarray | None = None) -> np.ndarray:
    """``N = J^T P J`` from the weighted moments of the centred source points.

    With ``J_k = sum_f phi_kf G_f`` (``phi_k = (1, p_k)``, see :func:`affine_blocks`),
    ``N = sum_i sum_fg M^i_fg G_f[i]^T G_g[i]`` where ``M^i = sum_k w_ki phi_k phi_k^T``
    is a 4x4 moment matrix per axis: one pass over the points, no Jacobian formed.
    ``blocks`` are the ``G_f`` when the caller has them already.

    Examples
    --------
    >>> import numpy as np
    >>> from coordfit.engine.solvers.affine import AffineParametrization, solve_affine
    >>> rng = np.random.default_rng(1)
    >>> P = rng.normal(size=(20, 3)); Q = P + rng.normal(scale=0.01, size=(20, 3))
    >>> param = AffineParametrization(P, Q, None, solve_affine(P, Q, None))
    >>> N_dense, _, _ = dense_normal_equations(param, np.zeros(12), None)
    >>> bool(np.allclose(moment_normal_matrix(param, np.zeros(12), None), N_dense))
    True
    """
    G = affine_blocks(param, theta) if blocks is None else blocks
    dims = G.shape[1]
    pc = param.jacobian_pc
    def moments(w):
        # sum_k w_k phi_k phi_k^T, with phi_k = (1, p_k)
        wp = pc if w is None else pc * w[:, None]
        M = np.empty((4, 4))
        ones = np.ones(len(pc))
        M[0, 0] = len(pc) if w is None else ones @ w
        M[0, 1:] = M[1:, 0] = ones @ wp
        M[1:, 1:] = wp.T @ pc
        return M

    if weights is not None and np.ndim(weights) == 3:
        # block weights W_k (k, d, d): moments sum_k phi_kf phi_kg W_k
        phi = np.column_stack([np.ones(len(pc)), pc])
        Mb = np.einsum("kf,kg,kij->fgij", phi, phi, weights)
        return np.einsum("fiu,fgij,gjv->uv", G, Mb, G)
    if weights is None or np.ndim(weights) == 1:
        M = moments(weights)
        u = G.shape[2]
        MG = np.dot(M, G.reshape(4, -1))  # sum_g M_fg G_g (np.tensordot's product)
        return G.reshape(-1, u).T @ MG.reshape(-1, u)
    Ms = np.stack([moments(weights[:, i]) for i in range(dims)])
    return np.einsum("ifg,fiu,giv->uv", Ms, G, G)


def dense_normal_equations(param: LinearModel, theta: np.ndarray, weights: np.ndarray | None
                           ) -> tuple[np.ndarray, np.ndarray, float]:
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
