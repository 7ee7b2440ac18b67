"""A fresh adversarial corpus: site calibrations, covariances, Use flags, batches, geoids
and parameter files.

Every case writes its inputs, hashes them, runs the command line in process under the
time limit of the main corpus (``test_bad_input_corpus.run_case``: no traceback, no
"internal error", every input byte for byte unchanged) and checks the outcome a
surveyor expects:

* bad input: the exit code of the README (2 bad input, 3 geometry, 4 matching) and a
  message of one or two lines that names the file, row, column or setting;
* valid but unusual input: exit 0 and an answer checked against an oracle that does
  not use coordfit: the reference points are built with PROJ (pyproj) from a known
  transformation, or the estimate is recomputed here with numpy and scipy.
"""
from __future__ import annotations

import copy
import csv
import hashlib
import json
import re
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyproj
import pytest
from openpyxl import load_workbook
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation
from test_bad_input_corpus import run_case

from helpers import EXAMPLES

M_TEXT = (EXAMPLES / "seed1_measured.csv").read_text()
R_TEXT = (EXAMPLES / "seed1_reference.csv").read_text()
M_ROWS = [line.split(",") for line in M_TEXT.splitlines()[1:]]
R_ROWS = [line.split(",") for line in R_TEXT.splitlines()[1:]]
GNSS = (EXAMPLES / "site_gnss.csv").read_text()
GRID = (EXAMPLES / "site_grid.csv").read_text()
GNSS_ROWS = [line.split(",") for line in GNSS.splitlines()[1:]]
GRID_ROWS = [line.split(",") for line in GRID.splitlines()[1:]]
PAIR = {"m.csv": M_TEXT, "r.csv": R_TEXT}
SITE_PAIR = {"g.csv": GNSS, "grid.csv": GRID}
FIT = ["fit", "{d}/m.csv", "{d}/r.csv"]
SITE = ["fit", "{d}/g.csv", "{d}/grid.csv", "--model", "site", "--measured-crs", "EPSG:4937",
        "--projection", "EPSG:25832"]
ARCSEC = 180.0 * 3600.0 / np.pi
UTM32 = "+proj=utm +zone=32 +ellps=GRS80"


# ---------------------------------------------------------------------- tables
def table(header, rows, sep=","):
    """A point file: the header line (or None) and one line per row."""
    head = "" if header is None else header + "\n"
    return head + "".join(sep.join(str(v) for v in r) + "\n" for r in rows)


def with_columns(rows, titles, values, header="name,x,y,z"):
    """``rows`` with more columns ``titles`` holding ``values`` (one list a row)."""
    return table(f"{header},{titles}", [[*r, *v] for r, v in zip(rows, values)])


def fit_json(tmp_path, files, args):
    code, out, err = run_case(tmp_path, files, [*args, "--json"])
    assert code == 0, err
    return json.loads(out), err


def error_part(err):
    """The error message on stderr (the notes before it are not part of it)."""
    at = err.find("coordfit: error: ")
    return err[at:] if at >= 0 else err


def refused(tmp_path, files, args, code, fragments, starts=("coordfit: error: ", "Usage:",
                                                             "Error:")):
    """Run a refusal: its exit code, the fragments of its message (a tuple is any one of
    them), and a message of at most two lines."""
    got, out, err = run_case(tmp_path, files, args)
    assert got == code, f"exit {got}, expected {code}; stderr: {err!r}; stdout: {out[:300]!r}"
    message = error_part(err)
    for fragment in fragments:
        options = fragment if isinstance(fragment, tuple) else (fragment,)
        assert any(f.format(d=tmp_path) in message for f in options), (fragment, err)
    if not err.startswith("Usage:"):  # click's own usage errors have their layout
        assert len(message.strip().splitlines()) <= 2, err
    assert message.startswith(starts) or "Usage:" in err, err
    return err


# ---------------------------------------------------------------------- synthetic sites
@dataclass
class Site:
    """A site built with PROJ: GNSS points and their grid through a known pipeline."""

    gnss: str
    grid: str
    truth: str                 # PROJ pipeline: longitude, latitude (deg), H -> grid E, N, Z
    lat: np.ndarray
    lon: np.ndarray
    h: np.ndarray
    e: np.ndarray
    n: np.ndarray
    z: np.ndarray
    geoid: object = None

    def grid_of(self, lat, lon, h):
        """The true grid coordinates of GNSS points."""
        lat, lon, h = (np.asarray(v, dtype=float) for v in (lat, lon, h))
        H = h - (self.geoid(lat, lon) if self.geoid else 0.0)
        x, y, z = pyproj.Transformer.from_pipeline(self.truth).transform(lon, lat, H)
        return np.column_stack([x, y, z])


def make_site(lat0, lon0, *, n=8, half=(0.01, 0.015), projection=UTM32,
              ellps="+ellps=GRS80", helmert=(-473000.0, -5547000.0, 1.000035, -180.0),
              vertical=(-47.9, 3.0, -2.0), geoid=None, seed=1, latlon=None,
              order="lat_first", names=None, header=True, lon360=False):
    """A site about ``lat0, lon0``: the grid is ``helmert(projection(lat, lon))`` and the
    elevation ``H + dh + slopes`` (EPSG 1046, PROJ vertoffset) with ``H = h - N``
    (``geoid`` a function of latitude and longitude); noise free."""
    rng = np.random.default_rng(seed)
    if latlon is None:
        lat = lat0 + rng.uniform(-half[0], half[0], n)
        lon = lon0 + rng.uniform(-half[1], half[1], n)
    else:
        lat, lon = (np.asarray(v, dtype=float) for v in latlon)
        n = len(lat)
    lon = (lon + 180.0) % 360.0 - 180.0
    h = 150.0 + rng.uniform(-10.0, 10.0, n)
    steps = ["+proj=unitconvert +xy_in=deg +xy_out=rad"]
    if vertical is not None:
        dh, s_lat, s_lon = vertical
        steps.append(f"+proj=vertoffset +lat_0={lat0} +lon_0={lon0} +dh={dh} "
                     f"+slope_lat={s_lat} +slope_lon={s_lon} {ellps}")
    steps.append(projection)
    tx, ty, s, theta = helmert
    steps.append(f"+proj=helmert +x={tx} +y={ty} +s={s} +theta={theta}")
    truth = "+proj=pipeline " + " ".join("+step " + s for s in steps)
    site = Site("", "", truth, lat, lon, h, *([None] * 3), geoid=geoid)
    e, nn, z = site.grid_of(lat, lon, h).T
    names = names or [f"P{k + 1}" for k in range(n)]
    if order == "lon_first":
        rows = [[a, f"{b:.12f}", f"{c:.12f}", f"{d:.6f}"] for a, b, c, d in zip(names, lon, lat, h)]
        head = "Name,Lon,Lat,h"
    else:
        rows = [[a, f"{c:.12f}", f"{b:.12f}", f"{d:.6f}"] for a, b, c, d in zip(names, lon, lat, h)]
        head = "Name,Lat,Lon,h"
    site.gnss = table(head if header else None, rows)
    site.grid = table("Name,Easting,Northing,Elevation" if header else None,
                      [[a, f"{b:.6f}", f"{c:.6f}", f"{d:.6f}"] for a, b, c, d in
                       zip(names, e, nn, z)])
    site.e, site.n, site.z = e, nn, z
    if lon360:  # the table writes longitudes 0..360 (the truth keeps -180..180)
        site.gnss = table(head if header else None,
                          [[r[0], r[1], f"{float(r[2]) % 360.0:.12f}", r[3]] for r in rows])
    return site


def fresh_points(site, k=6, seed=99):
    """Points inside the site that took no part in the fit: latitude, longitude, h."""
    rng = np.random.default_rng(seed)
    lat = rng.uniform(site.lat.min(), site.lat.max(), k)
    lon0 = site.lon[0]
    dlon = (site.lon - lon0 + 180.0) % 360.0 - 180.0
    lon = (lon0 + rng.uniform(dlon.min(), dlon.max(), k) + 180.0) % 360.0 - 180.0
    h = rng.uniform(site.h.min(), site.h.max(), k)
    return lat, lon, h


def run_pipeline(text, a, b, c, inverse=False):
    tr = pyproj.Transformer.from_pipeline(text)
    direction = "INVERSE" if inverse else "FORWARD"
    return np.column_stack(tr.transform(a, b, c, direction=direction))


def check_recovery(site, result, *, lat_first=True, parameters=True, tol=1e-3):
    """The fit reproduces the truth: RMS near zero, the Helmert scale and rotation and the
    slopes of the truth (when ``parameters``), and the fitted pipeline moves fresh points
    where the truth does."""
    assert result["rms"] < 1e-4, result["rms"]
    helmert = re.search(r"\+proj=helmert \+x=(\S+) \+y=(\S+) \+s=(\S+) \+theta=(\S+)",
                        site.truth).groups()
    s_true, theta_true = float(helmert[2]), float(helmert[3])
    if parameters:
        h = result["horizontal"]
        assert h["ds_ppm"] == pytest.approx((s_true - 1.0) * 1e6, abs=0.02)
        assert h["rotation_deg"] * 3600.0 == pytest.approx(-theta_true, abs=0.02)
    if result["vertical"] and "vertoffset" in site.truth:
        v = result["vertical"]
        s_lat, s_lon = (float(x) for x in re.search(r"slope_lat=(\S+) \+slope_lon=(\S+)",
                                                      site.truth).groups())
        assert v["slope_lat_arcsec"] == pytest.approx(s_lat, abs=0.02)
        assert v["slope_lon_arcsec"] == pytest.approx(s_lon, abs=0.02)
    lat, lon, h = fresh_points(site)
    want = site.grid_of(lat, lon, h)
    got = (run_pipeline(result["proj_string"], lat, lon, h) if lat_first else
           run_pipeline(result["proj_string"], lon, lat, h))
    if not result["vertical"]:
        got[:, 2] = want[:, 2]  # heights pass through: not part of the truth then
    assert np.abs(got - want).max() < tol, np.abs(got - want).max()


# ====================================================================== site calibration
def _swapped_grid():
    return table(None, [[n, y, x, z] for n, x, y, z in GRID_ROWS])


def _coincident():
    site = make_site(50.11, 8.68, latlon=([50.11] * 5, [8.68] * 5))
    return {"g.csv": site.gnss, "grid.csv": site.grid}


def _collinear():
    lat = 50.11 + np.linspace(-0.01, 0.01, 6)
    site = make_site(50.11, 8.68, latlon=(lat, np.full(6, 8.68)))
    return {"g.csv": site.gnss, "grid.csv": site.grid}


def _first(k):
    return {"g.csv": table("Name,Lat,Lon,h", GNSS_ROWS[:k]), "grid.csv": GRID}


def _lon(value):
    rows = copy.deepcopy(GNSS_ROWS)
    rows[3][2] = value
    return {"g.csv": table("Name,Lat,Lon,h", rows), "grid.csv": GRID}


def _massachusetts():
    """A site in Massachusetts on a metric grid (NAD83 / Massachusetts Mainland, metres)."""
    lcc = ("+proj=lcc +lat_0=41 +lon_0=-71.5 +lat_1=42.6833333333333 +lat_2=41.7166666666667 "
           "+x_0=200000 +y_0=750000 +ellps=GRS80")
    site = make_site(42.36, -71.06, projection=lcc, helmert=(-236000.0, -900000.0, 1.0, 0.0))
    return {"g.csv": site.gnss, "grid.csv": site.grid}


SITE_REFUSALS = [
    ("site-all-points-at-one-place", _coincident(), SITE + ["--vertical", "shift"], 3,
     [("coincide", "same place", "same position", "identical", "one position")]),
    ("site-one-point-shift", _first(1), SITE + ["--vertical", "shift"], 3,
     ["needs at least 2 common points, found 1"]),
    ("site-two-points-plane", _first(2), SITE, 2,
     ["setting vertical is plane", "at least 4", "--vertical shift"]),
    ("site-collinear-plane", _collinear(), SITE, 3,
     ["lie on or near one line", "--vertical shift"]),
    ("site-max-scale-zero", SITE_PAIR, SITE + ["--max-scale-ppm", "0"], 2,
     ["--max-scale-ppm 0: it must be a positive number"]),
    ("site-max-slope-negative", SITE_PAIR, SITE + ["--max-slope-ppm", "-3"], 2,
     ["--max-slope-ppm -3: it must be a positive number"]),
    ("site-max-slope-huge", SITE_PAIR, SITE + ["--max-slope-ppm", "1e13"], 2,
     ["--max-slope-ppm 1e13: it must be a number from 1e-12 to 1e+12"]),
    ("site-h-tolerance-nan", SITE_PAIR, SITE + ["--h-tolerance", "nan"], 2,
     ["--h-tolerance nan"]),
    ("site-crs-geocentric", SITE_PAIR, SITE[:6] + ["EPSG:4978"], 2,
     ["setting measured_crs is 'EPSG:4978'", "not a geographic CRS"]),
    ("site-crs-vertical", SITE_PAIR, SITE[:6] + ["EPSG:5703"], 2,
     ["setting measured_crs is 'EPSG:5703'", "not a geographic CRS"]),
    ("site-crs-on-the-moon", SITE_PAIR, SITE[:6] + ["IAU_2015:30100", "--projection",
                                                     "EPSG:25832"], 2,
     ["PROJ knows no transformation", "projection"]),
    ("site-projection-gibberish", SITE_PAIR, SITE[:6] + ["EPSG:4937", "--projection",
                                                          "UTM32"], 2,
     ["setting projection is 'UTM32': PROJ does not know this CRS"]),
    ("site-projection-geographic", SITE_PAIR, SITE[:6] + ["EPSG:4937", "--projection",
                                                           "EPSG:4326"], 2,
     ["setting projection is 'EPSG:4326'", "not a projected CRS"]),
    ("site-crs84-given-lat-first", {"g.csv": table(None, GNSS_ROWS), "grid.csv": GRID},
     SITE[:6] + ["OGC:CRS84h", "--projection", "EPSG:25832"], 2,
     ["mirror image", "longitude, latitude, height"]),
    ("site-grid-x-is-northing", {"g.csv": GNSS, "grid.csv": _swapped_grid()}, SITE, 2,
     ["mirror image", "x = easting, y = northing"]),
    # 181 is -179 (longitudes may be written 0..360): one point 12,000 km from the others
    ("site-one-longitude-181", _lon("181.0"), SITE, 2, ["g.csv", ("row 5", "GCP4")]),
    ("site-longitude-minus-181", _lon("-181.0"), SITE, 2,
     ["g.csv, row 5, column y: longitude -181 is outside"]),
    ("site-lock-rx", SITE_PAIR, SITE + ["--lock", "rx"], 2,
     ["setting lock has rx", "tx, ty, rz"]),
    ("site-method-iterative", SITE_PAIR, SITE + ["--method", "iterative"], 2,
     ["setting solver is 'iterative'"]),
    ("site-fixed-scale-zero", SITE_PAIR, SITE + ["--fixed-scale", "0"], 2,
     ["--fixed-scale 0"]),
    ("site-no-common-names", {"g.csv": GNSS.replace("GCP", "G"), "grid.csv": GRID}, SITE, 4,
     ["no point name appears in both g.csv and grid.csv"]),
    ("site-grid-in-millimetres", SITE_PAIR, SITE + ["--reference-units", "mm"], 2,
     ["setting reference_units is 'mm'", "metres"]),
]


