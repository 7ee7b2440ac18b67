"""The result of a site calibration: a :class:`~coordfit.engine.result.FitResult` whose residuals
are the grid's ``dE, dN`` (horizontal adjustment) and ``dV`` (vertical adjustment),
with both adjustments kept whole (``plane``, ``vertical_fit``) and the JSON's
``horizontal``, ``vertical``, ``projection``, ``geoid`` and ``proj_string``.

Examples
--------
>>> sorted(LIMIT_NOTES)
['scale', 'slope']
"""
from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field, fields, replace
from functools import cached_property
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import residual_columns
from ..errors import InputError
from ..points import PointSet
from ..result import FitResult, finite_or_none, finite_rms
from .adjustments import IN_HORIZONTAL, IN_VERTICAL, CommonRows, marked, spread
from .crs import (
    check_geographic,
    check_geographic_points,
    check_on_site,
    in_axis_order,
    lat_first,
)
from .vertical import SlopeGeometry

if TYPE_CHECKING:
    from ..checkpoints import CheckPoints
    from .pipeline import SiteTransform

LIMIT_NOTES = {
    "scale": "|ds_ppm| of the horizontal adjustment against max_scale_ppm",
    "slope": "inclination sqrt(slope_n_ppm^2 + slope_e_ppm^2) against max_slope_ppm",
}
VERTICAL_VALUES = ("dh", "slope_n_ppm", "slope_e_ppm", "slope_lat_arcsec", "slope_lon_arcsec")


@dataclass
class VerticalFit:
    """The vertical adjustment: values, standard deviations and the statistics per point
    (one observation per point: the elevation)."""

    mode: str
    values: dict
    std: dict
    covariance: np.ndarray          # of (dh, slope_n_ppm, slope_e_ppm)
    sigma0: float
    dof: int
    residuals: np.ndarray           # (n,) dV
    standardized: np.ndarray
    redundancy: np.ndarray
    w: np.ndarray | None
    point_statistic: np.ndarray
    point_critical: float
    w_critical: float
    mdb: np.ndarray | None
    outliers: np.ndarray
    global_test: dict | None
    origin: SlopeGeometry
    theta: np.ndarray               # dh and slopes (radians)
    parameter_cov: np.ndarray | None
    # data snooping: per point, the critical value of the round its verdict rests on
    # (the round that rejected it, else the final one), and that round (1 = all points)
    point_test_critical: np.ndarray | None = None
    snooping_round: np.ndarray | None = None

    @property
    def slope_ppm(self) -> float:
        """The plane's inclination, ``sqrt(slope_n² + slope_e²)`` in ppm."""
        return float(np.hypot(self.values["slope_n_ppm"], self.values["slope_e_ppm"]))


def _limit(value: float, limit: float | None) -> dict | None:
    if limit is None:
        return None
    return {"value": float(value), "limit": float(limit), "passed": bool(abs(value) <= limit)}


