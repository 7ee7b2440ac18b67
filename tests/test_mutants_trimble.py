"""The details of the Trimble .dc/.cal reader and writer that the mutation run showed
untested: the written records character by character (from the record descriptions),
the fields' widths, the header's unit flag, the use letters, the reading order of a
point's records, what PROJ cannot carry, where grid points land, and the written
calibration's origin, names, datum refusal and vertical plane."""
import json

import numpy as np
import pyproj
import pytest
from click.testing import CliRunner
from test_trimble_dc import METRE_FILE
from test_trimble_export import GNSS, GRID, coordfit_grid, independent_grid, site_json
from trimble_reference import parse

from coordfit.engine.errors import InputError
from coordfit.engine.pointfile import read_points
from coordfit.engine.points import PointSet
from coordfit.engine.site import fit_site
from coordfit.engine.site.trimble import (
    DcDatum,
    DcFile,
    DcHorizontal,
    DcPoint,
    DcProjection,
    DcTransform,
    DcVertical,
    dc_text,
    fields,
    read_dc,
    read_dc_file,
)
from coordfit.engine.site.trimble_export import _offset, _sample, calibration_text
from coordfit.excel_addin.frontends.cli import main

METRE = 6378137.0 * np.pi / 180.0  # metres per degree of latitude in _sample's reckoning


# ---------------------------------------------------------------------- writing records
def test_the_written_records_character_by_character():
    dc = DcFile(unit="usft",
                projection=DcProjection("double stereographic", "sterea", 52.5, 5.25, 1000.0,
                                        2000.0, 0.9999, 6377397.155, 299.1528128),
                datum=DcDatum("seven-parameter", (6378137.0, 298.257223563), (0.1, -0.2, 0.3),
                              (1.0, -2.0, 3.0), 4.5),
                horizontal=DcHorizontal(10.0, 20.0, 0.5, -0.25, -0.125, 1.5),
                vertical=DcVertical("geoid model", 30.0, 40.0, -1.0, 0.001, -0.002, "G 1"),
                names=("System", "Zone", "Datum"),
                points=[DcPoint("P1", (52.0, 5.0, 10.0), (100.0, 200.0, 3.0), "V"),
                        DcPoint("P2", None, (1.0, 2.0, 3.0), "H")])
    f = "{:16.14f}".format
    want = [
        "00NMDCSystem" + " " * 26 + "030000",
        "C8NMSystem" + " " * 26 + "Zone" + " " * 28 + "Datum",
        "64NM;" + "52.5000000000000" + "5.25000000000000" + f(0) + "1000.00000000000"
        + "2000.00000000000" + f(0) + "0.99990000000000",
        "65NM" + "6377397.15500000" + "299.152812800000",
        "49NM2" + "6378137.00000000" + "298.257223563000" + "0.10000000000000"
        + "-0.2000000000000" + "0.30000000000000" + "1.00000000000000" + "-2.0000000000000"
        + "3.00000000000000" + "4.50000000000000",
        "50NM" + "10.0000000000000" + "20.0000000000000" + "0.50000000000000"
        + "-0.2500000000000" + "-0.1250000000000" + "1.50000000000000",
        "81NM2" + "30.0000000000000" + "40.0000000000000" + "-1.0000000000000"
        + "0.00100000000000" + "-0.0020000000000" + "G 1",
        "66NMP1" + " " * 14 + "52.0000000000000" + "5.00000000000000" + "10.0000000000000",
        "69NMP1" + " " * 14 + "100.000000000000" + "200.000000000000" + "3.00000000000000V",
        "69NMP2" + " " * 14 + "1.00000000000000" + "2.00000000000000" + "3.00000000000000H",
    ]
    assert dc_text(dc).split("\n") == [*want, ""]
    back = read_dc(dc_text(dc))
    assert (back.unit, back.names, back.projection, back.datum, back.horizontal, back.vertical,
            back.points) == (dc.unit, dc.names, dc.projection, dc.datum, dc.horizontal,
                             dc.vertical, dc.points)


@pytest.mark.parametrize("value, text", [
    (5538630.703123456, "5538630.70312346"), (-0.5, "-0.5000000000000"),
    (12345678901234.5, "12345678901234.5"), (123456789012345.0, " 123456789012345"),
    (0.000011, "0.00001100000000")])
def test_a_field_holds_as_many_decimals_as_fit(value, text):
    assert fields(value) == text and len(text) == 16


@pytest.mark.parametrize("value", [1e16, -1e15, float("nan"), float("inf")])
def test_a_number_no_field_holds_is_refused(value):
    with pytest.raises(InputError) as caught:
        fields(1.0, value)
    assert str(caught.value) == (f"the value {value!r} does not fit a 16-character field of a "
                                 ".dc/.cal file")


