"""The coordinate reference systems of a site calibration, all through pyproj.

:func:`measured_crs` reads the ``measured_crs`` setting (a geographic CRS),
:func:`projection_of` the ``projection`` setting (an EPSG projected CRS, or
``local``: a transverse Mercator on the measured CRS's ellipsoid centred on the
common points, scale 1), and :func:`geoid_grid` the ``geoid`` setting (a grid
file PROJ reads). Every message names the setting.

Examples
--------
>>> crs = measured_crs("EPSG:4937")
>>> crs.name, lat_first(crs)
('ETRS89', True)
>>> p = projection_of("local", crs, centre=(50.0, 8.0))
>>> p.steps[-1]
'+proj=tmerc +lat_0=50.0 +lon_0=8.0 +k=1 +x_0=0 +y_0=0 +a=6378137.0 +rf=298.257222101'
"""
from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InputError
from ..points import PointSet
from ..stderr import c_library_output_hidden
from ..units import GRID_UNITS, METRES, PROJ_UNITS

if TYPE_CHECKING:
    from pyproj import CRS


def _pyproj():
    import pyproj

    return pyproj


@lru_cache(maxsize=32)
def measured_crs(text: str) -> CRS:
    """The geographic CRS of the ``measured_crs`` setting, 3D (ellipsoidal heights).

    Raises
    ------
    InputError
        Naming the setting, when pyproj does not know the CRS or it is not geographic.
    """
    crs = _known_crs(text, "measured_crs", "a geographic CRS such as EPSG:4937 (ETRS89) or "
                     "EPSG:4979 (WGS 84)", "EPSG:4937")
    if not crs.is_geographic:
        raise InputError(f"setting measured_crs is {text!r} ({crs.name}): it is not a "
                         "geographic CRS (latitude, longitude, height); give one such as "
                         "EPSG:4937 (ETRS89) or EPSG:4979 (WGS 84)",
                         hint=(("measured_crs", "EPSG:4937"),))
    return crs if len(crs.axis_info) == 3 else crs.to_3d()


def _known_crs(text: str, setting: str, what: str, suggestion: str) -> CRS:
    """The CRS pyproj makes of ``text``, or an error naming ``setting``."""
    pyproj = _pyproj()
    try:
        return pyproj.CRS.from_user_input(text)
    except pyproj.exceptions.CRSError:
        raise InputError(f"setting {setting} is {text!r}: PROJ does not know this CRS; give "
                         f"{what}", hint=((setting, suggestion),)) from None


def site_centre(lat: ArrayLike, lon: ArrayLike, weights: ArrayLike | None = None
                ) -> tuple[float, float]:
    """Latitude and longitude (degrees) of the (weighted) centre of points on the globe.

    The latitude is the mean of the latitudes. The longitude is the mean of the
    longitudes unwrapped about their circular mean, so a site across the antimeridian
    (179.99 and -179.99) is centred at 180, not at 0, and longitudes written 0..360 give
    the same centre as -180..180; it is returned in -180..180.

    Examples
    --------
    >>> np.round(site_centre([-17.0, -17.0], [179.99, -179.99]), 9).tolist()
    [-17.0, 180.0]
    >>> np.round(site_centre([50.0, 50.0], [359.99, 0.03]), 9).tolist()
    [50.0, 0.01]
    """
    lat = np.asarray(lat, dtype=float)
    lon = np.asarray(lon, dtype=float)
    w = None if weights is None else np.asarray(weights, dtype=float)
    rad = np.radians(lon)
    ref = np.degrees(np.arctan2(np.average(np.sin(rad), weights=w),
                                np.average(np.cos(rad), weights=w)))
    # only longitudes more than half a turn from the circular mean move, so a site
    # that needs no unwrapping keeps its plain mean to the last bit
    turns = np.round((lon - ref) / 360.0)
    lon0 = float(np.average(np.where(turns != 0, lon - 360.0 * turns, lon), weights=w))
    if not -180.0 < lon0 <= 180.0:
        lon0 = float(-wrapped(-lon0))  # -180 is written 180
    return float(np.average(lat, weights=w)), lon0


