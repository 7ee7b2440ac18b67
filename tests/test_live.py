"""The live Run script against a stand-in for the xlwings object model, and the
check that it writes the same sheets as the report workbook (shared layout)."""
import os

os.environ.setdefault("XLWINGS_ON_SERVER", "true")
os.environ.setdefault("XLWINGS_LICENSE_KEY", "noncommercial")

import pytest  # noqa: E402
from openpyxl.utils import range_boundaries  # noqa: E402

from excel_addin import live  # noqa: E402
from excel_addin.layout import report_layout  # noqa: E402
from excel_addin.report import fit_book, render  # noqa: E402
from excel_addin.template import build_template  # noqa: E402


class FakeRange:
    def __init__(self, sheet, r1, c1, r2=None, c2=None):
        self.sheet, self.row, self.column = sheet, r1, c1
        self.r2, self.c2 = r2 or r1, c2 or c1
        self.font = type("Font", (), {"bold": False})()
        self.left, self.top = c1 * 50.0, r1 * 15.0

    @property
    def value(self):
        grid = [[self.sheet.cells.get((r, c)) for c in range(self.column, self.c2 + 1)]
                for r in range(self.row, self.r2 + 1)]
        return grid[0][0] if (self.r2, self.c2) == (self.row, self.column) else grid

    @value.setter
    def value(self, grid):
        for i, row in enumerate(grid):
            for j, v in enumerate(row):
                if isinstance(v, str) and v.startswith("'"):
                    v = v[1:]  # as Excel does: the apostrophe only marks text, it is not shown
                self.sheet.cells[(self.row + i, self.column + j)] = v

    @property
    def number_format(self):
        return None

    @number_format.setter
    def number_format(self, fmt):
        self.sheet.formats[(self.column, self.row, self.r2)] = fmt


class FakeChart:
    def __init__(self, **kw):
        self.kw, self.chart_type, self.source = kw, None, None

    def set_source_data(self, rng):
        self.source = rng

    def delete(self):
        pass


class FakeCharts(list):
    def add(self, **kw):
        self.append(FakeChart(**kw))
        return self[-1]


class FakeSheet:
    def __init__(self, name):
        self.name, self.cells, self.formats = name, {}, {}
        self.charts, self.tables = FakeCharts(), {}

    def range(self, a, b=None):
        if isinstance(a, str):
            c1, r1, c2, r2 = range_boundaries(a if ":" in a else f"{a}:{a}")
            return FakeRange(self, r1, c1, r2, c2)
        return FakeRange(self, a[0], a[1], *(b if b else (None, None)))

    def clear(self):
        self.cells.clear()


class FakeTable:
    def __init__(self, rng):
        self.range = rng


class FakeSheets(list):
    def __getitem__(self, key):
        if isinstance(key, str):
            return next(s for s in self if s.name == key)
        return list.__getitem__(self, key)

    def add(self, name, after=None):
        self.append(FakeSheet(name))
        return self[-1]


class FakeName:
    def __init__(self, rng):
        self.refers_to_range = rng


class FakeBook:
    """The parts of xlwings.Book that the live script uses, loaded from an openpyxl workbook."""

    def __init__(self, wb):
        self.name = "live.xlsx"
        self.sheets = FakeSheets()
        self.names = {}
        self.app = type("App", (), {"alerts": [], "alert": lambda s, msg, title="": s.alerts
                                    .append(msg)})()
        for ws in wb.worksheets:
            sheet = FakeSheet(ws.title)
            for row in ws.iter_rows():
                for c in row:
                    if c.value is not None:
                        sheet.cells[(c.row, c.column)] = c.value
            for t in ws.tables.values():
                sheet.tables[t.displayName] = FakeTable(sheet.range(t.ref))
            self.sheets.append(sheet)
        for name, dn in wb.defined_names.items():
            sheet_name, coord = next(iter(dn.destinations))
            self.names[name] = FakeName(self.sheets[sheet_name].range(coord.replace("$", "")))


@pytest.fixture
def book():
    return FakeBook(build_template(example=True))


def test_live_run_writes_the_report_sheets(book):
    live.run(book)
    names = [s.name for s in book.sheets]
    assert names[-3:] == ["cf_Summary", "cf_Residuals", "cf_Transformed"]
    residuals = book.sheets["cf_Residuals"]
    assert residuals.cells[(1, 7)] == "dS" and residuals.cells[(4, 2)] == "m3"
    assert residuals.cells[(4, 7)] == pytest.approx(0.1471, abs=1e-4)
    assert [c.chart_type for c in residuals.charts] == ["column_clustered", "xy_scatter_lines",
                                                        "column_clustered"]
    # the measured and reference tables were only read
    assert book.sheets["Measured"].cells[(2, 1)] == "m1"


def test_live_sheets_equal_report_workbook_sheets(book):
    live.run(book)
    data = live.read_book(book)
    layout = report_layout(fit_book(data), data.measured_all, settings=data.settings,
                           input_name="live.xlsx")
    wb = render(layout)
    for title in live.OUTPUT_SHEETS:
        ws = wb[title]
        expected = {(c.row, c.column): c.value for row in ws.iter_rows() for c in row
                    if c.value is not None}
        written = {k: v for k, v in book.sheets[live.owned_name(title)].cells.items()
                   if v is not None}
        if title == "Summary":  # the run date differs between the two runs
            expected = {k: v for k, v in expected.items() if k[0] != 4}
            written = {k: v for k, v in written.items() if k[0] != 4}
        assert written == expected, title


def test_live_run_reports_errors_as_an_alert(book):
    book.sheets["Measured"].cells[(3, 2)] = "abc"
    live._run_with_alert(book)  # what both entry points run
    assert book.app.alerts == ["live.xlsx, sheet Measured, row 3, column X: 'abc' is not a number"]
    assert "cf_Summary" not in [s.name for s in book.sheets]


def test_lite_script_is_registered():
    import xlwings.server

    meta = xlwings.server.custom_scripts_meta(live)
    assert [m["function_name"] for m in meta] == ["coordfit_run"]
