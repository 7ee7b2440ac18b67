"""Data snooping without refits: the elimination of a point from a Gauss-Markov adjustment.

An adjustment linearised at its estimate is the linear model ``v(θ) = v + J θ`` with
weights ``P``. Removing point ``k`` (its ``d`` rows ``J_k``, weight ``P_k``) is a rank-d
downdate of the normal matrix, so the adjustment without it follows from the one with it
in closed form (Koch, *Parameter Estimation and Hypothesis Testing in Linear Models*,
2nd ed., Springer 1999: estimation with observations removed, recursive estimation read
backwards; the same leave-one-out formulas as Cook and Weisberg, *Residuals and
Influence in Regression*, 1982). With ``Q_vv,k = P_k⁻¹ − J_k Q_xx J_kᵀ``:

* the step ``Δθ = Q_xx J_kᵀ Q_vv,k⁻¹ v_k`` and the residuals ``v' = v + J Δθ``,
* ``Q_xx' = Q_xx + Q_xx J_kᵀ Q_vv,k⁻¹ J_k Q_xx`` (Sherman-Morrison-Woodbury),
* ``vᵀPv' = vᵀPv − v_kᵀ Q_vv,k⁻¹ v_k``, the point's own ``Ω_k`` (Teunissen, *Testing
  Theory*, Delft 2006: the test statistic is the decrease of ``vᵀPv`` when the point is
  given its own bias), and ``dof' = dof − d``;

every test of the remaining points then comes from ``Q_xx'`` and ``v'`` by the per-point
formulas of :func:`coordfit.engine.stats.statistics_of`, as a refit's do (a round takes only the
point tests and redundancy numbers: the fit reports the other statistics of the first).

For a model linear in its parameters with fixed weights (translation, helmert2d, affine,
a similarity without rotation) this *is* the refit, to rounding. A rotation (and the
Gauss-Helmert weights and corrected points) makes the model nonlinear: the elimination
is then the refit's first Gauss-Newton step, taken at the old linearisation, followed
(with fixed weights) by one Gauss-Newton correction at the new estimate.
:func:`nonlinearity` measures how far that is from the refit, and the snooping loop
re-linearises (refits) when it exceeds :data:`RELINEARISE_TOLERANCE`.

Examples
--------
>>> import numpy as np
>>> from coordfit.engine.models import ModelSpec
>>> from coordfit.engine.solvers.affine import AffineParametrization, solve_affine
>>> from coordfit.engine.stats import adjust
>>> rng = np.random.default_rng(3)
>>> P = rng.uniform(-10, 10, (9, 3)); Q = P + rng.normal(0, 0.01, (9, 3))
>>> param = AffineParametrization(P, Q, None, solve_affine(P, Q, None))
>>> state = eliminate(start(param, None, adjust(param, None)), 4)
>>> keep = np.arange(9) != 4
>>> sub = AffineParametrization(P[keep], Q[keep], None, solve_affine(P[keep], Q[keep], None))
>>> bool(np.isclose(state.adjustment.sigma0, adjust(sub, None).sigma0, rtol=1e-12))
True
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from .solvers.normal import Linearisation, affine_blocks
from .stats import Adjustment, statistics_of

# A linearisation is kept while the elimination's statistics are those of a refit to
# about this relative size (see :func:`nonlinearity`); the tests compare rounds with
# refits at 1e-9.
RELINEARISE_TOLERANCE = 1e-10


@dataclass(frozen=True)
class Curvature:
    """How an adjustment moves with its estimate, which decides how an elimination follows
    it (:func:`eliminate`) and how far it may go (:func:`nonlinearity`).

    Attributes
    ----------
    linear : bool
        The Jacobian's column space and the weights are the same at every estimate: a
        model linear in its parameters (translation, helmert2d as ``[a -b; b a]``,
        affine, a similarity without rotation) with fixed weights. An elimination is then
        the refit itself.
    turns : bool
        The Jacobian turns with the rotation, ``J(R') = E J(R) M`` with ``E = R' R⁻¹`` at
        every point and ``M`` a change of parameters, and the weights are isotropic: a
        refit's ``Q_vv,k`` is then ``E Q_vv,k Eᵀ`` of the eliminated one, and the
        statistics take the Jacobian so turned. That holds for the rigid and similarity
        models with free rotation axes, no locked translation, weights per point or none.
    source_covariance : ndarray (n, 3, 3) or None
        The measured points' covariances of a Gauss-Helmert fit: its weights ``M⁻¹`` (with
        ``s R`` or ``A`` inside) and its corrected points move with the estimate.
    """

    linear: bool = True
    turns: bool = False
    source_covariance: np.ndarray | None = None

    @property
    def corrects(self) -> bool:
        """A nonlinear model with fixed weights: each elimination adds one Gauss-Newton
        correction at its new estimate."""
        return not self.linear and self.source_covariance is None


@dataclass
class Elimination:
    """A Gauss-Markov adjustment with some of its points eliminated, at a fixed
    linearisation.

    Attributes
    ----------
    param : Linearisation
        The linearisation (its points are ``rows`` of the whole set).
    weights : ndarray or None
        The weights of the linearisation's points (any layout of :func:`adjust`).
    rows : ndarray of int
        Positions of the linearisation's points in the whole set.
    keep : ndarray of bool
        Which of them are still in the adjustment.
    v : ndarray, shape (n, d)
        The current solution's residuals at every point of the linearisation (predicted
        at the eliminated ones).
    Qxx : ndarray, shape (u, u)
        Its cofactor matrix.
    theta : ndarray, shape (u,)
        Its step from the linearisation's base estimate.
    adjustment : Adjustment
        The statistics of the points kept, in their order (point tests and redundancy
        numbers only, after an elimination).
    curvature : Curvature
        How the model moves with its estimate.
    sigma0_apriori, lambda0 : float
        What the tests take (as in :func:`coordfit.engine.stats.adjust`).
    correction : float
        The last Gauss-Newton correction's largest effect on the points kept.
    """

    param: Linearisation
    weights: np.ndarray | None
    rows: np.ndarray
    keep: np.ndarray
    v: np.ndarray
    Qxx: np.ndarray
    theta: np.ndarray
    adjustment: Adjustment
    curvature: Curvature = Curvature()
    sigma0_apriori: float | None = None
    lambda0: float = 17.07
    correction: float = 0.0


def start(param: Linearisation, weights: np.ndarray | None, adjustment: Adjustment,
          rows: ArrayLike | None = None, *,
          curvature: Curvature = Curvature(), lambda0: float = 17.07) -> Elimination:
    """The elimination state of an adjustment (:func:`coordfit.engine.stats.adjust` of ``param``
    and ``weights`` with the non-centrality ``lambda0``) of the points ``rows`` of the
    whole set (default: all)."""
    n = len(adjustment.residuals)
    return Elimination(param, weights, np.arange(n) if rows is None else np.asarray(rows),
                       np.ones(n, dtype=bool), adjustment.residuals, adjustment.qxx,
                       np.zeros(param.n_params), adjustment, curvature,
                       adjustment.sigma0_apriori, lambda0)


def eliminate(state: Elimination, k: int, tolerance: float | None = None
              ) -> Elimination | None:
    """The adjustment without the point at position ``k`` of the whole set; None when the
    point's block of ``Q_vv`` is singular (a fully determined point: only a refit can say
    what is left), or when, with a ``tolerance``, the elimination is already known to go
    beyond it (see :func:`nonlinearity`) before its statistics are computed.

    In a nonlinear model with fixed weights (``Curvature.corrects``) the step is followed
    by one Gauss-Newton correction ``δ = −Q_xx' J(θ)ᵀ P v(θ)`` with the Jacobian and the
    residuals at the stepped estimate: the linear step is the refit's only to first order
    in the rotation (the optimum's condition is ``J(θ*)ᵀ P v* = 0`` with the turned
    Jacobian), the correction takes that out, and the residuals are then the model's own
    at ``θ + δ``."""
    local = int(np.searchsorted(state.rows, k))
    param, Q, curvature = state.param, state.Qxx, state.curvature
    G = param.base_blocks()
    d, u = G.shape[1], G.shape[2]
    p = param.jacobian_pc
    Jk = G[0] + (p[local] @ G[1:].reshape(3, d * u)).reshape(d, u)
    Qvv = _inverse_weight(state.weights, local, d) - Jk @ Q @ Jk.T
    eig = np.linalg.eigvalsh(Qvv)
    if not (np.isfinite(eig).all() and eig[0] > 1e-10 * abs(eig[-1])):
        return None
    JQ = Jk @ Q                                      # (d, u)
    K = np.linalg.solve(Qvv, JQ).T                  # Q J_kᵀ Q_vv,k⁻¹ (u, d)
    step = K @ state.v[local]
    theta = state.theta + step
    keep = state.keep.copy()
    keep[local] = False
    if (tolerance is not None and not curvature.linear and not curvature.turns
            and _matrix_change(param, theta) * _leverage(state.adjustment) > tolerance):
        return None  # the redundancy numbers only fall when a point goes: so does this
    Qxx = Q + K @ JQ
    Qxx = 0.5 * (Qxx + Qxx.T)
    w = state.weights
    wk = None if w is None else w[keep]
    pk = p[keep]
    correction = 0.0
    if curvature.corrects:
        r = param.residuals(theta)
        Gt = affine_blocks(param, theta)             # the Jacobian's blocks at theta
        wr = _weighted(wk, r[keep])
        moments = np.vstack([wr.sum(axis=0), pk.T @ wr])  # Σ φ_f (P v)ᵀ, (4, d)
        delta = -Qxx @ np.einsum("fiu,fi->u", Gt, moments)  # −Q_xx' J(θ)ᵀ P v(θ)
        shift = _jacobian_times(Gt, p, delta)
        v = r + shift  # the model's residuals at θ + δ: δ² is far below rounding
        vk = v[keep]
        correction = float(np.abs(shift).max())  # the eliminated points' too: no less
        theta = theta + delta
    else:
        v = state.v + _jacobian_times(G, p, step)
        vk = v[keep]
    turned = G
    if curvature.turns:  # the Jacobian at the stepped estimate, up to a change of parameters
        moved = param.transform(theta)
        if tolerance is not None and _correction_left(
                _matrix_change(param, theta, moved), correction, vk) > tolerance:
            return None
        E = moved.rotation @ param.base.rotation.T  # type: ignore[attr-defined]  # turns: a similarity
        turned = np.einsum("ij,fju->fiu", E[:d, :d], G)
    adjustment = statistics_of(vk, pk, turned, Qxx, wk, wk, u,
                               sigma0_apriori=state.sigma0_apriori, lambda0=state.lambda0,
                               tests_only=True)
    return Elimination(param, w, state.rows, keep, v, Qxx, theta, adjustment, curvature,
                       state.sigma0_apriori, state.lambda0, correction)


def _matrix_change(param, theta, transform=None) -> float:
    """``‖B(θ) − B‖ / ‖B‖`` of the transformation's matrix (rotation and scale, or A);
    ``transform`` is ``param.transform(theta)`` when the caller has it."""
    base = np.asarray(param.base.matrix)
    moved = np.asarray((param.transform(theta) if transform is None else transform).matrix)
    return float(np.linalg.norm(moved - base) / np.linalg.norm(base))


def _correction_left(rho: float, correction: float, v: np.ndarray) -> float:
    """What is left of a Gauss-Newton correction taken with a cofactor off by ``rho``,
    relative to the residuals' RMS."""
    rms = float(np.sqrt(np.mean(v * v))) if v.size else 0.0
    return rho * correction / rms if rms > 0 else float("inf")


