"""The user's frame for 3D jobs: settings measured_crs and reference_crs (geographic or
geocentric, through pyproj), the PROJ pipeline from one to the other (pyproj and
``cct``), and the residuals dE, dN, dU of a geocentric reference in every table."""
import json
import os
import shutil
import subprocess

os.environ.setdefault("XLWINGS_ON_SERVER", "true")
os.environ.setdefault("XLWINGS_LICENSE_KEY", "noncommercial")

import numpy as np  # noqa: E402
import pyproj  # noqa: E402
import pytest  # noqa: E402
from test_bad_input_corpus import run_case  # noqa: E402

from coordfit import engine  # noqa: E402
from coordfit.excel_addin.frontends import udf_core  # noqa: E402
from coordfit.excel_addin.jobs import run_job  # noqa: E402
from coordfit.excel_addin.present.chart_layout import charts_sheet  # noqa: E402
from coordfit.excel_addin.present.frame_layout import frame_rows  # noqa: E402
from coordfit.excel_addin.present.layout import report_layout  # noqa: E402
from coordfit.excel_addin.present.textreport import summary_lines  # noqa: E402
from coordfit.excel_addin.settings import validated  # noqa: E402

from helpers import point_sets, published  # noqa: E402

# ETRS89 geographic (lat, lon, h) <-> geocentric, GRS80, written out for the truth
CART = pyproj.Transformer.from_pipeline(
    "+proj=pipeline +step +proj=axisswap +order=2,1 "
    "+step +proj=unitconvert +xy_in=deg +xy_out=rad +step +proj=cart +ellps=GRS80")
TRUTH = {"tx": 2.5, "ty": -1.2, "tz": 3.1, "rx_arcsec": 0.8, "ry_arcsec": -0.5,
         "rz_arcsec": 1.2, "ds_ppm": 4.5}
HELMERT = pyproj.Transformer.from_pipeline(
    "+proj=helmert +x=2.5 +y=-1.2 +z=3.1 +rx=0.8 +ry=-0.5 +rz=1.2 +s=4.5 "
    "+convention=position_vector +exact")
N_POINTS = 15
NOISE_M = 0.005
GEO = ["--model", "similarity", "--measured-crs", "EPSG:4937", "--reference-crs", "EPSG:4937"]


def geocentric(lat_lon_h):
    x, y, z = CART.transform(*np.asarray(lat_lon_h, dtype=float).T)
    return np.column_stack([x, y, z])


def geographic(xyz):
    lat, lon, h = CART.transform(*np.asarray(xyz, dtype=float).T, direction="INVERSE")
    return np.column_stack([lat, lon, h])


def truth_job(noise=NOISE_M, seed=3):
    """Measured ETRS89 points (lat, lon, h) and the reference made with PROJ's Helmert
    (geocentric noise of ``noise`` metres), both geographic."""
    rng = np.random.default_rng(seed)
    measured = np.column_stack([48.7 + rng.uniform(-0.3, 0.3, N_POINTS),
                                9.1 + rng.uniform(-0.4, 0.4, N_POINTS),
                                rng.uniform(200.0, 900.0, N_POINTS)])
    x, y, z = HELMERT.transform(*geocentric(measured).T)
    moved = np.column_stack([x, y, z]) + rng.normal(0.0, noise, (N_POINTS, 3))
    return measured, geographic(moved)


def csv(points, header="Name,Lat,Lon,h"):
    return header + "\n" + "".join(f"P{k},{float(a)!r},{float(b)!r},{float(c)!r}\n"
                                   for k, (a, b, c) in enumerate(points))


def fitted_json(tmp_path, measured, reference, extra=()):
    code, out, err = run_case(tmp_path, {"m.csv": csv(measured), "r.csv": csv(reference)},
                              ["fit", "{d}/m.csv", "{d}/r.csv", *GEO, "--json", *extra])
    assert code == 0, err
    return json.loads(out)


def enu_matrix(lat, lon):
    """The textbook rotation from geocentric vectors to east, north, up."""
    p, q = np.radians(lat), np.radians(lon)
    return np.array([[-np.sin(q), np.cos(q), 0.0],
                     [-np.sin(p) * np.cos(q), -np.sin(p) * np.sin(q), np.cos(p)],
                     [np.cos(p) * np.cos(q), np.cos(p) * np.sin(q), np.sin(p)]])