def distances_m(lat: ArrayLike, lon: ArrayLike, lat0: float, lon0: float) -> NDArray[np.float64]:
    """Great-circle distances (metres, on a sphere of the mean earth radius) from
    (lat0, lon0) to each point: enough to tell a point of the site from one far off.

    Examples
    --------
    >>> np.round(distances_m([50.0, 51.0], [8.0, 8.0], 50.0, 8.0)).tolist()
    [0.0, 111195.0]
    """
    p, p0 = np.radians(np.asarray(lat, dtype=float)), np.radians(lat0)
    dl = np.radians(wrapped(np.asarray(lon, dtype=float) - lon0))
    h = np.sin((p - p0) / 2) ** 2 + np.cos(p) * np.cos(p0) * np.sin(dl / 2) ** 2
    return 2.0 * 6371008.8 * np.arcsin(np.sqrt(np.clip(h, 0.0, 1.0)))


def wrapped(dlon: ArrayLike) -> NDArray[np.float64]:
    """Longitudes (or their differences) in degrees brought into -180..180.

    Examples
    --------
    >>> wrapped([190.0, -181.0, 45.0]).tolist()
    [-170.0, 179.0, 45.0]
    """
    return (np.asarray(dlon, dtype=float) + 180.0) % 360.0 - 180.0


def lon_span(lon: ArrayLike) -> tuple[float, float]:
    """West and east bound (degrees, -180..180) of longitudes of one site; west is
    greater than east when the site crosses the antimeridian (PROJ's convention for an
    area of interest).

    Examples
    --------
    >>> lon_span([179.99, -179.98, 179.995])
    (179.99, -179.98)
    """
    lon = np.asarray(lon, dtype=float)
    centre = site_centre(np.zeros(len(lon)), lon)[1]
    d = wrapped(lon - centre)
    return float(wrapped(centre + d.min())), float(wrapped(centre + d.max()))


def lat_first(crs: CRS) -> bool:
    """Whether the CRS's first axis is the latitude (EPSG's geographic CRSs are)."""
    return crs.axis_info[0].direction.lower() == "north"


def datum_name(crs: CRS) -> str:
    """The name of a CRS's datum (or datum ensemble)."""
    datum = crs.datum
    return datum.name if datum is not None else crs.name


@dataclass(frozen=True)
class Projection:
    """A map projection of the site: what the PROJ string says, and its steps.

    Attributes
    ----------
    setting : str
        As given: ``local`` or a CRS code.
    steps : tuple of str
        PROJ steps from longitude, latitude in radians to easting, northing.
    geodetic : pyproj.CRS
        The geographic CRS (3D) the projection is based on.
    name : str
        What the report calls it.
    area : (float, float, float, float) or None
        The projected CRS's area of use (west, south, east, north in degrees; west
        greater than east across the antimeridian); None for ``local``.
    unit : str
        The projected CRS's grid unit (``m``, ``ft`` or ``usft``); the steps run in
        metres whatever it is (a CRS in feet without its final conversion to feet).
    """

    setting: str
    steps: tuple
    geodetic: CRS
    name: str
    area: tuple[float, float, float, float] | None = None
    unit: str = "m"

    def outside(self, lon: ArrayLike, lat: ArrayLike) -> NDArray[np.bool_]:
        """Which points (degrees) lie outside the area of use (none for ``local``).

        Examples
        --------
        >>> p = Projection("EPSG:3994", (), None, "NZ", area=(155.0, -60.0, -169.99, -25.0))
        >>> p.outside([170.0, -175.0, 100.0], [-40.0, -40.0, -40.0]).tolist()
        [False, False, True]
        """
        lon = wrapped(lon)
        lat = np.asarray(lat, dtype=float)
        if self.area is None:
            return np.zeros(len(lat), dtype=bool)
        west, south, east, north = self.area
        inside_lon = ((lon >= west) & (lon <= east) if west <= east
                      else (lon >= west) | (lon <= east))
        return ~(inside_lon & (lat >= south) & (lat <= north))

    def area_text(self) -> str:
        """The area of use as the warnings give it."""
        west, south, east, north = self.area or (-180.0, -90.0, 180.0, 90.0)
        return (f"longitude {west:g} to {east:g}, latitude {south:g} to {north:g}")

    @property
    def proj_string(self) -> str:
        """The projection alone, from longitude, latitude in degrees (the JSON's
        ``projection``)."""
        return " ".join(["+proj=pipeline", "+step +proj=unitconvert +xy_in=deg +xy_out=rad",
                         *[f"+step {s}" for s in self.steps]])


