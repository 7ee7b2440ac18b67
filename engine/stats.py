"""Adjustment statistics: sigma0, covariance, parameter standard deviations, and per
point the redundancy numbers, standardized residuals, Baarda's w or Pope's tau, the
point test statistic and the minimal detectable biases.

Every result is linearised at its estimate with the rigorous model (see
:mod:`coordfit.engine.solvers.gauss_newton`), whatever solver produced it:
``N = J^T P J``, ``Q_xx = N^-1``, ``sigma0^2 = v^T P v / (m - u)`` with
``m = 3n`` observations (``2n`` for helmert2d) and ``u`` free parameters,
``Q_vv = P^-1 - J Q_xx J^T``, and the standardized residual of each
coordinate ``v_i / (sigma0 sqrt(Q_vv,ii))``. Which points are possible outliers
is decided by data snooping's point tests (the B-method's critical values, see
:mod:`coordfit.engine.statistical_tests`), not by a threshold on these numbers; a point is never
removed.

Examples
--------
>>> observation_weights(np.array([1.0, 4.0]), 2, 3).tolist()
[[1.0, 1.0, 1.0], [4.0, 4.0, 4.0]]
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal, overload

import numpy as np

from .solvers.gauss_newton import equilibrated_inverse
from .solvers.normal import Linearisation, LinearModel, moment_normal_matrix, point_blocks

if TYPE_CHECKING:
    from .transform import Transform

ValuesOf = Callable[["Transform"], dict[str, float]]  # a transform's reported values


@dataclass
class Adjustment:
    """Statistics of a linearised least-squares estimate.

    Attributes
    ----------
    dof : int
        Redundancy ``m - u``.
    sigma0 : float
        A posteriori standard deviation of unit weight (NaN when ``dof == 0``).
    cov : ndarray, shape (u, u)
        Covariance of the internal parameters, ``sigma0_hat^2 Q_xx``.
    standardized : ndarray, shape (n, dims)
        Standardized residuals ``v / (sigma0_hat sqrt(Q_vv,ii))`` (NaN where not testable).
    vtpv : float
        ``vᵀPv``.
    redundancy : ndarray, shape (n, dims)
        Redundancy numbers ``r_i = p_i Q_vv,ii``; they sum to ``dof``.
    w : ndarray, shape (n, dims)
        Baarda's w (a-priori sigma0) or Pope's tau (estimated sigma0) per coordinate.
    point_statistic : ndarray, shape (n,)
        ``v_kᵀ Q_vv,k⁻¹ v_k / (d sigma0²)`` per point (NaN where its block is singular).
    mdb : ndarray, shape (n, dims)
        Minimal detectable bias per coordinate, ``sigma_i sqrt(lambda0 / r_i)``.
    residuals : ndarray, shape (n, dims)
        ``v`` in the centred frame of the linearisation (exact for far-off coordinates).
    """

    dof: int
    sigma0: float
    cov: np.ndarray
    standardized: np.ndarray | None  # None, as w and mdb, in a round that only tests
    qxx: np.ndarray
    redundancy: np.ndarray
    point_statistic: np.ndarray
    residuals: np.ndarray
    vtpv: float = float("nan")
    w: np.ndarray | None = None
    mdb: np.ndarray | None = None
    sigma0_apriori: float | None = None


def adjust(param: LinearModel, weights: np.ndarray | None, *, sigma0_apriori: float | None = None,
           lambda0: float = 17.07, factor: np.ndarray | None = None) -> Adjustment:
    """Statistics of ``param`` at ``theta = 0`` (its base estimate).

    Everything per point comes from the point's own ``d x d`` block of ``J Qxx Jᵀ`` (see
    :func:`_hat_blocks` and :func:`_block_statistics`), in chunks of points: no ``m x m``
    matrix is ever formed. The per-coordinate arrays are stored axis by axis (Fortran
    order), so each axis is one contiguous pass.

    ``weights`` are one per point (n,), per coordinate (n, d) or a d x d matrix per
    point (n, d, d). With robust weight factors ``factor`` (n,) the estimate, sigma0 and
    the covariance are those of the weights times the factors, and each point is
    tested at its own weight with the others at theirs (see :func:`_block_statistics`).
    """
    theta = np.zeros(param.n_params)
    v = param.residuals(theta)
    n, dims = v.shape
    u = param.n_params
    own = weights
    if factor is not None:  # the robust factors scale each point's weight block
        own = weight_blocks(weights, n, dims)
        weights = own * np.asarray(factor, dtype=float)[:, None, None]
    G = param.base_blocks() if u else None  # the Jacobian's blocks, used twice
    Qxx = (equilibrated_inverse(moment_normal_matrix(param, theta, weights, G)) if u
           else np.zeros((0, 0)))
    return statistics_of(v, param.jacobian_pc, G, Qxx, weights, own, u,
                         sigma0_apriori=sigma0_apriori, lambda0=lambda0, factor=factor)


def statistics_of(v: np.ndarray, jacobian_pc: np.ndarray, G: np.ndarray | None,
                  Qxx: np.ndarray, weights: np.ndarray | None, own: np.ndarray | None, u: int,
                  *, sigma0_apriori: float | None = None, lambda0: float = 17.07,
                  factor: np.ndarray | None = None, tests_only: bool = False) -> Adjustment:
    """The statistics of a linearised least-squares solution given by its residuals ``v``
    (n, dims), its cofactor matrix ``Qxx`` and the Jacobian ``J_k = G_0 + Σ_j p_kj G_j``
    at the points ``jacobian_pc`` (n, 3): what :func:`adjust` computes once it has them,
    and what the elimination of a point (:mod:`coordfit.engine.downdate`) updates.

    ``Qxx`` gives the parameters' covariance; the points' blocks of ``J Qxx Jᵀ`` are taken
    from the Jacobian and the weights themselves (:func:`_design_basis`), which is the same
    ``Qxx`` but keeps the design's condition to rounding rather than its square.

    ``weights`` are those of the estimate (with robust factors included), ``own`` the
    points' own (they differ only with ``factor``). ``tests_only``: only what a snooping
    round needs, the point tests and the redundancy numbers (the standardized residuals,
    w and the minimal detectable biases are None), for weights per point or per axis
    (block weights get every statistic)."""
    n, dims = v.shape
    blocks = weights is not None and np.ndim(weights) == 3  # a d x d weight matrix per point
    w = observation_weights(weights, n, dims)
    dof = n * dims - u
    if blocks:
        vtpv = float(np.einsum("ki,kij,kj->", v, weights, v))  # type: ignore[arg-type]  # blocks: given
    else:
        vtpv = float(np.einsum("ij,ij->", v, v) if weights is None else np.sum(w * v * v))
    sigma0 = float(np.sqrt(vtpv / dof)) if dof > 0 else float("nan")
    scale0 = sigma0_apriori if sigma0_apriori is not None else sigma0
    # parameters are reported with the a-posteriori sigma0 (their real scatter); the tests
    # and the minimal detectable biases use the a-priori one when it is known
    cov = Qxx * (sigma0 ** 2 if dof > 0 else np.nan)
    tests_only = tests_only and not blocks
    out = {k: np.empty((dims, n)) for k in (
        ("redundancy",) if tests_only else ("standardized", "redundancy", "mdb"))}
    # without an a-priori sigma0 Pope's tau is the standardized residual itself
    if not tests_only:
        out["w"] = out["standardized"] if scale0 == sigma0 else np.empty((dims, n))
    quad = np.empty(n)
    T = _design_basis(jacobian_pc, G, weights) if u else None
    if blocks:
        for rows in point_blocks(n):
            B = None if T is None else _point_jacobians(jacobian_pc[rows], G) @ T  # type: ignore[arg-type]  # G: given with u
            _block_statistics(B, rows, v[rows], own[rows], sigma0, scale0,  # type: ignore[index]  # blocks: given
                              lambda0, out, quad, None if factor is None else factor[rows])
    else:
        hat_blocks = _hat_blocks(jacobian_pc, G, T, dims)
        for rows in point_blocks(n):
            wr = w.T if len(w) == 1 else np.ascontiguousarray(w[rows].T)
            vr = np.ascontiguousarray(v[rows].T)
            if tests_only:
                _point_tests(hat_blocks(rows), rows, vr, wr, out, quad)
            else:
                _point_statistics(hat_blocks(rows), rows, vr, wr, sigma0, scale0, lambda0,
                                  out, quad)
    if sigma0_apriori is not None:
        point = quad / (dims * sigma0_apriori ** 2)               # ~ F(d, inf)
    elif dof > dims:
        with np.errstate(invalid="ignore", divide="ignore"):
            point = (quad / dims) / ((vtpv - quad) / (dof - dims))  # ~ F(d, dof - d)
    else:
        point = np.full(n, np.nan)
    def axes(key):
        return out[key].T if key in out else None

    return Adjustment(dof=dof, sigma0=sigma0, cov=cov, standardized=axes("standardized"),
                      vtpv=vtpv, qxx=Qxx, redundancy=axes("redundancy"), w=axes("w"),
                      point_statistic=point, mdb=axes("mdb"), sigma0_apriori=sigma0_apriori,
                      residuals=v)


UNCONTROLLED_REDUNDANCY = 0.1  # a point's redundancy below this checks almost nothing
# A coordinate, or a direction of a point, with less redundancy than this is not tested
# (its statistics are NaN): the point is fully determined there, and what is left of
# Q_vv is rounding.
TESTABLE = 1e-10


def point_redundancy(redundancy: np.ndarray) -> np.ndarray:
    """Redundancy of each point: the sum over its coordinates (n,), NaN counted as 0."""
    return np.where(np.isnan(redundancy), 0.0, redundancy).sum(axis=1)  # np.nansum's sum


def observation_weights(weights: np.ndarray | None, n: int, dims: int) -> np.ndarray:
    """Weights per observation, shape (n, dims), from one per point or one per axis (the
    diagonal of block weights); without weights a single row of ones (1, dims) that
    broadcasts."""
    if weights is None:
        return np.ones((1, dims))
    w = np.asarray(weights, dtype=float)
    if w.ndim == 3:
        return np.einsum("kii->ki", w)[:, :dims]
    return np.repeat(w[:, None], dims, axis=1) if w.ndim == 1 else w[:, :dims]


def weight_blocks(weights: np.ndarray | None, n: int, dims: int) -> np.ndarray:
    """Weights as a d x d matrix per point (n, d, d), from any layout (None: identity).

    Examples
    --------
    >>> weight_blocks(np.array([[1.0, 2.0, 4.0]]), 1, 2)[0].tolist()
    [[1.0, 0.0], [0.0, 2.0]]
    """
    if weights is not None and np.ndim(weights) == 3:
        return np.asarray(weights, dtype=float)[:, :dims, :dims]
    w = np.broadcast_to(observation_weights(weights, n, dims), (n, dims))
    out = np.zeros((n, dims, dims))
    out[:, np.arange(dims), np.arange(dims)] = w
    return out


# the upper triangle of a symmetric d x d block, row by row
_UPPER = {1: ((0, 0),), 2: ((0, 0), (0, 1), (1, 1)),
          3: ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))}
# the positions of the diagonal entries among them
_DIAGONAL = {d: np.array([upper.index((i, i)) for i in range(d)]) for d, upper in _UPPER.items()}
# the rows and the columns of the upper entries
_UPPER_INDEX = {d: np.array(upper).T for d, upper in _UPPER.items()}
# products phi_f phi_g of phi = (1, p): the constant, the linear, then the quadratic terms
_PAIRS = tuple((f, g) for f in range(4) for g in range(f, 4))
_PAIR_INDEX = np.array(_PAIRS).T
# the quadratic terms' factors p_(f-1) p_(g-1)
_QUADRATIC_FACTORS = np.array(_PAIRS[4:]).T - 1


def _coefficient_index(dims: int) -> tuple:
    """Where the coefficient of pair ``(f, g)`` for upper entry ``(i, j)`` lies in the flat
    ``(4 d) x (4 d)`` matrix ``S = G Qxx Gᵀ`` of the stacked blocks (``K_fg = G_f Qxx
    G_gᵀ`` is its block ``(f, g)``): ``K_fg[i, j]``, ``K_gf[i, j]`` and whether ``f != g``,
    each (entries, pairs)."""
    f, g = _PAIR_INDEX
    i, j = np.array(_UPPER[dims]).T[:, :, None]
    size = 4 * dims
    return ((f * dims + i) * size + g * dims + j, (g * dims + i) * size + f * dims + j,
            np.broadcast_to(f != g, (len(_UPPER[dims]), len(f))))


def _hat_blocks(jacobian_pc, G, T, dims):
    """A function giving the upper triangles of ``H_k = J_k Qxx J_kᵀ`` for a slice of
    points, shape (d(d+1)/2, k): entry ``e`` of every point is one contiguous row.

    The Jacobian of every model here is affine in the point's centred source
    coordinates, ``J_k = G_0 + Σ_j p_kj G_j`` (``G``, see
    :func:`~coordfit.engine.solvers.normal.affine_blocks`), so ``H_k`` is a quadratic form in
    ``(1, p_k)`` whose ten coefficient blocks ``(G_f T) (G_g T)ᵀ`` are computed once, with
    ``Qxx = T Tᵀ`` from :func:`_design_basis` (None: no parameters); each point then costs
    two small matrix products.
    """
    if T is None:
        entries = len(_UPPER[dims])
        return lambda rows: np.zeros((entries, len(jacobian_pc[rows])))
    stacked = G.reshape(4 * dims, -1) @ T                   # the blocks' rows, times T
    S = (stacked @ stacked.T).reshape(-1)                   # K_fg = G_f Q G_gᵀ, flat
    same, swapped, off_diagonal = _coefficient_index(dims)  # microseconds: not kept
    C = S[same] + np.where(off_diagonal, S[swapped], 0.0)   # (entries, pairs)
    constant, linear, quadratic = C[:, :1], C[:, 1:4], C[:, 4:]
    first, second = _QUADRATIC_FACTORS

    def blocks(rows):
        p = np.ascontiguousarray(jacobian_pc[rows].T)  # (3, k)
        H = quadratic @ (p[first] * p[second])
        H += linear @ p
        H += constant
        return H
    return blocks


def _design_basis(jacobian_pc, G, weights) -> np.ndarray:
    """``T`` (u, r) with ``T Tᵀ = Qxx`` and orthonormal columns ``Ã T``, ``Ã`` the Jacobian
    with each point's rows whitened by its weights (``Lᵀ J_k`` for ``W_k = L Lᵀ``), as the
    R factor of a QR of ``Ã`` gives it: ``H_k = J_k T Tᵀ J_kᵀ`` is then the point's block of
    the projection ``Ã (ÃᵀÃ)⁻¹ Ãᵀ``.

    ``Qxx`` from the normal equations keeps the statistics to the square of the design's
    condition: a translation held far from the origin, whose rotation columns carry the
    centroid's distance, makes that 1e9 at UTM coordinates. Here ``T₀`` from ``N = ÃᵀÃ``
    makes ``Ã T₀`` orthonormal to that rounding, and the normal matrix of ``Ã T₀``, the
    unit matrix to it, gives the correction, with the rounding of ``Ã T₀`` alone (Cholesky
    QR twice). Both normal matrices come from the moments of the points (per point from
    their whitened Jacobians, for block weights: their moments would take the
    ill-conditioned ``W_k`` in its weakly weighted directions). The directions of a
    rank-deficient design, below 1e-14 of the largest eigenvalue of the equilibrated
    ``N``, are left out, as :func:`~coordfit.engine.solvers.gauss_newton.equilibrated_inverse`
    cuts them."""
    T = _inverse_root(_normal_matrix(jacobian_pc, G, weights))
    if weights is None or np.ndim(weights) < 3:
        return T @ _inverse_root(_normal_matrix(jacobian_pc, G @ T, weights))
    r = T.shape[1]
    N = np.zeros((r, r))
    for rows in point_blocks(len(jacobian_pc)):
        A = _whitened(_point_jacobians(jacobian_pc[rows], G), weights, rows) @ T
        A = A.reshape(-1, r)
        N += A.T @ A
    return T @ _inverse_root(N)


def _normal_matrix(pc, G, weights) -> np.ndarray:
    """``Σ_k J_kᵀ W_k J_k`` for the Jacobians ``J_k = G_0 + Σ_j p_kj G_j`` at the points
    ``pc``, from the weighted moments of ``(1, p_k)`` (see
    :func:`~coordfit.engine.solvers.normal.moment_normal_matrix`), for any blocks ``G``."""
    phi = np.column_stack([np.ones(len(pc)), pc])  # (n, 4)
    dims = G.shape[1]
    if weights is not None and np.ndim(weights) == 3:
        Mb = np.einsum("kf,kg,kij->fgij", phi, phi, np.asarray(weights)[:, :dims, :dims])
        return np.einsum("fiu,fgij,gjv->uv", G, Mb, G)
    w = np.broadcast_to(observation_weights(weights, len(pc), dims), (len(pc), dims))
    M = np.stack([(phi * w[:, i:i + 1]).T @ phi for i in range(dims)])  # (d, 4, 4)
    return np.einsum("ifg,fiu,giv->uv", M, G, G)


def _inverse_root(N: np.ndarray) -> np.ndarray:
    """``T`` (u, r) with ``Tᵀ N T = I`` and ``T Tᵀ`` the (pseudo-)inverse of the symmetric
    ``N``, over the eigenvectors of the equilibrated ``N`` above 1e-14 of the largest."""
    d = np.sqrt(np.abs(np.diag(N)))
    d[d == 0] = 1.0
    lam, U = np.linalg.eigh(N / np.outer(d, d))
    keep = lam > 1e-14 * lam[-1] if len(lam) else np.zeros(0, dtype=bool)
    return (U[:, keep] / np.sqrt(lam[keep])) / d[:, None]


def _whitened(J: np.ndarray, weights: np.ndarray | None, rows: slice) -> np.ndarray:
    """The Jacobians ``J`` (k, d, u) of the points ``rows`` times the roots of their
    weights (any layout of :func:`adjust`): ``Lᵀ J_k`` for blocks ``W_k = L Lᵀ``."""
    if weights is None:
        return J
    w = np.asarray(weights, dtype=float)[rows]
    dims = J.shape[1]
    if w.ndim == 3:
        return np.einsum("kji,kju->kiu", _weight_factors(w[:, :dims, :dims]), J)
    root = np.sqrt(w[:, :dims] if w.ndim == 2 else w[:, None])
    return J * root[:, :, None]


def _point_statistics(H, rows, v, w, sigma0, scale0, lambda0, out, quad):
    """The per-point statistics of the points ``rows`` from the upper triangles ``H``
    of their blocks ``H_k``: ``Q_vv,k = P_k⁻¹ - H_k``, then the tests and reliability.
    ``v`` and ``w`` are axis by axis, (dims, k) (``w`` may be (dims, 1))."""
    qvv = _point_tests(H, rows, v, w, out, quad)
    r = out["redundancy"][:, rows]
    with np.errstate(invalid="ignore", divide="ignore"):
        testable = qvv > TESTABLE / w
        if testable.all():  # the usual case: no masking needed
            u = v / np.sqrt(qvv)
            np.divide(u, sigma0, out=out["standardized"][:, rows])
            if out["w"] is not out["standardized"]:
                np.divide(u, scale0, out=out["w"][:, rows])
            mdb = out["mdb"][:, rows]
            np.multiply(w, r, out=mdb)
            np.divide(lambda0, mdb, out=mdb)
            np.sqrt(mdb, out=mdb)
            mdb *= scale0
        else:
            root = np.sqrt(np.where(testable, qvv, 1.0))
            out["standardized"][:, rows] = np.where(testable, v / (sigma0 * root), np.nan)
            out["w"][:, rows] = np.where(testable, v / (scale0 * root), np.nan)
            out["mdb"][:, rows] = np.where(testable, scale0 * np.sqrt(
                lambda0 / (w * np.where(testable, r, 1.0))), np.nan)


def _point_tests(H, rows, v, w, out, quad) -> np.ndarray:
    """The part of :func:`_point_statistics` a snooping round needs: the redundancy
    numbers (into ``out``) and ``v_kᵀ Q_vv,k⁻¹ v_k`` (into ``quad``); returns the
    diagonal of ``Q_vv`` (dims, k)."""
    dims = len(v)
    diagonal = _DIAGONAL[dims]
    qvv = 1.0 / w - H[diagonal]
    r = out["redundancy"][:, rows]
    np.minimum(np.maximum(w * qvv, 0.0, out=r), 1.0, out=r)  # np.clip, without its wrapper
    # the block whitened by the weights, P^1/2 Q_vv P^1/2, and P^1/2 v
    root = np.sqrt(w)
    i, j = _UPPER_INDEX[dims]
    R = H * -(root[i] * root[j])
    R[diagonal] = w * qvv
    quad[rows] = _quadratic_inverse(R, root * v)
    return qvv


def _point_jacobians(pc: np.ndarray, G: np.ndarray) -> np.ndarray:
    """The Jacobians ``J_k = G_0 + Σ_j p_kj G_j`` (k, d, u) at the centred points ``pc``
    (k, 3), from the blocks ``G`` (see :func:`_hat_blocks`)."""
    _, dims, u = G.shape
    return G[0] + (pc @ G[1:].reshape(3, dims * u)).reshape(len(pc), dims, u)


def _block_statistics(JT, rows, v, W, sigma0, scale0, lambda0, out, quad, factor=None):
    """The per-point statistics with a full weight matrix ``W_k`` (k, d, d) per point
    (correlated coordinates; ``v`` is (k, d), ``JT`` the points' Jacobians times ``T`` of
    :func:`_design_basis` (k, d, u), None without parameters): ``Q_vv,k = W_k⁻¹ - H_k``
    with ``H_k = J_k Qxx J_kᵀ = (J_k T) (J_k T)ᵀ``, redundancy
    ``diag(Q_vv,k W_k)``, Baarda's ``w_i = (W v)_i / (σ0 sqrt((W Q_vv W)_ii))`` and the
    minimal detectable bias ``σ0 sqrt(λ0 / (W Q_vv W)_ii)``, which are the per-coordinate
    formulas of :func:`_point_statistics` for a diagonal ``W``.

    Everything is taken in the point's whitened coordinates, ``W_k = L Lᵀ``: ``Lᵀ Q_vv,k L
    = I - K`` with ``K = (Lᵀ J_k T) (Lᵀ J_k T)ᵀ``, whose eigenvalues are the redundancy of
    the point's directions, so ``W Q_vv W = L (I - K) Lᵀ``, ``Q_vv W = L⁻ᵀ (I - K) Lᵀ`` and
    ``vᵀ Q_vv⁻¹ v = (Lᵀ v)ᵀ (I - K)⁻¹ (Lᵀ v)``. The difference ``W⁻¹ - H_k`` itself is never
    formed: with an ill-conditioned ``W_k`` it is dominated by the weakly weighted
    directions and keeps nothing of the strongly weighted ones.

    With robust factors ``f_k`` the estimate used the weights ``f_k W_k`` (``T`` is
    its), and each point is tested at its own weight ``W_k`` with the others at theirs:
    with ``C = W_k⁻¹`` and ``G = C - f_k H_k`` the point's prediction residual is
    ``d = C G⁻¹ v`` with covariance ``C + C G⁻¹ H_k`` (no point's own weight enters its
    prediction), which gives the residual ``v' = Q_vv W d`` and the ``Q_vv = C (C + C G⁻¹
    H_k)⁻¹ C`` the tests above take; whitened, ``Lᵀ v' = (I + (1 - f) K)⁻¹ Lᵀ v`` and
    ``Lᵀ Q_vv L = (I + (1 - f) K)⁻¹ (I - f K)``, which needs no ``G⁻¹``: a direction the
    point alone determines (``f K`` has the eigenvalue 1) has no redundancy and is masked
    as without factors, the point's other directions keep their tests. For ``f_k = 1`` it
    is the same adjustment; a test statistic is never negative."""
    k, dims = v.shape
    L = _weight_factors(W)
    eye = np.eye(dims)
    if JT is None:
        K = np.zeros((k, dims, dims))
    else:
        B = np.einsum("kji,kju->kiu", L, JT)  # Lᵀ J T, orthonormal columns over all points
        K = B @ B.transpose(0, 2, 1)
    vt = np.einsum("kji,kj->ki", L, v)  # Lᵀ v
    if factor is None:
        R = eye - K
    else:
        f = np.asarray(factor, dtype=float)[:, None, None]
        S = eye + (1.0 - f) * K
        G = eye - f * K
        R = np.linalg.solve(S, G)
        R = 0.5 * (R + R.transpose(0, 2, 1))
        vt = np.linalg.solve(S, vt[..., None])[..., 0]
    pqp = np.einsum("kij,kjl,kil->ki", L, R, L)  # diag(W Q_vv W)
    wv = np.einsum("kij,kj->ki", L, vt)  # W v
    with np.errstate(invalid="ignore", divide="ignore"):
        testable = pqp > TESTABLE * np.einsum("kii->ki", W)
        root = np.sqrt(np.where(testable, pqp, 1.0))
        out["redundancy"][:, rows] = np.einsum("kji,kjl,kil->ki", np.linalg.inv(L), R, L).T
        out["standardized"][:, rows] = np.where(testable, wv / (sigma0 * root), np.nan).T
        if out["w"] is not out["standardized"]:
            out["w"][:, rows] = np.where(testable, wv / (scale0 * root), np.nan).T
        out["mdb"][:, rows] = np.where(testable, scale0 * np.sqrt(lambda0) / root, np.nan).T
    i, j = _UPPER_INDEX[dims]
    quad[rows] = _quadratic_inverse(R[:, i, j].T, np.ascontiguousarray(vt.T))


def _weight_factors(W: np.ndarray) -> np.ndarray:
    """``L`` with ``W_k = L Lᵀ`` for symmetric blocks (k, d, d): the Cholesky factor, or,
    when rounding leaves a block not positive definite, its eigenvectors scaled by the
    roots of its eigenvalues (the smallest held at the rounding of the largest)."""
    W = 0.5 * (W + W.transpose(0, 2, 1))  # an inverse's rounding is not symmetric
    try:
        return np.linalg.cholesky(W)
    except np.linalg.LinAlgError:
        lam, U = np.linalg.eigh(W)
        floor = np.finfo(float).eps * np.abs(lam[:, -1:])
        return U * np.sqrt(np.maximum(lam, floor))[:, None, :]


def _quadratic_inverse(R: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``v_kᵀ R_k⁻¹ v_k`` for stacks of whitened symmetric 1x1, 2x2 or 3x3 blocks given by
    their upper entries ``R`` (entries, k), row by row as :data:`_UPPER`, and ``v`` (dims,
    k), solved by the blocks' ``L D Lᵀ`` factorisation (vectorised).

    A whitened block ``Lᵀ Q_vv,k L`` has the redundancy of the point's directions for its
    eigenvalues, one at most: where a pivot of ``D`` is not above :data:`TESTABLE` the
    point is uncontrolled in some direction, and the result is NaN. Every term of the sum
    ``Σ y_i² / D_i`` is positive, so the result is never negative."""
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        if len(v) == 1:  # one observation per point (a vertical adjustment)
            pivots, y = [R[0]], [v[0]]
        elif len(v) == 2:
            a, b, d = R
            x1, x2 = v
            l21 = b / a
            pivots, y = [a, d - l21 * b], [x1, x2 - l21 * x1]
        else:
            a, b, c, d, e, f = R
            x1, x2, x3 = v
            l21, l31 = b / a, c / a
            d2 = d - l21 * b
            l32 = (e - l21 * c) / d2
            y2 = x2 - l21 * x1
            pivots = [a, d2, f - l31 * c - l32 * l32 * d2]
            y = [x1, y2, x3 - l31 * x1 - l32 * y2]
        ok = np.logical_and.reduce([p > TESTABLE for p in pivots])
        num = sum(yi * yi / np.where(ok, p, 1.0) for yi, p in zip(y, pivots))
        return np.where(ok, num, np.nan)


