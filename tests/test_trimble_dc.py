"""Trimble coordinate-system files (.dc, .cal) applied with ``coordfit apply``: files
written here by hand from the record descriptions are applied and checked against the
independent reader of ``trimble_reference`` (its own parser and geodesy, pyproj for the
projection), each convention against its opposite, forward and back."""
import json

import numpy as np
import pytest
from click.testing import CliRunner
from test_site_calibration import write_gtx
from trimble_reference import grid, parse

from coordfit.engine.errors import InputError
from coordfit.engine.site.trimble import DcTransform, read_dc
from coordfit.excel_addin.frontends.cli import main

# UTM zone 32 on GRS 80, a seven-parameter datum (1.2", -0.8", 2.1", 0.5 m, -0.3 m, 0.8 m,
# 1.5 ppm), a horizontal adjustment turning 0.0125 degrees clockwise with 35 ppm, an
# inclined plane; the numbers run together, each field 16 characters
METRE_FILE = "".join(line + "\n" for line in [
    "00NMDC  Frankfurt test site (metres)           010000",
    "C8NMTest system                     UTM zone 32                     Test datum",
    "64NM30.000000000000009.00000000000000"
    "0.000000000000000.00000000000000500000.0000000000.00000000000000"
    "0.99960000000000",
    "65NM6378137.00000000298.257222101000",
    "49NM26378137.00000000298.257223563000"
    "0.00033333333333-0.00022222222220.000583333333330.50000000000000"
    "-0.30000000000000.800000000000001.50000000000000",
    "50NM5550000.00000000478000.000000000"
    "12.3450000000000-6.78900000000000.012500000000001.00003500000000",
    "81NM15550000.00000000478000.000000000-47.9000000000000.00001100000000-0.0000050000000",
])

# a double stereographic on Bessel in US survey feet, a three-parameter datum, spaced
FEET_FILE = "".join(line + "\n" for line in [
    "00NMDC  Utrecht test (US survey feet)          030000",
    "64NM;     52.15616056      5.38763889"
    "      0.000000001519030.00000000 508530.00000000      0.00000000"
    "      0.99990790",
    "65NM6377397.15500000    299.15281280",
    "49NM36378137.00000000    298.25722356"
    "      0.00000000      0.00000000      0.00000000   -565.41710000"
    "    -50.33190000   -465.55240000      0.00000000",
    "50NM1519030.00000000 508530.00000000"
    "      3.28100000     -1.64000000     -0.02000000      0.99998000",
    "81NM11519030.00000000 508530.00000000   -140.50000000      0.00000200     -0.00000700",
])

# the metre file's vertical adjustment on a geoid model (its name from body column 82)
GEOID_FILE = METRE_FILE.replace(
    "81NM15550000.00000000478000.000000000-47.9000000000000.00001100000000-0.0000050000000",
    "81NM25550000.00000000478000.000000000-0.12000000000000.00001100000000-0.0000050000000"
    "GEOID TEST 2026")

METRE_POINTS = [("A", 50.118, 8.674, 156.41), ("B", 50.103, 8.668, 152.19),
                ("C", 50.105, 8.683, 147.32), ("D", 50.16, 8.61, 301.0)]
FEET_POINTS = [("U1", 52.09, 5.12, 44.1), ("U2", 52.11, 5.2, 47.0), ("U3", 52.2, 5.5, 50.5)]


def geoid_undulation(lat, lon):
    """write_gtx's geoid, linear, so that PROJ's bilinear interpolation is exact."""
    return 47.5 + 0.8 * (lat - 50.0) + 0.3 * (lon - 8.5)


def run(tmp_path, text, points, *extra, name="site.dc", titles="Name,Lat,Lon,h"):
    (tmp_path / name).write_text(text, encoding="latin-1")
    table = titles + "\n" + "".join(",".join(map(str, p)) + "\n" for p in points)
    (tmp_path / "p.csv").write_text(table, encoding="utf-8")
    res = CliRunner().invoke(main, ["apply", str(tmp_path / "p.csv"), "--params",
                                    str(tmp_path / name), "--json", *extra])
    assert res.exit_code == 0, res.output
    data = json.loads(res.stdout)
    return data, np.array([[r["x"], r["y"], r["z"]] for r in data["applied"]])


def reference(text, points, flip=(), geoid=None):
    dc = parse(text)
    return np.array([grid(dc, lat, lon, h, flip, geoid) for _, lat, lon, h in points])


@pytest.mark.parametrize("text, points, unit", [(METRE_FILE, METRE_POINTS, "m"),
                                                (FEET_FILE, FEET_POINTS, "usft")],
                         ids=["utm-metres", "stereographic-us-feet"])
def test_a_hand_written_file_gives_the_independent_readers_grid(tmp_path, text, points, unit):
    data, got = run(tmp_path, text, points)
    assert data["units"] == {"measured": "deg", "reference": unit}
    np.testing.assert_allclose(got, reference(text, points), rtol=0, atol=1e-6)


