"""The bad-input corpus: every case a user or an attacker tried, each under a time limit.

Each case writes its input files, hashes them, runs the command line in
process, and checks the exit code, the message on stderr, that nothing on
stderr is a traceback or an "internal error", and that every input file is
byte for byte what it was.
"""
import errno
import hashlib
import json
import os
import signal
import stat
from contextlib import contextmanager
from pathlib import Path

import pytest
from click.testing import CliRunner
from openpyxl import load_workbook

from coordfit import engine
from coordfit.excel_addin.files import safe_write
from coordfit.excel_addin.files.safe_write import save_workbook
from coordfit.excel_addin.files.template import build_template
from coordfit.excel_addin.frontends.cli import main

from helpers import EXAMPLES, edited_package

TIME_LIMIT = 20  # seconds per case: a hang fails instead of stalling the suite
M_TEXT = (EXAMPLES / "seed1_measured.csv").read_text()
R_TEXT = (EXAMPLES / "seed1_reference.csv").read_text()


@contextmanager
def time_limit(seconds=TIME_LIMIT):
    def stop(signum, frame):
        raise TimeoutError(f"the case took more than {seconds} s")
    old = signal.signal(signal.SIGALRM, stop)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def run_case(tmp_path, files: dict, args: list, *, inputs=None):
    """Write ``files`` (name -> text, bytes, or an openpyxl workbook), run ``coordfit args``
    ({d} is the folder), check that no input changed; returns (code, stdout, stderr)."""
    for name, content in files.items():
        path = tmp_path / name
        path.parent.mkdir(parents=True, exist_ok=True)
        if isinstance(content, str):
            path.write_text(content, encoding="utf-8")
        elif isinstance(content, bytes):
            path.write_bytes(content)
        else:
            save_workbook(content, path, force=True)
    watched = [tmp_path / n for n in (inputs if inputs is not None else files)]
    before = {p: digest(p) for p in watched}
    argv = [a.format(d=tmp_path) for a in args]
    with time_limit():
        result = CliRunner().invoke(main, argv)
    assert result.exception is None or isinstance(result.exception, SystemExit), \
        result.exception
    assert "Traceback" not in result.stderr and "internal error" not in result.stderr
    assert {p: digest(p) for p in watched} == before, "an input file was changed"
    return result.exit_code, result.stdout, result.stderr


def template(example=True, edit=None):
    wb = build_template(example=example)
    if edit:
        edit(wb)
    return wb


def whole_sheet_table() -> bytes:
    """A template whose Measured table is defined over the whole sheet (A1:XFD1048576).

    openpyxl cannot write such a table (it touches every cell), so the table part of
    a normal workbook is edited in the package.
    """
    import re

    def edit(name, data):
        if name.startswith("xl/tables/") and b'name="Measured"' in data:
            return re.sub(rb'ref="A1:F\d+"', b'ref="A1:XFD1048576"', data)
        return data
    return edited_package(template(), edit)


# the template's sheets store (formatted, empty) cells down to row 500; the eight points
# are rows 2 to 9, and the note names the last of them
WHOLE_SHEET_NOTE = ("coordfit: note: job.xlsx, sheet Measured: table Measured reaches row "
                    "1048576; read to the last filled row 9\n")


def setting(name, value):
    def edit(wb):
        sheet, coord = next(iter(wb.defined_names[f"cf_{name}"].destinations))
        wb[sheet][coord.replace("$", "")] = value
    return edit


def fit_params(model="rigid", convention="position_vector"):
    m, r = engine.read_points(EXAMPLES / "seed1_measured.csv"), engine.read_points(
        EXAMPLES / "seed1_reference.csv")
    return engine.fit(m, r, model=model, convention=convention).to_dict()


def edited(data, **changes):
    data = json.loads(json.dumps(data))
    for key, value in changes.items():
        block, _, field = key.partition("__")
        if field:
            data[block][field] = value
        else:
            data[block] = value
    return json.dumps(data)


FIT = ["fit", "{d}/m.csv", "{d}/r.csv"]
# the measured table in micrometres (the reference is in millimetres)
IN_UM = M_TEXT.splitlines()[0] + "\n" + "".join(
    f"{n},{float(x) * 1000:.1f},{float(y) * 1000:.1f},{float(z) * 1000:.1f}\n"
    for n, x, y, z in (line.split(",") for line in M_TEXT.splitlines()[1:]))
PAIR = {"m.csv": M_TEXT, "r.csv": R_TEXT}

