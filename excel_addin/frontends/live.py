"""The live "Run" script: fit the open workbook and write the result sheets into it.

``run(book)`` reads the template's Measured and Reference tables and Settings
from an open xlwings ``Book``, runs matching and the fit, and writes the
Summary, Residuals, Charts and Transformed sheets into sheets of its own,
``cf_Summary``, ``cf_Residuals``, ``cf_Charts`` and ``cf_Transformed``:
a sheet of the user's is never cleared. The
sheets come from the same :func:`coordfit.excel_addin.present.layout.report_layout` as the
report workbook, so both always agree. The point tables themselves are only
read.

Entry points: ``run_coordfit`` for classic xlwings (``RunPython`` or the
add-in's Run button), and ``coordfit_run`` as an xlwings Lite script.
"""
from __future__ import annotations

import xlwings as xw

from ...engine.errors import CoordfitError, InputError
from ..books import TABLE_NAMES, InputBook, book_of_tables, settings_from
from ..jobs import describe, fit_book
from ..present.chart_layout import (
    MARKED_ROLES,
    MARKER_SIZES,
    ROLE_COLOURS,
    UNLISTED_ROLES,
)
from ..present.escaping import excel_text
from ..present.layout import report_layout
from ..tables import read_table

OUTPUT_SHEETS = ("Summary", "Residuals", "Charts", "Transformed")
OWNED_PREFIX = "cf_"  # sheets named cf_... are coordfit's: it writes only there
CHART_TYPES = {("bar", False): "column_clustered", ("bar", True): "column_stacked",
               ("scatter", False): "xy_scatter_lines_no_markers"}
POINTS_PER_CM = 72 / 2.54
# Excel object-model constants (the chart is drawn through it where xlwings exposes it)
XL_LINE, XL_CATEGORY, XL_VALUE = 4, 1, 2
XL_MARKER_NONE, XL_MARKER_CIRCLE, XL_MARKER_DIAMOND = -4142, 8, 2
MSO_ARROWHEAD_TRIANGLE, MSO_LINE_DASH = 2, 4


def owned_name(title: str) -> str:
    """The sheet the live script writes a report sheet to (``Summary`` -> ``cf_Summary``)."""
    return f"{OWNED_PREFIX}{title}"


def read_book(book) -> InputBook:
    """The template's tables and settings from an open workbook."""
    label = book.name
    notes: list[str]
    sets, raw, notes = {}, {}, []
    for name in TABLE_NAMES:
        rng = _table_range(book, name)
        rows = rng.value
        source = f"{label}, sheet {rng.sheet.name}"
        rows[0] = [str(v).strip() if v is not None else "" for v in rows[0]]
        raw[name] = rows
        sets[name] = read_table(rows, first_row=rng.row, source=source, notes=notes)

    def lookup(defined):
        try:
            cell = book.names[defined].refers_to_range
        except Exception:  # a missing name: the setting keeps its default
            return None
        return cell.value, cell.sheet.name, cell.row

    return book_of_tables(sets, settings_from(lookup, label), raw=raw, notes=notes)


def run(book) -> list:
    """Fit the points of ``book`` and write the result sheets and charts (``cf_`` sheets);
    returns the (chart, spec) pairs drawn without Excel's object model, whose series
    :func:`style_series` formats where xlwings can (xlwings Lite)."""
    data = read_book(book)
    result = fit_book(data)
    sheets = report_layout(result, data.measured_all, settings=data.settings,
                           input_name=book.name)
    plain = []
    for layout in sheets:
        if layout.title in OUTPUT_SHEETS:
            plain += write_sheet(book, layout)
    return plain


def write_sheet(book, layout) -> list:
    """Write one laid-out sheet through the xlwings object model; returns the charts drawn
    without Excel's object model, with their specs."""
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
    for (r, c), colour in layout.fills.items():
        sheet.range((r, c)).color = "#" + colour
    for (r, c), fmt in layout.cell_formats.items():
        sheet.range((r, c)).number_format = fmt
    plain = []
    column = width + BLOCK_GAP  # the charts' own blocks, right of the sheet's cells
    for spec in layout.charts:
        chart = draw_chart(sheet, spec, layout.rows, column)
        if _object_model(chart) is None:
            plain.append((chart, spec))
            column += len(spec.series) + (spec.kind == "scatter") + 1
    return plain


BLOCK_GAP = 2  # empty columns between a sheet's cells and a chart's block


