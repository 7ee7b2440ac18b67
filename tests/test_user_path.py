"""A new user's way: own CSV files -> template or report, units, check points, and the
transformation out to other software (PROJ, 4x4 matrix, point files)."""
import hashlib
import json
import os
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from openpyxl import load_workbook

from coordfit import engine
from coordfit.excel_addin.files.workbook_io import read_input
from coordfit.excel_addin.frontends.cli import main

from helpers import EXAMPLES, ROOT

M = EXAMPLES / "seed1_measured.csv"
R = EXAMPLES / "seed1_reference.csv"


def run(*args):
    result = CliRunner().invoke(main, [str(a) for a in args])
    return result.exit_code, result.stdout, result.stderr


def digest(path):
    return hashlib.sha256(open(path, "rb").read()).hexdigest()


def cells(path):
    """Every non-empty cell of a workbook: (sheet, row, column) -> value."""
    wb = load_workbook(path)
    return {(ws.title, c.row, c.column): c.value for ws in wb.worksheets
            for row in ws.iter_rows() for c in row if c.value is not None}


def write_points(path, names, coords, header="name,x,y,z"):
    with open(path, "w") as f:
        f.write(header + "\n")
        for n, xyz in zip(names, np.asarray(coords).tolist()):
            f.write(n + "," + ",".join(repr(v) for v in xyz) + "\n")
    return path


# ---------------------------------------------------------------- points in
def test_csv_to_template_to_report_equals_csv_to_report(tmp_path):
    options = ["--model", "rigid", "--tolerance", "0.3", "--decimals", "3"]
    job = tmp_path / "job.xlsx"
    code, _, err = run("template", job, "--measured", M, "--reference", R, *options)
    assert code == 0, err
    book = read_input(job)
    assert len(book.measured) == 8 and book.settings["model"] == "rigid"
    assert book.settings["tolerance"] == 0.3 and book.settings["decimals"] == 3
    ws = load_workbook(job)["Measured"]
    assert ws.tables["Measured"].ref == "A1:F9"  # sized to the 8 points

    via_template, direct = tmp_path / "a.xlsx", tmp_path / "b.xlsx"
    code, out_a, err = run("report", job, "-o", via_template)
    assert code == 0, err
    code, out_b, err = run("report", M, R, "-o", direct, *options)
    assert code == 0, err
    assert "tolerance: PASS" in out_b and out_a.splitlines()[:-1] == out_b.splitlines()[:-1]
    a, b = cells(via_template), cells(direct)
    # the Summary names its input and the time of the run: the only cells that differ
    shown = {k: v for k, v in a.items() if k[0] == "Summary"}
    skip = {(s, r) for (s, r, c), v in shown.items() if c == 1 and v in ("Input", "Date")}
    assert len(skip) == 2
    a = {k: v for k, v in a.items() if (k[0], k[1]) not in skip}
    b = {k: v for k, v in b.items() if (k[0], k[1]) not in skip}
    assert a.keys() == b.keys()
    for key, value in a.items():
        if isinstance(value, float):
            assert b[key] == pytest.approx(value, rel=1e-12, abs=1e-12), key
        else:
            assert b[key] == value, key


def test_template_refuses_example_with_point_files(tmp_path):
    code, _, err = run("template", tmp_path / "t.xlsx", "--example", "--measured", M)
    assert code == 2
    assert err == ("coordfit: error: --example fills in its own points: leave out --measured "
                   "and --reference, or --example\n")
    assert not (tmp_path / "t.xlsx").exists()


