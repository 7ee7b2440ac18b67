"""A site calibration written as a Trimble coordinate-system file (.dc, .cal).

The calibration's parameter file (``coordfit fit --model site --json``) becomes the
records of :mod:`coordfit.engine.site.trimble`: the projection (64) on its ellipsoid (65),
the datum (49: none, the GNSS points being on the projection's datum), the plane
Helmert as a horizontal adjustment about the site's centre (50), the vertical
adjustment (81) and the calibration points (66, 69, each with its use).

coordfit's vertical adjustment is EPSG method 1046, an offset and slopes in latitude and
longitude; the file's is an inclined plane on the grid's northing and easting. The
plane written is the least-squares fit of coordfit's offsets over the site and its
surroundings (the larger of the site's extent plus 20 % and a 5 km square), and is only
written when it reproduces coordfit's elevations there to 0.1 mm.

Examples
--------
>>> sorted(METHODS)  # the projections a written file holds
['Oblique Stereographic', 'Transverse Mercator']
"""
from __future__ import annotations

import numpy as np

from ..errors import InputError
from ..units import GRID_UNITS, METRES
from .pipeline import StoredPipeline
from .trimble import (
    NAME,
    WGS84,
    DcDatum,
    DcFile,
    DcHorizontal,
    DcPoint,
    DcProjection,
    DcVertical,
    dc_text,
)
from .views import TO_RADIANS, pipeline_steps, step_values

# the grid units a written file may have (the header's 1, 2, 3), metres per unit
METRES_PER_UNIT = {unit: METRES[unit] for unit in GRID_UNITS}
PLANE_TOLERANCE = 1e-4  # how closely the written plane must give coordfit's elevations
SAMPLE_HALF_WIDTH_M = 2500.0  # at least a 5 km square about the site's centre
EXTENT_MARGIN = 1.2  # and the site's extent plus 20 %
# PROJ's method names -> the file's projection type
METHODS = {"Transverse Mercator": ("3", "transverse Mercator", "tmerc"),
           "Oblique Stereographic": (";", "double stereographic", "sterea")}


def calibration_file(data: dict, source: str = "") -> DcFile:
    """The records of a site calibration's parameter file (as ``coordfit fit --json``
    wrote it; checked as ``coordfit apply`` checks it).

    Raises
    ------
    InputError
        Not a site calibration, an edited file, or a calibration the format cannot
        hold: a projection other than the transverse Mercator family, a datum change
        inside the calibration, a grid not in metres, or a vertical adjustment that no
        grid plane reproduces to 0.1 mm.
    """
    if not isinstance(data, dict) or data.get("model") != "site":
        model = data.get("model") if isinstance(data, dict) else None
        raise InputError(f"a Trimble coordinate-system file holds a site calibration, but this "
                         f"parameter file is of model {model!r}: fit the job with model site",
                         source=source or None)
    stored = StoredPipeline.from_dict(data)
    _refuse_datum_change(str(data["proj_string"]), source)
    unit = (data.get("units") or {}).get("reference") or "m"
    if unit not in METRES_PER_UNIT:
        raise InputError(f"the calibration's grid is in {unit}: coordfit writes .dc/.cal files "
                         "of grids in metres, feet or US survey feet", source=source or None)
    metres = METRES_PER_UNIT[unit]
    projection = _projection(str(data["projection"]), source, metres)
    area = data.get("calibration_area") or {}
    lat0, lon0 = float(area["lat"]), float(area["lon"])
    centre = stored.apply(_in_axis_order(stored, [[lat0, lon0, 0.0]]))[0]
    horizontal = _horizontal(data["horizontal"], projection, lat0, lon0, metres)
    vertical = _vertical(data, stored, centre, float(area["radius_m"]), source, metres)
    points = [DcPoint(str(p["name"]), (p["lat"], p["lon"], p["h"]),
                      (p["n"], p["e"], p["elevation"]), str(p.get("use", "Y")))
              for p in data.get("calibration_points") or ()]
    datum = DcDatum("three-parameter", (projection.a, projection.rf), (0.0, 0.0, 0.0),
                    (0.0, 0.0, 0.0), 0.0)
    # the zone's name in its 32 characters: "local TM 50.108190, 8.674941" for local
    zone = str(data["projection_name"]).replace("local transverse Mercator at", "local TM")
    names = ("coordfit site calibration", zone[:NAME], str(data["measured_crs"])[:NAME])
    return DcFile(projection=projection, datum=datum, horizontal=horizontal,
                  vertical=vertical, names=names, points=points, unit=unit)


