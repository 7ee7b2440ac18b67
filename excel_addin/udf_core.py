"""What the Excel functions compute, on plain 2-D lists (no xlwings here).

Ranges arrive as 2-D lists with ``None`` or ``""`` for blank cells, optionally
with a header row; results are 2-D lists with a header row and no NaN or inf
(those become empty cells). A coordfit error becomes a one-cell result
holding its message, so the cell shows what to fix instead of ``#VALUE!``.

Examples
--------
>>> m = [["Name", "X", "Y", "Z"], ["a", 0, 0, 0], ["b", 10, 0, 0], ["c", 0, 10, 0],
...      ["d", 0, 0, 10], [None, None, None, None]]
>>> r = [["a", 1, 0, 0], ["b", 11, 0, 0], ["c", 1, 10, 0], ["d", 1, 0, 10]]
>>> round(rms(m, r, "rigid"), 12)
0.0
>>> header, row = transform_points([["p", 5, 5, 5]], m, r, "rigid")
>>> header, [round(v, 9) for v in row]
(['X', 'Y', 'Z'], [6.0, 5.0, 5.0])
"""
from __future__ import annotations

import functools

import numpy as np

import engine
from engine.errors import CoordfitError
from engine.result import UNITS

from engine.result import finite_or_none as clean


def readable_errors(fn):
    """Return a coordfit error as a one-cell table with its message."""
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except CoordfitError as exc:
            return [[f"coordfit error: {exc}"]]
    return wrapper


def _cells(rows) -> list:
    """Result rows as cell values: NaN and inf (and None) become empty cells."""
    return [["" if v is None else v for v in map(clean, row)] for row in rows]


def to_rows(values) -> list:
    """A range value (2-D list, numpy array, or a single row) as a list of row lists."""
    if values is None:
        return []
    if isinstance(values, np.ndarray):
        values = values.tolist()
    if values and not isinstance(values[0], (list, tuple)):
        values = [values]
    # xlwings' numpy converter delivers empty cells as NaN; a cell cannot hold NaN otherwise
    return [["" if v is None or (isinstance(v, float) and v != v) else v for v in row]
            for row in values]


def points(values, label: str) -> engine.PointSet:
    """A PointSet from a Name, X, Y, Z range (header optional, trailing blanks ignored)."""
    return engine.PointSet.from_rows(to_rows(values), label=f"{label} range", blank_rows="error")


def _option(value, default):
    return default if value in (None, "") else value


def _fit(measured, reference, model, solver="svd", mode="name", tolerance=None):
    src, dst = points(measured, "measured"), points(reference, "reference")
    tol = _option(tolerance, None)
    return engine.fit(src, dst, model=_option(model, "similarity"),
                      method=_option(solver, "svd"), match=_option(mode, "name"),
                      tolerance=None if tol is None else float(tol))


@readable_errors
def fit_table(measured, reference, model=None, solver=None) -> list:
    """Parameter table: name, value, std dev, unit; then RMS, sigma0 and n."""
    result = _fit(measured, reference, model, solver)
    rows = [["parameter", "value", "std dev", "unit"]]
    for key, value in result.values.items():
        unit = UNITS.get(key, "")
        rows.append([key, value, result.std.get(key), "" if unit == "unit" else unit])
    rows += [["rms", result.rms, "", ""], ["sigma0", result.sigma0, "", ""],
             ["n_common", result.n_common, "", ""], ["model", result.model, "", ""]]
    return _cells(rows)


@readable_errors
def transform_points(pts, measured, reference, model=None) -> list:
    """The points of ``pts`` (Name, X, Y, Z) in the reference system."""
    result = _fit(measured, reference, model)
    moved = result.transform.apply(points(pts, "points").coords)
    return _cells([["X", "Y", "Z"], *moved.tolist()])


@readable_errors
def transform_with_params(pts, params_table, inverse=False) -> list:
    """The points transformed with a parameter table as ``fit_table`` returns it."""
    transform = transform_from_table(params_table)
    if inverse:
        transform = transform.inverse()
    moved = transform.apply(points(pts, "points").coords)
    return _cells([["X", "Y", "Z"], *moved.tolist()])


def transform_from_table(params_table):
    """Rebuild a transform from a ``fit_table`` parameter table."""
    from engine.rotations import opk_deg_to_matrix
    from engine.transform import Helmert2DTransform, SimilarityTransform, Transform

    values = {}
    for row in to_rows(params_table):
        if row and isinstance(row[0], str) and len(row) > 1:
            values[row[0].strip()] = row[1]
    model = values.get("model", "similarity")
    try:
        get = lambda k, d=0.0: float(values.get(k, d) or d)  # noqa: E731
        if model == "affine":
            A = [[get(f"a{i}{j}") for j in (1, 2, 3)] for i in (1, 2, 3)]
            return Transform(A, [get("tx"), get("ty"), get("tz")])
        if model == "helmert2d":
            return Helmert2DTransform(get("scale", 1.0), get("angle_deg"), get("tx"), get("ty"))
        R = opk_deg_to_matrix(get("omega_deg"), get("phi_deg"), get("kappa_deg"))
        return SimilarityTransform(get("scale", 1.0), R, [get("tx"), get("ty"), get("tz")],
                                   kind=model)
    except (TypeError, ValueError) as exc:
        raise engine.InputError(f"the parameter table has a value that is not a number "
                                f"({exc}): use the table CF_FIT returns") from None


@readable_errors
def residual_table(measured, reference, model=None) -> list:
    """Name pairs, dX, dY, dZ, dS and the outlier flag."""
    result = _fit(measured, reference, model)
    rows = [["measured", "reference", "dX", "dY", "dZ", "dS", "outlier"]]
    for k in range(result.n_common):
        rows.append([result.source_names[k], result.target_names[k], *result.residuals[k],
                     result.ds[k], "yes" if result.outliers[k] else "no"])
    return _cells(rows)


@readable_errors
def match_table(measured, reference, mode=None, tolerance=None) -> list:
    """The pairs found (measured, reference, how, dS) by name, distance or free matching."""
    result = _fit(measured, reference, "similarity", mode=mode, tolerance=tolerance)
    rows = [["measured", "reference", "how", "dS"]]
    rows += [[s, t, h, d] for s, t, h, d in
             zip(result.source_names, result.target_names, result.how, result.ds)]
    return _cells(rows)


@readable_errors
def rms(measured, reference, model=None):
    """RMS of the residual lengths."""
    return clean(_fit(measured, reference, model).rms)
