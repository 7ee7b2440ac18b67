"""The batch summary is a report of its own: the report's header style, fitted widths,
print titles, the job's page header and footer, one page wide, and one row per input with
its model, points, check points, RMS, largest dS, outliers, warnings, verdict, RMS and
largest dH and dV, and a link to its report."""
import csv
import datetime
import json
import os
from pathlib import Path
from urllib.parse import unquote

import numpy as np
import pytest
from click.testing import CliRunner
from openpyxl import load_workbook
from test_bad_input_corpus import run_case, setting, template

from coordfit.excel_addin.batch import BatchPlan, write_summary
from coordfit.excel_addin.frontends.cli import main

COLUMNS = ["input", "status", "exit_code", "verdict", "n_common", "rms", "max_ds",
           "max_ds_point", "report", "message", "model", "n_check", "outliers", "warnings",
           "reason", "rms_dh", "rms_dv", "max_dh", "max_dv"]
LENGTHS = ["rms", "max_ds", "rms_dh", "rms_dv", "max_dh", "max_dv"]
TOLERANCE = 0.01
EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
SITE_OPTIONS = ["--model", "site", "--measured-crs", "EPSG:4937", "--projection", "EPSG:25832"]


def _points(rng, n):
    return [(f"p{i}", *rng.uniform(0, 100, 2), rng.uniform(0, 30)) for i in range(n)]


def _text(points):
    return "".join(f"{n},{x:.4f},{y:.4f},{z:.4f}\n" for n, x, y, z in points)


def blunder_pair(rng):
    """12 points shifted by (10, 20, 0) with 1 mm noise, and a 5 cm blunder at p3."""
    pts = _points(rng, 12)
    moved = [(n, x + 10 + rng.normal(0, 0.001) + (0.05 if n == "p3" else 0),
              y + 20 + rng.normal(0, 0.001), z + rng.normal(0, 0.001)) for n, x, y, z in pts]
    return _text(pts), _text(moved)


def feet_pair(rng):
    """The measured points in feet, the reference in metres: a scale of 0.3048."""
    pts = _points(rng, 8)
    return (_text([(n, x / 0.3048, y / 0.3048, z / 0.3048) for n, x, y, z in pts]),
            _text(pts))


def fit_json(tmp_path, m, r, options=("--model", "similarity")):
    result = CliRunner().invoke(main, ["fit", str(tmp_path / m), str(tmp_path / r), "--json",
                                       *options])
    assert result.exit_code == 0, result.stderr
    return json.loads(result.stdout)


def dh_dv(fit):
    """rms_dh, rms_dv, max_dh, max_dv of a fit's JSON residuals (dV: its dZ)."""
    dx, dy, dz = (np.array([r[k] for r in fit["residuals"]], dtype=float)
                  for k in ("dx", "dy", "dz"))
    dh = np.hypot(dx, dy)
    return {"rms_dh": np.sqrt(np.mean(dh ** 2)), "rms_dv": np.sqrt(np.mean(dz ** 2)),
            "max_dh": dh.max(), "max_dv": np.abs(dz).max()}


def sheet_rows(path):
    ws = load_workbook(path)["Summary"]
    return [dict(zip(COLUMNS, r)) for r in ws.iter_rows(min_row=2, values_only=True)]


@pytest.fixture
def batch(tmp_path):
    rng = np.random.default_rng(20261216)
    m12, r12 = blunder_pair(rng)
    ft, metres = feet_pair(rng)

    def check_point(wb):  # m8 of the example is a check point (Use = N)
        setting("tolerance", 1.0)(wb)
        wb["Measured"]["E9"] = "N"

    files = {"site.xlsx": template(edit=check_point), "m12.csv": m12, "r12.csv": r12,
             "ft.csv": ft, "m.csv": metres, "bad.csv": "a,1,2\n"}
    code, out, err = run_case(tmp_path, files, [
        "batch", "{d}/site.xlsx", "{d}/m12.csv,{d}/r12.csv", "{d}/ft.csv,{d}/m.csv",
        "{d}/bad.csv,{d}/r12.csv", "-o", "{d}/out", "--model", "similarity", "--tolerance",
        str(TOLERANCE), "--project", "Bridge & Co", "--operator", "A. Surveyor", "--jobs", "1"])
    assert code == 101, err
    return tmp_path


