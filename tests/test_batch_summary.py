"""The batch summary is a report of its own: the report's header style, fitted widths,
print titles, the job's page header and footer, and one row per input with its model,
points, check points, RMS, largest dS, outliers, warnings and verdict."""
import csv
import datetime
import json

import numpy as np
import pytest
from click.testing import CliRunner
from openpyxl import load_workbook
from test_bad_input_corpus import run_case, setting, template

from coordfit.excel_addin.frontends.cli import main

COLUMNS = ["input", "status", "exit_code", "verdict", "n_common", "rms", "max_ds",
           "max_ds_point", "report", "message", "model", "n_check", "outliers", "warnings",
           "reason"]
TOLERANCE = 0.01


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


def fit_json(tmp_path, m, r):
    result = CliRunner().invoke(main, ["fit", str(tmp_path / m), str(tmp_path / r), "--json",
                                       "--model", "similarity"])
    assert result.exit_code == 0, result.stderr
    return json.loads(result.stdout)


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
    assert ws.print_area == "'Summary'!$A$1:$O$5"  # long text past the table is not printed
    assert ws.page_setup.fitToWidth == 1 and ws.page_setup.orientation == "landscape"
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
    rms = COLUMNS.index("rms")
    assert all(row[rms].number_format == "0.0000" for row in ws.iter_rows(min_row=2)
               if row[rms].value is not None)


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
