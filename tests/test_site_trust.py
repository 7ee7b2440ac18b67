"""Site calibrations that once gave a silent wrong answer, an internal error or a
misleading message: each runs the command line on files (inputs hashed, no traceback)
or the engine, against values computed here with PROJ."""
from __future__ import annotations

import json

import numpy as np
import pyproj
import pytest
from test_bad_input_corpus import run_case

from coordfit.engine.errors import GeometryError
from coordfit.engine.points import PointSet
from coordfit.engine.site import fit_site

UTM = pyproj.Transformer.from_crs("EPSG:4937", "EPSG:25832")
TILT_PPM = 17.5


def _table(header, names, coords):
    return header + "\n" + "".join(
        f"{n}," + ",".join(repr(float(c)) for c in row) + "\n" for n, row in zip(names, coords))


def _files(lat, lon, *, tilt=TILT_PPM, use=None, h=100.0):
    """GNSS and grid tables of points at ``lat``, ``lon``: the grid is UTM 32 with the
    heights on a plane tilted by ``tilt`` ppm north and east; ``use`` adds a Use
    column to the GNSS table."""
    lat, lon = np.asarray(lat, dtype=float), np.asarray(lon, dtype=float)
    hh = np.full(len(lat), h)
    e, n, _ = UTM.transform(lat, lon, hh)
    z = hh - 40.0 + tilt * 1e-6 * ((n - n.mean()) + (e - e.mean()))
    names = [f"P{k}" for k in range(len(lat))]
    gnss = _table("Name,Lat,Lon,h", names, np.column_stack([lat, lon, hh]))
    if use is not None:
        lines = gnss.splitlines()
        gnss = "\n".join([lines[0] + ",Use"] + [f"{line},{u}" for line, u
                                                 in zip(lines[1:], use)]) + "\n"
    grid = _table("Name,E,N,H", names, np.column_stack([e, n, z]))
    return {"gnss.csv": gnss, "grid.csv": grid}


SITE = ["fit", "{d}/gnss.csv", "{d}/grid.csv", "--model", "site", "--measured-crs", "EPSG:4937",
        "--projection", "EPSG:25832"]
T = np.linspace(-0.01, 0.01, 8)


@pytest.mark.parametrize("case, lat, lon, across", [
    ("one-meridian", 50 + T, np.full(8, 8.0), "0 m across it"),
    ("one-parallel", np.full(8, 50.0), 8 + T, "0 m across it"),
    ("straight-line-in-lat-lon", 50 + T, 8 + T, "0.123 m across it"),
    ("within-2-m-of-a-line", 50 + T, 8 + np.array([0, 1, 0, -1, 0, 1, 0, 0]) * 1e-5,
     "1.45 m across it"),
])
def test_a_plane_through_points_on_one_line_is_refused(tmp_path, case, lat, lon, across):
    code, out, err = run_case(tmp_path, _files(lat, lon), SITE + ["--max-slope-ppm", "10"])
    assert code == 3, err
    assert ("setting vertical is plane, but the 8 common points lie on or near one line in "
            f"plan ({across}") in err
    assert ("so the inclined plane's slope across that line is not determined; add points "
            "off the line, or use vertical = shift (--vertical shift)") in err
    assert "PASS" not in out


def test_the_same_points_fit_a_shift():
    lat, lon = 50 + T, np.full(8, 8.0)
    e, n, _ = UTM.transform(lat, lon, np.full(8, 100.0))
    gnss = PointSet.from_array(np.column_stack([lat, lon, np.full(8, 100.0)]),
                               names=[f"P{k}" for k in range(8)])
    grid = PointSet.from_array(np.column_stack([e, n, np.full(8, 60.0)]), names=gnss.names)
    r = fit_site(gnss, grid, crs="EPSG:4937", projection="EPSG:25832", vertical="shift")
    assert r.vertical_fit.values["dh"] == pytest.approx(-40.0, abs=1e-9)