def _num(x) -> str:
    return repr(float(x) + 0.0)


def projection_of(text: str, measured: CRS, *, centre: tuple) -> Projection:
    """The projection of the ``projection`` setting.

    Parameters
    ----------
    text : str
        ``local`` or a projected CRS pyproj accepts (``EPSG:25832``).
    measured : pyproj.CRS
        The measured CRS (its ellipsoid carries ``local``).
    centre : (float, float)
        Latitude and longitude (degrees) of the common points' centre, for ``local``.

    Raises
    ------
    InputError
        Naming the setting.
    """
    if text.strip().lower() == "local":
        e = measured.ellipsoid
        step = (f"+proj=tmerc +lat_0={_num(centre[0])} +lon_0={_num(centre[1])} +k=1 "
                f"+x_0=0 +y_0=0 +a={_num(e.semi_major_metre)} +rf={_num(e.inverse_flattening)}")  # type: ignore[union-attr]  # a geographic CRS has one
        return Projection("local", (step,), measured,
                          f"local transverse Mercator at {centre[0]:.6f}, {centre[1]:.6f}")
    return _projected_crs(text)


# a job projects its points twice (pairing, fit) and Excel recalculates: the pyproj work
# of a projected CRS (its definition, steps, geographic CRS) is done once per CRS
@lru_cache(maxsize=32)
def _projected_crs(text: str) -> Projection:
    """:func:`projection_of` for a projected CRS (whatever the measured CRS and centre)."""
    pyproj = _pyproj()
    crs = _known_crs(text, "projection", "a projected CRS such as EPSG:25832, or local", "local")
    if not crs.is_projected:
        raise InputError(f"setting projection is {text!r} ({crs.name}): it is not a projected "
                         "CRS; give one such as EPSG:25832 (ETRS89 / UTM zone 32N), or local",
                         hint=(("projection", "local"),))
    unit = _grid_unit(text, crs)
    geodetic = crs.geodetic_crs
    to_grid = pyproj.Transformer.from_crs(geodetic, crs, always_xy=True)
    steps = _steps(to_grid.definition)
    if unit != "m" and steps[-1:] == [f"+proj=unitconvert +xy_in=m +xy_out={PROJ_UNITS[unit]}"]:
        steps = steps[:-1]  # the projection runs in metres; the grid's unit comes last
    if steps[:1] != ["+proj=unitconvert +xy_in=deg +xy_out=rad"] or "unitconvert" in " ".join(
            steps[1:]):
        raise InputError(f"setting projection is {text!r}: PROJ gives no plain conversion from "
                         f"its geographic CRS ({to_grid.definition}); give another projected "
                         "CRS, or local", hint=(("projection", "local"),))
    area = crs.area_of_use
    return Projection(text.strip(), tuple(steps[1:]), geodetic.to_3d(), crs.name,  # type: ignore[union-attr]  # a projected CRS has one
                      None if area is None else (float(area.west), float(area.south),
                                                 float(area.east), float(area.north)),
                      unit=unit)


def _grid_unit(text: str, crs: CRS) -> str:
    """The grid unit of a projected CRS: ``m``, ``ft`` or ``usft``.

    Raises
    ------
    InputError
        Any other unit (a site calibration's grid is in metres or feet).
    """
    if not crs.axis_info:
        return "m"
    info = crs.axis_info[0]
    for name in GRID_UNITS:
        if abs(info.unit_conversion_factor / METRES[name] - 1.0) < 1e-12:
            return name
    raise InputError(f"setting projection is {text!r} ({crs.name}): its grid is in "
                     f"{info.unit_name}, and a site calibration's grid is in metres, feet or "
                     "US survey feet: give the variant of the projection in one of them, or "
                     "local", hint=(("projection", "local"),))


