"""What the readers say (a column not read) reaches every front end once: the command
line's JSON and stderr, CF_FIT's note rows, the report's Summary and the live script's
sheet, because the readers' notes go into :func:`coordfit.excel_addin.jobs.run_job` and come back
with its result."""
import csv
import json
import os
from pathlib import Path

os.environ.setdefault("XLWINGS_ON_SERVER", "true")
os.environ.setdefault("XLWINGS_LICENSE_KEY", "noncommercial")

import openpyxl  # noqa: E402
from click.testing import CliRunner  # noqa: E402
from test_live import FakeBook  # noqa: E402
from test_udfs import call  # noqa: E402

from coordfit.excel_addin.files.template import build_template  # noqa: E402
from coordfit.excel_addin.frontends import live  # noqa: E402
from coordfit.excel_addin.frontends.cli import main  # noqa: E402
from coordfit.excel_addin.jobs import run_job  # noqa: E402
from coordfit.excel_addin.settings import validated  # noqa: E402
from coordfit.excel_addin.tables import read_table  # noqa: E402

MEASURED = [["Name", "X", "Y", "Z", "comment"], ["a", 0, 0, 0, "pillar"],
            ["b", 10, 0, 0, "nail"], ["c", 0, 10, 0, ""], ["d", 0, 0, 10, "bolt"],
            ["e", 10, 10, 10, "reset 2019"]]
REFERENCE = [["Name", "X", "Y", "Z"], ["a", 1, 0, 0], ["b", 11, 0, 0], ["c", 1, 10, 0],
             ["d", 1, 0, 10], ["e", 11, 10, 10.01]]
COMMENT_NOTE = "column 'comment' (column 5) is not one coordfit reads: not read"
EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def write_csv(path: Path, rows) -> Path:
    path.write_text("\n".join(",".join(map(str, row)) for row in rows) + "\n")
    return path


def notes_of(lines) -> list:
    return [line for line in lines if line.startswith("coordfit: note: ")]


def test_the_command_line_gives_the_note_once_in_json_and_on_stderr(tmp_path):
    m, r = write_csv(tmp_path / "m.csv", MEASURED), write_csv(tmp_path / "r.csv", REFERENCE)
    note = f"m.csv: {COMMENT_NOTE}"
    out = CliRunner().invoke(main, ["fit", str(m), str(r), "--model", "rigid", "--json"])
    assert out.exit_code == 0, out.output
    assert json.loads(out.stdout)["notes"] == [note]
    assert notes_of(out.stderr.splitlines()) == [f"coordfit: note: {note}"]
    text = CliRunner().invoke(main, ["fit", str(m), str(r), "--model", "rigid"])
    assert notes_of(text.stderr.splitlines()) == [f"coordfit: note: {note}"]


def test_the_report_summary_and_report_command_give_the_note_once(tmp_path):
    m, r = write_csv(tmp_path / "m.csv", MEASURED), write_csv(tmp_path / "r.csv", REFERENCE)
    out = CliRunner().invoke(main, ["report", str(m), str(r), "--model", "rigid", "-o",
                                    str(tmp_path / "rep.xlsx")])
    assert out.exit_code == 0, out.output
    note = f"m.csv: {COMMENT_NOTE}"
    assert [n[len("coordfit: note: "):] for n in notes_of(out.stderr.splitlines())
            ] == [note]
    ws = openpyxl.load_workbook(tmp_path / "rep.xlsx", read_only=True)["Summary"]
    assert [row[1] for row in ws.iter_rows(values_only=True, max_col=2)
            if row and row[0] == "Note"] == [note]


def test_cf_fit_has_the_note_row():
    table = call("cf_fit", MEASURED, REFERENCE, "rigid")
    assert [row[1] for row in table if row[0] == "note"] == [f"measured range: {COMMENT_NOTE}"]


def test_the_live_script_writes_the_note_on_its_summary_sheet():
    wb = build_template(example=True)
    ws = wb["Measured"]
    ws["G1"] = "comment"
    ws["G2"] = "pillar"
    ws.tables["Measured"].ref = "A1:G9"
    book = FakeBook(wb)
    live.run(book)
    cells = book.sheets["cf_Summary"].cells
    notes = [cells.get((row, 2)) for (row, col), v in cells.items() if col == 1 and v == "Note"]
    assert notes == ["live.xlsx, sheet Measured: column 'comment' (column 7) is not one "
                     "coordfit reads: not read"]


def test_a_site_job_keeps_the_readers_notes():
    """The site calibration's own path (fit_site) takes the notes too, before its own."""
    gnss, grid = (list(csv.reader((EXAMPLES / name).read_text().splitlines()))
                  for name in ("site_gnss.csv", "site_grid.csv"))
    notes: list = []
    used, every = read_table([gnss[0] + ["comment"]] + [[r[0], *map(float, r[1:]), "x"]
                                                         for r in gnss[1:]],
                             source="gnss", notes=notes)
    grid_used, grid_every = read_table([grid[0]] + [[r[0], *map(float, r[1:])]
                                                    for r in grid[1:]], source="grid")
    settings = validated({"model": "site", "measured_crs": "EPSG:4937",
                          "projection": "EPSG:25832"})
    result = run_job(used, grid_used, settings, measured_all=every, reference_all=grid_every,
                     notes=notes)
    assert notes == [f"gnss: {COMMENT_NOTE}"]
    assert result.notes[0] == notes[0]
    assert result.notes.count(notes[0]) == 1
