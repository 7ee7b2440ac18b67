"""Report workbooks: lay out a job's result and write it as a new workbook.

The report is built from scratch from :mod:`coordfit.excel_addin.present.layout`, with native
Excel charts (openpyxl.chart); the input workbook is only read. The writer takes the book
and the result of its fit: reading the input and fitting it is the application's
(:func:`coordfit.excel_addin.reports.make_report`).

Examples
--------
>>> import tempfile, os
>>> from coordfit.excel_addin.files.template import build_template
>>> from coordfit.excel_addin.files.safe_write import save_workbook
>>> from coordfit.excel_addin.files.workbook_io import read_input
>>> from coordfit.excel_addin.jobs import fit_book
>>> d = tempfile.mkdtemp(); src = os.path.join(d, "job.xlsx")
>>> save_workbook(build_template(example=True), src)
>>> book = read_input(src); result = fit_book(book)
>>> sheets = write_report(book, result, default_output(src), force=False,
...                       input_name="job.xlsx")
>>> os.path.exists(os.path.join(d, "job_report.xlsx")), sheets[0].title
(True, 'Summary')
"""
from __future__ import annotations

import contextlib
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from openpyxl import Workbook
from openpyxl.cell.cell import Cell, WriteOnlyCell
from openpyxl.chart import BarChart, LineChart, Reference, ScatterChart, Series
from openpyxl.chart.label import DataLabelList
from openpyxl.chart.layout import Layout, ManualLayout
from openpyxl.chart.legend import LegendEntry
from openpyxl.chart.series import SeriesLabel
from openpyxl.drawing.line import LineEndProperties
from openpyxl.formatting.rule import ColorScaleRule, FormulaRule
from openpyxl.styles import Alignment, Font, PatternFill
from openpyxl.utils import column_index_from_string, get_column_letter

from ..present.chart_layout import (
    MARKED_ROLES,
    MARKER_SIZES,
    ROLE_COLOURS,
    UNLISTED_ROLES,
    ChartSpec,
)
from ..present.escaping import cell_text as _cell_text
from ..present.escaping import kept_as_text as _as_text
from ..present.layout import report_layout
from ..present.sheet import SheetLayout
from ..present.summary_layout import SummarySheet
from .openpyxl_compat import (
    column_style,
    merge_streamed,
    remove_stream_file,
    styled_cell,
)
from .printing import print_one_page_wide
from .safe_write import save_workbook, writing_to

if TYPE_CHECKING:
    from ...engine.result import FitResult
    from ..books import InputBook

REPORT_TITLE = "coordfit report"  # document title: marks a workbook as a coordfit report

HEADER_FILL = PatternFill("solid", fgColor="DDEBF7")
HEADER_FONT = Font(bold=True)
HEADER_ALIGNMENT = Alignment(horizontal="center")
WRAPPED_ALIGNMENT = Alignment(wrap_text=True, vertical="top")
TOP_ALIGNMENT = Alignment(vertical="top")
OUTLIER_FILL = PatternFill("solid", fgColor="FFC7CE")
# Excel's link blue, underlined, in the sheet's own font: openpyxl's built-in Hyperlink
# style has a larger font, no underline and a theme colour that not every reader knows
LINK_FONT = Font(name="Calibri", family=2, sz=11, scheme="minor", color="0563C1",
                 underline="single")
PAGE_ROWS = 100  # sheets longer than this print on as many pages as they need


def default_output(input_path: Path | str) -> Path:
    """``NAME_report.xlsx`` beside the input (the measured file of a pair)."""
    p = Path(input_path)
    return p.with_name(f"{p.stem}_report.xlsx")