@pytest.mark.parametrize("files, args, code, fragments", [c[1:] for c in SITE_REFUSALS],
                         ids=[c[0] for c in SITE_REFUSALS])
def test_site_refusals(tmp_path, files, args, code, fragments):
    refused(tmp_path, files, args, code, fragments)


WGS = dict(ellps="+ellps=WGS84")
SITE_RECOVERY = [
    # (id, site, extra arguments, lat first, parameters comparable with the truth)
    ("site-frankfurt-utm32", lambda: make_site(50.11, 8.68), ["--measured-crs", "EPSG:4937",
                                                              "--projection", "EPSG:25832"],
     True, True),
    ("site-svalbard-78n-utm33", lambda: make_site(
        78.2, 15.6, projection="+proj=utm +zone=33 +ellps=WGS84", **WGS,
        helmert=(-500000.0, -8600000.0, 0.99996, 3600.0)),
     ["--measured-crs", "EPSG:4979", "--projection", "EPSG:32633"], True, True),
    ("site-near-the-north-pole-local", lambda: make_site(
        89.95, 30.0, half=(0.005, 2.0), projection="+proj=tmerc +lat_0=89.95 +lon_0=30 +k=1 "
        "+ellps=WGS84", **WGS, helmert=(1000.0, 2000.0, 1.0, 10.0)),
     ["--measured-crs", "EPSG:4979"], True, False),
    ("site-near-the-south-pole-local", lambda: make_site(
        -89.9, -120.0, half=(0.005, 1.0), projection="+proj=tmerc +lat_0=-89.9 +lon_0=-120 "
        "+k=1 +ellps=WGS84", **WGS, helmert=(-300.0, 700.0, 1.0, -40.0)),
     ["--measured-crs", "EPSG:4979"], True, False),
    ("site-sydney-utm56s", lambda: make_site(
        -33.86, 151.2, projection="+proj=utm +zone=56 +south +ellps=WGS84", **WGS,
        helmert=(-330000.0, -6250000.0, 1.00002, 120.0)),
     ["--measured-crs", "EPSG:4979", "--projection", "EPSG:32756"], True, True),
    ("site-new-york-utm18n", lambda: make_site(
        40.7, -74.0, projection="+proj=utm +zone=18 +ellps=WGS84", **WGS,
        helmert=(-580000.0, -4500000.0, 0.99999, -50.0)),
     ["--measured-crs", "EPSG:4979", "--projection", "EPSG:32618"], True, True),
    ("site-new-york-longitudes-0-to-360", lambda: make_site(
        40.7, -74.0, projection="+proj=utm +zone=18 +ellps=WGS84", **WGS,
        helmert=(-580000.0, -4500000.0, 0.99999, -50.0), lon360=True),
     ["--measured-crs", "EPSG:4979", "--projection", "EPSG:32618"], True, True),
    ("site-buenos-aires-utm21s", lambda: make_site(
        -34.6, -58.4, projection="+proj=utm +zone=21 +south +ellps=WGS84", **WGS,
        helmert=(-370000.0, -6170000.0, 1.000012, 900.0), vertical=(12.3, -4.0, 1.5)),
     ["--measured-crs", "EPSG:4979", "--projection", "EPSG:32721"], True, True),
    ("site-across-the-antimeridian-local", lambda: make_site(
        -17.8, 180.0, latlon=(-17.8 + np.array([0, .01, -.01, .005, -.005, .008, .002, -.007]),
                              180.0 + np.array([-.01, .01, .012, -.008, .003, -.004, .006,
                                                -.011])),
        projection="+proj=tmerc +lat_0=-17.8 +lon_0=180 +k=1 +ellps=WGS84", **WGS,
        helmert=(1000.0, 2000.0, 1.0, 10.0)),
     ["--measured-crs", "EPSG:4979"], True, False),
    ("site-across-the-antimeridian-utm1s", lambda: make_site(
        -17.8, 180.0, latlon=(-17.8 + np.array([0, .01, -.01, .005, -.005, .008, .002, -.007]),
                              180.0 + np.array([-.01, .01, .012, -.008, .003, -.004, .006,
                                                -.011])),
        projection="+proj=utm +zone=1 +south +ellps=WGS84", **WGS,
        helmert=(-160000.0, -8030000.0, 1.00001, 30.0)),
     ["--measured-crs", "EPSG:4979", "--projection", "EPSG:32701"], True, True),
    ("site-across-the-equator-utm17s", lambda: make_site(
        0.0, -78.5, projection="+proj=utm +zone=17 +south +ellps=WGS84", **WGS,
        helmert=(-770000.0, -10000000.0, 1.0, 10.0)),
     ["--measured-crs", "EPSG:4979", "--projection", "EPSG:32717"], True, True),
    ("site-across-greenwich-utm31n", lambda: make_site(
        51.48, 0.0, projection="+proj=utm +zone=31 +ellps=WGS84", **WGS,
        helmert=(-290000.0, -5700000.0, 0.99998, 5.0)),
     ["--measured-crs", "EPSG:4979", "--projection", "EPSG:32631"], True, True),
    ("site-twenty-metres-across", lambda: make_site(50.11, 8.68, half=(1e-4, 1.5e-4),
                                                     vertical=(-47.9, 0.0, 0.0)),
     ["--measured-crs", "EPSG:4937", "--projection", "EPSG:25832", "--vertical", "shift"],
     True, False),
    ("site-hundred-kilometres-across", lambda: make_site(50.11, 8.68, half=(0.5, 0.7)),
     ["--measured-crs", "EPSG:4937", "--projection", "EPSG:25832"], True, True),
    ("site-four-points-plane", lambda: make_site(50.11, 8.68, n=4, seed=3),
     ["--measured-crs", "EPSG:4937", "--projection", "EPSG:25832"], True, True),
    ("site-zone-33-projection-for-a-zone-32-site", lambda: make_site(
        50.11, 8.68, projection="+proj=utm +zone=33 +ellps=GRS80",
        helmert=(-40000.0, -5550000.0, 1.0, 0.0)),
     ["--measured-crs", "EPSG:4937", "--projection", "EPSG:25833"], True, True),
    ("site-crs84-longitude-first", lambda: make_site(50.11, 8.68, order="lon_first",
                                                     header=False),
     ["--measured-crs", "OGC:CRS84h", "--projection", "EPSG:32632"], False, True),
    ("site-titled-lon-lat-for-a-lat-first-crs", lambda: make_site(50.11, 8.68,
                                                                  order="lon_first"),
     ["--measured-crs", "EPSG:4937", "--projection", "EPSG:25832"], True, True),
    ("site-headerless-lat-first", lambda: make_site(50.11, 8.68, header=False),
     ["--measured-crs", "EPSG:4937", "--projection", "EPSG:25832"], True, True),
    ("site-nad83-2d-crs", lambda: make_site(
        40.7, -74.0, projection="+proj=utm +zone=18 +ellps=GRS80",
        helmert=(-580000.0, -4500000.0, 1.0, 0.0)),
     ["--measured-crs", "EPSG:4269", "--projection", "EPSG:26918"], True, True),
    ("site-wgs84-points-on-an-etrs89-grid", lambda: make_site(50.11, 8.68),
     ["--measured-crs", "EPSG:4979", "--projection", "EPSG:25832"], True, True),
    ("site-proj-string-projection", lambda: make_site(50.11, 8.68),
     ["--measured-crs", "EPSG:4937", "--projection",
      "+proj=utm +zone=32 +ellps=GRS80 +units=m +no_defs +type=crs"], True, True),
    ("site-vertical-none", lambda: make_site(50.11, 8.68, vertical=None),
     ["--measured-crs", "EPSG:4937", "--projection", "EPSG:25832", "--vertical", "none"],
     True, True),
    ("site-vertical-shift-flat", lambda: make_site(50.11, 8.68, vertical=(-47.9, 0.0, 0.0)),
     ["--measured-crs", "EPSG:4937", "--projection", "EPSG:25832", "--vertical", "shift"],
     True, True),
]


@pytest.mark.parametrize("build, args, lat_first, parameters", [c[1:] for c in SITE_RECOVERY],
                         ids=[c[0] for c in SITE_RECOVERY])
def test_site_recovers_a_known_calibration(tmp_path, build, args, lat_first, parameters):
    site = build()
    result, err = fit_json(tmp_path, {"g.csv": site.gnss, "grid.csv": site.grid},
                           ["fit", "{d}/g.csv", "{d}/grid.csv", "--model", "site", *args])
    check_recovery(site, result, lat_first=lat_first, parameters=parameters)
    if "4979" in args and "EPSG:25832" in args:
        assert "differs from the projection's" in err  # the datum change is named


def test_site_projection_in_us_survey_feet_is_named(tmp_path):
    """NAD83 / Massachusetts Mainland (ftUS), EPSG:2249, for a grid in metres: the
    projection works in US survey feet, which the site model's metric pipeline does not
    take. Refused naming the projection's unit, or at least warned so (a hint to set
    table units would be wrong: the site model refuses them)."""
    code, out, err = run_case(tmp_path, _massachusetts(), SITE[:6] + [
        "EPSG:4269", "--projection", "EPSG:2249"])
    text = error_part(err) if code else err
    assert code in (0, 2), err
    assert "projection" in text and any(w in text for w in ("feet", "foot", "ftUS", "us-ft")), err
    assert "give each table its unit" not in err, err


def test_site_two_points_are_an_exact_calibration(tmp_path):
    site = make_site(50.11, 8.68, n=2, vertical=(-47.9, 0.0, 0.0))
    result, err = fit_json(tmp_path, {"g.csv": site.gnss, "grid.csv": site.grid},
                           SITE + ["--vertical", "shift"])
    assert result["dof"] == 0 and "no redundancy" in err
    check_recovery(site, result)


def test_site_limits_against_the_truth(tmp_path):
    """35 ppm of scale and a plane of 3" / -2" (17.48 ppm): limits either side."""
    site = make_site(50.11, 8.68)
    files = {"g.csv": site.gnss, "grid.csv": site.grid}
    slope = float(np.hypot(3.0, 2.0) / ARCSEC * 1e6)
    ok, _ = fit_json(tmp_path, files, SITE + ["--max-scale-ppm", "40", "--max-slope-ppm", "20"])
    assert ok["horizontal"]["max_scale_ppm"] == pytest.approx(
        {"value": 35.0, "limit": 40.0, "passed": True}, abs=0.02)
    assert ok["vertical"]["max_slope_ppm"]["value"] == pytest.approx(slope, abs=0.02)
    assert ok["tolerances"]["verdict"] == "PASS"
    bad, _ = fit_json(tmp_path, files, SITE + ["--max-scale-ppm", "30", "--max-slope-ppm", "15"])
    assert bad["horizontal"]["max_scale_ppm"]["passed"] is False
    assert bad["vertical"]["max_slope_ppm"]["passed"] is False
    verdict = bad["tolerances"]["verdict"]
    assert verdict.startswith("FAIL") and "scale_limit" in verdict and "slope_limit" in verdict
    assert "h_v_tolerance" not in verdict  # no tolerance was given


def test_site_h_and_v_tolerances_count_the_moved_points(tmp_path):
    site = make_site(50.11, 8.68, n=10)
    rows = [line.split(",") for line in site.grid.splitlines()[1:]]
    rows[4][1] = f"{float(rows[4][1]) + 0.05:.6f}"   # 5 cm east
    rows[7][3] = f"{float(rows[7][3]) - 0.08:.6f}"   # 8 cm down
    files = {"g.csv": site.gnss, "grid.csv": table("Name,E,N,H", rows)}
    result, _ = fit_json(tmp_path, files, SITE + ["--h-tolerance", "0.02", "--v-tolerance",
                                                  "0.03"])
    rows_out = {r["source"]: r for r in result["residuals"]}
    assert max(rows_out, key=lambda k: rows_out[k]["dH"]) == "P5"
    assert max(rows_out, key=lambda k: abs(rows_out[k]["dz"])) == "P8"
    assert result["tolerances"]["verdict"].startswith("FAIL")
    assert "with |dV| > 0.03" in result["tolerances"]["h_v_tolerance"]


def test_site_v_tolerance_with_vertical_none_is_no_pass(tmp_path):
    """Heights passed through are 47.9 m off the grid's elevations: a vertical tolerance
    of 1 cm cannot pass (it fails, or says that it cannot be tested)."""
    result, err = fit_json(tmp_path, SITE_PAIR, SITE + ["--vertical", "none",
                                                        "--v-tolerance", "0.01"])
    assert "PASS" not in result["tolerances"].get("h_v_tolerance", ""), result["tolerances"]
    assert result["tolerances"]["verdict"] != "PASS", result["tolerances"]


def test_site_slope_limit_with_vertical_shift_is_reported(tmp_path):
    """A slope limit given with vertical = shift is not 'no limit set'."""
    result, err = fit_json(tmp_path, SITE_PAIR, SITE + ["--vertical", "shift",
                                                        "--max-slope-ppm", "5"])
    assert result["tolerances"]["verdict"] != "no tolerance or limit set", result["tolerances"]
    assert "slope" in json.dumps(result["tolerances"]) or "max_slope_ppm" in err


def test_site_far_outside_the_projections_area_is_warned(tmp_path):
    """A German site on an Australian map projection (GDA94 / MGA zone 56): the
    calibration is computed, but the user is told the site is outside the projection's
    area of use."""
    result, err = fit_json(tmp_path, SITE_PAIR, SITE[:6] + ["EPSG:4937", "--projection",
                                                            "EPSG:28356"])
    warnings = " ".join(result["warnings"]).lower()
    assert "area of use" in warnings or "outside" in warnings, result["warnings"]