def draw_chart(sheet, spec, rows=None, column: int | None = None):
    """Draw one chart of the report's specs (title, series, categories, tolerance line,
    colours, names of flagged points) in an xlwings sheet.

    Where xlwings gives the Excel object model (``chart.api``, desktop Excel on
    Windows) every part of the spec is drawn. Elsewhere (xlwings Lite, macOS) a
    chart takes its series from one range: the series' cells of ``rows`` (the
    laid-out sheet) are copied side by side from ``column`` (a scatter's with one
    x column), the chart gets them all, its title and its axes' titles and ranges, and
    :func:`style_series` formats each series where xlwings can.
    """
    anchor = sheet.range(spec.anchor)
    width, height = (v * POINTS_PER_CM for v in spec.size)
    chart = sheet.charts.add(left=anchor.left, top=anchor.top, width=width, height=height)
    chart.chart_type = CHART_TYPES[(spec.kind, spec.stacked)]
    model = _object_model(chart)
    if model is None:
        if rows is None or column is None:
            chart.set_source_data(_cells(sheet, spec.series[0].values))
            return chart
        block, x = series_block(spec, rows)
        sheet.range((1, column)).value = [[excel_text(v) for v in r] for r in block]
        first = column + (x is not None)
        chart.set_source_data(sheet.range((1, first), (len(block), column + len(block[0]) - 1)),
                              plot_by="columns")
        xs = (sheet.range((2, column), (len(block), column)) if x is not None
              else _cells(sheet, spec.categories) if spec.categories else None)
        if xs is not None and hasattr(chart, "set_x_axis_values"):
            chart.set_x_axis_values(xs)
        try:
            chart.title = spec.title
            for axis, title, bounds in ((chart.category_axis, spec.x_title, spec.x_range),
                                        (chart.value_axis, spec.y_title, spec.y_range)):
                axis.title = title
                if bounds:
                    axis.minimum_scale, axis.maximum_scale = bounds
                if spec.major:
                    axis.major_unit = spec.major
        except (AttributeError, NotImplementedError):  # an xlwings without chart formats
            pass
        return chart
    collection = model.SeriesCollection()
    while collection.Count:
        collection.Item(1).Delete()
    for s in spec.series:
        series = model.SeriesCollection().NewSeries()
        series.Name = s.name
        series.Values = _cells(sheet, s.values).api
        xs = s.x if s.x is not None else spec.categories
        if xs is not None:
            series.XValues = _cells(sheet, xs).api
        _style(series, s, spec.kind)
    model.HasTitle = True
    model.ChartTitle.Text = spec.title
    hidden = [i for i, s in enumerate(spec.series) if s.role in UNLISTED_ROLES]
    for i in reversed(hidden):  # from the end, so the earlier positions stay
        model.Legend.LegendEntries(i + 1).Delete()
    for which, title, bounds in ((XL_CATEGORY, spec.x_title, spec.x_range),
                                 (XL_VALUE, spec.y_title, spec.y_range)):
        axis = model.Axes(which)
        axis.HasTitle = True
        axis.AxisTitle.Text = title
        if bounds:
            axis.MinimumScale, axis.MaximumScale = bounds
        if spec.major:
            axis.MajorUnit = spec.major
    if spec.plot_box:
        x, y, w, h = spec.plot_box
        area = model.PlotArea
        area.InsideLeft, area.InsideTop = x * width, y * height
        area.InsideWidth, area.InsideHeight = w * width, h * height
    return chart


def series_block(spec, rows) -> tuple[list, object]:
    """A chart's series as one block of cells: a header row of series names, then the
    series' values in a column each; for a scatter, a first column of x values shared by
    all (each series on rows of its own, the others blank there). Returns (block, x)
    with ``x`` None for a chart with categories."""
    def cells(col, first, last):
        return [rows[r - 1][col - 1] if r - 1 < len(rows) and col - 1 < len(rows[r - 1])
                else None for r in range(first, last + 1)]

    names = [s.name for s in spec.series]
    if spec.kind != "scatter":
        columns = [cells(*s.values) for s in spec.series]
        height = max(len(c) for c in columns)
        return [names] + [[c[k] if k < len(c) else None for c in columns]
                          for k in range(height)], None
    block = [["x", *names]]
    for i, s in enumerate(spec.series):
        for x, y in zip(cells(*s.x), cells(*s.values)):
            row = [x] + [None] * len(names)
            row[1 + i] = y
            block.append(row)
    return block, True


# how each role is drawn through xlwings' own series formats (no object model)
LITE_MARKERS = {"points": "circle", "check": "diamond", "outlier": "diamond"}


