"""Errors in both sets: the Gauss-Helmert model with a full 3x3 covariance per point.

The condition of a pair is ``q - e_t = T(p - e_s)``, with ``e_s`` and ``e_t`` the
corrections of the source and target point and ``Σ_s``, ``Σ_t`` their 3x3
covariances (isotropic, per axis or full). For given parameters the condition is
linear in the corrections, ``f = q - T(p) = e_t - B e_s`` with ``B`` the
transformation's matrix (``s R`` or ``A``), so the misclosure ``f`` has the
covariance ``M = Σ_t + B Σ_s Bᵀ`` and the Gauss-Helmert estimate minimises
``Σ fᵀ M⁻¹ f`` over the parameters, ``M`` (through the rotation and the scale)
included: that derivative is what a reweighted fit at a fixed ``B`` misses.

Each iteration linearises the condition at the corrected source points
``p̂ = p - e_s`` (Neitzel 2010): the step solves
``min Σ (f + Â dθ)ᵀ M⁻¹ (f + Â dθ)`` with ``Â`` the parametrization's Jacobian at
``p̂``, and ``Σ Âᵀ M⁻¹ f`` is half the gradient of the objective, so a zero step
is its optimum. The corrections are ``e_t = Σ_t M⁻¹ f`` and
``e_s = -Σ_s Bᵀ M⁻¹ f``. The statistics take the same linearisation: block
weights ``M⁻¹`` and the Jacobian at ``p̂`` (ODRPACK's covariance is the same).
Plane models (helmert2d) use the X, Y rows of the condition.

Examples
--------
>>> import numpy as np
>>> from coordfit.engine.models import ModelSpec
>>> from coordfit.engine.solvers.closed_form import solve_closed_form
>>> from coordfit.engine.solvers.gauss_newton import SimilarityParametrization
>>> p = np.random.default_rng(2).uniform(0, 10, (6, 3))
>>> q = p * 1.5 + 2.0
>>> spec = ModelSpec.build("similarity")
>>> errors = ErrorModel.from_variances(np.full(6, 1e-4), np.full(6, 1e-4))
>>> fit = solve_gauss_helmert(lambda T: SimilarityParametrization(p, q, None, spec, T),
...                           errors, solve_closed_form(p, q, None, spec), spec.dims)
>>> round(fit.transform.scale, 9)
1.5
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from .gauss_newton import StepControl, equilibrated_solve, step_halving
from .normal import Linearisation, point_blocks

if TYPE_CHECKING:
    from ..transform import Transform


def covariance_blocks(variances: ArrayLike | None) -> np.ndarray | None:
    """3x3 covariances (n, 3, 3) from variances per point (n,), per axis (n, 3) or full
    covariances (n, 3, 3); None stays None.

    Examples
    --------
    >>> covariance_blocks(np.array([[1.0, 4.0, 9.0]]))[0].diagonal().tolist()
    [1.0, 4.0, 9.0]
    """
    if variances is None:
        return None
    v = np.asarray(variances, dtype=float)
    if v.ndim == 3:
        return v
    if v.ndim == 1:
        v = np.repeat(v[:, None], 3, axis=1)
    out = np.zeros((len(v), 3, 3))
    out[:, [0, 1, 2], [0, 1, 2]] = v
    return out


@dataclass(frozen=True)
class ErrorModel:
    """Covariances (n, 3, 3) of the paired source and target points; either may be None
    (error-free)."""

    source: np.ndarray | None
    target: np.ndarray | None

    @classmethod
    def from_variances(cls, source: ArrayLike | None = None, target: ArrayLike | None = None
                       ) -> ErrorModel:
        """From variances per point, per axis or full covariances of either set."""
        return cls(covariance_blocks(source), covariance_blocks(target))

    def subset(self, keep: np.ndarray | slice) -> ErrorModel:
        return ErrorModel(None if self.source is None else self.source[keep],
                          None if self.target is None else self.target[keep])

    def scaled(self, factor: np.ndarray) -> ErrorModel:
        """Both sets' covariances times a factor per point."""
        f = np.asarray(factor, dtype=float)[:, None, None]
        return ErrorModel(None if self.source is None else self.source * f,
                          None if self.target is None else self.target * f)

    def misclosure_covariance(self, matrix: np.ndarray, dims: int) -> np.ndarray:
        """``M = Σ_t + B Σ_s Bᵀ`` (n, dims, dims) for the transformation matrix ``B``."""
        B = np.asarray(matrix, dtype=float)[:dims]
        n = len(self.source if self.source is not None else self.target)  # type: ignore[arg-type]  # one is given
        M = np.zeros((n, dims, dims))
        if self.source is not None:
            M += np.einsum("ia,kab,jb->kij", B, self.source, B)
        if self.target is not None:
            M += self.target[:, :dims, :dims]
        return M

    def weights(self, matrix: np.ndarray, dims: int) -> np.ndarray:
        """The block weights ``M⁻¹`` (n, dims, dims)."""
        return np.linalg.inv(self.misclosure_covariance(matrix, dims))

    def source_corrections(self, matrix: np.ndarray, lam: np.ndarray) -> np.ndarray:
        """``e_s = -Σ_s Bᵀ λ`` (n, 3) for ``λ = M⁻¹ f`` (zero without source errors)."""
        if self.source is None:
            return np.zeros((len(lam), 3))
        B = np.asarray(matrix, dtype=float)[: lam.shape[1]]
        return -np.einsum("kab,ja,kj->kb", self.source, B, lam)


