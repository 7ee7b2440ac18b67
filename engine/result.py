"""The fit result: transform, pairs, residuals, statistics, and its JSON form.

Examples
--------
>>> from engine.transform import SimilarityTransform
>>> import numpy as np
>>> vals = parameter_values(SimilarityTransform(1.0, np.eye(3), [1, 2, 3]), "rigid")
>>> vals["tx"], vals["rz_arcsec"]
(1.0, 0.0)
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .models import ModelSpec
from .transform import Helmert2DTransform, SimilarityTransform, Transform

CONVENTION_NOTE = (
    "target = s*R*source + t; residual = target - (s*R*source + t); "
    "rodrigues (a,b,c): R = (I-S)^-1 (I+S), S = [[0,-c,b],[c,0,-a],[-b,a,0]]; "
    "euler_opk_deg: R = M^T = Rx(omega) Ry(phi) Rz(kappa), M = M_kappa M_phi M_omega; "
    "quaternion (w,x,y,z); helmert angles exact (PROJ +exact): position_vector "
    "R = Rx(rx) Ry(ry) Rz(rz), coordinate_frame R = Rz(-rz) Ry(-ry) Rx(-rx); "
    "scale = 1 + ds_ppm*1e-6")

# value name -> full turn, for wrapping differences across the +-180 degree cut
ANGULAR = {"omega_deg": 360.0, "phi_deg": 360.0, "kappa_deg": 360.0, "angle_deg": 360.0,
           "rx_arcsec": 1296000.0, "ry_arcsec": 1296000.0, "rz_arcsec": 1296000.0}

UNITS = {"tx": "unit", "ty": "unit", "tz": "unit", "xc": "unit", "yc": "unit", "zc": "unit",
         "rx_arcsec": "arcsec", "ry_arcsec": "arcsec", "rz_arcsec": "arcsec",
         "omega_deg": "deg", "phi_deg": "deg", "kappa_deg": "deg", "angle_deg": "deg",
         "scale": "", "ds_ppm": "ppm"}


PAPER_FORM_MISSING = ("the form X_A = C (X_B - X_C) does not exist: the matrix A is singular "
                      "(the target points are planar), so X_C is undefined; "
                      "target = A source + t holds")


def parameter_values(transform: Transform, model: str, convention: str = "position_vector",
                     rotation_axes=(0, 1, 2)) -> dict:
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
                "angle_deg": transform.angle_deg, "scale": transform.scale,
                "ds_ppm": transform.ds_ppm}
    vals = dict(zip(("tx", "ty", "tz"), map(float, transform.translation)))
    if model != "translation":
        h = transform.helmert(convention)
        opk = transform.opk_deg()
        for i in rotation_axes:
            key = ("rx_arcsec", "ry_arcsec", "rz_arcsec")[i]
            vals[key] = float(h[key])
        for i in rotation_axes:
            vals[("omega_deg", "phi_deg", "kappa_deg")[i]] = float(opk[i])
    if model == "similarity":
        vals["scale"] = transform.scale
        vals["ds_ppm"] = transform.ds_ppm
    return vals


@dataclass
class FitResult:
    """Everything a fit produced; ``to_dict`` gives the JSON contract.

    Attributes
    ----------
    transform : Transform
        Estimated transform from source (measured) to target (reference).
    residuals : ndarray, shape (n, 3)
        ``target - transform(source)`` per common point (dZ NaN for helmert2d).
    ds : ndarray, shape (n,)
        Length of each residual vector (plan length for helmert2d).
    standardized : ndarray, shape (n,)
        Largest absolute standardized residual component of each point.
    outliers : ndarray of bool, shape (n,)
        ``standardized > outlier_threshold``; flagged, never removed.
    """

    model: str
    method: str
    match: str
    spec: ModelSpec
    transform: Transform
    source_names: list
    target_names: list
    how: list
    residuals: np.ndarray
    ds: np.ndarray
    rms: float
    sum_sq: float
    sigma0: float
    dof: int
    values: dict
    std: dict
    standardized: np.ndarray
    outliers: np.ndarray
    outlier_threshold: float
    unmatched_source: list
    unmatched_target: list
    convention: str = "position_vector"
    iterations: int | None = None
    history: list = field(default_factory=list)
    warnings: list = field(default_factory=list)
    weighted: bool = False
    notes: list = field(default_factory=list)
    source_coords: np.ndarray | None = None
    target_coords: np.ndarray | None = None

    @property
    def n_common(self) -> int:
        return len(self.source_names)

    @property
    def max_ds(self) -> tuple[float, str]:
        """Largest residual length and the (target) name of its point."""
        k = int(np.argmax(self.ds))
        return float(self.ds[k]), self.target_names[k]

    def to_dict(self) -> dict:
        """The JSON object of ``coordfit fit --json`` (NaN and inf become null)."""
        T = self.transform
        out = {
            "model": self.model, "method": self.method, "match": self.match,
            "n_common": self.n_common, "conventions": CONVENTION_NOTE,
        }
        if isinstance(T, SimilarityTransform):
            axis, angle = T.axis_angle()
            out.update({
                "scale": T.scale,
                "rotation_matrix": T.rotation.tolist(),
                "translation": T.translation.tolist(),
                "rodrigues": T.rodrigues().tolist(),
                "euler_opk_deg": T.opk_deg().tolist(),
                "quaternion": T.quaternion().tolist(),
                "axis_angle": {"axis": axis.tolist(), "angle_deg": angle},
                "helmert": T.helmert(self.convention),
            })
            if isinstance(T, Helmert2DTransform):
                out["helmert2d"] = {"tx": float(T.translation[0]), "ty": float(T.translation[1]),
                                    "angle_deg": T.angle_deg, "scale": T.scale,
                                    "proj_theta_arcsec": -T.angle_deg * 3600.0,
                                    "note": "angle counter-clockwise; heights pass through"}
        else:
            C, xc = T.paper_form()
            out.update({"scale": None, "matrix": T.matrix.tolist(),
                        "translation": T.translation.tolist(),
                        "paper_form": {"C": C.reshape(-1).tolist(), "xc": xc.tolist(),
                                       "note": "X_A = C (X_B - X_C), C1..C9 row by row"
                                       if T.has_paper_form else PAPER_FORM_MISSING},
                        "rotation_matrix": None, "rodrigues": None, "euler_opk_deg": None,
                        "quaternion": None, "helmert": None})
        out.update({
            "parameters": self.values,
            "rms": self.rms, "sum_sq": self.sum_sq, "sigma0": self.sigma0, "dof": self.dof,
            "std": self.std, "weighted": self.weighted,
            "outlier_threshold": self.outlier_threshold,
            "residuals": [
                {"source": s, "target": t, "how": h, "dx": v[0], "dy": v[1], "dz": v[2],
                 "ds": d, "standardized": z, "outlier": bool(o)}
                for s, t, h, v, d, z, o in zip(self.source_names, self.target_names, self.how,
                                               self.residuals.tolist(), self.ds.tolist(),
                                               self.standardized.tolist(), self.outliers)],
            "unmatched_source": list(self.unmatched_source),
            "unmatched_target": list(self.unmatched_target),
            "iterations": self.iterations,
            "warnings": list(self.warnings),
            "notes": list(self.notes),
        })
        return finite_or_none(out)


def finite_or_none(obj):
    """Replace NaN/inf by None (recursively) and numpy scalars by plain Python values,
    for strict JSON and for spreadsheet cells.

    Examples
    --------
    >>> finite_or_none([1.5, float("nan"), {"a": np.float64(2.0)}])
    [1.5, None, {'a': 2.0}]
    """
    if isinstance(obj, dict):
        return {k: finite_or_none(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [finite_or_none(v) for v in obj]
    if isinstance(obj, (float, np.floating)):
        f = float(obj)
        return f if math.isfinite(f) else None
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj
