"""GNSS site calibration (model ``site``): synthetic jobs made with PROJ itself are
recovered, and the JSON's PROJ pipeline reproduces coordfit's own transformed points in
pyproj and ``cct``, forward and back."""
from __future__ import annotations

import json
import shutil
import struct
import subprocess

import numpy as np
import pyproj
import pytest
from click.testing import CliRunner

from coordfit.engine.errors import InputError
from coordfit.engine.points import PointSet
from coordfit.engine.site import fit_site
from coordfit.excel_addin.frontends.cli import main

from helpers import EXAMPLES

ARCSEC = np.pi / 180 / 3600

# the truth of the synthetic site
SCALE_PPM = 23.0
ANGLE_DEG = 0.35
TX, TY = -412345.678, -5498765.432
DH = -47.321
SLOPE_LAT, SLOPE_LON = 2.5, -1.75      # arc-seconds, as PROJ's vertoffset takes them
SIGMA_H, SIGMA_V = 0.004, 0.006        # noise of the grid, metres


def _gnss(n=9, seed=3):
    """Latitude, longitude, ellipsoidal height of ``n`` points over a 2 km site."""
    rng = np.random.default_rng(seed)
    lat = 50.11 + rng.uniform(-0.009, 0.009, n)
    lon = 8.68 + rng.uniform(-0.014, 0.014, n)
    h = 150.0 + rng.uniform(-25.0, 25.0, n)
    return lat, lon, h


def _truth_pipeline(projection_steps, *, slopes=(SLOPE_LAT, SLOPE_LON), origin=(50.11, 8.68),
                    geoid=None):
    """PROJ's own pipeline of the truth: measured lat, lon, h to the grid."""
    theta = -ANGLE_DEG * 3600.0  # PROJ's 2D theta turns clockwise
    steps = ["+proj=axisswap +order=2,1", "+proj=unitconvert +xy_in=deg +xy_out=rad"]
    if geoid:
        steps.append(f"+proj=vgridshift +grids={geoid} +multiplier=-1")
    steps.append(f"+proj=vertoffset +lat_0={origin[0]} +lon_0={origin[1]} +dh={DH} "
                 f"+slope_lat={slopes[0]} +slope_lon={slopes[1]} +ellps=GRS80")
    steps.append(projection_steps)
    steps.append(f"+proj=helmert +x={TX} +y={TY} +s={1 + SCALE_PPM * 1e-6} +theta={theta}")
    return pyproj.Transformer.from_pipeline(" ".join(["+proj=pipeline",
                                                      *[f"+step {s}" for s in steps]]))


UTM32 = "+proj=utm +zone=32 +ellps=GRS80"


def _local(lat, lon):
    lat0, lon0 = float(np.mean(lat)), float(np.mean(lon))
    return f"+proj=tmerc +lat_0={lat0!r} +lon_0={lon0!r} +k=1 +ellps=GRS80"


def _job(projection_steps, *, slopes=(SLOPE_LAT, SLOPE_LON), geoid=None, seed=3, n=9):
    lat, lon, h = _gnss(n, seed)
    truth = _truth_pipeline(projection_steps, slopes=slopes, geoid=geoid)
    x, y, z = truth.transform(lat, lon, h)
    rng = np.random.default_rng(seed + 100)
    x = x + rng.normal(0, SIGMA_H, n)
    y = y + rng.normal(0, SIGMA_H, n)
    z = z + rng.normal(0, SIGMA_V, n)
    names = [f"P{k}" for k in range(n)]
    gnss = PointSet.from_array(np.column_stack([lat, lon, h]), names=names, label="gnss")
    grid = PointSet.from_array(np.column_stack([x, y, z]), names=names, label="grid")
    return gnss, grid, truth


def _within(value, truth, std, k=4.0):
    assert std > 0
    assert abs(value - truth) <= k * std, (value, truth, std)


def _truth_dh_at(truth_origin_slopes, origin_lat, origin_lon):
    """The truth's offset at coordfit's origin (the same plane, moved to its origin)."""
    t = pyproj.Transformer.from_pipeline(
        "+proj=pipeline +step +proj=axisswap +order=2,1 +step +proj=unitconvert +xy_in=deg "
        f"+xy_out=rad +step +proj=vertoffset +lat_0=50.11 +lon_0=8.68 +dh={DH} "
        f"+slope_lat={truth_origin_slopes[0]} +slope_lon={truth_origin_slopes[1]} +ellps=GRS80 "
        "+step +proj=unitconvert +xy_in=rad +xy_out=deg +step +proj=axisswap +order=2,1")
    return t.transform(origin_lat, origin_lon, 0.0)[2]


def _check_recovered(r, slopes, mode):
    h = r.plane
    _within(h.values["ds_ppm"], SCALE_PPM, h.std["ds_ppm"])
    _within(h.values["angle_deg"], ANGLE_DEG, h.std["angle_deg"])
    v = r.vertical_fit
    dh = _truth_dh_at(slopes, v.values["origin_lat"], v.values["origin_lon"])
    _within(v.values["dh"], dh, v.std["dh"])
    if mode == "plane":
        _within(v.values["slope_lat_arcsec"], slopes[0], v.std["slope_lat_arcsec"])
        _within(v.values["slope_lon_arcsec"], slopes[1], v.std["slope_lon_arcsec"])