def write_report(book: InputBook, result: FitResult, output: Path | str, *, force: bool,
                 input_name: str, inputs: Sequence[Path | str] = (),
                 title: str = REPORT_TITLE) -> list[SheetLayout]:
    """Lay out, render and save the report of ``result`` (atomically) with the document
    title ``title``; returns the laid-out sheets."""
    sheets = report_layout(result, book.measured_all, settings=book.settings,
                           input_name=input_name, raw_tables=book.raw)
    with writing_to(output):  # the streamed sheets go through temporary files
        save_rendered(sheets, lambda wb: save_workbook(wb, output, force=force,
                                                       inputs=inputs), title=title)
    return sheets


def save_rendered(sheets: list[SheetLayout], save: Callable[[Workbook], object], *,
                  title: str = REPORT_TITLE) -> None:
    """Render ``sheets`` and pass the workbook to ``save(workbook)``. Should ``save``
    fail, the streamed sheets are closed and their temporary files removed."""
    wb = render(sheets, title=title)
    try:
        save(wb)
    finally:
        for ws in wb.worksheets:
            if not ws.closed:
                # a stream the failed save broke off cannot write its tail; closing it only
                # frees its temporary file, and the save's own error is the one to report
                with contextlib.suppress(Exception):
                    ws.close()
                remove_stream_file(ws)


def render(sheets: list[SheetLayout], *, title: str = REPORT_TITLE) -> Workbook:
    """An openpyxl workbook of the laid-out sheets, streamed (write-only: save it once).
    ``title`` is the document's title (what marks coordfit's own outputs) and the
    centre of every page's footer."""
    wb = Workbook(write_only=True)
    wb.properties.title = title
    wb.properties.creator = "coordfit"
    for layout in sheets:
        _render_sheet(wb.create_sheet(layout.title[:31]), layout, title)
    return wb


def _render_sheet(ws, layout: SheetLayout, title: str = REPORT_TITLE) -> None:
    # a streamed sheet takes its columns' and rows' set-up before the first row is sent
    widths = column_widths(layout)
    for col, width in widths.items():
        ws.column_dimensions[get_column_letter(col)].width = width
    wrapped = {}
    for row, first, last in layout.wrapped:
        merge_streamed(ws, row, first, row, last)
        text = layout.rows[row - 1][first - 1]
        chars = sum(layout.widths.get(c, 9) for c in range(first, last + 1))
        ws.row_dimensions[row].height = 15 * math.ceil(len(str(text or "")) / chars)
        wrapped[row] = first
    if layout.freeze:
        ws.freeze_panes = layout.freeze
    _page_setup(ws, layout, widths, title)
    cells = _CellMaker(ws, layout.formats)
    headers = set(layout.header_rows)
    links = layout.links if isinstance(layout, SummarySheet) else {}
    for r, row in enumerate(layout.rows, start=1):
        if r in headers:
            line = [cells.header(c, v) for c, v in enumerate(row, start=1)]
        elif r in wrapped:  # its label at the top of the tall row, beside its text
            line = [cells.aligned(v, WRAPPED_ALIGNMENT) if c == wrapped[r]
                    else cells.aligned(v, TOP_ALIGNMENT) if c < wrapped[r]
                    else cells.value(c, v) for c, v in enumerate(row, start=1)]
        else:
            line = [None if v is None else cells.value(c, v)
                    for c, v in enumerate(row, start=1)]
        for (fr, fc), fmt in layout.cell_formats.items():
            if fr == r and fc <= len(line) and isinstance(row[fc - 1], float):
                line[fc - 1] = cells.formatted(row[fc - 1], fmt)
        for (fr, fc), colour in layout.fills.items():
            if fr == r and fc <= len(line):
                line[fc - 1] = cells.filled(line[fc - 1], colour)
        for (lr, lc), target in links.items():
            if lr == r and lc <= len(line):
                line[lc - 1] = cells.linked(row[lc - 1], target)
        ws.append(line)
    if layout.color_scale:
        ws.conditional_formatting.add(layout.color_scale, ColorScaleRule(
            start_type="min", start_color="63BE7B", mid_type="percentile", mid_value=50,
            mid_color="FFEB84", end_type="max", end_color="F8696B"))
    for rng, limit, signed in layout.limit_scales:
        # green at 0, red at the limit (and at minus the limit for a signed residual)
        ws.conditional_formatting.add(rng, ColorScaleRule(
            start_type="num", start_value=-limit if signed else 0.0,
            start_color="F8696B" if signed else "63BE7B",
            mid_type="num", mid_value=0.0 if signed else limit / 2.0,
            mid_color="63BE7B" if signed else "FFEB84",
            end_type="num", end_value=limit, end_color="F8696B"))
    if layout.highlight:
        rng, formula = layout.highlight
        ws.conditional_formatting.add(rng, FormulaRule(formula=[formula], fill=OUTLIER_FILL))
    for spec in layout.charts:
        ws.add_chart(_chart(ws, spec), spec.anchor)