@overload
def propagate(values_of: ValuesOf, param: Linearisation, cov: np.ndarray,
              angular: dict[str, float], *, full: Literal[False] = False,
              exact: dict[str, np.ndarray] | None = None, names: list[str] | None = None
              ) -> dict[str, float]: ...
@overload
def propagate(values_of: ValuesOf, param: Linearisation, cov: np.ndarray,
              angular: dict[str, float], *, full: Literal[True],
              exact: dict[str, np.ndarray] | None = None, names: list[str] | None = None
              ) -> tuple[dict[str, float], list[str], np.ndarray, np.ndarray]: ...
def propagate(values_of: ValuesOf, param: Linearisation, cov: np.ndarray,
              angular: dict[str, float], *, full: bool = False,
              exact: dict[str, np.ndarray] | None = None, names: list[str] | None = None
              ) -> dict[str, float] | tuple[dict[str, float], list[str], np.ndarray, np.ndarray]:
    """Standard deviations of derived values by linear propagation.

    Parameters
    ----------
    values_of : callable
        Maps a transform to a dict of named values.
    param : parametrization
        Supplies ``transform(theta)`` and ``n_params`` (and, when it has one,
        ``translation_jacobian()`` for exact translation derivatives).
    cov : ndarray
        Covariance of the internal parameters.
    angular : dict
        Value name -> full turn (360 for degrees, 1296000 for arc-seconds), so
        differences across the +-180 degree cut are wrapped.
    full : bool
        Also return the names, the full covariance matrix of the values and their
        Jacobian ``d value / d theta``.
    exact : dict, optional
        Value name -> its exact row ``d value / d theta``; only the other values are
        differentiated numerically.
    names : list of str, optional
        The names ``values_of`` gives (when the caller has them already).

    Returns
    -------
    dict
        Value name -> standard deviation (NaN where the covariance is unknown);
        with ``full``, ``(std, names, covariance, jacobian)``.
    """
    u = param.n_params
    if names is None:
        names = list(values_of(param.transform(np.zeros(u))).keys())
    if u == 0:
        std = {k: 0.0 for k in names}
        return (std, names, np.zeros((len(names), len(names))), np.zeros((len(names), 0))
                ) if full else std
    D = value_jacobian(values_of, param, names, angular, exact)
    C = D @ cov @ D.T
    var = np.diag(C)
    with np.errstate(invalid="ignore"):
        sd = np.where(np.isfinite(var), np.sqrt(np.maximum(var, 0.0)), np.nan)  # np.clip at 0
    std = dict(zip(names, sd.tolist()))
    return (std, names, C, D) if full else std