@pytest.mark.parametrize("projection", ["EPSG:25832", "local"])
@pytest.mark.parametrize("mode", ["plane", "shift"])
def test_a_synthetic_site_made_with_proj_is_recovered(projection, mode):
    slopes = (SLOPE_LAT, SLOPE_LON) if mode == "plane" else (0.0, 0.0)
    lat, lon, _ = _gnss()
    steps = UTM32 if projection != "local" else _local(lat, lon)
    gnss, grid, _ = _job(steps, slopes=slopes)
    r = fit_site(gnss, grid, crs="EPSG:4937", projection=projection, vertical=mode)
    n = len(gnss)
    assert r.model == "site"
    assert r.plane.dof == 2 * n - 4
    assert r.vertical_fit.dof == n - (3 if mode == "plane" else 1)
    _check_recovered(r, slopes, mode)
    # the translation is recovered too (the projections are the truth's own)
    _within(r.plane.values["tx"], TX, r.plane.std["tx"])
    _within(r.plane.values["ty"], TY, r.plane.std["ty"])
    # sigma0 estimates the noise (loosely: few points)
    assert 0.3 * SIGMA_H < r.plane.sigma0 < 2.5 * SIGMA_H
    assert 0.3 * SIGMA_V < r.vertical_fit.sigma0 < 2.5 * SIGMA_V
    # the statistics of both adjustments: redundancy numbers sum to the dof
    assert np.isclose(np.nansum(r.plane.redundancy), 2 * n - 4)
    assert np.isclose(np.nansum(r.vertical_fit.redundancy), r.vertical_fit.dof)
    assert r.redundancy.shape == (n, 3) and r.mdb.shape == (n, 3)


def _pipeline_points(text, coords, direction="FORWARD"):
    t = pyproj.Transformer.from_pipeline(text)
    x, y, z = t.transform(coords[:, 0], coords[:, 1], coords[:, 2], direction=direction)
    return np.column_stack([x, y, z])


def _check_pipeline(r, gnss, grid):
    text = r.to_dict()["proj_string"]
    via_proj = _pipeline_points(text, gnss.coords)
    # coordfit's own transformed points: the grid minus the adjustments' residuals
    own = grid.coords - r.residuals
    assert np.abs(via_proj - own).max() < 1e-4
    assert np.abs(via_proj - r.moved(gnss.coords)).max() < 1e-4
    back = _pipeline_points(text, via_proj, "INVERSE")
    assert np.abs(back[:, :2] - gnss.coords[:, :2]).max() < 1e-9
    assert np.abs(back[:, 2] - gnss.coords[:, 2]).max() < 1e-4
    back_own = r.transform.inverse_apply(grid.coords)
    again = _pipeline_points(text, back_own)
    assert np.abs(again - grid.coords).max() < 1e-4
    return text, own


@pytest.mark.parametrize("projection", ["EPSG:25832", "local"])
def test_the_proj_string_gives_coordfits_points_and_back(projection):
    lat, lon, _ = _gnss()
    gnss, grid, _ = _job(UTM32 if projection != "local" else _local(lat, lon))
    r = fit_site(gnss, grid, crs="EPSG:4937", projection=projection, vertical="plane")
    text, _ = _check_pipeline(r, gnss, grid)
    assert "+proj=vertoffset" in text and "+proj=helmert" in text
    assert "vgridshift" not in text


def write_gtx(path, lat0=50.0, lon0=8.5, dlat=0.05, dlon=0.05, rows=6, cols=8):
    """A small GTX geoid grid: a 40-byte big-endian header (lat0, lon0, dlat, dlon as
    float64, rows, cols as int32), then float32 rows from the south; N grows by 0.8 m
    per degree north and 0.3 m per degree east from 47.5 m, so bilinear interpolation
    is exact."""
    lat = lat0 + dlat * np.arange(rows)[:, None]
    lon = lon0 + dlon * np.arange(cols)[None, :]
    N = 47.5 + 0.8 * (lat - lat0) + 0.3 * (lon - lon0)
    with open(path, "wb") as f:
        f.write(struct.pack(">4d2i", lat0, lon0, dlat, dlon, rows, cols))
        f.write(N.astype(">f4").tobytes())
    return str(path)


@pytest.mark.parametrize("projection", ["EPSG:25832", "local"])
def test_with_a_geoid_grid_the_pipeline_holds_and_the_site_is_recovered(tmp_path, projection):
    grid_file = write_gtx(tmp_path / "geoid.gtx")
    lat, lon, _ = _gnss()
    gnss, grid, _ = _job(UTM32 if projection != "local" else _local(lat, lon), geoid=grid_file)
    r = fit_site(gnss, grid, crs="EPSG:4937", projection=projection, vertical="plane",
                 geoid=grid_file)
    _check_recovered(r, (SLOPE_LAT, SLOPE_LON), "plane")
    text, _ = _check_pipeline(r, gnss, grid)
    assert f"+proj=vgridshift +grids={grid_file} +multiplier=-1" in text
    d = r.to_dict()
    assert d["geoid"] == grid_file
    # the geoid is really used: without it, the offset takes up N at the origin
    lat0, lon0 = d["vertical"]["origin_lat"], d["vertical"]["origin_lon"]
    n_origin = 47.5 + 0.8 * (lat0 - 50.0) + 0.3 * (lon0 - 8.5)
    plain = fit_site(gnss, grid, crs="EPSG:4937", projection=projection, vertical="plane")
    assert abs(plain.vertical_fit.values["dh"] - (d["vertical"]["dh"] - n_origin)) < 0.001


@pytest.mark.skipif(shutil.which("cct") is None, reason="PROJ's cct is not installed")
def test_cct_gives_the_same_points(tmp_path):
    grid_file = write_gtx(tmp_path / "geoid.gtx")
    gnss, grid, _ = _job(UTM32, geoid=grid_file)
    r = fit_site(gnss, grid, crs="EPSG:4937", projection="EPSG:25832", geoid=grid_file)
    text = r.to_dict()["proj_string"]
    lines = "\n".join(" ".join(repr(float(v)) for v in row) for row in gnss.coords)
    out = subprocess.run(["cct", "-d", "6", *text.split()], input=lines + "\n",
                         capture_output=True, text=True, check=True).stdout
    got = np.array([[float(v) for v in line.split()[:3]] for line in out.strip().splitlines()])
    assert np.abs(got - r.moved(gnss.coords)).max() < 1e-4


