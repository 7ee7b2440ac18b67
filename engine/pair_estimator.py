"""The one way the pairs (or a subset of them) are estimated, for the fit and for the
rounds of data snooping: :class:`PairEstimator` gives a :class:`Solution`, the transform
with its rigorous linearisation (:func:`_parametrization`) and the points' own weights.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .models import ModelSpec
from .solvers.affine import AffineParametrization
from .solvers.estimate import estimate, point_weights
from .solvers.gauss_helmert import ErrorModel, solve_gauss_helmert
from .solvers.gauss_newton import SimilarityParametrization
from .solvers.normal import Linearisation
from .transform import Transform


@dataclass
class Solution:
    """An estimate on the pairs: the transform, its linearisation for the statistics and
    the points' own weights (None, (n,), (n, 3), or blocks (n, d, d))."""

    transform: Transform
    param: Linearisation
    weights: np.ndarray | None


class PairEstimator:
    """The one way the pairs (or a subset of them) are estimated: by ``method`` with the
    weights ``w``, or, with an error model (sigmas of the measured points, covariances),
    by the Gauss-Helmert model with full 3x3 covariances. ``factor`` (robust weight
    factors per point) divides the points' covariances."""

    def __init__(self, P: np.ndarray, Q: np.ndarray, w: np.ndarray | None,
                 errors: ErrorModel | None, spec: ModelSpec, method: str):
        self.P, self.Q, self.w, self.errors, self.spec, self.method = P, Q, w, errors, spec, method

    def solve(self, keep: np.ndarray | None = None, factor: np.ndarray | None = None,
              start: Transform | None = None) -> Solution:
        P, Q, w, spec = self.P, self.Q, self.w, self.spec
        if keep is not None:
            P, Q, w = P[keep], Q[keep], None if w is None else w[keep]
        scaled = _scaled(w, factor)
        if self.errors is None:
            T = estimate(P, Q, scaled, spec, self.method).transform
            return Solution(T, _parametrization(P, Q, w, spec, T), w)
        errors = self.errors if keep is None else self.errors.subset(keep)
        if factor is not None:
            errors = errors.scaled(1.0 / factor)
        centring = point_weights(scaled)
        if start is None:
            start = estimate(P, Q, scaled, spec, self.method).transform
        gh = solve_gauss_helmert(lambda T: _parametrization(P, Q, centring, spec, T), errors,
                                 start, spec.dims)
        own = gh.weights if factor is None else gh.weights / factor[:, None, None]
        return Solution(gh.transform, gh.param, own)


def _scaled(w, factor):
    """Weights ``w`` (any layout, or None: equal) times a factor per point."""
    if factor is None:
        return w
    if w is None:
        return np.asarray(factor, dtype=float)
    return w * factor.reshape((-1,) + (1,) * (np.ndim(w) - 1))


def _parametrization(P, Q, w, spec: ModelSpec, transform):
    """The rigorous linearisation of ``spec`` at ``transform`` (for the statistics)."""
    if spec.name == "affine":
        return AffineParametrization(P, Q, w, transform)
    return SimilarityParametrization(P, Q, w, spec, transform)
