"""Trimble coordinate-system and calibration files (.dc, .cal: one record format), read
and applied.

A file holds one record per line: a 2-character record type, 2 status letters, then the
body. Numbers sit in fixed fields of 16 characters (run together without spaces in some
files), angles in decimal degrees, distances in the file's unit. The records used:

* ``00`` header: of its last 6 flag digits the 2nd is the distance unit (1 metre,
  2 international foot, 3 US survey foot);
* ``64`` projection: a type character (``3`` transverse Mercator, ``;`` double
  stereographic), origin latitude, origin longitude, (0), false northing, false easting,
  (0), scale;
* ``65`` the local ellipsoid: a (metres), 1/f;
* ``49`` datum: a type character (``3`` three parameters, ``2`` seven), WGS 84's a and
  1/f, rx, ry, rz (degrees), tx, ty, tz (metres), scale (ppm): WGS 84 to the local
  datum on geocentric coordinates, coordinate-frame rotations, the exact rotation matrix;
* ``50`` horizontal adjustment after the projection: origin N0, E0, translation tN, tE,
  rotation (degrees, clockwise), scale k; ``N' = N0 + tN + k (dN cos a - dE sin a)``,
  ``E' = E0 + tE + k (dE cos a + dN sin a)`` with dN = N - N0, dE = E - E0;
* ``81`` vertical adjustment: a type character (``1`` inclined plane, ``2`` geoid model),
  origin N0, E0, constant C, slope N, slope E (ratios), from body column 82 the geoid's
  name; ``elev = H + C + sN (N' - N0) + sE (E' - E0)``, H the local ellipsoidal height
  (type 1) or ``h - N_geoid`` on WGS 84 (type 2);
* ``C8`` names (system, zone, datum; 32 characters each); ``66`` a calibration point's
  WGS 84 latitude, longitude, height after its name (16 characters), ``69`` its grid N,
  E, elevation.

Examples
--------
>>> fields = lambda *values: "".join(f"{v:16.6f}" for v in values)
>>> text = ("00NMDC\\n64NM3" + fields(0, 9, 0, 0, 500000, 0, 0.9996) + "\\n65NM"
...         + fields(6378137.0, 298.257223563) + "\\n")
>>> dc = read_dc(text)
>>> dc.projection.kind, dc.unit
('transverse Mercator', 'm')
>>> np.round(DcTransform(dc).apply([[50.0, 9.0, 100.0]]), 3).tolist()
[[500000.0, 5538630.703, 100.0]]
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InputError
from ..points import PointSet
from ..units import METRES
from .crs import (
    check_geographic_points,
    check_geographic_range,
    check_grid_points,
    check_on_site,
    distances_m,
    geoid_step,
    lands_off_site,
    located_grid,
    site_centre,
)
from .ggf import read_ggf

FIELD = 16  # characters of a numeric field
NAME = 32  # characters of a C8 name
GEOID_COLUMN = 81  # 0-based body column where record 81's geoid name starts
UNITS = {"1": "m", "2": "ft", "3": "usft"}
PROJECTIONS = {"3": ("transverse Mercator", "tmerc"), ";": ("double stereographic", "sterea")}
DATUM_KINDS = {"3": "three-parameter", "2": "seven-parameter"}
VERTICAL_KINDS = {"1": "inclined plane", "2": "geoid model"}
WGS84 = (6378137.0, 298.257223563)
RECORD_NAMES = {"00": "header", "64": "projection", "65": "ellipsoid", "49": "datum",
                "50": "horizontal adjustment", "81": "vertical adjustment", "C8": "names",
                "66": "calibration point (WGS 84)", "69": "calibration point (grid)"}
FIELDS = {"64": 7, "65": 2, "49": 9, "50": 6, "81": 5}
USES = ("Y", "N", "H", "V")


@dataclass(frozen=True)
class DcProjection:
    """Record 64 on the ellipsoid of record 65 (false easting and northing in the file's
    unit)."""

    kind: str
    proj: str
    lat0: float
    lon0: float
    false_northing: float
    false_easting: float
    scale: float
    a: float = WGS84[0]
    rf: float = WGS84[1]


@dataclass(frozen=True)
class DcDatum:
    """Record 49: WGS 84 to the local datum (coordinate frame; angles in degrees)."""

    kind: str
    wgs84: tuple[float, float]
    rotation_deg: tuple[float, float, float]
    translation: tuple[float, float, float]
    scale_ppm: float


@dataclass(frozen=True)
class DcHorizontal:
    """Record 50 (distances in the file's unit, rotation in degrees clockwise)."""

    north0: float
    east0: float
    t_north: float
    t_east: float
    rotation_deg: float
    scale: float


@dataclass(frozen=True)
class DcVertical:
    """Record 81 (constant in the file's unit, slopes as ratios)."""

    kind: str
    north0: float
    east0: float
    constant: float
    slope_north: float
    slope_east: float
    geoid: str = ""


@dataclass(frozen=True)
class DcPoint:
    """A calibration point of records 66 and 69 (either side may be missing), with its
    use: Y (both adjustments), N (a check point), H (horizontal only), V (vertical only)."""

    name: str
    geographic: tuple[float, float, float] | None = None
    grid: tuple[float, float, float] | None = None  # north, east, elevation
    use: str = "Y"


@dataclass
class DcFile:
    """What a .dc or .cal file says."""

    unit: str = "m"
    projection: DcProjection | None = None
    ellipsoid: tuple[float, float] | None = None  # record 65, joined into the projection
    datum: DcDatum | None = None
    horizontal: DcHorizontal | None = None
    vertical: DcVertical | None = None
    names: tuple[str, str, str] = ("", "", "")
    points: list[DcPoint] = field(default_factory=list)
    source: str = ""


class _Record:
    """One line of the file, with what its messages need to name it."""

    def __init__(self, line: str, row: int, source: str):
        self.kind, self.body, self.row, self.source = line[:2], line[4:], row, source

    def error(self, what: str) -> InputError:
        """What is wrong with this record (one of the kinds read)."""
        return InputError(f"record {self.kind} ({RECORD_NAMES[self.kind]}) {what}",
                          source=self.source or None, row=self.row)

    def numbers(self, count: int, start: int = 0) -> list[float]:
        """``count`` numbers in 16-character fields from body column ``start``."""
        text = self.body[start:]
        got = []
        for k in range(count):
            raw = text[k * FIELD:(k + 1) * FIELD]
            cell = raw.strip()
            # numbers are right-aligned in their fields: a short last field is cut off
            if not cell or len(raw) < FIELD:
                raise self.error(f"has {k} of its {count} numeric fields (16 characters "
                                 "each): the file is cut short or damaged; export it again "
                                 "from the field software")
            try:
                value = float(cell)
            except ValueError:
                raise self.error(f"field {k + 1} is {cell!r}, not a number: the file is "
                                 "damaged; export it again from the field software") from None
            if not np.isfinite(value):
                raise self.error(f"field {k + 1} is {cell!r}, not a finite number: export "
                                 "the file again from the field software")
            got.append(value)
        return got

    def type_character(self, kinds: dict, what: str) -> str:
        char = self.body[:1]
        if char not in kinds:
            known = ", ".join(f"{k!r} ({v if isinstance(v, str) else v[0]})"
                              for k, v in kinds.items())
            raise self.error(f"has the {what} type {char!r}, which coordfit does not know: "
                             f"it reads {known}")
        return char


def read_dc(text: str, source: str = "") -> DcFile:
    """Read the records of a .dc or .cal file.

    Raises
    ------
    InputError
        Naming the file, the row (line) and the record, and what to do.
    """
    dc = DcFile(source=source)
    lines = text.splitlines()
    if not lines or not lines[0].startswith("00"):
        raise InputError("not a Trimble coordinate-system file: its first record is not the "
                         "00 header; give a .dc or .cal file as the field software writes it",
                         source=source or None, row=1)
    points: dict[str, DcPoint] = {}
    seen = set()
    for row, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        rec = _Record(line, row, source)
        if rec.kind in FIELDS and rec.kind in seen:
            raise rec.error("appears twice: a file holds one of it; give the file as the field "
                            "software wrote it")
        seen.add(rec.kind)
        if rec.kind == "00":
            dc.unit = _unit(rec)
        elif rec.kind == "64":
            char = rec.type_character(PROJECTIONS, "projection")
            lat0, lon0, _, fn, fe, _, k = rec.numbers(7, 1)
            kind, proj = PROJECTIONS[char]
            dc.projection = DcProjection(kind, proj, lat0, lon0, fn, fe, k)
        elif rec.kind == "65":
            a, rf = rec.numbers(2)
            dc.ellipsoid = (a, rf)
        elif rec.kind == "49":
            char = rec.type_character(DATUM_KINDS, "datum")
            a, rf, rx, ry, rz, tx, ty, tz, s = rec.numbers(9, 1)
            dc.datum = DcDatum(DATUM_KINDS[char], (a, rf), (rx, ry, rz), (tx, ty, tz), s)
        elif rec.kind == "50":
            dc.horizontal = DcHorizontal(*rec.numbers(6))
        elif rec.kind == "81":
            char = rec.type_character(VERTICAL_KINDS, "vertical adjustment")
            north0, east0, constant, slope_n, slope_e = rec.numbers(5, 1)
            geoid = rec.body[GEOID_COLUMN:].strip()
            if char == "2" and not geoid:
                raise rec.error("is a geoid model without the geoid's name (from column 82): "
                                "export the file again from the field software")
            dc.vertical = DcVertical(VERTICAL_KINDS[char], north0, east0, constant, slope_n,
                                     slope_e, geoid)
        elif rec.kind == "C8":
            body = rec.body
            dc.names = tuple(body[k * NAME:(k + 1) * NAME].strip()  # type: ignore[assignment]
                             for k in range(3))
        elif rec.kind in ("66", "69"):
            name = rec.body[:FIELD].strip()
            if not name:
                raise rec.error("has no point name (its first 16 characters): give the file "
                                "as the field software wrote it")
            first, second, third = rec.numbers(3, FIELD)
            values = (first, second, third)
            old = points.get(name, DcPoint(name))
            if rec.kind == "66":
                points[name] = DcPoint(name, values, old.grid, old.use)
            else:
                points[name] = DcPoint(name, old.geographic, values, _use(rec))
    if dc.projection is None:
        raise InputError("the file has no projection (record 64): give a coordinate-system "
                         "file that holds its projection", source=source or None)
    if dc.ellipsoid is not None:
        p = dc.projection
        dc.projection = DcProjection(p.kind, p.proj, p.lat0, p.lon0, p.false_northing,
                                     p.false_easting, p.scale, *dc.ellipsoid)
    dc.points = list(points.values())
    return dc


def _use(rec: _Record) -> str:
    """The use a record 69 gives its point after its numbers (Y when it gives none)."""
    flag = rec.body[4 * FIELD:].strip().upper()
    if not flag:
        return "Y"
    if flag not in USES:
        raise rec.error(f"gives the point the use {flag!r} after its numbers: it must be Y "
                        "(both adjustments), N (a check point), H (horizontal only) or V "
                        "(vertical only)")
    return flag


def _unit(rec: _Record) -> str:
    digits = rec.body.rstrip()[-6:]
    if len(digits) < 6 or not digits.isdigit():
        return "m"  # a header without its flags: the metre, as the field software assumes
    if digits[1] not in UNITS:
        raise rec.error(f"gives the distance unit {digits[1]!r} (2nd of its last 6 flag "
                        "digits), which coordfit does not know: it reads 1 (metre), 2 "
                        "(international foot) and 3 (US survey foot)")
    return UNITS[digits[1]]


def dc_text(dc: DcFile) -> str:
    """The records of ``dc`` as a .dc/.cal file's text (one record a line, numbers in
    16-character fields with as many decimals as fit), as :func:`read_dc` reads it.

    Raises
    ------
    InputError
        A number too large for a field.
    """
    char = {kind: key for key, kind in UNITS.items()}[dc.unit]
    lines = [f"00NMDC{dc.names[0][:NAME]:<{NAME}}{char.rjust(2, '0')}0000"]
    lines.append("C8NM" + "".join(f"{name[:NAME]:<{NAME}}" for name in dc.names).rstrip())
    p = dc.projection
    if p is not None:
        kind = next(k for k, v in PROJECTIONS.items() if v[1] == p.proj)
        lines.append(f"64NM{kind}" + fields(p.lat0, p.lon0, 0.0, p.false_northing,
                                           p.false_easting, 0.0, p.scale))
        lines.append("65NM" + fields(p.a, p.rf))
    d = dc.datum
    if d is not None:
        kind = next(k for k, v in DATUM_KINDS.items() if v == d.kind)
        lines.append(f"49NM{kind}" + fields(*d.wgs84, *d.rotation_deg, *d.translation,
                                           d.scale_ppm))
    h = dc.horizontal
    if h is not None:
        lines.append("50NM" + fields(h.north0, h.east0, h.t_north, h.t_east, h.rotation_deg,
                                     h.scale))
    v = dc.vertical
    if v is not None:
        kind = next(k for k, name in VERTICAL_KINDS.items() if name == v.kind)
        lines.append(f"81NM{kind}" + fields(v.north0, v.east0, v.constant, v.slope_north,
                                           v.slope_east) + v.geoid)
    for point in dc.points:
        if point.geographic is not None:
            lines.append(f"66NM{point.name[:FIELD]:<{FIELD}}" + fields(*point.geographic))
        if point.grid is not None:
            lines.append(f"69NM{point.name[:FIELD]:<{FIELD}}" + fields(*point.grid)
                         + point.use)
    return "\n".join(lines) + "\n"


def fields(*values: float) -> str:
    """Numbers in 16-character fields, each with as many decimals (up to 14) as fit.

    >>> fields(5538630.703123456, -0.5)
    '5538630.70312346-0.5000000000000'
    """
    out = []
    for value in values:
        value = float(value)
        for places in range(14, -1, -1):
            cell = f"{value:{FIELD}.{places}f}"
            if len(cell) <= FIELD:
                break
        if len(cell) > FIELD or not np.isfinite(value):
            raise InputError(f"the value {value!r} does not fit a 16-character field of a "
                             ".dc/.cal file")
        out.append(cell)
    return "".join(out)


def read_dc_file(path: str | Path) -> DcFile:
    """:func:`read_dc` of a file (Latin-1, as the field software writes it)."""
    path = Path(path)
    try:
        text = path.read_bytes().decode("latin-1")
    except OSError as exc:
        raise InputError(f"cannot read the file: {exc.strerror}", source=str(path)) from None
    return read_dc(text, path.name)


class DcTransform:
    """A Trimble coordinate system applied: WGS 84 latitude, longitude, ellipsoidal height
    (degrees, metres) to grid easting, northing, elevation in the file's unit, and back.

    Parameters
    ----------
    dc : DcFile
    geoid : str, optional
        A geoid grid PROJ reads (GTX or GeoTIFF), for a vertical adjustment of type 2.
    """

    kind = "trimble"

    def __init__(self, dc: DcFile, geoid: str | None = None, *, inverted: bool = False):
        import pyproj

        self.dc, self.inverted = dc, inverted
        self.geoid = located_grid(geoid) if geoid else geoid
        if dc.vertical is not None and dc.vertical.kind == "geoid model" and not geoid:
            raise InputError(f"the file's vertical adjustment is the geoid model "
                             f"{dc.vertical.geoid!r}: give its grid (a .ggf, GTX or GeoTIFF "
                             "file) as the geoid", source=dc.source or None,
                             hint=(("geoid", None),))
        self.metres = METRES[dc.unit]
        p = dc.projection
        assert p is not None
        self._datum = pyproj.Transformer.from_pipeline(self._datum_pipeline())
        self._grid = pyproj.Transformer.from_pipeline(
            f"+proj={p.proj} +lat_0={p.lat0!r} +lon_0={p.lon0!r} +k_0={p.scale!r} "
            f"+x_0={p.false_easting * self.metres!r} +y_0={p.false_northing * self.metres!r} "
            f"+a={p.a!r} +rf={p.rf!r}")
        self.area = _calibration_area(dc)
        self._undulation = _geoid_model(self.geoid) if self.geoid else None

    def _datum_pipeline(self) -> str:
        """WGS 84 (lon, lat in degrees, h) to the local datum's lon, lat, h."""
        dc, p = self.dc, self.dc.projection
        assert p is not None
        d = dc.datum
        a, rf = d.wgs84 if d is not None else WGS84
        steps = ["+proj=unitconvert +xy_in=deg +xy_out=rad", f"+proj=cart +a={a!r} +rf={rf!r}"]
        if d is not None:
            rx, ry, rz = (3600.0 * r for r in d.rotation_deg)
            tx, ty, tz = d.translation
            steps.append(f"+proj=helmert +x={tx!r} +y={ty!r} +z={tz!r} +rx={rx!r} +ry={ry!r} "
                         f"+rz={rz!r} +s={d.scale_ppm!r} +convention=coordinate_frame +exact")
        steps += [f"+inv +proj=cart +a={p.a!r} +rf={p.rf!r}",
                  "+proj=unitconvert +xy_in=rad +xy_out=deg"]
        return " ".join(["+proj=pipeline", *[f"+step {s}" for s in steps]])

    def given_points(self, points: PointSet, *, inverse: bool = False) -> PointSet:
        """``points`` as :meth:`apply` takes them: forward, WGS 84 latitude, longitude
        (degrees) and ellipsoidal height; with ``inverse``, grid easting, northing and
        elevation in the file's unit.

        Raises
        ------
        InputError
            A table titled as a grid given forward, or latitude and longitude given for
            the inverse.
        """
        if inverse:
            check_grid_points(points, None if self.area is None else self._off_site)
            return points
        check_geographic_points(points)
        check_geographic_range(points, 0, True)
        if self.area is not None:
            check_on_site(points, 0, self.area)
        return points

    def _off_site(self, grid: PointSet) -> bool:
        """Whether grid points taken back land off the calibration points' area (beyond
        twice its radius, and at least a kilometre, from its centre)."""
        assert self.area is not None
        return lands_off_site(DcTransform(self.dc, self.geoid, inverted=True).apply(
            grid.coords), 0, self.area)

    @property
    def units(self) -> dict:
        geo = {"measured": "deg", "reference": self.dc.unit}
        return {"measured": geo["reference"], "reference": "deg"} if self.inverted else geo

    def inverse(self) -> DcTransform:
        return DcTransform(self.dc, self.geoid, inverted=not self.inverted)

    def apply(self, points: ArrayLike) -> NDArray[np.float64]:
        pts = np.array(points, dtype=float).reshape(-1, 3)
        return self._backward(pts) if self.inverted else self._forward(pts)

    __call__ = apply

    def _forward(self, pts: np.ndarray) -> np.ndarray:
        lat, lon, h = pts.T
        lon_l, lat_l, h_l = self._datum.transform(lon, lat, h, errcheck=False)
        e, n = (np.asarray(c) / self.metres for c in self._grid.transform(lon_l, lat_l))
        n2, e2 = self._horizontal(n, e)
        height = h_l if self._undulation is None else h - self._undulation(lat, lon)
        return np.column_stack([e2, n2, self._elevation(np.asarray(height) / self.metres,
                                                        n2, e2)])

    def _backward(self, pts: np.ndarray) -> np.ndarray:
        e2, n2, elev = pts.T
        n, e = self._horizontal(n2, e2, inverse=True)
        lon_l, lat_l = self._grid.transform(e * self.metres, n * self.metres, direction="INVERSE",
                                            errcheck=False)
        height = self._elevation(elev, n2, e2, inverse=True) * self.metres
        if self._undulation is None:
            lon, lat, h = self._datum.transform(lon_l, lat_l, height, direction="INVERSE",
                                                errcheck=False)
            return np.column_stack([lat, lon, h])
        # h - N is given on WGS 84: the local height the datum step needs follows from
        # the WGS 84 point, which depends on it only through the datum's rotation
        h_local = height
        for _ in range(3):
            lon, lat, _ = self._datum.transform(lon_l, lat_l, h_local, direction="INVERSE",
                                                errcheck=False)
            h = height + self._undulation(lat, lon)
            h_local = np.asarray(self._datum.transform(lon, lat, h, errcheck=False))[2]
        return np.column_stack([lat, lon, h])

    def _horizontal(self, n, e, inverse=False):
        a = self.dc.horizontal
        n, e = np.asarray(n, dtype=float), np.asarray(e, dtype=float)
        if a is None:
            return n, e
        c, s = np.cos(np.radians(a.rotation_deg)), np.sin(np.radians(a.rotation_deg))
        if not inverse:
            dn, de = n - a.north0, e - a.east0
            return (a.north0 + a.t_north + a.scale * (dn * c - de * s),
                    a.east0 + a.t_east + a.scale * (de * c + dn * s))
        u, v = (n - a.north0 - a.t_north) / a.scale, (e - a.east0 - a.t_east) / a.scale
        return a.north0 + u * c + v * s, a.east0 + v * c - u * s

    def _elevation(self, height, n2, e2, inverse=False):
        v = self.dc.vertical
        if v is None:
            return np.asarray(height, dtype=float)
        offset = v.constant + v.slope_north * (n2 - v.north0) + v.slope_east * (e2 - v.east0)
        return height - offset if inverse else height + offset


def _geoid_model(path: str) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """N (metres) at WGS 84 latitudes and longitudes (degrees): a Trimble .ggf grid
    interpolated biquadratically, or a grid PROJ reads (GTX, GeoTIFF) by its vgridshift."""
    import pyproj

    if str(path).lower().endswith(".ggf"):
        return read_ggf(path).undulation
    step = pyproj.Transformer.from_pipeline(
        "+proj=pipeline +step +proj=unitconvert +xy_in=deg +xy_out=rad +step "
        + geoid_step(path))

    def undulation(lat, lon):
        lat = np.asarray(lat, dtype=float)
        return -np.asarray(step.transform(lon, lat, np.zeros_like(lat), errcheck=False)[2])
    return undulation


def _calibration_area(dc: DcFile) -> tuple[float, float, float] | None:
    """The centre (latitude, longitude) and radius (metres) of the file's calibration
    points on WGS 84, or None for a file without them."""
    geographic = np.array([p.geographic for p in dc.points if p.geographic is not None])
    if not len(geographic):
        return None
    lat0, lon0 = site_centre(geographic[:, 0], geographic[:, 1])
    radius = distances_m(geographic[:, 0], geographic[:, 1], lat0, lon0).max()
    return lat0, lon0, float(radius)