def test_import_replaces_one_table_in_a_new_file_or_in_place(tmp_path):
    job = tmp_path / "job.xlsx"
    assert run("template", job, "--example")[0] == 0
    before = digest(job)
    shifted = write_points(tmp_path / "ref.csv", [f"m{k}" for k in range(1, 10)],
                           np.arange(27.0).reshape(9, 3))
    code, out, err = run("import", job, "--reference", shifted)
    assert code == 0, err
    assert out == f"wrote {tmp_path / 'job_imported.xlsx'} (9 reference points)\n"
    assert digest(job) == before  # the workbook itself is untouched
    new = read_input(tmp_path / "job_imported.xlsx")
    assert len(new.reference) == 9 and len(new.measured) == 8
    assert new.settings["model"] == "rigid"  # the rest of the workbook stays
    assert load_workbook(tmp_path / "job_imported.xlsx")["Reference"].tables[
        "Reference"].ref == "A1:F10"
    # again: the output exists now
    assert run("import", job, "--reference", shifted)[0] == 2
    code, _, err = run("import", job, "--reference", shifted, "--in-place")
    assert code == 0, err
    assert len(read_input(job).reference) == 9
    code, _, err = run("import", job, "--reference", job)
    assert code == 2 and "workbook" in err


def test_import_refuses_to_grow_over_the_users_cells(tmp_path):
    job = tmp_path / "job.xlsx"
    assert run("template", job, "--example")[0] == 0
    wb = load_workbook(job)
    wb["Reference"]["A12"] = "my note"
    wb.save(job)
    before = digest(job)
    many = write_points(tmp_path / "many.csv", [f"p{k}" for k in range(20)],
                        np.arange(60.0).reshape(20, 3))
    code, _, err = run("import", job, "--reference", many, "--in-place")
    assert code == 2
    assert err == ("coordfit: error: job.xlsx, sheet Reference, row 12, column A: the 20 points "
                   "need the table to grow over cells that hold values: move them away from "
                   "below and beside the table\n")
    assert digest(job) == before


# ---------------------------------------------------------------- units
def test_units_reference_in_metres_measured_in_mm_give_the_same_fit(tmp_path):
    ref = engine.read_points(R)
    ref_m = write_points(tmp_path / "ref_m.csv", ref.names, ref.coords / 1000.0)
    code, out, err = run("fit", M, ref_m, "--model", "rigid", "--measured-units", "mm",
                         "--reference-units", "m", "--json")
    assert code == 0, err
    d = json.loads(out)
    mm = engine.fit(engine.read_points(M), ref, model="rigid")
    assert d["rms"] == pytest.approx(8.80e-5, abs=5e-8)
    assert d["rms"] == pytest.approx(mm.rms / 1000.0, rel=1e-9)
    assert d["units"] == {"measured": "mm", "reference": "m", "results": "m"}
    assert d["translation"] == pytest.approx((mm.transform.translation / 1000).tolist(),
                                             rel=1e-9)
    assert np.allclose(d["rotation_matrix"], mm.transform.rotation, atol=1e-12)
    assert d["warnings"] == []
    # the stored parameters apply to further points in mm
    params = tmp_path / "fit.json"
    params.write_text(out)
    code, out, err = run("apply", M, "--params", params, "--decimals", "9")
    assert code == 0, err
    moved = np.array([[float(v) for v in line.split(",")[1:]] for line in
                      out.splitlines()[1:]])
    assert np.allclose(moved, mm.transform.apply(engine.read_points(M).coords) / 1000,
                       atol=1e-9)


def test_unit_mix_up_is_named(tmp_path):
    ref = engine.read_points(R)
    ref_m = write_points(tmp_path / "ref_m.csv", ref.names, ref.coords / 1000.0)
    code, out, err = run("fit", M, ref_m, "--model", "rigid", "--json")
    assert code == 0, err
    assert json.loads(out)["warnings"][0].startswith(
        "the reference set is 0.001 times the size of the measured set, but the rigid model "
        "keeps scale 1: they look like the measured set in mm and the reference in m")
    code, out, err = run("fit", M, ref_m, "--json")  # similarity: the scale is the unit
    assert "ratio of mm to m" in json.loads(out)["warnings"][0]


def test_unit_settings_in_the_workbook(tmp_path):
    ref = engine.read_points(R)
    ref_ft = write_points(tmp_path / "ref_ft.csv", ref.names, ref.coords / 304.8)
    job = tmp_path / "job.xlsx"
    code, _, err = run("template", job, "--measured", M, "--reference", ref_ft, "--model",
                       "rigid", "--measured-units", "mm", "--reference-units", "ft")
    assert code == 0, err
    code, out, err = run("report", job)
    assert code == 0, err
    summary = {r[0]: r[1:] for r in load_workbook(tmp_path / "job_report.xlsx")[
        "Summary"].iter_rows(values_only=True) if r[0]}
    assert summary["Units"][0] == "ft"
    assert summary["Table units"][:2] == ("measured mm, reference ft",
                                          "converted x 0.00328084 to the reference unit")
    assert summary["RMS"][0] == pytest.approx(0.0880 / 304.8, rel=2e-3)