def test_the_json_carries_both_adjustments():
    gnss, grid, _ = _job(UTM32)
    r = fit_site(gnss, grid, crs="EPSG:4937", projection="EPSG:25832", vertical="plane",
                 max_scale_ppm=10.0, max_slope_ppm=100.0)
    d = r.to_dict()
    h, v = d["horizontal"], d["vertical"]
    for key in ("tx", "ty", "rotation_deg", "scale", "ds_ppm", "std", "sigma0", "dof"):
        assert key in h
    for key in ("mode", "dh", "slope_lat_arcsec", "slope_lon_arcsec", "slope_n_ppm",
                "slope_e_ppm", "origin_lat", "origin_lon", "std", "sigma0", "dof"):
        assert key in v
    assert h["dof"] == 2 * len(gnss) - 4 and v["dof"] == len(gnss) - 3
    assert v["covariance"]["names"] == ["dh", "slope_n_ppm", "slope_e_ppm"]
    assert np.sqrt(v["covariance"]["matrix"][1][1]) == pytest.approx(v["std"]["slope_n_ppm"])
    assert np.isclose(h["ds_ppm"], (h["scale"] - 1) * 1e6)
    assert np.isclose(v["slope_n_ppm"], v["slope_lat_arcsec"] * ARCSEC * 1e6)
    assert d["projection"].endswith("+step +proj=utm +zone=32 +ellps=GRS80")
    assert d["geoid"] is None
    row = d["residuals"][0]
    for key in ("dx", "dy", "dz", "dH", "redundancy", "point_test", "vertical_point_test"):
        assert key in row
    assert np.isclose(row["dH"], np.hypot(row["dx"], row["dy"]))
    # the scale is 23 ppm: over a 10 ppm limit, and the slope (about 15 ppm) under 100
    assert h["max_scale_ppm"] == {"value": pytest.approx(h["ds_ppm"]), "limit": 10.0,
                                  "passed": False}
    assert v["max_slope_ppm"]["passed"] is True
    # the plane model's keys stay
    for key in ("helmert2d", "matrix_4x4", "inverse", "data_snooping", "covariance"):
        assert key in d


def test_a_blunder_in_height_is_found_by_the_vertical_snooping():
    gnss, grid, _ = _job(UTM32, n=12)
    coords = grid.coords.copy()
    coords[4, 2] += 0.08
    grid = PointSet.from_array(coords, names=grid.names)
    r = fit_site(gnss, grid, crs="EPSG:4937", projection="EPSG:25832", vertical="plane")
    assert r.vertical_fit.outliers.tolist() == [k == 4 for k in range(12)]
    assert not r.plane.outliers.any()
    assert r.outliers[4]


def test_wgs84_against_an_etrs89_grid_is_warned_with_both_datums():
    gnss, grid, _ = _job(UTM32)
    r = fit_site(gnss, grid, crs="EPSG:4979", projection="EPSG:25832", vertical="plane")
    warning = next(w for w in r.warnings if "datum" in w)
    assert "World Geodetic System 1984" in warning
    assert "European Terrestrial Reference System 1989" in warning
    assert "ETRS89 to WGS 84" in warning


def test_swapped_latitude_and_longitude_are_refused():
    gnss, grid, _ = _job(UTM32)
    swapped = PointSet.from_array(gnss.coords[:, [1, 0, 2]], names=gnss.names, label="gnss")
    with pytest.raises(InputError, match="latitude and longitude look swapped") as info:
        fit_site(swapped, grid, crs="EPSG:4937", projection="EPSG:25832")
    assert "measured_crs" in str(info.value)


def test_grid_coordinates_given_as_geographic_are_refused():
    gnss, grid, _ = _job(UTM32)
    with pytest.raises(InputError, match=r"grid, row 1, column x: latitude -?\d+.* is outside "
                                         r"-90\.\.90, but setting measured_crs = ETRS89"):
        fit_site(grid, grid, crs="EPSG:4937", projection="EPSG:25832")


def test_a_plane_needs_four_points():
    gnss, grid, _ = _job(UTM32, n=3)
    with pytest.raises(InputError, match="setting vertical is plane, but there are 3 common "
                                         "points"):
        fit_site(gnss, grid, crs="EPSG:4937", projection="EPSG:25832", vertical="plane")
    r = fit_site(gnss, grid, crs="EPSG:4937", projection="EPSG:25832", vertical="shift")
    assert r.vertical_fit.dof == 2


# --- the command line, the settings, apply and inverse ---------------------------------
GNSS, GRID = EXAMPLES / "site_gnss.csv", EXAMPLES / "site_grid.csv"
SITE = ["--model", "site", "--measured-crs", "EPSG:4937", "--projection", "EPSG:25832"]


def cli(*args):
    r = CliRunner().invoke(main, [str(a) for a in args])
    assert "Traceback" not in r.stderr
    return r.exit_code, r.stdout, r.stderr


def _example():
    from coordfit.engine.pointfile import read_points

    return read_points(GNSS), read_points(GRID)


def test_the_example_job_was_made_with_proj_and_is_recovered():
    """examples/site_gnss.csv, site_grid.csv (examples/make_site_example.py): 35 ppm,
    0.05 degrees, -47.9 m and slopes 3 and -2 arc-seconds about 50.11, 8.68."""
    gnss, grid = _example()
    assert gnss.names == grid.names and len(gnss) == 8
    r = fit_site(gnss, grid, crs="EPSG:4937", projection="EPSG:25832", vertical="plane")
    _within(r.plane.values["ds_ppm"], 35.0, r.plane.std["ds_ppm"])
    _within(r.plane.values["angle_deg"], 0.05, r.plane.std["angle_deg"])
    v = r.vertical_fit
    _within(v.values["slope_lat_arcsec"], 3.0, v.std["slope_lat_arcsec"])
    _within(v.values["slope_lon_arcsec"], -2.0, v.std["slope_lon_arcsec"])