def test_site_free_matching_on_renamed_grid_points(tmp_path):
    site = make_site(50.11, 8.68, n=10, seed=4)
    rows = [line.split(",") for line in site.grid.splitlines()[1:]]
    grid = table("Name,E,N,H", [[f"Q{10 - k}", *r[1:]] for k, r in enumerate(rows)])
    result, _ = fit_json(tmp_path, {"g.csv": site.gnss, "grid.csv": grid},
                         SITE + ["--match", "free"])
    assert {(r["source"], r["target"]) for r in result["residuals"]} == {
        (f"P{k + 1}", f"Q{10 - k}") for k in range(10)}
    check_recovery(site, result)


def test_site_ignore_case_names(tmp_path):
    site = make_site(50.11, 8.68)
    files = {"g.csv": site.gnss.replace("P", "p"), "grid.csv": site.grid}
    result, _ = fit_json(tmp_path, files, SITE + ["--ignore-case"])
    assert result["n_common"] == 8
    check_recovery(site, result)


# ====================================================================== covariances
COV6 = "sigma_x,sigma_y,sigma_z,sigma_xy,sigma_xz,sigma_yz"


def _cov_rows(values, rows=M_ROWS, titles=COV6):
    return with_columns(rows, titles, values)


COVARIANCE_REFUSALS = [
    ("cov-negative-sigma-x", {"m.csv": _cov_rows([["-0.1", "0.1", "0.1"]] * 8, titles=
                                                 "sigma_x,sigma_y,sigma_z"), "r.csv": R_TEXT},
     FIT, 2, ["m.csv, row 2, column sigma_x", "positive"]),
    ("cov-zero-sigma-z", {"m.csv": _cov_rows([["0.1", "0.1", "0"]] * 8, titles=
                                             "sigma_x,sigma_y,sigma_z"), "r.csv": R_TEXT},
     FIT, 2, ["m.csv, row 2, column sigma_z", "positive"]),
    ("cov-sigma-z-blank-on-one-row", {"m.csv": _cov_rows(
        [["0.1", "0.1", "0.1"]] * 3 + [["0.1", "0.1", ""]] + [["0.1", "0.1", "0.1"]] * 4,
        titles="sigma_x,sigma_y,sigma_z"), "r.csv": R_TEXT}, FIT, 2,
     ["m.csv, row 5", "sigma_x, sigma_y, sigma_z"]),
    ("cov-two-axis-sigmas-only", {"m.csv": _cov_rows([["0.1", "0.1"]] * 8,
                                                     titles="sigma_x,sigma_y"),
                                  "r.csv": R_TEXT}, FIT, 2,
     ["m.csv, row 1", "sigma_x, sigma_y, sigma_z"]),
    ("cov-sigma-and-axis-sigmas", {"m.csv": _cov_rows([["0.1"] * 4] * 8,
                                                      titles="sigma,sigma_x,sigma_y,sigma_z"),
                                   "r.csv": R_TEXT}, FIT, 2, ["m.csv, row 1", "Sigma"]),
    ("cov-weight-and-axis-sigmas", {"m.csv": _cov_rows([["0.1", "0.1", "0.1", "2"]] * 8,
                                                       titles="sigma_x,sigma_y,sigma_z,weight"),
                                    "r.csv": R_TEXT}, FIT, 2, ["m.csv, row 1", "weight"]),
    ("cov-correlation-exactly-one", {"m.csv": _cov_rows(
        [["0.1", "0.1", "0.1", "0.01", "0", "0"]] * 8), "r.csv": R_TEXT}, FIT, 2,
     ["m.csv, row 2, column sigma_xy", "positive definite"]),
    ("cov-three-correlations-inconsistent", {"m.csv": _cov_rows(
        [["0.1", "0.1", "0.1", "0.009", "0.009", "-0.009"]] * 8), "r.csv": R_TEXT}, FIT, 2,
     ["m.csv, row 2", "positive definite"]),
    ("cov-non-pd-on-the-last-row-only", {"m.csv": _cov_rows(
        [["0.1", "0.1", "0.1", "0.001", "0", "0"]] * 7 + [["0.1", "0.1", "0.1", "0", "0.02",
                                                            "0"]]), "r.csv": R_TEXT}, FIT, 2,
     ["m.csv, row 9, column sigma_xz", "positive definite"]),
    ("cov-text-in-sigma-xy", {"m.csv": _cov_rows([["0.1", "0.1", "0.1", "abc", "", ""]] * 8),
                              "r.csv": R_TEXT}, FIT, 2,
     ["m.csv, row 2, column sigma_xy: 'abc' is not a number"]),
    ("cov-nan-in-sigma-yz", {"m.csv": _cov_rows([["0.1", "0.1", "0.1", "", "", "nan"]] * 8),
                             "r.csv": R_TEXT}, FIT, 2,
     ["m.csv, row 2, column sigma_yz", "not a finite number"]),
    ("cov-inf-sigma-y", {"m.csv": _cov_rows([["0.1", "inf", "0.1"]] * 8,
                                            titles="sigma_x,sigma_y,sigma_z"),
                         "r.csv": R_TEXT}, FIT, 2, ["m.csv, row 2, column sigma_y"]),
    ("cov-covariance-titled-in-a-length-unit", {"m.csv": _cov_rows(
        [["0.1", "0.1", "0.1", "0.001"]] * 8, titles="sigma_x,sigma_y,sigma_z,sigma_xy [mm]"),
        "r.csv": R_TEXT}, FIT, 2, ["m.csv, row 1", "sigma_xy [mm]"]),
    ("cov-sigma-z-1e30", {"m.csv": _cov_rows([["0.1", "0.1", "1e30"]] * 8,
                                             titles="sigma_x,sigma_y,sigma_z"),
                          "r.csv": R_TEXT}, FIT, 2,
     ["m.csv, row 2, column sigma_z", "outside the range 1e-20 to 1e+20"]),
    ("cov-axis-sigma-unit-without-coordinate-unit", {"m.csv": _cov_rows(
        [["1", "1", "1"]] * 8, titles="sigma_x [mm],sigma_y [mm],sigma_z [mm]"),
        "r.csv": R_TEXT}, FIT, 2, ["m.csv, row 1", "sigma_x [mm]"]),
    ("cov-two-sigma-x-columns", {"m.csv": _cov_rows([["0.1", "0.1", "0.1"]] * 8,
                                                    titles="sigma_x,sx,sigma_z"),
                                 "r.csv": R_TEXT}, FIT, 2, ["m.csv, row 1", "sigma_x"]),
    ("cov-covariance-without-axis-sigmas-in-reference", {"m.csv": M_TEXT, "r.csv": with_columns(
        R_ROWS, "sigma_xy", [["0.001"]] * 8)}, FIT, 2,
     ["r.csv, row 1", "sigma_x, sigma_y and sigma_z"]),
    ("cov-reference-not-positive-definite", {"m.csv": M_TEXT, "r.csv": with_columns(
        R_ROWS, COV6, [["0.1", "0.2", "0.1", "0.05", "0", "0"]] * 8)}, FIT, 2,
     ["r.csv, row 2, column sigma_xy", "positive definite"]),
    ("cov-site-gnss-not-positive-definite", {"g.csv": with_columns(
        GNSS_ROWS, COV6, [["0.01", "0.01", "0.02", "0.0002", "0", "0"]] * 8,
        header="Name,Lat,Lon,h"), "grid.csv": GRID}, SITE, 2,
     ["g.csv, row 2, column sigma_xy", "positive definite"]),
    ("cov-site-grid-negative-sigma", {"g.csv": GNSS, "grid.csv": with_columns(
        GRID_ROWS, "sigma_x,sigma_y,sigma_z", [["0.01", "-0.01", "0.02"]] * 8,
        header="Name,E,N,H")}, SITE, 2, ["grid.csv, row 2, column sigma_y", "positive"]),
    ("cov-headerless-negative-sigma", {"m.csv": table(None, [[*r, "-0,5"] for r in M_ROWS],
                                                      sep=";"), "r.csv": R_TEXT}, FIT, 2,
     ["m.csv, row 1", "Sigma"]),
]


@pytest.mark.parametrize("files, args, code, fragments",
                         [c[1:] for c in COVARIANCE_REFUSALS],
                         ids=[c[0] for c in COVARIANCE_REFUSALS])
def test_covariance_refusals(tmp_path, files, args, code, fragments):
    refused(tmp_path, files, args, code, fragments)


def _random_covariances(n, scale, seed):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        s = scale * rng.uniform(0.5, 2.0, 3)
        r = rng.uniform(-0.6, 0.6, 3)
        C = np.diag(s ** 2)
        C[0, 1] = C[1, 0] = r[0] * s[0] * s[1]
        C[0, 2] = C[2, 0] = r[1] * s[0] * s[2]
        C[1, 2] = C[2, 1] = r[2] * s[1] * s[2]
        if np.linalg.eigvalsh(C).min() <= 0:
            C = np.diag(s ** 2)
        out.append(C)
    return np.array(out)


def _cov_table(rows, C, header="name,x,y,z"):
    return with_columns(rows, COV6, [[f"{v:.15g}" for v in (
        np.sqrt(c[0, 0]), np.sqrt(c[1, 1]), np.sqrt(c[2, 2]), c[0, 1], c[0, 2], c[1, 2])]
        for c in C], header=header)


def gauss_helmert_oracle(P, Q, Cs, Ct, model):
    """min sum v_k^T M_k^-1 v_k, v = q - (s R p + t), M_k = S_t + s^2 R S_s R^T, by scipy
    least squares on the whole objective; returns (sigma0, scale)."""
    pc, qc = P.mean(axis=0), Q.mean(axis=0)
    zero = np.zeros((3, 3))

    def residuals(x):
        R = Rotation.from_rotvec(x[:3]).as_matrix()
        s = x[6] if model == "similarity" else 1.0
        v = (Q - qc) - (s * (P - pc) @ R.T + x[3:6])
        out = []
        for k in range(len(P)):
            M = (zero if Ct is None else Ct[k]) + s * s * R @ (zero if Cs is None else Cs[k]) @ R.T
            out.append(np.linalg.solve(np.linalg.cholesky(M), v[k]))
        return np.concatenate(out)

    U, _, Vt = np.linalg.svd((P - pc).T @ (Q - qc))
    R0 = Vt.T @ U.T
    x0 = np.r_[Rotation.from_matrix(R0).as_rotvec(), 0.0, 0.0, 0.0, 1.0]
    x0 = x0 if model == "similarity" else x0[:6]
    sol = least_squares(residuals, x0, xtol=1e-15, ftol=1e-15, gtol=1e-15)
    f = 3 * len(P) - len(x0)
    return float(np.sqrt(2.0 * sol.cost / f)), float(sol.x[6] if model == "similarity" else 1.0)


P_SEED = np.array([[float(v) for v in r[1:]] for r in M_ROWS])
Q_SEED = np.array([[float(v) for v in r[1:]] for r in R_ROWS])
CS = _random_covariances(8, 0.05, 7)
CT = _random_covariances(8, 0.05, 8)


def affine_oracle(P, Q, Cs, Ct):
    """The affine model's Gauss-Helmert optimum: M_k = S_t + A S_s A^T; sigma0."""
    pc, qc = P.mean(axis=0), Q.mean(axis=0)
    zero = np.zeros((3, 3))

    def residuals(x):
        A, t = x[:9].reshape(3, 3), x[9:]
        v = (Q - qc) - ((P - pc) @ A.T + t)
        return np.concatenate([np.linalg.solve(np.linalg.cholesky(
            (zero if Ct is None else Ct[k]) + A @ (zero if Cs is None else Cs[k]) @ A.T), v[k])
            for k in range(len(P))])

    A0, *_ = np.linalg.lstsq(P - pc, Q - qc, rcond=None)
    sol = least_squares(residuals, np.r_[A0.T.ravel(), 0.0, 0.0, 0.0], xtol=1e-15, ftol=1e-15,
                        gtol=1e-15)
    return float(np.sqrt(2.0 * sol.cost / (3 * len(P) - 12)))


@pytest.mark.parametrize("which", ["measured", "both"])
def test_affine_covariances_give_the_gauss_helmert_optimum(tmp_path, which):
    cs, ct = CS, (CT if which == "both" else None)
    files = {"m.csv": _cov_table(M_ROWS, cs), "r.csv": R_TEXT if ct is None else
             _cov_table(R_ROWS, ct)}
    result, _ = fit_json(tmp_path, files, FIT + ["--model", "affine"])
    assert result["sigma0"] == pytest.approx(affine_oracle(P_SEED, Q_SEED, cs, ct), rel=1e-6)


@pytest.mark.parametrize("model", ["similarity", "rigid"])
@pytest.mark.parametrize("which", ["measured", "reference", "both"])
def test_covariances_give_the_gauss_helmert_optimum(tmp_path, model, which):
    cs = CS if which in ("measured", "both") else None
    ct = CT if which in ("reference", "both") else None
    files = {"m.csv": M_TEXT if cs is None else _cov_table(M_ROWS, cs),
             "r.csv": R_TEXT if ct is None else _cov_table(R_ROWS, ct)}
    result, _ = fit_json(tmp_path, files, FIT + ["--model", model])
    sigma0, scale = gauss_helmert_oracle(P_SEED, Q_SEED, cs, ct, model)
    assert result["sigma0"] == pytest.approx(sigma0, rel=1e-7)
    assert result["scale"] == pytest.approx(scale, abs=1e-10)


def test_covariance_sign_matters(tmp_path):
    """The same sigmas with sigma_xy of opposite sign are another weighting."""
    plus = _cov_rows([["0.05", "0.05", "0.05", "0.002", "0", "0"]] * 8)
    minus = _cov_rows([["0.05", "0.05", "0.05", "-0.002", "0", "0"]] * 8)
    a, _ = fit_json(tmp_path, {"m.csv": plus, "r.csv": R_TEXT}, FIT)
    b, _ = fit_json(tmp_path, {"m.csv": minus, "r.csv": R_TEXT}, FIT)
    C = lambda c: np.array([[0.0025, c, 0], [c, 0.0025, 0], [0, 0, 0.0025]])  # noqa: E731
    for result, c in ((a, 0.002), (b, -0.002)):
        sigma0, _ = gauss_helmert_oracle(P_SEED, Q_SEED, np.array([C(c)] * 8), None,
                                         "similarity")
        assert result["sigma0"] == pytest.approx(sigma0, rel=1e-7)
    assert a["sigma0"] != pytest.approx(b["sigma0"], rel=1e-3)


