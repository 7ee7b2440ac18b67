"""A fit between CRSs, or with a geocentric reference, as every front end shows it: the
vertical tolerance judges dU, CF_TRANSFORM_PARAMS refuses what its table cannot rebuild,
apply writes latitudes to 0.1 mm; and a small local site grid goes back through its
calibration."""
from __future__ import annotations

import json

import numpy as np
import pytest
from test_bad_input_corpus import run_case
from test_frames import csv, enu_matrix, geocentric, truth_job

from coordfit.excel_addin.frontends import udf_core

GEO = ["--model", "similarity", "--measured-crs", "EPSG:4937", "--reference-crs", "EPSG:4936"]


def _geocentric_job(up=0.04):
    """ETRS89 points and their geocentric reference, one point 4 cm up (in its own
    local frame) beyond millimetre scatter."""
    measured, reference = truth_job(noise=0.0)
    ref = geocentric(reference)
    rng = np.random.default_rng(7)
    ref = ref + rng.normal(0.0, 0.002, ref.shape)
    lat, lon = reference[2, 0], reference[2, 1]
    ref[2] += up * enu_matrix(lat, lon)[2]
    return measured, ref


def _files(measured, ref):
    return {"m.csv": csv(measured), "r.csv": csv(ref, header="Name,X,Y,Z")}


def test_the_vertical_tolerance_of_a_geocentric_reference_judges_du(tmp_path):
    measured, ref = _geocentric_job()
    code, out, err = run_case(tmp_path, _files(measured, ref), [
        "fit", "{d}/m.csv", "{d}/r.csv", *GEO, "--v-tolerance",
        "0.02", "--json"])
    assert code == 0, err
    d = json.loads(out)
    du = {r["target"]: r["dU"] for r in d["residuals"]}
    over = sorted(k for k, v in du.items() if abs(v) > 0.02)
    assert d["tolerances"]["h_v_tolerance"].startswith("FAIL")
    assert f"{len(over)} point(s) with |dU| > 0.02" in d["tolerances"]["h_v_tolerance"]
    reason = next(r for r in d["verdict"]["reasons"] if r["kind"] == "h_v_tolerance")
    assert reason["points"] == over and "|dU| 0.02" in reason["detail"]


def test_cf_transform_params_refuses_a_table_of_a_fit_between_crss():
    measured, ref = _geocentric_job(up=0.0)
    m = [["Name", "Lat", "Lon", "h"]] + [[f"P{k}", *map(float, p)] for k, p in
                                         enumerate(measured)]
    r = [["Name", "X", "Y", "Z"]] + [[f"P{k}", *map(float, p)] for k, p in enumerate(ref)]
    settings = [["measured_crs", "EPSG:4937"], ["reference_crs", "EPSG:4936"]]
    table = udf_core.fit_table(m, r, "similarity", settings=settings)
    rows = {row[0]: row[1] for row in table}
    assert rows["measured_crs"] == "EPSG:4937" and rows["proj_string"].startswith("+proj=")
    with pytest.raises(udf_core.ExcelFunctionError) as err:
        udf_core.transform_with_params(m, table)
    assert ("the parameter table is of a fit between CRSs (measured_crs EPSG:4937, "
            "reference_crs EPSG:4936)") in str(err.value)
    # CF_TRANSFORM with the same ranges moves the points as the stored JSON does
    moved = udf_core.transform_points(m, m, r, "similarity", settings)
    got = np.array([row[1:4] for row in moved[1:]], dtype=float)
    assert np.abs(got - ref).max() < 0.01


def test_apply_writes_latitudes_to_nine_decimals_into_a_geographic_crs(tmp_path):
    measured, ref = _geocentric_job(up=0.0)
    files = _files(measured, ref)
    code, out, err = run_case(tmp_path, files, ["fit", "{d}/m.csv", "{d}/r.csv", *GEO,
                                                "--json"])
    assert code == 0, err
    (tmp_path / "p.json").write_text(out)
    code, out, err = run_case(tmp_path, {}, ["apply", "{d}/r.csv", "--params", "{d}/p.json",
                                             "--inverse"], inputs=["r.csv", "p.json"])
    assert code == 0, err
    lat = out.splitlines()[1].split(",")[1]
    assert len(lat.split(".")[1]) == 9
    back = np.array([[float(v) for v in line.split(",")[1:]] for line in out.splitlines()[1:]])
    assert np.abs(back[:, :2] - measured[:, :2]).max() < 1e-7


