"""One sheet of a report as plain data (:class:`SheetLayout`) and the number format of
its decimals: what the sheet layouts (:mod:`~coordfit.excel_addin.present.layout`,
:mod:`~coordfit.excel_addin.present.chart_layout`,
:mod:`~coordfit.excel_addin.present.summary_layout`) build and the writers
(:mod:`~coordfit.excel_addin.files.report`, the live script) draw.

Examples
--------
>>> number_format(3), number_format(0)
('0.000', '0')
>>> SheetLayout("Summary", [["Model", "rigid"]]).header_rows
()
"""
from __future__ import annotations

from dataclasses import dataclass, field

DEFAULT_DECIMALS = 4


def number_format(decimals: int | str | None) -> str:
    """Excel number format with ``decimals`` places (the ``decimals`` setting)."""
    decimals = DEFAULT_DECIMALS if decimals is None else int(decimals)
    return "0" if decimals == 0 else "0." + "0" * decimals


@dataclass
class SheetLayout:
    """One sheet: rows of values from A1 and how to present them."""

    title: str
    rows: list
    header_rows: tuple = ()
    formats: dict = field(default_factory=dict)     # column -> number format (all rows)
    widths: dict = field(default_factory=dict)      # column -> width
    freeze: str | None = None
    color_scale: str | None = None                  # range with a colour scale
    limit_scales: list = field(default_factory=list)  # (range, limit, signed): green to red
    highlight: tuple | None = None                  # (range, formula) filled red where true
    fills: dict = field(default_factory=dict)       # (row, column) -> fill colour RRGGBB
    cell_formats: dict = field(default_factory=dict)  # (row, column) -> its number format
    charts: list = field(default_factory=list)
    print_area: str | None = None                   # printed range (chart data left out)
    wrapped: list = field(default_factory=list)     # (row, first col, last col): long text
    page_header: tuple = ("", "", "")               # left, centre, right of every page
    printed: bool = True                            # part of the printed report (PDF)