@pytest.mark.parametrize("name", ["site.dc", "SITE.CAL"])
def test_a_cal_file_is_the_same_format(tmp_path, name):
    _, got = run(tmp_path, METRE_FILE, METRE_POINTS, name=name)
    np.testing.assert_allclose(got, reference(METRE_FILE, METRE_POINTS), rtol=0, atol=1e-6)


@pytest.mark.parametrize("text, points", [(METRE_FILE, METRE_POINTS), (FEET_FILE, FEET_POINTS)])
@pytest.mark.parametrize("convention", ["datum", "horizontal", "vertical"])
def test_each_convention_is_told_from_its_opposite(tmp_path, text, points, convention):
    """The opposite sign (position-vector rotations, a counter-clockwise horizontal
    rotation, slopes of the other sign) misses coordfit's grid by more than 1 mm, while
    the stated one meets it to 1e-6: each sign is pinned."""
    _, got = run(tmp_path, text, points)
    opposite = reference(text, points, flip=(convention,))
    if convention == "datum" and "49NM3" in text:  # no rotation to flip: the same grid
        np.testing.assert_allclose(got, opposite, rtol=0, atol=1e-6)
        return
    assert np.abs(got - opposite).max() > 1e-3
    np.testing.assert_allclose(got, reference(text, points), rtol=0, atol=1e-6)


@pytest.mark.parametrize("text, points, unit", [(METRE_FILE, METRE_POINTS, "m"),
                                                (FEET_FILE, FEET_POINTS, "usft")])
def test_inverse_returns_the_wgs84_points(tmp_path, text, points, unit):
    _, forward = run(tmp_path, text, points)
    rows = [(name, *xyz) for (name, *_), xyz in zip(points, forward.tolist())]
    data, back = run(tmp_path, text, rows, "--inverse", titles="Name,E,N,Elev")
    assert data["units"] == {"measured": unit, "reference": "deg"}
    given = np.array([p[1:] for p in points])
    np.testing.assert_allclose(back[:, :2], given[:, :2], rtol=0, atol=1e-9)
    np.testing.assert_allclose(back[:, 2], given[:, 2], rtol=0, atol=1e-4)


def test_a_geoid_file_needs_its_grid_named_by_the_file(tmp_path):
    (tmp_path / "site.dc").write_text(GEOID_FILE, encoding="latin-1")
    (tmp_path / "p.csv").write_text("Name,Lat,Lon,h\nA,50.118,8.674,156.41\n")
    res = CliRunner().invoke(main, ["apply", str(tmp_path / "p.csv"), "--params",
                                    str(tmp_path / "site.dc")])
    assert res.exit_code == 2
    assert ("site.dc: the file's vertical adjustment is the geoid model 'GEOID TEST 2026': "
            "give its grid (a .ggf, GTX or GeoTIFF file) as the geoid (--geoid GEOID)"
            ) in res.stderr


def test_a_geoid_file_applies_h_minus_n_and_goes_back(tmp_path):
    geoid = write_gtx(tmp_path / "geoid.gtx")
    _, got = run(tmp_path, GEOID_FILE, METRE_POINTS, "--geoid", geoid)
    want = reference(GEOID_FILE, METRE_POINTS, geoid=geoid_undulation)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-6)
    # the elevations are h - N on WGS 84 (not the local datum's height): with N = 0 they
    # would be N higher
    no_geoid = reference(GEOID_FILE, METRE_POINTS, geoid=lambda lat, lon: 0.0)
    undulations = [geoid_undulation(lat, lon) for _, lat, lon, _ in METRE_POINTS]
    np.testing.assert_allclose(no_geoid[:, 2] - got[:, 2], undulations, rtol=0, atol=1e-6)
    rows = [(name, *xyz) for (name, *_), xyz in zip(METRE_POINTS, got.tolist())]
    _, back = run(tmp_path, GEOID_FILE, rows, "--inverse", "--geoid", geoid,
                  titles="Name,E,N,Elev")
    given = np.array([p[1:] for p in METRE_POINTS])
    np.testing.assert_allclose(back[:, :2], given[:, :2], rtol=0, atol=1e-9)
    np.testing.assert_allclose(back[:, 2], given[:, 2], rtol=0, atol=1e-4)