def test_a_corridor_keeps_its_plane_with_a_warning_and_honest_deviations():
    """A 2.2 km corridor 15 m wide: the plane is determined, poorly across; its
    standard deviations are those of the linear least squares written here."""
    rng = np.random.default_rng(5)
    lat = 50 + T
    lon = 8.0 + rng.uniform(-1e-4, 1e-4, 8)
    h = np.full(8, 100.0)
    e, n, _ = UTM.transform(lat, lon, h)
    noise = rng.normal(0, 0.006, 8)
    z = h - 40.0 + 5e-6 * (n - n.mean()) + noise
    gnss = PointSet.from_array(np.column_stack([lat, lon, h]), names=[f"P{k}" for k in range(8)])
    grid = PointSet.from_array(np.column_stack([e, n, z]), names=gnss.names)
    r = fit_site(gnss, grid, crs="EPSG:4937", projection="EPSG:25832", vertical="plane")
    assert any("lie nearly on one line in plan" in w for w in r.warnings)
    v = r.vertical_fit
    # the reference: the same lever arms, a plain least squares in numpy
    g = v.origin
    rho, nu = g.radii
    u = rho * np.radians(lat - g.lat0)
    w = nu * np.radians(lon - g.lon0) * np.cos(np.radians(lat))
    A = np.column_stack([np.ones(8), u, w])
    x, *_ = np.linalg.lstsq(A, z - h, rcond=None)
    res = (z - h) - A @ x
    s0 = np.sqrt(res @ res / 5)
    sd = s0 * np.sqrt(np.diag(np.linalg.inv(A.T @ A)))
    assert v.values["slope_e_ppm"] == pytest.approx(x[2] * 1e6, rel=1e-6)
    assert v.std["slope_e_ppm"] == pytest.approx(sd[2] * 1e6, rel=1e-6)
    assert v.std["slope_n_ppm"] == pytest.approx(sd[1] * 1e6, rel=1e-6)
    # and in arc-seconds, each slope's own (latitude: north, longitude: east)
    arcsec = 180.0 / np.pi * 3600.0
    assert v.std["slope_lat_arcsec"] == pytest.approx(sd[1] * arcsec, rel=1e-6)
    assert v.std["slope_lon_arcsec"] == pytest.approx(sd[2] * arcsec, rel=1e-6)
    assert v.values["slope_lon_arcsec"] == pytest.approx(x[2] * arcsec, rel=1e-6)
    assert v.std["slope_e_ppm"] > 10 * v.std["slope_n_ppm"] > 0


def test_snooping_keeps_the_only_point_off_the_line():
    """Five points on a line and one off it with a blunder: removing that one would
    leave a line, so it is not eliminated (and nothing fails)."""
    lat = np.r_[50 + np.linspace(-0.01, 0.01, 5), 50.0]
    lon = np.r_[np.full(5, 8.0), 8.01]
    h = np.full(6, 100.0)
    e, n, _ = UTM.transform(lat, lon, h)
    z = h - 40.0
    z[5] += 0.5
    gnss = PointSet.from_array(np.column_stack([lat, lon, h]), names=[f"P{k}" for k in range(6)])
    grid = PointSet.from_array(np.column_stack([e, n, z]), names=gnss.names)
    r = fit_site(gnss, grid, crs="EPSG:4937", projection="EPSG:25832", vertical="plane")
    assert r.vertical_fit.dof == 3
    assert np.isfinite(r.vertical_fit.std["slope_e_ppm"])


def test_the_plane_geometry_is_refused_by_the_engine_too():
    lat, lon = np.full(8, 50.0), 8 + T
    h = np.full(8, 100.0)
    e, n, _ = UTM.transform(lat, lon, h)
    gnss = PointSet.from_array(np.column_stack([lat, lon, h]), names=[f"P{k}" for k in range(8)])
    grid = PointSet.from_array(np.column_stack([e, n, h]), names=gnss.names)
    with pytest.raises(GeometryError) as info:
        fit_site(gnss, grid, crs="EPSG:4937", projection="EPSG:25832", vertical="plane")
    assert info.value.hint == (("vertical", "shift"),)