def test_blank_covariance_cells_are_zero(tmp_path):
    blank = _cov_rows([["0.05", "0.04", "0.03", "", "", ""]] * 8)
    none = _cov_rows([["0.05", "0.04", "0.03"]] * 8, titles="sigma_x,sigma_y,sigma_z")
    a, _ = fit_json(tmp_path, {"m.csv": blank, "r.csv": R_TEXT}, FIT)
    b, _ = fit_json(tmp_path, {"m.csv": none, "r.csv": R_TEXT}, FIT)
    assert a["sigma0"] == pytest.approx(b["sigma0"], rel=1e-12)
    assert a["std"] == pytest.approx(b["std"], rel=1e-12)


def test_axis_sigmas_in_millimetres_in_a_metre_table(tmp_path):
    in_m = table("name,X [m],Y [m],Z [m],sigma_x,sigma_y,sigma_z",
                 [[*r, "0.004", "0.005", "0.006"] for r in R_ROWS])
    in_mm = table("name,X [m],Y [m],Z [m],sigma_x [mm],sigma_y [mm],sigma_z [mm]",
                  [[*r, "4", "5", "6"] for r in R_ROWS])
    measured = table("name,X [m],Y [m],Z [m]", M_ROWS)
    a, _ = fit_json(tmp_path, {"m.csv": measured, "r.csv": in_m}, FIT)
    b, _ = fit_json(tmp_path, {"m.csv": measured, "r.csv": in_mm}, FIT)
    assert a["sigma0"] == pytest.approx(b["sigma0"], rel=1e-10)
    assert a["sigma0"] == pytest.approx(gauss_helmert_oracle(
        P_SEED, Q_SEED, None, np.array([np.diag([16e-6, 25e-6, 36e-6])] * 8),
        "similarity")[0], rel=1e-7)


def test_covariances_in_micrometres_convert_squared(tmp_path):
    """Coordinates and sigmas in um, covariances in um^2, against the same in mm."""
    mm = ["0.05", "0.04", "0.03", "0.0012", "-0.0005", "0.0003"]
    um = ["50", "40", "30", "1200", "-500", "300"]
    a_text = _cov_rows([mm] * 8)
    b_text = with_columns([[r[0], *(f"{float(v) * 1000:.1f}" for v in r[1:])] for r in M_ROWS],
                          COV6, [um] * 8)
    a, _ = fit_json(tmp_path, {"m.csv": a_text, "r.csv": R_TEXT},
                    FIT + ["--measured-units", "mm", "--reference-units", "mm"])
    b, _ = fit_json(tmp_path, {"m.csv": b_text, "r.csv": R_TEXT},
                    FIT + ["--measured-units", "um", "--reference-units", "mm"])
    assert a["sigma0"] == pytest.approx(b["sigma0"], rel=1e-9)


def test_no_weights_ignores_covariances(tmp_path):
    files = {"m.csv": _cov_table(M_ROWS, CS), "r.csv": _cov_table(R_ROWS, CT)}
    a, _ = fit_json(tmp_path, files, FIT + ["--no-weights"])
    b, _ = fit_json(tmp_path, PAIR, FIT)
    assert a["rms"] == pytest.approx(b["rms"], rel=1e-12)
    assert a["scale"] == pytest.approx(b["scale"], rel=1e-14)


def _noisy_site(seed=3, n=8):
    site = make_site(50.11, 8.68, seed=seed, n=n)
    rng = np.random.default_rng(seed + 100)
    grid = [[name, f"{e + rng.normal(0, 0.01):.6f}", f"{nn + rng.normal(0, 0.01):.6f}",
             f"{z + rng.normal(0, 0.01):.6f}"] for name, e, nn, z in
            zip([f"P{k + 1}" for k in range(n)], site.e, site.n, site.z)]
    return site, grid


def plane_helmert_oracle(E, N, G, cov):
    """The 2D Gauss-Helmert optimum: grid = s R (E, N) + t with the measured points'
    2x2 covariances ``cov`` (east, north); returns sigma0."""
    X = np.column_stack([E, N]) - [E.mean(), N.mean()]
    Y = G - G.mean(axis=0)

    def residuals(p):
        a, b, tx, ty = p
        A = np.array([[a, -b], [b, a]])
        v = Y - (X @ A.T + [tx, ty])
        return np.concatenate([np.linalg.solve(np.linalg.cholesky(A @ C @ A.T), vk)
                               for vk, C in zip(v, cov)])

    zx, zy = X[:, 0] + 1j * X[:, 1], Y[:, 0] + 1j * Y[:, 1]
    c = np.vdot(zx, zy) / np.vdot(zx, zx)  # the unweighted plane similarity, to start from
    sol = least_squares(residuals, [c.real, c.imag, 0.0, 0.0], xtol=1e-15, ftol=1e-15,
                        gtol=1e-15)
    return float(np.sqrt(2.0 * sol.cost / (2 * len(E) - 4)))


def test_helmert2d_covariances_use_the_plane_block(tmp_path):
    """helmert2d: the 2x2 (x, y) block of each measured covariance weighs the plane fit;
    sigma_z and the covariances with z do not enter."""
    files = {"m.csv": _cov_table(M_ROWS, CS), "r.csv": R_TEXT}
    result, _ = fit_json(tmp_path, files, FIT + ["--model", "helmert2d"])
    sigma0 = plane_helmert_oracle(P_SEED[:, 0], P_SEED[:, 1], Q_SEED[:, :2],
                                  [C[:2, :2] for C in CS])
    assert result["sigma0"] == pytest.approx(sigma0, rel=1e-6)


@pytest.mark.parametrize("correlation", [0.0, 0.8], ids=["diagonal", "correlated"])
def test_site_horizontal_adjustment_uses_the_gnss_covariances(tmp_path, correlation):
    """GNSS sigmas of latitude (north) and longitude (east) in metres with their
    covariance sigma_xy: the plane Helmert is the Gauss-Helmert optimum in that metric."""
    site, grid = _noisy_site()
    sn, se = 0.008, 0.012
    sign = np.where(np.arange(8) % 2, 1.0, -1.0)
    covs = [f"{c:.10g}" for c in correlation * sn * se * sign]
    gnss = with_columns([r.split(",") for r in site.gnss.splitlines()[1:]],
                        "sigma_x,sigma_y,sigma_z,sigma_xy",
                        [[f"{sn}", f"{se}", "0.02", c] for c in covs], header="Name,Lat,Lon,h")
    result, _ = fit_json(tmp_path, {"g.csv": gnss, "grid.csv": table("Name,E,N,H", grid)}, SITE)
    E, N, _ = run_pipeline("+proj=pipeline +step +proj=unitconvert +xy_in=deg +xy_out=rad "
                           "+step " + UTM32, site.lon, site.lat, site.h).T
    cov = [np.array([[se * se, float(c)], [float(c), sn * sn]]) for c in covs]
    G = np.array([[float(v) for v in r[1:3]] for r in grid])
    assert result["horizontal"]["sigma0"] == pytest.approx(plane_helmert_oracle(E, N, G, cov),
                                                           rel=1e-5)


def _vertical_oracle(site, z_grid, weights):
    """Weighted least squares of z_grid - h on 1, rho0 dlat, nu0 dlon cos(lat): slopes
    (arc-seconds) and sigma0."""
    a, f = 6378137.0, 1 / 298.257222101
    e2 = f * (2 - f)
    lat0, lon0 = np.average(site.lat, weights=weights), np.average(site.lon, weights=weights)
    w = 1.0 - e2 * np.sin(np.radians(lat0)) ** 2
    rho, nu = a * (1 - e2) / w ** 1.5, a / np.sqrt(w)
    A = np.column_stack([np.ones(len(site.lat)), rho * np.radians(site.lat - lat0),
                         nu * np.radians(site.lon - lon0) * np.cos(np.radians(site.lat))])
    y = z_grid - site.h
    sw = np.sqrt(weights)
    x, *_ = np.linalg.lstsq(A * sw[:, None], y * sw, rcond=None)
    v = y - A @ x
    sigma0 = np.sqrt(np.sum(weights * v * v) / (len(y) - 3))
    return x[1] * ARCSEC, x[2] * ARCSEC, sigma0


@pytest.mark.parametrize("where", ["gnss", "grid", "both"])
def test_site_vertical_adjustment_is_weighted_by_the_height_sigmas(tmp_path, where):
    site, grid = _noisy_site(seed=5, n=9)
    sz_g = np.array([0.01, 0.02, 0.01, 0.05, 0.01, 0.02, 0.03, 0.01, 0.01])
    sz_r = np.array([0.02, 0.01, 0.01, 0.01, 0.04, 0.01, 0.01, 0.02, 0.01])
    gnss_rows = [r.split(",") for r in site.gnss.splitlines()[1:]]
    gnss = site.gnss if where == "grid" else with_columns(
        gnss_rows, "sigma_x,sigma_y,sigma_z", [["0.01", "0.01", f"{s}"] for s in sz_g],
        header="Name,Lat,Lon,h")
    grid_text = table("Name,E,N,H", grid) if where == "gnss" else with_columns(
        grid, "sigma_x,sigma_y,sigma_z", [["0.01", "0.01", f"{s}"] for s in sz_r],
        header="Name,E,N,H")
    result, _ = fit_json(tmp_path, {"g.csv": gnss, "grid.csv": grid_text}, SITE)
    var = (sz_g ** 2 if where != "grid" else 0) + (sz_r ** 2 if where != "gnss" else 0)
    s_lat, s_lon, sigma0 = _vertical_oracle(site, np.array([float(r[3]) for r in grid]),
                                            1.0 / var)
    v = result["vertical"]
    assert v["slope_lat_arcsec"] == pytest.approx(s_lat, abs=1e-4)
    assert v["slope_lon_arcsec"] == pytest.approx(s_lon, abs=1e-4)
    assert v["sigma0"] == pytest.approx(sigma0, rel=1e-4)


def test_site_relative_weights_column(tmp_path):
    """A relative Weight column in the GNSS table weighs both adjustments."""
    site, grid = _noisy_site(seed=6, n=9)
    weights = np.array([1, 4, 1, 1, 0.25, 1, 2, 1, 1], dtype=float)
    gnss = with_columns([r.split(",") for r in site.gnss.splitlines()[1:]], "weight",
                        [[f"{w}"] for w in weights], header="Name,Lat,Lon,h")
    result, _ = fit_json(tmp_path, {"g.csv": gnss, "grid.csv": table("Name,E,N,H", grid)}, SITE)
    s_lat, s_lon, _ = _vertical_oracle(site, np.array([float(r[3]) for r in grid]), weights)
    assert result["vertical"]["slope_lat_arcsec"] == pytest.approx(s_lat, abs=1e-4)
    assert result["vertical"]["slope_lon_arcsec"] == pytest.approx(s_lon, abs=1e-4)


def _gnss_with(title, value):
    return with_columns(GNSS_ROWS, title, [[value]] * 8, header="Name,Lat,Lon,h")


def test_site_gnss_sigma_in_millimetres(tmp_path):
    """GNSS sigmas exported in millimetres (Sigma [mm]) weigh as the same in metres: the
    table's heights are metres, and no other unit can be set for a GNSS table."""
    a, _ = fit_json(tmp_path, {"g.csv": _gnss_with("Sigma", "0.01"), "grid.csv": GRID}, SITE)
    b, _ = fit_json(tmp_path, {"g.csv": _gnss_with("Sigma [mm]", "10"), "grid.csv": GRID}, SITE)
    assert b["horizontal"]["sigma0"] == pytest.approx(a["horizontal"]["sigma0"], rel=1e-9)
    assert b["vertical"]["sigma0"] == pytest.approx(a["vertical"]["sigma0"], rel=1e-9)


def test_site_gnss_titles_in_degrees(tmp_path):
    """Latitude and longitude titled with their unit, as receivers export them."""
    text = table("Name,Lat [deg],Lon [deg],h [m]", GNSS_ROWS)
    a, _ = fit_json(tmp_path, {"g.csv": text, "grid.csv": GRID}, SITE)
    b, _ = fit_json(tmp_path, SITE_PAIR, SITE)
    assert a["rms"] == pytest.approx(b["rms"], rel=1e-12)


def test_site_sigma_in_the_grid_or_the_gnss_differs_by_the_scale(tmp_path):
    """The same sigma on the measured side is scaled by s into the grid (Gauss-Helmert),
    on the grid side it is not: the horizontal sigma0 differ by the factor s."""
    a, _ = fit_json(tmp_path, {"g.csv": _gnss_with("Sigma", "0.01"), "grid.csv": GRID}, SITE)
    b, _ = fit_json(tmp_path, {"g.csv": GNSS, "grid.csv": with_columns(
        GRID_ROWS, "Sigma", [["0.01"]] * 8, header="Name,E,N,H")}, SITE)
    s = a["horizontal"]["scale"]
    assert a["horizontal"]["sigma0"] * s == pytest.approx(b["horizontal"]["sigma0"], rel=1e-6)
    assert a["vertical"]["sigma0"] == pytest.approx(b["vertical"]["sigma0"], rel=1e-12)


def test_covariance_titled_in_a_squared_unit(tmp_path):
    """X [m] ... sigma_x [mm] ... sigma_xy [mm2]: read in the coordinates' unit, as the
    same table in metres and square metres."""
    rows = [[n, *(f"{float(v) / 1000:.6f}" for v in vals)] for n, *vals in M_ROWS]
    mm = table("name,X [m],Y [m],Z [m],sigma_x [mm],sigma_y [mm],sigma_z [mm],sigma_xy [mm2]",
               [[*r, "50", "40", "30", "1200"] for r in rows])
    m = table("name,X [m],Y [m],Z [m],sigma_x,sigma_y,sigma_z,sigma_xy",
              [[*r, "0.05", "0.04", "0.03", "0.0012"] for r in rows])
    ref = table("name,X [m],Y [m],Z [m]", [[n, *(f"{float(v) / 1000:.6f}" for v in vals)]
                                           for n, *vals in R_ROWS])
    a, _ = fit_json(tmp_path, {"m.csv": mm, "r.csv": ref}, FIT)
    b, _ = fit_json(tmp_path, {"m.csv": m, "r.csv": ref}, FIT)
    assert a["sigma0"] == pytest.approx(b["sigma0"], rel=1e-9)