def test_a_small_local_site_grid_goes_back_through_its_calibration(tmp_path):
    """A 120 m site whose grid has its origin among the points (|x|, |y| < 90, titled X,
    Y, Z): its own grid points are grid points, not latitudes and longitudes."""
    import pyproj

    rng = np.random.default_rng(4)
    lat = 47.4 + rng.uniform(-0.0005, 0.0005, 7)
    lon = 8.5 + rng.uniform(-0.0007, 0.0007, 7)
    h = 420.0 + rng.uniform(-2, 2, 7)
    tm = pyproj.Transformer.from_pipeline("+proj=tmerc +lat_0=47.4 +lon_0=8.5 +ellps=GRS80")
    e, n = tm.transform(lon, lat)
    names = [f"S{k}" for k in range(7)]

    def table(header, cols):
        return header + "\n" + "".join(f"{nm}," + ",".join(repr(float(c)) for c in row) + "\n"
                                       for nm, row in zip(names, np.column_stack(cols)))

    files = {"g.csv": table("Name,Lat,Lon,h", [lat, lon, h]),
             "grid.csv": table("Name,X,Y,Z", [e, n, h - 48.0])}
    code, out, err = run_case(tmp_path, files, ["fit", "{d}/g.csv", "{d}/grid.csv", "--model",
                                                "site", "--measured-crs", "EPSG:4937",
                                                "--json"])
    assert code == 0, err
    assert np.abs(np.column_stack([e, n])).max() < 90.0
    (tmp_path / "s.json").write_text(out)
    code, out, err = run_case(tmp_path, {}, ["apply", "{d}/grid.csv", "--params",
                                             "{d}/s.json", "--inverse"],
                              inputs=["grid.csv", "s.json"])
    assert code == 0, err
    back = np.array([[float(v) for v in line.split(",")[1:]] for line in out.splitlines()[1:]])
    assert np.abs(back[:, 0] - lat).max() < 1e-8 and np.abs(back[:, 1] - lon).max() < 1e-8


def test_a_geocentric_crs_refuses_columns_titled_latitude_and_longitude(tmp_path):
    measured, ref = _geocentric_job(up=0.0)
    files = {"m.csv": csv(measured), "r.csv": csv(ref, header="Name,X,Y,Z")}
    code, _, err = run_case(tmp_path, files, [
        "fit", "{d}/m.csv", "{d}/r.csv", "--model", "similarity", "--measured-crs",
        "EPSG:4936", "--reference-crs", "EPSG:4936"])
    assert code == 2
    assert ("m.csv: the columns are titled latitude and longitude, but setting measured_crs = "
            "'EPSG:4936' is geocentric (X, Y, Z in metres)") in err


def test_a_small_object_at_geocentric_size_is_not_one_place():
    """A 20 cm object measured in ECEF: its points are not 'at the same place'."""
    from coordfit import engine

    rng = np.random.default_rng(2)
    local = rng.uniform(-0.1, 0.1, (6, 3))
    origin = np.array([4157222.5, 664789.3, 4774952.1])
    a = engine.PointSet.from_array(origin + local)
    b = engine.PointSet.from_array(origin + local + [0.5, -0.2, 0.1])
    r = engine.fit(a, b, model="rigid")
    assert r.rms < 1e-6


def test_a_fit_between_crss_gives_no_point_precision_in_any_front_end(tmp_path):
    """fit --apply and apply --params agree: no sX, sY, sZ for a fit between CRSs."""
    measured, ref = _geocentric_job(up=0.0)
    files = {**_files(measured, ref), "new.csv": csv(measured[:3])}
    code, out, err = run_case(tmp_path, files, ["fit", "{d}/m.csv", "{d}/r.csv", *GEO,
                                                "--apply", "{d}/new.csv", "--json"])
    assert code == 0, err
    d = json.loads(out)
    assert all("sx" not in row for row in d["applied"])
    (tmp_path / "p.json").write_text(out)
    code, out, err = run_case(tmp_path, {}, ["apply", "{d}/new.csv", "--params", "{d}/p.json",
                                             "--json"], inputs=["new.csv", "p.json"])
    assert code == 0, err
    applied = json.loads(out)["applied"]
    assert all("sx" not in row for row in applied)
    np.testing.assert_allclose([[r["x"], r["y"], r["z"]] for r in applied],
                               [[r["x"], r["y"], r["z"]] for r in d["applied"]], rtol=0,
                               atol=1e-6)
