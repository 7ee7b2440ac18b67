"""Use marks H and V in a site calibration: a point in the horizontal adjustment only (H)
or in the vertical one only (V), Trimble's use flags.

The horizontal adjustment is checked against a plane similarity solved here with numpy
on pyproj's projection of the Y and H points, the vertical one against the EPSG 1046
plane solved here on the Y and V points; a blunder in a point's unused component changes
nothing; the dofs are 2 n_H - 4 and n_V - 3 (n_V - 1 for a shift)."""
from dataclasses import replace

import numpy as np
import pyproj
import pytest
from click.testing import CliRunner
from test_bad_input_corpus import run_case

from coordfit.engine.errors import InputError
from coordfit.engine.points import PointSet
from coordfit.engine.site import fit_site
from coordfit.excel_addin.frontends.cli import main

from helpers import EXAMPLES

UTM32 = "EPSG:25832"
MARKS = ("Y", "H", "Y", "V", "Y", "H", "Y", "V", "Y", "Y")
A, RF = 6378137.0, 298.257222101  # GRS80


def _job(n=10, seed=3, noise=0.004):
    """Latitude, longitude, height of n points and their grid (a local grid on UTM 32:
    35 ppm, 0.05 degrees, offsets, an inclined vertical plane), with noise."""
    rng = np.random.default_rng(seed)
    lat = 50.1 + rng.uniform(0, 0.02, n)
    lon = 8.66 + rng.uniform(0, 0.03, n)
    h = 150 + rng.uniform(-5, 5, n)
    e, nn = pyproj.Transformer.from_crs("EPSG:4937", UTM32).transform(lat, lon, h)[:2]
    s, t = 1 + 35e-6, np.radians(0.05)
    E = s * (np.cos(t) * e - np.sin(t) * nn) - 475000 + rng.normal(0, noise, n)
    N = s * (np.sin(t) * e + np.cos(t) * nn) - 5545000 + rng.normal(0, noise, n)
    z = h - 47.9 + 1e-5 * (lat - 50.11) * 111e3 + rng.normal(0, noise, n)
    names = [f"P{k + 1}" for k in range(n)]
    return (PointSet.from_array(np.column_stack([lat, lon, h]), names=names),
            PointSet.from_array(np.column_stack([E, N, z]), names=names))


def _fit(gnss, grid, **kw):
    return fit_site(gnss, grid, crs="EPSG:4937", projection=UTM32, **kw)


def _marked(ps, marks=MARKS):
    return replace(ps, uses=tuple(marks))


def test_the_horizontal_adjustment_is_the_plane_similarity_of_the_y_and_h_points():
    gnss, grid = _job()
    r = _fit(gnss, _marked(grid))
    keep = [k for k, m in enumerate(MARKS) if m in "YH"]
    lat, lon, h = gnss.coords[keep].T
    e, n = pyproj.Transformer.from_crs("EPSG:4937", UTM32).transform(lat, lon, h)[:2]
    # E = a e - b n + tx, N = b e + a n + ty, by least squares (numpy) about the centroid
    # (the translations of UTM-sized coordinates are too ill-conditioned otherwise)
    e0, n0 = e.mean(), n.mean()
    de, dn = e - e0, n - n0
    M = np.zeros((2 * len(keep), 4))
    M[0::2] = np.column_stack([de, -dn, np.ones_like(e), np.zeros_like(e)])
    M[1::2] = np.column_stack([dn, de, np.zeros_like(e), np.ones_like(e)])
    obs = grid.coords[keep, :2].reshape(-1)
    (a, b, cx, cy), *_ = np.linalg.lstsq(M, obs, rcond=None)
    tx, ty = cx - a * e0 + b * n0, cy - b * e0 - a * n0
    # (the translations act at 5,500 km: 1e-5 m is 2e-12 of that)
    assert r.plane.values["tx"] == pytest.approx(tx, abs=1e-5)
    assert r.plane.values["ty"] == pytest.approx(ty, abs=1e-5)
    assert r.plane.values["scale"] == pytest.approx(np.hypot(a, b), abs=1e-12)
    assert r.plane.values["angle_deg"] == pytest.approx(np.degrees(np.arctan2(b, a)), abs=1e-10)
    v = obs - M @ [a, b, cx, cy]
    rows = [k for k, m in enumerate(MARKS) if m != "V"]
    np.testing.assert_allclose(r.residuals[rows, :2].reshape(-1), v, rtol=0, atol=1e-7)
    dof = 2 * len(keep) - 4
    assert r.plane.dof == dof == 12
    assert r.plane.sigma0 == pytest.approx(np.sqrt(v @ v / dof), rel=1e-9)