# (id, files, arguments, exit code, text the message must contain)
CASES = [
    # --- data loss: an output is never an input
    ("out-is-apply-input", PAIR, FIT + ["--apply", "{d}/m.csv", "--out", "{d}/m.csv"], 2,
     "m.csv: the output would overwrite the input file m.csv: choose another output name"),
    ("out-is-apply-input-force", PAIR, FIT + ["--apply", "{d}/m.csv", "--out", "{d}/m.csv",
                                             "--force"], 2, "would overwrite the input file m.csv"),
    ("out-is-source", PAIR, FIT + ["--apply", "{d}/r.csv", "--out", "{d}/./m.csv", "--force"], 2,
     "would overwrite the input file m.csv"),
    ("apply-out-is-points", {**PAIR, "p.json": json.dumps(fit_params())},
     ["apply", "{d}/m.csv", "--params", "{d}/p.json", "--out", "{d}/m.csv", "--force"], 2,
     "would overwrite the input file m.csv"),
    ("apply-out-is-params", {**PAIR, "p.json": json.dumps(fit_params())},
     ["apply", "{d}/m.csv", "--params", "{d}/p.json", "--out", "{d}/p.json", "--force"], 2,
     "would overwrite the input file p.json"),
    ("report-out-is-input", {"job.xlsx": template()},
     ["report", "{d}/job.xlsx", "-o", "{d}/job.xlsx", "--force"], 2,
     "would overwrite the input file job.xlsx"),
    ("batch-user-summary-csv", {"job.xlsx": template(), "out/summary.csv": "my own notes\n"},
     ["batch", "{d}/job.xlsx", "-o", "{d}/out"], 2,
     "summary.csv: the output file exists already"),
    ("batch-summary-is-input", {"job.xlsx": template(), "summary.xlsx": template()},
     ["batch", "{d}/job.xlsx", "{d}/summary.xlsx", "-o", "{d}", "--force"], 2,
     "summary.xlsx: the output would overwrite the input file summary.xlsx"),
    # --- silent wrong answers become messages
    ("na-first-row", {"m.csv": "P1,#N/A,#N/A,#N/A\n" + M_TEXT, "r.csv": R_TEXT}, FIT, 2,
     "m.csv, row 1, column X: the cell holds the Excel error #N/A"),
    ("unrecognised-header", {"m.csv": "Punkt,Rechts,Hoch,Hoehe\n" + M_TEXT, "r.csv": R_TEXT},
     FIT, 2, "m.csv, row 1: the first row looks like a header"),
    ("comma-decimal-comma-header", {"m.csv": "name,x,y,z\na,1000,5,2000,25,300,125\n",
                                    "r.csv": R_TEXT}, FIT, 2,
     "m.csv, row 2: the line has 7 comma-separated fields, expected 4 (one per column of the "
     "header line): if the numbers use decimal commas, separate the fields with semicolons"),
    ("comma-fifth-field", {"m.csv": "a,1,5,2,3\n", "r.csv": R_TEXT}, FIT, 2,
     "m.csv, row 1: the line has 5 comma-separated fields, expected 4 (name, x, y, z)"),
    ("free-measured-in-um-reference-in-mm", {"m.csv": IN_UM, "r.csv": R_TEXT},
     FIT + ["--match", "free", "--model", "rigid"], 4,
     "times as far apart as the reference points, but the rigid model holds the scale at 1, "
     "which makes that 1: give each table its unit, or let the similarity model estimate the "
     "scale (--model similarity)"),
    ("tolerance-inf-free", PAIR, FIT + ["--match", "free", "--tolerance", "inf"], 2,
     "--tolerance inf: it must be a positive number (or blank)"),
    ("tolerance-negative", PAIR, FIT + ["--tolerance", "-1"], 2,
     "--tolerance -1: it must be a positive number (or blank)"),
    ("seed-negative", PAIR, FIT + ["--match", "free", "--seed", "-1"], 2,
     "--seed -1: it must be a whole number from 0 to 4294967295"),
    ("fixed-scale-inf", PAIR, FIT + ["--fixed-scale", "inf"], 2,
     "--fixed-scale inf: it must be a positive number"),
    ("outlier-nan", PAIR, FIT + ["--outlier-threshold", "nan"], 2,
     "--outlier-threshold nan: it must be a positive number"),
    ("workbook-tolerance-negative", {"job.xlsx": template(edit=setting("tolerance", -1))},
     ["report", "{d}/job.xlsx"], 2,
     "job.xlsx, sheet Settings, row 5, column Value: setting tolerance is -1: it must be a "
     "positive number (or blank)"),
    ("workbook-tolerance-true", {"job.xlsx": template(edit=setting("tolerance", True))},
     ["report", "{d}/job.xlsx"], 2, "setting tolerance is True: it must be a positive number"),
    ("workbook-outlier-nan", {"job.xlsx": template(edit=setting("outlier_threshold", "nan"))},
     ["report", "{d}/job.xlsx"], 2, "setting outlier_threshold is 'nan'"),
    ("workbook-seed-negative", {"job.xlsx": template(edit=setting("seed", -1))},
     ["report", "{d}/job.xlsx"], 2, "setting seed is -1: it must be a whole number"),
    ("workbook-name-is-range",
     {"job.xlsx": template(edit=lambda wb: setattr(wb.defined_names["cf_model"], "attr_text",
                                                   "Settings!$B$2:$B$3"))},
     ["report", "{d}/job.xlsx"], 2, "the name cf_model refers to 'Settings!$B$2:$B$3': it "
                                    "must refer to one cell"),
    # --- parameter files
    ("params-not-orthonormal", {"m.csv": M_TEXT, "p.json": edited(
        fit_params(), rotation_matrix=[[1, 0, 0], [0, 1, 0], [0, 0, 1.5]])},
     ["apply", "{d}/m.csv", "--params", "{d}/p.json", "--inverse"], 2,
     "rotation_matrix is not a rotation"),
    ("params-scale-zero", {"m.csv": M_TEXT, "p.json": edited(fit_params("similarity"), scale=0)},
     ["apply", "{d}/m.csv", "--params", "{d}/p.json", "--inverse"], 2,
     "the parameter file's scale is 0: a scale must be a positive number"),
    ("params-unknown-model", {"m.csv": M_TEXT, "p.json": edited(fit_params(), model="magic")},
     ["apply", "{d}/m.csv", "--params", "{d}/p.json"], 2,
     "the parameter file's model is 'magic'"),
    ("params-helmert-edited", {"m.csv": M_TEXT, "p.json": edited(fit_params(),
                                                                 helmert__tx=1.0)},
     ["apply", "{d}/m.csv", "--params", "{d}/p.json"], 2,
     "the parameter file's helmert block disagrees with its rotation_matrix, scale and "
     "translation (tx: 1.0 against"),
    ("params-parameters-edited", {"m.csv": M_TEXT, "p.json": edited(fit_params(),
                                                                    parameters__kappa_deg=0.0)},
     ["apply", "{d}/m.csv", "--params", "{d}/p.json"], 2,
     "the parameter file's parameters block disagrees"),
    ("params-euler-truncated", {"m.csv": M_TEXT, "p.json": edited(
        fit_params(), euler_opk_deg=[0.0, 0.0])},
     ["apply", "{d}/m.csv", "--params", "{d}/p.json"], 2,
     "the parameter file's euler_opk_deg block disagrees with its rotation_matrix, scale and "
     "translation (length: 2 against 3)"),
    ("params-without-units", {"m.csv": M_TEXT, "p.json": edited(fit_params(), units=None)},
     ["apply", "{d}/m.csv", "--params", "{d}/p.json"], 2,
     "the parameter file does not state its units (an entry units with measured and "
     "reference), so the unit of the points it transforms cannot be known"),
    ("params-list", {"m.csv": M_TEXT, "p.json": "[1, 2]"},
     ["apply", "{d}/m.csv", "--params", "{d}/p.json"], 2, "holds a JSON list, not the object"),
    ("params-null", {"m.csv": M_TEXT, "p.json": "null"},
     ["apply", "{d}/m.csv", "--params", "{d}/p.json"], 2, "holds a JSON null"),
    ("params-string", {"m.csv": M_TEXT, "p.json": '"hello"'},
     ["apply", "{d}/m.csv", "--params", "{d}/p.json"], 2, "holds a JSON string"),
    ("params-not-utf8", {"m.csv": M_TEXT, "p.json": b'{"model": "\xff\xfe rigid"}'},
     ["apply", "{d}/m.csv", "--params", "{d}/p.json"], 2, "not UTF-8 text"),
    # every other view left out, so that the scale itself reaches the points
    ("params-huge-scale", {"m.csv": M_TEXT, "p.json": edited(fit_params("similarity"),
                                                             scale=1e305, parameters=None,
                                                             helmert=None, matrix_4x4=None,
                                                             inverse=None, proj_string=None)},
     ["apply", "{d}/m.csv", "--params", "{d}/p.json"], 2,
     "transforms to a coordinate that is not a finite number"),
    ("params-singular-affine-inverse", {"m.csv": M_TEXT, "p.json": json.dumps(
        {"model": "affine", "matrix": [[1, 0, 0], [0, 1, 0], [0, 0, 0]],
         "translation": [0, 0, 0], "units": {"measured": None, "reference": None}})},
     ["apply", "{d}/m.csv", "--params", "{d}/p.json", "--inverse"], 3,
     "the transformation matrix is singular"),
    # --- tracebacks and hangs
    ("sigma-tiny", {"m.csv": "m1;0;0;0;1e-200\nm2;1;0;0;1\nm3;0;1;0;1\n", "r.csv": R_TEXT},
     FIT, 2, "m.csv, row 1, column Sigma: the sigma 1e-200 is outside the range 1e-20 to "
             "1e+20: check its unit"),
    ("sigma-huge", {"m.csv": "m1;0;0;0;1e200\nm2;1;0;0;1\nm3;0;1;0;1\n", "r.csv": R_TEXT},
     FIT, 2, "row 1, column Sigma: the sigma 1e+200 is outside the range"),
    ("workbook-sigma-tiny", {"job.xlsx": template(edit=lambda wb: wb["Measured"].__setitem__(
        "F3", 1e-200))}, ["report", "{d}/job.xlsx"], 2,
     "job.xlsx, sheet Measured, row 3, column Sigma: the sigma 1e-200 is outside the range"),
    ("apply-sigma-huge", {"m.csv": "m1;0;0;0;1e200\n", "p.json": json.dumps(fit_params())},
     ["apply", "{d}/m.csv", "--params", "{d}/p.json"], 2,
     "m.csv, row 1, column Sigma: the sigma 1e+200 is outside the range"),
    ("covariance-not-positive-definite",
     {"m.csv": "Name,X,Y,Z,sigma_x,sigma_y,sigma_z,sigma_xy\nm1,0,0,0,0.01,0.02,0.03,0.0003\n"
               "m2,1,0,0,0.01,0.02,0.03,\nm3,0,1,0,0.01,0.02,0.03,\n", "r.csv": R_TEXT},
     FIT, 2, "m.csv, row 2, column sigma_xy: the sigmas and covariances of the point do not "
             "form a positive definite covariance matrix"),
    ("covariance-without-axis-sigmas",
     {"m.csv": "Name,X,Y,Z,Sigma,sigma_xy\nm1,0,0,0,0.01,0.0001\nm2,1,0,0,0.01,\n"
               "m3,0,1,0,0.01,\n", "r.csv": R_TEXT},
     FIT, 2, "m.csv, row 1: the covariance column sigma_xy needs sigma_x, sigma_y and sigma_z "
             "as well: add those columns"),
    ("covariance-without-point-sigmas",
     {"m.csv": "Name,X,Y,Z,sigma_x,sigma_y,sigma_z,sigma_yz\nm1,0,0,0,,,,0.0001\n"
               "m2,1,0,0,0.01,0.02,0.03,\nm3,0,1,0,0.01,0.02,0.03,\n", "r.csv": R_TEXT},
     FIT, 2, "m.csv, row 2, column sigma_yz: the point has a covariance sigma_yz but no "
             "sigma_x, sigma_y, sigma_z: give its sigmas, or clear the covariance"),
    ("coordinate-1e303", {"m.csv": "m1,1e303,0,0\nm2,1,0,0\nm3,0,1,0\n", "r.csv": R_TEXT},
     FIT, 2, "m.csv, row 1, column X: 1e+303 is too large for a coordinate"),
    ("coordinate-1e149", {"m.csv": "m1,1e149,0,0\nm2,1e149,1,0\nm3,0,1e149,0\n",
                          "r.csv": R_TEXT}, FIT, 2, "is too large for a coordinate"),
    ("binary-file", {"m.csv": b"\x00\x01\x02" * 100, "r.csv": R_TEXT}, FIT, 2,
     "m.csv: this is not a text file"),
    ("whole-sheet-table", {"job.xlsx": whole_sheet_table()},
     ["fit", "{d}/job.xlsx", "{d}/job.xlsx"], 0, WHOLE_SHEET_NOTE),
    ("known-without-distance", PAIR, FIT + ["--known", "m1=m1"], 2,
     "known pairs go with distance matching (--match distance)"),
    ("no-common-names", {"m.csv": "q1,0,0,0\nq2,1,0,0\nq3,0,1,0\n", "r.csv": R_TEXT}, FIT, 4,
     "give common points the same names, or use free matching (--match free)"),
    # --- point files in and out
    ("report-three-inputs", {**PAIR, "x.csv": R_TEXT},
     ["report", "{d}/m.csv", "{d}/r.csv", "{d}/x.csv"], 2,
     "3 inputs: give one workbook, or two point files (measured and reference)"),
    ("report-pair-with-workbook", {"m.csv": M_TEXT, "job.xlsx": template()},
     ["report", "{d}/m.csv", "{d}/job.xlsx"], 2,
     "job.xlsx: give one workbook, or two point files (measured and reference), not a "
     "workbook in a pair"),
    ("report-pair-output-is-input", PAIR, ["report", "{d}/m.csv", "{d}/r.csv", "-o",
                                           "{d}/r.csv", "--force"], 2,
     "would overwrite the input file r.csv"),
    ("template-output-is-points", PAIR, ["template", "{d}/m.csv", "--measured", "{d}/m.csv",
                                         "--force"], 2, "would overwrite the input file m.csv"),
    ("template-bad-points", {"m.csv": "m1,abc,0,0\n"},
     ["template", "{d}/t.xlsx", "--measured", "{d}/m.csv"], 2,
     "m.csv, row 1, column X: 'abc' is not a number"),
    ("import-nothing", {"job.xlsx": template()}, ["import", "{d}/job.xlsx"], 2,
     "give --measured POINTS.csv, --reference POINTS.csv, or both"),
    ("import-output-is-points", {**PAIR, "job.xlsx": template()},
     ["import", "{d}/job.xlsx", "--measured", "{d}/m.csv", "-o", "{d}/m.csv", "--force"], 2,
     "would overwrite the input file m.csv"),
    ("import-in-place-and-output", {**PAIR, "job.xlsx": template()},
     ["import", "{d}/job.xlsx", "--measured", "{d}/m.csv", "--in-place", "-o", "{d}/x.xlsx"],
     2, "write either to a new file or in place, not both"),
    ("import-no-table", {**PAIR, "job.xlsx": template(edit=lambda wb: wb["Measured"].tables.pop(
        "Measured"))}, ["import", "{d}/job.xlsx", "--measured", "{d}/m.csv"], 2,
     "sheet Measured has no table named Measured"),
    ("decimal-comma-with-comma", PAIR, FIT + ["--apply", "{d}/m.csv", "--decimal-comma"], 2,
     "decimal commas need another separator than the comma: use semicolon, tab or space"),
    ("unknown-unit-in-settings", {"job.xlsx": template(edit=lambda wb: wb["Settings"].__setitem__(
        f"B{wb.defined_names['cf_measured_units'].attr_text.split('$')[-1]}", "inch"))},
     ["report", "{d}/job.xlsx"], 2,
     "sheet Settings, row 9, column Value: setting measured_units is 'inch': choose one of "
     "m, mm, um, ft, usft"),
    ("params-bad-units", {**PAIR, "p.json": json.dumps({**fit_params(),
                                                        "units": {"measured": "yd"}})},
     ["apply", "{d}/m.csv", "--params", "{d}/p.json"], 2,
     "unknown unit 'yd': choose one of m, mm, um, ft, usft"),
]