class _CellMaker:
    """The cells of one streamed sheet: plain values as they are, a styled cell where a
    number has its column's format, a header or wrapped text, and text never a formula."""

    def __init__(self, ws, formats: dict):
        self.ws = ws
        # one style per column format, copied into each number's cell (setting the
        # format cell by cell costs more than writing the cell)
        self.styles = {column: column_style(ws, fmt) for column, fmt in formats.items()}
        self.own_styles: dict = {}

    def _cell(self, value) -> Cell:
        return _as_text(WriteOnlyCell(self.ws, _cell_text(value)))

    def value(self, column: int, value):
        if isinstance(value, float):
            style = self.styles.get(column)
            if style is None:
                return value
            return styled_cell(self.ws, value, style)
        if isinstance(value, str):
            value = _cell_text(value)
            return self._cell(value) if value.startswith("=") else value
        return value

    def header(self, column: int, value):
        if value is None:
            return None
        cell = self.value(column, value)
        if not isinstance(cell, Cell):
            cell = WriteOnlyCell(self.ws, cell)
        cell.font = HEADER_FONT
        cell.fill = HEADER_FILL
        cell.alignment = HEADER_ALIGNMENT
        return cell

    def aligned(self, value, alignment: Alignment) -> Cell:
        """``value`` as a text cell with ``alignment`` (wrapped text; a label at the top
        of its row)."""
        cell = self._cell(value)
        cell.alignment = alignment
        return cell

    def linked(self, value, target: str) -> Cell:
        """``value`` as text linking to ``target`` (a file or an address), in the
        built-in Hyperlink style, blue and underlined."""
        cell = self._cell(str(value))
        cell.hyperlink = target
        cell.style = "Hyperlink"
        cell.font = LINK_FONT
        return cell

    def formatted(self, value: float, fmt: str):
        """A number in a format of its own (not its column's)."""
        if fmt not in self.own_styles:
            self.own_styles[fmt] = column_style(self.ws, fmt)
        return styled_cell(self.ws, value, self.own_styles[fmt])

    def filled(self, made, colour: str):
        """``made`` (a value or a cell of this sheet) as a cell filled with ``colour``."""
        cell = made if isinstance(made, Cell) else WriteOnlyCell(self.ws, made)
        cell.fill = PatternFill("solid", fgColor=colour)
        return cell


def _page_setup(ws, layout: SheetLayout, widths: dict, title: str = REPORT_TITLE) -> None:
    """Printed one page wide, the header row on every page, landscape where wide, and
    the job, input, date and page number in the margins. A chart sheet or a short one
    also prints one page high, except a batch's summary: as many pages as its rows
    need."""
    if layout.print_area:
        ws.print_area = layout.print_area
    printed_cols = _print_columns(layout)
    wide = sum(widths.get(c, 9) for c in range(1, printed_cols + 1)) > PORTRAIT_CHARS
    print_one_page_wide(
        ws, landscape=wide or bool(layout.charts),
        title_row=layout.freeze == "A2" and len(layout.rows) > 1,  # a table under a header
        one_page=not isinstance(layout, SummarySheet) and (
            bool(layout.charts) or len(layout.rows) <= PAGE_ROWS),
        footer_left="&A", footer_centre=title)  # the sheet's name, the document
    left, centre, right = header_texts(layout.page_header)
    ws.oddHeader.left.text = left
    ws.oddHeader.center.text = centre
    ws.oddHeader.right.text = right