def test_cli_json_is_the_engines_and_its_pipeline_runs(tmp_path):
    code, out, err = cli("fit", GNSS, GRID, *SITE, "--json")
    assert code == 0, err
    data = json.loads(out)
    gnss, grid = _example()
    r = fit_site(gnss, grid, crs="EPSG:4937", projection="EPSG:25832")
    assert data["model"] == "site"
    assert data["horizontal"]["tx"] == r.plane.values["tx"]
    assert data["vertical"]["dh"] == r.vertical_fit.values["dh"]
    assert data["proj_string"] == r.proj_string()
    assert data["projection"] == ("+proj=pipeline +step +proj=unitconvert +xy_in=deg "
                                  "+xy_out=rad +step +proj=utm +zone=32 +ellps=GRS80")
    moved = _pipeline_points(data["proj_string"], gnss.coords)
    own = grid.coords - np.array([[row["dx"], row["dy"], row["dz"]] for row in data["residuals"]])
    assert np.abs(moved - own).max() < 1e-4


def _csv_points(text):
    lines = text.strip().splitlines()[1:]
    return np.array([[float(v) for v in line.split(",")[1:4]] for line in lines])


def test_apply_and_inverse_go_through_the_pipeline(tmp_path):
    params = tmp_path / "site.json"
    code, out, err = cli("fit", GNSS, GRID, *SITE, "--json")
    params.write_text(out)
    data = json.loads(out)
    gnss, grid = _example()
    code, out, err = cli("apply", GNSS, "--params", params, "--decimals", "9")
    assert code == 0, err
    on_grid = _csv_points(out)
    assert np.abs(on_grid - _pipeline_points(data["proj_string"], gnss.coords)).max() < 1e-8
    # the grid back to latitude, longitude, height
    grid_file = tmp_path / "grid.csv"
    grid_file.write_text("Name,E,N,H\n" + "".join(
        f"{n},{x!r},{y!r},{z!r}\n" for n, (x, y, z) in zip(gnss.names, on_grid.tolist())))
    code, out, err = cli("apply", grid_file, "--params", params, "--inverse", "--decimals", "12")
    assert code == 0, err
    back = _csv_points(out)
    assert np.abs(back[:, :2] - gnss.coords[:, :2]).max() < 1e-9
    assert np.abs(back[:, 2] - gnss.coords[:, 2]).max() < 1e-4
    # fit --apply gives the same points
    code, out, err = cli("fit", GNSS, GRID, *SITE, "--apply", GNSS, "--json")
    applied = np.array([[p["x"], p["y"], p["z"]] for p in json.loads(out)["applied"]])
    assert np.abs(applied - on_grid).max() < 1e-8
    assert all(p["sx"] > 0 and p["sz"] > 0 for p in json.loads(out)["applied"])


def test_a_parameter_file_edited_in_one_place_is_refused(tmp_path):
    code, out, err = cli("fit", GNSS, GRID, *SITE, "--json")
    data = json.loads(out)
    data["vertical"]["dh"] += 0.5
    params = tmp_path / "site.json"
    params.write_text(json.dumps(data))
    code, out, err = cli("apply", GNSS, "--params", params)
    assert code == 2
    assert "proj_string disagrees with its horizontal / vertical blocks" in err


def test_settings_reach_the_cli_and_go_together():
    code, _, err = cli("fit", GNSS, GRID, "--model", "site")
    assert code == 2
    assert err == ("coordfit: error: the site model calibrates geographic GNSS points onto a "
                   "grid: give the measured table's CRS (setting measured_crs), e.g. EPSG:4937 "
                   "(--measured-crs EPSG:4937)\n")
    code, _, err = cli("fit", GNSS, GRID, "--measured-crs", "EPSG:4937")
    assert code == 2 and "the reference points are not geocentric" in err and "--model site" in err
    code, out, err = cli("fit", GNSS, GRID, *SITE, "--vertical", "shift", "--json",
                         "--max-scale-ppm", "30", "--max-slope-ppm", "5")
    data = json.loads(out)
    assert data["vertical"]["mode"] == "shift" and data["vertical"]["dof"] == 7
    assert data["horizontal"]["max_scale_ppm"]["passed"] is False  # 35 ppm > 30
    # a shift has no slope: its limit is judged, and passes, at 0
    assert data["vertical"]["max_slope_ppm"] == {"value": 0.0, "limit": 5.0, "passed": True}
    code, out, err = cli("fit", GNSS, GRID, *SITE, "--vertical", "none", "--json")
    data = json.loads(out)
    assert data["vertical"] == {"mode": "none", "note": "heights pass through unadjusted"}
    assert all(row["dz"] is None for row in data["residuals"])


def test_the_template_has_the_site_settings_with_drop_downs():
    from coordfit.excel_addin.files.template import build_template

    wb = build_template()
    for name in ("measured_crs", "projection", "vertical", "geoid", "max_scale_ppm",
                 "max_slope_ppm"):
        assert f"cf_{name}" in wb.defined_names
    sheet, coord = next(iter(wb.defined_names["cf_vertical"].destinations))
    lists = {str(v.sqref): v.formula1 for v in wb[sheet].data_validations.dataValidation}
    assert lists[coord.replace("$", "")] == '"plane,shift,none"'


# --- the Excel functions and the report -------------------------------------------------
SETTINGS_RANGE = [["Setting", "Value"], ["model", "site"], ["measured_crs", "EPSG:4937"],
                  ["projection", "EPSG:25832"], ["vertical", "plane"]]


def _ranges():
    gnss, grid = _example()
    measured = [["Name", "Lat", "Lon", "h"]] + [[n, *map(float, c)] for n, c in
                                                 zip(gnss.names, gnss.coords)]
    reference = [["Name", "E", "N", "H"]] + [[n, *map(float, c)] for n, c in
                                              zip(grid.names, grid.coords)]
    return measured, reference


