"""The fit result: transform, pairs, residuals, statistics, and its JSON form.

Examples
--------
>>> from coordfit import engine
>>> a = engine.PointSet.from_array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
>>> r = engine.fit(a, a, model="rigid")
>>> r.n_common, round(r.values["tx"], 12), r.model
(4, 0.0, 'rigid')
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from typing import TYPE_CHECKING, overload

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import residual_columns
from .checkpoints import CheckPoints
from .errors import GeometryError
from .exports import matrix_4x4, proj_string
from .models import ModelSpec
from .parameters import checked_inverse, parameter_values, transformed
from .precision import precision_rows, transformed_covariance
from .solvers.normal import point_blocks
from .stats import point_redundancy, weight_blocks
from .transform import Helmert2DTransform, SimilarityTransform, Transform
from .units import factor

if TYPE_CHECKING:
    from .frames import Frame, LocalFrame
    from .points import PointSet
    from .robust import RobustInfo
    from .solvers.normal import Linearisation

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
         "scale": "", "ds_ppm": "ppm",
         "dh": "unit", "slope_n_ppm": "ppm", "slope_e_ppm": "ppm", "slope_lat_arcsec": "arcsec",
         "slope_lon_arcsec": "arcsec"}


PAPER_FORM_MISSING = ("the form X_A = C (X_B - X_C) does not exist: the matrix A is singular "
                      "(the target points are planar), so X_C is undefined; "
                      "target = A source + t holds")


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
        Possible outliers: rejected by a round of data snooping's point test, or,
        only when ``outlier_threshold`` is given, ``standardized > outlier_threshold``.
        Never removed from the estimate.
    point_statistic, point_test_critical : ndarray, shape (n,)
        The point test on which each verdict rests: for a flagged point that of the
        snooping round that rejected it, for the others the final round's.
    snooping_round : ndarray of int, shape (n,)
        That round's number (1 = the adjustment of all points).
    snooping : dict
        ``rounds``, and the ``first_round`` and ``final_round`` sigma0, dof, global test.
    """

    model: str
    method: str
    match: str
    spec: ModelSpec
    transform: Transform
    source_names: tuple
    target_names: tuple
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
    outlier_threshold: float | None
    unmatched_source: list
    unmatched_target: list
    convention: str = "position_vector"
    iterations: int | None = None
    history: list = field(default_factory=list)
    warnings: list = field(default_factory=list)
    weighted: bool = False
    notes: list = field(default_factory=list)
    target_coords: np.ndarray | None = None
    sigma0_apriori: float | None = None
    alpha: float = 0.05
    alpha0: float = 0.001
    beta0: float = 0.80
    global_test: dict | None = None
    redundancy: np.ndarray | None = None        # (n, dims) redundancy numbers
    w: np.ndarray | None = None                 # (n, dims) Baarda w or Pope tau
    w_kind: str = "tau"
    w_critical: float = float("nan")
    point_statistic: np.ndarray | None = None   # (n,) point test
    point_critical: float = float("nan")
    mdb: np.ndarray | None = None               # (n, dims) minimal detectable bias
    point_test_critical: np.ndarray | None = None  # (n,) critical value of each verdict's round
    snooping_round: np.ndarray | None = None    # (n,) the round that decided each point
    snooping: dict | None = None                # rounds, first and final round's sigma0, test
    covariance: tuple = ((), None)              # (names, matrix) of the reported values
    centroid: dict | None = None                # Molodensky-Badekas translation
    robust: RobustInfo | None = None            # method, constant, iterations, weights
    units: dict[str, str | None] | None = None  # measured, reference, results (unit names)
    check: CheckPoints = field(default_factory=CheckPoints.none)  # left out of the fit
    excluded: tuple = ()  # points the tests flagged and the fit then left out (check points)
    frame: Frame | None = None  # the tables' CRSs and the residuals' local frame
    _standardized_components: np.ndarray | None = None
    _parametrization: Linearisation | None = None  # for the precision of transformed points
    _qxx: np.ndarray | None = None
    _weights: np.ndarray | None = None
    _value_jacobian: np.ndarray | None = None  # d value / d theta, rows as covariance names
    _parameter_cov: np.ndarray | None = None

    MDB_TIE_RTOL = 1e-9  # MDBs of a point this close count as equal

    def mdb_effect(self) -> tuple[list, np.ndarray | None]:
        """Effect on the reported values of a bias of the size of each point's largest
        minimal detectable bias (in that coordinate): (names, array (n, values)).

        Where several coordinates of a point share the largest MDB (within
        :attr:`MDB_TIE_RTOL`, as in translation, affine or unweighted plane models),
        each value's effect is the largest over those coordinates, so the answer does not
        depend on rounding.
        """
        return self._mdb_effect

    @cached_property
    def _mdb_effect(self) -> tuple[list, np.ndarray | None]:
        param, D = self._parametrization, self._value_jacobian
        if param is None or D is None or self.mdb is None or not param.n_params:
            return [], None
        names = list(self.covariance[0])
        Qxx = self._qxx
        mdb = np.nan_to_num(self.mdb, nan=0.0)
        n, dims = mdb.shape
        largest = mdb.max(axis=1)
        W = weight_blocks(self._weights, n, dims)
        effect = np.zeros((n, len(names)))
        theta = np.zeros(param.n_params)
        for rows in point_blocks(n):
            J = param.jacobian(theta, rows)                           # (k, d, u)
            JW = np.einsum("kiu,kij->kju", J, W[rows])                # row j: J_kᵀ W_k e_j
            for axis in range(dims):
                tied = mdb[rows, axis] >= largest[rows] * (1 - self.MDB_TIE_RTOL)
                dtheta = (JW[:, axis] @ Qxx) * (mdb[rows, axis] * tied)[:, None]
                np.maximum(effect[rows], np.abs(dtheta @ D.T), out=effect[rows])
        return names, effect

    @property
    def measured_unit_factor(self) -> float:
        """What the measured coordinates, as given, were multiplied by before the fit."""
        units = self.units or {}
        return factor(units.get("measured"), units.get("reference"))

    def measured_points(self, points: PointSet) -> PointSet:
        """``points`` of the measured system as :meth:`moved` takes their coordinates (a
        site calibration, or a fit from a geographic measured CRS, puts columns titled
        lat, lon into its CRS's axis order)."""
        return points if self.frame is None else self.frame.measured_points(points)

    def moved(self, coords: ArrayLike, *, label: str = "") -> NDArray[np.float64]:
        """Measured coordinates, as given (in the measured unit or CRS), in the reference
        system (its CRS as given, for a fit between CRSs)."""
        coords = np.asarray(coords, dtype=float)
        frame = self.frame
        if frame is not None and frame.converts:
            return frame.fit_in_reference(transformed(self.transform,
                                                      frame.measured_in_fit(coords),
                                                      label=label))
        return transformed(self.transform, coords * self.measured_unit_factor, label=label)

    def proj_string(self) -> str:
        """The PROJ pipeline of the transformation (see :mod:`coordfit.engine.exports`); for
        a fit between CRSs, from the measured CRS as given to the reference CRS as given."""
        units = self.units or {}
        step = proj_string(self.transform, self.convention, units.get("measured"),
                           units.get("reference"))
        if self.frame is not None and self.frame.converts:
            return self.frame.pipeline(step)
        return step

    @property
    def local_frame(self) -> LocalFrame | None:
        """The local east-north-up frame of the residuals (a geocentric reference), or None."""
        return None if self.frame is None else self.frame.local

    @cached_property
    def enu(self) -> NDArray[np.float64] | None:
        """The residuals as dE, dN, dU in :attr:`local_frame` (None without one)."""
        local = self.local_frame
        return None if local is None else local.enu(self.residuals)

    @property
    def dv(self) -> NDArray[np.float64]:
        """The vertical residual of each point: dU in :attr:`local_frame` (a geocentric
        reference), else dZ."""
        enu = self.enu
        return np.asarray(self.residuals[:, 2] if enu is None else enu[:, 2], dtype=float)

    def matrix_4x4(self) -> list:
        """The homogeneous 4x4 matrix, acting on the measured coordinates as given."""
        return matrix_4x4(self.transform, self.measured_unit_factor)

    def inverse_parameters(self) -> dict | None:
        """Parameters of the transformation from the reference back to the measured
        system (in the reference unit), and its 4x4 matrix; None when it is singular."""
        try:
            inverse = checked_inverse(self.transform)
        except GeometryError:
            return None
        axes = self.spec.free_rotation_axes if self.model in ("rigid", "similarity") else ()
        values = parameter_values(inverse, self.model, self.convention, axes)
        # back to the measured unit: the 4x4 matrix includes the conversion
        M = np.array(matrix_4x4(inverse))
        M[:3] /= self.measured_unit_factor
        return {"parameters": values, "matrix_4x4": M.tolist(),
                "note": "reference -> measured; parameters in the reference unit, the matrix "
                        "gives measured coordinates in their own unit"}

    def transformed_precision(self, coords: np.ndarray, variances: ArrayLike | None = None
                              ) -> list[dict]:
        """``sx, sy, sz`` and the horizontal error ellipse of ``transform(coords)``, from the
        parameters' covariance and the points' own variances (sigma², optional). A fit
        between CRSs gives none: its output is in the reference CRS (degrees, for a
        geographic one), its covariance in geocentric axes, as stored parameters do."""
        if (self._parametrization is None or self._parameter_cov is None
                or (self.frame is not None and self.frame.converts)):
            return [{} for _ in range(len(coords))]
        f = self.measured_unit_factor  # the coordinates are in the measured unit
        coords = np.asarray(coords, dtype=float) * f
        variances = None if variances is None else np.asarray(variances) * f * f
        C = transformed_covariance(self._parametrization, self._parameter_cov, self.transform,
                                   coords, variances)
        local = self.local_frame
        return precision_rows(C, None if local is None else local.rotation)

    @property
    def n_common(self) -> int:
        return len(self.source_names)

    @property
    def standardized_components(self) -> np.ndarray | None:
        """Per-coordinate standardized residuals (with the estimated sigma0)."""
        return self._standardized_components

    @cached_property
    def point_redundancy(self) -> np.ndarray | None:
        """Redundancy of each point (the sum over its coordinates)."""
        return None if self.redundancy is None else point_redundancy(self.redundancy)

    @cached_property
    def dh(self) -> NDArray[np.float64]:
        """Horizontal residual lengths ``sqrt(dX² + dY²)`` (``sqrt(dE² + dN²)`` in a local
        frame)."""
        enu = self.enu
        if enu is not None:
            return np.hypot(enu[:, 0], enu[:, 1])
        return np.hypot(self.residuals[:, 0], self.residuals[:, 1])

    @cached_property
    def rms_axes(self) -> dict:
        """RMS of dX, dY, dZ and dH over the points that have them (dZ NaN for
        helmert2d; a site calibration's point in one adjustment only has the other's
        blank)."""
        out = {k: finite_rms(col) for k, col in zip(("x", "y", "z"), self.residuals.T)}
        out["h"] = finite_rms(self.dh)
        return out

    @cached_property
    def suspect(self) -> str | None:
        """The point data snooping would remove first: the largest rejected point test of
        the first round."""
        if self.point_statistic is None or not np.any(self.outliers):
            return None
        first = self.outliers if self.snooping_round is None else (
            self.outliers & (self.snooping_round == 1))
        if not first.any():
            first = self.outliers
        # a flagged point without a statistic (a site's point in the vertical adjustment
        # only) still outranks every point not flagged
        stat = np.where(first, np.nan_to_num(self.point_statistic, nan=0.0), -np.inf)
        return self.target_names[int(np.argmax(stat))]

    def correlation(self) -> np.ndarray | None:
        """Correlation matrix of the reported values (NaN where a value is fixed)."""
        names, cov = self.covariance
        if cov is None:
            return None
        sd = np.sqrt(np.clip(np.diag(cov), 0.0, None))
        with np.errstate(invalid="ignore", divide="ignore"):
            return cov / np.outer(sd, sd)

    @property
    def max_ds(self) -> tuple[float, str]:
        """Largest residual length and the (target) name of its point."""
        k = int(np.argmax(self.ds))
        return float(self.ds[k]), self.target_names[k]

    def _matrix_block(self, matrix) -> dict | None:
        names = list(self.covariance[0])
        return None if matrix is None else {"names": names, "matrix": _nan_list(matrix)}

    @property
    def alone(self) -> tuple[list, list]:
        """Names of the measured and reference points left without a partner, check points
        not counted (they have their own section), points kept out of the fit (Use = N)
        without a name in the other table counted."""
        checked = {*self.check.source_names, *self.check.target_names}
        return ([p for p in self.unmatched_source if p not in checked]
                + list(self.check.alone_source),
                [p for p in self.unmatched_target if p not in checked]
                + list(self.check.alone_target))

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
            "sigma0_apriori": self.sigma0_apriori,
            "global_test": self.global_test,
            "data_snooping": {
                "alpha0": self.alpha0, "beta0": self.beta0,
                "w_test": "baarda_w" if self.w_kind == "w" else "pope_tau",
                "w_critical": self.w_critical, "point_critical": self.point_critical,
                "point_test": ("F(d, inf) of v_k' Qvv_k^-1 v_k / (d sigma0_apriori^2)"
                               if self.w_kind == "w" else
                               "F(d, dof - d) of (Omega_k / d) / ((Omega - Omega_k) / (dof - d))"),
                "suspect": self.suspect,
                **(self.snooping or {})},
            "covariance": self._matrix_block(self.covariance[1]),
            "correlation": self._matrix_block(self.correlation()),
            "centroid_parameters": self.centroid,
            "robust": None if self.robust is None else {
                k: v for k, v in self.robust.items() if k != "weights"},
            "rms_axes": self.rms_axes,
            "residuals": residual_columns.json_rows(self),
            "units": self.units or {"measured": None, "reference": None, "results": None},
            "proj_string": self.proj_string(),
            **({"frame": self.frame.to_dict()} if self.frame is not None
               and self.frame.converts else {}),
            **({"local_frame": self.local_frame.to_dict()} if self.local_frame is not None
               else {}),
            "matrix_4x4": self.matrix_4x4(),
            "inverse": self.inverse_parameters(),
            "check_points": residual_columns.json_rows(self, check=True),
            "excluded": list(self.excluded),
            "check_rms": self.check.rms if len(self.check) else None,
            "unmatched_source": self.alone[0],
            "unmatched_target": self.alone[1],
            "iterations": self.iterations,
            "warnings": list(self.warnings),
            "notes": list(self.notes),
        })
        return finite_or_none(out)


def _nan_list(a) -> list | None:
    return None if a is None else np.asarray(a, dtype=float).tolist()


def finite_rms(values: ArrayLike) -> float:
    """The RMS of the finite ``values`` (NaN when there are none).

    Examples
    --------
    >>> finite_rms([3.0, float("nan"), 4.0]) == (12.5) ** 0.5
    True
    """
    a = np.asarray(values, dtype=float)
    kept = a[np.isfinite(a)]
    return float(np.sqrt(np.mean(kept ** 2))) if len(kept) else float("nan")


@overload
def finite_or_none(obj: dict) -> dict: ...
@overload
def finite_or_none(obj: float | np.floating) -> float | None: ...
@overload
def finite_or_none(obj: object) -> object: ...
def finite_or_none(obj: object) -> object:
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