def test_summary_is_styled_and_printed_as_a_report(batch):
    wb = load_workbook(batch / "out" / "summary.xlsx")
    assert wb.properties.title == "coordfit batch summary"
    assert wb.sheetnames == ["Summary"]
    ws = wb["Summary"]
    header = [c for c in ws[1]]
    assert [c.value for c in header] == COLUMNS
    assert all(c.font.b for c in header)
    assert {c.fill.fgColor.rgb for c in header} == {"00DDEBF7"}
    assert ws.freeze_panes == "A2"
    assert ws.print_title_rows == "$1:$1"  # the header row on every printed page
    assert ws.print_area == "'Summary'!$A$1:$S$5"  # long text past the table is not printed
    assert ws.page_setup.orientation == "landscape"
    today = datetime.date.today().isoformat()
    assert (ws.oddHeader.left.text, ws.oddHeader.center.text, ws.oddHeader.right.text) == (
        "Bridge && Co / A. Surveyor", "batch of 4 inputs", f"report {today}")
    assert (ws.oddFooter.left.text, ws.oddFooter.center.text, ws.oddFooter.right.text) == (
        "&A", "coordfit batch summary", "page &P of &N")
    # widths that fit: every header, and every short value, is narrower than its column
    for c, name in enumerate(COLUMNS, start=1):
        letter = header[c - 1].column_letter
        width = ws.column_dimensions[letter].width
        assert width >= len(name), name
        for row in ws.iter_rows(min_row=2, min_col=c, max_col=c):
            value = row[0].value
            if isinstance(value, str) and len(value) <= 20:
                assert width >= len(value), (name, value)
    for name in LENGTHS:
        k = COLUMNS.index(name)
        assert all(row[k].number_format == "0.0000" for row in ws.iter_rows(min_row=2)
                   if row[k].value is not None), name


def test_summary_prints_one_page_wide_on_as_many_pages_as_it_needs(batch):
    ws = load_workbook(batch / "out" / "summary.xlsx")["Summary"]
    assert ws.sheet_properties.pageSetUpPr.fitToPage
    assert ws.page_setup.fitToWidth == 1
    assert not ws.page_setup.fitToHeight  # 0: as many pages tall as the rows need
    assert ws.page_setup.orientation == "landscape"
    # the print area is the whole table: every column, the new ones at the end too
    assert ws.print_area == f"'Summary'!$A$1:${ws.cell(1, len(COLUMNS)).column_letter}$5"


def test_every_column_is_wider_than_its_header(batch):
    ws = load_workbook(batch / "out" / "summary.xlsx")["Summary"]
    for cell in ws[1]:
        width = ws.column_dimensions[cell.column_letter].width
        assert width >= len(cell.value) + 2, cell.value  # bold, with a little room
    widths = {c.value: ws.column_dimensions[c.column_letter].width for c in ws[1]}
    assert widths["n_common"] > len("n_common") + 2 and widths["max_ds_point"] > 14
    # the long-text columns keep their widths (at least)
    assert widths["message"] >= 48 and widths["reason"] >= 40 and widths["report"] >= 30


def test_each_report_cell_links_to_its_report(batch):
    folder = batch / "out"
    ws = load_workbook(folder / "summary.xlsx")["Summary"]
    with open(folder / "summary.csv", newline="", encoding="utf-8") as fh:
        table = list(csv.DictReader(fh))
    report = COLUMNS.index("report")
    linked = 0
    for row, text_row in zip(ws.iter_rows(min_row=2), table):
        cell = row[report]
        assert text_row["report"] == (cell.value or "")  # the CSV: the plain path
        if not cell.value:  # bad.csv: no report, no link
            assert cell.hyperlink is None and text_row["status"] == "error"
            continue
        target = cell.hyperlink.target
        assert not os.path.isabs(target) and ":" not in target  # relative, no file: URL
        assert target == Path(cell.value).name  # the reports are beside the summary
        assert (folder / unquote(target)).samefile(cell.value)
        assert cell.style == "Hyperlink"
        assert cell.font.u == "single" and cell.font.color.rgb.endswith("0563C1")
        linked += 1
    assert linked == 3


