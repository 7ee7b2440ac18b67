"""``fit_site``: GNSS site calibration (localization) from geographic points to a grid.

The measured points (latitude, longitude, ellipsoidal height in the measured CRS)
are carried to the projection's datum by PROJ when it differs, their heights
reduced by a geoid when one is given (``h - N``), and projected. Two adjustments
follow, each with the full statistics of :func:`coordfit.engine.fit`:

* horizontal: the plane Helmert (``helmert2d``, 4 parameters, dof 2n - 4) from the
  projected points to the grid's easting and northing;
* vertical: EPSG method 1046, offset and slopes (``plane``, dof n - 3) or the
  offset alone (``shift``, dof n - 1), from the heights to the grid's elevation
  (:mod:`coordfit.engine.site.vertical`).

Examples
--------
>>> import numpy as np, pyproj
>>> from coordfit.engine.points import PointSet
>>> lat = 50 + np.array([0, 0.01, 0, 0.01, 0.005]); lon = 8 + np.array([0, 0, 0.02, 0.02, 0.01])
>>> utm = pyproj.Transformer.from_crs("EPSG:4937", "EPSG:25832")
>>> e, n, _ = utm.transform(lat, lon, np.zeros(5))
>>> gnss = PointSet.from_array(np.column_stack([lat, lon, np.full(5, 150.0)]), names="abcde")
>>> grid = PointSet.from_array(np.column_stack([e - 400000, n - 5500000, np.full(5, 102.0)]),
...                            names="abcde")
>>> r = fit_site(gnss, grid, crs="EPSG:4937", projection="EPSG:25832", vertical="shift")
>>> round(r.vertical_fit.values["dh"], 6), round(r.plane.values["ds_ppm"], 6)
(-48.0, 0.0)
"""
from __future__ import annotations

import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from ..checkpoints import check_points
from ..errors import GeometryError, InputError
from ..fit import fit, scale_unit_warnings
from ..matching import Pairing, find_pairs
from ..models import ModelSpec
from ..points import PointSet
from ..result import FitResult
from ..statistical_tests import (
    Snooping,
    global_test,
    noncentrality,
    snooping,
    snooping_rounds,
)
from ..stats import adjust
from ..transform import Helmert2DTransform
from ..units import GRID_UNITS, METRES
from . import vertical as vert
from .adjustments import adjustments_of
from .crs import (
    Projection,
    check_geographic,
    check_one_site,
    datum_change,
    distances_m,
    geoid_grid,
    grid_sha256,
    in_axis_order,
    lat_first,
    lon_span,
    measured_crs,
    proj_search_path,
    projection_of,
    site_centre,
)
from .pipeline import SiteTransform
from .result import SiteResult, VerticalFit

if TYPE_CHECKING:
    from pyproj import CRS

FIT_OPTIONS = ("method", "use_weights", "convention", "outlier_threshold", "sigma0_apriori",
               "alpha", "alpha0", "beta0", "robust", "fixed_scale", "locked")


