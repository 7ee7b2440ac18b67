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

    Everything per point comes from the point's own ``d x d`` block of
    ``J Qxx Jᵀ`` (see :func:`_hat_blocks`), in chunks of points: no ``m x m``
    matrix is ever formed. The per-coordinate arrays are stored axis by axis
    (Fortran order), so each axis is one contiguous pass.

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
    hat_blocks = _hat_blocks(jacobian_pc, G, Qxx, dims)
    for rows in point_blocks(n):
        if blocks:
            _block_statistics(hat_blocks(rows), rows, v[rows], own[rows], sigma0, scale0,  # type: ignore[index]  # blocks: given
                              lambda0, out, quad, None if factor is None else factor[rows])
            continue
        wr = w.T if len(w) == 1 else np.ascontiguousarray(w[rows].T)
        if tests_only:
            _point_tests(hat_blocks(rows), rows, np.ascontiguousarray(v[rows].T), wr, out,
                         quad)
            continue
        _point_statistics(hat_blocks(rows), rows, np.ascontiguousarray(v[rows].T), wr,
                          sigma0, scale0, lambda0, out, quad)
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


_COEFFICIENTS = {d: _coefficient_index(d) for d in _UPPER}


def _hat_blocks(jacobian_pc, G, Qxx, dims):
    """A function giving the upper triangles of ``H_k = J_k Qxx J_kᵀ`` for a slice of
    points, shape (d(d+1)/2, k): entry ``e`` of every point is one contiguous row.

    The Jacobian of every model here is affine in the point's centred source
    coordinates, ``J_k = G_0 + Σ_j p_kj G_j`` (``G``, see
    :func:`~coordfit.engine.solvers.normal.affine_blocks`), so ``H_k`` is a quadratic form in
    ``(1, p_k)`` whose ten coefficient blocks ``G_f Qxx G_gᵀ`` are computed once;
    each point then costs two small matrix products.
    """
    if not len(Qxx):
        entries = len(_UPPER[dims])
        return lambda rows: np.zeros((entries, len(jacobian_pc[rows])))
    stacked = G.reshape(4 * dims, -1)                       # the blocks' rows, stacked
    S = (stacked @ Qxx @ stacked.T).reshape(-1)             # K_fg = G_f Q G_gᵀ, flat
    same, swapped, off_diagonal = _COEFFICIENTS[dims]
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


def _point_statistics(H, rows, v, w, sigma0, scale0, lambda0, out, quad):
    """The per-point statistics of the points ``rows`` from the upper triangles ``H``
    of their blocks ``H_k``: ``Q_vv,k = P_k⁻¹ - H_k``, then the tests and reliability.
    ``v`` and ``w`` are axis by axis, (dims, k) (``w`` may be (dims, 1))."""
    qvv = _point_tests(H, rows, v, w, out, quad)
    r = out["redundancy"][:, rows]
    with np.errstate(invalid="ignore", divide="ignore"):
        testable = qvv > 1e-10 / w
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
    Q = -H
    Q[diagonal] = qvv
    quad[rows] = _quadratic_inverse(Q, v)
    return qvv