def calibration_text(data: dict, source: str = "") -> str:
    """:func:`calibration_file` as the text of a .dc/.cal file."""
    return dc_text(calibration_file(data, source))


def _refuse_datum_change(pipeline: str, source: str) -> None:
    """Refuse a calibration whose pipeline carries the GNSS points to another datum.

    PROJ's datum steps are its own (often the small-angle Helmert of EPSG 9606 or 9607,
    or grids), the file's record 49 is an exact coordinate-frame Helmert: the two differ
    by up to millimetres over the earth, which the written file must not add."""
    steps = pipeline_steps(pipeline)
    before = steps[:steps.index(TO_RADIANS)]  # the views check holds the step
    datum = [s.split()[0 if not s.startswith("+inv") else 1].split("=", 1)[1] for s in before
             if not s.startswith("+proj=axisswap")]
    if datum:
        raise InputError("the calibration carries the GNSS points to the projection's datum "
                         f"through PROJ's steps ({', '.join(datum)}), which coordfit does not "
                         "write as a .dc/.cal datum record: fit the calibration with a "
                         "measured CRS on the projection's datum (the GNSS points in it), or "
                         "with the local projection", source=source or None)


def _projection(text: str, source: str, metres: float = 1.0) -> DcProjection:
    """The projection record of the parameter file's ``projection`` PROJ string (false
    easting and northing in the grid's unit, ``metres`` per unit)."""
    import pyproj

    steps = [s for s in pipeline_steps(text) if s != TO_RADIANS]
    if len(steps) != 1:  # an axis swap or a unit change of the grid's CRS
        raise InputError(f"the calibration's projection takes the PROJ steps {'; '.join(steps)}"
                         ", which a .dc/.cal projection record cannot hold: fit the "
                         "calibration with a projected CRS in metres, easting first, or local",
                         source=source or None)
    crs = pyproj.CRS.from_proj4(steps[0] + " +type=crs")
    operation, spheroid = crs.coordinate_operation, crs.ellipsoid
    method = operation.method_name if operation is not None else "none"
    if operation is None or spheroid is None or method not in METHODS:
        raise InputError(f"the calibration's projection is a {method}, which a .dc/.cal file "
                         "written by coordfit cannot hold: it writes the transverse Mercator "
                         "and the double stereographic; fit the calibration with such a "
                         "projection (an EPSG projected CRS of that method, or local)",
                         source=source or None)
    values = {p.code: float(p.value) for p in operation.params}
    _, kind, proj = METHODS[method]
    # EPSG parameter codes: latitude, longitude of natural origin, false northing, false
    # easting (metres: PROJ's step runs in metres), scale factor
    return DcProjection(kind, proj, values["8801"], values["8802"], values["8807"] / metres,
                        values["8806"] / metres, values["8805"],
                        float(spheroid.semi_major_metre), float(spheroid.inverse_flattening))


def _in_axis_order(stored, lat_lon_h) -> np.ndarray:
    pts = np.asarray(lat_lon_h, dtype=float)
    return pts if stored.lat_first else pts[:, [1, 0, 2]]


def _horizontal(h: dict, projection: DcProjection, lat0: float, lon0: float,
                metres: float = 1.0) -> DcHorizontal:
    """The plane Helmert ``grid = s R(rotation) (E, N) + (tx, ty)`` (counter-clockwise) as
    record 50 about the site centre's projected point (clockwise rotation), in the
    grid's unit (``metres`` per unit)."""
    import pyproj

    proj = pyproj.Proj(proj=projection.proj, lat_0=projection.lat0, lon_0=projection.lon0,
                       k_0=projection.scale, x_0=projection.false_easting * metres,
                       y_0=projection.false_northing * metres, a=projection.a,
                       rf=projection.rf)
    e0, n0 = (c / metres for c in proj(lon0, lat0))
    s, theta = float(h["scale"]), np.radians(float(h["rotation_deg"]))
    e1 = s * (e0 * np.cos(theta) - n0 * np.sin(theta)) + float(h["tx"])
    n1 = s * (e0 * np.sin(theta) + n0 * np.cos(theta)) + float(h["ty"])
    return DcHorizontal(float(n0), float(e0), float(n1 - n0), float(e1 - e0),
                        -float(h["rotation_deg"]), s)