def test_the_vertical_adjustment_is_the_plane_of_the_y_and_v_points():
    gnss, grid = _job()
    r = _fit(gnss, _marked(grid), vertical="plane")
    keep = [k for k, m in enumerate(MARKS) if m in "YV"]
    lat, lon, h = gnss.coords[keep].T
    lat0, lon0 = r.vertical_fit.values["origin_lat"], r.vertical_fit.values["origin_lon"]
    # EPSG 1046 at the fit's origin, solved here: z - h = dh + sn rho0 dphi + se nu0 dlam cos
    e2 = (2 - 1 / RF) / RF
    w = 1 - e2 * np.sin(np.radians(lat0)) ** 2
    rho0, nu0 = A * (1 - e2) / w ** 1.5, A / np.sqrt(w)
    M = np.column_stack([np.ones(len(keep)), rho0 * np.radians(lat - lat0),
                         nu0 * np.radians(lon - lon0) * np.cos(np.radians(lat))])
    misclosure = grid.coords[keep, 2] - h
    (dh, sn, se), *_ = np.linalg.lstsq(M, misclosure, rcond=None)
    assert r.vertical_fit.values["dh"] == pytest.approx(dh, abs=1e-9)
    assert r.vertical_fit.values["slope_n_ppm"] == pytest.approx(sn * 1e6, abs=1e-6)
    assert r.vertical_fit.values["slope_e_ppm"] == pytest.approx(se * 1e6, abs=1e-6)
    assert r.vertical_fit.dof == len(keep) - 3 == 5
    shift = _fit(gnss, _marked(grid), vertical="shift")
    assert shift.vertical_fit.dof == len(keep) - 1 == 7
    assert shift.vertical_fit.values["dh"] == pytest.approx(misclosure.mean(), abs=1e-9)


@pytest.mark.parametrize("vertical", ["plane", "shift"])
def test_a_blunder_in_a_points_unused_component_changes_nothing(vertical):
    """5 m in the heights of the H points and in the grid easting and northing of the V
    points: the same calibration to 1e-9 m, the same grid for every point."""
    gnss, grid = _job()
    r = _fit(gnss, _marked(grid), vertical=vertical)
    h_points = [k for k, m in enumerate(MARKS) if m == "H"]
    v_points = [k for k, m in enumerate(MARKS) if m == "V"]
    measured, reference = gnss.coords.copy(), grid.coords.copy()
    measured[h_points, 2] += 5.0
    reference[h_points, 2] -= 3.0
    reference[v_points, 0] += 5.0
    reference[v_points, 1] -= 4.0
    b = _fit(replace(gnss, coords=measured), _marked(replace(grid, coords=reference)),
             vertical=vertical)
    for key, value in r.values.items():
        assert b.values[key] == pytest.approx(value, abs=1e-9), key
    moved = r.moved(gnss.coords)
    np.testing.assert_allclose(b.moved(gnss.coords), moved, rtol=0, atol=1e-9)
    used_h = [k for k, m in enumerate(MARKS) if m != "V"]
    used_v = [k for k, m in enumerate(MARKS) if m != "H"]
    np.testing.assert_allclose(b.residuals[used_h, :2], r.residuals[used_h, :2], atol=1e-9)
    np.testing.assert_allclose(b.residuals[used_v, 2], r.residuals[used_v, 2], atol=1e-9)
    # and the same blunder in a Y point moves the calibration
    measured[0, 2] += 5.0
    c = _fit(replace(gnss, coords=measured), _marked(grid), vertical=vertical)
    assert abs(c.values["dh"] - r.values["dh"]) > 0.1