def _steps(definition: str) -> list:
    """The steps of a PROJ definition (``proj=pipeline step proj=a x=1 step ...``) as
    ``+proj=...`` strings; a single operation is one step. A pipeline's global
    parameters (before its first step) go into each step that does not set them itself,
    as PROJ applies them.

    Examples
    --------
    >>> _steps("proj=pipeline ellps=GRS80 step proj=cart step proj=helmert x=1 ellps=bessel")
    ['+proj=cart +ellps=GRS80', '+proj=helmert +x=1 +ellps=bessel']
    """
    tokens = definition.split()
    if not tokens:
        return []
    plus = ["+" + t.lstrip("+") for t in tokens]
    if plus[0] != "+proj=pipeline":
        return [" ".join(plus)]
    first = plus.index("+step") if "+step" in plus else len(plus)
    shared = plus[1:first]
    groups: list[list[str]] = []
    for t in plus[first:]:
        if t == "+step":
            groups.append([])
        else:
            groups[-1].append(t)

    def key(token: str) -> str:
        return token.split("=", 1)[0]

    steps = []
    for group in filter(None, groups):
        own = {key(t) for t in group}
        steps.append(" ".join(group + [g for g in shared if key(g) not in own]))
    return steps


@dataclass(frozen=True)
class DatumChange:
    """How the measured coordinates reach the projection's datum.

    Attributes
    ----------
    steps : tuple of str
        PROJ steps from longitude, latitude (degrees), height in the measured CRS to the
        same in the projection's geographic CRS (empty: the same datum, or a null
        transformation).
    warning : str or None
        Says that the datums differ and which transformation PROJ used.
    """

    steps: tuple
    warning: str | None


def datum_change(measured: CRS, projection: Projection,
                 bounds: tuple[float, float, float, float] | None = None) -> DatumChange:
    """The datum transformation PROJ picks from the measured CRS to the projection's: the
    most accurate one available over ``bounds`` (west, south, east, north in degrees).

    Raises
    ------
    InputError
        PROJ knows none (naming the setting projection).
    """
    import warnings

    from pyproj.transformer import AreaOfInterest, TransformerGroup

    target = projection.geodetic
    a, b = datum_name(measured), datum_name(target)
    if a == b or measured.equals(target, ignore_axis_order=True):
        return DatumChange((), None)
    outside = [c for c in (measured, target) if bounds is not None
               and not _meets(c.area_of_use, bounds)]
    if outside:
        # PROJ would search every pivot for an operation over this area for seconds and
        # find only a ballpark (null) offset: that is the answer, without the search
        return DatumChange((), (
            f"the measured CRS's datum ({a}) differs from the projection's ({b}), but the "
            f"points lie outside the area of use of {outside[0].name}: PROJ knows no "
            "transformation there, none is applied, and the calibration absorbs the shift"))
    area = AreaOfInterest(*bounds) if bounds is not None else None
    with warnings.catch_warnings():  # a better operation whose grid is missing: said below
        warnings.simplefilter("ignore")
        group = TransformerGroup(measured, target, always_xy=True, area_of_interest=area)
    if not group.transformers:
        raise InputError(f"setting projection is {projection.setting!r}: PROJ knows no "
                         f"transformation from the measured CRS's datum ({a}) to the "
                         f"projection's ({b})", hint=(("projection", "local"),))
    tr = group.transformers[0]
    steps = tuple(s for s in _steps(tr.definition) if not s.startswith("+proj=noop"))
    missing = ("" if group.best_available else
               f" (a more accurate one, '{group.unavailable_operations[0].name}', needs a grid "
               "PROJ does not have)")
    return DatumChange(steps, (
        f"the measured CRS's datum ({a}) differs from the projection's ({b}): PROJ's "
        f"transformation '{tr.description}' is used{missing}, and the calibration absorbs "
        "what is left of the shift"))


def _meets(area, bounds: tuple[float, float, float, float]) -> bool:
    """Whether a CRS's area of use (None: the world) meets ``bounds`` (west, south, east,
    north in degrees; west greater than east across the antimeridian, in either).

    Examples
    --------
    >>> from pyproj import CRS
    >>> _meets(CRS("EPSG:4258").area_of_use, (8.5, 49.9, 8.8, 50.3))
    True
    >>> _meets(CRS("EPSG:4258").area_of_use, (49.9, 8.5, 50.3, 8.8))
    False
    """
    if area is None:
        return True
    west, south, east, north = bounds
    if south > area.north or north < area.south:
        return False

    def pieces(w: float, e: float) -> list[tuple[float, float]]:
        return [(w, e)] if w <= e else [(w, 180.0), (-180.0, e)]

    return any(w1 <= e2 and w2 <= e1 for w1, e1 in pieces(west, east)
               for w2, e2 in pieces(area.west, area.east))