def _json(tmp_path, files, args):
    code, out, err = run_case(tmp_path, files, args + ["--json"])
    assert code == 0, err
    return json.loads(out)


def _site_cells(name, header):
    from coordfit import engine

    from helpers import EXAMPLES

    ps = engine.read_points(EXAMPLES / name)
    return [header] + [[n, *map(float, c)] for n, c in zip(ps.names, ps.coords)]


def _site_fit_table():
    from coordfit.excel_addin.frontends import udf_core

    settings = [["model", "site"], ["measured_crs", "EPSG:4937"], ["projection", "EPSG:25832"]]
    return udf_core.fit_table(_site_cells("site_gnss.csv", ["Name", "Lat", "Lon", "h"]),
                              _site_cells("site_grid.csv", ["Name", "E", "N", "H"]),
                              settings=settings)


def _edited(table, key, edit):
    return [[r[0], edit(r[1]), *r[2:]] if r[0] == key else list(r) for r in table]


@pytest.mark.parametrize("case, edit", [
    ("dh-in-the-pipeline", lambda t: _edited(t, "proj_string", lambda p: p.replace(
        "+dh=-47.9", "+dh=-46.9"))),
    ("slope-in-the-pipeline", lambda t: _edited(t, "proj_string", lambda p: p.replace(
        "+slope_lat=2.3", "+slope_lat=3.3"))),
    ("translation-in-the-pipeline", lambda t: _edited(t, "proj_string", lambda p: p.replace(
        "+x=-472983.9", "+x=-472980.9"))),
    ("slope-row", lambda t: _edited(t, "slope_lon_arcsec", lambda v: v + 1.0)),
])
def test_cf_transform_params_refuses_an_edited_site_table(case, edit):
    from coordfit.excel_addin.frontends import udf_core

    table = edit(_site_fit_table())
    assert table != _site_fit_table()
    pts = _site_cells("site_gnss.csv", ["Name", "Lat", "Lon", "h"])
    with pytest.raises(udf_core.ExcelFunctionError) as err:
        udf_core.transform_with_params(pts, table)
    assert str(err.value) == (
        "coordfit error: params_table range: the parameter table's proj_string disagrees with "
        "its tx, ty, scale, angle_deg, dh and slope rows: use the table a coordfit fit "
        "returned, unedited")


def test_cf_transform_params_with_the_whole_site_table_gives_the_cli_points(tmp_path):
    from coordfit.excel_addin.frontends import udf_core

    from helpers import EXAMPLES

    table = _site_fit_table()
    pts = _site_cells("site_gnss.csv", ["Name", "Lat", "Lon", "h"])
    rows = udf_core.transform_with_params(pts, table)
    files = {"gnss.csv": (EXAMPLES / "site_gnss.csv").read_text(),
             "grid.csv": (EXAMPLES / "site_grid.csv").read_text()}
    d = _json(tmp_path, files, ["fit", "{d}/gnss.csv", "{d}/grid.csv", "--model", "site",
                                "--measured-crs", "EPSG:4937", "--projection", "EPSG:25832"])
    tr = pyproj.Transformer.from_pipeline(d["proj_string"])
    lat, lon, h = np.array([r[1:4] for r in pts[1:]], dtype=float).T
    want = np.column_stack(tr.transform(lat, lon, h))
    np.testing.assert_allclose(np.array([r[1:4] for r in rows[1:]], dtype=float), want,
                               rtol=0, atol=1e-6)


def _gtx(value=47.5, lat0=50.0, lon0=8.5, rows=5, cols=5, step=0.1):
    """A GTX geoid grid over the example site (40-byte big-endian header, float32 rows
    from the south) with a geoid height of ``value`` everywhere."""
    import struct

    head = struct.pack(">4d2i", lat0, lon0, step, step, rows, cols)
    return head + np.full((rows, cols), value, dtype=">f4").tobytes()