def test_cf_fit_and_cf_rms_with_the_site_settings_equal_the_cli():
    from coordfit.excel_addin.frontends import udf_core

    code, out, _ = cli("fit", GNSS, GRID, *SITE, "--vertical", "plane", "--json")
    data = json.loads(out)
    measured, reference = _ranges()
    table = udf_core.fit_table(measured, reference, settings=SETTINGS_RANGE)
    rows = {r[0]: r for r in table[1:]}
    for key, value in data["parameters"].items():
        assert rows[key][1] == value, key
        assert rows[key][2] == (data["std"].get(key) if data["std"].get(key) is not None
                                else ""), key
    assert rows["model"][1] == "site"
    assert rows["rms"][1] == data["rms"]
    assert rows["vertical_sigma0"][1] == data["vertical"]["sigma0"]
    assert rows["vertical_dof"][1] == data["vertical"]["dof"] == 5
    assert rows["proj_string"][1] == data["proj_string"]
    assert udf_core.rms(measured, reference, settings=SETTINGS_RANGE) == data["rms"]
    # CF_TRANSFORM and CF_TRANSFORM_PARAMS: the same pipeline, forward and back
    moved = udf_core.transform_points(measured[1:], measured, reference,
                                      settings=SETTINGS_RANGE)
    gnss, _ = _example()
    want = _pipeline_points(data["proj_string"], gnss.coords)
    assert moved[0][:4] == ["Name", "X", "Y", "Z"]
    assert [r[0] for r in moved[1:]] == list(gnss.names)
    assert np.abs(np.array([r[1:4] for r in moved[1:]], dtype=float) - want).max() < 1e-9
    again = udf_core.transform_with_params(measured[1:], table)
    assert np.abs(np.array([r[1:4] for r in again[1:]], dtype=float) - want).max() < 1e-9
    back = udf_core.transform_with_params([[n, *xyz] for n, xyz in zip(gnss.names,
                                                                        want.tolist())],
                                          table, True)
    assert np.abs(np.array([r[1:3] for r in back[1:]], dtype=float)
                  - gnss.coords[:, :2]).max() < 1e-9


def test_the_report_has_both_blocks_the_site_columns_and_the_dv_chart():
    from coordfit.excel_addin.jobs import run_job
    from coordfit.excel_addin.present.layout import report_layout
    from coordfit.excel_addin.settings import validated

    gnss, grid = _example()
    settings = validated({"model": "site", "measured_crs": "EPSG:4937",
                          "projection": "EPSG:25832", "v_tolerance": 0.01, "units": "m"})
    result = run_job(gnss, grid, settings)
    sheets = {s.title: s for s in report_layout(result, gnss, settings=settings)}
    summary = [row[0] for row in sheets["Summary"].rows if row]
    for title in ("Horizontal adjustment", "Vertical adjustment", "sigma0 (horizontal)",
                  "sigma0 (vertical)", "Max scale deviation", "Max slope", "PROJ string"):
        assert title in summary
    # one translation: the blocks' (tx, ty of the plane fit, dh), no R / t of another
    assert "Rotation matrix R" not in summary and "Translation t" not in summary
    values = {row[0]: row[1] for row in sheets["Summary"].rows if len(row) > 1}
    assert values["Translation E"] == result.plane.values["tx"]
    assert values["Translation N"] == result.plane.values["ty"]
    assert values["Offset dh"] == result.vertical_fit.values["dh"]
    plain = run_job(grid, grid, validated({"model": "rigid"}))
    rows = report_layout(plain, grid, settings=validated({"model": "rigid"}))[0].rows
    t = [row[1:4] for row in rows if row[:1] == ["Translation t"]]
    assert len(t) == 1 and np.abs(t[0]).max() < 1e-9
    assert ["Rotation matrix R"] in rows
    header = sheets["Residuals"].rows[0]
    assert header[3:7] == ["dE", "dN", "dV", "dS"] and header[10] == "dH"
    assert header[16:22] == ["V std. residual", "V redundancy", "V point test", "V critical",
                             "V round", "V verdict"]
    first = sheets["Residuals"].rows[1]
    assert first[17] == pytest.approx(result.vertical_fit.redundancy[0])
    charts = {c.title.split(" (")[0]: c for c in sheets["Charts"].charts}
    plan = charts["Plan-view residuals"]
    assert (plan.x_title, plan.y_title) == ("E (m)", "N (m)")
    dv = next(c for c in sheets["Charts"].charts if c.title.startswith("Vertical residual dV"))
    lines = [s for s in dv.series if s.role == "tolerance"]
    assert [s.name for s in lines] == ["V tolerance", "-V tolerance"]
    col = lines[0].values[0]
    assert sheets["Charts"].rows[1][col - 1] == 0.01 and sheets["Charts"].rows[1][col] == -0.01


def test_the_site_headings_are_the_same_on_the_sheet_in_the_text_and_cf_residuals():
    """A site job's residuals are on the grid's axes: every table of them says dE, dN,
    dV, from the residual table's own titles (no front end renames them)."""
    from coordfit.excel_addin.frontends import udf_core
    from coordfit.excel_addin.jobs import run_job
    from coordfit.excel_addin.present.layout import report_layout
    from coordfit.excel_addin.present.textreport import residual_text
    from coordfit.excel_addin.settings import validated

    gnss, grid = _example()
    settings = validated({"model": "site", "measured_crs": "EPSG:4937",
                          "projection": "EPSG:25832", "vertical": "plane"})
    result = run_job(gnss, grid, settings)
    sheet = next(s for s in report_layout(result, gnss, settings=settings)
                 if s.title == "Residuals").rows[0]
    text = residual_text(result)[0].split()
    function = udf_core.residual_table(*_ranges(), settings=SETTINGS_RANGE)[0]
    for heads in (sheet, text, function):
        assert [h for h in heads if h in ("dX", "dY", "dZ", "dE", "dN", "dV")] == [
            "dE", "dN", "dV"], heads
    assert function[2:6] == ["dE", "dN", "dV", "dS"]
    plain = run_job(grid, grid, validated({"model": "rigid"}))
    heads = residual_text(plain)[0].split()
    assert [h for h in heads if h.startswith("d")][:3] == ["dX", "dY", "dZ"]


HAVE_OFFICE = all(shutil.which(t) for t in ("soffice", "pdftotext", "pdftoppm"))


