"""The transformation in other software's terms: a PROJ pipeline and a 4x4 matrix.

:func:`proj_string` gives what ``pyproj.Transformer.from_pipeline`` (and
``cct``, QGIS) takes: ``+proj=helmert`` for the rigid, similarity and
translation models (``+exact``, in the fit's Helmert convention),
the 2D ``+proj=helmert`` for helmert2d and ``+proj=affine`` for the affine
model. When the measured table is in another unit than the reference, a
``unitconvert`` step comes first. :func:`matrix_4x4` is the homogeneous
matrix CAD and metrology software paste (``[x' 1] = M [x 1]``).

Examples
--------
>>> import numpy as np
>>> from coordfit.engine.transform import SimilarityTransform
>>> T = SimilarityTransform(1.0, np.eye(3), [10.0, 0.0, 0.0], kind="rigid")
>>> proj_string(T)  # doctest: +ELLIPSIS
'+proj=helmert +x=10.0 +y=0.0 +z=0.0 +rx=0.0 +ry=0.0 +rz=0.0 +s=0.0 +exact +convention=...'
>>> matrix_4x4(T)[0]
[1.0, 0.0, 0.0, 10.0]
"""
from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from .transform import Helmert2DTransform, SimilarityTransform, Transform
from .units import factor, proj_unit


def _num(x) -> str:
    """A number as PROJ reads it back exactly (shortest round-trip form, no -0)."""
    return repr(float(x) + 0.0)


def _step(transform: Transform, convention: str) -> str:
    if isinstance(transform, Helmert2DTransform):
        h = transform.helmert()
        return (f"+proj=helmert +x={_num(h['tx'])} +y={_num(h['ty'])} +s={_num(h['scale'])} "
                f"+theta={_num(h['theta_arcsec'])}")
    if isinstance(transform, SimilarityTransform):
        h = transform.helmert(convention)
        return (f"+proj=helmert +x={_num(h['tx'])} +y={_num(h['ty'])} +z={_num(h['tz'])} "
                f"+rx={_num(h['rx_arcsec'])} +ry={_num(h['ry_arcsec'])} +rz={_num(h['rz_arcsec'])} "
                f"+s={_num(h['ds_ppm'])} +exact +convention={convention}")
    A, t = transform.matrix, transform.translation
    terms = " ".join(f"+s{i + 1}{j + 1}={_num(A[i, j])}" for i in range(3) for j in range(3))
    return (f"+proj=affine +xoff={_num(t[0])} +yoff={_num(t[1])} +zoff={_num(t[2])} "
            f"{terms}")


def proj_string(transform: Transform, convention: str = "position_vector",
                measured_unit: str | None = None, reference_unit: str | None = None) -> str:
    """The PROJ string that maps measured coordinates (in ``measured_unit``) to the
    reference system, as coordfit's transform does."""
    step = _step(transform, convention)
    if factor(measured_unit, reference_unit) == 1.0:
        return step
    assert measured_unit is not None and reference_unit is not None  # else the factor is 1
    a, b = proj_unit(measured_unit), proj_unit(reference_unit)
    return (f"+proj=pipeline +step +proj=unitconvert +xy_in={a} +z_in={a} +xy_out={b} "
            f"+z_out={b} +step {step}")


def matrix_text(rows: Iterable[Iterable[float]]) -> str:
    """A matrix as lines of numbers separated by spaces, each exact (as in the PROJ string).

    Examples
    --------
    >>> print(matrix_text([[1.0, -0.0], [0.5, 2.0]]))
    1.0 0.0
    0.5 2.0
    """
    return "\n".join(" ".join(_num(v) for v in row) for row in rows)


def matrix_4x4(transform: Transform, unit_factor: float = 1.0) -> list[list[float]]:
    """The homogeneous 4x4 matrix of ``transform``, acting on coordinates multiplied by
    ``unit_factor`` first (the measured unit's conversion), as nested lists."""
    M = np.eye(4)
    M[:3, :3] = transform.matrix * unit_factor
    M[:3, 3] = transform.translation
    return M.tolist()