def test_the_residual_rows_say_which_adjustments_a_point_is_in():
    gnss, grid = _job()
    r = _fit(gnss, _marked(grid))
    rows = r.to_dict()["residuals"]
    assert [row["use"] for row in rows] == list(MARKS)
    h, v = rows[MARKS.index("H")], rows[MARKS.index("V")]
    assert h["dz"] is None and h["vertical_verdict"] is None and h["vertical_mdb"] is None
    assert h["dx"] is not None and h["verdict"] == "ok"
    assert v["dx"] is None and v["dy"] is None and v["dH"] is None and v["verdict"] is None
    assert v["dz"] == pytest.approx(r.vertical_fit.residuals[MARKS.index("V")])
    assert v["vertical_verdict"] == "ok"
    # dS is the length of what the point is in; the RMS per axis over the points in it
    assert v["ds"] == pytest.approx(abs(v["dz"]))
    assert h["ds"] == pytest.approx(np.hypot(h["dx"], h["dy"]))
    dv = [row["dz"] for row in rows if row["dz"] is not None]
    assert r.rms_axes["z"] == pytest.approx(np.sqrt(np.mean(np.square(dv))))
    assert r.to_dict()["vertical"]["rms_dV"] == pytest.approx(r.rms_axes["z"])
    points = r.to_dict()["calibration_points"]
    assert [p["use"] for p in points] == list(MARKS)


def test_marks_in_either_table_and_the_narrower_one_wins():
    gnss, grid = _job()
    both = _fit(gnss, _marked(grid))
    measured_side = _fit(_marked(gnss), grid)
    assert measured_side.values == both.values
    mixed = ["Y"] * 10
    mixed[1] = "H"
    clash = list(MARKS)
    clash[1] = "V"
    with pytest.raises(InputError) as info:
        _fit(_marked(gnss, mixed), _marked(grid, clash))
    assert str(info.value) == (
        "row 2, column Use: point P2 is marked H in the measured table and V in the reference "
        "table: it would be in neither adjustment; give it one mark, or N to keep it out")


def test_without_a_vertical_adjustment_a_v_point_is_refused():
    gnss, grid = _job()
    with pytest.raises(InputError) as info:
        _fit(gnss, _marked(grid), vertical="none")
    assert str(info.value) == (
        "row 4, column Use: point P4 is marked V (vertical only), but setting vertical is "
        "none: there is no vertical adjustment; mark it Y, H or N, or choose vertical = "
        "shift or plane")
    only_h = _fit(gnss, _marked(grid, [m if m != "V" else "Y" for m in MARKS]),
                  vertical="none")
    assert only_h.plane.dof == 2 * 10 - 4


def test_an_adjustment_without_points_is_refused():
    gnss, grid = _job(n=5)
    with pytest.raises(InputError, match="every common point is marked H"):
        _fit(gnss, _marked(grid, "HHHHH"))
    with pytest.raises(InputError, match="every common point is marked V"):
        _fit(gnss, _marked(grid, "VVVVV"))
    with pytest.raises(InputError, match="but 3 of the common points are in the vertical "
                                         "adjustment"):
        _fit(gnss, _marked(grid, "YYYHH"), vertical="plane")


def test_h_and_v_marks_are_refused_by_a_3d_model():
    from coordfit.engine import fit

    gnss, grid = _job(n=6)
    with pytest.raises(InputError) as info:
        fit(grid, _marked(grid, "YYHYYY"), model="rigid")
    assert str(info.value) == (
        "row 3, column Use: point P3 is marked H (horizontal only): H and V are a site "
        "calibration's marks (model = site); a rigid fit uses a point (Y) or keeps it out (N)")


