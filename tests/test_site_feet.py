"""Site calibrations onto grids in feet: ``reference_units`` = ``ft`` or ``usft``.

The projection runs in metres; the horizontal and vertical adjustments, the residuals,
the tolerances and the parameters are in the grid's unit; the PROJ pipeline ends with a
unitconvert step to it. A job built with PROJ on a US-feet state plane (EPSG:2236) is
recovered, ``cct`` reproduces its pipeline, a metre job and the same job in feet are one
calibration (every length divided by the foot), and a .dc written in US feet is read by
the independent reader of ``trimble_reference``."""
import json
import shutil
import subprocess

import numpy as np
import pyproj
import pytest
from click.testing import CliRunner
from test_bad_input_corpus import run_case
from trimble_reference import grid as reference_grid
from trimble_reference import parse

from coordfit.engine.pointfile import read_points
from coordfit.engine.points import PointSet
from coordfit.engine.site import fit_site
from coordfit.engine.site.pipeline import StoredPipeline
from coordfit.engine.site.trimble import DcTransform, read_dc
from coordfit.engine.site.trimble_export import calibration_text
from coordfit.excel_addin.frontends.cli import main

from helpers import EXAMPLES

US_FT = 1200.0 / 3937.0
FT = 0.3048
A, RF = 6378137.0, 298.257222101
# the truth of the state-plane job: a plane similarity in US feet, an EPSG 1046 plane
SCALE, ANGLE_DEG, TX, TY = 1.0 + 20e-6, 0.002, 100.0, -50.0
DH_FT, SLOPE_N, SLOPE_E = -80.0, 10e-6, -4e-6
USFT = {"measured": "deg", "reference": "usft", "results": "usft"}


def _florida(n=9, seed=2):
    """GNSS points in Florida (NAD83(2011)) and their grid on NAD83 / Florida East (ftUS,
    EPSG:2236) made with PROJ: the truth above applied to PROJ's grid, in US feet."""
    rng = np.random.default_rng(seed)
    lat = 27.5 + rng.uniform(0, 0.03, n)
    lon = -80.5 + rng.uniform(0, 0.03, n)
    h = 10 + rng.uniform(-3, 3, n)
    e, nn = pyproj.Transformer.from_crs("EPSG:6318", "EPSG:2236").transform(lat, lon)
    t = np.radians(ANGLE_DEG)
    E = SCALE * (np.cos(t) * e - np.sin(t) * nn) + TX
    N = SCALE * (np.sin(t) * e + np.cos(t) * nn) + TY
    # EPSG 1046 about the centre of the points (the fit's origin without weights)
    lat0, lon0 = lat.mean(), lon.mean()
    e2 = (2 - 1 / RF) / RF
    w = 1 - e2 * np.sin(np.radians(lat0)) ** 2
    rho0, nu0 = A * (1 - e2) / w ** 1.5, A / np.sqrt(w)
    offset_m = (SLOPE_N * rho0 * np.radians(lat - lat0)
                + SLOPE_E * nu0 * np.radians(lon - lon0) * np.cos(np.radians(lat)))
    z = h / US_FT + DH_FT + offset_m / US_FT
    names = [f"FL{k + 1}" for k in range(n)]
    return (PointSet.from_array(np.column_stack([lat, lon, h]), names=names),
            PointSet.from_array(np.column_stack([E, N, z]), names=names))


def _csv(header, ps):
    """A point file's text: the header, then a row a point, numbers in full."""
    return header + "\n" + "".join(f"{n},{float(a)!r},{float(b)!r},{float(c)!r}\n"
                                   for n, (a, b, c) in zip(ps.names, ps.coords))


def _fit_florida(**kw):
    gnss, grid = _florida()
    return gnss, grid, fit_site(gnss, grid, crs="EPSG:6319", projection="EPSG:2236",
                                units=USFT, **kw)