@pytest.mark.slow
@pytest.mark.skipif(not HAVE_OFFICE, reason="LibreOffice (soffice) and poppler-utils needed")
def test_a_site_report_renders(tmp_path):
    out = tmp_path / "site.xlsx"
    code, _, err = cli("report", GNSS, GRID, *SITE, "--v-tolerance", "0.01", "--h-tolerance",
                       "0.015", "--max-scale-ppm", "50", "--max-slope-ppm", "20", "--units", "m",
                       "-o", out, "--pdf")
    assert code == 0, err
    pdf = tmp_path / "site.pdf"
    text = subprocess.run(["pdftotext", "-layout", str(pdf), "-"], capture_output=True,
                          text=True, check=True).stdout
    for words in ("Horizontal adjustment", "Vertical adjustment", "offset and slopes (EPSG 1046",
                  "PASS: 35.61 <= 50", "Plan-view residuals", "Vertical residual dV per point",
                  "V point test", "dE", "dN", "dV", "projection ETRS89 / UTM zone 32N"):
        assert words in text, words
    subprocess.run(["pdftoppm", "-png", "-r", "40", str(pdf), str(tmp_path / "page")],
                   check=True)
    assert len(list(tmp_path.glob("page-*.png"))) == text.count("\f")


# --- weights and check points -----------------------------------------------------------
def _with_sigmas(ps, sigmas):
    return PointSet.from_array(ps.coords, names=ps.names, label=ps.label, sigmas=sigmas)


def test_horizontal_sigmas_weight_the_horizontal_adjustment_and_vertical_ones_the_vertical():
    gnss, grid, _ = _job(UTM32, n=10)
    rng = np.random.default_rng(5)
    sig = np.column_stack([rng.uniform(0.003, 0.006, 10), rng.uniform(0.003, 0.006, 10),
                           rng.uniform(0.004, 0.012, 10)])  # sigma of lat, lon (m), height
    base = fit_site(_with_sigmas(gnss, sig), grid, crs="EPSG:4937", projection="EPSG:25832")
    other_v = sig.copy()
    other_v[:, 2] = rng.uniform(0.004, 0.012, 10)
    r_v = fit_site(_with_sigmas(gnss, other_v), grid, crs="EPSG:4937", projection="EPSG:25832")
    other_h = sig.copy()
    other_h[:, :2] = rng.uniform(0.003, 0.006, (10, 2))
    r_h = fit_site(_with_sigmas(gnss, other_h), grid, crs="EPSG:4937", projection="EPSG:25832")
    assert r_v.plane.values == base.plane.values            # vertical sigmas: horizontal kept
    assert r_v.vertical_fit.values["dh"] != base.vertical_fit.values["dh"]
    assert r_h.vertical_fit.values == base.vertical_fit.values  # and the other way round
    assert r_h.plane.values["tx"] != base.plane.values["tx"]
    # stated sigmas: sigma0 is 1 a priori and both adjustments get their global test
    assert base.plane.global_test is not None and base.vertical_fit.global_test is not None
    # the vertical estimate is the weighted least squares of PROJ's own vertoffset
    from scipy.optimize import least_squares

    v = base.vertical_fit.values
    lat, lon, h = gnss.coords.T

    def misfit(p):
        t = pyproj.Transformer.from_pipeline(
            "+proj=pipeline +step +proj=axisswap +order=2,1 +step +proj=unitconvert +xy_in=deg "
            f"+xy_out=rad +step +proj=vertoffset +lat_0={v['origin_lat']} "
            f"+lon_0={v['origin_lon']} +dh={p[0]} +slope_lat={p[1]} +slope_lon={p[2]} "
            "+ellps=GRS80")
        return (grid.coords[:, 2] - t.transform(lat, lon, h)[2]) / sig[:, 2]

    # the model is linear: a large difference step is exact, and beats the rounding of z
    ref = least_squares(misfit, [0.0, 0.0, 0.0], diff_step=1e-3, xtol=1e-14,
                        ftol=1e-14, gtol=1e-14).x
    assert abs(v["dh"] - ref[0]) < 1e-6
    assert abs(v["slope_lat_arcsec"] - ref[1]) < 1e-6
    assert abs(v["slope_lon_arcsec"] - ref[2]) < 1e-6


def test_check_points_get_residuals_through_the_pipeline():
    from coordfit.excel_addin.jobs import run_job
    from coordfit.excel_addin.settings import validated
    from coordfit.excel_addin.tables import read_table

    gnss, grid, _ = _job(UTM32, n=9)
    rows = [["Name", "Lat", "Lon", "h", "Use"]] + [
        [n, *map(float, c), "N" if n == "P4" else "Y"] for n, c in zip(gnss.names, gnss.coords)]
    used, every = read_table(rows, source="gnss")
    assert len(used) == 8 and len(every) == 9
    settings = validated({"model": "site", "measured_crs": "EPSG:4937",
                          "projection": "EPSG:25832"})
    r = run_job(used, grid, settings, measured_all=every, reference_all=grid)
    assert r.check.source_names == ("P4",) and r.n_common == 8
    via_proj = _pipeline_points(r.proj_string(), gnss.coords[[4]])
    assert np.allclose(r.check.residuals[0], grid.coords[4] - via_proj[0], atol=1e-9)
    assert r.to_dict()["check_points"][0]["dz"] == pytest.approx(r.check.residuals[0, 2])


def test_a_datum_change_is_part_of_the_pipeline():
    """ETRS89 GNSS points on a DHDN Gauss-Krueger grid (EPSG:31467): PROJ's transformation
    (a 7-parameter Helmert through cartesian coordinates) is a step of the pipeline; the
    vertical adjustment works on the heights it gives, on the Bessel ellipsoid."""
    gnss, grid, _ = _job(UTM32)
    r = fit_site(gnss, grid, crs="EPSG:4937", projection="EPSG:31467", vertical="plane")
    assert "Inverse of DHDN to ETRS89" in r.warnings[-1]
    text = r.proj_string()
    assert "+inv +proj=helmert +x=597.1" in text and "+a=6377397.155 +rf=299.1528128" in text
    forward = _pipeline_points(text, gnss.coords)
    assert np.abs(forward - (grid.coords - r.residuals)).max() < 1e-4
    assert np.abs(forward - r.moved(gnss.coords)).max() < 1e-4
    # PROJ inverts the datum's (non-exact) Helmert approximately: below a millimetre
    back = _pipeline_points(text, forward, "INVERSE")
    assert np.abs(back[:, :2] - gnss.coords[:, :2]).max() < 1e-8
    assert np.abs(back[:, 2] - gnss.coords[:, 2]).max() < 1e-3