def test_a_report_elsewhere_is_linked_with_parent_steps(tmp_path):
    """A summary saved away from the reports links up and down to each: ../ as needed,
    a space and a # escaped as in a URL."""
    report = tmp_path / "reports" / "site #2_report.xlsx"
    report.parent.mkdir()
    report.write_bytes(b"")
    elsewhere = tmp_path / "summaries" / "2026"
    plan = BatchPlan(outdir=elsewhere, summary_xlsx=elsewhere / "summary.xlsx",
                     summary_csv=elsewhere / "summary.csv")
    elsewhere.mkdir(parents=True)
    write_summary([{"input": "a.xlsx", "status": "ok", "report": str(report)},
                   {"input": "b.xlsx", "status": "error", "report": ""}], plan)
    ws = load_workbook(plan.summary_xlsx)["Summary"]
    first, second = (row[COLUMNS.index("report")] for row in ws.iter_rows(min_row=2))
    assert first.value == str(report)
    assert first.hyperlink.target == "../../reports/site%20%232_report.xlsx"
    assert (elsewhere / unquote(first.hyperlink.target)).resolve() == report.resolve()
    assert second.value is None and second.hyperlink is None


def test_site_job_gives_rms_and_largest_dh_and_dv(tmp_path):
    gnss, grid = EXAMPLES / "site_gnss.csv", EXAMPLES / "site_grid.csv"
    out = CliRunner().invoke(main, ["batch", "-o", str(tmp_path / "site"), f"{gnss},{grid}",
                                    *SITE_OPTIONS, "--jobs", "1"])
    assert out.exit_code == 0, out.output
    (row,) = sheet_rows(tmp_path / "site" / "summary.xlsx")
    fit = fit_json(EXAMPLES, "site_gnss.csv", "site_grid.csv", SITE_OPTIONS)
    expected = dh_dv(fit)  # dZ of a site's residuals is its vertical adjustment's dV
    assert row["model"] == "site" and len(fit["residuals"]) == row["n_common"] == 8
    for name, value in expected.items():
        assert row[name] == pytest.approx(value, rel=1e-12), name
    assert row["rms_dh"] == pytest.approx(fit["horizontal"]["rms_dH"], rel=1e-12)
    assert row["rms_dv"] == pytest.approx(fit["vertical"]["rms_dV"], rel=1e-12)
    assert row["max_dh"] == pytest.approx(max(r["dH"] for r in fit["residuals"]), rel=1e-12)
    with open(tmp_path / "site" / "summary.csv", newline="", encoding="utf-8") as fh:
        (text_row,) = list(csv.DictReader(fh))
    for name in expected:
        assert float(text_row[name]) == pytest.approx(row[name], rel=1e-15)

    # heights passed through: no dV to summarise
    out = CliRunner().invoke(main, ["batch", "-o", str(tmp_path / "flat"), f"{gnss},{grid}",
                                    *SITE_OPTIONS, "--vertical", "none", "--jobs", "1"])
    assert out.exit_code == 0, out.output
    (row,) = sheet_rows(tmp_path / "flat" / "summary.xlsx")
    assert row["rms_dh"] == pytest.approx(expected["rms_dh"], rel=1e-9)
    assert (row["rms_dv"], row["max_dv"]) == (None, None)