# ---------------------------------------------------------------------- reading records
@pytest.mark.parametrize("header, unit", [
    ("00NMDC  Job 2026", "m"),          # no flags: the metre
    ("00NMDC  Job 2026 030000   ", "usft"),  # trailing blanks after the flags
    ("00NMDC020000", "ft"), ("00NMDC", "m")])
def test_the_header_gives_the_unit(header, unit):
    assert read_dc(METRE_FILE.replace(METRE_FILE.splitlines()[0], header)).unit == unit


def test_a_point_s_records_in_either_order_and_its_use():
    def point(kind, name, a, b, c, use=""):
        return f"{kind}NM{name:16s}{a:16.6f}{b:16.6f}{c:16.6f}{use}\n"

    text = (METRE_FILE + "\n" + point("69", "Q", 5550000.0, 478000.0, 100.0, "h")
            + point("66", "Q", 50.1, 8.7, 150.0) + "\n" + point("69", "R", 1.0, 2.0, 3.0)
            + point("66", "S", 50.2, 8.8, 151.0) + point("69", "Ü", 1.0, 2.0, 3.0, "N"))
    points = {p.name: p for p in read_dc(text).points}
    assert points["Q"] == DcPoint("Q", (50.1, 8.7, 150.0), (5550000.0, 478000.0, 100.0), "H")
    assert points["R"] == DcPoint("R", None, (1.0, 2.0, 3.0), "Y")
    assert points["S"] == DcPoint("S", (50.2, 8.8, 151.0), None, "Y")
    assert points["Ü"].use == "N"


def test_a_use_letter_other_than_y_n_h_v_is_refused():
    text = METRE_FILE + f"69NM{'Q':16s}{1.0:16.6f}{2.0:16.6f}{3.0:16.6f}X\n"
    with pytest.raises(InputError) as caught:
        read_dc(text, "f.dc")
    assert str(caught.value) == (
        "f.dc, row 8: record 69 (calibration point (grid)) gives the point the use 'X' after "
        "its numbers: it must be Y (both adjustments), N (a check point), H (horizontal only) "
        "or V (vertical only)")


@pytest.mark.parametrize("cell, k", [("             inf", 2), ("             nan", 3)])
def test_a_field_that_is_not_finite_is_refused(cell, k):
    line = next(line for line in METRE_FILE.splitlines() if line.startswith("50"))
    bad = line[:4 + 16 * (k - 1)] + cell + line[4 + 16 * k:]
    with pytest.raises(InputError) as caught:
        read_dc(METRE_FILE.replace(line, bad))
    assert str(caught.value) == (
        f"row 6: record 50 (horizontal adjustment) field {k} is {cell.strip()!r}, not a finite "
        "number: export the file again from the field software")


def test_a_latin_1_file_is_read_and_a_folder_is_refused(tmp_path):
    (tmp_path / "s.dc").write_bytes(
        (METRE_FILE + f"66NM{'Höhe':16s}{50.1:16.6f}{8.7:16.6f}{1.0:16.6f}\n").encode("latin-1"))
    assert [p.name for p in read_dc_file(tmp_path / "s.dc").points] == ["Höhe"]
    (tmp_path / "d.dc").mkdir()
    with pytest.raises(InputError) as caught:
        read_dc_file(tmp_path / "d.dc")
    assert str(caught.value) == f"{tmp_path / 'd.dc'}: cannot read the file: Is a directory"


def test_a_blank_line_does_not_end_the_file():
    lines = METRE_FILE.splitlines()
    dc = read_dc("\n".join([lines[0], "", *lines[1:]]))
    assert dc.horizontal is not None and dc.vertical is not None


# ---------------------------------------------------------------------- applying
def test_points_proj_cannot_carry_are_refused_not_crashed(tmp_path):
    (tmp_path / "site.dc").write_text(METRE_FILE, encoding="latin-1")
    runner = CliRunner()
    for rows, extra in (("Name,Lat,Lon,h\nA,0.0,99.0,0\n", []),
                        ("Name,E,N,Elev\nA,1e12,5e6,0\n", ["--inverse"])):
        (tmp_path / "p.csv").write_text(rows)
        res = runner.invoke(main, ["apply", str(tmp_path / "p.csv"), "--params",
                                   str(tmp_path / "site.dc"), *extra])
        assert res.exit_code == 2, res.output
        assert res.stderr == ("coordfit: error: p.csv: point 1 transforms to a coordinate "
                              "that is not a finite number: check the parameters (scale, "
                              "matrix) and the coordinates\n")