# ====================================================================== use flags
def _use(rows, flags, header="name,x,y,z", title="use"):
    return with_columns(rows, title, [[f] for f in flags], header=header)


USE_REFUSALS = [
    ("use-x", {"m.csv": _use(M_ROWS, ["X"] + ["Y"] * 7), "r.csv": R_TEXT}, FIT, 2,
     ["m.csv, row 2, column Use: Use must be Y, N, H (horizontal only) or V (vertical only), "
      "got 'X'"]),
    ("use-german-ja", {"m.csv": _use(M_ROWS, ["Y"] * 3 + ["ja"] + ["Y"] * 4), "r.csv": R_TEXT},
     FIT, 2, ["m.csv, row 5, column Use", "'ja'"]),
    ("use-y-slash-n", {"m.csv": _use(M_ROWS, ["Y/N"] + ["Y"] * 7), "r.csv": R_TEXT}, FIT, 2,
     ["m.csv, row 2, column Use", "'Y/N'"]),
    ("use-n-with-a-full-stop", {"m.csv": M_TEXT, "r.csv": _use(R_ROWS, ["Y"] * 7 + ["N."])},
     FIT, 2, ["r.csv, row 9, column Use", "'N.'"]),
    ("use-excel-error", {"m.csv": _use(M_ROWS, ["#N/A"] + ["Y"] * 7), "r.csv": R_TEXT}, FIT, 2,
     ["m.csv, row 2, column Use", "#N/A"]),
    ("use-two-use-columns", {"m.csv": with_columns(M_ROWS, "use,Use (Y/N)", [["Y", "N"]] * 8),
                             "r.csv": R_TEXT}, FIT, 2, ["m.csv, row 1", "use"]),
    ("use-all-n-measured", {"m.csv": _use(M_ROWS, ["N"] * 8), "r.csv": R_TEXT}, FIT, 2,
     ["m.csv", "Use = N"]),
    ("use-all-n-reference", {"m.csv": M_TEXT, "r.csv": _use(R_ROWS, ["n"] * 8)}, FIT, 2,
     ["r.csv", "Use = N"]),
    ("use-all-n-split-across-tables", {"m.csv": _use(M_ROWS, ["N", "Y"] * 4),
                                       "r.csv": _use(R_ROWS, ["Y", "N"] * 4)}, FIT, 2,
     ["Use = N"]),
    ("use-six-of-eight-n", {"m.csv": _use(M_ROWS, ["N"] * 6 + ["Y"] * 2), "r.csv": R_TEXT},
     FIT + ["--model", "rigid"], 3, ["needs at least 3 common points, found 2"]),
    ("use-site-all-n-in-grid", {"g.csv": GNSS, "grid.csv": _use(GRID_ROWS, ["N"] * 8,
                                                                 header="Name,E,N,H")},
     SITE, 2, ["grid.csv", "Use = N"]),
    ("use-site-too-few-for-a-plane", {"g.csv": _use(GNSS_ROWS, ["N"] * 5 + ["Y"] * 3,
                                                     header="Name,Lat,Lon,h"),
                                      "grid.csv": GRID}, SITE, 2,
     ["setting vertical is plane, but there are 3 common points", "--vertical shift"]),
    ("use-site-lowercase-maybe", {"g.csv": _use(GNSS_ROWS, ["y"] * 7 + ["maybe"],
                                                header="Name,Lat,Lon,h"), "grid.csv": GRID},
     SITE, 2, ["g.csv, row 9, column Use", "'maybe'"]),
]


@pytest.mark.parametrize("files, args, code, fragments", [c[1:] for c in USE_REFUSALS],
                         ids=[c[0] for c in USE_REFUSALS])
def test_use_refusals(tmp_path, files, args, code, fragments):
    refused(tmp_path, files, args, code, fragments)


def _rigid_truth():
    """A measured table and its reference by a known rigid motion, noise free."""
    R = Rotation.from_euler("xyz", [3.0, -2.0, 71.0], degrees=True).as_matrix()
    t = np.array([1000.0, -250.0, 30.0])
    rng = np.random.default_rng(11)
    P = rng.uniform(-50, 50, (8, 3))
    Q = P @ R.T + t
    names = [f"k{i}" for i in range(8)]
    m = [[n, *(f"{v:.9f}" for v in p)] for n, p in zip(names, P)]
    r = [[n, *(f"{v:.9f}" for v in q)] for n, q in zip(names, Q)]
    return m, r, R, t


@pytest.mark.parametrize("flags", [["n"] + ["y"] * 7, ["No"] + ["Yes"] * 7,
                                   [" N "] + ["Y"] * 7, ["FALSE"] + ["TRUE"] * 7,
                                   ["0"] + ["1"] * 7],
                         ids=["lower-case", "words", "padded", "true-false", "one-zero"])
def test_use_spellings_make_a_check_point(tmp_path, flags):
    m, r, _, _ = _rigid_truth()
    result, _ = fit_json(tmp_path, {"m.csv": _use(m, flags), "r.csv": table("name,x,y,z", r)},
                         FIT + ["--model", "rigid"])
    assert result["n_common"] == 7
    assert [c["source"] for c in result["check_points"]] == ["k0"]
    assert result["check_points"][0]["ds"] < 1e-6   # the known motion moves it exactly
    assert result["unmatched_source"] == [] and result["unmatched_target"] == []


def test_use_blank_means_used(tmp_path):
    result, _ = fit_json(tmp_path, {"m.csv": _use(M_ROWS, [""] * 8), "r.csv": R_TEXT}, FIT)
    plain, _ = fit_json(tmp_path, PAIR, FIT)
    assert result["n_common"] == 8 and result["check_points"] == []
    assert result["rms"] == pytest.approx(plain["rms"], rel=1e-12)


@pytest.mark.parametrize("side", ["measured", "reference", "both"])
def test_check_point_is_left_out_and_checked(tmp_path, side):
    """A point marked N leaves the fit exactly as if it were absent, and its residual is
    the one the fit of the other points gives it."""
    m, r, R, t = _rigid_truth()
    r = copy.deepcopy(r)
    r[2][1] = f"{float(r[2][1]) + 0.25:.9f}"  # k2 is off by 0.25 in x
    flags = ["Y", "Y", "N", "Y", "Y", "Y", "Y", "Y"]
    mt = _use(m, flags) if side in ("measured", "both") else table("name,x,y,z", m)
    rt = _use(r, flags) if side in ("reference", "both") else table("name,x,y,z", r)
    result, _ = fit_json(tmp_path, {"m.csv": mt, "r.csv": rt}, FIT + ["--model", "rigid"])
    assert result["rms"] < 1e-6  # the blunder is out of the fit
    check = result["check_points"]
    assert [c["source"] for c in check] == ["k2"]
    assert check[0]["dx"] == pytest.approx(0.25, abs=1e-6)
    assert result["unmatched_source"] == [] and result["unmatched_target"] == []


def test_check_point_in_the_verdict_only_when_asked(tmp_path):
    m, r, _, _ = _rigid_truth()
    r = copy.deepcopy(r)
    r[2][1] = f"{float(r[2][1]) + 0.25:.9f}"
    files = {"m.csv": _use(m, ["Y", "Y", "N"] + ["Y"] * 5), "r.csv": table("name,x,y,z", r)}
    plain, _ = fit_json(tmp_path, files, FIT + ["--model", "rigid", "--tolerance", "0.1"])
    counted, _ = fit_json(tmp_path, files, FIT + ["--model", "rigid", "--tolerance", "0.1",
                                                  "--check-in-verdict"])
    assert plain["tolerances"]["verdict"] == "PASS"
    assert counted["tolerances"]["verdict"].startswith("FAIL")


def test_use_n_point_missing_from_the_reference_is_listed_unmatched(tmp_path):
    """m1 is marked N but the reference has no m1: it is neither fitted nor checked, so
    it must be listed as unmatched, as every point without a partner is."""
    files = {"m.csv": _use(M_ROWS, ["N"] + ["Y"] * 7), "r.csv": table("name,x,y,z", R_ROWS[1:])}
    result, _ = fit_json(tmp_path, files, FIT)
    assert result["check_points"] == []
    assert result["unmatched_source"] == ["m1"], result["unmatched_source"]


def test_use_n_point_missing_from_the_measured_is_listed_unmatched(tmp_path):
    files = {"m.csv": table("name,x,y,z", M_ROWS[1:]), "r.csv": _use(R_ROWS, ["N"] + ["Y"] * 7)}
    result, _ = fit_json(tmp_path, files, FIT)
    assert result["check_points"] == []
    assert result["unmatched_target"] == ["m1"]


def test_use_n_extra_point_of_a_site_is_listed_unmatched(tmp_path):
    rows = GNSS_ROWS + [["CHK", "50.11", "8.67", "150"]]
    files = {"g.csv": _use(rows, ["Y"] * 8 + ["N"], header="Name,Lat,Lon,h"), "grid.csv": GRID}
    result, _ = fit_json(tmp_path, files, SITE)
    assert result["check_points"] == []
    assert result["unmatched_source"] == ["CHK"], result["unmatched_source"]


@pytest.mark.parametrize("side", ["gnss", "grid"])
def test_site_check_point_is_not_also_unmatched(tmp_path, side):
    site = make_site(50.11, 8.68, n=9)
    g_rows = [r.split(",") for r in site.gnss.splitlines()[1:]]
    r_rows = [r.split(",") for r in site.grid.splitlines()[1:]]
    flags = ["N"] + ["Y"] * 8
    files = {"g.csv": _use(g_rows, flags, header="Name,Lat,Lon,h") if side == "gnss"
             else site.gnss,
             "grid.csv": _use(r_rows, flags, header="Name,E,N,H") if side == "grid"
             else site.grid}
    result, _ = fit_json(tmp_path, files, SITE)
    assert result["n_common"] == 8
    assert [c["source"] for c in result["check_points"]] == ["P1"]
    assert result["check_points"][0]["ds"] < 1e-4   # noise free: the calibration holds there
    assert result["unmatched_source"] == [] and result["unmatched_target"] == [], (
        result["unmatched_source"], result["unmatched_target"])


def test_site_check_point_with_vertical_none_is_horizontal(tmp_path):
    site = make_site(50.11, 8.68, n=9, vertical=None)
    g_rows = [r.split(",") for r in site.gnss.splitlines()[1:]]
    files = {"g.csv": _use(g_rows, ["Y"] * 8 + ["N"], header="Name,Lat,Lon,h"),
             "grid.csv": site.grid}
    result, _ = fit_json(tmp_path, files, SITE + ["--vertical", "none"])
    (check,) = result["check_points"]
    assert check["source"] == "P9" and check["dz"] is None and check["ds"] < 1e-4


def test_use_with_ignore_case_pairs_the_check_point(tmp_path):
    m, r, _, _ = _rigid_truth()
    files = {"m.csv": _use([[n.upper(), *v] for n, *v in m], ["N"] + ["Y"] * 7),
             "r.csv": table("name,x,y,z", r)}
    result, _ = fit_json(tmp_path, files, FIT + ["--model", "rigid", "--ignore-case"])
    assert result["n_common"] == 7 and [c["source"] for c in result["check_points"]] == ["K0"]


def test_use_in_a_semicolon_file_with_decimal_commas(tmp_path):
    m, r, _, _ = _rigid_truth()
    text = "name;x;y;z;Use (Y/N)\n" + "".join(
        ";".join([n, *(v.replace(".", ",") for v in vals), "N" if n == "k5" else "Y"]) + "\n"
        for n, *vals in m)
    result, _ = fit_json(tmp_path, {"m.csv": text, "r.csv": table("name,x,y,z", r)},
                         FIT + ["--model", "rigid"])
    assert [c["source"] for c in result["check_points"]] == ["k5"]
    assert result["check_points"][0]["ds"] < 1e-6