# ---------------------------------------------------------------- check points
def test_check_point_marked_n_in_both_tables(tmp_path):
    job = tmp_path / "job.xlsx"
    assert run("template", job, "--example")[0] == 0
    wb = load_workbook(job)
    for sheet in ("Measured", "Reference"):
        ws = wb[sheet]
        row = next(c.row for c in ws["A"] if c.value == "m3")
        ws.cell(row=row, column=5, value="N")
    wb.save(job)
    code, out, err = run("report", job)
    assert code == 0, err
    book = read_input(job)
    seven = engine.fit(book.measured, book.reference, model="rigid")
    assert seven.n_common == 7
    k = book.measured_all.index("m3")
    expected = book.reference_all.coords[book.reference_all.index("m3")] - \
        seven.transform.apply(book.measured_all.coords[k])
    report = load_workbook(tmp_path / "job_report.xlsx")
    rows = list(report["Residuals"].iter_rows(values_only=True))
    top = next(i for i, r in enumerate(rows) if r[0] == "Check points (not in the fit)")
    assert rows[top + 1][:7] == ("Measured", "Reference", "Found by", "dX", "dY", "dZ", "dS")
    m3 = rows[top + 2]
    assert m3[:3] == ("m3", "m3", "check")
    assert m3[3:6] == pytest.approx(expected.tolist(), abs=1e-9)
    assert m3[6] == pytest.approx(float(np.linalg.norm(expected)), abs=1e-9)
    assert rows[top][1] == f"RMS dS {float(np.linalg.norm(expected)):.6g}"
    matching = [v for r in report["Matching"].iter_rows(values_only=True) for v in r[5:7]
                if v is not None]
    assert "m3" not in matching[2:]  # neither unmatched measured nor unmatched reference
    summary = {r[0]: r[1:] for r in report["Summary"].iter_rows(values_only=True) if r[0]}
    assert summary["Common points"][0] == 7 and summary["Check points"][0] == 1
    # the plan view draws check points in their own colour
    chart = report["Charts"]._charts[0]
    names = [s.tx.strRef.f if s.tx.strRef else s.tx.v for s in chart.series]
    assert names[2] == "Check points" and names[3].startswith("Check dX, dY")
    # JSON: the same residuals under check_points
    code, out, err = run("fit", job, job, "--json")
    d = json.loads(out)
    assert [r["source"] for r in d["check_points"]] == ["m3"]
    assert d["check_points"][0]["dx"] == pytest.approx(expected[0], abs=1e-9)


def test_check_points_count_in_the_verdict_only_if_asked(tmp_path):
    meas = engine.read_points(M)
    ref = engine.read_points(R)
    coords = ref.coords.copy()
    coords[ref.index("m3")] += [5.0, 0, 0]  # a check point far off
    job = tmp_path / "job.xlsx"
    bad = write_points(tmp_path / "ref.csv", ref.names, coords)
    assert run("template", job, "--measured", M, "--reference", bad, "--model", "rigid",
               "--tolerance", "0.5")[0] == 0
    wb = load_workbook(job)
    wb["Measured"]["E4"] = "N"  # m3, row 4
    wb.save(job)
    assert meas.names[2] == "m3"
    code, out, err = run("report", job, "-o", tmp_path / "a.xlsx")
    assert "tolerance: PASS" in out
    code, out, err = run("report", job, "-o", tmp_path / "b.xlsx", "--check-in-verdict")
    assert "tolerance: FAIL: 1 point(s) above tolerance 0.5, worst m3" in out
    assert "(check points included)" in out