def test_grid_points_in_degree_range_that_land_off_the_site_are_refused():
    """Untitled grid points whose x, y look like latitude, longitude go back through the
    file: off the calibration points' site they are refused; points of the site are not."""
    dc = read_dc(calibration_text(site_json()))
    t = DcTransform(dc)
    degrees = PointSet.from_array([[50.1, 8.7, 100.0]], names=["A"], label="g.csv")
    with pytest.raises(InputError, match="the points look like latitude and longitude"):
        t.given_points(degrees, inverse=True)
    grid = t.apply([[50.11, 8.675, 150.0]])
    on_site = PointSet.from_array(grid, names=["A"], label="g.csv")
    assert t.given_points(on_site, inverse=True) is on_site
    assert t.given_points(degrees) is degrees  # forward by default


def test_the_transform_without_calibration_points_has_no_area():
    t = DcTransform(read_dc(METRE_FILE))
    assert t.area is None
    far = PointSet.from_array([[10.0, 20.0, 0.0]], names=["A"])
    assert t.given_points(far, inverse=True) is far


# ---------------------------------------------------------------------- writing a calibration
def test_a_datum_change_inside_the_calibration_is_refused_naming_proj_s_steps():
    data = site_json("EPSG:31467")  # ETRS89 GNSS points on a DHDN grid: a Helmert
    with pytest.raises(InputError) as caught:
        calibration_text(data)
    assert str(caught.value) == (
        "the calibration carries the GNSS points to the projection's datum through PROJ's "
        "steps (unitconvert, cart, helmert, cart, unitconvert), which coordfit does not write "
        "as a .dc/.cal datum record: fit the calibration with a measured CRS on the "
        "projection's datum (the GNSS points in it), or with the local projection")


@pytest.mark.parametrize("projection, zone", [("EPSG:25832", "ETRS89 / UTM zone 32N"),
                                              ("local", None)])
def test_the_names_origin_and_datum_written(projection, zone):
    data = site_json(projection)
    dc = read_dc(calibration_text(data))
    local = "local TM " + data["projection_name"].rsplit(" at ", 1)[-1]
    assert dc.names == ("coordfit site calibration", zone or local, "ETRS89")
    assert len(local) <= 32
    p = dc.projection
    assert dc.datum == DcDatum("three-parameter", (p.a, p.rf), (0.0, 0.0, 0.0),
                               (0.0, 0.0, 0.0), 0.0)
    # the horizontal adjustment turns about the projected centre of the site
    area = data["calibration_area"]
    e0, n0 = pyproj.Proj(proj=p.proj, lat_0=p.lat0, lon_0=p.lon0, k_0=p.scale,
                         x_0=p.false_easting, y_0=p.false_northing, a=p.a,
                         rf=p.rf)(area["lon"], area["lat"])
    assert (dc.horizontal.north0, dc.horizontal.east0) == (pytest.approx(n0, abs=1e-6),
                                                           pytest.approx(e0, abs=1e-6))
    # and the plane about the grid point of that centre
    grid = coordfit_grid(data, [[area["lat"], area["lon"], 0.0]])[0]
    assert (dc.vertical.north0, dc.vertical.east0) == (pytest.approx(grid[1], abs=1e-6),
                                                       pytest.approx(grid[0], abs=1e-6))


def test_a_longitude_first_calibration_is_written_and_reproduced():
    gnss, grid = read_points(GNSS), read_points(GRID)
    measured = PointSet.from_array(gnss.coords[:, [1, 0, 2]], names=gnss.names)
    data = json.loads(json.dumps(fit_site(measured, grid, crs="OGC:CRS84h",
                                          projection="local").to_dict()))
    text = calibration_text(data)
    lat_lon_h = gnss.coords
    np.testing.assert_allclose(independent_grid(text, lat_lon_h),
                               coordfit_grid(data, lat_lon_h[:, [1, 0, 2]]), rtol=0, atol=1e-4)


def test_without_a_vertical_adjustment_the_plane_is_zero_and_shift_has_no_slopes():
    none = parse(calibration_text(site_json(vertical="none")))["vertical"]
    assert none[0] == "1" and none[3:6] == (0.0, 0.0, 0.0)
    shift = read_dc(calibration_text(data := site_json(vertical="shift"))).vertical
    assert (shift.slope_north, shift.slope_east) == (0.0, 0.0)
    assert shift.constant == pytest.approx(data["vertical"]["dh"], abs=1e-9)