@pytest.mark.parametrize("case_id, files, args, code, message", CASES,
                         ids=[c[0] for c in CASES])
def test_bad_input_corpus(tmp_path, case_id, files, args, code, message):
    check_case(tmp_path, files, args, code, message, starts=("coordfit: error: ", "Usage:"))


def test_whole_sheet_table_reads_exactly_the_eight_points(tmp_path):
    """The table over A1:XFD1048576 is read as the eight filled rows: the exact note on
    stderr, and the fit of Table 1 that numpy's SVD gives on the template's own cells."""
    import numpy as np

    wb = template()
    assert wb["Measured"].max_row == 500  # the row the note names (see WHOLE_SHEET_NOTE)
    cells = {name: [row for row in wb[name].iter_rows(min_row=2, values_only=True)
                    if row[0] is not None] for name in ("Measured", "Reference")}
    assert [r[0] for r in cells["Measured"]] == [f"m{k}" for k in range(1, 9)]
    assert [r[0] for r in cells["Reference"]] == [f"m{k}" for k in range(1, 9)]
    P = np.array([r[1:4] for r in cells["Measured"]], dtype=float)
    Q = np.array([r[1:4] for r in cells["Reference"]], dtype=float)
    # the rigid least-squares fit (the template's model), Kabsch by numpy, in the test
    pm, qm = P.mean(axis=0), Q.mean(axis=0)
    U, _, Vt = np.linalg.svd((P - pm).T @ (Q - qm))
    R = Vt.T @ np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))]) @ U.T
    t = qm - R @ pm
    v = Q - (P @ R.T + t)

    code, out, err = run_case(tmp_path, {"job.xlsx": whole_sheet_table()},
                              ["fit", "{d}/job.xlsx", "{d}/job.xlsx", "--json"])
    assert code == 0
    assert err == WHOLE_SHEET_NOTE
    d = json.loads(out)
    assert d["model"] == "rigid" and d["n_common"] == 8
    assert [r["target"] for r in d["residuals"]] == [f"m{k}" for k in range(1, 9)]
    assert d["notes"] == [WHOLE_SHEET_NOTE[len("coordfit: note: "):-1]]
    # 1e-9 (mm) at coordinates of 3000: rounding; a row lost or shifted moves cm
    np.testing.assert_allclose(d["rotation_matrix"], R, rtol=0, atol=1e-12)
    np.testing.assert_allclose(d["translation"], t, rtol=0, atol=1e-9)
    np.testing.assert_allclose([[r["dx"], r["dy"], r["dz"]] for r in d["residuals"]], v,
                               rtol=0, atol=1e-9)
    assert d["rms"] == pytest.approx(np.sqrt(np.sum(v ** 2) / 8), rel=1e-9)
    # Table 1's rigid least-squares optimum, 0.0880466921 (the paper prints 0.0880)
    assert d["rms"] == pytest.approx(0.0880467, abs=1e-7)