def proj_search_path() -> list[str]:
    """The folders where PROJ finds a grid named without a folder: the user's PROJ
    directory, pyproj's data directory and PROJ_DATA (PROJ_LIB before PROJ 9.1), in
    that order, each once.

    Examples
    --------
    >>> import pyproj
    >>> pyproj.datadir.get_user_data_dir() in proj_search_path()
    True
    """
    pyproj = _pyproj()
    folders = [pyproj.datadir.get_user_data_dir(), *pyproj.datadir.get_data_dir().split(
        os.pathsep), *os.environ.get("PROJ_DATA", os.environ.get("PROJ_LIB", "")).split(
        os.pathsep)]
    out: list[str] = []
    for folder in folders:
        if folder and os.path.abspath(folder) not in out:
            out.append(os.path.abspath(folder))
    return out


def find_grid(name: str) -> str | None:
    """The grid file ``name`` (no folder) in PROJ's search path (:func:`proj_search_path`),
    or None. One found only through PROJ_DATA joins pyproj's data directories, so that
    a pipeline naming it runs in this process as it does in ``cct``."""
    pyproj = _pyproj()
    for folder in proj_search_path():
        full = os.path.join(folder, name)
        if os.path.isfile(full):
            if folder not in [os.path.abspath(d) for d in
                              pyproj.datadir.get_data_dir().split(os.pathsep)] + [
                    os.path.abspath(pyproj.datadir.get_user_data_dir())]:
                pyproj.datadir.append_data_dir(folder)
            return full
    return None


def is_bare_name(text: str) -> bool:
    """Whether a grid is named without a folder (``egm96_15.gtx``), as PROJ strings
    name the grids of its search path.

    Examples
    --------
    >>> is_bare_name("egm96_15.gtx"), is_bare_name("./g.gtx"), is_bare_name("/data/g.gtx")
    (True, False, False)
    """
    return bool(text) and os.path.basename(text) == text and text not in (".", "..")


def located_grid(path: str) -> str:
    """The absolute path of a geoid grid given as a path, or as a bare file name that is
    no file here but one in PROJ's search path.

    Raises
    ------
    InputError
        A bare name found nowhere, naming where it was looked for.
    """
    full = os.path.abspath(os.path.expanduser(path))
    if os.path.exists(full) or not is_bare_name(path.strip()):
        return full
    found = find_grid(path.strip())
    if found is None:
        raise InputError(f"setting geoid is {path!r}: no such file here, nor in PROJ's "
                         f"search path ({'; '.join(proj_search_path())}); give the grid's "
                         "path, or put the grid into one of those folders",
                         hint=(("geoid", None),))
    return found


def geoid_grid(path: str) -> str:
    """The absolute path of the ``geoid`` grid, after checking that PROJ reads it: a
    path, or a file's name that PROJ's search path (:func:`proj_search_path`) holds.

    Raises
    ------
    InputError
        Naming the setting: no such file (and, for a name, where it was looked for), a
        folder or device instead of a file, or a file PROJ cannot read as a grid.
    """
    pyproj = _pyproj()
    full = located_grid(path)
    fix = "give a geoid grid PROJ reads (GTX or GeoTIFF)"
    if not os.path.exists(full):
        raise InputError(f"setting geoid is {path!r}: no such file; {fix}",
                         hint=(("geoid", None),))
    if os.path.isdir(full):
        raise InputError(f"setting geoid is {path!r}: this is a folder, not a grid file; {fix}",
                         hint=(("geoid", None),))
    if not os.path.isfile(full):
        raise InputError(f"setting geoid is {path!r}: this is not a regular file (a device or "
                         f"pipe); {fix}", hint=(("geoid", None),))
    if '"' in full:
        raise InputError(f"setting geoid is {path!r}: PROJ strings cannot hold a path with a "
                         "double quote; rename the file or its folder",
                         hint=(("geoid", None),))
    if full.lower().endswith(".gtx"):
        _check_gtx_size(full, path)
    try:
        with c_library_output_hidden():
            pyproj.Transformer.from_pipeline(geoid_step(full))
    except pyproj.exceptions.ProjError:
        raise InputError(f"setting geoid is {path!r}: PROJ cannot read it as a geoid grid; "
                         "give a GTX or GeoTIFF grid file", hint=(("geoid", None),)) from None
    return full


