"""The live "Run" script: fit the open workbook and write the result sheets into it.

``run(book)`` reads the template's Measured and Reference tables and Settings
from an open xlwings ``Book``, runs matching and the fit, and writes the
Summary, Residuals and Transformed sheets with the report's charts into
sheets of its own, ``cf_Summary``, ``cf_Residuals`` and ``cf_Transformed``:
a sheet of the user's is never cleared. The
sheets come from the same :func:`excel_addin.layout.report_layout` as the
report workbook, so both always agree. The point tables themselves are only
read.

Entry points: ``run_coordfit`` for classic xlwings (``RunPython`` or the
add-in's Run button), and ``coordfit_run`` as an xlwings Lite script.
"""
from __future__ import annotations

import xlwings as xw

from engine.errors import CoordfitError, InputError

from .escaping import excel_text
from .jobs import describe, run_job
from .layout import report_layout
from .tables import read_table
from .workbook_io import TABLE_NAMES, InputBook, settings_from

OUTPUT_SHEETS = ("Summary", "Residuals", "Transformed")
OWNED_PREFIX = "cf_"  # sheets named cf_... are coordfit's: it writes only there
CHART_TYPES = {"bar": "column_clustered", "vectors": "xy_scatter_lines"}


def owned_name(title: str) -> str:
    """The sheet the live script writes a report sheet to (``Summary`` -> ``cf_Summary``)."""
    return f"{OWNED_PREFIX}{title}"


def read_book(book) -> InputBook:
    """The template's tables and settings from an open workbook."""
    label = book.name
    sets, raw = {}, {}
    for name in TABLE_NAMES:
        rng = _table_range(book, name)
        rows = rng.value
        source = f"{label}, sheet {rng.sheet.name}"
        rows[0] = [str(v).strip() if v is not None else "" for v in rows[0]]
        raw[name] = rows
        sets[name] = read_table(rows, first_row=rng.row, source=source)

    def lookup(defined):
        try:
            cell = book.names[defined].refers_to_range
        except Exception:  # a missing name: the setting keeps its default
            return None
        return cell.value, cell.sheet.name, cell.row

    return InputBook(measured=sets["Measured"][0], reference=sets["Reference"][0],
                     measured_all=sets["Measured"][1], reference_all=sets["Reference"][1],
                     settings=settings_from(lookup, label), path=None, raw=raw)


def run(book) -> None:
    """Fit the points of ``book`` and write the result sheets and charts (``cf_`` sheets)."""
    data = read_book(book)
    result = run_job(data.measured, data.reference, data.settings,
                     measured_all=data.measured_all, reference_all=data.reference_all)
    sheets = report_layout(result, data.measured_all, settings=data.settings,
                           input_name=book.name)
    for layout in sheets:
        if layout.title in OUTPUT_SHEETS:
            write_sheet(book, layout)


def write_sheet(book, layout) -> None:
    """Write one laid-out sheet through the xlwings object model."""
    names = [s.name for s in book.sheets]
    title = owned_name(layout.title)
    if title in names:  # coordfit's own sheet from an earlier run
        sheet = book.sheets[title]
        sheet.clear()
        for chart in list(sheet.charts):
            chart.delete()
    else:
        sheet = book.sheets.add(title, after=book.sheets[len(names) - 1])
    width = max((len(r) for r in layout.rows), default=0)
    grid = [[excel_text(v) for v in r] + [None] * (width - len(r)) for r in layout.rows]
    if grid:
        sheet.range("A1").value = grid
    n = len(grid)
    for col, fmt in layout.formats.items():
        if n:
            sheet.range((1, col), (n, col)).number_format = fmt
    for r in layout.header_rows:
        sheet.range((r, 1), (r, max(width, 1))).font.bold = True
    for spec in layout.charts:
        anchor = sheet.range(spec.anchor)
        chart = sheet.charts.add(left=anchor.left, top=anchor.top, width=460, height=240)
        chart.chart_type = CHART_TYPES[spec.kind]
        chart.set_source_data(_chart_source(sheet, spec))


def _chart_source(sheet, spec):
    """The values of a bar chart (with their header), or the arrow columns of the plan view."""
    if spec.kind == "bar":
        col, first, last, _ = spec.series[0]
        return sheet.range((first, col), (last, col))
    (xcol, ycol), first, last, _ = spec.series[-1]
    return sheet.range((first - 1, xcol), (last, ycol))


def _table_range(book, name):
    for sheet in book.sheets:
        try:
            return sheet.tables[name].range
        except Exception:  # this sheet has no such table
            continue
    raise InputError(f"no table named {name}: use a workbook made by 'coordfit template'",
                     source=book.name)


# ---------------------------------------------------------------------- entry points
def _run_with_alert(book) -> None:
    try:
        run(book)
    except CoordfitError as exc:
        book.app.alert(describe(exc, "workbook"), title="coordfit")


def run_coordfit():
    """Classic xlwings: ``RunPython "import excel_addin.live; excel_addin.live.run_coordfit()"``."""
    _run_with_alert(xw.Book.caller())


if hasattr(xw, "sub"):
    run_coordfit = xw.sub(run_coordfit)


@xw.script
def coordfit_run(book: xw.Book):
    """xlwings Lite: fit the workbook's points and write Summary, Residuals, Transformed."""
    _run_with_alert(book)
