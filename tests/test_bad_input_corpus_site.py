"""The bad-input corpus of the site calibration (model site): each case runs the command
line in process under the time limit of the main corpus, and checks the exit code, the
message on stderr (naming the setting), that nothing on stderr is a traceback, and that
every input file is byte for byte what it was (tests/test_bad_input_corpus.py's
``run_case``)."""
import json
import struct

import numpy as np
import pytest
from test_bad_input_corpus import edited, run_case

from helpers import EXAMPLES

GNSS = (EXAMPLES / "site_gnss.csv").read_text()
GRID = (EXAMPLES / "site_grid.csv").read_text()
PAIR = {"gnss.csv": GNSS, "grid.csv": GRID}
SITE = ["fit", "{d}/gnss.csv", "{d}/grid.csv", "--model", "site", "--measured-crs", "EPSG:4937"]


def _rows(text):
    lines = text.strip().splitlines()
    return lines[0], [line.split(",") for line in lines[1:]]


def _table(header, rows):
    return header + "\n" + "".join(",".join(r) + "\n" for r in rows)


def _swapped():
    header, rows = _rows(GNSS)
    return _table("Name,X,Y,Z", [[n, b, a, h] for n, a, b, h in rows])


def _first_rows(text, k):
    header, rows = _rows(text)
    return _table(header, rows[:k])


def _lat(value):
    header, rows = _rows(GNSS)
    rows[2][1] = value
    return _table(header, rows)


def _gtx(lat0, lon0, rows=4, cols=4, step=0.1):
    """A GTX grid (40-byte big-endian header, float32 rows from the south)."""
    head = struct.pack(">4d2i", lat0, lon0, step, step, rows, cols)
    return head + np.full((rows, cols), 47.5, dtype=">f4").tobytes()


def _site_json():
    """A site parameter file, as `coordfit fit --json` writes it."""
    from coordfit.engine.pointfile import read_points
    from coordfit.engine.site import fit_site

    r = fit_site(read_points(EXAMPLES / "site_gnss.csv"), read_points(EXAMPLES / "site_grid.csv"),
                 crs="EPSG:4937", projection="EPSG:25832")
    return r.to_dict()


def _with_missing_geoid():
    data = _site_json()
    data["proj_string"] = data["proj_string"].replace(
        "+step +proj=vertoffset", "+step +proj=vgridshift +grids=/nonexistent/geoid.gtx "
        "+multiplier=-1 +step +proj=vertoffset")
    return json.dumps(data)