# ---------------------------------------------------------------------- (a) a real Helmert
def test_a_helmert_between_etrs89_geographic_points_is_recovered(tmp_path):
    measured, reference = truth_job()
    data = fitted_json(tmp_path, measured, reference)
    values, std = data["parameters"], data["std"]
    for key, true in TRUTH.items():
        assert abs(values[key] - true) <= 3 * std[key], (key, values[key], true, std[key])
    assert data["frame"]["measured_crs"] == data["frame"]["reference_crs"] == "EPSG:4937"
    assert data["proj_string"].startswith("+proj=pipeline +step +proj=axisswap +order=2,1")
    assert "+step +inv +proj=cart" in data["proj_string"]
    # the pipeline reproduces the reference points to the noise
    lat, lon, h = pyproj.Transformer.from_pipeline(data["proj_string"]).transform(*measured.T)
    gap = np.linalg.norm(geocentric(np.column_stack([lat, lon, h])) - geocentric(reference),
                         axis=1)
    assert gap.max() < 6 * NOISE_M
    assert data["rms"] == pytest.approx(np.sqrt(np.mean(gap ** 2)), rel=1e-6)


def _noise_free(tmp_path):
    measured, reference = truth_job(noise=0.0)
    return measured, reference, fitted_json(tmp_path, measured, reference)


def test_the_pipeline_reproduces_noise_free_reference_points_in_pyproj(tmp_path):
    measured, reference, data = _noise_free(tmp_path)
    for key, true in TRUTH.items():
        assert data["parameters"][key] == pytest.approx(true, abs=1e-5)
    out = np.column_stack(pyproj.Transformer.from_pipeline(data["proj_string"]).transform(
        *measured.T))
    gap = np.linalg.norm(geocentric(out) - geocentric(reference), axis=1)
    assert gap.max() < 1e-6


@pytest.mark.skipif(shutil.which("cct") is None, reason="PROJ's cct is not installed")
def test_cct_runs_the_pipeline_to_the_reference_points(tmp_path):
    measured, reference, data = _noise_free(tmp_path)
    lines = "\n".join(" ".join(repr(float(v)) for v in row) for row in measured)
    out = subprocess.run(["cct", "-d", "12", *data["proj_string"].split()],
                         input=lines + "\n", capture_output=True, text=True, check=True)
    got = np.array([[float(v) for v in line.split()[:3]] for line in out.stdout.splitlines()
                    if line.strip()])
    gap = np.linalg.norm(geocentric(got) - geocentric(reference), axis=1)
    assert gap.max() < 1e-6


def test_apply_with_the_stored_parameters_runs_the_pipeline(tmp_path):
    measured, reference, data = _noise_free(tmp_path)
    files = {"params.json": json.dumps(data), "p.csv": csv(measured)}
    code, out, err = run_case(tmp_path, files, ["apply", "{d}/p.csv", "--params",
                                                "{d}/params.json", "--decimals", "10"])
    assert code == 0, err
    got = np.array([[float(v) for v in line.split(",")[1:4]]
                    for line in out.strip().splitlines()[1:]])
    assert np.linalg.norm(geocentric(got) - geocentric(reference), axis=1).max() < 1e-4
    # and back
    files = {"params.json": json.dumps(data), "q.csv": csv(reference)}
    code, out, err = run_case(tmp_path, files, ["apply", "{d}/q.csv", "--params",
                                                "{d}/params.json", "--inverse",
                                                "--decimals", "10"])
    assert code == 0, err
    back = np.array([[float(v) for v in line.split(",")[1:4]]
                     for line in out.strip().splitlines()[1:]])
    assert np.linalg.norm(geocentric(back) - geocentric(measured), axis=1).max() < 1e-4


def test_an_edited_stored_pipeline_is_refused(tmp_path):
    _, _, data = _noise_free(tmp_path)
    data["proj_string"] = data["proj_string"].replace("+proj=helmert +x=", "+proj=helmert +x=1")
    code, _, err = run_case(tmp_path, {"params.json": json.dumps(data), "p.csv": csv([[48.7, 9.1,
                                                                                    300.0]])},
                            ["apply", "{d}/p.csv", "--params", "{d}/params.json"])
    assert code == 2 and "proj_string disagrees with its parameters" in err