def _files_with_marks(marks):
    lines = (EXAMPLES / "site_grid.csv").read_text().strip().splitlines()
    grid = "\n".join([lines[0] + ",Use"] + [f"{line},{m}" for line, m in zip(lines[1:], marks)])
    return {"gnss.csv": (EXAMPLES / "site_gnss.csv").read_text(), "grid.csv": grid + "\n"}


SITE = ["fit", "{d}/gnss.csv", "{d}/grid.csv", "--model", "site", "--measured-crs",
        "EPSG:4937", "--projection", UTM32]


def test_point_files_carry_the_marks_through_the_command_line(tmp_path):
    code, out, err = run_case(tmp_path, _files_with_marks("YHYVYYHN"), SITE + ["--json"])
    assert code == 0, err
    import json

    data = json.loads(out)
    assert [row["use"] for row in data["residuals"]] == list("YHYVYYH")
    assert data["horizontal"]["dof"] == 2 * 6 - 4 and data["horizontal"]["points"] == 6
    assert data["vertical"]["dof"] == 5 - 3 and data["vertical"]["points"] == 5
    assert [p["use"] for p in data["calibration_points"]] == list("YHYVYYHN")


@pytest.mark.parametrize("marks, args, message", [
    ("YHYVYYHX", SITE,
     "grid.csv, row 9, column Use: Use must be Y, N, H (horizontal only) or V (vertical "
     "only), got 'X'"),
    ("YHYVYYHY", ["fit", "{d}/grid.csv", "{d}/grid.csv", "--model", "rigid"],
     "grid.csv, row 3, column Use: point GCP2 is marked H (horizontal only): H and V are a "
     "site calibration's marks (model = site); a rigid fit uses a point (Y) or keeps it out "
     "(N)"),
    ("YYYVYYYY", SITE + ["--vertical", "none"],
     "grid.csv, row 5, column Use: point GCP4 is marked V (vertical only), but setting "
     "vertical is none: there is no vertical adjustment; mark it Y, H or N, or choose "
     "vertical = shift or plane (--vertical shift)"),
    ("HHHHHHHH", SITE,
     "grid.csv, column Use: every common point is marked H (horizontal only): the vertical "
     "adjustment has no point; mark points Y or V, or choose vertical = none (--vertical "
     "none)"),
])
def test_bad_marks_are_refused_naming_the_row(tmp_path, marks, args, message):
    code, _, err = run_case(tmp_path, _files_with_marks(marks), args)
    assert code == 2
    assert message in err, err


def test_a_calibration_file_with_h_and_v_points_is_the_same_job(tmp_path):
    """coordfit fit FILE.dc with records 69 marked H and V: the same job as two point
    files with those marks."""
    import json

    from coordfit.engine.site.trimble_export import calibration_text

    files = _files_with_marks("YHYVYYHY")
    code, out, err = run_case(tmp_path, files, SITE + ["--json"])
    assert code == 0, err
    params = json.loads(out)
    dc = tmp_path / "site.dc"
    dc.write_text(calibration_text(params), encoding="latin-1")
    r = CliRunner().invoke(main, ["fit", str(dc), "--model", "site", "--measured-crs",
                                  "EPSG:4326", "--projection", UTM32, "--json"])
    assert r.exit_code == 0, r.stderr
    again = json.loads(r.stdout)
    assert [row["use"] for row in again["residuals"]] == list("YHYVYYHY")
    assert again["horizontal"]["dof"] == params["horizontal"]["dof"] == 2 * 7 - 4
    assert again["vertical"]["dof"] == params["vertical"]["dof"] == 6 - 3
    for key in ("tx", "ty", "scale"):
        assert again["horizontal"][key] == pytest.approx(params["horizontal"][key], rel=1e-9)
    assert again["vertical"]["dh"] == pytest.approx(params["vertical"]["dh"], abs=1e-4)