def _example_site_files():
    from helpers import EXAMPLES

    return {"gnss.csv": (EXAMPLES / "site_gnss.csv").read_text(),
            "grid.csv": (EXAMPLES / "site_grid.csv").read_text()}


SITE_GEOID = ["fit", "{d}/gnss.csv", "{d}/grid.csv", "--model", "site", "--measured-crs",
              "EPSG:4937", "--projection", "EPSG:25832", "--geoid"]


@pytest.mark.parametrize("target, message", [
    ("{d}", "this is a folder, not a grid file; give a geoid grid PROJ reads (GTX or GeoTIFF) "
     "(--geoid GEOID)"),
    ("/dev/zero", "this is not a regular file (a device or pipe); give a geoid grid PROJ reads"),
    ("{d}/nowhere/g.gtx", "no such file; give a geoid grid PROJ reads"),
])
def test_a_geoid_that_is_not_a_file_is_called_what_it_is(tmp_path, target, message):
    code, _, err = run_case(tmp_path, _example_site_files(), SITE_GEOID + [target])
    assert code == 2
    assert f"setting geoid is '{target.format(d=tmp_path)}': {message}" in err


def test_a_geoid_pipe_is_not_read(tmp_path):
    import os

    os.mkfifo(tmp_path / "pipe.gtx")
    code, _, err = run_case(tmp_path, _example_site_files(), SITE_GEOID + ["{d}/pipe.gtx"])
    assert code == 2 and "this is not a regular file (a device or pipe)" in err


def _damaged_tiff(kind):
    import struct

    if kind == "unsorted-tags":
        return b"II*\x00" + struct.pack("<I", 8) + b"\x05\x00" + b"\xff" * 200
    entries = [(256, 3, 1, 4), (257, 3, 1, 4), (273, 4, 1, 9999)]
    ifd = struct.pack("<H", len(entries)) + b"".join(struct.pack("<HHII", *e) for e in entries)
    return b"II*\x00" + struct.pack("<I", 8) + ifd + struct.pack("<I", 0)


@pytest.mark.parametrize("kind", ["unsorted-tags", "no-strip-sizes"])
def test_a_damaged_geotiff_leaves_only_coordfits_message_on_stderr(tmp_path, kind):
    """libtiff writes to the process's stderr itself, so this runs a real process."""
    import os
    import subprocess
    import sys

    for name, text in _example_site_files().items():
        (tmp_path / name).write_text(text)
    (tmp_path / "bad.tif").write_bytes(_damaged_tiff(kind))
    argv = [a.format(d=tmp_path) for a in SITE_GEOID + ["{d}/bad.tif"]]
    env = {k: v for k, v in os.environ.items() if k != "COORDFIT_DEBUG"}
    run = subprocess.run([sys.executable, "-m", "coordfit", *argv], capture_output=True,
                         text=True, env=env, timeout=60)
    assert run.returncode == 2
    assert run.stderr == (f"coordfit: error: setting geoid is '{tmp_path}/bad.tif': PROJ "
                          "cannot read it as a geoid grid; give a GTX or GeoTIFF grid file "
                          "(--geoid GEOID)\n")
    debug = subprocess.run([sys.executable, "-m", "coordfit", *argv], capture_output=True,
                           text=True, env={**env, "COORDFIT_DEBUG": "1"}, timeout=60)
    assert "TIFF" in debug.stderr  # the library's own lines, for a developer