def _block_statistics(H, rows, v, W, sigma0, scale0, lambda0, out, quad, factor=None):
    """The per-point statistics with a full weight matrix ``W_k`` (k, d, d) per point
    (correlated coordinates; ``v`` is (k, d)): ``Q_vv,k = W_k⁻¹ - H_k``, redundancy
    ``diag(Q_vv,k W_k)``, Baarda's ``w_i = (W v)_i / (σ0 sqrt((W Q_vv W)_ii))`` and the
    minimal detectable bias ``σ0 sqrt(λ0 / (W Q_vv W)_ii)``, which are the per-coordinate
    formulas of :func:`_point_statistics` for a diagonal ``W``.

    With robust factors ``f_k`` the estimate used the weights ``f_k W_k`` (``H_k`` is
    its), and each point is tested at its own weight ``W_k`` with the others at theirs:
    with ``C = W_k⁻¹`` and ``G = C - f_k H_k`` the point's prediction residual is
    ``d = C G⁻¹ v`` with covariance ``C + C G⁻¹ H_k`` (no point's own weight enters its
    prediction), which gives the ``v`` and ``Q_vv`` the tests above take. For ``f_k = 1``
    it is the same adjustment; a test statistic is never negative."""
    dims = v.shape[1]
    upper = _UPPER[dims]
    Hf = np.empty((len(v), dims, dims))
    for e, (i, j) in enumerate(upper):
        Hf[:, i, j] = Hf[:, j, i] = H[e]
    C = np.linalg.inv(W)
    if factor is None:
        qvv = C - Hf
    else:
        G = C - factor[:, None, None] * Hf
        regular = _regular(G)  # G singular: the point is fully determined, untestable
        G[~regular] = C[~regular]
        CG = C @ np.linalg.inv(G)
        d = np.einsum("kij,kj->ki", CG, v)
        cov = C + CG @ Hf
        qvv = C @ np.linalg.solve(cov, C)
        qvv = 0.5 * (qvv + qvv.transpose(0, 2, 1))
        v = np.einsum("kij,kjl,kl->ki", qvv, W, d)
        qvv[~regular] = 0.0
    wq = W @ qvv
    pqp = np.einsum("kii->ki", wq @ W)
    wv = np.einsum("kij,kj->ki", W, v)
    with np.errstate(invalid="ignore", divide="ignore"):
        testable = pqp > 1e-10 * np.einsum("kii->ki", W)
        root = np.sqrt(np.where(testable, pqp, 1.0))
        out["redundancy"][:, rows] = np.einsum("kii->ki", wq).T
        out["standardized"][:, rows] = np.where(testable, wv / (sigma0 * root), np.nan).T
        if out["w"] is not out["standardized"]:
            out["w"][:, rows] = np.where(testable, wv / (scale0 * root), np.nan).T
        out["mdb"][:, rows] = np.where(testable, scale0 * np.sqrt(lambda0) / root, np.nan).T
    i, j = np.array(upper).T
    q = _quadratic_inverse(qvv[:, i, j].T, np.ascontiguousarray(v.T))
    quad[rows] = np.where(q >= 0, q, np.nan)  # below 0 only by rounding of a singular block


def _regular(G: np.ndarray) -> np.ndarray:
    """Which symmetric blocks (k, d, d) are well conditioned enough to invert."""
    with np.errstate(invalid="ignore"):
        eig = np.linalg.eigvalsh(G)
        return np.isfinite(eig).all(axis=1) & (eig[:, 0] > 1e-10 * np.abs(eig[:, -1]))


def _quadratic_inverse(Q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``v_kᵀ Q_k⁻¹ v_k`` for stacks of symmetric 1x1, 2x2 or 3x3 blocks given by their upper
    entries ``Q`` (entries, k), row by row as :data:`_UPPER`, and ``v`` (dims, k), by the
    adjugate (vectorised); NaN where a block is (nearly) singular, i.e. the point is
    uncontrolled."""
    if len(v) == 1:  # one observation per point (a vertical adjustment)
        det = Q[0]
        num = v[0] * v[0]
        scale = np.abs(det)
    elif len(v) == 2:
        a, b, d = Q
        x, y = v
        det = a * d - b * b
        num = d * x * x - 2 * b * x * y + a * y * y
        scale = a * d
    else:
        a, b, c, d, e, f = Q
        A, B, C = d * f - e * e, c * e - b * f, b * e - c * d
        D, E, F = a * f - c * c, b * c - a * e, a * d - b * b
        det = a * A + b * B + c * C
        x, y, z = v
        num = (A * x * x + D * y * y + F * z * z
               + 2 * (B * x * y + C * x * z + E * y * z))
        scale = a * d * f
    with np.errstate(invalid="ignore", divide="ignore"):
        ok = det > 1e-9 * np.abs(scale)
        return np.where(ok, num / np.where(ok, det, 1.0), np.nan)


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