def fit_site(measured: PointSet, reference: PointSet, *, crs: str, projection: str = "local",
             vertical: str = "plane", geoid: str | None = None, match: str = "name",
             known: Sequence[tuple[str, str]] = (), tolerance: float | None = None,
             seed: int = 0, ignore_case: bool = False, pairing: Pairing | None = None,
             max_scale_ppm: float | None = None, max_slope_ppm: float | None = None,
             units: dict[str, str | None] | None = None,
             every: tuple[PointSet, PointSet] | None = None, notes: Sequence[str] = (),
             v_tolerance: float | None = None,
             **options: Any) -> SiteResult:  # the settings of fit() and the vertical ones
    """Calibrate a site: geographic ``measured`` points onto the grid ``reference``.

    Parameters
    ----------
    measured : PointSet
        Latitude, longitude (degrees) and ellipsoidal height (metres) in ``crs``'s axis
        order, or by the titles lat, lon, h (:func:`in_axis_order`).
    reference : PointSet
        The grid: x = easting, y = northing, z = elevation.
    crs : str
        The measured CRS (``measured_crs``), any geographic CRS pyproj accepts.
    projection : str
        A projected CRS (``EPSG:25832``) or ``local``.
    vertical : {"plane", "shift", "none"}
    geoid : str, optional
        A geoid grid PROJ reads; the vertical adjustment then works on ``h - N``.
    match, known, tolerance, seed, ignore_case
        How the common points are found (on the projected points), as for
        :func:`coordfit.engine.fit`.
    pairing : Pairing, optional
        Common points found beforehand (:func:`site_pairs`); overrides ``match``.
    max_scale_ppm, max_slope_ppm : float, optional
        Limits of the horizontal scale deviation and of the vertical plane's
        inclination, with a verdict each (``result.limits``).
    units : dict, optional
        The tables' units (``measured``, ``reference``, ``results``), as :func:`coordfit.engine.fit`
        takes them; the measured table is in degrees and metres.
    every : (PointSet, PointSet), optional
        Every point of both tables (those kept out of the fit included): the points
        paired by name but not fitted are the result's check points.
    notes : sequence of str
        What the caller decided on the way (rows not read), kept with the result.
    v_tolerance : float, optional
        The job's limit of |dV|: a warning says when the vertical test cannot detect a
        blunder of that size at some point (:func:`vertical_detectability`).
    **options
        Passed to :func:`coordfit.engine.fit` for the horizontal adjustment (method, weights,
        locks, fixed scale, data snooping levels, ...); the levels and the a-priori
        sigma0 serve the vertical adjustment too.

    Raises
    ------
    InputError, GeometryError, MatchError
    """
    if vertical not in vert.MODES:
        raise InputError(f"setting vertical is {vertical!r}: choose one of "
                         f"{', '.join(vert.MODES)}", hint=(("vertical", "plane"),))
    options = {k: v for k, v in options.items() if k in FIT_OPTIONS}
    _some_points(measured, reference)
    geographic_crs = measured_crs(crs)
    measured = in_axis_order(measured, geographic_crs)
    check_geographic(measured, geographic_crs)
    check_one_site(measured, geographic_crs)
    grid = geoid_grid(geoid) if geoid else None
    if grid and os.path.dirname(grid) not in proj_search_path():
        notes = [*notes, f"the geoid grid {os.path.basename(grid)} was given by a path outside "
                 "PROJ's search path: the pipeline and the parameters name it by its file "
                 "name alone (no path of this machine); where the calibration is applied "
                 "(coordfit apply, cct, QGIS), put the grid into PROJ's search path or set "
                 "PROJ_DATA to its folder"]
    if pairing is None:
        pairing = site_pairs(measured, reference, crs=crs, projection=projection, match=match,
                             known=known, tolerance=tolerance, seed=seed,
                             ignore_case=ignore_case, fixed_scale=options.get("fixed_scale"),
                             locked=options.get("locked", ()), units=units)
    common = measured.coords[pairing.source_index]
    projected, parts, warnings = _projected(
        measured, geographic_crs, projection, grid, _centre(common, geographic_crs))
    unit = _grid_unit(units, parts.projection)
    projected = projected.scaled(1.0 / METRES[unit])  # the adjustments in the grid's unit
    parts_of = adjustments_of(measured, reference, pairing, vertical)
    horizontal, upright = parts_of.horizontal(pairing), parts_of.vertical(pairing)
    if vertical == "plane" and len(upright.source_index) < 4:
        count = (f"{len(upright.source_index)} of the common points are in the vertical "
                 "adjustment (Use Y or V)" if parts_of.partial else
                 f"there are {len(upright.source_index)} common points")
        raise InputError(f"setting vertical is plane, but {count}: an inclined plane needs at "
                         "least 4 (3 to determine it, 1 to check it); add points or use "
                         "vertical = shift", hint=(("vertical", "shift"),))
    try:
        plane = fit(projected, replace(reference, uses=()), model="helmert2d",
                    pairing=horizontal, notes=notes, **options)
    except GeometryError as exc:
        if "handedness" in str(exc):
            order = "latitude, longitude" if lat_first(geographic_crs) else \
                "longitude, latitude"
            raise InputError(
                f"the projected measured points are a mirror image of the grid: latitude and "
                f"longitude look swapped; setting measured_crs = {geographic_crs.name} holds "
                f"{order}, height, in this column order or by the headers lat, lon, h "
                "(or the grid's x and y are swapped: x = easting, y = northing)",
                source=measured.label or None, hint=(("measured_crs", None),)) from None
        raise
    vfit = None
    if vertical != "none":
        vfit = _vertical_fit(parts.lonlat[upright.source_index],
                             projected.coords[upright.source_index, 2],
                             reference.coords[upright.target_index, 2],
                             _vertical_weights(measured, reference, upright, options,
                                               METRES[unit]),
                             vertical, parts.slopes, plane, options, warnings, METRES[unit])
    if vfit is not None:
        warnings += vertical_detectability(vfit, [measured.names[i] for i in
                                                  upright.source_index], v_tolerance, unit)
    if options.get("robust") not in (None, "none"):
        plane.notes.append(f"robust estimation ({options['robust']}) is the horizontal "
                           "adjustment's; the vertical one is least squares with data snooping")
    warnings += _implausible_scale(plane)
    T = SiteTransform(geographic_crs, parts.projection, parts.datum_steps, grid,
                      plane.transform, vertical, () if vfit is None else vfit.theta,  # type: ignore[arg-type]  # a helmert2d fit's
                      parts.slopes if vfit is None else vfit.origin,
                      geoid_sha256=grid_sha256(grid) if grid else None,
                      area=_area(common, geographic_crs), unit=unit)
    check = None
    if every is not None:
        every = (in_axis_order(every[0], geographic_crs), every[1])
        check_geographic(every[0], geographic_crs)
        check = check_points(T, every[0], every[1], measured, reference,
                             ignore_case=ignore_case, dims=2 if vfit is None else 3)
    return SiteResult.combine(plane, vfit, T, warnings, max_scale_ppm=max_scale_ppm,
                              max_slope_ppm=max_slope_ppm, units=units, check=check,
                              points=_calibration_points(measured, reference, pairing, check,
                                                         every, lat_first(geographic_crs),
                                                         parts_of.marks),
                              rows=parts_of.rows(measured, reference, pairing))