def check_case(tmp_path, files, args, code, message, starts=("coordfit: error: ",)):
    """Run one case: its exit code, its message, and a refusal of one or two lines that
    starts as the command line's errors do."""
    exit_code, _, err = run_case(tmp_path, files, args)
    assert exit_code == code, err
    assert message in err
    if code:
        assert len(err.strip().splitlines()) <= 2
        assert err.startswith(starts)


def test_dev_zero_is_refused_quickly(tmp_path):
    (tmp_path / "r.csv").write_text(R_TEXT)
    with time_limit(10):
        code, _, err = run_case(tmp_path, {}, ["fit", "/dev/zero", "{d}/r.csv"], inputs=[])
    assert code == 2 and "zero: this is not a text file" in err


def test_endless_text_stream_is_refused(tmp_path, monkeypatch):
    import coordfit.engine.pointfile as pointfile

    monkeypatch.setattr(pointfile, "MAX_FILE_BYTES", 4 * 2 ** 20)
    (tmp_path / "big.csv").write_text("p,1,2,3\n" * 700000)
    code, _, err = run_case(tmp_path, {"r.csv": R_TEXT}, ["fit", "{d}/big.csv", "{d}/r.csv"],
                            inputs=["big.csv", "r.csv"])
    assert code == 2 and "big.csv: the file is larger than 4 MiB" in err


