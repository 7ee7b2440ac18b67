"""The coordfit command line: exit codes, messages on stderr, JSON, apply."""
import json
import subprocess
import sys

import numpy as np
import pytest
from click.testing import CliRunner

from coordfit.engine.synthetic import make_matching_case
from coordfit.excel_addin.frontends.cli import main

from helpers import EXAMPLES

M = str(EXAMPLES / "seed1_measured.csv")
R = str(EXAMPLES / "seed1_reference.csv")
GRID = np.array([[x, y, z] for x in range(5) for y in range(5) for z in range(2)],
                float) * 10.0  # a regular grid: eight symmetries explain it equally


def run(*args):
    result = CliRunner().invoke(main, list(args))
    return result.exit_code, result.stdout, result.stderr


def test_fit_table_output():
    code, out, err = run("fit", M, R, "--model", "rigid", "--units", "mm")
    assert code == 0 and err == ""
    assert "8 common points matched by name" in out
    assert "RMS 0.0880" in out
    assert "sigma0 0.0587 (dof 18)" in out
    assert "max dS 0.1471 at m3" in out
    line = next(ln for ln in out.splitlines() if ln.startswith("tx "))
    assert line.split()[1:] == ["3034.797117", "0.059601", "mm"]


def test_fit_json_contract():
    code, out, _ = run("fit", M, R, "--model", "rigid", "--method", "iterative", "--json")
    assert code == 0
    d = json.loads(out)
    assert d["model"] == "rigid" and d["method"] == "iterative" and d["match"] == "name"
    assert d["n_common"] == 8
    assert d["rms"] == pytest.approx(0.0880467, abs=1e-6)
    assert d["scale"] == 1.0
    assert np.allclose(np.array(d["rotation_matrix"]) @ np.array(d["rotation_matrix"]).T, np.eye(3))
    assert d["helmert"]["convention"] == "position_vector"
    assert [r["target"] for r in d["residuals"]] == [f"m{i}" for i in range(1, 9)]
    assert d["unmatched_source"] == [] and d["unmatched_target"] == []
    assert set(d["std"]) >= {"tx", "ty", "tz", "rx_arcsec", "ry_arcsec", "rz_arcsec"}


ARCSEC = np.pi / 180.0 / 3600.0  # radians per arc-second