@dataclass
class SiteResult(FitResult):
    """A site calibration (model ``site``).

    Attributes
    ----------
    plane : FitResult
        The horizontal adjustment (``helmert2d`` from the projected points to the grid).
    vertical_fit : VerticalFit or None
        The vertical adjustment (None with ``vertical = none``).
    limits : dict
        ``scale`` and ``slope`` verdicts (None where no limit is set).
    """

    plane: FitResult = field(kw_only=True)  # always given (combine)
    vertical_fit: VerticalFit | None = None
    limits: dict = field(default_factory=dict)
    calibration_points: list = field(default_factory=list)  # the JSON's, for a .dc/.cal
    # each common point's Use mark (Y, H, V) when some are in one adjustment only; the
    # per-point arrays then have a row per common point, NaN in the adjustment it is not in
    uses: tuple = ()
    if TYPE_CHECKING:
        transform: SiteTransform  # type: ignore[assignment]  # a site calibration's own

    @classmethod
    def combine(cls, plane: FitResult, vfit: VerticalFit | None, transform: SiteTransform,
                warnings: Iterable[str] = (), *, max_scale_ppm: float | None = None,
                max_slope_ppm: float | None = None, units: dict[str, str | None] | None = None,
                check: CheckPoints | None = None, points: list | None = None,
                rows: CommonRows | None = None) -> SiteResult:
        """The site result of the two adjustments, with the job's ``units`` and ``check``
        points (:class:`~coordfit.engine.checkpoints.CheckPoints`), the calibration's
        ``points`` (the JSON's ``calibration_points``) and, when some points are in one
        adjustment only, the ``rows`` of every common point."""
        base = {f.name: getattr(plane, f.name) for f in fields(FitResult)}
        base.update(units=units, check=plane.check if check is None else check)
        if rows is not None:
            base.update(_spread_plane(plane, rows))
            vfit = None if vfit is None else _spread_vertical(vfit, rows.vertical)
        residuals = np.array(base["residuals"], dtype=float)
        values, std = dict(plane.values), dict(plane.std)
        if vfit is not None:
            residuals[:, 2] = vfit.residuals
            dims = 3
            base.update(
                standardized=np.fmax(base["standardized"], vfit.standardized),
                outliers=base["outliers"] | vfit.outliers,
                redundancy=_stacked(base["redundancy"], vfit.redundancy),
                w=_stacked(base["w"], vfit.w), mdb=_stacked(base["mdb"], vfit.mdb))
            values.update({k: vfit.values[k] for k in VERTICAL_VALUES})
            std.update({k: v for k, v in vfit.std.items() if k in VERTICAL_VALUES})
        else:
            dims = 2
        ds = np.sqrt(np.nansum(residuals[:, :dims] ** 2, axis=1))
        notes = list(plane.notes) + [
            "site calibration: dX, dY, dZ are dE, dN (horizontal adjustment) and dV "
            "(vertical); the overall sigma0 and dof are the horizontal adjustment's"]
        if check is not None:
            notes += check.notes()
        base.update(model="site", transform=transform, residuals=residuals, ds=ds, centroid=None,
                    rms=float(np.sqrt(np.mean(ds * ds))) if len(ds) else float("nan"),
                    sum_sq=float(ds @ ds), values=values, std=std,
                    warnings=list(plane.warnings) + list(warnings), notes=notes)
        limits = {"scale": _limit(plane.values["ds_ppm"], max_scale_ppm),
                  # a shift has no slope: its limit passes at 0
                  "slope": _limit(vfit.slope_ppm if vfit.mode == "plane" else 0.0,
                                  max_slope_ppm) if vfit is not None else None}
        return cls(**base, plane=plane, vertical_fit=vfit, limits=limits,
                   calibration_points=list(points or ()),
                   uses=() if rows is None else rows.marks)

    # --- the rows of points in one adjustment only ----------------------------------------
    @property
    def in_horizontal(self) -> np.ndarray:
        """Which common points are in the horizontal adjustment (Use Y or H)."""
        return marked(self.uses or ("Y",) * self.n_common, IN_HORIZONTAL)

    @property
    def in_vertical(self) -> np.ndarray:
        """Which common points are in the vertical adjustment (Use Y or V)."""
        if self.vertical_fit is None:
            return np.zeros(self.n_common, dtype=bool)
        return marked(self.uses or ("Y",) * self.n_common, IN_VERTICAL)

    @property
    def horizontal_outliers(self) -> np.ndarray:
        """The horizontal adjustment's flags, a row per common point."""
        flags = np.asarray(self.plane.outliers, dtype=bool)
        return spread(flags, self.in_horizontal) if self.uses else flags  # type: ignore[return-value]  # flags given

    @cached_property
    def point_redundancy(self) -> np.ndarray | None:
        """Redundancy of each point: the sum over the coordinates of the adjustments it is
        in."""
        if self.redundancy is None:
            return None
        if not self.uses:
            return super().point_redundancy
        return np.nansum(self.redundancy, axis=1)

    # --- what the transform does to coordinates ---------------------------------------
    @property
    def measured_unit_factor(self) -> float:
        return 1.0  # degrees and metres: no unit conversion

    def measured_points(self, points: PointSet) -> PointSet:
        """``points`` with columns titled lat, lon in the measured CRS's axis order
        (:func:`coordfit.engine.site.fit.in_axis_order`); a table titled as a grid (E, N)
        is refused."""
        check_geographic_points(points)
        points = in_axis_order(points, self.transform.crs)
        if self.transform.area is not None:
            check_on_site(points, 0 if lat_first(self.transform.crs) else 1, self.transform.area)
        return points

    def moved(self, coords: ArrayLike, *, label: str = "") -> NDArray[np.float64]:
        """Measured latitude, longitude, height (as given) on the grid."""
        coords = np.asarray(coords, dtype=float).reshape(-1, 3)
        check_geographic(PointSet.from_array(coords, label=label), self.transform.crs,
                         numbered=True)
        return self.transform.apply(coords)

    def proj_string(self) -> str:
        """The one PROJ pipeline from the measured coordinates as given to the grid."""
        return self.transform.proj_string()

    def matrix_4x4(self) -> list:
        """No 4x4 matrix maps latitude, longitude, height to the grid (the projection is
        not linear); the JSON's ``matrix_4x4`` is the horizontal adjustment's, acting on
        the projected points.

        Raises
        ------
        InputError
        """
        raise InputError("a site calibration is no 4x4 matrix (the map projection is not "
                         "linear): use its PROJ pipeline (proj_string)")

    def inverse_parameters(self) -> dict | None:
        return self.plane.inverse_parameters()

    def mdb_effect(self) -> tuple[list, np.ndarray | None]:
        names, effect = self.plane.mdb_effect()
        if effect is None or not self.uses:
            return names, effect
        return names, spread(effect, self.in_horizontal)

    def transformed_precision(self, coords: ArrayLike, variances: ArrayLike | None = None
                              ) -> list[dict]:
        """``sx, sy`` and the ellipse from the horizontal adjustment, ``sz`` from the
        vertical one, at measured points as given (and their own variances)."""
        T = self.transform
        lonlat = T.geographic(coords)
        projected = np.column_stack([T.projected(lonlat), lonlat[:, 2] / T.metres])
        if variances is not None:  # metres squared: in the grid's unit
            variances = np.asarray(variances, dtype=float) / T.metres ** 2
        if variances is not None and np.ndim(variances) == 2 and T.crs.axis_info[0].direction \
                .lower() == "north":
            variances = np.asarray(variances)[:, [1, 0, 2]]
        rows = self.plane.transformed_precision(projected, variances)
        v = self.vertical_fit
        if v is None:
            return rows
        u, e = T.arms(lonlat)
        A = np.column_stack([np.ones(len(u)), u, e])[:, : len(v.theta)]
        cov = v.parameter_cov
        var = (np.einsum("ki,ij,kj->k", A, cov, A) if cov is not None
               else np.full(len(u), np.nan))
        if variances is not None:
            own = np.asarray(variances, dtype=float)
            var = var + (own[:, 2] if own.ndim == 2 else own)
        for row, sz in zip(rows, np.sqrt(np.clip(var, 0.0, None))):
            row["sz"] = float(sz)
        return rows

    # --- the JSON ------------------------------------------------------------------------
    def horizontal_block(self) -> dict:
        """The JSON's ``horizontal``."""
        p = self.plane
        return {"tx": p.values["tx"], "ty": p.values["ty"], "rotation_deg": p.values["angle_deg"],
                "scale": p.values["scale"], "ds_ppm": p.values["ds_ppm"],
                "std": {("rotation_deg" if k == "angle_deg" else k): v
                        for k, v in p.std.items()},
                "sigma0": p.sigma0, "dof": p.dof, "points": p.n_common,
                "global_test": p.global_test, "rms_dH": p.rms_axes["h"],
                "max_scale_ppm": self.limits.get("scale"),
                "note": "grid = s R(rotation) (E, N) + (tx, ty): E, N the projected measured "
                        "points; rotation counter-clockwise"}

    def vertical_block(self) -> dict:
        """The JSON's ``vertical``."""
        v = self.vertical_fit
        if v is None:
            return {"mode": "none", "note": "heights pass through unadjusted"}
        out = {"mode": v.mode, **{k: v.values[k] for k in (
            "dh", "slope_lat_arcsec", "slope_lon_arcsec", "slope_n_ppm", "slope_e_ppm",
            "origin_lat", "origin_lon")}}
        names = ["dh", "slope_n_ppm", "slope_e_ppm"][: len(v.theta)]
        out.update(std=v.std, sigma0=v.sigma0, dof=v.dof,
                   points=int(np.isfinite(v.residuals).sum()), global_test=v.global_test,
                   covariance={"names": names,
                               "matrix": v.covariance[: len(names), : len(names)].tolist()},
                   w_critical=v.w_critical, point_critical=v.point_critical,
                   rms_dV=finite_or_none(finite_rms(v.residuals)),
                   max_slope_ppm=self.limits.get("slope"), **self._largest_mdb(v),
                   note="EPSG method 1046 (PROJ vertoffset): elevation = H + dh + "
                        "slope_n rho0 (lat - origin_lat) + slope_e nu0 (lon - origin_lon) "
                        "cos(lat), H = h (or h - N with a geoid)")
        return out

    def _largest_mdb(self, v: VerticalFit) -> dict:
        """The largest vertical MDB and its point: the smallest vertical blunder the test
        detects (with the power beta0) at every point."""
        mdb = np.asarray(v.mdb if v.mdb is not None else [], dtype=float)
        if not len(mdb) or not np.isfinite(mdb).any():
            return {"max_mdb": None, "max_mdb_point": None}
        k = int(np.nanargmax(mdb))
        return {"max_mdb": float(mdb[k]), "max_mdb_point": self.source_names[k]}

    def to_dict(self) -> dict:
        """The JSON of the plane model's keys, with the site's residuals and blocks."""
        out = self.plane.to_dict()
        T = self.transform
        out["helmert2d"]["note"] = ("angle counter-clockwise; acts on the projected measured "
                                    "points (see projection)")
        out.update({
            "model": "site", "n_common": self.n_common, "parameters": self.values,
            "std": self.std, "rms": self.rms,
            "sum_sq": self.sum_sq, "rms_axes": self.rms_axes,
            "residuals": residual_columns.json_rows(self),
            "measured_crs": T.crs.name,
            "measured_axis_order": ("latitude, longitude, height" if lat_first(T.crs)
                                    else "longitude, latitude, height"),
            "horizontal": self.horizontal_block(), "vertical": self.vertical_block(),
            "projection": T.projection.proj_string, "projection_name": T.projection.name,
            "geoid": T.geoid_name, "geoid_sha256": T.geoid_sha256,
            "proj_string": self.proj_string(),
            "calibration_points": self.calibration_points,
            "calibration_area": None if T.area is None else dict(
                zip(("lat", "lon", "radius_m"), T.area)),
            "matrix_4x4_note": "matrix_4x4 and inverse act on the projected points (E, N); "
                               "proj_string goes from the measured points as given",
            "check_points": residual_columns.json_rows(self, check=True),
            "excluded": list(self.excluded),
            "check_rms": self.check.rms if len(self.check) else None,
            "unmatched_source": self.alone[0], "unmatched_target": self.alone[1],
            "units": self.units or {"measured": "deg", "reference": "m", "results": "m"},
            "warnings": list(self.warnings), "notes": list(self.notes),
        })
        data = out["data_snooping"]
        data["suspect"] = self.suspect
        return finite_or_none(out)