def _vertical(data: dict, stored, centre, radius: float, source: str,
              metres: float = 1.0) -> DcVertical:
    """Record 81: coordfit's vertical offset as the grid plane that reproduces it (in
    the grid's unit, ``metres`` per unit)."""
    v = data.get("vertical") or {}
    geoid = data.get("geoid")
    kind = "geoid model" if geoid else "inclined plane"
    name = str(geoid).replace("\\", "/").rsplit("/", 1)[-1] if geoid else ""
    e_c, n_c = float(centre[0]), float(centre[1])
    if v.get("mode") in (None, "none"):
        return DcVertical(kind, n_c, e_c, 0.0, 0.0, 0.0, name)
    lat, lon = _sample(float(v["origin_lat"]), float(v["origin_lon"]), radius)
    grid = stored.apply(_in_axis_order(stored, np.column_stack([lat, lon, np.zeros_like(lat)])))
    offset = _offset(v, _vertoffset_ellipsoid(data), lat, lon, metres)
    A = np.column_stack([np.ones_like(lat), grid[:, 1] - n_c, grid[:, 0] - e_c])
    if v["mode"] == "shift":
        A = A[:, :1]
    coef = np.linalg.lstsq(A, offset, rcond=None)[0]
    worst = float(np.abs(A @ coef - offset).max()) * metres
    if worst > PLANE_TOLERANCE:
        raise InputError(f"no inclined plane on the grid gives the calibration's elevations to "
                         f"0.1 mm over the site (it misses them by up to {worst * 1000:.2f} mm): "
                         "the site is too large or its slopes too steep for the .dc/.cal "
                         "file's plane; use the PROJ pipeline, or calibrate a smaller site",
                         source=source or None)
    constant, slope_n, slope_e = (*coef, 0.0, 0.0)[:3]
    return DcVertical(kind, n_c, e_c, float(constant), float(slope_n), float(slope_e), name)


def _sample(lat0: float, lon0: float, radius: float, count: int = 41
            ) -> tuple[np.ndarray, np.ndarray]:
    """Latitudes and longitudes of a square grid about (lat0, lon0): the larger of the
    site's extent plus 20 % and a 5 km square."""
    half = max(SAMPLE_HALF_WIDTH_M, EXTENT_MARGIN * radius)
    metres_per_degree = np.pi / 180.0 * WGS84[0]
    steps = np.linspace(-half, half, count) / metres_per_degree
    dlat, dlon = np.meshgrid(steps, steps / np.cos(np.radians(lat0)))
    return lat0 + dlat.ravel(), lon0 + dlon.ravel()


def _offset(v: dict, ellipsoid, lat, lon, metres: float = 1.0) -> np.ndarray:
    """EPSG method 1046's offset at (lat, lon): dh + slope_lat rho0 (lat - lat0) +
    slope_lon nu0 (lon - lon0) cos(lat), the slopes in arc-seconds, in the grid's unit
    (``metres`` per unit: dh is in it, the lever arms in metres)."""
    a, rf = ellipsoid
    e2 = (2.0 - 1.0 / rf) / rf
    s0 = np.sin(np.radians(float(v["origin_lat"])))
    rho0 = a * (1 - e2) / (1 - e2 * s0 * s0) ** 1.5
    nu0 = a / np.sqrt(1 - e2 * s0 * s0)
    arcsec = np.pi / 180.0 / 3600.0
    return float(v["dh"]) + (
        float(v["slope_lat_arcsec"]) * arcsec * rho0 * np.radians(lat - float(v["origin_lat"]))
        + float(v["slope_lon_arcsec"]) * arcsec * nu0
        * np.radians(lon - float(v["origin_lon"])) * np.cos(np.radians(lat))) / metres


def _vertoffset_ellipsoid(data: dict) -> tuple[float, float]:
    """The ellipsoid of the pipeline's vertoffset step (its +a, +rf; the views check
    holds the step of a vertical adjustment)."""
    step = next(s for s in pipeline_steps(data["proj_string"])
                if s.startswith("+proj=vertoffset"))
    values = step_values(step)
    return float(values["a"]), float(values["rf"])

