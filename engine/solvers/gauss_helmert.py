"""Errors in both sets: the Gauss-Helmert model (weighted total least squares).

With isotropic sigmas per point in both tables the misclosure
``f_i = q_i - (s R p_i + t)`` of the condition ``q_i - e_t = s R (p_i - e_s) + t``
has the covariance ``(σ_t,i² + s² σ_s,i²) I``, so the Gauss-Helmert estimate
minimises ``Σ |f_i|² / (σ_t,i² + s² σ_s,i²)`` over the parameters, the scale in
the denominator included (that derivative is what an iterated weighted fit
misses). It is solved here by ``scipy.optimize.least_squares`` on the reduced
misclosures ``f_i / d_i``, ``d_i = sqrt(σ_t,i² + s² σ_s,i²)``, in the centred
parametrization of :mod:`engine.solvers.gauss_newton` (locks included). With an
error-free source it is the ordinary weighted fit. The corrections of both sets
follow as ``e_t = σ_t² f / d²`` and ``e_s = -s σ_s² Rᵀ f / d²``.

Examples
--------
>>> import numpy as np
>>> from engine.models import ModelSpec
>>> from engine.solvers.closed_form import solve_closed_form
>>> p = np.random.default_rng(2).uniform(0, 10, (6, 3))
>>> q = p * 1.5 + 2.0
>>> spec = ModelSpec.build("similarity")
>>> start = solve_closed_form(p, q, None, spec)
>>> T = solve_wtls(p, q, np.full(6, 1e-4), np.full(6, 1e-4), spec, start)
>>> round(T.scale, 9)
1.5
"""
from __future__ import annotations

import numpy as np

from ..models import ModelSpec
from .gauss_newton import SimilarityParametrization

SUPPORTED = ("rigid", "similarity", "helmert2d")


def solve_wtls(P, Q, var_source, var_target, spec: ModelSpec, start):
    """The Gauss-Helmert (WTLS) estimate from ``start``; variances per point (sigma²)."""
    from scipy.optimize import least_squares

    var_s = np.asarray(var_source, dtype=float)
    var_t = np.asarray(var_target, dtype=float)
    param = SimilarityParametrization(P, Q, None, spec, start)
    scale_at = param.internal_names.index("scale") if "scale" in param.internal_names else None

    def scale_of(theta):
        return start.scale + (theta[scale_at] if scale_at is not None else 0.0)

    def fun(theta):
        d = np.sqrt(var_t + scale_of(theta) ** 2 * var_s)
        return (param.residuals(theta) / d[:, None]).ravel()

    def jac(theta):
        s = scale_of(theta)
        d = np.sqrt(var_t + s * s * var_s)
        J = param.jacobian(theta) / d[:, None, None]
        if scale_at is not None:
            v = param.residuals(theta)
            J[:, :, scale_at] -= v * (s * var_s / d ** 3)[:, None]
        return J.reshape(-1, param.n_params)

    if param.n_params == 0:
        return start
    fit = least_squares(fun, np.zeros(param.n_params), jac=jac, method="lm", xtol=1e-15,
                        ftol=1e-15, gtol=1e-15, x_scale="jac", max_nfev=200)
    return param.transform(fit.x)