def _weighted(w, v: np.ndarray) -> np.ndarray:
    """``P v`` per point (n, d) for weights of any layout (None: ``v``)."""
    if w is None:
        return v
    w = np.asarray(w, dtype=float)
    if w.ndim == 3:
        return np.einsum("kij,kj->ki", w, v)
    if w.ndim == 2:
        return w[:, : v.shape[1]] * v
    return w[:, None] * v


def _jacobian_times(G: np.ndarray, p: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """``J θ`` at every point (n, d), from the Jacobian's blocks: ``G_0 θ + Σ_j p_j G_j θ``."""
    Gt = G @ theta                                   # (4, d)
    return Gt[0] + p @ Gt[1:]


def _inverse_weight(weights, k: int, d: int) -> np.ndarray:
    """``P_k⁻¹`` (d, d) of point ``k`` for weights of any layout (None: the identity)."""
    if weights is None:
        return np.eye(d)
    w = np.asarray(weights[k], dtype=float)
    if w.ndim == 2:
        return np.linalg.inv(w[:d, :d])
    if w.ndim == 1:
        return np.diag(1.0 / w[:d])
    return np.eye(d) / float(w)


def nonlinearity(state: Elimination) -> float:
    """How far the eliminations since the linearisation are from a refit, relative.

    For a model linear in its parameters with fixed weights it is zero. With fixed weights
    (``Curvature.corrects``) the residuals are the model's own at the corrected estimate,
    so the curvature is in them; what is left is the correction's error, taken with the
    old linearisation's cofactor: ``ρ = ‖B(θ) − B‖ / ‖B‖`` (the transformation's matrix)
    times the correction's effect on the points, relative to their RMS. When the
    statistics take the turned Jacobian (``Curvature.turns``) that is the measure;
    otherwise the Jacobian's first-order move counts as well: a point's ``Q_vv,k = P_k⁻¹ −
    H_k`` moves relative to its size by about ``ρ`` times ``h / r`` (``h = 1 − r`` of its
    coordinates), ``ρ · max(h / r)`` over the points kept.

    Where the weights move with the estimate (the Gauss-Helmert model), the measure is
    the larger of the model's curvature over the step, ``η = max_k |v_k(θ) − (v_k +
    J_k θ)|`` relative to the residuals' RMS, and ``ρ · max(h / r)``, with ``ρ`` grown by
    ``max |Δe_s| / extent`` for the corrected points ``p̂ = p − e_s`` the Jacobian is
    taken at.
    """
    curvature = state.curvature
    if curvature.linear or not state.theta.any():
        return 0.0
    param, keep = state.param, state.keep
    v = state.v[keep]
    rho = _matrix_change(param, state.theta)
    if curvature.corrects:
        left = _correction_left(rho, state.correction, v)
        return left if curvature.turns else max(left, rho * _leverage(state.adjustment))
    rms = float(np.sqrt(np.mean(v * v))) if v.size else 0.0
    if rms == 0.0:
        return float("inf")
    eta = float(np.abs(param.residuals(state.theta)[keep] - v).max())
    extent = max(param.extent, np.finfo(float).tiny)
    rho += _correction_shift(state, param.base.matrix, curvature.source_covariance) / extent
    return max(eta / rms, rho * _leverage(state.adjustment))


def _leverage(adjustment: Adjustment) -> float:
    """``max(h / r)`` over an adjustment's coordinates (``h = 1 − r``); infinite where a
    point is (nearly) fully determined, which no linearisation can follow."""
    r = adjustment.redundancy
    with np.errstate(divide="ignore", invalid="ignore"):
        leverage = float(np.max((1.0 - r) / r)) if r.size else 0.0
    return leverage if np.isfinite(leverage) and leverage >= 0 else float("inf")


def _correction_shift(state: Elimination, matrix, source_covariance) -> float:
    """Largest change of the measured points' Gauss-Helmert corrections ``e_s = −Σ_s Bᵀ
    M⁻¹ f`` over the step (the Jacobian is taken at ``p − e_s``)."""
    W, d = state.weights, state.v.shape[1]
    G = state.param.base_blocks()
    df = _jacobian_times(G, state.param.jacobian_pc, state.theta)
    lam = np.einsum("kij,kj->ki", W, df)  # type: ignore[arg-type]  # Gauss-Helmert: block weights
    B = np.asarray(matrix, dtype=float)[:d]
    shift = np.einsum("kab,ja,kj->kb", source_covariance[state.rows], B, lam)
    return float(np.abs(shift[state.keep]).max()) if state.keep.any() else 0.0
