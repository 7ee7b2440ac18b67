"""Precision of transformed points: the parameters' covariance plus the points' own sigmas.

For a point ``x`` with covariance ``Σ_x`` (from its sigma), the transformed
point ``x' = T(x)`` has ``Σ_x' = D Σ_θ Dᵀ + A Σ_x Aᵀ`` with ``D = ∂T(x)/∂θ`` and
``A`` the transformation matrix. The horizontal error ellipse is the 1-sigma
ellipse of the X, Y block: semi-axes ``a >= b`` and the azimuth of ``a``,
clockwise from the Y (north) axis, in [0, 180) degrees.

Examples
--------
>>> import numpy as np
>>> ellipse(np.array([[[4.0, 0, 0], [0, 1.0, 0], [0, 0, 9.0]]]))
(array([2.]), array([1.]), array([90.]))
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

if TYPE_CHECKING:
    from .solvers.normal import Linearisation
    from .transform import Transform


def transformed_covariance(param: Linearisation, cov: np.ndarray, transform: Transform,
                           X: ArrayLike, variances: ArrayLike | None = None
                           ) -> NDArray[np.float64]:
    """Covariance (n, 3, 3) of ``transform(X)``; ``variances`` of the points' own errors
    (sigma², (n,) isotropic, (n, 3) per axis or (n, 3, 3) full), or None for error-free
    points."""
    X = np.asarray(X, dtype=float)
    if param.n_params:
        D = param.point_jacobian(X)
        C = np.einsum("kiu,uv,kjv->kij", D, cov, D)
    else:
        C = np.zeros((len(X), 3, 3))
    if variances is not None:
        C = C + own_covariance(transform.matrix, variances)
    return C


def own_covariance(A: np.ndarray, variances: ArrayLike) -> NDArray[np.float64]:
    """``A Σ_x Aᵀ`` (n, 3, 3) for the points' own variances, isotropic (n,), per axis (n, 3)
    or full covariances (n, 3, 3)."""
    var = np.asarray(variances, dtype=float)
    if var.ndim == 3:
        return np.einsum("ia,kab,jb->kij", A, var, A)
    if var.ndim == 1:
        return var[:, None, None] * (A @ A.T)[None]
    return np.einsum("ij,kj,lj->kil", A, var, A)


def ellipse(C: np.ndarray
            ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Semi-axes and azimuth (degrees from +Y, clockwise) of the horizontal 1-sigma ellipse."""
    sxx, syy, sxy = C[:, 0, 0], C[:, 1, 1], C[:, 0, 1]
    mean, diff = (sxx + syy) / 2, (sxx - syy) / 2
    root = np.sqrt(diff * diff + sxy * sxy)
    a = np.sqrt(np.clip(mean + root, 0.0, None))
    b = np.sqrt(np.clip(mean - root, 0.0, None))
    # direction of the major axis (ex, ey); azimuth from north (Y) towards east (X)
    theta = 0.5 * np.arctan2(2 * sxy, sxx - syy)      # angle from +X, counter-clockwise
    azimuth = np.mod(90.0 - np.degrees(theta), 180.0)
    return a, b, azimuth


def precision_rows(C: np.ndarray, local: np.ndarray | None = None) -> list[dict]:
    """``sx, sy, sz`` and the ellipse per point, as the JSON and the sheets show them; with
    ``local`` (the rotation into east, north, up of a geocentric frame) the ellipse is that
    of the east, north block, its azimuth from north.

    Examples
    --------
    >>> C = np.array([[[1.0, 0, 0], [0, 4.0, 0], [0, 0, 9.0]]])
    >>> R = np.array([[0.0, 0, 1], [1, 0, 0], [0, 1, 0]])  # east = Z, north = X, up = Y
    >>> precision_rows(C, R)[0]["ellipse_a"], precision_rows(C, R)[0]["ellipse_azimuth_deg"]
    (3.0, 90.0)
    """
    sd = np.sqrt(np.clip(np.einsum("kii->ki", C), 0.0, None))
    a, b, az = ellipse(C if local is None else np.einsum("ij,kjl,ml->kim", local, C, local))
    return [{"sx": float(s[0]), "sy": float(s[1]), "sz": float(s[2]), "ellipse_a": float(ea),
             "ellipse_b": float(eb), "ellipse_azimuth_deg": float(ez)}
            for s, ea, eb, ez in zip(sd, a, b, az)]