def _calibration_points(measured: PointSet, reference: PointSet, pairing: Pairing,
                        check, every, lat_first_order: bool,
                        marks: Sequence[str]) -> list[dict]:
    """The calibration's points as the JSON's ``calibration_points``: latitude, longitude,
    height, grid easting, northing, elevation and use (Y in both adjustments, H or V in
    one, N a check point)."""
    lat_col = 0 if lat_first_order else 1

    def row(name, geographic, grid, use):
        return {"name": name, "lat": float(geographic[lat_col]),
                "lon": float(geographic[1 - lat_col]), "h": float(geographic[2]),
                "e": float(grid[0]), "n": float(grid[1]), "elevation": float(grid[2]),
                "use": use}

    rows = [row(measured.names[i], measured.coords[i], reference.coords[j], mark)
            for i, j, mark in zip(pairing.source_index, pairing.target_index, marks)]
    if check is not None and every is not None:
        index = {name: k for k, name in enumerate(every[0].names)}
        rows += [row(name, every[0].coords[index[name]], grid, "N")
                 for name, grid in zip(check.source_names, check.target_coords)
                 if name in index]
    return rows


def site_pairs(measured: PointSet, reference: PointSet, *, crs: str, projection: str = "local",
               match: str = "name", known: Sequence[tuple[str, str]] = (),
               tolerance: float | None = None, seed: int = 0, ignore_case: bool = False,
               fixed_scale: float | None = None, locked: Iterable[str] = (),
               units: dict[str, str | None] | None = None) -> Pairing:
    """The common points of a site calibration, found on the projected measured points
    (in the grid's unit, the ``reference`` of ``units``)."""
    _some_points(measured, reference)
    geographic_crs = measured_crs(crs)
    measured = in_axis_order(measured, geographic_crs)
    check_geographic(measured, geographic_crs)
    check_one_site(measured, geographic_crs)
    spec = ModelSpec.build("helmert2d", fixed_scale=fixed_scale, locked=locked)
    projected, parts, _ = _projected(measured, geographic_crs, projection, None,
                                     _centre(measured.coords, geographic_crs))
    projected = projected.scaled(1.0 / METRES[_grid_unit(units, parts.projection)])
    return find_pairs(projected, reference, match, spec=spec, known=known, tolerance=tolerance,
                      seed=seed, ignore_case=ignore_case)