# ---------------------------------------------------------------------- batch
def test_batch_never_writes_over_an_input(tmp_path):
    site_report = template()  # a user's own workbook that happens to carry a report's name
    code, _, err = run_case(tmp_path, {"site.xlsx": template(), "site_report.xlsx": site_report},
                            ["batch", "{d}/site.xlsx", "{d}/site_report.xlsx", "-o", "{d}",
                             "--force"])
    assert code == 0, err
    summary = list(load_workbook(tmp_path / "summary.xlsx").active.iter_rows(values_only=True))
    reports = {Path(r[0]).name: Path(r[8]).name for r in summary[1:]}
    assert reports == {"site.xlsx": "site_report_2.xlsx",
                       "site_report.xlsx": "site_report_report.xlsx"}


def test_batch_same_names_in_two_folders_and_rerun(tmp_path):
    files = {"a/job.xlsx": template(), "b/job.xlsx": template()}
    code, _, err = run_case(tmp_path, files, ["batch", "{d}/a/job.xlsx", "{d}/b/job.xlsx",
                                              "-o", "{d}/out"])
    assert code == 0, err
    assert sorted(p.name for p in (tmp_path / "out").glob("*_report*.xlsx")) == [
        "job_report.xlsx", "job_report_2.xlsx"]
    # a re-run over the folder's workbooks skips coordfit's own outputs
    again = [str(p) for p in sorted((tmp_path / "out").glob("*.xlsx"))] + [
        str(tmp_path / "a/job.xlsx")]
    before = {p: digest(Path(p)) for p in again[:-1]}
    result = CliRunner().invoke(main, ["batch", *again, "-o", str(tmp_path / "out"), "--force"])
    assert result.exit_code == 0, result.stderr
    rows = list(load_workbook(tmp_path / "out" / "summary.xlsx").active.iter_rows(
        values_only=True))
    status = {Path(r[0]).name: (r[1], r[9]) for r in rows[1:]}
    assert status["summary.xlsx"][0] == "skipped"
    assert status["job_report_2.xlsx"] == (
        "skipped", "skipped: a coordfit report written by coordfit, not an input")
    assert status["job.xlsx"][0] == "ok"
    assert digest(Path(again[1])) == before[again[1]]  # job_report_2.xlsx was not an output


