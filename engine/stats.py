"""Adjustment statistics: sigma0, covariance, parameter standard deviations, outliers.

Every result is linearised at its estimate with the rigorous model (see
:mod:`engine.solvers.gauss_newton`), whatever solver produced it:
``N = J^T P J``, ``Q_xx = N^-1``, ``sigma0^2 = v^T P v / (m - u)`` with
``m = 3n`` observations (``2n`` for helmert2d) and ``u`` free parameters,
``Q_vv = P^-1 - J Q_xx J^T``, and the standardized residual of each
coordinate ``v_i / (sigma0 sqrt(Q_vv,ii))``. A point is flagged as a possible
outlier when any of its standardized residuals exceeds the threshold; it is
never removed.

Examples
--------
>>> rms_of(np.array([[3.0, 4.0, 0.0], [0.0, 0.0, 0.0]]))
3.5355339059327378
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .solvers.gauss_newton import equilibrated_inverse
from .solvers.normal import point_blocks

DEFAULT_OUTLIER_THRESHOLD = 3.0


def rms_of(residuals: np.ndarray) -> float:
    """``sqrt(sum dS^2 / n)`` (first paper, eq. 18), NaN components ignored."""
    ds2 = np.nansum(residuals ** 2, axis=1)
    return float(np.sqrt(ds2.mean())) if len(ds2) else float("nan")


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
        Covariance of the internal parameters, ``sigma0^2 Q_xx``.
    standardized : ndarray, shape (n, dims)
        Standardized residuals (NaN where not testable).
    """

    dof: int
    sigma0: float
    cov: np.ndarray
    standardized: np.ndarray


def adjust(param, weights: np.ndarray | None) -> Adjustment:
    """Statistics of ``param`` at ``theta = 0`` (its base estimate)."""
    theta = np.zeros(param.n_params)
    v = param.residuals(theta)
    n, dims = v.shape
    u = param.n_params
    w = np.ones(n) if weights is None else weights
    dof = n * dims - u
    vtpv = float(np.sum(w[:, None] * v * v))
    sigma0 = float(np.sqrt(vtpv / dof)) if dof > 0 else float("nan")
    if u == 0:
        Qxx = np.zeros((0, 0))
    else:
        N, _, _ = param.normal_equations(theta, weights)
        Qxx = equilibrated_inverse(N)
    cov = Qxx * (sigma0 ** 2 if dof > 0 else np.nan)
    # diag(J Qxx J^T) per observation, block by block, without the m x m matrix
    hat = np.zeros((n, dims))
    if u:
        for rows in point_blocks(n):
            J = param.jacobian(theta, rows).reshape(-1, u)
            hat[rows] = np.sum((J @ Qxx) * J, axis=1).reshape(-1, dims)
    qvv = 1.0 / w[:, None] - hat
    with np.errstate(invalid="ignore", divide="ignore"):
        testable = qvv > 1e-10 / w[:, None]
        standardized = np.where(testable, v / (sigma0 * np.sqrt(np.where(testable, qvv, 1.0))),
                                np.nan)
    return Adjustment(dof=dof, sigma0=sigma0, cov=cov, standardized=standardized)


def propagate(values_of, param, cov: np.ndarray, angular: dict) -> dict:
    """Standard deviations of derived values by linear propagation.

    Parameters
    ----------
    values_of : callable
        Maps a transform to a dict of named values.
    param : parametrization
        Supplies ``transform(theta)`` and ``n_params``.
    cov : ndarray
        Covariance of the internal parameters.
    angular : dict
        Value name -> full turn (360 for degrees, 1296000 for arc-seconds), so
        differences across the +-180 degree cut are wrapped.

    Returns
    -------
    dict
        Value name -> standard deviation (NaN where the covariance is unknown).
    """
    u = param.n_params
    names = list(values_of(param.transform(np.zeros(u))).keys())
    if u == 0:
        return {k: 0.0 for k in names}
    steps = _steps(param)
    D = np.zeros((len(names), u))
    for j in range(u):
        e = np.zeros(u)
        e[j] = steps[j]
        hi = values_of(param.transform(e))
        lo = values_of(param.transform(-e))
        for i, k in enumerate(names):
            diff = hi[k] - lo[k]
            turn = angular.get(k)
            if turn:
                diff = (diff + turn / 2) % turn - turn / 2
            D[i, j] = diff / (2 * steps[j])
    exact = getattr(param, "translation_jacobian", None)
    if exact is not None:
        rows = exact()
        for axis, k in enumerate(("tx", "ty", "tz")):
            if k in names:
                D[names.index(k)] = rows[axis]
    var = np.einsum("ij,jk,ik->i", D, cov, D)
    return {k: float(np.sqrt(max(v, 0.0))) if np.isfinite(v) else float("nan")
            for k, v in zip(names, var)}


def _steps(param) -> np.ndarray:
    """Finite-difference steps: 1e-7 for angles, scale and matrix elements,
    1e-7 of the point spread for translations."""
    names = getattr(param, "internal_names", None)
    if names is None:
        return np.full(param.n_params, 1e-7)
    return np.array([1e-7 * max(param.extent, 1.0) if n.startswith("t") else 1e-7 for n in names])
