"""Weighted centring and the checks that refuse geometry a model cannot use.

Examples
--------
>>> import numpy as np
>>> mu, c = centre(np.array([[0.0, 0, 0], [2, 0, 0]]))
>>> mu
array([1., 0., 0.])
"""
from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import TYPE_CHECKING

import numpy as np

from .errors import GeometryError
from .models import ModelSpec

if TYPE_CHECKING:
    from scipy.spatial import cKDTree

# Relative size of the smallest spread below which points count as collinear
# (or coplanar): far below any real survey's noise-to-extent ratio, far above
# the rounding of centred coordinates of UTM/ECEF size.
RANK_RTOL = 1e-7
# points closer than this share of their coordinates' size are one place: 6 micrometres
# at geocentric size, far below any object measured there, far above the rounding
SAME_PLACE_RTOL = 1e-12


_CENTRED: dict | None = None  # inside centring_reused(): (id, id) -> (arrays, result)


@contextmanager
def centring_reused() -> Iterator[None]:
    """Within the block, :func:`centre` of the same arrays is computed once (a fit
    centres its point sets in several places). The cache holds references to the
    arrays, so an id cannot be reused while it is alive, and is dropped at the end."""
    global _CENTRED
    outer = _CENTRED
    _CENTRED = {} if outer is None else outer
    try:
        yield
    finally:
        _CENTRED = outer


def centre(coords: np.ndarray, weights: np.ndarray | None = None
           ) -> tuple[np.ndarray, np.ndarray]:
    """Weighted centroid and the centred coordinates.

    The mean is refined by a second pass over the centred values, so large
    coordinates (ECEF, 1e6 points) keep a centroid exact to the last digit.
    The centred array must not be modified by the caller.
    """
    if _CENTRED is not None:
        key = (id(coords), id(weights))
        hit = _CENTRED.get(key)
        if hit is not None:
            return hit[2]
        result = _centre(coords, weights)
        _CENTRED[key] = (coords, weights, result)
        return result
    return _centre(coords, weights)


def _centre(coords, weights):
    coords = np.asarray(coords, dtype=float)
    mu = column_mean(coords, weights)
    centred = coords - mu
    correction = column_mean(centred, weights)
    centred -= correction  # our own array: corrected in place
    return mu + correction, centred


