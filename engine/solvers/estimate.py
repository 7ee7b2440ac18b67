"""One entry to the solvers, and one result type for all of them.

:func:`estimate` runs the chosen method on paired coordinates and returns an
:class:`Estimate`; with a weight per coordinate (per-axis sigmas) the method's
estimate with one weight per point is refined to the weighted least-squares
optimum (the affine rows one by one, the Helmert family by Gauss-Newton).

Examples
--------
>>> import numpy as np
>>> from coordfit.engine.models import ModelSpec
>>> p = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
>>> e = estimate(p, p + 2.0, None, ModelSpec.build("rigid"), "svd")
>>> e.transform.translation.tolist(), e.iterations
([2.0, 2.0, 2.0], None)
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..models import ModelSpec
from ..transform import Transform
from .affine import solve_affine
from .closed_form import solve_closed_form
from .gauss_newton import SimilarityParametrization, gauss_newton, solve_lsq
from .rodrigues import solve_iterative, solve_rodrigues


@dataclass
class Estimate:
    """A solver's answer: the transform, the rounds it took (None for a closed form)
    and, for the iterative method, the history of its rounds."""

    transform: Transform
    iterations: int | None = None
    history: list = field(default_factory=list)


def point_weights(w: np.ndarray | None) -> np.ndarray | None:
    """One weight per point: per-axis weights become ``1 / mean variance``."""
    if w is None or np.ndim(w) == 1:
        return w
    return 3.0 / np.sum(1.0 / np.asarray(w), axis=1)


def estimate(P: np.ndarray, Q: np.ndarray, w: np.ndarray | None, spec: ModelSpec,
             method: str) -> Estimate:
    """The estimate of ``spec`` from ``P`` onto ``Q`` by ``method`` (weights ``w``: one per
    point, one per coordinate, or None)."""
    if w is not None and np.ndim(w) == 2:
        if spec.name == "affine":
            return Estimate(solve_affine(P, Q, w))
        start = estimate(P, Q, point_weights(w), spec, method)
        param = SimilarityParametrization(P, Q, w, spec, start.transform)  # type: ignore[arg-type]  # not affine: a SimilarityTransform
        theta, rounds = gauss_newton(param, w)
        return Estimate(param.transform(theta), rounds, start.history)
    if spec.name == "affine":
        return Estimate(solve_affine(P, Q, w))
    if method == "svd":
        return Estimate(solve_closed_form(P, Q, w, spec))
    if method == "rodrigues":
        return Estimate(solve_rodrigues(P, Q, w, spec), 1)
    if method == "iterative":
        return Estimate(*solve_iterative(P, Q, w, spec))
    return Estimate(*solve_lsq(P, Q, w, spec))