def _check_gtx_size(full: str, path: str) -> None:
    """Refuse a GTX grid whose size is not its 40-byte header's rows times columns of
    4-byte values (a file cut short, which PROJ reads as far as it goes)."""
    import struct

    size = os.path.getsize(full)
    with open(full, "rb") as f:
        head = f.read(40)
    if len(head) < 40:
        return  # not even a header: PROJ's refusal says it is no grid
    rows, cols = struct.unpack(">2i", head[32:40])
    if rows <= 0 or cols <= 0:
        return  # no grid at all: PROJ's refusal says so
    want = 40 + 4 * rows * cols
    if want != size:
        raise InputError(f"setting geoid is {path!r}: the GTX grid is damaged or cut short "
                         f"(its header gives {rows} x {cols} values ({want:,} bytes), the file "
                         f"has {size:,} bytes); give the whole grid file",
                         hint=(("geoid", None),))


def grid_sha256(path: str) -> str:
    """The SHA-256 of a grid file (hex), which a calibration records so that a grid with
    other contents under the same name is refused when it is applied."""
    import hashlib

    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def geoid_step(path: str) -> str:
    """The vgridshift step from ellipsoidal heights to ``h - N`` (a path with spaces in
    double quotes, which PROJ strings allow).

    Examples
    --------
    >>> geoid_step("/data/my grids/g.gtx")
    '+proj=vgridshift +grids="/data/my grids/g.gtx" +multiplier=-1'
    """
    grid = f'"{path}"' if any(c.isspace() for c in path) else path
    return f"+proj=vgridshift +grids={grid} +multiplier=-1"


def run_steps(steps: Sequence[str], coords: np.ndarray, *, label: str = "") -> np.ndarray:
    """Run PROJ steps (a pipeline, forward) on an (n, 3) array; no steps: a copy."""
    pyproj = _pyproj()
    coords = np.array(coords, dtype=float)
    if not steps:
        return coords
    text = " ".join(["+proj=pipeline", *[f"+step {s}" for s in steps]])
    with c_library_output_hidden():
        tr = pyproj.Transformer.from_pipeline(text)
        x, y, z = tr.transform(coords[:, 0], coords[:, 1], coords[:, 2], errcheck=False)
    return np.column_stack([x, y, z])


def check_geographic(ps: PointSet, crs: CRS, *, setting: str = "measured_crs",
                     numbered: bool = False) -> None:
    """Refuse coordinates that cannot be latitude and longitude in ``crs``'s axis order
    (``numbered``: name a point by its position, for coordinates given without rows).

    Longitudes may be written -180..180 or 0..360. A latitude is said to look like a
    longitude (the columns swapped) only when the whole column would be valid
    longitudes, the other column valid latitudes, and the value is beyond a pole by
    more than rounding (0.001 degrees).

    Raises
    ------
    InputError
        Naming the row, the column and the setting.
    """
    lat_col = 0 if lat_first(crs) else 1
    order = "latitude, longitude" if lat_first(crs) else "longitude, latitude"
    found = _out_of_range(ps, lat_col)
    if found is None:
        return
    k, what, column = found
    lats, lons = ps.coords[:, lat_col], ps.coords[:, 1 - lat_col]
    lat = lats[k]
    swapped = (abs(lat) > 90.001 and bool(np.all(np.abs(lats) <= 180.0))
               and bool(np.all(np.abs(lons) <= 90.0)))
    if swapped:
        fix = ("latitude and longitude look swapped: give them in this order, or title "
               "the columns lat, lon, h")
    elif abs(lat) > 90.0 and abs(lat) <= 90.001:
        fix = "it lies beyond the pole: correct this point's latitude"
    else:
        fix = ("these are not geographic coordinates in degrees; give latitude, "
               f"longitude and ellipsoidal height, or leave {setting} blank for plain "
               "coordinates")
    where = (", ".join(filter(None, [ps.label, f"point {k + 1}"])) if numbered
             else ps.label or None)
    raise InputError(f"{what}, but setting {setting} = {crs.name} holds {order}, "
                     f"height (degrees, metres): {fix}", source=where,
                     row=None if numbered else ps.rows[k], column=column,
                     hint=((setting, None),))