# the per-point arrays of an adjustment: a row per point in it
PLANE_PER_POINT = ("residuals", "ds", "standardized", "outliers", "redundancy", "w",
                   "point_statistic", "mdb", "point_test_critical", "snooping_round",
                   "_standardized_components")
VERTICAL_PER_POINT = ("residuals", "standardized", "redundancy", "w", "point_statistic",
                      "mdb", "outliers", "point_test_critical", "snooping_round")


def _spread_plane(plane: FitResult, rows: CommonRows) -> dict:
    """The horizontal adjustment's per-point fields with a row per common point."""
    keep = rows.horizontal
    out: dict[str, Any] = {name: spread(getattr(plane, name), keep) for name in PLANE_PER_POINT}
    out.update(source_names=rows.source_names, target_names=rows.target_names,
               how=list(rows.how), target_coords=rows.target_coords)
    if plane.robust is not None:
        out["robust"] = {**plane.robust, "weights": spread(plane.robust["weights"], keep)}
    return out


def _spread_vertical(vfit: VerticalFit, keep: np.ndarray) -> VerticalFit:
    """The vertical adjustment with a row per common point."""
    spread_out: dict[str, Any] = {name: spread(getattr(vfit, name), keep)
                                  for name in VERTICAL_PER_POINT}
    return replace(vfit, **spread_out)


def _stacked(plane_part, vertical_part):
    """Per-coordinate arrays (n, 2) and (n,) side by side as (n, 3)."""
    if plane_part is None or vertical_part is None:
        return plane_part
    return np.column_stack([plane_part, vertical_part])
