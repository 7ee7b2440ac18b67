"""The live Run script against a stand-in for the xlwings object model, and the
check that it writes the same sheets as the report workbook (shared layout)."""
import os

os.environ.setdefault("XLWINGS_ON_SERVER", "true")
os.environ.setdefault("XLWINGS_LICENSE_KEY", "noncommercial")

import pytest  # noqa: E402
from openpyxl import load_workbook  # noqa: E402
from openpyxl.utils import range_boundaries  # noqa: E402

from coordfit.excel_addin.files.report import render  # noqa: E402
from coordfit.excel_addin.files.template import build_template  # noqa: E402
from coordfit.excel_addin.frontends import live  # noqa: E402
from coordfit.excel_addin.jobs import fit_book  # noqa: E402
from coordfit.excel_addin.present.layout import report_layout  # noqa: E402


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
    def api(self):
        """What a COM Range stands for here: its cells, (first row, col, last row, col)."""
        return ("range", self.row, self.column, self.r2, self.c2)

    @property
    def number_format(self):
        return None

    @number_format.setter
    def number_format(self, fmt):
        self.sheet.formats[(self.column, self.row, self.r2)] = fmt


class Recorder:
    """A stand-in for an Excel COM object: remembers what is set on it; an attribute or a
    call it does not have gives another Recorder (the same one each time)."""

    def __init__(self):
        object.__setattr__(self, "set", {})
        object.__setattr__(self, "calls", [])
        object.__setattr__(self, "_children", {})

    def __getattr__(self, name):
        if name.startswith("__"):
            raise AttributeError(name)
        return self._children.setdefault(name, Recorder())

    def __setattr__(self, name, value):
        self.set[name] = value

    def __call__(self, *args):
        self.calls.append(args)
        return self._children.setdefault(args, Recorder())


class FakeSeriesCollection:
    def __init__(self):
        self.items = []

    @property
    def Count(self):  # noqa: N802 - Excel's name
        return len(self.items)

    def NewSeries(self):  # noqa: N802
        self.items.append(Recorder())
        return self.items[-1]


class FakeComChart(Recorder):
    """Excel's Chart object as the desktop (Windows) xlwings gives it in ``chart.api[1]``."""

    def __init__(self):
        super().__init__()
        object.__setattr__(self, "series", FakeSeriesCollection())

    def SeriesCollection(self):  # noqa: N802
        return self.series


class FakeChart:
    def __init__(self, **kw):
        self.kw, self.chart_type, self.source = kw, None, None
        self.api = (Recorder(), FakeComChart())

    def set_source_data(self, rng):
        self.source = rng

    def delete(self):
        pass


class FakeCharts(list):
    chart = FakeChart  # the kind of chart ``add`` records

    def add(self, **kw):
        self.append(self.chart(**kw))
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
    assert names[-4:] == ["cf_Summary", "cf_Residuals", "cf_Charts", "cf_Transformed"]
    residuals = book.sheets["cf_Residuals"]
    assert residuals.cells[(1, 7)] == "dS" and residuals.cells[(4, 2)] == "m3"
    assert residuals.cells[(4, 7)] == pytest.approx(0.1471, abs=1e-4)
    charts = book.sheets["cf_Charts"].charts
    assert [c.chart_type for c in charts] == ["xy_scatter_lines_no_markers", "column_stacked",
                                              "column_clustered", "column_clustered"]
    # the measured and reference tables were only read
    assert book.sheets["Measured"].cells[(2, 1)] == "m1"


def test_live_sheets_equal_report_workbook_sheets(book, tmp_path):
    live.run(book)
    data = live.read_book(book)
    layout = report_layout(fit_book(data), data.measured_all, settings=data.settings,
                           input_name="live.xlsx")
    render(layout).save(tmp_path / "report.xlsx")  # a streamed workbook: read it back
    wb = load_workbook(tmp_path / "report.xlsx")
    for title in live.OUTPUT_SHEETS:
        ws = wb[title]
        expected = {(c.row, c.column): c.value for row in ws.iter_rows() for c in row
                    if c.value is not None}
        written = {k: v for k, v in book.sheets[live.owned_name(title)].cells.items()
                   if v is not None}
        if title == "Summary":  # the run date differs between the two runs
            date_row = next(r for (r, c), v in expected.items() if c == 1 and v == "Date")
            assert written[(date_row, 1)] == "Date"
            expected = {k: v for k, v in expected.items() if k != (date_row, 2)}
            written = {k: v for k, v in written.items() if k != (date_row, 2)}
        # the file holds 16 significant digits (openpyxl writes numbers as %.16g)
        assert written == {k: pytest.approx(v, rel=1e-15) if isinstance(v, float) else v
                           for k, v in expected.items()}, title