@dataclass
class GaussHelmertFit:
    """The estimate, the linearisation the statistics use (its Jacobian taken at the
    corrected source points), the block weights ``M⁻¹`` and the source corrections."""

    transform: Transform
    param: Linearisation
    weights: np.ndarray
    source_corrections: np.ndarray
    iterations: int


def solve_gauss_helmert(linearise: Callable[[Transform], Linearisation], errors: ErrorModel,
                        start: Transform, dims: int, *, max_iter: int = 50) -> GaussHelmertFit:
    """The Gauss-Helmert estimate from ``start``, iterated until the step is at the
    rounding of the coordinates (:func:`~coordfit.engine.solvers.gauss_newton.converged`).

    Parameters
    ----------
    linearise : callable
        ``transform -> parametrization`` linearised there (``residuals``,
        ``jacobian_at``, ``transform``, ``pc``, ``step_effect``).
    errors : ErrorModel
        The points' covariances.
    start : Transform
        Starting estimate (e.g. the weighted closed form).
    dims : int
        Rows of the condition per point (2 for a plane model).
    """
    transform, param = start, linearise(start)
    u = param.n_params
    current, lam = _cost(param, np.zeros(u), errors, dims)
    it, control = 0, StepControl(*param.step_limits())
    for it in range(1, max_iter + 1):  # noqa: B007 - the count is returned
        if u == 0:
            break
        e_s = errors.source_corrections(transform.matrix, lam)
        N, g = _normal_equations(param, errors, transform.matrix, dims, param.pc - e_s)
        step = -equilibrated_solve(N, g)
        predicted = -g @ step
        effect = param.step_effect(step)
        stop, take = control.judge(effect)
        if not (predicted > 0 and take):
            break
        factor = 1.0
        if not stop:  # the last step is well inside the linearisation: taken whole
            def cost_at(f: float, p: Linearisation = param, s: np.ndarray = step) -> tuple:
                return _cost(p, f * s, errors, dims)
            found = step_halving(cost_at, current, control.small(predicted, current, effect))
            if found is None:
                break
            factor = found[0]
        transform = param.transform(factor * step)
        param = linearise(transform)
        current, lam = _cost(param, np.zeros(u), errors, dims)
        control.taken(factor * effect)
        if stop:
            break
    e_s = errors.source_corrections(transform.matrix, lam)
    param.take_jacobian_at(param.pc - e_s)
    return GaussHelmertFit(transform, param, errors.weights(transform.matrix, dims), e_s, it)


def _cost(param, theta, errors: ErrorModel, dims: int):
    """``Σ fᵀ M⁻¹ f`` at ``theta`` and ``λ = M⁻¹ f`` (n, dims)."""
    f = param.residuals(theta)
    M = errors.misclosure_covariance(param.transform(theta).matrix, dims)
    lam = np.linalg.solve(M, f[..., None])[..., 0]
    return float(np.einsum("ki,ki->", f, lam)), lam


def _normal_equations(param, errors: ErrorModel, matrix, dims: int, pc_hat):
    """``N = Σ Âᵀ M⁻¹ Â`` and ``g = Σ Âᵀ M⁻¹ f`` at the base, with ``Â`` at ``pc_hat``."""
    u = param.n_params
    theta = np.zeros(u)
    W = errors.weights(matrix, dims)
    f = param.residuals(theta)
    N, g = np.zeros((u, u)), np.zeros(u)
    for rows in point_blocks(len(f)):
        J = param.jacobian_at(theta, pc_hat[rows])
        WJ = np.einsum("kij,kju->kiu", W[rows], J)
        N += np.einsum("kiu,kiv->uv", J, WJ)
        g += np.einsum("kiu,ki->u", WJ, f[rows])
    return N, g