def _rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _ry(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _angles(h):
    return np.array([h["rx_arcsec"], h["ry_arcsec"], h["rz_arcsec"]]) * ARCSEC


def _proj_helmert(h):
    """PROJ's own Helmert (exact rotation matrix) in the convention the block names."""
    from pyproj import Transformer  # a dependency of coordfit: imported, never skipped

    return Transformer.from_pipeline(
        f"+proj=helmert +x={h['tx']!r} +y={h['ty']!r} +z={h['tz']!r} +rx={h['rx_arcsec']!r} "
        f"+ry={h['ry_arcsec']!r} +rz={h['rz_arcsec']!r} +s={h['ds_ppm']!r} +exact "
        f"+convention={h['convention']}")


def _both_conventions(measured, reference):
    _, out_pv, _ = run("fit", measured, reference, "--json")
    _, out_cf, _ = run("fit", measured, reference, "--json", "--convention", "coordinate_frame")
    return json.loads(out_pv), json.loads(out_cf)


def _check_proj_reproduces_the_fit(d, measured, reference, atol):
    """Each convention's Helmert block, run through PROJ, gives the fitted points
    (reference minus residual) from the measured points."""
    src = np.loadtxt(measured, delimiter=",", skiprows=1, usecols=(1, 2, 3))
    ref = np.loadtxt(reference, delimiter=",", skiprows=1, usecols=(1, 2, 3))
    fitted = ref - np.array([[r["dx"], r["dy"], r["dz"]] for r in d["residuals"]])
    x, y, z = _proj_helmert(d["helmert"]).transform(*src.T)
    np.testing.assert_allclose(np.column_stack([x, y, z]), fitted, rtol=0, atol=atol)


def test_coordinate_frame_flips_rotation_signs():
    d_pv, d_cf = _both_conventions(M, R)
    pv, cf = d_pv["helmert"], d_cf["helmert"]
    assert pv["convention"] == "position_vector" and cf["convention"] == "coordinate_frame"
    # one fit, two views: translations and scale are the same numbers
    assert [cf[k] for k in ("tx", "ty", "tz", "ds_ppm")] == [pv[k] for k in
                                                            ("tx", "ty", "tz", "ds_ppm")]
    # large rotation (kappa 175 deg): the exact angles are no sign flip; each convention's
    # formula, written out here, rebuilds the one rotation matrix of the fit
    Rm = np.array(d_pv["rotation_matrix"])
    assert np.array(d_cf["rotation_matrix"]).tolist() == Rm.tolist()
    a, b, c = _angles(pv)
    np.testing.assert_allclose(_rx(a) @ _ry(b) @ _rz(c), Rm, rtol=0, atol=1e-14)
    a, b, c = _angles(cf)
    np.testing.assert_allclose(_rz(-c) @ _ry(-b) @ _rx(-a), Rm, rtol=0, atol=1e-14)
    for d in (d_pv, d_cf):  # 1e-9 (mm) at 3 km: rounding, against residuals of 0.03..0.15
        _check_proj_reproduces_the_fit(d, M, R, atol=1e-9)


def test_coordinate_frame_angles_are_the_negated_small_angles(tmp_path):
    """A small-angle Helmert (ECEF size, angles of a few arc-seconds): under the
    coordinate-frame convention rx, ry, rz are the negatives of the position-vector ones
    up to second order in the angles; translations and scale are equal."""
    truth = {"tx": 84.87, "ty": 96.49, "tz": 116.95, "rx_arcsec": 1.8, "ry_arcsec": -2.4,
             "rz_arcsec": 3.1, "ds_ppm": -4.2}
    rng = np.random.default_rng(5)
    src = rng.uniform(-5_000.0, 5_000.0, (9, 3)) + [4_027_894.0, 307_045.0, 4_919_474.0]
    a, b, c = _angles(truth)  # the truth in PV: R = Rx(rx) Ry(ry) Rz(rz)
    T = (1.0 + truth["ds_ppm"] * 1e-6) * (_rx(a) @ _ry(b) @ _rz(c))
    dst = src @ T.T + [truth["tx"], truth["ty"], truth["tz"]]
    dst += rng.normal(0.0, 0.001, dst.shape)  # 1 mm noise: residuals to reproduce
    names = [f"p{k}" for k in range(len(src))]
    for path, pts in (("m.csv", src), ("r.csv", dst)):
        (tmp_path / path).write_text("name,x,y,z\n" + "".join(
            f"{n},{x:.17g},{y:.17g},{z:.17g}\n" for n, (x, y, z) in zip(names, pts)))
    m, r = str(tmp_path / "m.csv"), str(tmp_path / "r.csv")
    d_pv, d_cf = _both_conventions(m, r)
    pv, cf = d_pv["helmert"], d_cf["helmert"]
    for k in ("tx", "ty", "tz", "ds_ppm"):
        assert cf[k] == pv[k]
    # the fit is near the truth (1 mm noise over 10 km: about 0.01 arc-second)
    for k in ("rx_arcsec", "ry_arcsec", "rz_arcsec"):
        assert pv[k] == pytest.approx(truth[k], abs=0.05)
        # the exact CF angles differ from -PV by terms of order rx*ry (radians): below
        # (3.1 arcsec)^2 = 2.3e-10 rad = 4.7e-5 arcsec here; a missing flip is 2 * |angle|
        # (3.6 arcsec and more), a first-order mistake much more than 1e-4 arcsec
        assert cf[k] == pytest.approx(-pv[k], abs=1e-4)
    # and to rounding, each set of angles is its convention's exact formula for the one matrix
    Rm = np.array(d_pv["rotation_matrix"])
    a, b, c = _angles(pv)
    np.testing.assert_allclose(_rx(a) @ _ry(b) @ _rz(c), Rm, rtol=0, atol=1e-15)
    a, b, c = _angles(cf)
    np.testing.assert_allclose(_rz(-c) @ _ry(-b) @ _rx(-a), Rm, rtol=0, atol=1e-15)
    for d in (d_pv, d_cf):  # 1e-8 m at ECEF (a few ulps of 5e6 m), residuals of 1 mm
        _check_proj_reproduces_the_fit(d, m, r, atol=1e-8)


def test_apply_round_trip(tmp_path):
    code, out, _ = run("fit", M, R, "--model", "rigid", "--json")
    params = tmp_path / "fit.json"
    params.write_text(out)
    moved = tmp_path / "moved.csv"
    code, out, err = run("apply", M, "--params", str(params), "--out", str(moved))
    assert code == 0 and err == ""
    lines = moved.read_text().splitlines()
    assert lines[0] == "name,x,y,z" and len(lines) == 9
    x = [float(v) for v in lines[3].split(",")[1:]]
    ref = np.loadtxt(R, delimiter=",", skiprows=1, usecols=(1, 2, 3))[2]
    assert np.linalg.norm(np.array(x) - ref) == pytest.approx(0.1471, abs=1e-4)  # m3's dS
    back = tmp_path / "back.csv"
    code, _, _ = run("apply", str(moved), "--params", str(params), "--inverse", "--out", str(back))
    assert code == 0
    orig = np.loadtxt(M, delimiter=",", skiprows=1, usecols=(1, 2, 3))
    np.testing.assert_allclose(np.loadtxt(back, delimiter=",", skiprows=1, usecols=(1, 2, 3)),
                               orig, atol=2e-6)
    code, _, err = run("apply", M, "--params", str(params), "--out", str(moved))
    assert code == 2
    assert err == f"coordfit: error: {moved}: the output file exists already: choose another " \
                  "name or add --force\n"


def test_fit_with_apply_option(tmp_path):
    extra = tmp_path / "new.csv"
    extra.write_text("n1,1000,-2000,-1150\n")
    code, out, _ = run("fit", M, R, "--model", "rigid", "--apply", str(extra), "--json")
    d = json.loads(out)
    assert code == 0 and d["applied"][0]["name"] == "n1"
    code, out, _ = run("fit", M, R, "--model", "rigid", "--apply", str(extra))
    assert "transformed points of new.csv:" in out and "\nn1," in out


@pytest.mark.parametrize("files, args, code, message", [
    ({"a.csv": "p1,1,2,x\n"}, [], 2, "a.csv, row 1, column Z: 'x' is not a number"),
    ({"a.csv": "p1,1,2,3\np1,4,5,6\n"}, [], 2,
     "a.csv, row 2, column Name: point name 'p1' appears twice (rows 1 and 2): rename one of them"),
    ({"a.csv": "p1,0,0,0\np2,1,1,1\np3,2,2,2\n", "b.csv": "p1,0,0,0\np2,1,1,1\np3,2,2,2\n"},
     ["--model", "rigid"], 3,
     "the common points are collinear, so the rotation about their line is undetermined: add a "
     "common point off the line"),
    ({"a.csv": "p1,0,0,0\np2,1,0,0\n", "b.csv": "p1,0,0,0\np2,1,0,0\n"}, ["--model", "rigid"], 3,
     "the rigid model needs at least 3 common points, found 2: add common points or choose a "
     "model with fewer parameters"),
    ({"a.csv": "p1,0,0,0\np2,1,0,0\np3,0,1,0\np4,1,1,0\n",
      "b.csv": "p1,0,0,0\np2,1,0,0\np3,0,1,0\np4,1,1,0\n"}, ["--model", "affine"], 3,
     "the 12-parameter affine transform is underdetermined: the points are coplanar, rank 9 of "
     "12, so infinitely many solutions fit; use at least 4 points that are not coplanar, or the "
     "similarity model"),
    ({"a.csv": "p1,0,0,0\n"}, ["--lock", "rz"], 2,
     "lock two rotation axes (leaving a rotation about the third only) or all three, not one"),
    ({"a.csv": "p1,0,0,0\n"}, ["--method", "rodrigues", "--model", "affine"], 2,
     "the rodrigues solver applies to the rigid and similarity models; use svd or lsq for "
     "affine"),
    ({"a.csv": "q1,0,0,0\nq2,1,0,0\nq3,0,1,0\n"}, [], 4,
     "no point name appears in both a.csv and seed1_reference.csv: give common points the same "
     "names, or use free matching (--match free)"),
])
def test_errors_exit_codes_and_messages(tmp_path, files, args, code, message):
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    target = str(tmp_path / "b.csv") if "b.csv" in files else R
    exit_code, out, err = run("fit", str(tmp_path / "a.csv"), target, *args)
    assert exit_code == code
    assert err == f"coordfit: error: {message}\n"
    assert out == ""


def test_affine_refusal_on_fu_example():
    code, _, err = run("fit", str(EXAMPLES / "seed2_before.csv"), str(EXAMPLES / "seed2_after.csv"),
                       "--model", "affine")
    assert code == 3
    assert "underdetermined: 3 points give 9 equations, rank 9 of 12" in err


def test_mirror_refusal_message(tmp_path):
    pts = np.loadtxt(M, delimiter=",", skiprows=1, usecols=(1, 2, 3)) * [1, -1, 1]
    (tmp_path / "mirror.csv").write_text(
        "".join(f"m{i + 1},{x},{y},{z}\n" for i, (x, y, z) in enumerate(pts)))
    code, _, err = run("fit", str(tmp_path / "mirror.csv"), R)
    assert code == 3
    assert err.startswith("coordfit: error: the two point sets have opposite handedness")


def test_missing_file_and_no_traceback(tmp_path):
    code, _, err = run("fit", str(tmp_path / "none.csv"), R)
    assert code == 2
    assert err == f"coordfit: error: {tmp_path / 'none.csv'}: file not found: check the path\n"
    assert "Traceback" not in err


def test_bad_params_file(tmp_path):
    p = tmp_path / "p.json"
    p.write_text("{not json")
    code, _, err = run("apply", M, "--params", str(p))
    assert code == 2
    assert err == f"coordfit: error: {p}: not valid JSON (line 1): use the output of " \
                  "'coordfit fit --json'\n"


def test_demo_and_module_entry_point(tmp_path):
    code, out, _ = run("demo", "--outdir", str(tmp_path))
    assert code == 0
    assert "rodrigues RMS 0.1343" in out and "iterative RMS 0.0880" in out
    assert (tmp_path / "example.xlsx").exists() and (tmp_path / "example_report.xlsx").exists()
    proc = subprocess.run([sys.executable, "-m", "coordfit", "fit", M, R, "--model", "rigid",
                           "--json"], capture_output=True, text=True, check=False)
    assert proc.returncode == 0 and json.loads(proc.stdout)["n_common"] == 8


def test_table_shows_angles_in_the_readable_unit(tmp_path):
    _, out, _ = run("fit", M, R, "--model", "rigid")
    rows = {ln.split()[0] for ln in out.splitlines() if ln.strip()}
    assert {"omega", "phi", "kappa"} <= rows and not {"rx", "ry", "rz"} & rows  # 174.7 degrees
    from helpers import published

    ds = published("stuttgart_7pt_local_to_wgs84")
    for side in ("src", "dst"):
        (tmp_path / f"{side}.csv").write_text(
            "".join(f"{p['name']},{','.join(map(str, p[side]))}\n" for p in ds["points"]))
    _, out, _ = run("fit", str(tmp_path / "src.csv"), str(tmp_path / "dst.csv"))
    lines = {ln.split()[0]: ln.split()[1:] for ln in out.splitlines() if ln.strip()}
    assert lines["rx"] == ["0.9985", "0.3135", "arcsec"] and "omega" not in lines
    assert lines["ds"] == ["5.5825", "1.1102", "ppm"]


def test_cli_free_and_ambiguous(tmp_path):
    case = make_matching_case(40, seed=2)
    for ps, name in ((case.measured, "m.csv"), (case.reference, "r.csv")):
        (tmp_path / name).write_text(
            "".join(f"{n},{x:.9f},{y:.9f},{z:.9f}\n" for n, (x, y, z) in zip(ps.names, ps.coords)))
    res = CliRunner().invoke(main, ["fit", str(tmp_path / "m.csv"), str(tmp_path / "r.csv"),
                                    "--model", "rigid", "--match", "free", "--json"])
    assert res.exit_code == 0
    d = json.loads(res.stdout)
    assert d["match"] == "free" and d["n_common"] == len(case.truth)
    assert all(case.truth[r["source"]] == r["target"] for r in d["residuals"])
    assert len(d["unmatched_source"]) == len(case.measured) - len(case.truth)
    grid = make_matching_case(0, points=GRID, overlap=1.0, outlier_share=0.0, seed=1)
    for ps, name in ((grid.measured, "gm.csv"), (grid.reference, "gr.csv")):
        (tmp_path / name).write_text(
            "".join(f"{n},{x:.9f},{y:.9f},{z:.9f}\n" for n, (x, y, z) in zip(ps.names, ps.coords)))
    res = CliRunner().invoke(main, ["fit", str(tmp_path / "gm.csv"), str(tmp_path / "gr.csv"),
                                    "--match", "free"])
    assert res.exit_code == 4
    assert res.stderr.startswith("coordfit: error: the layout is ambiguous: 8 different")
    res = CliRunner().invoke(main, ["fit", str(tmp_path / "gm.csv"), str(tmp_path / "gr.csv"),
                                    "--match", "distance", "--known", "M1"])
    assert res.exit_code == 2
    assert res.stderr == "coordfit: error: --known M1: write a known pair as MEASURED=REFERENCE\n"
