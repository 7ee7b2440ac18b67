"""Report workbooks: read a template workbook, match, fit, and write a new workbook.

The report is built from scratch from :mod:`excel_addin.layout`, with native
Excel charts (openpyxl.chart); the input workbook is only read.

Examples
--------
>>> import tempfile, os
>>> from excel_addin.template import build_template
>>> from excel_addin.workbook_io import save_workbook
>>> d = tempfile.mkdtemp(); src = os.path.join(d, "job.xlsx")
>>> save_workbook(build_template(example=True), src)
>>> out, result, book = make_report(src)
>>> os.path.basename(out), round(result.rms, 4)
('job_report.xlsx', 0.088)
"""
from __future__ import annotations

import math
import time
from pathlib import Path

from openpyxl import Workbook
from openpyxl.cell.cell import ILLEGAL_CHARACTERS_RE
from openpyxl.chart import BarChart, LineChart, Reference, ScatterChart, Series
from openpyxl.drawing.line import LineEndProperties
from openpyxl.formatting.rule import ColorScaleRule, FormulaRule
from openpyxl.styles import Alignment, Font, PatternFill
from openpyxl.utils import get_column_letter


from .jobs import run_job
from .layout import ChartSpec, SheetLayout, report_layout
from .safe_write import check_output
from .pointio import point_file_book
from .workbook_io import read_input, save_workbook

REPORT_TITLE = "coordfit report"  # document title: marks a workbook as a coordfit report

HEADER_FILL = PatternFill("solid", fgColor="DDEBF7")
OUTLIER_FILL = PatternFill("solid", fgColor="FFC7CE")
CHECK_COLOUR = "ED7D31"  # check points and their vectors in the plan view
PAGE_ROWS = 80  # sheets longer than this print on as many pages as they need


def fit_book(book, timings: dict | None = None):
    """Match and fit the points of an :class:`~excel_addin.workbook_io.InputBook`."""
    return run_job(book.measured, book.reference, book.settings, timings,
                   measured_all=book.measured_all, reference_all=book.reference_all)


def default_output(input_path) -> Path:
    """``NAME_report.xlsx`` beside the input (the measured file of a pair)."""
    p = Path(input_path)
    return p.with_name(f"{p.stem}_report.xlsx")


def make_report(input_path, output_path=None, *, force: bool = False,
                timings: dict | None = None, reference_path=None, settings=None):
    """Read, match, fit and write the report; returns (report path, FitResult, InputBook).

    ``input_path`` is a template workbook, or with ``reference_path`` the measured
    point file of a pair. ``settings(base)``, when given, makes the job's settings
    from the workbook's (or the defaults for a pair): a front end's overrides.
    """
    output = Path(output_path) if output_path else default_output(input_path)
    inputs = [input_path] + ([reference_path] if reference_path is not None else [])
    check_output(output, inputs=inputs, force=force)
    t0 = time.perf_counter()
    if reference_path is None:
        book = read_input(input_path)
        input_name = Path(input_path).name
    else:
        book = point_file_book(input_path, reference_path)
        input_name = f"{Path(input_path).name}, {Path(reference_path).name}"
    if settings is not None:
        book.settings = settings(book.settings)
    if timings is not None:
        timings["read"] = time.perf_counter() - t0
    result = fit_book(book, timings)
    t2 = time.perf_counter()
    write_report(book, result, output, force=force, input_name=input_name, inputs=inputs)
    if timings is not None:
        timings["write"] = time.perf_counter() - t2
    return output, result, book


def write_report(book, result, output, *, force: bool, input_name: str, inputs=()) -> None:
    """Lay out, render and save the report of ``result`` (atomically)."""
    sheets = report_layout(result, book.measured_all, settings=book.settings,
                           input_name=input_name, raw_tables=book.raw, notes=book.notes)
    save_workbook(render(sheets), output, force=force, inputs=inputs)


def put(ws, row: int, column: int, value):
    """Write one cell; text is always text, never a live formula (a point name ``=1+2``)."""
    if isinstance(value, str) and ILLEGAL_CHARACTERS_RE.search(value):
        value = ILLEGAL_CHARACTERS_RE.sub("\ufffd", value)  # control characters a cell cannot hold
    cell = ws.cell(row=row, column=column, value=value)
    if cell.data_type == "f":
        cell.data_type = "s"
    return cell


def render(sheets: list) -> Workbook:
    """An openpyxl workbook of the laid-out sheets."""
    wb = Workbook()
    wb.properties.title = REPORT_TITLE
    wb.properties.creator = "coordfit"
    wb.remove(wb.active)
    for layout in sheets:
        _render_sheet(wb.create_sheet(layout.title[:31]), layout)
    return wb