def test_longitude_first_crs_and_lat_lon_titles():
    """Columns titled lat, lon go into a longitude-first CRS's order (OGC:CRS84h)."""
    measured, reference = truth_job(noise=0.0)
    m = engine.PointSet.from_rows([["Name", "Lat", "Lon", "h"],
                                   *[[f"P{k}", *row] for k, row in enumerate(measured)]])
    r = engine.PointSet.from_array(reference[:, [1, 0, 2]], names=m.names)
    result = run_job(m, r, validated({"model": "similarity", "measured_crs": "OGC:CRS84h",
                                      "reference_crs": "OGC:CRS84h"}))
    assert result.values["ds_ppm"] == pytest.approx(TRUTH["ds_ppm"], abs=1e-5)
    moved = result.moved(result.measured_points(m).coords)
    np.testing.assert_allclose(moved[:, :2], reference[:, [1, 0]], atol=1e-9)


# ---------------------------------------------------------------------- (b) ECEF: dE, dN, dU
def ecef_job(seed=5):
    measured, reference = truth_job(seed=seed)
    rng = np.random.default_rng(seed)
    m, r = geocentric(measured), geocentric(reference)
    names = [f"P{k}" for k in range(N_POINTS)]
    m_all = engine.PointSet.from_array(np.vstack([m, m[:1] + 7.0]), names=[*names, "C1"])
    r_all = engine.PointSet.from_array(np.vstack([r, r[:1] + 7.0 + rng.normal(0, 0.01, 3)]),
                                       names=[*names, "C1"])
    return m_all, r_all


def _checked_enu(result, rows, residuals, centroid):
    lat, lon, _ = geographic(centroid[None])[0]
    R = enu_matrix(lat, lon)
    enu = residuals @ R.T
    for k, row in enumerate(rows):
        assert [row["dE"], row["dN"], row["dU"]] == pytest.approx(enu[k].tolist(), abs=1e-12)
        assert row["dH"] == pytest.approx(np.hypot(row["dE"], row["dN"]), abs=1e-12)
        assert row["ds"] ** 2 == pytest.approx(row["dE"] ** 2 + row["dN"] ** 2
                                               + row["dU"] ** 2, abs=1e-12)
    return enu


@pytest.mark.parametrize("settings", [{"model": "similarity"},
                                      {"model": "similarity", "reference_crs": "EPSG:4936"}])
def test_a_geocentric_reference_adds_de_dn_du_everywhere(settings):
    m_all, r_all = ecef_job()
    used = list(range(N_POINTS))
    s = validated(settings)
    result = run_job(m_all.subset(used), r_all.subset(used), s, measured_all=m_all,
                     reference_all=r_all)
    data = json.loads(json.dumps(result.to_dict()))
    centroid = result.target_coords.mean(axis=0)
    enu = _checked_enu(result, data["residuals"], result.residuals, centroid)
    _checked_enu(result, data["check_points"], result.check.residuals, centroid)
    assert (data["local_frame"]["how"] == "recognised") == ("reference_crs" not in settings)
    if "reference_crs" not in settings:
        assert any("6,300-6,400 km from the origin" in n for n in data["notes"])
    # the Residuals sheet
    sheet = next(x for x in report_layout(result, m_all, settings=s) if x.title == "Residuals")
    head = sheet.rows[0]
    for col, k in (("dE", 0), ("dN", 1), ("dU", 2)):
        j = head.index(col)
        assert [sheet.rows[i + 1][j] for i in range(N_POINTS)] == pytest.approx(
            enu[:, k].tolist(), abs=1e-12)
    j = head.index("dH")
    assert [sheet.rows[i + 1][j] for i in range(N_POINTS)] == pytest.approx(
        np.hypot(enu[:, 0], enu[:, 1]).tolist(), abs=1e-12)
    # the text table
    text = summary_lines(result, decimals=6)
    header = next(line for line in text if line.startswith("measured"))
    assert "dE" in header.split() and "dU" in header.split()
    # CF_RESIDUALS
    cells = lambda ps: [["Name", "X", "Y", "Z"]] + [[n, *map(float, c)] for n, c in  # noqa: E731
                                                     zip(ps.names, ps.coords)]
    udf_core._cached_fit.cache_clear()
    settings_range = [["Setting", "Value"], *[[k, v] for k, v in settings.items()]]
    table = udf_core.residual_table(cells(m_all.subset(used)), cells(r_all.subset(used)),
                                    settings=settings_range)
    udf_core._cached_fit.cache_clear()
    for col, k in (("dE", 0), ("dN", 1), ("dU", 2)):
        j = table[0].index(col)
        assert [table[i + 1][j] for i in range(N_POINTS)] == pytest.approx(
            enu[:, k].tolist(), abs=1e-12)
    # the charts: plan in E, N; heights dU
    charts = charts_sheet(result, s)
    assert charts.charts[0].x_title.startswith("E") and charts.charts[0].y_title.startswith("N")
    assert charts.charts[3].title.startswith("Height residual dU")
    assert [row[0] for row in frame_rows(result)][-1] == "Residual frame"