def test_the_geoid_checksum_is_recorded_and_a_changed_grid_refused(tmp_path, proj_search):
    import hashlib

    files = {**_example_site_files(), "geoid.gtx": _gtx(47.5)}
    d = _json(tmp_path, files, SITE_GEOID + ["{d}/geoid.gtx"])
    proj_search(tmp_path)  # where the calibration is applied, PROJ finds the grid by name
    assert d["geoid_sha256"] == hashlib.sha256(_gtx(47.5)).hexdigest()
    (tmp_path / "site.json").write_text(json.dumps(d))
    apply = ["apply", "{d}/gnss.csv", "--params", "{d}/site.json", "--json"]
    code, out, err = run_case(tmp_path, {}, apply, inputs=["gnss.csv", "site.json"])
    assert code == 0, err
    before = np.array([[r["x"], r["y"], r["z"]] for r in json.loads(out)["applied"]])
    # the same name, other contents: 37.5 m off if it were used
    (tmp_path / "geoid.gtx").write_bytes(_gtx(10.0))
    code, _, err = run_case(tmp_path, {}, apply, inputs=["gnss.csv", "site.json", "geoid.gtx"])
    assert code == 2
    assert (f"the geoid grid geoid.gtx ({tmp_path}/geoid.gtx) is not the one the calibration "
            "was fitted with: its SHA-256 is ") in err
    assert "use the grid the calibration was fitted with, or fit it again" in err
    # the original back: applied as before
    (tmp_path / "geoid.gtx").write_bytes(_gtx(47.5))
    code, out, err = run_case(tmp_path, {}, apply, inputs=["gnss.csv", "site.json"])
    assert code == 0, err
    again = np.array([[r["x"], r["y"], r["z"]] for r in json.loads(out)["applied"]])
    np.testing.assert_array_equal(before, again)


def test_cf_transform_params_refuses_a_changed_geoid_too(tmp_path, proj_search):
    from coordfit.excel_addin.frontends import udf_core

    (tmp_path / "g.gtx").write_bytes(_gtx(47.5))
    proj_search(tmp_path)
    settings = [["model", "site"], ["measured_crs", "EPSG:4937"], ["projection", "EPSG:25832"],
                ["geoid", str(tmp_path / "g.gtx")]]
    gnss = _site_cells("site_gnss.csv", ["Name", "Lat", "Lon", "h"])
    table = udf_core.fit_table(gnss, _site_cells("site_grid.csv", ["Name", "E", "N", "H"]),
                               settings=settings)
    assert any(r[0] == "geoid_sha256" for r in table)
    udf_core.transform_with_params(gnss, table)
    (tmp_path / "g.gtx").write_bytes(_gtx(10.0))
    with pytest.raises(udf_core.ExcelFunctionError, match="is not the one the calibration was "
                       "fitted with"):
        udf_core.transform_with_params(gnss, table)


def test_a_geoid_path_with_spaces_is_accepted_and_runs_in_proj(tmp_path, proj_search):
    """The folder with spaces stays out of the pipeline, which names the grid; where
    PROJ's search path holds the folder, PROJ runs it."""
    folder = tmp_path / "my grids"
    folder.mkdir()
    (folder / "geoid.gtx").write_bytes(_gtx(47.5))
    d = _json(tmp_path, _example_site_files(), SITE_GEOID + ["{d}/my grids/geoid.gtx"])
    assert "+grids=geoid.gtx +multiplier=-1" in d["proj_string"]
    assert "my grids" not in json.dumps(d)
    proj_search(folder)
    without = _json(tmp_path, _example_site_files(), SITE_GEOID[:-1])
    # a constant geoid of 47.5 m moves only the heights the plane starts from
    assert d["vertical"]["dh"] == pytest.approx(without["vertical"]["dh"] + 47.5, abs=1e-6)
    tr = pyproj.Transformer.from_pipeline(d["proj_string"])
    lat, lon, h = np.array([[r["x"], r["y"], r["z"]] for r in _gnss_rows()]).T
    x, y, z = tr.transform(lat, lon, h)
    grid = np.array([[r["x"], r["y"], r["z"]] for r in _grid_rows()])
    res = np.array([[r["dx"], r["dy"], r["dz"]] for r in d["residuals"]])
    np.testing.assert_allclose(grid - np.column_stack([x, y, z]), res, rtol=0, atol=1e-6)