def column_mean(a: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """(Weighted) mean of the rows of ``a`` (n, d); ``weights`` (n,) or per column (n, d).

    Summed by a matrix-vector product: numpy's reduction along axis 0 of a C-ordered
    (n, 3) array is an order of magnitude slower, and no more accurate (the second
    pass of :func:`centre` removes what either loses).

    Examples
    --------
    >>> column_mean(np.array([[0.0, 1], [2, 3]]), np.array([1.0, 3]))
    array([1.5, 2.5])
    """
    if weights is None:
        return np.ones(len(a)) @ a / len(a)
    w = np.asarray(weights, dtype=float)
    if w.ndim == 1:
        return w @ a / w.sum()
    ones = np.ones(len(a))
    return ones @ (w * a) / (ones @ w)


def spacing(points: np.ndarray, tree: cKDTree | None = None) -> float:
    """Median nearest-neighbour distance of a point set (``tree``: its cKDTree, if built).

    Examples
    --------
    >>> spacing(np.array([[0.0, 0, 0], [1, 0, 0], [3, 0, 0]]))
    1.0
    """
    from scipy.spatial import cKDTree

    if len(points) < 2:
        return 0.0
    d, _ = (tree or cKDTree(points)).query(points, k=2)
    return float(np.median(d[:, 1]))


WEAK_RATIO = 1e-3  # a thinner point cloud leaves the affine out-of-plane terms weak


# Spread ratios above this are taken from the 3x3 scatter matrix; below it (near the
# collinearity and weak-geometry limits) from the SVD of the coordinates themselves,
# as the scatter's eigenvalues resolve ratios only down to about 1e-8.
SCATTER_RATIO = 1e-2


def spread_singular_values(centred: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """Singular values of the (weighted) centred coordinates, largest first; the weights
    count relative to their mean.

    Examples
    --------
    >>> spread_singular_values(np.array([[-1.0, 0], [1, 0], [0, -2], [0, 2]]))
    array([2.82842712, 1.41421356])
    """
    if weights is None:
        rows = centred
    else:
        w = np.asarray(weights, dtype=float)
        mean = float(np.mean(w))
        # relative weights: the spread keeps the coordinates' unit whatever the weights'
        # magnitude (weights of 1e-8 are no line), ratios are as before
        rows = centred * np.sqrt(w / mean if mean > 0 else w)[:, None]
    eig = np.linalg.eigvalsh(rows.T @ rows)[::-1]
    if eig[0] > 0 and eig[-1] > (SCATTER_RATIO ** 2) * eig[0]:
        return np.sqrt(eig)
    return np.linalg.svd(rows, compute_uv=False)


def check_geometry(source: np.ndarray, weights: np.ndarray | None, spec: ModelSpec) -> list[str]:
    """Refuse point sets that cannot determine ``spec``; return warnings.

    Raises
    ------
    GeometryError
        Too few points, or collinear points for a free rotation, or coplanar
        points (or fewer than 4) for the affine model.
    """
    n = len(source)
    warnings: list[str] = []
    _, centred = centre(source, weights)
    fitted = slice(0, 2) if spec.dims == 2 else slice(0, 3)
    if n > 1 and spec.free_rotation_axes and np.abs(centred[:, fitted]).max() <= (
            SAME_PLACE_RTOL * max(1.0, float(np.abs(source).max()))):
        raise GeometryError(
            f"the {n} common points all lie at the same place (their coordinates differ by no "
            "more than rounding), so no rotation or scale can be determined: give points "
            "spread over the site, or check the point tables")
    if spec.name == "affine":
        # rank of [X 1] = 1 + rank of the centred coordinates
        sv = spread_singular_values(centred, weights)
        rank = 1 + (int(np.sum(sv > RANK_RTOL * sv[0])) if sv[0] > 0 else 0)
        if rank < 4:
            why = (f"{n} points give {3 * n} equations" if n < 4
                   else "the points are coplanar" if rank == 3 else "the points are collinear")
            raise GeometryError(
                f"the 12-parameter affine transform is underdetermined: {why}, rank {3 * rank} "
                "of 12, so infinitely many solutions fit; use at least 4 points that are not "
                "coplanar, or the similarity model")
        if sv[2] < WEAK_RATIO * sv[0]:
            warnings.append(
                f"weak geometry: the points are nearly coplanar (thickness {sv[2] / sv[0]:.2g} of "
                "their extent), so the affine parameters out of that plane are poorly "
                "determined; add points off the plane, or use the similarity model")
        return warnings
    if n < spec.min_points:
        need = spec.min_points
        raise GeometryError(
            f"the {spec.name} model needs at least {need} common point{'s' if need > 1 else ''}, "
            f"found {n}: add common points or choose a model with fewer parameters")
    axes = spec.free_rotation_axes
    if not axes:
        return warnings
    if len(axes) == 1:
        plane = [i for i in range(3) if i != axes[0]]
        sv = spread_singular_values(centred[:, plane], weights)
        if sv[0] <= RANK_RTOL * max(1.0, np.abs(source).max()):
            raise GeometryError(
                "all points lie on one line along the rotation axis, so the rotation about it "
                "is undetermined: add a point off that line")
        return warnings
    sv = spread_singular_values(centred, weights)
    if sv[0] == 0 or sv[1] <= RANK_RTOL * sv[0]:
        raise GeometryError(
            "the common points are collinear, so the rotation about their line is "
            "undetermined: add a common point off the line")
    if sv[1] < 1e-3 * sv[0]:
        warnings.append(f"weak geometry: the points are nearly collinear (spread ratio "
                        f"{sv[1] / sv[0]:.1e}); the rotation about their line is poorly determined")
    return warnings