def test_plain_coordinates_get_no_local_frame():
    m_all, r_all = ecef_job()
    shift = np.array([4.0e6, 0.0, 0.0])
    m = engine.PointSet.from_array(m_all.coords - shift, names=m_all.names)
    r = engine.PointSet.from_array(r_all.coords - shift, names=r_all.names)
    result = run_job(m, r, validated({"model": "similarity"}))
    assert result.local_frame is None and "dE" not in result.to_dict()["residuals"][0]
    np.testing.assert_array_equal(result.dh, np.hypot(result.residuals[:, 0],
                                                      result.residuals[:, 1]))


# ---------------------------------------------------------------------- (c) Stuttgart
def test_stuttgart_with_a_geocentric_reference():
    ds = published("stuttgart_7pt_local_to_wgs84")
    ref = ds["computed_here"]
    result = run_job(*point_sets(ds), validated({"model": "similarity", "solver": "lsq",
                                                 "reference_crs": "EPSG:4978"}))
    T = result.transform
    np.testing.assert_allclose(T.translation, ref["t"], atol=1e-4)
    assert T.scale == pytest.approx(ref["scale"], abs=1e-10)
    np.testing.assert_allclose(T.rotation, ref["R"], atol=1e-11)
    assert result.sigma0 == pytest.approx(ref["sigma0"], rel=1e-6)
    assert result.rms == pytest.approx(ref["rms_3d"], rel=1e-6)
    rows = result.to_dict()["residuals"]
    published_rows = {row["name"]: row for row in ref["residuals_dst_minus_fit"]}
    for row in rows:
        want = published_rows[row["target"]]
        assert [row["dx"], row["dy"], row["dz"]] == pytest.approx(
            [want["dX"], want["dY"], want["dZ"]], abs=6e-5)
        assert np.sqrt(row["dE"] ** 2 + row["dN"] ** 2 + row["dU"] ** 2) == pytest.approx(
            want["dS"], abs=1e-4)
        assert row["dH"] == pytest.approx(np.hypot(row["dE"], row["dN"]), abs=1e-12)
    assert result.local_frame.ellipsoid == "WGS 84"
    assert result.local_frame.lat == pytest.approx(48.80, abs=0.01)  # Stuttgart
    assert result.local_frame.lon == pytest.approx(9.23, abs=0.01)


# ---------------------------------------------------------------------- (d) bad input
MEASURED, REFERENCE = truth_job(noise=0.0)
GEO_PAIR = {"m.csv": csv(MEASURED), "r.csv": csv(REFERENCE)}
FIT = ["fit", "{d}/m.csv", "{d}/r.csv"]
CASES = [
    ("projected-reference-crs", GEO_PAIR, FIT + ["--measured-crs", "EPSG:4937",
                                                 "--reference-crs", "EPSG:25832"], 2,
     "setting reference_crs is 'EPSG:25832' (ETRS89 / UTM zone 32N): a projected CRS (a "
     "grid); a 3D model works on geographic or geocentric coordinates"),
    ("projected-reference-crs-hint", GEO_PAIR, FIT + ["--reference-crs", "EPSG:25832"], 2,
     "or use model = site to calibrate GNSS points onto a grid (--model site)"),
    ("unknown-reference-crs", GEO_PAIR, FIT + ["--reference-crs", "EPSG:999999"], 2,
     "setting reference_crs is 'EPSG:999999': PROJ does not know this CRS"),
    ("vertical-reference-crs", GEO_PAIR, FIT + ["--reference-crs", "EPSG:5703"], 2,
     "setting reference_crs is 'EPSG:5703' (NAVD88 height): it is neither geographic nor "
     "geocentric"),
    ("lat-lon-titled-without-crs", GEO_PAIR, FIT, 2,
     "the measured points' columns are titled latitude and longitude, but setting "
     "measured_crs is blank, so they would be fitted as plain coordinates: set measured_crs "
     "(e.g. EPSG:4937), or use model = site to calibrate GNSS points onto a grid "
     "(--measured-crs EPSG:4937)"),
    ("lat-lon-titled-reference-without-crs", GEO_PAIR, FIT + ["--measured-crs", "EPSG:4937"],
     2, "the reference points' columns are titled latitude and longitude, but setting "
        "reference_crs is blank"),
    ("helmert2d-with-crs", GEO_PAIR, FIT + GEO[2:] + ["--model", "helmert2d"], 2,
     "setting measured_crs is 'EPSG:4937': the helmert2d model works on plane coordinates"),
    ("measured-units-beside-crs", GEO_PAIR, FIT + GEO + ["--measured-units", "mm"], 2,
     "setting measured_units is 'mm': the table's CRS (setting measured_crs) states its units"),
    ("site-with-reference-crs", GEO_PAIR, FIT + ["--model", "site", "--measured-crs",
                                                 "EPSG:4937", "--reference-crs", "EPSG:4937"],
     2, "setting reference_crs is 'EPSG:4937': the site model's reference is its grid"),
    ("latitude-beyond-the-pole", {"m.csv": csv(np.vstack([MEASURED[:-1], [[95.0, 9.0, 1.0]]])),
                                  "r.csv": csv(REFERENCE)}, FIT + GEO, 2,
     "latitude 95 is outside -90..90"),
]