def _rows(name):
    from coordfit import engine

    from helpers import EXAMPLES

    ps = engine.read_points(EXAMPLES / name)
    return [{"x": float(a), "y": float(b), "z": float(c)} for a, b, c in ps.coords]


def _gnss_rows():
    return _rows("site_gnss.csv")


def _grid_rows():
    return _rows("site_grid.csv")


def _site_params(tmp_path):
    d = _json(tmp_path, _example_site_files(), ["fit", "{d}/gnss.csv", "{d}/grid.csv",
                                                "--model", "site", "--measured-crs",
                                                "EPSG:4937", "--projection", "EPSG:25832"])
    return json.dumps(d)


INVERSE_LAT_LON = ("the points look like latitude and longitude ({why}), but the inverse of a "
                   "site calibration takes grid easting, northing and elevation: give grid "
                   "points (title the columns E, N, H if these are grid coordinates), or apply "
                   "the calibration forward")


@pytest.mark.parametrize("case, table, why", [
    ("titled-lat-lon", lambda f: f["gnss.csv"],
     "its columns are titled latitude and longitude"),
    ("untitled-degrees", lambda f: "\n".join(f["gnss.csv"].splitlines()[1:]) + "\n",
     "every x and y lies within latitude and longitude's range"),
    ("titled-x-y-degrees", lambda f: "Name,X,Y,Z\n" + "\n".join(f["gnss.csv"].splitlines()[1:]),
     "every x and y lies within latitude and longitude's range"),
])
def test_the_inverse_refuses_latitude_and_longitude(tmp_path, case, table, why):
    files = {**_example_site_files(), "site.json": _site_params(tmp_path)}
    files["pts.csv"] = table(files)
    code, out, err = run_case(tmp_path, files, ["apply", "{d}/pts.csv", "--params",
                                                "{d}/site.json", "--inverse"])
    assert code == 2, out
    assert "pts.csv: " + INVERSE_LAT_LON.format(why=why) in err


def test_the_forward_refuses_a_grid_titled_table(tmp_path):
    files = {**_example_site_files(), "site.json": _site_params(tmp_path)}
    code, _, err = run_case(tmp_path, files, ["apply", "{d}/grid.csv", "--params",
                                              "{d}/site.json"])
    assert code == 2
    assert ("grid.csv: the points' columns are titled as grid easting and northing, but a "
            "site calibration transforms latitude, longitude and height to the grid: give the "
            "GNSS points, or apply the inverse for grid points") in err
    code, _, err = run_case(tmp_path, files, SITE[:3] + ["--model", "site", "--measured-crs",
                                                         "EPSG:4937", "--apply", "{d}/grid.csv"])
    assert code == 2 and "titled as grid easting and northing" in err


def test_the_inverse_takes_grid_points_even_small_ones_when_titled_as_a_grid(tmp_path):
    files = {**_example_site_files(), "site.json": _site_params(tmp_path)}
    d = json.loads(files["site.json"])
    # grid points in degree range, titled E, N, H: taken as grid points (a tiny local grid)
    files["small.csv"] = "Name,E,N,H\nA,12.5,45.0,100.0\n"
    code, out, err = run_case(tmp_path, files, ["apply", "{d}/small.csv", "--params",
                                                "{d}/site.json", "--inverse", "--json"])
    assert code == 0, err
    lat, lon, h = (json.loads(out)["applied"][0][k] for k in "xyz")
    tr = pyproj.Transformer.from_pipeline(d["proj_string"])
    back = tr.transform(lat, lon, h)
    assert back == pytest.approx((12.5, 45.0, 100.0), abs=1e-6)
    # and the example's grid comes back to its GNSS points
    code, out, err = run_case(tmp_path, files, ["apply", "{d}/grid.csv", "--params",
                                                "{d}/site.json", "--inverse", "--json"])
    assert code == 0, err