def check_grid_points(ps: PointSet, off_site: Callable[[PointSet], bool] | None = None
                      ) -> None:
    """Refuse latitude and longitude where the inverse of a site calibration takes grid
    easting, northing and elevation: a table titled lat, lon; or, unless its columns
    are titled as a grid (E, N), one whose every x and y lie in degree range (|x| <= 90,
    |y| <= 360) and which, taken as grid points, lands off the calibration's site
    (``off_site`` says so; a small local grid near its origin lands on the site and is
    taken).

    Raises
    ------
    InputError
        Naming the table and what to do.
    """
    if ps.grid_titled or not len(ps):
        return
    in_degree_range = bool(np.all(np.abs(ps.coords[:, 0]) <= 90.0)
                           and np.all(np.abs(ps.coords[:, 1]) <= 360.0))
    looks = ps.lat_lon_titled or (in_degree_range and off_site is not None
                                  and off_site(ps))
    if looks:
        why = ("its columns are titled latitude and longitude" if ps.lat_lon_titled else
               "every x and y lies within latitude and longitude's range")
        raise InputError(f"the points look like latitude and longitude ({why}), but the "
                         "inverse of a site calibration takes grid easting, northing and "
                         "elevation: give grid points (title the columns E, N, H if these "
                         "are grid coordinates), or apply the calibration forward",
                         source=ps.label or None)


def check_geographic_range(ps: PointSet, lat_col: int, lat_first_order: bool) -> None:
    """Refuse coordinates outside latitude's and longitude's range (column ``lat_col``
    the latitude), naming the row and column, where no CRS object is at hand (a stored
    calibration).

    Raises
    ------
    InputError
    """
    found = _out_of_range(ps, lat_col)
    if found is None:
        return
    k, what, column = found
    order = "latitude, longitude" if lat_first_order else "longitude, latitude"
    raise InputError(f"{what}, but the calibration takes {order}, height (degrees, metres): "
                     "these are not its GNSS points (grid points go through the inverse)",
                     source=ps.label or None, row=ps.rows[k], column=column)


# a site calibration's points lie within this of their centre: a point beyond it is a
# typing error (a longitude of 181 for -179 written 0..360, a sign) or another site's
SITE_EXTENT_M = 500_000.0


def check_one_site(ps: PointSet, crs: CRS) -> None:
    """Refuse a measured table whose farthest point lies more than :data:`SITE_EXTENT_M`
    from the centre of the others, naming it.

    Raises
    ------
    InputError
        Naming the row and the point.
    """
    if len(ps) < 2:
        return
    lat_col = 0 if lat_first(crs) else 1
    lat, lon = ps.coords[:, lat_col], ps.coords[:, 1 - lat_col]
    d = distances_m(lat, lon, *site_centre(lat, lon))
    k = int(np.argmax(d))
    if d[k] <= SITE_EXTENT_M:
        return
    others = np.arange(len(ps)) != k
    lat0, lon0 = site_centre(lat[others], lon[others])
    far = float(distances_m(lat[k:k + 1], lon[k:k + 1], lat0, lon0)[0])
    raise InputError(f"point {ps.names[k]} lies {far / 1000.0:,.0f} km from the other points' "
                     f"centre ({lat0:.5f}, {lon0:.5f}), farther than a site calibration "
                     "spans: check its latitude and longitude (longitudes above 180 are read "
                     "as 0..360)", source=ps.label or None, row=ps.rows[k])


# a point this far from a calibration's area (and beyond many times its size) is not on
# the site: latitude and longitude swapped, or another site's point
FAR_FROM_SITE_M = 50_000.0
FAR_FROM_SITE_RADII = 20.0


# grid points taken back through a calibration are off its site beyond the larger of
# these: a kilometre, and twice the calibration's radius, from its centre
OFF_SITE_M = 1000.0
OFF_SITE_RADII = 2.0


def lands_off_site(back: np.ndarray, lat_col: int, area: tuple[float, float, float]
                   ) -> bool:
    """Whether any of the geographic points ``back`` (grid points taken back through a
    calibration; latitude in column ``lat_col``) lies off the calibration's ``area``
    (latitude, longitude of its centre, radius in metres), or could not be taken back.

    Examples
    --------
    >>> lands_off_site(np.array([[50.0, 8.0, 0.0]]), 0, (50.0, 8.0, 100.0))
    False
    >>> lands_off_site(np.array([[8.0, 50.02, 0.0]]), 1, (50.0, 8.0, 100.0))
    True
    """
    lat0, lon0, radius = area
    d = distances_m(back[:, lat_col], back[:, 1 - lat_col], lat0, lon0)
    return bool(np.any(~np.isfinite(d) | (d > max(OFF_SITE_M, OFF_SITE_RADII * radius))))