# a site calibration's scale departs from 1 by the grid's own scale error and the
# projection's scale at the site: tens to a few hundred ppm; beyond this it is a sign of
# the wrong projection, a unit mix-up or a wrong point
PLAUSIBLE_SCALE_PPM = 1000.0


def _implausible_scale(plane: FitResult) -> list[str]:
    """A warning when the horizontal scale is implausible for a site calibration. The
    plane fit's own advice for a scale near a unit ratio (give each table its unit) is
    taken out: a site's tables have no unit setting, so this warning says what to check."""
    for generic in scale_unit_warnings(plane.transform, plane.spec):
        if generic in plane.warnings:
            plane.warnings.remove(generic)
    ds = plane.values.get("ds_ppm")
    if ds is None or not np.isfinite(ds) or abs(ds) <= PLAUSIBLE_SCALE_PPM:
        return []
    return [f"the horizontal scale deviates from 1 by {ds:,.0f} ppm: a site calibration's "
            f"is rarely beyond {PLAUSIBLE_SCALE_PPM:,.0f} ppm; check the projection (setting "
            "projection), the grid's unit and the points"]


def _some_points(*tables: PointSet) -> None:
    """Refuse a table without points (every row kept out of the fit, say)."""
    for ps in tables:
        if not len(ps):
            raise InputError("the table has no point to fit: give points, or mark the points "
                             "to fit Use = Y", source=ps.label or None)


@dataclass
class _Parts:
    """What projecting the measured points made: their longitude, latitude (degrees,
    the projection's datum), the slopes' geometry, the projection and datum steps."""

    lonlat: np.ndarray
    slopes: vert.SlopeGeometry
    projection: Projection
    datum_steps: tuple


def _area(coords: np.ndarray, crs: CRS) -> tuple[float, float, float]:
    """The calibration's area: the centre of the common points (latitude, longitude)
    and the distance of the farthest from it (metres)."""
    lat0, lon0 = _centre(coords, crs)
    lat, lon = (coords[:, 0], coords[:, 1]) if lat_first(crs) else (coords[:, 1], coords[:, 0])
    return lat0, lon0, float(distances_m(lat, lon, lat0, lon0).max())


def _centre(coords: np.ndarray, crs: CRS) -> tuple[float, float]:
    """Latitude, longitude of the centre of the points (degrees)."""
    lat, lon = (coords[:, 0], coords[:, 1]) if lat_first(crs) else (coords[:, 1], coords[:, 0])
    return site_centre(lat, lon)