def series_format(s, kind: str) -> dict:
    """The arguments of xlwings' ``ChartSeries.set`` that draw series ``s`` as the report
    draws it: its name, colour, markers for points, a line for the tolerance."""
    colour = "#" + ROLE_COLOURS[s.role]
    if s.role == "tolerance":
        return {"name": s.name, "chart_type": "line", "line_color": colour}
    if kind == "bar":
        return {"name": s.name, "fill_color": colour}
    if s.role in MARKED_ROLES:
        return {"name": s.name, "chart_type": "xy_scatter", "marker_style": LITE_MARKERS[s.role],
                "marker_size": MARKER_SIZES[s.role], "marker_foreground_color": colour,
                "marker_background_color": colour}
    if s.role in UNLISTED_ROLES:  # the flagged point's name, in the legend
        return {"name": s.name, "chart_type": "xy_scatter", "marker_style": "none"}
    return {"name": s.name, "marker_style": "none", "line_color": colour}


async def style_series(plain) -> None:
    """Format the series of charts drawn without Excel's object model (xlwings Lite)."""
    for chart, spec in plain:
        get_series = getattr(chart, "get_series", None)
        if get_series is None:  # an xlwings without series formats
            continue
        for series, s in zip(await get_series(), spec.series):
            series.set(**series_format(s, spec.kind))


def _object_model(chart):
    """Excel's Chart object behind an xlwings chart, or None where there is none."""
    try:
        api = chart.api
    except Exception:  # xlwings Lite has no object model behind its charts
        return None
    return api[1] if isinstance(api, tuple) and len(api) == 2 else None


def _rgb(hex_colour: str) -> int:
    """Excel's RGB number (red + 256 green + 65536 blue) of ``RRGGBB``."""
    r, g, b = (int(hex_colour[i:i + 2], 16) for i in (0, 2, 4))
    return r + 256 * g + 65536 * b


def _style(series, s, kind: str) -> None:
    colour = _rgb(ROLE_COLOURS[s.role])
    if s.role == "tolerance":
        series.ChartType = XL_LINE
        series.MarkerStyle = XL_MARKER_NONE
        series.Format.Line.ForeColor.RGB = colour
        series.Format.Line.DashStyle = MSO_LINE_DASH
    elif kind == "bar":
        series.Format.Fill.ForeColor.RGB = colour
    elif s.role in MARKED_ROLES:
        series.MarkerStyle = XL_MARKER_CIRCLE if s.role == "points" else XL_MARKER_DIAMOND
        series.MarkerSize = MARKER_SIZES[s.role]
        series.MarkerBackgroundColor = colour
        series.MarkerForegroundColor = colour
        series.Format.Line.Visible = False
    elif s.role in UNLISTED_ROLES:  # only its data label (the point's name) shows
        series.MarkerStyle = XL_MARKER_NONE
        series.Format.Line.Visible = False
    else:  # vectors and the scale arrow
        series.MarkerStyle = XL_MARKER_NONE
        series.Format.Line.ForeColor.RGB = colour
        series.Format.Line.EndArrowheadStyle = MSO_ARROWHEAD_TRIANGLE
    if s.labels:
        series.HasDataLabels = True
        labels = series.DataLabels()
        labels.ShowValue = False
        labels.ShowCategoryName = s.labels == "category"
        labels.ShowSeriesName = s.labels == "series"


def _cells(sheet, cells):
    col, first, last = cells
    return sheet.range((first, col), (last, col))


def _table_range(book, name):
    for sheet in book.sheets:
        try:
            return sheet.tables[name].range
        except Exception:  # this sheet has no such table
            continue
    raise InputError(f"no table named {name}: use a workbook made by 'coordfit template'",
                     source=book.name)


# ---------------------------------------------------------------------- entry points
def _run_with_alert(book) -> list:
    try:
        return run(book)
    except CoordfitError as exc:
        book.app.alert(describe(exc, "workbook"), title="coordfit")
        return []


def run_coordfit():
    """Classic xlwings: ``RunPython "from coordfit.excel_addin.frontends import live;
    live.run_coordfit()"``."""
    _run_with_alert(xw.Book.caller())


if hasattr(xw, "sub"):
    run_coordfit = xw.sub(run_coordfit)


@xw.script
async def coordfit_run(book: xw.Book):
    """xlwings Lite: fit the workbook's points and write Summary, Residuals, Charts and
    Transformed, every chart with all its series."""
    await style_series(_run_with_alert(book))
