"""Stored parameters: rebuild a transform from a fit's JSON object, checked, and apply it safely.

The parameters that count are ``rotation_matrix``, ``scale`` and
``translation`` (``matrix`` and ``translation`` for affine, the ``helmert2d``
block for helmert2d). Every other view the object carries (``helmert``,
``parameters``, ``euler_opk_deg``, ``quaternion``, ``rodrigues``) must agree
with them: a file edited in one place only is refused, never half-used.

Examples
--------
>>> import numpy as np
>>> T = transform_from_dict({"model": "rigid", "scale": 1.0,
...     "rotation_matrix": np.eye(3).tolist(), "translation": [1, 2, 3]})
>>> T([0, 0, 0])
array([1., 2., 3.])
>>> transform_from_dict({"model": "rigid", "scale": 1.0, "translation": [1, 2, 3],
...     "rotation_matrix": [[1, 0, 0], [0, 1, 0], [0, 0, 2]]})
Traceback (most recent call last):
...
coordfit.engine.errors.InputError: the parameter file's rotation_matrix is not a rotation ...
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING, cast

import numpy as np
from numpy.typing import ArrayLike

from .errors import GeometryError, InputError
from .exports import matrix_4x4, proj_string
from .models import MODELS
from .parameters import checked_inverse, parameter_values
from .precision import own_covariance, precision_rows
from .rotations import CONVENTIONS
from .transform import Helmert2DTransform, SimilarityTransform, Transform
from .units import factor

if TYPE_CHECKING:
    from .site.pipeline import StoredPipeline

ORTHONORMAL_TOL = 1e-9       # |R^T R - I|: a stored matrix keeps 15 digits
AGREE_TOL = 1e-8             # relative agreement of the other views with the counting block
_FIX = "use the parameters as coordfit wrote them, unedited"


def transform_from_dict(data: object) -> Transform | StoredPipeline:
    """Rebuild and check the transform of a ``coordfit fit`` JSON object.

    Raises
    ------
    InputError
        Not an object, an unknown model, a missing or non-finite entry, a
        rotation that is not orthonormal or is a reflection, a scale that is
        not positive, or views that disagree with the counting block.
    """
    if not isinstance(data, dict):
        raise InputError(f"the parameter file holds a JSON {_json_kind(data)}, not the object "
                         f"of fitted parameters: {_FIX}")
    model = data.get("model")
    if model not in MODELS:
        raise InputError(f"the parameter file's model is {model!r}: it must be one of "
                         f"{', '.join(MODELS)}; {_FIX}")
    if model == "site":  # the site calibration's modules load for a site file only
        from .site.pipeline import StoredPipeline

        return StoredPipeline.from_dict(data)
    if isinstance(data.get("frame"), dict):  # a fit between CRSs: its pipeline, through PROJ
        from .site.frames import FramePipeline

        plain = cast("Transform", transform_from_dict(
            {k: v for k, v in data.items() if k not in ("frame", "proj_string")}))
        step = proj_string(plain, (data.get("helmert") or {}).get("convention",
                                                                  "position_vector"))
        return FramePipeline.from_frame_dict(data, step)
    if model == "affine":
        A = _array(data, "matrix", (3, 3))
        transform = Transform(A, _array(data, "translation", (3,)))
    elif model == "helmert2d":
        block = data.get("helmert2d")
        if not isinstance(block, dict):
            raise InputError(f"the parameter file lacks a valid 'helmert2d' entry: {_FIX}")
        scale = _positive_scale(block.get("scale"), "helmert2d scale")
        transform = Helmert2DTransform(scale, _number(block, "angle_deg"), _number(block, "tx"),
                                       _number(block, "ty"))
    else:
        R = _array(data, "rotation_matrix", (3, 3))
        error = float(np.abs(R.T @ R - np.eye(3)).max())
        if error > ORTHONORMAL_TOL:
            raise InputError(f"the parameter file's rotation_matrix is not a rotation (its rows "
                             f"are not orthonormal, error {error:.3g}): {_FIX}")
        if np.linalg.det(R) < 0:
            raise InputError(f"the parameter file's rotation_matrix is a reflection "
                             f"(determinant -1), not a rotation: {_FIX}")
        scale = _positive_scale(data.get("scale"), "scale")
        if model in ("rigid", "translation") and abs(scale - 1.0) > 1e-12:
            raise InputError(f"the parameter file's scale is {scale!r}, but the {model} model "
                             f"has scale 1: {_FIX}")
        transform = SimilarityTransform(scale, R, _array(data, "translation", (3,)), kind=model)
    _check_views(data, transform, model)
    return transform


PRECISION_PARAMETERS = {
    "similarity": ("tx", "ty", "tz", "rx_arcsec", "ry_arcsec", "rz_arcsec", "ds_ppm"),
    "rigid": ("tx", "ty", "tz", "rx_arcsec", "ry_arcsec", "rz_arcsec"),
    "translation": ("tx", "ty", "tz"),
    "helmert2d": ("tx", "ty", "angle_deg", "scale"),
    "affine": tuple(f"a{i}{j}" for i in (1, 2, 3) for j in (1, 2, 3)) + ("tx", "ty", "tz"),
}


def stored_precision(data: dict, coords: ArrayLike, variances: ArrayLike | None = None
                     ) -> list[dict] | None:
    """``sx, sy, sz`` and error ellipses of points transformed with a fit's JSON object,
    from its ``covariance`` block (None when the file has none)."""

    block = data.get("covariance") if isinstance(data, dict) else None
    if not isinstance(block, dict) or isinstance(data.get("frame"), dict):
        # a fit between CRSs: its covariance is of geocentric parameters, not of these axes
        return None
    names, matrix = block.get("names"), block.get("matrix")
    try:
        cov = np.array(matrix, dtype=float)
    except (TypeError, ValueError):
        return None
    if not isinstance(names, list) or cov.shape != (len(names), len(names)):
        return None
    model = data["model"]
    if model not in PRECISION_PARAMETERS:  # the site calibration's precision is its fit's
        return None
    values = dict(data.get("parameters") or {})
    used = [k for k in PRECISION_PARAMETERS[model] if k in names and k in values]
    if not used or not np.isfinite(cov).all():
        return None
    idx = [names.index(k) for k in used]
    cov = cov[np.ix_(idx, idx)]
    convention = (data.get("helmert") or {}).get("convention", "position_vector")

    def build(vals):
        v = {**values, **vals}
        if model == "affine":
            A = [[v[f"a{i}{j}"] for j in (1, 2, 3)] for i in (1, 2, 3)]
            return Transform(A, [v["tx"], v["ty"], v["tz"]])
        if model == "helmert2d":
            return Helmert2DTransform(v["scale"], v["angle_deg"], v["tx"], v["ty"])
        if convention not in CONVENTIONS:
            return None
        return SimilarityTransform.from_helmert(
            v["tx"], v["ty"], v["tz"], v.get("rx_arcsec", 0.0), v.get("ry_arcsec", 0.0),
            v.get("rz_arcsec", 0.0), v.get("ds_ppm", 0.0), convention)

    base = {k: float(values[k]) for k in used}
    X = np.asarray(coords, dtype=float)
    D = np.zeros((len(X), 3, len(used)))
    for j, k in enumerate(used):
        h = 1e-3 if k.endswith(("_arcsec", "_ppm")) else 1e-6
        hi, lo = build({**base, k: base[k] + h}), build({**base, k: base[k] - h})
        if hi is None:
            return None
        D[:, :, j] = (hi.apply(X) - lo.apply(X)) / (2 * h)
    C = np.einsum("kiu,uv,kjv->kij", D, cov, D)
    if variances is not None:
        C = C + own_covariance(build(base).matrix, variances)
    return precision_rows(C)


def geographic_output(data: dict, inverse: bool = False) -> bool:
    """Whether applying the stored parameters ``data`` (forward, or ``inverse``) gives
    latitude and longitude: a site calibration backwards, a fit between CRSs into a
    geographic one.

    Examples
    --------
    >>> geographic_output({"model": "site"}, inverse=True), geographic_output({"model": "rigid"})
    (True, False)
    """
    if data.get("model") == "site":
        return inverse
    frame = data.get("frame")
    name = frame.get("measured_crs" if inverse else "reference_crs") \
        if isinstance(frame, dict) else None
    if not name:
        return False
    from .site.frames import frame_crs  # pyproj: for a fit between CRSs only

    try:
        return bool(frame_crs(str(name), "measured_crs").is_geographic)
    except InputError:
        return False


def unit_factor(data: dict) -> float:
    """What measured coordinates are multiplied by before a stored transformation acts on
    them: the ratio of the ``units`` the fit was made with.

    Examples
    --------
    >>> unit_factor({"units": {"measured": "mm", "reference": "m"}})
    0.001
    >>> unit_factor({"units": {"measured": None, "reference": None}})
    1.0
    >>> unit_factor({})
    Traceback (most recent call last):
    ...
    coordfit.engine.errors.InputError: the parameter file does not state its units ...

    Raises
    ------
    InputError
        No ``units`` entry (what the parameters act on cannot be known), or units
        that are not a pair of known unit names.
    """
    units = data.get("units") if isinstance(data, dict) else None
    if isinstance(data, dict) and data.get("model") == "site" and isinstance(units, dict):
        return 1.0  # a calibration takes degrees and metres and gives its grid unit itself
    if units is None:
        raise InputError("the parameter file does not state its units (an entry units with "
                         "measured and reference), so the unit of the points it transforms "
                         f"cannot be known: {_FIX}")
    if not isinstance(units, dict):
        raise InputError("the parameter file's units must be an object with measured and "
                         "reference units")
    return factor(units.get("measured"), units.get("reference"))


# ---------------------------------------------------------------------- helpers
def _json_kind(value) -> str:
    return {list: "list", str: "string", type(None): "null", bool: "true/false",
            int: "number", float: "number"}.get(type(value), type(value).__name__)


def _array(data: dict, key: str, shape) -> np.ndarray:
    try:
        values = np.array(data[key], dtype=float)
    except (KeyError, TypeError, ValueError):
        raise InputError(f"the parameter file lacks a valid {key!r} entry: {_FIX}") from None
    if values.shape != shape or not np.isfinite(values).all():
        raise InputError(f"the parameter file lacks a valid {key!r} entry: {_FIX}")
    return values


def _number(block: dict, key: str) -> float:
    value = block.get(key)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise InputError(f"the parameter file lacks a valid {key!r} entry: {_FIX}")
    return float(value)


def _positive_scale(value, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(f"the parameter file lacks a valid {name!r} entry: {_FIX}")
    if not math.isfinite(value) or value <= 0:
        raise InputError(f"the parameter file's {name} is {value!r}: a scale must be a positive "
                         f"number; {_FIX}")
    return float(value)


def _check_views(data: dict, transform: Transform, model: str) -> None:
    """Refuse views (helmert, parameters, angles, quaternion) that disagree with the matrix."""

    counting = ("matrix and translation" if model == "affine" else "helmert2d block"
                if model == "helmert2d" else "rotation_matrix, scale and translation")
    expected = {}
    helmert = data.get("helmert")
    convention = "position_vector"
    if isinstance(helmert, dict) and helmert.get("convention") in CONVENTIONS:
        convention = helmert["convention"]
    if isinstance(transform, SimilarityTransform) and model != "helmert2d":
        if isinstance(helmert, dict):
            ref = transform.helmert(convention)
            expected["helmert"] = {k: (helmert.get(k), ref[k]) for k in ref if k != "convention"
                                   and k in helmert}
        for key, view in (("euler_opk_deg", transform.opk_deg),
                          ("rodrigues", transform.rodrigues)):
            if data.get(key) is not None:
                expected[key] = _elementwise(data[key], view().tolist())
        q = data.get("quaternion")
        if q is not None:
            q_ref = transform.quaternion()
            q_got = _listed(q)
            if len(q_got) == 4 and all(_agrees(g, -r) for g, r in zip(q_got, q_ref)):
                q_ref = -q_ref  # q and -q are the same rotation
            expected["quaternion"] = _elementwise(q, q_ref.tolist())
    params = data.get("parameters")
    if isinstance(params, dict):
        ref = parameter_values(transform, model, convention)
        expected["parameters"] = {k: (params[k], ref[k]) for k in ref if k in params}
    expected.update(_exported_views(data, transform, convention))
    for block, pairs in expected.items():
        for key, (got, want) in pairs.items():
            if not _agrees(got, want):
                raise InputError(
                    f"the parameter file's {block} block disagrees with its {counting} "
                    f"({key}: {got!r} against {_shown(want)}): the file was edited in one "
                    "place; "
                    f"coordfit uses the {counting}, so edit those (and delete the other views) "
                    "or use the file as a fit wrote it")


def _exported_views(data: dict, transform: Transform, convention: str) -> dict:
    """The views for other software (``matrix_4x4``, ``inverse``, ``proj_string``) that
    the file holds, each paired with what the counting block gives."""
    units: dict = data["units"] if isinstance(data.get("units"), dict) else {}
    f = factor(units.get("measured"), units.get("reference"))
    views: dict = {}
    if data.get("matrix_4x4") is not None:
        views["matrix_4x4"] = _elementwise(_flat(data["matrix_4x4"]),
                                           _flat(matrix_4x4(transform, f)))
    inverse = data.get("inverse")
    if inverse is not None:
        if not isinstance(inverse, dict) or set(inverse) - {"parameters", "matrix_4x4", "note"}:
            views["inverse"] = {"entries": (None, 0.0)}
        else:
            try:
                M = np.array(matrix_4x4(checked_inverse(transform)))
            except GeometryError:
                M = None
            if M is not None and inverse.get("matrix_4x4") is not None:
                M[:3] /= f
                views["inverse"] = _elementwise(_flat(inverse["matrix_4x4"]), _flat(M.tolist()))
    text = data.get("proj_string")
    if text is not None:
        want = proj_string(transform, convention, units.get("measured"), units.get("reference"))
        views["proj_string"] = _same_proj(text, want)
    return views


def _shown(want) -> str:
    return f"{want:.12g}" if isinstance(want, float) else repr(want)


def _flat(rows) -> list:
    """A matrix (nested lists) as one list; anything else as given, to disagree."""
    if isinstance(rows, (list, tuple)) and all(isinstance(r, (list, tuple)) for r in rows):
        return [v for r in rows for v in r]
    return [rows]


def _same_proj(got: object, want: str) -> dict:
    """A PROJ string against the expected one, token by token: numbers agree within
    :data:`AGREE_TOL`, every other token is equal."""
    tokens = str(got).split()
    expected = want.split()
    if len(tokens) != len(expected):
        return {"steps": (len(tokens), float(len(expected)))}
    pairs: dict = {}
    for k, (a, b) in enumerate(zip(tokens, expected)):
        key_a, _, value_a = a.partition("=")
        key_b, _, value_b = b.partition("=")
        try:
            number = float(value_b)
        except ValueError:
            number = None
        if key_a != key_b or number is None:
            if a != b:
                pairs[key_b.lstrip("+") or k] = (a, b)
            continue
        try:
            pairs[key_b.lstrip("+")] = (float(value_a), number)
        except ValueError:
            pairs[key_b.lstrip("+")] = (value_a, number)
    return pairs


def _elementwise(got, want: list) -> dict:
    """Index -> (stored, expected); a stored list of the wrong length disagrees as a whole."""
    got = _listed(got)
    if len(got) != len(want):
        return {"length": (len(got), float(len(want)))}
    return dict(enumerate(zip(got, want)))


def _listed(value) -> list:
    return list(value) if isinstance(value, (list, tuple)) else [value]


def _agrees(got, want) -> bool:
    if want is None or (isinstance(want, float) and not math.isfinite(want)):
        return True  # a view that is undefined here (Rodrigues at 180 degrees)
    if isinstance(got, bool) or not isinstance(got, (int, float)):
        return False
    if not math.isfinite(got):
        return False
    return abs(got - want) <= AGREE_TOL * max(1.0, abs(want))