def test_a_us_feet_state_plane_job_is_recovered():
    gnss, grid, r = _fit_florida()
    h, v = r.plane.values, r.vertical_fit.values
    assert h["scale"] == pytest.approx(SCALE, abs=1e-11)
    assert h["angle_deg"] == pytest.approx(ANGLE_DEG, abs=1e-9)
    assert h["tx"] == pytest.approx(TX, abs=1e-5) and h["ty"] == pytest.approx(TY, abs=1e-5)
    assert v["dh"] == pytest.approx(DH_FT, abs=1e-6)
    # origins differ by the weighting of the centre only: the slopes are the truth's
    assert v["slope_n_ppm"] == pytest.approx(SLOPE_N * 1e6, abs=1e-5)
    assert v["slope_e_ppm"] == pytest.approx(SLOPE_E * 1e6, abs=1e-5)
    assert np.abs(r.residuals).max() < 1e-6
    np.testing.assert_allclose(r.moved(gnss.coords), grid.coords, rtol=0, atol=1e-6)
    data = r.to_dict()
    assert data["units"] == USFT
    steps = data["proj_string"].split(" +step ")
    assert steps[-1] == "+proj=unitconvert +xy_in=m +xy_out=us-ft +z_in=m +z_out=us-ft"
    assert steps[-2].startswith("+proj=helmert")
    # the pipeline's lengths are in metres: the helmert's x is tx in metres
    helmert = dict(kv.lstrip("+").split("=") for kv in steps[-2].split()[1:])
    assert float(helmert["x"]) == pytest.approx(h["tx"] * US_FT, rel=1e-12)
    # the projection runs in metres: EPSG:2236's tmerc without its conversion to feet
    assert "+x_0=200000.0001016" in data["projection"] and "us-ft" not in data["projection"]
    x, y, z = pyproj.Transformer.from_pipeline(data["proj_string"]).transform(*gnss.coords.T)
    np.testing.assert_allclose(np.column_stack([x, y, z]), grid.coords, rtol=0, atol=1e-6)


@pytest.mark.skipif(shutil.which("cct") is None, reason="PROJ's cct is not installed")
def test_cct_runs_the_pipeline_in_the_grids_unit():
    gnss, grid, r = _fit_florida()
    text = r.to_dict()["proj_string"]
    lines = "\n".join(" ".join(repr(float(v)) for v in row) for row in gnss.coords)
    out = subprocess.run(["cct", "-d", "9", *text.split()], input=lines + "\n",
                         capture_output=True, text=True, check=True).stdout
    got = np.array([[float(v) for v in line.split()[:3]] for line in out.strip().splitlines()])
    np.testing.assert_allclose(got, grid.coords, rtol=0, atol=1e-6)
    back = subprocess.run(["cct", "-I", "-d", "12", *text.split()],
                          input="\n".join(" ".join(repr(float(v)) for v in row)
                                          for row in grid.coords) + "\n",
                          capture_output=True, text=True, check=True).stdout
    again = np.array([[float(v) for v in line.split()[:3]] for line in back.strip().splitlines()])
    np.testing.assert_allclose(again[:, :2], gnss.coords[:, :2], rtol=0, atol=1e-10)
    np.testing.assert_allclose(again[:, 2], gnss.coords[:, 2], rtol=0, atol=1e-6)