def test_batch_verdict_and_failure_count(tmp_path):
    files = {"pass.xlsx": template(edit=setting("tolerance", 1.0)),
             "fail.xlsx": template(edit=setting("tolerance", 0.1)),
             "bad.xlsx": template(edit=lambda wb: wb["Measured"].__setitem__("B3", "x"))}
    code, out, err = run_case(tmp_path, files, ["batch", "{d}/pass.xlsx", "{d}/fail.xlsx",
                                                "{d}/bad.xlsx", "-o", "{d}/out"])
    assert code == 101
    rows = {Path(r[0]).name: r for r in load_workbook(tmp_path / "out" / "summary.xlsx")
            .active.iter_rows(min_row=2, values_only=True)}
    assert rows["pass.xlsx"][1:4] == ("ok", 0, "PASS")
    assert rows["fail.xlsx"][1:4] == ("ok", 0, "FAIL")
    assert rows["bad.xlsx"][1:3] == ("error", 2)
    assert "fail.xlsx: FAIL" in out and "coordfit: 1 of 3 inputs failed" in err


def test_batch_unexpected_failure_fails_only_that_input(tmp_path, monkeypatch):
    import coordfit.excel_addin.batch as batch

    real = batch.make_report

    def flaky(path, *args, **kwargs):
        if Path(path).name == "two.xlsx":
            raise ZeroDivisionError("float division by zero")
        return real(path, *args, **kwargs)

    monkeypatch.setattr(batch, "make_report", flaky)
    code, _, _ = run_case(tmp_path, {"one.xlsx": template(), "two.xlsx": template(),
                                     "three.xlsx": template()},
                          ["batch", "{d}/one.xlsx", "{d}/two.xlsx", "{d}/three.xlsx", "-o",
                           "{d}/out"])
    assert code == 101
    assert sorted(p.name for p in (tmp_path / "out").glob("*_report.xlsx")) == [
        "one_report.xlsx", "three_report.xlsx"]