# ---------------------------------------------------------------- results out
def utm_case(model, seed=3):
    rng = np.random.default_rng(seed)
    P = rng.uniform(-400, 400, (8, 3)) + [5.2e5, 4.3e6, 150.0]
    if model == "helmert2d":
        T = engine.Helmert2DTransform(1.0 + 12e-6, 0.7, 300.0, -150.0)
    elif model == "affine":
        T = engine.Transform(np.eye(3) + rng.normal(0, 1e-4, (3, 3)), [30.0, -20.0, 4.0])
    else:
        from coordfit.engine.rotations import opk_deg_to_matrix
        scale = 1.0 if model == "rigid" else 1.0 + 25e-6
        T = engine.SimilarityTransform(scale, opk_deg_to_matrix(0.01, -0.02, 1.3),
                                       [120.0, -80.0, 15.0])
    Q = T(P) + rng.normal(0, 0.002, P.shape)
    if model == "helmert2d":
        Q[:, 2] = P[:, 2]
    return P, Q


@pytest.mark.parametrize("model, convention", [
    ("rigid", "position_vector"), ("similarity", "position_vector"),
    ("similarity", "coordinate_frame"), ("helmert2d", "position_vector"),
    ("affine", "position_vector")])
def test_proj_string_and_4x4_matrix_reproduce_the_transformed_points(model, convention):
    import pyproj  # a dependency of coordfit: imported, never skipped
    P, Q = utm_case(model)
    result = engine.fit(engine.PointSet.from_array(P), engine.PointSet.from_array(Q),
                        model=model, convention=convention)
    expected = result.transform.apply(P)
    tr = pyproj.Transformer.from_pipeline(result.proj_string())
    got = np.column_stack(tr.transform(P[:, 0], P[:, 1], P[:, 2]))
    assert np.abs(got - expected).max() <= 1e-9 * np.abs(expected).max()
    M4 = np.array(result.matrix_4x4())
    homogeneous = np.column_stack([P, np.ones(len(P))]) @ M4.T
    assert np.allclose(homogeneous[:, 3], 1.0)
    assert np.abs(homogeneous[:, :3] - expected).max() <= 1e-9 * np.abs(expected).max()
    inverse = np.array(result.inverse_parameters()["matrix_4x4"])
    back = np.column_stack([expected, np.ones(len(P))]) @ inverse.T
    assert np.abs(back[:, :3] - P).max() < 1e-6


def test_proj_pipeline_converts_units_first(tmp_path):
    import pyproj  # a dependency of coordfit: imported, never skipped
    P, Q = utm_case("similarity")
    src = write_points(tmp_path / "m.csv", [f"p{k}" for k in range(8)], P * 1e6)  # in um
    dst = write_points(tmp_path / "r.csv", [f"p{k}" for k in range(8)], Q)
    code, out, err = run("fit", src, dst, "--measured-units", "um", "--reference-units", "m",
                         "--format", "proj")
    assert code == 0, err
    assert out.startswith("+proj=pipeline +step +proj=unitconvert +xy_in=1e-06 +z_in=1e-06 "
                          "+xy_out=m +z_out=m +step +proj=helmert ")
    fit = engine.fit(engine.PointSet.from_array(P), engine.PointSet.from_array(Q))
    tr = pyproj.Transformer.from_pipeline(out.strip())
    got = np.column_stack(tr.transform(*(P * 1e6).T))
    assert np.abs(got - fit.transform.apply(P)).max() < 1e-6
    code, out, err = run("fit", src, dst, "--measured-units", "um", "--reference-units", "m",
                         "--format", "matrix")
    M4 = np.array([[float(v) for v in line.split()] for line in out.splitlines()])
    assert M4.shape == (4, 4)
    assert np.abs(np.column_stack([P * 1e6, np.ones(8)]) @ M4.T
                  - np.column_stack([fit.transform.apply(P), np.ones(8)])).max() < 1e-6