def _render_sheet(ws, layout: SheetLayout) -> None:
    formats = layout.formats
    for r, row in enumerate(layout.rows, start=1):
        for c, value in enumerate(row, start=1):
            if value is None:  # an empty cell: no cell object at all
                continue
            cell = put(ws, r, c, value)
            if isinstance(value, float) and c in formats:
                cell.number_format = formats[c]
    for r in layout.header_rows:
        for cell in ws[r]:
            if cell.value is not None:
                cell.font = Font(bold=True)
                cell.fill = HEADER_FILL
                cell.alignment = Alignment(horizontal="center")
    for col, width in layout.widths.items():
        ws.column_dimensions[get_column_letter(col)].width = width
    for row, first, last in layout.wrapped:
        ws.merge_cells(start_row=row, start_column=first, end_row=row, end_column=last)
        cell = ws.cell(row=row, column=first)
        cell.alignment = Alignment(wrap_text=True, vertical="top")
        chars = sum(layout.widths.get(c, 9) for c in range(first, last + 1))
        ws.row_dimensions[row].height = 15 * math.ceil(len(str(cell.value or "")) / chars)
    if layout.freeze:
        ws.freeze_panes = layout.freeze
    if layout.color_scale:
        ws.conditional_formatting.add(layout.color_scale, ColorScaleRule(
            start_type="min", start_color="63BE7B", mid_type="percentile", mid_value=50,
            mid_color="FFEB84", end_type="max", end_color="F8696B"))
    if layout.highlight:
        rng, formula = layout.highlight
        ws.conditional_formatting.add(rng, FormulaRule(formula=[formula], fill=OUTLIER_FILL))
    for spec in layout.charts:
        ws.add_chart(_chart(ws, spec), spec.anchor)
    # printed one page wide; short sheets (as most are) on one page
    if layout.print_area:
        ws.print_area = layout.print_area
    ws.sheet_properties.pageSetUpPr.fitToPage = True
    ws.page_setup.fitToWidth = 1
    ws.page_setup.fitToHeight = 1 if len(layout.rows) <= PAGE_ROWS else 0
    ws.page_setup.orientation = "landscape"


def _chart(ws, spec: ChartSpec):
    if spec.kind == "bar":
        chart = BarChart()
        for col, first, last, _ in spec.series:
            chart.add_data(Reference(ws, min_col=col, min_row=first, max_row=last),
                           titles_from_data=True)
        chart.set_categories(Reference(ws, min_col=spec.categories[0],
                                       min_row=spec.categories[1], max_row=spec.categories[2]))
        if spec.line:
            col, first, last, _ = spec.line
            line = LineChart()
            line.add_data(Reference(ws, min_col=col, min_row=first, max_row=last),
                          titles_from_data=True)
            line.series[0].graphicalProperties.line.solidFill = "C00000"
            line.series[0].graphicalProperties.line.dashStyle = "dash"
            chart += line
    else:
        chart = ScatterChart()
        chart.style = 13
        for (xcol, ycol), first, last, name in spec.series:
            xs = Reference(ws, min_col=xcol, min_row=first, max_row=last)
            ys = Reference(ws, min_col=ycol, min_row=first, max_row=last)
            series = Series(ys, xs, title=name)
            check = name.startswith("Check")
            if name in ("Points", "Check points"):
                colour = CHECK_COLOUR if check else "1F4E79"
                series.marker.symbol = "diamond" if check else "circle"
                series.marker.size = 6
                series.marker.graphicalProperties.solidFill = colour
                series.marker.graphicalProperties.line.solidFill = colour
                series.graphicalProperties.line.noFill = True
            else:
                series.marker.symbol = "none"
                series.graphicalProperties.line.solidFill = CHECK_COLOUR if check else "C00000"
                series.graphicalProperties.line.width = 28575  # 2.25 pt
                series.graphicalProperties.line.tailEnd = LineEndProperties(type="triangle")
            chart.series.append(series)
        chart.display_blanks = "gap"
        if spec.x_range:
            chart.x_axis.scaling.min, chart.x_axis.scaling.max = spec.x_range
        if spec.y_range:
            chart.y_axis.scaling.min, chart.y_axis.scaling.max = spec.y_range
    chart.title = spec.title
    chart.x_axis.title = spec.x_title
    chart.y_axis.title = spec.y_title
    # openpyxl >= 3.1 hides axes unless told otherwise
    chart.x_axis.delete = False
    chart.y_axis.delete = False
    chart.x_axis.number_format = "General"
    chart.y_axis.number_format = "General"
    chart.x_axis.tickLblPos = "low"
    chart.y_axis.tickLblPos = "low"
    chart.width, chart.height = 16, 8.5
    return chart