# ---------------------------------------------------------------------- workbooks
def test_total_row_and_rows_below_the_table_are_accounted_for(tmp_path):
    def edit(wb):
        ws = wb["Measured"]
        table = ws.tables["Measured"]
        ws["A10"] = "Total"
        table.ref = "A1:F10"
        table.totalsRowCount = 1
        ws["A12"], ws["B12"], ws["C12"], ws["D12"] = "m9", 1.0, 2.0, 3.0
    code, out, err = run_case(tmp_path, {"job.xlsx": template(edit=edit)},
                              ["report", "{d}/job.xlsx"])
    assert code == 0, err
    assert "8 common points" in out
    assert "row 10 is the table's Total row: not read as a point" in err
    assert "1 filled row(s) below the table Measured (rows 12-12) are not part of it" in err


def test_formulas_without_saved_values_are_refused(tmp_path):
    def edit(wb):
        ws = wb["Measured"]
        for r in (8, 9):
            ws[f"B{r}"] = f"=100+{r}"
    code, _, err = run_case(tmp_path, {"job.xlsx": template(edit=edit)},
                            ["report", "{d}/job.xlsx"])
    assert code == 2
    assert err == ("coordfit: error: job.xlsx, sheet Measured, row 8, column B: the cell holds "
                   "a formula whose value was never saved (the workbook was written by a program "
                   "that does not calculate): open it in Excel or LibreOffice and save it, or "
                   "paste the values\n")


def test_fit_on_a_workbook_uses_its_settings(tmp_path):
    code, out, _ = run_case(tmp_path, {"job.xlsx": template()},
                            ["fit", "{d}/job.xlsx", "{d}/job.xlsx", "--json"])
    assert code == 0 and json.loads(out)["model"] == "rigid"  # the example's Settings
    code, out, _ = run_case(tmp_path, {}, ["fit", "{d}/job.xlsx", "{d}/job.xlsx", "--json",
                                           "--model", "similarity"], inputs=["job.xlsx"])
    assert json.loads(out)["model"] == "similarity"  # an explicit option overrides


def test_formula_text_is_never_a_live_formula(tmp_path):
    names = ['=HYPERLINK("http://example.com")', "=cmd|' /C calc'!A0", "=1+"]

    def renamed(text):
        lines = text.splitlines()[1:]
        return "name;x;y;z\n" + "".join(
            f"{names[k] if k < 3 else ln.split(',')[0]};{';'.join(ln.split(',')[1:4])}\n"
            for k, ln in enumerate(lines))

    m_text, r_text = renamed(M_TEXT), renamed(R_TEXT)
    code, _, err = run_case(tmp_path, {"m.csv": m_text, "r.csv": r_text},
                            ["batch", "{d}/m.csv,{d}/r.csv", "-o", "{d}/out", "--units", "=1+"],
                            inputs=["m.csv", "r.csv"])
    assert code == 0, err
    wb = load_workbook(tmp_path / "out" / "m_report.xlsx")
    for ws in wb.worksheets:
        for row in ws.iter_rows():
            for cell in row:
                assert cell.data_type != "f", (ws.title, cell.coordinate, cell.value)
    texts = {c.value for ws in wb.worksheets for row in ws.iter_rows() for c in row}
    assert set(names) <= texts
    code, out, _ = run_case(tmp_path, {}, ["fit", "{d}/m.csv", "{d}/r.csv", "--apply",
                                           "{d}/m.csv", "--out", "{d}/moved.csv"],
                            inputs=["m.csv", "r.csv"])
    import csv
    moved = list(csv.reader((tmp_path / "moved.csv").read_text().splitlines()))
    assert [row[0] for row in moved[1:4]] == ["'" + n for n in names]


def test_out_csv_quotes_names(tmp_path):
    m = M_TEXT.replace("m1,", '"c,1",', 1)
    r = R_TEXT.replace("m1,", '"c,1",', 1)
    code, _, err = run_case(tmp_path, {"m.csv": m, "r.csv": r},
                            FIT + ["--apply", "{d}/m.csv", "--out", "{d}/moved.csv"])
    assert code == 0, err
    assert engine.read_points(tmp_path / "moved.csv").names[0] == "c,1"