# (id, files, arguments, exit code, text the message must contain)
CASES = [
    ("unknown-crs-code", PAIR, SITE[:-1] + ["EPSG:99999"], 2,
     "setting measured_crs is 'EPSG:99999': PROJ does not know this CRS; give a geographic CRS "
     "such as EPSG:4937 (ETRS89) or EPSG:4979 (WGS 84) (--measured-crs EPSG:4937)"),
    ("crs-not-geographic", PAIR, SITE[:-1] + ["EPSG:25832"], 2,
     "setting measured_crs is 'EPSG:25832' (ETRS89 / UTM zone 32N): it is not a geographic CRS"),
    ("crs-gibberish", PAIR, SITE[:-1] + ["no such crs"], 2,
     "setting measured_crs is 'no such crs': PROJ does not know this CRS"),
    ("unknown-projection-code", PAIR, SITE + ["--projection", "EPSG:99999"], 2,
     "setting projection is 'EPSG:99999': PROJ does not know this CRS; give a projected CRS "
     "such as EPSG:25832, or local (--projection local)"),
    ("projection-not-projected", PAIR, SITE + ["--projection", "EPSG:4937"], 2,
     "setting projection is 'EPSG:4937' (ETRS89): it is not a projected CRS"),
    ("geoid-missing", PAIR, SITE + ["--geoid", "{d}/nowhere.gtx"], 2,
     "nowhere.gtx': no such file; give a geoid grid PROJ reads (GTX or GeoTIFF) (--geoid "
     "GEOID)"),
    ("geoid-unreadable", {**PAIR, "junk.gtx": "this is not a grid\n"},
     SITE + ["--geoid", "{d}/junk.gtx"], 2,
     "junk.gtx': PROJ cannot read it as a geoid grid; give a GTX or GeoTIFF grid file "
     "(--geoid GEOID)"),
    ("geoid-truncated", {**PAIR, "short.gtx": _gtx(50.0, 8.6)[:60]},
     SITE + ["--geoid", "{d}/short.gtx"], 2,
     "short.gtx': the GTX grid is damaged or cut short (its header gives 4 x 4 values (104 "
     "bytes), the file has 60 bytes); give the whole grid file (--geoid GEOID)"),
    ("geoid-empty-grid", {**PAIR, "empty.gtx": _gtx(50.0, 8.6, rows=0)[:40]},
     SITE + ["--geoid", "{d}/empty.gtx"], 2,
     "empty.gtx': PROJ cannot read it as a geoid grid; give a GTX or GeoTIFF grid file"),
    ("geoid-lacking-its-header", {**PAIR, "head.gtx": _gtx(50.0, 8.6)[:20]},
     SITE + ["--geoid", "{d}/head.gtx"], 2,
     "head.gtx': PROJ cannot read it as a geoid grid; give a GTX or GeoTIFF grid file"),
    ("geoid-unreadable-values", {**PAIR, "nan.gtx": _gtx(50.0, 8.6)[:40] + b"\x7f\xc0\0\0" * 16},
     SITE + ["--geoid", "{d}/nan.gtx"], 2,
     "nan.gtx gives no geoid height at any of the 8 points (latitude 50.1142, longitude "
     "8.67495 for GCP1): it does not cover the site, or the file is damaged; give a grid that "
     "covers the site (--geoid GEOID)"),
    ("geoid-does-not-cover", {**PAIR, "far.gtx": _gtx(10.0, 20.0)},
     SITE + ["--geoid", "{d}/far.gtx"], 2,
     "far.gtx gives no geoid height at any of the 8 points"),
    ("geoid-covers-part", {**PAIR, "part.gtx": _gtx(50.0, 8.6, rows=2, cols=2)},
     SITE + ["--geoid", "{d}/part.gtx"], 2,
     "the geoid grid {d}/part.gtx does not cover it; give a grid that covers the site "
     "(setting geoid)"),
    ("plane-with-three-points", {"gnss.csv": _first_rows(GNSS, 3), "grid.csv": GRID},
     SITE + ["--vertical", "plane"], 2,
     "setting vertical is plane, but there are 3 common points: an inclined plane needs at "
     "least 4 (3 to determine it, 1 to check it); add points or use vertical = shift "
     "(--vertical shift)"),
    ("grid-given-as-geographic", {"gnss.csv": GRID, "grid.csv": GRID}, SITE, 2,
     "gnss.csv, row 2, column x: latitude -1068.48 is outside -90..90, but setting "
     "measured_crs = ETRS89 holds latitude, longitude, height (degrees, metres): these are not "
     "geographic coordinates in degrees"),
    ("latitude-out-of-range", {"gnss.csv": _lat("95.0"), "grid.csv": GRID}, SITE, 2,
     "gnss.csv, row 4, column x: latitude 95 is outside -90..90"),
    ("latitude-and-longitude-swapped", {"gnss.csv": _swapped(), "grid.csv": GRID}, SITE, 2,
     "the projected measured points are a mirror image of the grid: latitude and longitude "
     "look swapped"),
    ("site-without-crs", PAIR, ["fit", "{d}/gnss.csv", "{d}/grid.csv", "--model", "site"], 2,
     "the site model calibrates geographic GNSS points onto a grid: give the measured table's "
     "CRS (setting measured_crs), e.g. EPSG:4937 (--measured-crs EPSG:4937)"),
    ("crs-without-site", PAIR, ["fit", "{d}/gnss.csv", "{d}/grid.csv", "--measured-crs",
                                "EPSG:4937"], 2,
     "setting measured_crs is 'EPSG:4937': the fit runs in geocentric coordinates, but the "
     "reference points are not geocentric (not all 6,300-6,400 km from the origin): give the "
     "reference table's CRS (setting reference_crs), or set model = site to calibrate GNSS "
     "points onto a grid (--model site)"),
    ("site-with-measured-units", PAIR, SITE + ["--measured-units", "mm"], 2,
     "setting measured_units is 'mm': the site model's measured table is in degrees and "
     "metres; leave it blank\n"),
    ("site-grid-in-millimetres", PAIR, SITE + ["--reference-units", "mm"], 2,
     "setting reference_units is 'mm': a site calibration's grid is in metres (m), "
     "international feet (ft) or US survey feet (usft) (--reference-units"),
    ("site-grid-in-millimetres-by-units", PAIR, SITE + ["--units", "mm"], 2,
     "setting units is 'mm': a site calibration's grid is in metres (m), international feet "
     "(ft) or US survey feet (usft) (--units"),
    ("site-projection-in-feet-grid-in-metres", PAIR, SITE + ["--projection", "EPSG:2236"], 2,
     "setting projection is 'EPSG:2236' (NAD83 / Florida East (ftUS)): its grid is in US "
     "survey feet, but setting reference_units is m: give the grid's unit, reference_units = "
     "usft (--reference-units usft)"),
    ("site-locks-tz", PAIR, SITE + ["--lock", "tz"], 2,
     "setting lock has tz: the site's horizontal adjustment (the plane Helmert of the "
     "projected points onto the grid) has only tx, ty and the rotation rz to lock, and the "
     "vertical adjustment (offset and slopes) none; choose from tx, ty, rz or leave lock "
     "blank\n"),
    ("site-solver-rodrigues", PAIR, SITE + ["--method", "rodrigues"], 2,
     "setting solver is 'rodrigues': the site's horizontal adjustment is a plane Helmert, "
     "which the svd or lsq solver estimates (--method svd)"),
    ("vertical-unknown", PAIR, SITE + ["--vertical", "tilted"], 2,
     "Invalid value for '--vertical': 'tilted' is not one of 'plane', 'shift', 'none'"),
    ("apply-edited-site-params",
     {"p.csv": GNSS, "site.json": edited(_site_json(), vertical__dh=1.0)},
     ["apply", "{d}/p.csv", "--params", "{d}/site.json"], 2,
     "the parameter file's proj_string disagrees with its horizontal / vertical blocks"),
    ("apply-site-params-not-a-pipeline",
     {"p.csv": GNSS, "site.json": edited(_site_json(), proj_string="+proj=utm +zone=32")},
     ["apply", "{d}/p.csv", "--params", "{d}/site.json"], 2,
     "the parameter file's proj_string is not a PROJ pipeline"),
    ("apply-site-params-geoid-gone", {"p.csv": GNSS, "site.json": _with_missing_geoid()},
     ["apply", "{d}/p.csv", "--params", "{d}/site.json"], 2,
     "PROJ cannot run the parameter file's proj_string: is the geoid grid it names "
     "(/nonexistent/geoid.gtx) still there?"),
    ("apply-grid-points-as-gnss", {**PAIR, "new.csv": GRID},
     SITE + ["--apply", "{d}/new.csv"], 2,
     "new.csv: the points' columns are titled as grid easting and northing, but a site "
     "calibration transforms latitude, longitude and height to the grid"),
]


@pytest.mark.parametrize("files, args, code, message", [c[1:] for c in CASES],
                         ids=[c[0] for c in CASES])
def test_site_bad_input(tmp_path, files, args, code, message):
    got, out, err = run_case(tmp_path, files, args)
    assert got == code, err
    assert message.format(d=tmp_path) in err, err
    assert err.startswith(("coordfit: error: ", "Usage: "))


def test_a_datum_other_than_the_projections_is_warned_not_refused(tmp_path):
    got, out, err = run_case(tmp_path, PAIR, SITE[:-1] + ["EPSG:4979", "--projection",
                                                          "EPSG:25832"])
    assert got == 0, err
    assert ("warning: the measured CRS's datum (World Geodetic System 1984 ensemble) differs "
            "from the projection's (European Terrestrial Reference System 1989 ensemble): "
            "PROJ's transformation '") in out
    assert "Inverse of ETRS89 to WGS 84 (1)" in out and "the calibration absorbs" in out