@pytest.mark.parametrize("files, args, code, message", [c[1:] for c in CASES],
                         ids=[c[0] for c in CASES])
def test_bad_frame_input(tmp_path, files, args, code, message):
    exit_code, _, err = run_case(tmp_path, files, args)
    assert exit_code == code, err
    assert message in err
    assert "--reference-crs" not in err or "(--" in err  # flags only in the CLI's hints


# ---------------------------------------------------------------------- two datums
def _etrs89_to_dhdn():
    """PROJ's own 7-parameter datum transformation from ETRS89 (EPSG:4937) to DHDN
    (EPSG:4314, Bessel), the inverse of EPSG's "DHDN to ETRS89 (3)"."""
    from pyproj.transformer import TransformerGroup

    group = TransformerGroup("EPSG:4937", pyproj.CRS("EPSG:4314").to_3d())
    return next(t for t in group.transformers if t.description == "Inverse of DHDN to ETRS89 (3)")


def test_a_datum_transformation_between_two_geographic_crss_is_the_inverse_helmert(tmp_path):
    """The reference made by PROJ on another datum (Bessel): the 7 parameters come back
    as the inverse of the published ones (x 597.1, y 71.4, z 412.1 m, rx 0.894, ry 0.068,
    rz -1.563 arc-seconds, 7.58 ppm, position vector), and the pipeline, run by pyproj,
    reproduces the reference points."""
    tr = _etrs89_to_dhdn()
    rng = np.random.default_rng(1)
    lat, lon, h = (50 + rng.uniform(-0.3, 0.3, 12), 9 + rng.uniform(-0.4, 0.4, 12),
                   rng.uniform(100, 500, 12))
    ref = np.column_stack(tr.transform(lat, lon, h))
    files = {"m.csv": csv(np.column_stack([lat, lon, h])), "r.csv": csv(ref)}
    code, out, err = run_case(tmp_path, files, [
        "fit", "{d}/m.csv", "{d}/r.csv", "--model", "similarity", "--measured-crs",
        "EPSG:4937", "--reference-crs", "EPSG:4314", "--json"])
    assert code == 0, err
    d = json.loads(out)
    p = d["parameters"]
    # the inverse of a small-angle Helmert is one to the second order of its angles
    assert p["rx_arcsec"] == pytest.approx(-0.894, abs=1e-3)
    assert p["ry_arcsec"] == pytest.approx(-0.068, abs=1e-3)
    assert p["rz_arcsec"] == pytest.approx(1.563, abs=1e-3)
    assert p["ds_ppm"] == pytest.approx(-7.58, abs=1e-3)
    for key, value in (("tx", -597.1), ("ty", -71.4), ("tz", -412.1)):
        assert p[key] == pytest.approx(value, abs=0.05)
    assert d["rms"] < 1e-5
    got = np.column_stack(pyproj.Transformer.from_pipeline(d["proj_string"]).transform(
        lat, lon, h))
    bessel = pyproj.Transformer.from_pipeline("+proj=pipeline +step +proj=axisswap "
                                              "+order=2,1 +step +proj=unitconvert +xy_in=deg "
                                              "+xy_out=rad +step +proj=cart +ellps=bessel")
    gap = np.linalg.norm(np.column_stack(bessel.transform(*got.T))
                         - np.column_stack(bessel.transform(*ref.T)), axis=1)
    assert gap.max() < 1e-5