def test_live_run_reports_errors_as_an_alert(book):
    book.sheets["Measured"].cells[(3, 2)] = "abc"
    live._run_with_alert(book)  # what both entry points run
    assert book.app.alerts == ["live.xlsx, sheet Measured, row 3, column X: 'abc' is not a number"]
    assert "cf_Summary" not in [s.name for s in book.sheets]


def test_lite_script_is_registered():
    import xlwings.server

    meta = xlwings.server.custom_scripts_meta(live)
    assert [m["function_name"] for m in meta] == ["coordfit_run"]


def _cells_of(ref: str):
    """``'Charts'!$AB$2:$AB$9`` -> (first row, col, last row, col)."""
    c1, r1, c2, r2 = range_boundaries(ref.split("!")[1].replace("$", ""))
    return r1, c1, r2, c2


def test_live_charts_are_the_report_charts(book, tmp_path):
    """The live script asks Excel for the charts the report workbook has: the same titles,
    series (names and cells), categories, tolerance line and labelled flagged points."""
    data = live.read_book(book)
    data.settings["tolerance"] = 0.1  # m2 and m3 above it: a tolerance line to draw
    result = fit_book(data)
    result.outliers[2] = True  # m3 flagged, so a labelled series exists
    layout = report_layout(result, data.measured_all, settings=data.settings,
                           input_name="live.xlsx")
    charts_layout = next(s for s in layout if s.title == "Charts")
    live.write_sheet(book, charts_layout)
    written = book.sheets["cf_Charts"].charts
    rendered = render(layout)
    report = rendered["Charts"]._charts
    rendered.save(tmp_path / "report.xlsx")  # a streamed workbook is saved, not dropped
    assert len(written) == len(report) == len(charts_layout.charts) == 4
    for spec, fake, chart in zip(charts_layout.charts, written, report):
        com = fake.api[1]
        assert com.set["HasTitle"] is True and com.ChartTitle.set["Text"] == spec.title
        assert chart.title.tx.rich.p[0].r[0].t == spec.title
        asked = [(s.set["Name"], s.set["Values"][1:], s.set.get("XValues", (None,))[1:])
                 for s in com.series.items]
        drawn = []
        for part in (chart, *getattr(chart, "_charts", [])[1:]):
            for series in part.series:
                name = series.tx.v if series.tx.v is not None else series.tx.strRef.f
                values = _cells_of((series.yVal or series.val).numRef.f)
                cats = series.xVal or series.cat
                xs = _cells_of((cats.numRef or cats.strRef).f) if cats is not None else None
                drawn.append((name, values, xs))
        assert sorted(asked, key=str) == sorted(drawn, key=str), spec.title
        roles = {s.name: s.role for s in spec.series}
        for s in com.series.items:
            if roles[s.set["Name"]] == "tolerance":
                assert s.set["ChartType"] == live.XL_LINE
            if roles[s.set["Name"]] in ("flagged", "label"):  # the series naming points
                assert s.set["HasDataLabels"] is True
    bars = written[2].api[1].series.items
    assert [s.set["Name"] for s in bars] == ["dS", "dS, flagged", "Tolerance"]
    assert bars[1].DataLabels().set["ShowCategoryName"] is True
    plan = written[0].api[1].series.items
    assert "m3" in [s.set["Name"] for s in plan]  # the flagged point, named by its series
    # the series that only carries the name has no legend entry
    position = next(i for i, s in enumerate(plan) if s.set["Name"] == "m3") + 1
    entries = written[0].api[1].Legend.LegendEntries
    assert entries.calls == [(position,)] and entries(position).Delete.calls == [()]