def _projected(measured: PointSet, crs: CRS, projection: str, grid: str | None,
               centre: tuple[float, float]) -> tuple[PointSet, _Parts, list[str]]:
    """The measured points projected (easting, northing, height for the vertical
    adjustment), what made them, and the warnings."""
    proj = projection_of(projection, crs, centre=centre)
    lonlat_given = SiteTransform.lon_lat_first(crs, measured.coords)
    west, east = lon_span(lonlat_given[:, 0])
    change = datum_change(crs, proj, (west, float(lonlat_given[:, 1].min()), east,
                                      float(lonlat_given[:, 1].max())))
    e = proj.geodetic.ellipsoid
    slopes = vert.SlopeGeometry(*centre, e.semi_major_metre, e.inverse_flattening)  # type: ignore[union-attr]  # a geographic CRS has one
    probe = SiteTransform(crs, proj, change.steps, grid,
                          Helmert2DTransform(1.0, 0.0, 0.0, 0.0), "none", (), slopes)
    lonlat = probe.geographic(measured.coords)
    bad = ~np.isfinite(lonlat).all(axis=1)
    lat_of, lon_of = lonlat_given[:, 1], lonlat_given[:, 0]  # whatever the CRS's order
    if grid and bad.all():
        raise InputError(f"setting geoid: the grid {grid} gives no geoid height at any of the "
                         f"{len(bad)} points (latitude {lat_of[0]:g}, longitude "
                         f"{lon_of[0]:g} for {measured.names[0]}): it does not cover "
                         "the site, or the file is damaged; give a grid that covers the site",
                         source=measured.label or None, hint=(("geoid", None),))
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        what = (f"the geoid grid {grid} does not cover it" if grid else
                "PROJ cannot carry it to the projection's datum")
        raise InputError(f"point {measured.names[k]} at latitude {lat_of[k]:g}, "
                         f"longitude {lon_of[k]:g}: {what}"
                         + ("; give a grid that covers the site (setting geoid)" if grid else ""),
                         source=measured.label or None, row=measured.rows[k],
                         hint=(("geoid", None),) if grid else ())
    en = probe.projected(lonlat)
    if not np.isfinite(en).all():
        k = int(np.flatnonzero(~np.isfinite(en).all(axis=1))[0])
        raise InputError(f"point {measured.names[k]}: the projection {proj.name} cannot map "
                         "it (setting projection)", source=measured.label or None,
                         row=measured.rows[k], hint=(("projection", "local"),))
    weights = measured.weights
    if weights is not None and weights.ndim == 2:
        if lat_first(crs):
            weights = weights[:, [1, 0, 2]]  # the sigmas of latitude, longitude: north, east
        # the plane fit's start weighs a point by its mean variance: only the horizontal
        # ones may count (the heights belong to the vertical adjustment)
        weights = weights.copy()
        weights[:, 2] = 2.0 / (1.0 / weights[:, 0] + 1.0 / weights[:, 1])
    covariance = None
    if measured.covariance is not None and weights is not None and weights.ndim == 2:
        # north and east (the covariance's latitude and longitude, metres) as easting,
        # northing; the height's row stands apart, as its weight above
        order = [1, 0, 2] if lat_first(crs) else [0, 1, 2]
        covariance = measured.covariance[:, order][:, :, order].copy()
        covariance[:, 2, :2] = covariance[:, :2, 2] = 0.0
        covariance[:, 2, 2] = 1.0 / weights[:, 2]
    ps = PointSet(names=measured.names, coords=np.column_stack([en, lonlat[:, 2]]),
                  weights=weights, label=measured.label, rows=measured.rows,
                  from_sigmas=measured.from_sigmas, covariance=covariance)
    warnings = [change.warning] if change.warning else []
    outside = proj.outside(lonlat_given[:, 0], lonlat_given[:, 1])
    if outside.any():
        names = [measured.names[k] for k in np.flatnonzero(outside)]
        shown = ", ".join(names[:5]) + (f" and {len(names) - 5} more" if len(names) > 5 else "")
        warnings.append(f"{len(names)} of the {len(outside)} points ({shown}) lie outside the "
                        f"area of use of the projection {proj.name} ({proj.area_text()}): its "
                        "scale and convergence there are far from what the grid expects; "
                        "choose the projection of the site's grid, or local")
    parts = _Parts(lonlat, slopes, proj, change.steps)
    return ps, parts, warnings