def test_3d_and_plane_jobs_give_dh_and_dv_where_they_mean_something(batch, tmp_path):
    row = next(r for r in sheet_rows(batch / "out" / "summary.xlsx")
               if r["input"].startswith(str(batch / "m12.csv")))
    for name, value in dh_dv(fit_json(batch, "m12.csv", "r12.csv")).items():
        assert row[name] == pytest.approx(value, rel=1e-12), name

    m, r = EXAMPLES / "seed1_measured.csv", EXAMPLES / "seed1_reference.csv"
    out = CliRunner().invoke(main, ["batch", "-o", str(tmp_path / "plane"), f"{m},{r}",
                                    "--model", "helmert2d", "--jobs", "1"])
    assert out.exit_code == 0, out.output
    (row,) = sheet_rows(tmp_path / "plane" / "summary.xlsx")
    fit = fit_json(EXAMPLES, m.name, r.name, ("--model", "helmert2d"))
    expected = dh_dv(fit)
    assert (row["rms_dh"], row["max_dh"]) == (
        pytest.approx(expected["rms_dh"], rel=1e-12), pytest.approx(expected["max_dh"],
                                                                    rel=1e-12))
    assert (row["rms_dv"], row["max_dv"]) == (None, None)
    with open(tmp_path / "plane" / "summary.csv", newline="", encoding="utf-8") as fh:
        (text_row,) = list(csv.DictReader(fh))
    assert (text_row["rms_dv"], text_row["max_dv"]) == ("", "")


def test_summary_rows_give_each_inputs_fit(batch):
    rows = {r[0].split(",")[0].split("/")[-1]: dict(zip(COLUMNS, r)) for r in
            load_workbook(batch / "out" / "summary.xlsx")["Summary"].iter_rows(
                min_row=2, values_only=True)}
    assert list(rows) == ["site.xlsx", "m12.csv", "ft.csv", "bad.csv"]  # in input order

    blunder = fit_json(batch, "m12.csv", "r12.csv")
    ds = {r["target"]: r["ds"] for r in blunder["residuals"]}
    worst = max(ds, key=ds.get)
    row = rows["m12.csv"]
    assert (row["status"], row["exit_code"], row["model"], row["n_common"], row["n_check"]) == (
        "ok", 0, "similarity", 12, 0)
    assert row["rms"] == pytest.approx(blunder["rms"], rel=1e-12)
    assert (row["max_ds"], row["max_ds_point"]) == (pytest.approx(ds[worst], rel=1e-12), "p3")
    assert worst == "p3" and ds["p3"] > TOLERANCE
    assert row["verdict"] == "FAIL"  # the pair's verdict comes from --tolerance
    flagged = [r["target"] for r in blunder["residuals"] if r["outlier"]]
    assert "p3" in flagged and row["outliers"] == ", ".join(flagged)
    assert row["warnings"] is None

    feet = fit_json(batch, "ft.csv", "m.csv")
    row = rows["ft.csv"]
    assert row["model"] == "similarity" and row["n_common"] == 8
    assert row["warnings"] == "; ".join(feet["warnings"])
    assert "is close to the ratio of ft to m" in row["warnings"]
    max_ds = max(r["ds"] for r in feet["residuals"])
    assert row["verdict"] == ("PASS" if max_ds <= TOLERANCE else "FAIL") == "PASS"

    row = rows["site.xlsx"]  # its own Settings: tolerance 1.0, rigid, m8 a check point
    assert (row["model"], row["n_common"], row["n_check"], row["verdict"]) == (
        "rigid", 7, 1, "PASS")

    row = rows["bad.csv"]
    assert (row["status"], row["exit_code"], row["verdict"], row["model"]) == (
        "error", 2, None, None)
    assert "bad.csv, row 1, column Z: the coordinate is missing" in row["message"]


def test_summary_csv_has_the_same_columns_and_values(batch):
    with open(batch / "out" / "summary.csv", newline="", encoding="utf-8") as fh:
        table = list(csv.reader(fh))
    sheet = list(load_workbook(batch / "out" / "summary.xlsx")["Summary"].iter_rows(
        values_only=True))
    assert table[0] == COLUMNS
    assert len(table) == len(sheet) == 5
    for text_row, cell_row in zip(table[1:], sheet[1:]):
        for text, value in zip(text_row, cell_row):
            if isinstance(value, float):  # a workbook keeps 16 significant digits
                assert float(text) == pytest.approx(value, rel=1e-15)
            else:
                assert text == ("" if value is None else str(value))