def test_a_geoid_path_is_written_as_its_file_name():
    """Record 81 names the geoid model by the grid's file name, never a folder of this
    machine (either kind of separator)."""
    from coordfit.engine.site.pipeline import StoredPipeline
    from coordfit.engine.site.trimble_export import _vertical

    data = site_json()
    stored = StoredPipeline.from_dict(data)
    centre = stored.apply([[50.1, 8.67, 0.0]])[0]
    for given, name in (("/grids/de/geoid 2016.gtx", "geoid 2016.gtx"),
                        ("C:\\grids\\geoid.tif", "geoid.tif"), ("egm96_15.gtx", "egm96_15.gtx")):
        v = _vertical({**data, "geoid": given}, stored, centre, 1000.0, "")
        assert (v.kind, v.geoid) == ("geoid model", name)
    assert _vertical(data, stored, centre, 1000.0, "").kind == "inclined plane"


def test_a_point_without_a_use_is_written_with_y_and_a_refusal_has_no_source_unless_given():
    data = site_json()
    for p in data["calibration_points"]:
        del p["use"]
    assert {p.use for p in read_dc(calibration_text(data)).points} == {"Y"}
    with pytest.raises(InputError) as caught:
        calibration_text({"model": "rigid"})
    assert str(caught.value).startswith("a Trimble coordinate-system file holds")


def test_the_sample_covers_the_larger_of_5_km_and_the_site_plus_20_percent():
    for radius, half in ((100.0, 2500.0), (5000.0, 6000.0)):
        lat, lon = _sample(50.0, 8.0, radius)
        assert lat.shape == lon.shape == (41 * 41,)
        assert (lat.min() - 50.0) * METRE == pytest.approx(-half, rel=1e-12)
        assert (lat.max() - 50.0) * METRE == pytest.approx(half, rel=1e-12)
        span = (lon - 8.0) * METRE * np.cos(np.radians(50.0))
        assert (span.min(), span.max()) == (pytest.approx(-half, rel=1e-12),
                                            pytest.approx(half, rel=1e-12))


def test_the_offset_is_proj_s_vertoffset():
    """EPSG 1046 on a non-GRS 80 ellipsoid, 20 km out with slopes of 20": PROJ's own
    vertoffset to 1e-9 m."""
    v = {"dh": -3.5, "slope_lat_arcsec": 20.0, "slope_lon_arcsec": -15.0, "origin_lat": 47.0,
         "origin_lon": 11.0}
    a, rf = 6377397.155, 299.1528128
    step = pyproj.Transformer.from_pipeline(
        "+proj=pipeline +step +proj=unitconvert +xy_in=deg +xy_out=rad +step +proj=vertoffset "
        f"+lat_0=47 +lon_0=11 +dh=-3.5 +slope_lat=20 +slope_lon=-15 +a={a} +rf={rf}")
    lat, lon = np.array([47.18, 46.83]), np.array([11.25, 10.74])
    want = step.transform(lon, lat, np.zeros(2))[2]
    np.testing.assert_allclose(_offset(v, (a, rf), lat, lon), want, rtol=0, atol=1e-9)


def test_the_plane_meets_coordfit_over_a_large_steep_site_or_is_refused():
    """The tolerance is 0.1 mm: on the example site the plane misses by micrometres
    (checked against the independent reader in test_trimble_export); a JSON whose slopes
    are scaled up 1000 times (and its pipeline with them) is refused."""
    data = site_json()
    v = data["vertical"]
    worst = []
    for scale in (1.0, 1000.0):
        edited = json.loads(json.dumps(data))
        ev = edited["vertical"]
        for key in ("slope_lat_arcsec", "slope_lon_arcsec", "slope_n_ppm", "slope_e_ppm"):
            ev[key] = v[key] * scale
        edited["parameters"].update({k: ev[k] for k in ("slope_lat_arcsec", "slope_lon_arcsec",
                                                         "slope_n_ppm", "slope_e_ppm")})
        edited["proj_string"] = data["proj_string"].replace(
            f"+slope_lat={v['slope_lat_arcsec']!r}", f"+slope_lat={ev['slope_lat_arcsec']!r}"
        ).replace(f"+slope_lon={v['slope_lon_arcsec']!r}",
                  f"+slope_lon={ev['slope_lon_arcsec']!r}")
        try:
            text = calibration_text(edited)
        except InputError as exc:
            worst.append(str(exc))
            continue
        pts = np.array([[p["lat"], p["lon"], p["h"]] for p in edited["calibration_points"]])
        worst.append(float(np.abs(independent_grid(text, pts) - coordfit_grid(edited, pts))
                           .max()))
    assert worst[0] < 1e-5
    assert isinstance(worst[1], str) and worst[1].startswith(
        "no inclined plane on the grid gives the calibration's elevations to 0.1 mm over the "
        "site (it misses them by up to ")