# without a tolerance, a point is poorly checked below this redundancy: its MDB is then
# more than twice a fully checked point's, sigma0 sqrt(lambda0)
WEAK_REDUNDANCY = 0.25


def vertical_detectability(vfit: VerticalFit, names: Sequence[str],
                           v_tolerance: float | None, unit: str = "m") -> list[str]:
    """A warning when the vertical test cannot detect the blunders that matter: the
    largest vertical MDB (at the point named) above ``v_tolerance``; without one, a point
    whose redundancy is below :data:`WEAK_REDUNDANCY` (an MDB of more than
    2 sigma0 sqrt(lambda0)). A fully checked point's MDB is already 4.1 sigma0 at the
    default levels, so a limit of a few sigma0 would warn of every job.

    Examples
    --------
    >>> from types import SimpleNamespace as F
    >>> v = F(mdb=np.array([0.03, 0.056]), redundancy=np.array([0.8, 0.3]), dof=3)
    >>> vertical_detectability(v, ["A", "B"], 0.05)[0][:72]
    'with 2 points the vertical test cannot detect a blunder under 0.056 m at'
    >>> vertical_detectability(v, ["A", "B"], None)
    []
    """
    mdb = np.asarray(vfit.mdb, dtype=float)
    if not len(mdb) or not np.isfinite(mdb).any() or vfit.dof < 1:
        return []
    k = int(np.nanargmax(mdb))
    worst = f"{mdb[k]:.3f} {unit} at {names[k]}"
    start = f"with {len(mdb)} points the vertical test cannot detect a blunder under {worst}"
    if v_tolerance is not None:
        if mdb[k] <= v_tolerance:
            return []
        return [f"{start} (its minimal detectable bias), more than the vertical tolerance "
                f"{v_tolerance:g} {unit}: a blunder of that size would pass unseen; add points "
                "around it or measure it twice"]
    r = np.asarray(vfit.redundancy, dtype=float)
    if np.nanmin(r) >= WEAK_REDUNDANCY:
        return []
    k = int(np.nanargmin(r))
    return [f"with {len(mdb)} points the vertical test cannot detect a blunder under "
            f"{mdb[k]:.3f} {unit} at {names[k]} (its minimal detectable bias; its redundancy "
            f"{r[k]:.2f} is below {WEAK_REDUNDANCY}): a blunder there would pass unseen; add "
            "points around it, or set v_tolerance to judge it"]


def _vertical_weights(measured, reference, pairing, options, metres=1.0):
    """One weight per common point for the vertical adjustment: the vertical sigmas
    (``sigma_z``, or the point's sigma) of both sets, ``1 / (s_m^2 + s_r^2)``, in the
    grid's unit (``metres`` per unit; the measured sigmas are in metres)."""
    if not options.get("use_weights", True):
        return None
    var = np.zeros(len(pairing.source_index))
    found = False
    for ps, index, scale in ((measured, pairing.source_index, metres),
                             (reference, pairing.target_index, 1.0)):
        if ps.weights is None:
            continue
        w = ps.weights[index]
        var = var + 1.0 / (w[:, 2] if w.ndim == 2 else w) / scale ** 2
        found = True
    return 1.0 / var if found else None


def _grid_unit(units: dict[str, str | None] | None, projection: Projection) -> str:
    """The grid's unit (the ``reference`` of ``units``; metres when unset), which a
    projected CRS in feet must state.

    Raises
    ------
    InputError
        A unit other than metres and feet, or one the projection's grid is not in.
    """
    unit = (units or {}).get("reference") or "m"
    if unit not in GRID_UNITS:
        raise InputError(f"setting reference_units is {unit!r}: a site calibration's grid is "
                         "in metres (m), international feet (ft) or US survey feet (usft)",
                         hint=(("reference_units", None),))
    if projection.unit != "m" and projection.unit != unit:
        raise InputError(f"setting projection is {projection.setting!r} ({projection.name}): "
                         f"its grid is in {UNIT_WORDS[projection.unit]}, but setting "
                         f"reference_units is {unit}: give the grid's unit, reference_units "
                         f"= {projection.unit}", hint=(("reference_units", projection.unit),))
    return unit