# ====================================================================== batch
def summary_rows(folder):
    with open(Path(folder) / "summary.csv", newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


BATCH = ["batch", "--jobs", "1", "-o", "{d}/out"]
SITE_OPTIONS = ["--model", "site", "--measured-crs", "EPSG:4937", "--projection", "EPSG:25832"]

BATCH_REFUSALS = [
    ("batch-scheduler-without-dask", PAIR, BATCH + ["{d}/m.csv,{d}/r.csv", "--scheduler",
                                                    "tcp://127.0.0.1:8786"], 2,
     ["--scheduler goes with --executor dask"]),
    ("batch-scheduler-not-an-address", PAIR,
     BATCH + ["{d}/m.csv,{d}/r.csv", "--executor", "dask", "--scheduler", "not an address"], 2,
     ["not an address", ("--scheduler", "scheduler")]),
    ("batch-scheduler-without-port", PAIR,
     BATCH + ["{d}/m.csv,{d}/r.csv", "--executor", "dask", "--scheduler", "tcp://127.0.0.1"],
     2, ["tcp://127.0.0.1", ("port", "--scheduler")]),
    ("batch-scheduler-http", PAIR,
     BATCH + ["{d}/m.csv,{d}/r.csv", "--executor", "dask", "--scheduler",
              "http://127.0.0.1:8786"], 2, ["http://127.0.0.1:8786", ("tcp://", "scheduler")]),
    ("batch-jobs-zero", PAIR, ["batch", "--jobs", "0", "-o", "{d}/out", "{d}/m.csv,{d}/r.csv"],
     2, ["--jobs"]),
    ("batch-no-inputs", PAIR, ["batch", "-o", "{d}/out"], 2, ["INPUTS"]),
    ("batch-outdir-is-a-file", {**PAIR, "out": "not a folder\n"},
     BATCH + ["{d}/m.csv,{d}/r.csv"], 2, ["out", "file, not a folder"]),
    ("batch-summary-exists", {**PAIR, "out/summary.xlsx": b"PK\x03\x04 not mine"},
     BATCH + ["{d}/m.csv,{d}/r.csv"], 2, ["summary.xlsx: the output file exists already"]),
]


@pytest.mark.parametrize("files, args, code, fragments", [c[1:] for c in BATCH_REFUSALS],
                         ids=[c[0] for c in BATCH_REFUSALS])
def test_batch_refusals(tmp_path, files, args, code, fragments):
    refused(tmp_path, files, args, code, fragments)


# (id, files, inputs, options, exit code, {input name: (status, exit code, message part)})
BATCH_ROWS = [
    ("batch-missing-reference", PAIR, ["{d}/m.csv,{d}/r.csv", "{d}/m.csv,{d}/nothere.csv"], [],
     101, {"m.csv,nothere.csv": ("error", "2", "nothere.csv: file not found")}),
    ("batch-missing-workbook", PAIR, ["{d}/m.csv,{d}/r.csv", "{d}/nothere.xlsx"], [], 101,
     {"nothere.xlsx": ("error", "2", "nothere.xlsx: file not found")}),
    ("batch-point-file-without-its-partner", PAIR, ["{d}/m.csv,{d}/r.csv", "{d}/m.csv"], [],
     101, {"m.csv": ("error", "2", "MEASURED.csv,REFERENCE.csv")}),
    ("batch-pair-of-three", PAIR, ["{d}/m.csv,{d}/r.csv,{d}/r.csv"], [], 101,
     {"m.csv,r.csv,r.csv": ("error", "2", "MEASURED.csv,REFERENCE.csv")}),
    ("batch-pair-without-reference", PAIR, ["{d}/m.csv,"], [], 101,
     {"m.csv,": ("error", "2", "MEASURED.csv,REFERENCE.csv")}),
    ("batch-pair-without-measured", PAIR, [",{d}/r.csv"], [], 101,
     {",r.csv": ("error", "2", "MEASURED.csv,REFERENCE.csv")}),
    ("batch-folder-as-input", {**PAIR, "sub/x.txt": "x"}, ["{d}/sub", "{d}/m.csv,{d}/r.csv"],
     [], 101, {"sub": ("error", "2", "folder")}),
    ("batch-all-bad", PAIR, ["{d}/a.csv,{d}/b.csv", "{d}/c.xlsx"], [], 102,
     {"a.csv,b.csv": ("error", "2", "a.csv: file not found"),
      "c.xlsx": ("error", "2", "c.xlsx: file not found")}),
    ("batch-site-option-on-a-plain-pair", {**PAIR, **SITE_PAIR},
     ["{d}/g.csv,{d}/grid.csv", "{d}/m.csv,{d}/r.csv"], SITE_OPTIONS, 101,
     {"g.csv,grid.csv": ("ok", "0", ""),
      "m.csv,r.csv": ("error", "2", "latitude 354.25 is outside -90..90")}),
    ("batch-site-geoid-missing", SITE_PAIR, ["{d}/g.csv,{d}/grid.csv"],
     SITE_OPTIONS + ["--geoid", "{d}/none.gtx"], 101,
     {"g.csv,grid.csv": ("error", "2", "none.gtx': no such file")}),
    ("batch-bad-row-in-one-pair", {**PAIR, "bad.csv": M_TEXT.replace("354.25", "3x4")},
     ["{d}/m.csv,{d}/r.csv", "{d}/bad.csv,{d}/r.csv"], [], 101,
     {"bad.csv,r.csv": ("error", "2", "bad.csv, row 2, column X: '3x4' is not a number")}),
    ("batch-collinear-pair", {**PAIR, "line.csv": "m1,0,0,0\nm2,1,0,0\nm3,2,0,0\n"},
     ["{d}/line.csv,{d}/r.csv", "{d}/m.csv,{d}/r.csv"], [], 101,
     {"line.csv,r.csv": ("error", "3", "")}),
]


def _input_key(tmp_path, value):
    return value.replace(str(tmp_path) + "/", "")


@pytest.mark.parametrize("files, inputs, options, code, expected", [c[1:] for c in BATCH_ROWS],
                         ids=[c[0] for c in BATCH_ROWS])
def test_batch_rows(tmp_path, files, inputs, options, code, expected):
    got, out, err = run_case(tmp_path, files, BATCH + inputs + options)
    assert got == code, err
    rows = {_input_key(tmp_path, r["input"]): r for r in summary_rows(tmp_path / "out")}
    assert len(rows) == len(inputs)
    for name, (status, exit_code, message) in expected.items():
        row = rows[name]
        assert (row["status"], row["exit_code"]) == (status, exit_code), row
        assert message in row["message"], row["message"]
    for row in rows.values():  # the good ones are done
        if row["status"] == "ok":
            assert Path(row["report"]).is_file()
    failed = [n for n, (s, _, _) in expected.items() if s == "error"]
    assert f"coordfit: {len(failed)} of {len(inputs)} inputs failed" in err


def test_batch_numbers_are_those_of_fit(tmp_path):
    files = {**PAIR, **SITE_PAIR, "n.csv": _use(M_ROWS, ["N"] + ["Y"] * 7)}
    code, out, err = run_case(tmp_path, files, BATCH + ["{d}/m.csv,{d}/r.csv",
                                                        "{d}/n.csv,{d}/r.csv"])
    assert code == 0, err
    rows = summary_rows(tmp_path / "out")
    plain, _ = fit_json(tmp_path, {}, FIT)
    checked, _ = fit_json(tmp_path, {}, ["fit", "{d}/n.csv", "{d}/r.csv"])
    assert float(rows[0]["rms"]) == pytest.approx(plain["rms"], rel=1e-9)
    assert (rows[0]["n_common"], rows[0]["n_check"]) == ("8", "0")
    assert float(rows[1]["rms"]) == pytest.approx(checked["rms"], rel=1e-9)
    assert (rows[1]["n_common"], rows[1]["n_check"]) == ("7", "1")


def test_batch_site_pair_verdict_and_numbers(tmp_path):
    site = make_site(50.11, 8.68)
    files = {"g.csv": site.gnss, "grid.csv": site.grid}
    code, out, err = run_case(tmp_path, files, BATCH + ["{d}/g.csv,{d}/grid.csv", *SITE_OPTIONS,
                                                        "--max-scale-ppm", "30"])
    assert code == 0, err
    (row,) = summary_rows(tmp_path / "out")
    assert row["status"] == "ok" and row["verdict"] == "FAIL" and row["model"] == "site"
    assert float(row["rms"]) < 1e-4
    book = load_workbook(row["report"], read_only=True)
    assert "Summary" in book.sheetnames


def test_batch_same_pair_twice_numbers_the_reports(tmp_path):
    code, _, err = run_case(tmp_path, PAIR, BATCH + ["{d}/m.csv,{d}/r.csv"] * 2)
    assert code == 0, err
    reports = [Path(r["report"]).name for r in summary_rows(tmp_path / "out")]
    assert reports == ["m_report.xlsx", "m_report_2.xlsx"]


def test_batch_creates_a_nested_output_folder(tmp_path):
    code, _, err = run_case(tmp_path, PAIR, ["batch", "--jobs", "1", "-o", "{d}/a/b/c",
                                             "{d}/m.csv,{d}/r.csv"])
    assert code == 0, err
    assert (tmp_path / "a/b/c/summary.xlsx").is_file() and (tmp_path / "a/b/c/m_report.xlsx")\
        .is_file()


def test_batch_in_two_processes_equals_serial(tmp_path):
    files = {**PAIR, "bad.csv": "x,1,2\n", "n.csv": _use(M_ROWS, ["N"] + ["Y"] * 7)}
    inputs = ["{d}/m.csv,{d}/r.csv", "{d}/bad.csv,{d}/r.csv", "{d}/n.csv,{d}/r.csv"]
    code1, _, _ = run_case(tmp_path, files, ["batch", "--jobs", "1", "-o", "{d}/one", *inputs])
    code2, _, _ = run_case(tmp_path, {}, ["batch", "--jobs", "2", "-o", "{d}/two", *inputs],
                           inputs=list(files))
    assert code1 == code2 == 101
    strip = ("report",)
    one = [{k: v for k, v in r.items() if k not in strip} for r in summary_rows(tmp_path / "one")]
    two = [{k: v for k, v in r.items() if k not in strip} for r in summary_rows(tmp_path / "two")]
    assert one == two


@pytest.mark.slow
def test_batch_on_dask_fails_only_the_bad_input(tmp_path):
    files = {**PAIR, **SITE_PAIR}
    inputs = ["{d}/m.csv,{d}/r.csv", "{d}/m.csv,{d}/nothere.csv"]
    code, _, err = run_case(tmp_path, files, ["batch", "--jobs", "1", "--executor", "dask",
                                              "-o", "{d}/dask", *inputs])
    assert code == 101, err
    local, _, _ = run_case(tmp_path, {}, ["batch", "--jobs", "1", "-o", "{d}/local", *inputs],
                           inputs=list(files))
    strip = ("report",)
    assert [{k: v for k, v in r.items() if k not in strip} for r in summary_rows(
        tmp_path / "dask")] == [{k: v for k, v in r.items() if k not in strip}
                                for r in summary_rows(tmp_path / "local")]


@pytest.mark.slow
def test_batch_on_dask_site_pair(tmp_path):
    code, _, err = run_case(tmp_path, SITE_PAIR, ["batch", "--jobs", "1", "--executor", "dask",
                                                  "-o", "{d}/out", "{d}/g.csv,{d}/grid.csv",
                                                  *SITE_OPTIONS])
    assert code == 0, err
    (row,) = summary_rows(tmp_path / "out")
    direct, _ = fit_json(tmp_path, {}, SITE)
    assert float(row["rms"]) == pytest.approx(direct["rms"], rel=1e-9)


@pytest.mark.slow
def test_batch_unreachable_scheduler_is_one_message(tmp_path):
    refused(tmp_path, PAIR, BATCH + ["{d}/m.csv,{d}/r.csv", "--executor", "dask",
                                     "--scheduler", "tcp://127.0.0.1:9"], 2,
            ["tcp://127.0.0.1:9: cannot reach the dask scheduler"])


# ====================================================================== geoids
def gtx(lat0, lon0, rows, cols, step, value=47.5):
    """A GTX grid: 40-byte big-endian header (south-west corner, steps, rows, columns),
    float32 rows from the south; ``value`` a number or a function of lat, lon."""
    lat = lat0 + step * np.arange(rows)[:, None]
    lon = lon0 + step * np.arange(cols)[None, :]
    values = (value(lat, lon) if callable(value) else np.full((rows, cols), float(value)))
    values = np.broadcast_to(values, (rows, cols))
    return struct.pack(">4d2i", lat0, lon0, step, step, rows, cols) + values.astype(">f4")\
        .tobytes()


FRANKFURT_GTX = gtx(50.0, 8.5, 5, 5, 0.1)
GEO = SITE + ["--geoid"]

GEOID_REFUSALS = [
    ("geoid-missing", SITE_PAIR, GEO + ["{d}/nowhere.gtx"], 2,
     ["'{d}/nowhere.gtx': no such file"]),
    ("geoid-is-a-folder", {**SITE_PAIR, "grids/readme.txt": "grids here\n"},
     GEO + ["{d}/grids"], 2, ["grids", ("folder", "directory")]),
    ("geoid-empty-file", {**SITE_PAIR, "geo.gtx": b""}, GEO + ["{d}/geo.gtx"], 2,
     ["geo.gtx", "PROJ cannot read it as a geoid grid"]),
    ("geoid-header-only", {**SITE_PAIR, "geo.gtx": FRANKFURT_GTX[:40]}, GEO + ["{d}/geo.gtx"],
     2, ["geo.gtx", ("damaged", "cannot read")]),
    ("geoid-zero-rows", {**SITE_PAIR, "geo.gtx": gtx(50.0, 8.5, 0, 0, 0.1)},
     GEO + ["{d}/geo.gtx"], 2, ["geo.gtx", "PROJ cannot read it"]),
    ("geoid-damaged-geotiff", {**SITE_PAIR, "geo.tif": b"II*\x00" + bytes(100)},
     GEO + ["{d}/geo.tif"], 2, ["geo.tif", "PROJ cannot read it as a geoid grid"]),
    ("geoid-tiff-that-is-text", {**SITE_PAIR, "geo.tif": "lat,lon,N\n50,8,47.5\n"},
     GEO + ["{d}/geo.tif"], 2, ["geo.tif", "PROJ cannot read it as a geoid grid"]),
    ("geoid-far-away", {**SITE_PAIR, "geo.gtx": gtx(-40.0, 170.0, 5, 5, 0.1)},
     GEO + ["{d}/geo.gtx"], 2, ["gives no geoid height at any of the 8 points",
                                "give a grid that covers the site"]),
    ("geoid-covers-the-west-half", {**SITE_PAIR, "geo.gtx": gtx(50.05, 8.60, 3, 3, 0.035)},
     GEO + ["{d}/geo.gtx"], 2, ["does not cover it", "give a grid that covers the site"]),
    ("geoid-all-nodata", {**SITE_PAIR, "geo.gtx": gtx(50.0, 8.5, 5, 5, 0.1, -88.8888)},
     GEO + ["{d}/geo.gtx"], 2, ["gives no geoid height at any of the 8 points"]),
    ("geoid-nonsense-values", {**SITE_PAIR, "geo.gtx": gtx(50.0, 8.5, 5, 5, 0.1, 1e30)},
     GEO + ["{d}/geo.gtx"], 2, ["geo.gtx"]),
    ("geoid-negative-step", {**SITE_PAIR, "geo.gtx": gtx(50.0, 8.5, 5, 5, -0.1)},
     GEO + ["{d}/geo.gtx"], 2, ["geo.gtx"]),
    ("geoid-cut-short-after-the-site", {**SITE_PAIR, "geo.gtx": FRANKFURT_GTX[:-4]},
     GEO + ["{d}/geo.gtx"], 2, ["geo.gtx", ("damaged", "truncated", "cut short", "short")]),
    ("geoid-cut-short-inside-the-site", {**SITE_PAIR, "geo.gtx": FRANKFURT_GTX[:40 + 4 * 5 * 2]},
     GEO + ["{d}/geo.gtx"], 2, ["geo.gtx", ("damaged", "truncated", "cut short", "short")]),
]


@pytest.mark.parametrize("files, args, code, fragments", [c[1:] for c in GEOID_REFUSALS],
                         ids=[c[0] for c in GEOID_REFUSALS])
def test_geoid_refusals(tmp_path, files, args, code, fragments):
    refused(tmp_path, files, args, code, fragments)


def test_geoid_constant_shifts_only_the_offset(tmp_path):
    plain, _ = fit_json(tmp_path, SITE_PAIR, SITE)
    geo, _ = fit_json(tmp_path, {"geo.gtx": FRANKFURT_GTX}, GEO + ["{d}/geo.gtx"])
    assert geo["vertical"]["dh"] == pytest.approx(plain["vertical"]["dh"] + 47.5, abs=1e-6)
    for key in ("slope_lat_arcsec", "slope_lon_arcsec", "sigma0"):
        assert geo["vertical"][key] == pytest.approx(plain["vertical"][key], rel=1e-6)
    # the grid by its name, never a path of this machine; a note says how PROJ finds it
    assert geo["geoid"] == "geo.gtx"
    assert "+proj=vgridshift +grids=geo.gtx +multiplier=-1" in geo["proj_string"]
    assert str(tmp_path) not in json.dumps(geo)
    assert any(n.startswith("the geoid grid geo.gtx was given by a path outside PROJ's "
                            "search path") for n in geo["notes"])


def _sloped_geoid(lat, lon):
    return 40.0 + 2.0 * (lat - 50.0) - 1.5 * (lon - 8.5)


def _geoid_site():
    return make_site(50.11, 8.68, geoid=_sloped_geoid)


def test_geoid_sloped_recovers_the_true_plane(tmp_path, proj_search):
    """The grid's elevations are h - N + dh + slopes with N linear in latitude and
    longitude (bilinear interpolation is exact for it): the slopes of the truth come
    back, and the pipeline with vgridshift reproduces fresh points."""
    site = _geoid_site()
    files = {"g.csv": site.gnss, "grid.csv": site.grid,
             "geo.gtx": gtx(50.0, 8.5, 5, 5, 0.1, _sloped_geoid)}
    result, _ = fit_json(tmp_path, files, GEO + ["{d}/geo.gtx"])
    proj_search(tmp_path)
    check_recovery(site, result)


@pytest.mark.parametrize("folder", ["ä€_grids", "a+b=c", "@grids", "it's", "v2.0(final)",
                                    "my grids"])
def test_geoid_path_with_odd_characters(tmp_path, folder, proj_search):
    """The grid's folder stays out of the pipeline; where PROJ_DATA names it, the
    calibration applies."""
    site = _geoid_site()
    files = {"g.csv": site.gnss, "grid.csv": site.grid,
             f"{folder}/geo.gtx": gtx(50.0, 8.5, 5, 5, 0.1, _sloped_geoid)}
    result, _ = fit_json(tmp_path, files, GEO + [f"{{d}}/{folder}/geo.gtx"])
    assert result["geoid"] == "geo.gtx" and folder not in json.dumps(result)
    proj_search(tmp_path / folder)
    check_recovery(site, result)
    (tmp_path / "p.json").write_text(json.dumps(result))
    lat, lon, h = fresh_points(site)
    pts = table("Name,Lat,Lon,h", [[f"F{k}", f"{a:.12f}", f"{b:.12f}", f"{c:.6f}"]
                                   for k, (a, b, c) in enumerate(zip(lat, lon, h))])
    code, out, err = run_case(tmp_path, {"new.csv": pts}, ["apply", "{d}/new.csv", "--params",
                                                           "{d}/p.json"])
    assert code == 0, err
    got = np.array([[float(v) for v in line.split(",")[1:]] for line in out.splitlines()[1:]])
    assert np.abs(got - site.grid_of(lat, lon, h)).max() < 1e-3


def test_geoid_path_with_a_comma(tmp_path):
    """A comma is a legal character of a folder name; PROJ lists grids with commas, so
    the path must either work or be refused for its comma."""
    files = {**SITE_PAIR, "a,b/geo.gtx": FRANKFURT_GTX}
    code, out, err = run_case(tmp_path, files, GEO + ["{d}/a,b/geo.gtx", "--json"])
    if code == 0:
        assert json.loads(out)["vertical"]["dh"] == pytest.approx(-0.4015625, abs=1e-5)
    else:
        assert code == 2 and "comma" in err, err


def test_geoid_relative_path_is_stored_by_its_name(tmp_path, monkeypatch, proj_search):
    site = _geoid_site()
    (tmp_path / "job").mkdir()
    monkeypatch.chdir(tmp_path / "job")
    files = {"job/g.csv": site.gnss, "job/grid.csv": site.grid,
             "job/geo.gtx": gtx(50.0, 8.5, 5, 5, 0.1, _sloped_geoid)}
    code, out, err = run_case(tmp_path, files, ["fit", "g.csv", "grid.csv", "--model", "site",
                                                "--measured-crs", "EPSG:4937", "--projection",
                                                "EPSG:25832", "--geoid", "geo.gtx", "--json"])
    assert code == 0, err
    result = json.loads(out)
    assert result["geoid"] == "geo.gtx"
    monkeypatch.chdir(tmp_path)
    proj_search(tmp_path / "job")
    (tmp_path / "p.json").write_text(out)
    code, out, err = run_case(tmp_path, {}, ["apply", "{d}/job/g.csv", "--params", "{d}/p.json"],
                              inputs=["job/g.csv", "p.json"])
    assert code == 0, err
    got = np.array([[float(v) for v in line.split(",")[1:]] for line in out.splitlines()[1:]])
    assert np.abs(got - np.column_stack([site.e, site.n, site.z])).max() < 1e-3


def test_geoid_in_the_home_folder(tmp_path, monkeypatch):
    monkeypatch.setenv("HOME", str(tmp_path))
    result, _ = fit_json(tmp_path, {**SITE_PAIR, "geo.gtx": FRANKFURT_GTX},
                         GEO + ["~/geo.gtx"])
    assert result["geoid"] == "geo.gtx"
    assert result["geoid_sha256"] == hashlib.sha256(FRANKFURT_GTX).hexdigest()


def test_geoid_west_of_greenwich_in_0_to_360_longitudes(tmp_path, proj_search):
    """GTX grids often give longitudes 0..360: a New York site (-74) on a grid whose
    west edge is 285.8 east."""
    N = lambda lat, lon: 30.0 + 0.5 * (lat - 40.0)  # noqa: E731
    site = make_site(40.7, -74.0, projection="+proj=utm +zone=18 +ellps=WGS84", **WGS,
                     helmert=(-580000.0, -4500000.0, 1.0, 0.0), geoid=N)
    files = {"g.csv": site.gnss, "grid.csv": site.grid,
             "geo.gtx": gtx(40.5, 285.8, 5, 5, 0.1, N)}
    proj_search(tmp_path)
    result, _ = fit_json(tmp_path, files, ["fit", "{d}/g.csv", "{d}/grid.csv", "--model",
                                           "site", "--measured-crs", "EPSG:4979",
                                           "--projection", "EPSG:32618", "--geoid",
                                           "{d}/geo.gtx"])
    check_recovery(site, result)


def test_geoid_southern_hemisphere(tmp_path, proj_search):
    N = lambda lat, lon: 22.0 - 0.8 * (lat + 34.0)  # noqa: E731
    site = make_site(-33.86, 151.2, projection="+proj=utm +zone=56 +south +ellps=WGS84", **WGS,
                     helmert=(-330000.0, -6250000.0, 1.00002, 120.0), geoid=N)
    files = {"g.csv": site.gnss, "grid.csv": site.grid,
             "geo.gtx": gtx(-34.2, 151.0, 6, 6, 0.1, N)}
    proj_search(tmp_path)
    result, _ = fit_json(tmp_path, files, ["fit", "{d}/g.csv", "{d}/grid.csv", "--model",
                                           "site", "--measured-crs", "EPSG:4979",
                                           "--projection", "EPSG:32756", "--geoid",
                                           "{d}/geo.gtx"])
    check_recovery(site, result)


def test_geoid_with_vertical_none_passes_orthometric_heights(tmp_path, proj_search):
    site = make_site(50.11, 8.68, vertical=None, geoid=_sloped_geoid)
    files = {"g.csv": site.gnss, "grid.csv": site.grid,
             "geo.gtx": gtx(50.0, 8.5, 5, 5, 0.1, _sloped_geoid)}
    proj_search(tmp_path)
    result, _ = fit_json(tmp_path, files, GEO + ["{d}/geo.gtx", "--vertical", "none"])
    lat, lon, h = fresh_points(site)
    got = run_pipeline(result["proj_string"], lat, lon, h)
    assert np.abs(got - site.grid_of(lat, lon, h)).max() < 1e-3  # Z = h - N


def test_geoid_with_vertical_shift(tmp_path, proj_search):
    site = make_site(50.11, 8.68, vertical=(1.25, 0.0, 0.0), geoid=_sloped_geoid)
    files = {"g.csv": site.gnss, "grid.csv": site.grid,
             "geo.gtx": gtx(50.0, 8.5, 5, 5, 0.1, _sloped_geoid)}
    proj_search(tmp_path)
    result, _ = fit_json(tmp_path, files, GEO + ["{d}/geo.gtx", "--vertical", "shift"])
    assert result["vertical"]["dh"] == pytest.approx(1.25, abs=1e-5)
    check_recovery(site, result)


def test_geoid_inverse_round_trip(tmp_path, proj_search):
    site = _geoid_site()
    files = {"g.csv": site.gnss, "grid.csv": site.grid,
             "geo.gtx": gtx(50.0, 8.5, 5, 5, 0.1, _sloped_geoid)}
    proj_search(tmp_path)
    result, _ = fit_json(tmp_path, files, GEO + ["{d}/geo.gtx"])
    (tmp_path / "p.json").write_text(json.dumps(result))
    code, out, err = run_case(tmp_path, {}, ["apply", "{d}/grid.csv", "--params", "{d}/p.json",
                                             "--inverse"], inputs=["grid.csv", "p.json"])
    assert code == 0, err
    got = np.array([[float(v) for v in line.split(",")[1:]] for line in out.splitlines()[1:]])
    assert np.abs(got[:, 0] - site.lat).max() < 1e-8
    assert np.abs(got[:, 1] - site.lon).max() < 1e-8
    assert np.abs(got[:, 2] - site.h).max() < 1e-3


# ====================================================================== parameter files
def _site_params():
    """The parameters of the example site, as 'coordfit fit --json' writes them."""
    from click.testing import CliRunner

    from coordfit.excel_addin.frontends.cli import main

    result = CliRunner().invoke(main, ["fit", str(EXAMPLES / "site_gnss.csv"),
                                       str(EXAMPLES / "site_grid.csv"), *SITE[3:], "--json"])
    assert result.exit_code == 0, result.stderr
    return json.loads(result.stdout)


def _plain_params(model="similarity"):
    from coordfit import engine

    m = engine.read_points(EXAMPLES / "seed1_measured.csv")
    r = engine.read_points(EXAMPLES / "seed1_reference.csv")
    return engine.fit(m, r, model=model).to_dict()


SITE_PARAMS = _site_params()
PLAIN_PARAMS = _plain_params()


def site_edit(change):
    data = copy.deepcopy(SITE_PARAMS)
    change(data)
    return json.dumps(data)


def plain_edit(change):
    data = copy.deepcopy(PLAIN_PARAMS)
    change(data)
    return json.dumps(data)


def _set(path, value):
    def change(data):
        *head, last = path
        for key in head:
            data = data[key]
        data[last] = value
    return change


def _proj(old, new):
    def change(data):
        assert old in data["proj_string"]
        data["proj_string"] = data["proj_string"].replace(old, new)
    return change


def _no_vertoffset(data):
    data["proj_string"] = re.sub(r" \+step \+proj=vertoffset( \+\S+)*?(?= \+step)", "",
                                 data["proj_string"])
    assert "vertoffset" not in data["proj_string"]


APPLY = ["apply", "{d}/pts.csv", "--params", "{d}/p.json"]
SWAPPED_GNSS = table(None, [[n, b, a, h] for n, a, b, h in GNSS_ROWS])

PARAMS_REFUSALS = [
    ("params-truncated", {"pts.csv": GNSS, "p.json": json.dumps(SITE_PARAMS)[:700]}, APPLY, 2,
     ["p.json: not valid JSON"]),
    ("params-empty", {"pts.csv": GNSS, "p.json": ""}, APPLY, 2, ["p.json: not valid JSON"]),
    ("params-is-a-point-file", {"pts.csv": GNSS, "p.json": GNSS}, APPLY, 2, ["p.json"]),
    ("params-is-a-report-workbook", {"pts.csv": M_TEXT, "p.json": b"PK\x03\x04" + bytes(64)},
     APPLY, 2, ["p.json"]),
    ("params-site-vertoffset-removed", {"pts.csv": GNSS, "p.json": site_edit(_no_vertoffset)},
     APPLY, 2, ["proj_string", ("disagrees", "edited")]),
    ("params-site-vertoffset-made-noop", {"pts.csv": GNSS, "p.json": site_edit(_proj(
        "+step +proj=vertoffset", "+step +proj=noop +vertoffset"))}, APPLY, 2,
     ["proj_string", ("disagrees", "edited")]),
    ("params-site-axisswap-removed", {"pts.csv": GNSS, "p.json": site_edit(_proj(
        "+step +proj=axisswap +order=2,1 ", ""))}, APPLY, 2, [("disagrees", "edited",
                                                               "axis")]),
    ("params-site-extra-step", {"pts.csv": GNSS, "p.json": site_edit(
        lambda d: d.update(proj_string=d["proj_string"] + " +step +proj=affine +xoff=100"))},
     APPLY, 2, ["proj_string", ("disagrees", "edited")]),
    ("params-site-zone-edited", {"pts.csv": GNSS, "p.json": site_edit(_proj(
        "+zone=32", "+zone=33"))}, APPLY, 2, [("disagrees", "edited")]),
    ("params-site-ellipsoid-edited", {"pts.csv": GNSS, "p.json": site_edit(_proj(
        "+proj=utm +zone=32 +ellps=GRS80", "+proj=utm +zone=32 +ellps=intl"))}, APPLY, 2,
     [("disagrees", "edited")]),
    ("params-site-axis-order-edited", {"pts.csv": GNSS, "p.json": site_edit(_set(
        ["measured_axis_order"], "longitude, latitude, height"))}, APPLY, 2,
     [("disagrees", "edited", "axis")]),
    ("params-site-origin-edited", {"pts.csv": GNSS, "p.json": site_edit(_set(
        ["vertical", "origin_lat"], 0.0))}, APPLY, 2, [("disagrees", "edited")]),
    ("params-site-vertical-mode-edited", {"pts.csv": GNSS, "p.json": site_edit(_set(
        ["vertical", "mode"], "none"))}, APPLY, 2, [("disagrees", "edited")]),
    ("params-site-scale-ppm-edited", {"pts.csv": GNSS, "p.json": site_edit(_set(
        ["horizontal", "ds_ppm"], 0.0))}, APPLY, 2, [("disagrees", "edited")]),
    ("params-site-helmert2d-edited", {"pts.csv": GNSS, "p.json": site_edit(_set(
        ["helmert2d", "tx"], SITE_PARAMS["helmert2d"]["tx"] + 5.0))}, APPLY, 2,
     [("disagrees", "edited")]),
    ("params-site-parameters-dh-edited", {"pts.csv": GNSS, "p.json": site_edit(_set(
        ["parameters", "dh"], SITE_PARAMS["parameters"]["dh"] + 5.0))}, APPLY, 2,
     [("disagrees", "edited")]),
    ("params-site-units-edited", {"pts.csv": GNSS, "p.json": site_edit(_set(
        ["units"], {"measured": "mm", "reference": "m"}))}, APPLY, 2, [("units", "unit")]),
    ("params-site-without-proj-string", {"pts.csv": GNSS, "p.json": site_edit(
        lambda d: d.pop("proj_string"))}, APPLY, 2,
     ["the parameter file's proj_string is not a PROJ pipeline"]),
    ("params-site-horizontal-tx-edited", {"pts.csv": GNSS, "p.json": site_edit(_set(
        ["horizontal", "tx"], 0.0))}, APPLY, 2, ["disagrees with its horizontal / vertical"]),
    ("params-site-vertical-null", {"pts.csv": GNSS, "p.json": site_edit(_set(
        ["vertical"], None))}, APPLY, 2, ["disagrees with its horizontal / vertical"]),
    ("params-site-grid-points-forward", {"pts.csv": GRID, "p.json": json.dumps(SITE_PARAMS)},
     APPLY, 2, ["pts.csv", ("latitude -1068.48 is outside -90..90", "apply the inverse")]),
    ("params-site-headerless-grid-points-forward", {"pts.csv": table(None, GRID_ROWS),
                                                    "p.json": json.dumps(SITE_PARAMS)},
     APPLY, 2, ["pts.csv", ("row 1", "point 1"), "latitude -1068.48 is outside -90..90"]),
    ("params-site-lat-lon-swapped-forward", {"pts.csv": SWAPPED_GNSS,
                                             "p.json": json.dumps(SITE_PARAMS)}, APPLY, 2,
     ["pts.csv", ("swapped", "outside")]),
    ("params-apply-decimals-13", {"pts.csv": GNSS, "p.json": json.dumps(SITE_PARAMS)},
     APPLY + ["--decimals", "13"], 2, ["--decimals"]),
    ("params-3d-matrix-4x4-edited", {"pts.csv": M_TEXT, "p.json": plain_edit(
        lambda d: d["matrix_4x4"][0].__setitem__(3, 999.0))}, APPLY, 2,
     [("disagrees", "edited")]),
    ("params-3d-inverse-edited", {"pts.csv": R_TEXT, "p.json": plain_edit(_set(
        ["inverse", "translation"], [0.0, 0.0, 0.0]))}, APPLY + ["--inverse"], 2,
     [("disagrees", "edited")]),
    ("params-3d-proj-string-edited", {"pts.csv": M_TEXT, "p.json": plain_edit(_set(
        ["proj_string"], "+proj=helmert +x=1 +y=2 +z=3"))}, APPLY, 2,
     [("disagrees", "edited")]),
    ("params-3d-translation-of-two", {"pts.csv": M_TEXT, "p.json": plain_edit(_set(
        ["translation"], [1.0, 2.0]))}, APPLY, 2,
     ["the parameter file lacks a valid 'translation' entry"]),
    ("params-3d-scale-as-text", {"pts.csv": M_TEXT, "p.json": plain_edit(_set(
        ["scale"], "1.0"))}, APPLY, 2, ["the parameter file lacks a valid 'scale' entry"]),
    ("params-3d-rotation-reflection", {"pts.csv": M_TEXT, "p.json": plain_edit(_set(
        ["rotation_matrix"], [[1, 0, 0], [0, 1, 0], [0, 0, -1]]))}, APPLY, 2,
     ["reflection"]),
    ("params-3d-model-site-without-pipeline", {"pts.csv": M_TEXT, "p.json": plain_edit(_set(
        ["model"], "site"))}, APPLY, 2, ["proj_string"]),
]


@pytest.mark.parametrize("files, args, code, fragments", [c[1:] for c in PARAMS_REFUSALS],
                         ids=[c[0] for c in PARAMS_REFUSALS])
def test_params_refusals(tmp_path, files, args, code, fragments):
    refused(tmp_path, files, args, code, fragments)


def _applied(out):
    lines = out.splitlines()
    assert lines[0] == "name,x,y,z", lines[:2]
    return [line.split(",")[0] for line in lines[1:]], np.array(
        [[float(v) for v in line.split(",")[1:]] for line in lines[1:]])


def _site_and_params(tmp_path, **kw):
    site = make_site(50.11, 8.68, **kw)
    result, _ = fit_json(tmp_path, {"g.csv": site.gnss, "grid.csv": site.grid}, SITE)
    (tmp_path / "p.json").write_text(json.dumps(result))
    return site, result


def _fresh_table(site, order="lat_first", header=True):
    lat, lon, h = fresh_points(site)
    rows = [[f"F{k}", *((f"{a:.12f}", f"{b:.12f}") if order == "lat_first" else
                        (f"{b:.12f}", f"{a:.12f}")), f"{c:.6f}"]
            for k, (a, b, c) in enumerate(zip(lat, lon, h))]
    head = ("Name,Lat,Lon,h" if order == "lat_first" else "Name,Lon,Lat,h") if header else None
    return table(head, rows), site.grid_of(lat, lon, h), (lat, lon, h)


def test_params_site_forward_apply_matches_the_truth(tmp_path):
    site, _ = _site_and_params(tmp_path)
    text, want, _ = _fresh_table(site)
    code, out, err = run_case(tmp_path, {"new.csv": text}, ["apply", "{d}/new.csv", "--params",
                                                            "{d}/p.json"])
    assert code == 0, err
    names, got = _applied(out)
    assert names == [f"F{k}" for k in range(6)]
    assert np.abs(got - want).max() < 1e-3


def test_params_site_inverse_apply_matches_the_truth(tmp_path):
    site, _ = _site_and_params(tmp_path)
    _, grid, (lat, lon, h) = _fresh_table(site)
    text = table("Name,E,N,H", [[f"F{k}", *(f"{v:.6f}" for v in p)] for k, p in enumerate(grid)])
    code, out, err = run_case(tmp_path, {"new.csv": text}, ["apply", "{d}/new.csv", "--params",
                                                            "{d}/p.json", "--inverse"])
    assert code == 0, err
    _, got = _applied(out)
    assert np.abs(got[:, 0] - lat).max() < 1e-8 and np.abs(got[:, 1] - lon).max() < 1e-8
    assert np.abs(got[:, 2] - h).max() < 1e-3


def test_params_site_titled_lon_lat_columns_are_reordered(tmp_path):
    site, _ = _site_and_params(tmp_path)
    text, want, _ = _fresh_table(site, order="lon_first")
    code, out, err = run_case(tmp_path, {"new.csv": text}, ["apply", "{d}/new.csv", "--params",
                                                            "{d}/p.json"])
    assert code == 0, err
    assert np.abs(_applied(out)[1] - want).max() < 1e-3


def test_params_site_longitude_first_crs_inverse_writes_longitude_first(tmp_path):
    site = make_site(50.11, 8.68, order="lon_first", header=False)
    result, _ = fit_json(tmp_path, {"g.csv": site.gnss, "grid.csv": site.grid},
                         ["fit", "{d}/g.csv", "{d}/grid.csv", "--model", "site",
                          "--measured-crs", "OGC:CRS84h", "--projection", "EPSG:32632"])
    (tmp_path / "p.json").write_text(json.dumps(result))
    code, out, err = run_case(tmp_path, {}, ["apply", "{d}/grid.csv", "--params", "{d}/p.json",
                                             "--inverse"], inputs=["grid.csv", "p.json"])
    assert code == 0, err
    _, got = _applied(out)
    assert np.abs(got[:, 0] - site.lon).max() < 1e-8 and np.abs(got[:, 1] - site.lat).max() < 1e-8


def test_params_site_apply_equals_fit_apply(tmp_path):
    site, _ = _site_and_params(tmp_path)
    text, _, _ = _fresh_table(site)
    code, out_apply, err = run_case(tmp_path, {"new.csv": text}, [
        "apply", "{d}/new.csv", "--params", "{d}/p.json", "--decimals", "6"])
    assert code == 0, err
    code, _, err = run_case(tmp_path, {}, SITE + ["--apply", "{d}/new.csv", "--out",
                                                  "{d}/moved.csv"],
                            inputs=["g.csv", "grid.csv", "new.csv"])
    assert code == 0, err
    a = _applied(out_apply)[1]
    b = _applied((tmp_path / "moved.csv").read_text())[1]
    assert np.abs(a - b).max() < 2e-6


def test_params_site_json_output(tmp_path):
    site, _ = _site_and_params(tmp_path)
    text, want, _ = _fresh_table(site)
    code, out, err = run_case(tmp_path, {"new.csv": text}, ["apply", "{d}/new.csv", "--params",
                                                            "{d}/p.json", "--json"])
    assert code == 0, err
    rows = json.loads(out)["applied"]
    got = np.array([[r["x"], r["y"], r["z"]] for r in rows])
    assert [r["name"] for r in rows] == [f"F{k}" for k in range(6)]
    assert np.abs(got - want).max() < 1e-3


def test_params_utf8_bom_is_read(tmp_path):
    files = {"pts.csv": M_TEXT, "p.json": b"\xef\xbb\xbf" + json.dumps(PLAIN_PARAMS).encode()}
    code, out, err = run_case(tmp_path, files, APPLY)
    assert code == 0, err
    files = {"p2.json": json.dumps(PLAIN_PARAMS)}
    code2, out2, _ = run_case(tmp_path, files, ["apply", "{d}/pts.csv", "--params", "{d}/p2.json"],
                              inputs=["pts.csv", "p2.json"])
    assert out == out2


def test_params_utf16_from_powershell_is_read(tmp_path):
    """'coordfit fit ... --json > fit.json' in Windows PowerShell 5 writes UTF-16 with a
    byte-order mark, as Excel's Unicode Text: the file is the fit's output all the same."""
    files = {"pts.csv": M_TEXT, "p.json": json.dumps(PLAIN_PARAMS, indent=1).encode("utf-16")}
    code, out, err = run_case(tmp_path, files, APPLY)
    assert code == 0, err
    code2, out2, _ = run_case(tmp_path, {"p2.json": json.dumps(PLAIN_PARAMS)},
                              ["apply", "{d}/pts.csv", "--params", "{d}/p2.json"],
                              inputs=["pts.csv", "p2.json"])
    assert out == out2


def test_params_3d_inverse_round_trip(tmp_path):
    (tmp_path / "p.json").write_text(json.dumps(PLAIN_PARAMS))
    code, out, err = run_case(tmp_path, {"m.csv": M_TEXT}, [
        "apply", "{d}/m.csv", "--params", "{d}/p.json", "--decimals", "9", "--out",
        "{d}/moved.csv"], inputs=["m.csv", "p.json"])
    assert code == 0, err
    code, out, err = run_case(tmp_path, {}, ["apply", "{d}/moved.csv", "--params", "{d}/p.json",
                                             "--inverse", "--decimals", "9"],
                              inputs=["moved.csv", "p.json"])
    assert code == 0, err
    assert np.abs(_applied(out)[1] - P_SEED).max() < 1e-6


def test_params_3d_units_mm_to_m_both_ways(tmp_path):
    """A fit of millimetre points onto a metre grid: apply takes millimetres and gives
    metres, the inverse gives millimetres back."""
    m, r, R, t = _rigid_truth()
    m_mm = [[n, *(f"{float(v) * 1000:.6f}" for v in vals)] for n, *vals in m]
    result, _ = fit_json(tmp_path, {"m.csv": table("name,x,y,z", m_mm),
                                    "r.csv": table("name,x,y,z", r)},
                         FIT + ["--model", "rigid", "--measured-units", "mm",
                                "--reference-units", "m"])
    (tmp_path / "p.json").write_text(json.dumps(result))
    P = np.array([[1000.0, 2000.0, -500.0], [-12345.0, 0.0, 42.0]])
    pts = table("name,x,y,z", [[f"q{k}", *(f"{v:.6f}" for v in p)] for k, p in enumerate(P)])
    code, out, err = run_case(tmp_path, {"q.csv": pts}, ["apply", "{d}/q.csv", "--params",
                                                         "{d}/p.json", "--decimals", "9"])
    assert code == 0, err
    got = _applied(out)[1]
    assert np.abs(got - ((P / 1000.0) @ R.T + t)).max() < 1e-6
    back = table("name,x,y,z", [[f"q{k}", *(f"{v:.9f}" for v in p)] for k, p in enumerate(got)])
    code, out, err = run_case(tmp_path, {"back.csv": back}, [
        "apply", "{d}/back.csv", "--params", "{d}/p.json", "--inverse", "--decimals", "6"])
    assert code == 0, err
    assert np.abs(_applied(out)[1] - P).max() < 1e-3


def test_params_apply_takes_every_row_of_a_use_column(tmp_path):
    """Points to transform are all transformed: a Use column marks check points of a
    fit, not points to skip."""
    (tmp_path / "p.json").write_text(json.dumps(PLAIN_PARAMS))
    code, out, err = run_case(tmp_path, {"m.csv": _use(M_ROWS, ["N"] + ["Y"] * 7)},
                              ["apply", "{d}/m.csv", "--params", "{d}/p.json"],
                              inputs=["m.csv", "p.json"])
    assert code == 0, err
    assert _applied(out)[0] == [r[0] for r in M_ROWS]


def test_fit_apply_takes_every_row_of_a_use_column(tmp_path):
    code, out, err = run_case(tmp_path, {**PAIR, "new.csv": _use(M_ROWS, ["N"] + ["Y"] * 7)},
                              FIT + ["--apply", "{d}/new.csv", "--out", "{d}/moved.csv"])
    assert code == 0, err
    assert _applied((tmp_path / "moved.csv").read_text())[0] == [r[0] for r in M_ROWS]


def test_params_site_decimals_of_the_inverse(tmp_path):
    _site_and_params(tmp_path)
    code, out, err = run_case(tmp_path, {}, ["apply", "{d}/grid.csv", "--params", "{d}/p.json",
                                             "--inverse"], inputs=["grid.csv", "p.json"])
    assert code == 0, err
    lat = out.splitlines()[1].split(",")[1]
    assert len(lat.split(".")[1]) == 9