def value_jacobian(values_of: ValuesOf, param: Linearisation, names: Sequence[str],
                   angular: dict[str, float], exact: dict[str, np.ndarray] | None = None
                   ) -> np.ndarray:
    """``d value / d theta`` for the named values: the rows known exactly (``exact``,
    the translation's and the scale's), central differences for the rest."""
    u = param.n_params
    D = np.zeros((len(names), u))
    known = dict(exact or {})
    rows = getattr(param, "translation_jacobian", None)
    if rows is not None:
        known.update(zip(("tx", "ty", "tz"), rows()))
    scale_column: int | None | object = getattr(param, "scale_column", _ABSENT)
    if scale_column is not _ABSENT:
        # the scale (or none, when held) moves only the scale's values, and only they
        # depend on it
        for k, per_scale in SCALE_DERIVATIVES.items():
            known[k] = np.zeros(u)
            if isinstance(scale_column, int):
                known[k][scale_column] = per_scale
    else:
        scale_column = None
    unknown = [i for i, k in enumerate(names) if k not in known]
    for i, k in enumerate(names):
        if k in known:
            D[i] = known[k]
    if not unknown:
        return D
    only_translation = set(getattr(param, "translation_columns", ()))
    steps = _steps(param)
    for j in range(u):
        if j in only_translation or j == scale_column:
            continue
        e = np.zeros(u)
        e[j] = steps[j]
        hi = values_of(param.transform(e))
        lo = values_of(param.transform(-e))
        for i in unknown:
            k = names[i]
            diff = hi[k] - lo[k]
            turn = angular.get(k)
            if turn:
                diff = (diff + turn / 2) % turn - turn / 2
            D[i, j] = diff / (2 * steps[j])
    return D


_ABSENT = object()  # a parametrization without a scale column at all

# d value / d scale of the values a scale moves (the angles do not depend on it)
SCALE_DERIVATIVES = {"scale": 1.0, "ds_ppm": 1e6}


def _steps(param) -> np.ndarray:
    """Finite-difference steps: 1e-7 for angles, scale and matrix elements,
    1e-7 of the point spread for translations."""
    names = getattr(param, "internal_names", None)
    if names is None:
        return np.full(param.n_params, 1e-7)
    return np.array([1e-7 * max(param.extent, 1.0) if n.startswith("t") else 1e-7 for n in names])