HEADER_LIMIT = 255  # Excel's longest page header, its &L, &C and &R codes included


def header_texts(parts: Sequence[str], limit: int = HEADER_LIMIT) -> tuple[str, ...]:
    """The left, centre and right page header as Excel reads them, within its limit.

    ``&`` starts a code, so a literal one is doubled. When the three together (each
    with its two-character section code) pass ``limit``, the longest part is cut,
    ending in ``…``, until they fit; a doubled ``&`` is never split.

    Examples
    --------
    >>> header_texts(("A & B", "", "report"))
    ('A && B', '', 'report')
    >>> [len(p) for p in header_texts(("x" * 300, "job.xlsx", "report 2026-01-01"))]
    [224, 8, 17]
    """
    texts = [str(t or "").replace("&", "&&") for t in parts]

    def total():
        return sum(len(t) + 2 for t in texts if t)

    while total() > limit:
        k = max(range(len(texts)), key=lambda i: len(texts[i]))
        others = max(len(t) for i, t in enumerate(texts) if i != k)
        # down to the next longest at most: then that one is cut in turn
        keep = max(len(texts[k]) - (total() - limit) - 1, min(others, len(texts[k]) - 2), 0)
        cut = texts[k][:keep]
        if (len(cut) - len(cut.rstrip("&"))) % 2:  # half of a doubled &
            cut = cut[:-1]
        texts[k] = cut + "\u2026"
    return tuple(texts)


PORTRAIT_CHARS = 110   # columns wider than this (in characters) print landscape
MAX_WIDTH = 48         # a column never gets wider than this from its content
OVERFLOW_CHARS = 20    # text longer than this with an empty cell to its right overflows


def _print_columns(layout: SheetLayout) -> int:
    if layout.print_area:
        last = layout.print_area.split(":")[1].rstrip("0123456789")
        return column_index_from_string(last)
    return max((len(r) for r in layout.rows), default=0)


def column_widths(layout: SheetLayout, sample: int = 400) -> dict:
    """Column widths that fit the header and the values (the first ``sample`` rows and
    the longest value seen), at least the layout's own; long wrapped text is left out."""
    wrapped = {(r, c) for r, c, _ in layout.wrapped}
    widths = dict(layout.widths)
    rows = layout.rows[:sample]
    for r, row in enumerate(rows, start=1):
        for c, value in enumerate(row, start=1):
            if value is None or (r, c) in wrapped:
                continue
            if isinstance(value, float):
                fmt = layout.formats.get(c, "0.000000")
                places = len(fmt.split(".")[1]) if "." in fmt else 0
                text = f"{value:.{places}f}" if abs(value) < 1e15 else f"{value:.6g}"
            else:
                text = str(value)
            if (isinstance(value, str) and len(text) > OVERFLOW_CHARS
                    and r not in layout.header_rows
                    and (c >= len(row) or row[c] is None)):
                continue  # long text overflows into the empty cell beside it
            need = min(len(text) * 1.1 + 2, MAX_WIDTH)
            if need > widths.get(c, 8.43):
                widths[c] = round(need, 1)
    return widths


def _reference(ws, cells):
    col, first, last = cells
    return Reference(ws, min_col=col, min_row=first, max_row=last)


def _labels(kind: str) -> DataLabelList:
    """Data labels that show the point's name: the category (bars) or the series name."""
    labels = DataLabelList()
    labels.showVal = False
    labels.showLegendKey = False
    labels.showPercent = False
    labels.showCatName = kind == "category"
    labels.showSerName = kind == "series"
    labels.position = "outEnd" if kind == "category" else "r"
    return labels