def test_the_records_are_read_as_described():
    dc = read_dc(METRE_FILE, "site.dc")
    assert dc.unit == "m"
    assert dc.names == ("Test system", "UTM zone 32", "Test datum")
    p = dc.projection
    assert (p.proj, p.lat0, p.lon0, p.false_northing, p.false_easting, p.scale) == \
        ("tmerc", 0.0, 9.0, 0.0, 500000.0, 0.9996)
    assert (p.a, p.rf) == (6378137.0, 298.257222101)
    d = dc.datum
    assert d.kind == "seven-parameter" and d.translation == (0.5, -0.3, 0.8)
    np.testing.assert_allclose(np.array(d.rotation_deg) * 3600, [1.2, -0.8, 2.1], atol=1e-9)
    assert d.scale_ppm == 1.5 and d.wgs84 == (6378137.0, 298.257223563)
    h = dc.horizontal
    assert (h.north0, h.east0, h.t_north, h.t_east, h.rotation_deg, h.scale) == \
        (5550000.0, 478000.0, 12.345, -6.789, 0.0125, 1.000035)
    v = dc.vertical
    assert (v.kind, v.constant, v.slope_north, v.slope_east, v.geoid) == \
        ("inclined plane", -47.9, 1.1e-5, -5e-6, "")
    assert read_dc(GEOID_FILE).vertical.geoid == "GEOID TEST 2026"
    assert read_dc(FEET_FILE).unit == "usft"
    assert read_dc(FEET_FILE.replace("030000", "020000")).unit == "ft"


def test_the_calibration_points_are_read_by_name():
    text = (METRE_FILE + "66NM" + f"{'GCP 1':16s}" + f"{50.1:16.9f}{8.7:16.9f}{150.0:16.4f}\n"
            + "69NM" + f"{'GCP 1':16s}" + f"{5551234.5:16.4f}{478123.25:16.4f}{102.5:16.4f}\n"
            + "69NM" + f"{'GCP 2':16s}" + f"{5551000.0:16.4f}{478000.0:16.4f}{101.0:16.4f}\n")
    points = {p.name: p for p in read_dc(text).points}
    assert points["GCP 1"].geographic == (50.1, 8.7, 150.0)
    assert points["GCP 1"].grid == (5551234.5, 478123.25, 102.5)
    assert points["GCP 2"].geographic is None and points["GCP 2"].grid == (5551000.0, 478000.0,
                                                                            101.0)


def test_a_feet_file_refuses_a_grid_table_titled_in_metres(tmp_path):
    (tmp_path / "site.dc").write_text(FEET_FILE, encoding="latin-1")
    (tmp_path / "g.csv").write_text("Name,E [m],N [m],Elev [m]\nU1,508000,1519000,100\n")
    res = CliRunner().invoke(main, ["apply", str(tmp_path / "g.csv"), "--params",
                                    str(tmp_path / "site.dc"), "--inverse"])
    assert res.exit_code == 2
    assert ("g.csv, row 1: the coordinate columns are titled in m, but the table's unit is "
            "set to usft") in res.stderr


def test_the_transform_object_inverts():
    t = DcTransform(read_dc(METRE_FILE))
    lat_lon_h = np.array([p[1:] for p in METRE_POINTS])
    there = t.apply(lat_lon_h)
    np.testing.assert_allclose(t.inverse().apply(there), lat_lon_h, rtol=0, atol=1e-8)
    assert t.inverse().units == {"measured": "m", "reference": "deg"}
    with pytest.raises(InputError, match="geoid model 'GEOID TEST 2026'"):
        DcTransform(read_dc(GEOID_FILE))


@pytest.mark.parametrize("inverse", [False, True])
def test_cf_transform_params_takes_the_files_path_with_the_same_numbers(tmp_path, inverse):
    from coordfit.excel_addin.frontends import udf_core

    geoid = write_gtx(tmp_path / "geoid.gtx")
    _, forward = run(tmp_path, GEOID_FILE, METRE_POINTS, "--geoid", geoid)
    if inverse:
        rows = [(name, *xyz) for (name, *_), xyz in zip(METRE_POINTS, forward.tolist())]
        _, want = run(tmp_path, GEOID_FILE, rows, "--inverse", "--geoid", geoid,
                      titles="Name,E,N,Elev")
        cells = [["Name", "E", "N", "Elev"], *map(list, rows)]
    else:
        rows, want = METRE_POINTS, forward
        cells = [["Name", "Lat", "Lon", "h"], *map(list, METRE_POINTS)]
    got = udf_core.transform_with_params(cells, [[str(tmp_path / "site.dc")]], inverse, geoid)
    assert got[0] == ["Name", "X", "Y", "Z"]
    assert [r[0] for r in got[1:]] == [r[0] for r in rows]
    np.testing.assert_array_equal(np.array([r[1:] for r in got[1:]], dtype=float), want)


def test_cf_transform_params_says_what_a_geoid_file_lacks(tmp_path):
    from coordfit.excel_addin.frontends import udf_core

    (tmp_path / "site.dc").write_text(GEOID_FILE, encoding="latin-1")
    with pytest.raises(udf_core.ExcelFunctionError) as caught:
        udf_core.transform_with_params([["Name", "Lat", "Lon", "h"], ["A", 50.1, 8.7, 150.0]],
                                       str(tmp_path / "site.dc"))
    assert str(caught.value) == (
        "coordfit error: site.dc: the file's vertical adjustment is the geoid model "
        "'GEOID TEST 2026': give its grid (a .ggf, GTX or GeoTIFF file) as the geoid "
        "(argument geoid)")