def test_cf_transform_params_inverse_refuses_latitude_and_longitude():
    from coordfit.excel_addin.frontends import udf_core

    gnss = _site_cells("site_gnss.csv", ["Name", "Lat", "Lon", "h"])
    with pytest.raises(udf_core.ExcelFunctionError) as err:
        udf_core.transform_with_params(gnss, _site_fit_table(), True)
    assert "points range: " + INVERSE_LAT_LON.format(
        why="its columns are titled latitude and longitude") in str(err.value)


def _munich(n=8, seed=2, heights_factor=1.0):
    """GNSS and grid files of a site in Munich, the grid made by PROJ in UTM 32 and the
    elevations ``h - 47 m`` times ``heights_factor``."""
    rng = np.random.default_rng(seed)
    lat = 48.14 + rng.uniform(-0.01, 0.01, n)
    lon = 11.58 + rng.uniform(-0.015, 0.015, n)
    h = 520 + rng.uniform(-15, 15, n)
    e, nn, _ = UTM.transform(lat, lon, h)
    names = [f"P{k}" for k in range(n)]
    return {"gnss.csv": _table("Name,Lat,Lon,h", names, np.column_stack([lat, lon, h])),
            "grid.csv": _table("Name,E,N,H", names,
                               np.column_stack([e, nn, (h - 47.0) * heights_factor]))}


MUNICH = ["fit", "{d}/gnss.csv", "{d}/grid.csv", "--model", "site", "--measured-crs",
          "EPSG:4937", "--vertical", "shift", "--json", "--projection"]


@pytest.mark.parametrize("projection, area, scale", [
    ("EPSG:32660", "lie outside the area of use of the projection WGS 84 / UTM zone 60N "
     "(longitude 174 to 180, latitude 0 to 84)", "-13,80"),
    ("EPSG:3994", "lie outside the area of use of the projection WGS 84 / Mercator 41 "
     "(longitude 155 to -169.99, latitude -60 to -25)", "-"),
    ("EPSG:3857", None, "-332,79"),
    ("EPSG:25832", None, None),
    ("local", None, None),
])
def test_a_projection_far_from_the_site_is_warned_of(tmp_path, projection, area, scale):
    code, out, err = run_case(tmp_path, _munich(), MUNICH + [projection])
    assert code == 0, err
    warnings = json.loads(out)["warnings"]
    outside = [w for w in warnings if "lie outside the area of use" in w]
    assert (area in outside[0]) if area else not outside, warnings
    scale_warning = [w for w in warnings if "the horizontal scale deviates from 1" in w]
    if scale is None:
        assert not scale_warning
    else:
        assert scale_warning and f"by {scale}" in scale_warning[0]
        assert "check the projection (setting projection), the grid's unit" in scale_warning[0]
    if area:
        assert "8 of the 8 points (P0, P1, P2, P3, P4 and 3 more)" in err


def test_a_site_across_the_antimeridian_is_inside_an_area_that_crosses_it():
    from coordfit.engine.site.crs import measured_crs, projection_of

    p = projection_of("EPSG:3994", measured_crs("EPSG:4937"), centre=(-40.0, 180.0))
    assert p.outside([179.9, -179.9, 170.0, -150.0], [-40.0, -40.0, -40.0, -40.0]).tolist() \
        == [False, False, False, True]


@pytest.mark.parametrize("factor, what", [
    (1 / 0.3048, "3.28084 (metres to feet)"),
    (3937 / 1200, "3.28083 (metres to US survey feet)"),
    (0.3048, "0.3048 (feet to metres)"),
])
def test_elevations_in_another_unit_than_the_heights_are_warned_of(tmp_path, factor, what):
    code, out, err = run_case(tmp_path, _munich(heights_factor=factor),
                              MUNICH + ["EPSG:25832"])
    assert code == 0, err
    d = json.loads(out)
    warning = next(w for w in d["warnings"] if "elevations follow the heights" in w)
    assert f"the grid's elevations follow the heights times {what} with RMS dV" in warning
    assert warning.endswith("give the heights and the elevations in one unit")
    # the plain fit's vertical residuals, as written in the warning
    rms_dv = float(np.sqrt(np.mean([r["dz"] ** 2 for r in d["residuals"]])))
    assert f"against {rms_dv:.3g} without that factor" in warning