def test_lat_lon_headers_in_either_order_and_no_matrix(tmp_path):
    gnss, grid = _example()
    swapped = tmp_path / "gnss.csv"
    swapped.write_text("Point,Longitude,Latitude,Height\n" + "".join(
        f"{n},{lon!r},{lat!r},{h!r}\n" for n, (lat, lon, h) in zip(gnss.names,
                                                                   gnss.coords.tolist())))
    code, out, err = cli("fit", swapped, GRID, *SITE, "--json")
    code0, out0, _ = cli("fit", GNSS, GRID, *SITE, "--json")
    assert code == 0 and json.loads(out)["proj_string"] == json.loads(out0)["proj_string"]
    code, out, err = cli("fit", GNSS, GRID, *SITE, "--format", "matrix")
    assert code == 2 and "a site calibration is no 4x4 matrix" in err
    code, out, err = cli("fit", GNSS, GRID, *SITE, "--format", "proj")
    assert code == 0 and out == json.loads(out0)["proj_string"] + "\n"


def test_the_live_script_gives_the_site_report_of_the_cli(tmp_path):
    from openpyxl import load_workbook
    from test_live import FakeBook

    from coordfit.excel_addin.frontends import live

    job = tmp_path / "job.xlsx"
    code, _, err = cli("template", job, "--measured", GNSS, "--reference", GRID, *SITE,
                       "--v-tolerance", "0.01")
    assert code == 0, err
    book = FakeBook(load_workbook(job))
    live.run(book)
    assert not book.app.alerts
    summary = book.sheets["cf_Summary"]
    titles = {summary.cells.get((r, 1)) for r in range(1, 200)}
    assert {"Horizontal adjustment", "Vertical adjustment", "PROJ string"} <= titles
    residuals = book.sheets["cf_Residuals"]
    header = {residuals.cells.get((1, c)): c for c in range(1, 30)}
    code, out, _ = cli("fit", job, job, "--json")
    data = json.loads(out)
    assert data["model"] == "site" and data["vertical"]["mode"] == "plane"
    for k, row in enumerate(data["residuals"]):
        assert residuals.cells[(k + 2, header["dV"])] == pytest.approx(row["dz"], rel=1e-15)
        assert residuals.cells[(k + 2, header["V point test"])] == pytest.approx(
            row["vertical_point_test"]["statistic"], rel=1e-15)


def test_lat_lon_titles_go_into_a_longitude_first_crs_axis_order(tmp_path):
    """OGC:CRS84h holds longitude first: a table titled Lat, Lon or Lon, Lat is put into
    that order (headerless columns stay as given), and gives EPSG:4979's answer."""
    gnss, _ = _example()
    lon_lat = tmp_path / "lon_lat.csv"
    rows = "".join(f"{n},{lon!r},{lat!r},{h!r}\n"
                   for n, (lat, lon, h) in zip(gnss.names, gnss.coords.tolist()))
    lon_lat.write_text("Point,Longitude,Latitude,Height\n" + rows)
    bare = tmp_path / "bare.csv"
    bare.write_text(rows)
    wgs84 = ["--model", "site", "--projection", "EPSG:25832", "--json", "--measured-crs"]
    code, out, err = cli("fit", GNSS, GRID, *wgs84, "EPSG:4979")
    assert code == 0, err
    want = json.loads(out)
    for table in (GNSS, lon_lat, bare):
        code, out, err = cli("fit", table, GRID, *wgs84, "OGC:CRS84h")
        assert code == 0, (table, err)
        got = json.loads(out)
        for key in ("tx", "ty", "rotation_deg", "ds_ppm"):
            assert got["horizontal"][key] == pytest.approx(want["horizontal"][key], abs=1e-9)
        for key in ("dh", "slope_n_ppm", "slope_e_ppm"):
            assert got["vertical"][key] == pytest.approx(want["vertical"][key], abs=1e-9)
        assert np.array([[r["dx"], r["dy"], r["dz"]] for r in got["residuals"]]) == \
            pytest.approx(np.array([[r["dx"], r["dy"], r["dz"]] for r in want["residuals"]]),
                          abs=1e-9)
        assert got["proj_string"].startswith("+proj=pipeline +step +proj=unitconvert")
    from coordfit.engine.pointfile import read_points

    assert read_points(lon_lat).lat_lon_titled and not read_points(bare).lat_lon_titled


def test_titled_points_applied_and_transformed_in_a_longitude_first_crs(tmp_path):
    """The points applied (--apply, the report's Transformed sheet) follow the titles too."""
    from coordfit.excel_addin.jobs import run_job
    from coordfit.excel_addin.present.layout import report_layout
    from coordfit.excel_addin.settings import validated

    base = ["--model", "site", "--projection", "EPSG:25832", "--json", "--apply", GNSS,
            "--measured-crs"]
    code, out, err = cli("fit", GNSS, GRID, *base, "EPSG:4979")
    want = np.array([[p["x"], p["y"], p["z"]] for p in json.loads(out)["applied"]])
    code, out, err = cli("fit", GNSS, GRID, *base, "OGC:CRS84h")
    assert code == 0, err
    got = np.array([[p["x"], p["y"], p["z"]] for p in json.loads(out)["applied"]])
    assert np.abs(got - want).max() < 1e-9
    assert np.abs(want[:, :2] - _example()[1].coords[:, :2]).max() < 0.02
    gnss, grid = _example()
    s = validated({"model": "site", "measured_crs": "OGC:CRS84h", "projection": "EPSG:25832"})
    r = run_job(gnss, grid, s, measured_all=gnss, reference_all=grid)
    transformed = {x.title: x for x in report_layout(r, gnss, settings=s)}["Transformed"]
    assert np.abs(np.array([row[1:4] for row in transformed.rows[1:9]]) - want).max() < 1e-9
    # and coordfit apply with the parameter file
    code, out, err = cli("fit", GNSS, GRID, *base[:-3], "--measured-crs", "OGC:CRS84h")
    params = tmp_path / "site.json"
    params.write_text(out)
    assert json.loads(out)["measured_axis_order"] == "longitude, latitude, height"
    code, out, err = cli("apply", GNSS, "--params", params, "--decimals", "9")
    assert code == 0, err
    assert np.abs(_csv_points(out) - want).max() < 1e-8