def check_on_site(ps: PointSet, lat_col: int, area: tuple[float, float, float]) -> None:
    """Refuse points far from the calibration's ``area`` (latitude, longitude of its
    centre, radius in metres).

    Raises
    ------
    InputError
        Naming the point and its distance.
    """
    lat0, lon0, radius = area
    d = distances_m(ps.coords[:, lat_col], ps.coords[:, 1 - lat_col], lat0, lon0)
    far = d > max(FAR_FROM_SITE_M, FAR_FROM_SITE_RADII * radius)
    if not far.any():
        return
    k = int(np.flatnonzero(far)[0])
    raise InputError(f"point {ps.names[k]} lies {d[k] / 1000.0:,.0f} km from the calibration's "
                     f"site (centre {lat0:.5f}, {lon0:.5f}, radius {radius:,.0f} m): latitude and "
                     "longitude look swapped, or the point is not on this site",
                     source=ps.label or None, row=ps.rows[k])


def check_geographic_points(ps: PointSet) -> None:
    """Refuse a table titled as a grid (E, N) where a site calibration takes latitude,
    longitude and height.

    Raises
    ------
    InputError
        Naming the table and what to do.
    """
    if ps.grid_titled:
        raise InputError("the points' columns are titled as grid easting and northing, but a "
                         "site calibration transforms latitude, longitude and height to the "
                         "grid: give the GNSS points, or apply the inverse for grid points",
                         source=ps.label or None)


def _out_of_range(ps: PointSet, lat_col: int) -> tuple[int, str, str] | None:
    """The first point whose latitude (column ``lat_col``) lies outside -90..90 or whose
    longitude lies outside -180..360: its position, what is wrong, and its column."""
    lats, lons = ps.coords[:, lat_col], ps.coords[:, 1 - lat_col]
    bad = (np.abs(lats) > 90.0) | (lons < -180.0) | (lons > 360.0)
    if not bad.any():
        return None
    k = int(np.flatnonzero(bad)[0])
    if abs(lats[k]) > 90.0:
        return k, f"latitude {_beyond(lats[k], 90.0)} is outside -90..90", "xyz"[lat_col]
    lon = lons[k]
    return (k, f"longitude {_beyond(lon, 360.0 if lon > 0 else 180.0)} is outside -180..360",
            "xyz"[1 - lat_col])


def _beyond(value: float, bound: float) -> str:
    """``value`` as the message shows it: short, but never rounded onto its ``bound``."""
    short = f"{value:g}"
    return short if abs(float(short)) > bound else repr(float(value))


def in_axis_order(ps: PointSet, crs: CRS) -> PointSet:
    """``ps`` with latitude and longitude in ``crs``'s axis order: a table whose columns
    were titled lat, lon (x latitude, y longitude, :attr:`PointSet.lat_lon_titled`) has
    them swapped for a CRS that holds longitude first; any other table is as given.

    Examples
    --------
    >>> from coordfit.engine.points import PointSet
    >>> from coordfit.engine.site.crs import measured_crs
    >>> ps = PointSet.from_rows([["Name", "Lon", "Lat", "h"], ["a", 8.0, 50.0, 100.0]])
    >>> ps.coords.tolist(), in_axis_order(ps, measured_crs("OGC:CRS84h")).coords.tolist()
    ([[50.0, 8.0, 100.0]], [[8.0, 50.0, 100.0]])
    """
    if not ps.lat_lon_titled or lat_first(crs):
        return ps
    return lat_lon_swapped(ps)


def lat_lon_swapped(ps: PointSet) -> PointSet:
    """``ps`` with its first two coordinates (and their sigmas) swapped."""
    swap = [1, 0, 2]
    w = ps.weights
    return PointSet(names=ps.names, coords=ps.coords[:, swap],
                    weights=w[:, swap] if w is not None and w.ndim == 2 else w,
                    label=ps.label, rows=ps.rows, from_sigmas=ps.from_sigmas,
                    covariance=None if ps.covariance is None
                    else ps.covariance[:, swap][:, :, swap], uses=ps.uses)