def test_elevations_in_the_heights_unit_give_no_unit_warning(tmp_path):
    code, out, err = run_case(tmp_path, _munich(), MUNICH + ["EPSG:25832"])
    assert code == 0 and not any("elevations follow" in w for w in json.loads(out)["warnings"])


def test_a_calibration_with_a_geoid_path_with_spaces_applies_from_its_file(tmp_path,
                                                                           proj_search):
    folder = tmp_path / "my grids"
    folder.mkdir()
    (folder / "geoid.gtx").write_bytes(_gtx(47.5))
    d = _json(tmp_path, _example_site_files(), SITE_GEOID + ["{d}/my grids/geoid.gtx"])
    proj_search(folder)
    (tmp_path / "site.json").write_text(json.dumps(d))
    code, out, err = run_case(tmp_path, {}, ["apply", "{d}/gnss.csv", "--params",
                                             "{d}/site.json", "--json"],
                              inputs=["gnss.csv", "site.json"])
    assert code == 0, err
    got = np.array([[r["x"], r["y"], r["z"]] for r in json.loads(out)["applied"]])
    grid = np.array([[r["x"], r["y"], r["z"]] for r in _grid_rows()])
    res = np.array([[r["dx"], r["dy"], r["dz"]] for r in d["residuals"]])
    np.testing.assert_allclose(grid - got, res, rtol=0, atol=1e-6)


def test_a_geoid_path_with_a_double_quote_is_refused(tmp_path):
    folder = tmp_path / 'say "geoid"'
    folder.mkdir()
    (folder / "g.gtx").write_bytes(_gtx(47.5))
    code, _, err = run_case(tmp_path, _example_site_files(), SITE_GEOID + [str(folder / "g.gtx")])
    assert code == 2
    assert ("PROJ strings cannot hold a path with a double quote; rename the file or its "
            "folder") in err


def test_a_site_reports_residuals_are_judged_by_its_h_and_v_tolerances(tmp_path):
    import openpyxl

    code, _, err = run_case(tmp_path, _example_site_files(), [
        "report", "{d}/gnss.csv", "{d}/grid.csv", "--model", "site", "--measured-crs",
        "EPSG:4937", "--projection", "EPSG:25832", "--h-tolerance", "0.02", "--v-tolerance",
        "0.01", "-o", "{d}/rep.xlsx"])
    assert code == 0, err
    wb = openpyxl.load_workbook(tmp_path / "rep.xlsx")
    res = wb["Residuals"]
    titles = [c.value for c in res[1]]
    col = titles.index("Tolerance") + 1
    assert {res.cell(r, col).value for r in range(2, 10)} == {"H 0.02 / V 0.01"}
    rules = {str(rng.sqref): [(r.type, [v.val for v in r.colorScale.cfvo]) for r in rules]
             for rng, rules in res.conditional_formatting._cf_rules.items()
             if rules[0].type == "colorScale"}
    dh = openpyxl.utils.get_column_letter(titles.index("dH") + 1)
    dv = openpyxl.utils.get_column_letter(titles.index("dV") + 1)
    assert rules == {f"{dh}2:{dh}9": [("colorScale", [0.0, 0.01, 0.02])],
                     f"{dv}2:{dv}9": [("colorScale", [-0.01, 0.0, 0.01])]}
    summary = {r[0]: r[1:] for r in wb["Summary"].iter_rows(values_only=True) if r and r[0]}
    assert "Tolerance" not in summary and summary["H / V tolerance"][:2] == (0.02, 0.01)
    assert "Parameter" in summary  # the site's own blocks head their parameters
    assert [k for k in summary if k == "Translation X"] == []  # no second, generic block
    assert summary["RMS dE, dN, dV"][0] is not None and summary["RMS dV"][0] is not None
