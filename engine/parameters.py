"""The views of a transform's parameters, and the transform applied or inverted with
its failures refused: what a fit's result and a stored parameter file both use.

Examples
--------
>>> from coordfit.engine.transform import SimilarityTransform
>>> import numpy as np
>>> vals = parameter_values(SimilarityTransform(1.0, np.eye(3), [1, 2, 3]), "rigid")
>>> vals["tx"], vals["rz_arcsec"]
(1.0, 0.0)
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, cast, overload

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import GeometryError, InputError
from .transform import Transform

if TYPE_CHECKING:  # a site calibration's (engine.site loads pyproj)
    from .site.pipeline import SiteTransform, StoredPipeline
    from .site.trimble import DcTransform

    PointMap = Transform | SiteTransform | StoredPipeline | DcTransform

MAX_CONDITION = 1e12         # an affine matrix worse than this has no usable inverse


def parameter_values(transform: Transform, model: str, convention: str = "position_vector",
                     rotation_axes: Sequence[int] = (0, 1, 2)) -> dict[str, float]:
    """The reported parameters of ``transform`` as a flat dict of floats.

    Rotation entries are given only for the estimated axes (``rotation_axes``,
    0 = X/omega/rx, 1 = Y/phi/ry, 2 = Z/kappa/rz).
    """
    if model == "affine":
        C, xc = transform.paper_form()
        vals = {f"a{i + 1}{j + 1}": float(C[i, j]) for i in range(3) for j in range(3)}
        vals.update(zip(("tx", "ty", "tz"), map(float, transform.translation)))
        vals.update(zip(("xc", "yc", "zc"), map(float, xc)))
        return vals
    if model == "helmert2d":
        return {"tx": float(transform.translation[0]), "ty": float(transform.translation[1]),
                "angle_deg": transform.angle_deg, "scale": transform.scale,  # type: ignore[attr-defined]  # the model's transform
                "ds_ppm": transform.ds_ppm}  # type: ignore[attr-defined]  # the model's transform
    vals = dict(zip(("tx", "ty", "tz"), map(float, transform.translation)))
    if model != "translation":
        h = transform.helmert(convention)  # type: ignore[attr-defined]  # the model's transform
        opk = transform.opk_deg()  # type: ignore[attr-defined]  # the model's transform
        for i in rotation_axes:
            key = ("rx_arcsec", "ry_arcsec", "rz_arcsec")[i]
            vals[key] = float(h[key])
        for i in rotation_axes:
            vals[("omega_deg", "phi_deg", "kappa_deg")[i]] = float(opk[i])
    if model == "similarity":
        vals["scale"] = transform.scale  # type: ignore[attr-defined]  # the model's transform
        vals["ds_ppm"] = transform.ds_ppm  # type: ignore[attr-defined]  # the model's transform
    return vals


@overload
def checked_inverse(transform: Transform) -> Transform: ...
@overload
def checked_inverse(transform: SiteTransform | StoredPipeline) -> StoredPipeline: ...
def checked_inverse(transform: PointMap) -> PointMap:
    """The inverse of ``transform`` (a site calibration's: its PROJ pipeline run
    backwards), refused when it does not exist.

    Raises
    ------
    GeometryError
        A singular (or nearly singular) matrix, or a scale of zero.
    """
    if transform.kind in ("site", "frame", "trimble"):  # PROJ runs them backwards
        return transform.inverse()
    A = cast("Transform", transform).matrix
    if not np.isfinite(A).all():
        raise GeometryError("the transformation holds non-finite values and has no inverse")
    cond = np.linalg.cond(A)
    if not math.isfinite(cond) or cond > MAX_CONDITION:
        raise GeometryError(f"the transformation matrix is singular (condition {cond:.3g}), so "
                            "the transformation has no inverse")
    return transform.inverse()


def transformed(transform: PointMap, coords: ArrayLike, *, label: str = ""
                ) -> NDArray[np.float64]:
    """``transform`` applied to ``coords``, refusing results that are not finite numbers.

    Raises
    ------
    InputError
        A transformed coordinate overflows (a huge scale or coordinate).
    """
    with np.errstate(over="ignore", invalid="ignore"):
        moved = transform.apply(coords)
    bad = ~np.isfinite(moved)
    if bad.any():
        i = int(np.argwhere(bad)[0][0])
        raise InputError(f"point {i + 1} transforms to a coordinate that is not a finite number: "
                         "check the parameters (scale, matrix) and the coordinates",
                         source=label or None)
    return moved