@pytest.mark.parametrize("unit, foot", [("ft", FT), ("usft", US_FT)])
@pytest.mark.parametrize("vertical", ["plane", "shift"])
def test_the_same_job_in_feet_is_the_metre_job_over_the_foot(unit, foot, vertical):
    """The bundled job, with its grid (and the grid's sigmas) in feet: every length of
    the calibration is the metre job's over the foot, every ratio and dof the same."""
    gnss = read_points(EXAMPLES / "site_gnss.csv")
    metres = read_points(EXAMPLES / "site_grid.csv")
    sig_m = np.linspace(0.004, 0.011, len(metres))
    gnss = PointSet.from_array(gnss.coords, names=gnss.names, sigmas=np.full(len(gnss), 0.006))
    grid_m = PointSet.from_array(metres.coords, names=metres.names, sigmas=sig_m)
    grid_ft = PointSet.from_array(metres.coords / foot, names=metres.names, sigmas=sig_m / foot)
    kw = {"crs": "EPSG:4937", "projection": "EPSG:25832", "vertical": vertical}
    m = fit_site(gnss, grid_m, **kw)
    f = fit_site(gnss, grid_ft, units={"measured": "deg", "reference": unit, "results": unit},
                 **kw)
    lengths = ("tx", "ty", "dh")
    for key, value in m.values.items():
        want = value / foot if key in lengths else value
        # ds_ppm is (scale - 1) 1e6: 1e-13 of the scale (the round-off of UTM-sized
        # coordinates) is 1e-7 ppm
        assert f.values[key] == pytest.approx(want, rel=1e-9, abs=1e-6 if key == "ds_ppm"
                                              else 1e-9), key
    for key, value in m.std.items():
        want = value / foot if key in lengths else value
        assert f.std[key] == pytest.approx(want, rel=1e-7), key
    # stated sigmas: sigma0 is unitless, the same (to the round-off of millimetre residuals
    # of UTM-sized coordinates); the residuals and MDBs over the foot
    assert f.plane.sigma0 == pytest.approx(m.plane.sigma0, rel=1e-7)
    assert f.vertical_fit.sigma0 == pytest.approx(m.vertical_fit.sigma0, rel=1e-9)
    assert (f.plane.dof, f.vertical_fit.dof) == (m.plane.dof, m.vertical_fit.dof)
    # (northings of 18 million feet: 1e-8 is their round-off)
    np.testing.assert_allclose(f.residuals, m.residuals / foot, rtol=0, atol=1e-8)
    np.testing.assert_allclose(f.vertical_fit.mdb, m.vertical_fit.mdb / foot, rtol=1e-9)
    np.testing.assert_allclose(f.mdb, m.mdb / foot, rtol=1e-9)
    np.testing.assert_allclose(f.moved(gnss.coords), m.moved(gnss.coords) / foot, rtol=0,
                               atol=1e-8)
    pm = m.transformed_precision(gnss.coords, gnss.variances)
    pf = f.transformed_precision(gnss.coords, gnss.variances)
    for a, b in zip(pm, pf):
        for key in ("sx", "sy", "sz"):
            assert b[key] == pytest.approx(a[key] / foot, rel=1e-7)
    stored = StoredPipeline.from_dict(json.loads(json.dumps(f.to_dict())))
    np.testing.assert_allclose(stored.apply(gnss.coords), f.moved(gnss.coords), rtol=0,
                               atol=1e-8)


def test_tolerances_and_the_report_are_in_the_grids_unit(tmp_path):
    """h_tolerance in US feet judges the residuals in US feet; the CLI's JSON names the
    unit and the text labels the lengths with it."""
    gnss, grid = _florida()
    grid = PointSet.from_array(grid.coords + np.array([[0.0, 0.0, 0.0]] * 8 + [[0.09, 0, 0]]),
                               names=grid.names)
    files = {"gnss.csv": _csv("Name,Lat,Lon,h", gnss), "grid.csv": _csv("Name,E,N,Elev", grid)}
    args = ["fit", "{d}/gnss.csv", "{d}/grid.csv", "--model", "site", "--measured-crs",
            "EPSG:6319", "--projection", "EPSG:2236", "--reference-units", "usft"]
    code, out, err = run_case(tmp_path, files, args + ["--json", "--h-tolerance", "0.05"])
    assert code in (0, 1), err
    data = json.loads(out)
    assert data["units"] == USFT
    dh = {row["target"]: row["dH"] for row in data["residuals"]}
    assert max(dh, key=dh.get) == "FL9" and 0.05 < dh["FL9"] < 0.09  # US feet
    assert data["tolerances"]["h_v_tolerance"] == "FAIL: 1 point(s) with dH > 0.05"
    assert data["verdict"]["result"] == "FAIL"
    assert data["verdict"]["reasons"][0]["points"] == ["FL9"]
    code, out, err = run_case(tmp_path, files, args)
    units = {line.split()[0]: line.split()[-1] for line in out.splitlines()
             if line.split()[:1] in (["tx"], ["ty"], ["dh"])}
    assert units == {"tx": "usft", "ty": "usft", "dh": "usft"}, units