# ---------------------------------------------------------------------- point files
@pytest.mark.parametrize("text, names, weights", [
    ("# exported by the total station\nname,x,y,z\na,1,2,3\nb,4,5,6\n", ("a", "b"), None),
    ("a;1,5;2;3;0,5\nb;4;5;6;2\n", ("a", "b"), [4.0, 0.25]),
    ("a\t1,5\t2\t3\t0.5\nb\t4\t5\t6\t2\n", ("a", "b"), [4.0, 0.25]),
    ("a 1,5 2 3 0,5\nb 4 5 6 2\n", ("a", "b"), [4.0, 0.25]),
    ("a,1,2,3\n#x,4,5,6\n", ("a", "#x"), None),
])
def test_point_file_layouts(tmp_path, text, names, weights):
    path = tmp_path / "p.txt"
    path.write_text(text)
    ps = engine.read_points(path)
    assert ps.names == names
    assert (ps.weights is None) if weights is None else ps.weights.tolist() == weights


def test_utf16_unicode_text(tmp_path):
    path = tmp_path / "u.txt"
    path.write_bytes("Name\tX\tY\tZ\nPunkt 1\t1,5\t2\t3\n".encode("utf-16"))
    ps = engine.read_points(path)
    assert ps.names == ("Punkt 1",) and ps.coords.tolist() == [[1.5, 2.0, 3.0]]


def test_affine_onto_a_planar_reference(tmp_path):
    files = {"m.csv": "p1,0,0,0\np2,10,0,1\np3,0,10,2\np4,10,10,5\np5,5,5,9\n",
             "r.csv": "p1,0,0,0\np2,10,0,0\np3,0,10,0\np4,10,10,0\np5,5,5,0\n"}
    code, out, err = run_case(tmp_path, files, FIT + ["--model", "affine", "--json"])
    assert code == 0, err
    d = json.loads(out)
    assert d["paper_form"]["xc"] == [None, None, None]
    assert "does not exist: the matrix A is singular" in d["paper_form"]["note"]
    assert d["matrix"][2] == pytest.approx([0, 0, 0], abs=1e-12)


# ---------------------------------------------------------------------- file hygiene
def test_outputs_get_the_users_umask_and_are_fsynced(tmp_path, monkeypatch):
    synced = []
    real_fsync = os.fsync
    monkeypatch.setattr(safe_write.os, "fsync", lambda fd: (synced.append(fd), real_fsync(fd)))
    old = os.umask(0o022)
    try:
        code, _, err = run_case(tmp_path, {"job.xlsx": template()}, ["report", "{d}/job.xlsx"])
    finally:
        os.umask(old)
    assert code == 0, err
    mode = stat.S_IMODE((tmp_path / "job_report.xlsx").stat().st_mode)
    assert mode == 0o644
    assert synced  # the file (and its folder) were flushed before and after the rename


def test_disk_full_gives_one_message_and_leaves_nothing(tmp_path, monkeypatch):
    real_write = os.write

    def full(fd, data):
        if len(data) > 1000:
            raise OSError(errno.ENOSPC, "No space left on device")
        return real_write(fd, data)

    save_workbook(template(), tmp_path / "job.xlsx")
    monkeypatch.setattr(safe_write.os, "write", full)
    code, _, err = run_case(tmp_path, {}, ["report", "{d}/job.xlsx"], inputs=["job.xlsx"])
    assert code == 2
    assert err == ("coordfit: error: " + str(tmp_path / "job_report.xlsx") + ": the disk is "
                   "full: free some space (or choose another folder) and run again; nothing was "
                   "written\n")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["job.xlsx"]


def test_read_only_folder_is_not_called_a_locked_file(tmp_path, monkeypatch):
    real_open = os.open

    def denied(path, flags, mode=0o777, **kw):
        if str(path).endswith(safe_write.TEMP_SUFFIX):
            raise PermissionError(errno.EACCES, "Permission denied")
        return real_open(path, flags, mode, **kw)

    save_workbook(template(), tmp_path / "job.xlsx")
    monkeypatch.setattr(safe_write.os, "open", denied)
    code, _, err = run_case(tmp_path, {}, ["report", "{d}/job.xlsx"], inputs=["job.xlsx"])
    assert code == 2
    assert "cannot write in the folder" in err and "Excel" not in err


def test_stale_temporaries_of_killed_runs_are_removed(tmp_path):
    dead = tmp_path / f".job_report.xlsx.999999999.abcd{safe_write.TEMP_SUFFIX}"
    dead.write_bytes(b"x" * 1000)
    mine = tmp_path / f".job_report.xlsx.{os.getpid()}.ef01{safe_write.TEMP_SUFFIX}"
    mine.write_bytes(b"y")
    code, _, err = run_case(tmp_path, {"job.xlsx": template()}, ["report", "{d}/job.xlsx"])
    assert code == 0, err
    assert not dead.exists() and mine.exists()  # only a writer that no longer runs