def _bar_chart(ws, spec: ChartSpec) -> BarChart:
    chart = BarChart()
    chart.grouping = "stacked" if spec.stacked else "clustered"
    chart.overlap = 100  # the flagged bars stand in the same slot as the others
    chart.gapWidth = 40
    line = None
    for s in spec.series:
        if s.role == "tolerance":  # one line chart holds every tolerance line (e.g. +-tol)
            line = line or LineChart()
            line.add_data(_reference(ws, s.values), titles_from_data=False)
            drawn = line.series[-1]
            drawn.tx = SeriesLabel(v=s.name)
            drawn.graphicalProperties.line.solidFill = ROLE_COLOURS["tolerance"]
            drawn.graphicalProperties.line.dashStyle = "dash"
            drawn.marker.symbol = "none"
            continue
        series = Series(_reference(ws, s.values), title=s.name)
        series.graphicalProperties.solidFill = ROLE_COLOURS[s.role]
        series.graphicalProperties.line.solidFill = ROLE_COLOURS[s.role]
        if s.labels:
            series.dLbls = _labels(s.labels)
        chart.series.append(series)
    chart.set_categories(_reference(ws, spec.categories))
    if line is not None:
        line.set_categories(_reference(ws, spec.categories))
        chart += line
    return chart


def _scatter_chart(ws, spec: ChartSpec) -> ScatterChart:
    chart = ScatterChart()
    chart.style = 13
    for s in spec.series:
        series = Series(_reference(ws, s.values), _reference(ws, s.x), title=s.name)
        colour = ROLE_COLOURS[s.role]
        if s.role in MARKED_ROLES:
            series.marker.symbol = "circle" if s.role == "points" else "diamond"
            series.marker.size = MARKER_SIZES[s.role]
            series.marker.graphicalProperties.solidFill = colour
            series.marker.graphicalProperties.line.solidFill = colour
            series.graphicalProperties.line.noFill = True
        elif s.role in UNLISTED_ROLES:  # only its data label (the point's name) shows
            series.marker.symbol = "none"
            series.graphicalProperties.line.noFill = True
        else:  # vectors and the scale arrow: segments with an arrow head at the tip
            series.marker.symbol = "none"
            series.graphicalProperties.line.solidFill = colour
            series.graphicalProperties.line.width = 19050 if s.role != "scale" else 28575
            series.graphicalProperties.line.tailEnd = LineEndProperties(type="triangle")
        if s.labels:
            series.dLbls = _labels(s.labels)
        chart.series.append(series)
    chart.display_blanks = "gap"
    hidden = [i for i, s in enumerate(spec.series) if s.role in UNLISTED_ROLES]
    if hidden:
        # a new chart has its legend (the stubs allow None)
        chart.legend.legendEntry = [LegendEntry(idx=i, delete=True)  # type: ignore[union-attr]
                                    for i in hidden]
    for axis, bounds in ((chart.x_axis, spec.x_range), (chart.y_axis, spec.y_range)):
        if bounds:
            axis.scaling.min, axis.scaling.max = bounds
        if spec.major:
            axis.majorUnit = spec.major  # type: ignore[union-attr]  # a scatter chart's are numeric
    if spec.plot_box:
        x, y, w, h = spec.plot_box
        chart.layout = Layout(manualLayout=ManualLayout(  # openpyxl writes it as the plot area's
            layoutTarget="inner", xMode="edge", yMode="edge", x=x, y=y, w=w, h=h))
    return chart


def _chart(ws, spec: ChartSpec):
    chart = _bar_chart(ws, spec) if spec.kind == "bar" else _scatter_chart(ws, spec)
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
    chart.width, chart.height = spec.size
    chart.legend.position = "r"  # type: ignore[union-attr]  # a new chart has its legend
    return chart