@pytest.mark.parametrize("projection", ["EPSG:2236", "local"])
@pytest.mark.parametrize("vertical", ["plane", "shift"])
def test_a_dc_in_us_feet_is_read_by_the_independent_reader(projection, vertical):
    """Export, then the independent reader: the control points and a 5 km grid about the
    site reproduce coordfit's grid to 1e-4 m (in US feet); coordfit's own reader too."""
    gnss, grid = _florida()
    r = fit_site(gnss, grid, crs="EPSG:6319", projection=projection, vertical=vertical,
                 units=USFT)
    data = json.loads(json.dumps(r.to_dict()))
    text = calibration_text(data)
    assert text.splitlines()[0].endswith("030000")  # the header's unit: US survey foot
    lat0, lon0 = data["calibration_area"]["lat"], data["calibration_area"]["lon"]
    steps = np.linspace(-2500.0, 2500.0, 11) / 111_200.0
    dlat, dlon = np.meshgrid(steps, steps / np.cos(np.radians(lat0)))
    square = np.column_stack([lat0 + dlat.ravel(), lon0 + dlon.ravel(), np.full(dlat.size, 8.0)])
    stored = StoredPipeline.from_dict(data)
    dc = parse(text)
    for points in (gnss.coords, square):
        want = stored.apply(points)
        got = np.array([reference_grid(dc, *p) for p in points])
        assert np.abs(got - want).max() * US_FT < 1e-4
        own = DcTransform(read_dc(text), None).apply(points)
        assert np.abs(own - want).max() * US_FT < 1e-4
    # the points keep their feet: records 69 are the grid as given
    points = {p.name: p for p in read_dc(text).points}
    np.testing.assert_allclose([points[n].grid[1] for n in grid.names], grid.coords[:, 0],
                               rtol=0, atol=1e-6)


def test_coordfit_export_and_apply_in_feet(tmp_path):
    """The command line: fit --json, export --out site.dc, apply --params site.dc, and
    apply --params site.json give the same grid points, in US feet."""
    gnss, grid, r = _fit_florida()
    (tmp_path / "site.json").write_text(json.dumps(r.to_dict()))
    (tmp_path / "pts.csv").write_text(_csv("Name,Lat,Lon,h", gnss))
    runner = CliRunner()
    out = runner.invoke(main, ["export", str(tmp_path / "site.json"), "--out",
                               str(tmp_path / "site.dc")])
    assert out.exit_code == 0, out.output
    by_dc = runner.invoke(main, ["apply", str(tmp_path / "pts.csv"), "--params",
                                 str(tmp_path / "site.dc"), "--json"])
    by_json = runner.invoke(main, ["apply", str(tmp_path / "pts.csv"), "--params",
                                   str(tmp_path / "site.json"), "--json"])
    assert by_dc.exit_code == 0 and by_json.exit_code == 0, (by_dc.output, by_json.output)
    a, b = json.loads(by_dc.stdout), json.loads(by_json.stdout)
    assert a["units"] == b["units"] == {"measured": "deg", "reference": "usft"}
    pa = np.array([[p[k] for k in ("x", "y", "z")] for p in a["applied"]])
    pb = np.array([[p[k] for k in ("x", "y", "z")] for p in b["applied"]])
    assert np.abs(pa - pb).max() * US_FT < 1e-4
    np.testing.assert_allclose(pb, grid.coords, rtol=0, atol=1e-6)