def test_transformed_points_with_semicolons_and_decimal_commas(tmp_path):
    out = tmp_path / "moved.txt"
    code, _, err = run("fit", M, R, "--model", "rigid", "--apply", M, "--out", out,
                       "--separator", "semicolon", "--decimal-comma")
    assert code == 0, err
    text = out.read_text()
    assert text.splitlines()[0] == "name;x;y;z" and "," in text.splitlines()[1]
    back = engine.read_points(out)
    fit = engine.fit(engine.read_points(M), engine.read_points(R), model="rigid")
    assert np.allclose(back.coords, fit.transform.apply(engine.read_points(M).coords),
                       atol=1e-6)
    assert oct(os.stat(out).st_mode & 0o777) == oct(0o666 & ~_umask())
    code, _, err = run("fit", M, R, "--apply", M, "--out", tmp_path / "x.csv",
                       "--decimal-comma")
    assert code == 2 and "decimal commas need another separator than the comma" in err


def _umask():
    mask = os.umask(0)
    os.umask(mask)
    return mask


# ---------------------------------------------------------------- installing
@pytest.mark.slow
def test_built_wheel_adds_only_coordfit_and_runs_the_demo(tmp_path):
    """The wheel pip builds from the source tree adds one import name, ``coordfit``, to a
    fresh virtual environment, and the CLI's demo runs from it."""
    wheels = tmp_path / "wheels"
    build = subprocess.run([sys.executable, "-m", "pip", "wheel", str(ROOT), "--no-deps",
                            "-q", "-w", str(wheels)], capture_output=True, text=True)
    if build.returncode != 0 and "No matching distribution" in build.stderr:
        pytest.skip("no package index to fetch the build backend from")
    assert build.returncode == 0, build.stderr
    wheel = next(wheels.glob("coordfit-*.whl"))
    names = zipfile.ZipFile(wheel).namelist()
    version = wheel.name.split("-")[1]
    assert {n.split("/")[0] for n in names} == {"coordfit", f"coordfit-{version}.dist-info"}
    for needed in ("coordfit/__init__.py", "coordfit/engine/solvers/gauss_newton.py",
                   "coordfit/engine/matching/free.py", "coordfit/excel_addin/jobs.py",
                   "coordfit/excel_addin/frontends/cli.py", "coordfit/excel_addin/files/report.py",
                   "coordfit/excel_addin/present/layout.py",
                   "coordfit/examples/seed1_measured.csv"):
        assert needed in names, needed
    entry = next(n for n in names if n.endswith("entry_points.txt"))
    assert ("coordfit = coordfit.excel_addin.frontends.cli:main"
            in zipfile.ZipFile(wheel).read(entry).decode())

    fresh = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(fresh)], check=True)
    python = fresh / "bin" / "python"
    site = Path(subprocess.run([python, "-c", "import sysconfig; print(sysconfig.get_paths()"
                                "['purelib'])"], capture_output=True, text=True,
                               check=True).stdout.strip())
    before = set(os.listdir(site))
    subprocess.run([python, "-m", "pip", "install", "-q", "--no-deps", str(wheel)], check=True)
    added = set(os.listdir(site)) - before
    assert added == {"coordfit", f"coordfit-{version}.dist-info"}
    # the dependencies come from this interpreter's site-packages (a directory on
    # PYTHONPATH runs no .pth file, so this checkout's editable install stays out)
    env = {**os.environ, "PYTHONPATH": sysconfig.get_paths()["purelib"]}
    where = subprocess.run([python, "-c", "import coordfit.engine as e, coordfit; "
                            "print(e.__file__, coordfit.__version__)"],
                           cwd=tmp_path, env=env, capture_output=True, text=True)
    assert where.returncode == 0, where.stderr
    assert where.stdout.split() == [str(site / "coordfit" / "engine" / "__init__.py"), version]
    demo = subprocess.run([fresh / "bin" / "coordfit", "demo", "--outdir", "out"],
                          cwd=tmp_path, env=env, capture_output=True, text=True)
    assert demo.returncode == 0, demo.stderr
    assert "RMS 0.0880" in demo.stdout and (tmp_path / "out" / "example_report.xlsx").exists()
    module = subprocess.run([python, "-m", "coordfit", "--version"], cwd=tmp_path, env=env,
                            capture_output=True, text=True)
    assert module.stdout.strip() == f"coordfit, version {version}", module.stderr