UNIT_WORDS = {"m": "metres", "ft": "international feet", "usft": "US survey feet"}


def _vertical_fit(lonlat, heights, z_grid, weights, mode, geometry, plane: FitResult,
                  options, warnings: list[str], metres: float = 1.0) -> VerticalFit:
    """The vertical adjustment with its statistics and data snooping (each point keeps
    the test of the round that decided it,
    :func:`coordfit.engine.statistical_tests.snooping_rounds`), in the grid's unit
    (``metres`` per unit: the heights and elevations are in it); a warning of a weak
    plane joins ``warnings``."""
    origin = vert.SlopeGeometry.about(lonlat[:, 1], lonlat[:, 0], geometry.a, geometry.rf,
                                      weights)
    north, east = origin.arms(lonlat[:, 1], lonlat[:, 0])
    arms = (north / metres, east / metres)
    if mode == "plane":  # its words are in metres, its verdict of any unit
        weak = vert.plane_geometry((north, east), weights)
        if weak:
            warnings.append(weak)
    mix_up = vert.height_unit_mix_up(arms, heights, z_grid, mode)
    if mix_up:
        warnings.append(mix_up)
    misclosure = z_grid - heights
    alpha0 = options.get("alpha0", 0.001)
    beta0 = options.get("beta0", 0.80)
    alpha = options.get("alpha", 0.05)
    s0 = plane.sigma0_apriori
    lam = noncentrality(alpha0, beta0)

    def adjusted(keep):
        w = None if weights is None else weights[keep]
        sub_arms = (arms[0][keep], arms[1][keep])
        theta = vert.solve(sub_arms, misclosure[keep], w, mode)
        param = vert.VerticalParametrization(sub_arms, misclosure[keep], mode, theta)
        return theta, param, adjust(param, w, sigma0_apriori=s0, lambda0=lam)

    n = len(misclosure)
    theta, param, a = adjusted(np.ones(n, dtype=bool))
    tests = snooping(a, 1, alpha0, beta0)
    threshold = options.get("outlier_threshold")
    standardized = np.abs(a.standardized[:, 0])
    if threshold is not None:
        rounds = Snooping.single(a, tests)
        rounds.flags = np.nan_to_num(standardized, nan=0.0) > threshold
    else:
        def without(k, keep):
            if keep.sum() <= len(theta) + 1:
                return None
            if mode == "plane":  # no elimination that leaves the rest on one line
                try:
                    vert.plane_geometry((arms[0][keep], arms[1][keep]),
                                        None if weights is None else weights[keep])
                except GeometryError:
                    return None
            return adjusted(keep)[2]
        rounds = snooping_rounds(a, tests, 1, alpha0, beta0, without)
    cov = a.cov if a.dof > 0 else None
    values, std, C = vert.reported(theta, cov, mode)
    values.update(origin_lat=origin.lat0, origin_lon=origin.lon0)
    return VerticalFit(
        mode=mode, values=values, std=std, covariance=C, sigma0=a.sigma0, dof=a.dof,
        residuals=a.residuals[:, 0], standardized=standardized, redundancy=a.redundancy[:, 0],
        w=a.w[:, 0], point_statistic=rounds.statistic, point_critical=tests["point_critical"],
        w_critical=tests["w_critical"], mdb=a.mdb[:, 0], outliers=rounds.flags,
        global_test=(global_test(a.vtpv, a.dof, s0, alpha) if s0 is not None and a.dof > 0
                     else None),
        origin=origin, theta=theta, parameter_cov=cov, point_test_critical=rounds.critical,
        snooping_round=rounds.round)
