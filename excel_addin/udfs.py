"""coordfit's Excel functions (xlwings): classic UDFs and xlwings Lite / Office.js.

Import them in Excel with the xlwings add-in (UDF Modules: ``excel_addin.udfs``)
or paste the output of ``coordfit lite`` into xlwings Lite. Each function is a
few lines over :mod:`excel_addin.udf_core`; its docstring is its help text in
Excel. Ranges are Name, X, Y, Z (a header row and blank rows at the end are
fine); results spill as dynamic arrays with a header row.
"""
import numpy as np
import xlwings as xw

from . import udf_core

OBJ = {"ndim": 2, "dtype": object}


@xw.func
@xw.arg("measured", np.array, doc="Measured points: Name, X, Y, Z", **OBJ)
@xw.arg("reference", np.array, doc="Reference (design) points: Name, X, Y, Z", **OBJ)
@xw.arg("model", doc="rigid, similarity (default), affine, translation or helmert2d")
@xw.arg("solver", doc="svd (default), rodrigues, iterative or lsq")
def cf_fit(measured, reference, model=None, solver=None):
    """Fit the transformation from measured to reference points: parameter, value, std dev, unit."""
    return udf_core.fit_table(measured, reference, model, solver)


@xw.func
@xw.arg("points", np.array, doc="Points to transform: Name, X, Y, Z", **OBJ)
@xw.arg("measured", np.array, doc="Measured common points: Name, X, Y, Z", **OBJ)
@xw.arg("reference", np.array, doc="Reference common points: Name, X, Y, Z", **OBJ)
@xw.arg("model", doc="rigid, similarity (default), affine, translation or helmert2d")
def cf_transform(points, measured, reference, model=None):
    """Transform points into the reference system with the fit of the common points: X, Y, Z."""
    return udf_core.transform_points(points, measured, reference, model)


@xw.func
@xw.arg("points", np.array, doc="Points to transform: Name, X, Y, Z", **OBJ)
@xw.arg("params_table", np.array, doc="A parameter table as CF_FIT returns it", **OBJ)
@xw.arg("inverse", doc="TRUE to transform from the reference back to the measured system")
def cf_transform_params(points, params_table, inverse=False):
    """Transform points with stored parameters (a CF_FIT table): X, Y, Z."""
    return udf_core.transform_with_params(points, params_table, bool(inverse))


@xw.func
@xw.arg("measured", np.array, doc="Measured points: Name, X, Y, Z", **OBJ)
@xw.arg("reference", np.array, doc="Reference points: Name, X, Y, Z", **OBJ)
@xw.arg("model", doc="rigid, similarity (default), affine, translation or helmert2d")
def cf_residuals(measured, reference, model=None):
    """Residuals per common point: measured, reference, dX, dY, dZ, dS, outlier."""
    return udf_core.residual_table(measured, reference, model)


@xw.func
@xw.arg("measured", np.array, doc="Measured points: Name, X, Y, Z", **OBJ)
@xw.arg("reference", np.array, doc="Reference points: Name, X, Y, Z", **OBJ)
@xw.arg("mode", doc="name (default), distance or free")
@xw.arg("tolerance", doc="Matching tolerance in coordinate units (blank: automatic)")
def cf_match(measured, reference, mode=None, tolerance=None):
    """Common points found by name, distance or free matching: measured, reference, how, dS."""
    return udf_core.match_table(measured, reference, mode, tolerance)


@xw.func
@xw.arg("measured", np.array, doc="Measured points: Name, X, Y, Z", **OBJ)
@xw.arg("reference", np.array, doc="Reference points: Name, X, Y, Z", **OBJ)
@xw.arg("model", doc="rigid, similarity (default), affine, translation or helmert2d")
def cf_rms(measured, reference, model=None):
    """RMS of the residual lengths of the fit (first paper, eq. 18)."""
    return udf_core.rms(measured, reference, model)