def _vertical_blunders(seed, n, blunders):
    gnss, grid, _ = _job(UTM32, n=n, seed=seed)
    coords = grid.coords.copy()
    for k, size in blunders.items():
        coords[k, 2] += size
    return gnss, PointSet.from_array(coords, names=grid.names, label="grid")


def _agree(v):
    """Every point's vertical verdict agrees with its own point test (the test of the
    round that decided it)."""
    stat = np.nan_to_num(v.point_statistic, nan=0.0)
    assert ((stat > v.point_test_critical) == v.outliers).all(), (
        v.point_statistic, v.point_test_critical, v.outliers)


def test_the_vertical_snooping_keeps_each_points_deciding_round():
    """0.6 m and 0.045 m blunders in height: the first is rejected in round 1, the second
    (hidden by the first in round 1) in round 2; each row shows the test of its round."""
    gnss, grid = _vertical_blunders(3, 20, {3: 0.6, 11: 0.045})
    r = fit_site(gnss, grid, crs="EPSG:4937", projection="EPSG:25832", vertical="plane")
    v = r.vertical_fit
    assert np.flatnonzero(v.outliers).tolist() == [3, 11]
    assert v.snooping_round.tolist() == [3 if k not in (3, 11) else 1 if k == 3 else 2
                                         for k in range(20)]
    _agree(v)
    # round 1 is the full adjustment: its critical value is the JSON's point_critical
    assert v.point_test_critical[3] == v.point_critical
    assert v.point_test_critical[11] != v.point_critical
    # every front end's table shows the vertical test of the deciding round
    from coordfit.engine import residual_columns

    rows = r.to_dict()["residuals"]
    assert [row["vertical_verdict"] for row in rows] == [
        "outlier" if k in (3, 11) else "ok" for k in range(20)]
    assert [row["vertical_snooping_round"] for row in rows] == v.snooping_round.tolist()
    assert [row["vertical_point_test"]["critical"] for row in rows] == \
        v.point_test_critical.tolist()
    assert all(row["vertical_point_test"]["outlier"] == (
        row["vertical_point_test"]["statistic"] > row["vertical_point_test"]["critical"])
        for row in rows)
    for front_end in ("text", "sheet", "function"):
        columns, cells = residual_columns.table(r, front_end)
        at = {c.title: i for i, c in enumerate(columns)}
        assert [row[at["V critical"]] for row in cells] == v.point_test_critical.tolist()
        assert [row[at["V round"]] for row in cells] == v.snooping_round.tolist()
        assert [row[at["V verdict"]] for row in cells][11] == "outlier"
        assert cells[11][at["V point test"]] > cells[11][at["V critical"]]


def test_vertical_verdicts_agree_with_their_tests_over_random_sites():
    for trial in range(50):
        rng = np.random.default_rng(trial)
        n = int(rng.integers(8, 25))
        picked = rng.choice(n, size=int(rng.integers(0, 4)), replace=False)
        gnss, grid = _vertical_blunders(trial, n, {int(k): float(rng.choice([-1, 1]) *
                                                                 rng.uniform(0.02, 0.8))
                                                   for k in picked})
        r = fit_site(gnss, grid, crs="EPSG:4937", projection="EPSG:25832", vertical="plane")
        _agree(r.vertical_fit)
        assert r.vertical_fit.snooping_round[r.vertical_fit.outliers].min(initial=1) >= 1


def test_plain_jobs_have_no_vertical_columns():
    from coordfit.engine import fit, residual_columns

    a = PointSet.from_array([[0, 0, 0], [10, 0, 0], [0, 10, 0], [0, 0, 10], [5, 5, 5]],
                            names="abcde")
    r = fit(a, a, model="rigid")
    for front_end in ("text", "sheet", "function"):
        columns, _ = residual_columns.table(r, front_end)
        assert not [c.title for c in columns if c.title.startswith("V ")]
    assert not [k for k in r.to_dict()["residuals"][0] if k.startswith("vertical")]


def test_the_inverse_writes_degrees_to_nine_decimals_unless_told(tmp_path):
    """6 decimals of a degree are about 0.1 m: the inverse of a site calibration writes
    9 (0.1 mm), the forward 6 as before; --decimals is kept when given."""
    params = tmp_path / "site.json"
    code, out, err = cli("fit", GNSS, GRID, *SITE, "--json")
    params.write_text(out)
    gnss, _ = _example()
    on_grid = _pipeline_points(json.loads(out)["proj_string"], gnss.coords)
    grid_file = tmp_path / "grid.csv"
    grid_file.write_text("Name,E,N,H\n" + "".join(
        f"{n},{x!r},{y!r},{z!r}\n" for n, (x, y, z) in zip(gnss.names, on_grid.tolist())))

    def decimals(text):
        return [len(v.partition(".")[2]) for v in text.splitlines()[1].split(",")[1:4]]

    code, out, err = cli("apply", grid_file, "--params", params, "--inverse")
    assert code == 0, err
    assert decimals(out) == [9, 9, 9]
    assert np.abs(_csv_points(out)[:, :2] - gnss.coords[:, :2]).max() < 1e-9
    code, out, err = cli("apply", grid_file, "--params", params, "--inverse", "--decimals", "4")
    assert code == 0 and decimals(out) == [4, 4, 4]
    code, out, err = cli("apply", GNSS, "--params", params)
    assert code == 0 and decimals(out) == [6, 6, 6]
    assert np.abs(_csv_points(out) - on_grid).max() <= 5e-7
