"""Text that another program must not run: formula injection in workbooks and CSV files.

A cell or CSV field whose text starts with ``=`` (also ``+``, ``-``, ``@``, a
tab or a carriage return, OWASP's CSV-injection rule) would become a live
formula in Excel. coordfit never writes a formula the user did not type:
workbook cells get the text type, CSV fields a leading apostrophe. Every cell
coordfit writes with openpyxl (template, import, report, batch summary) goes
through :func:`put` or, streamed, :func:`cell_text` and :func:`kept_as_text`.

Examples
--------
>>> csv_text("=HYPERLINK(\\"http://x\\")"), csv_text("-12.5"), csv_text("P1")
('\\'=HYPERLINK("http://x")', '-12.5', 'P1')
>>> from openpyxl import Workbook
>>> ws = Workbook().active
>>> c = put(ws, 1, 1, "=cmd|' /C calc'!A0")
>>> c.value, c.data_type
("=cmd|' /C calc'!A0", 's')
"""
from __future__ import annotations

import re
from typing import TYPE_CHECKING, TypeVar

if TYPE_CHECKING:
    from openpyxl.cell import _CellSetValue as CellValue  # what a cell takes
    from openpyxl.cell.cell import Cell
    from openpyxl.worksheet.worksheet import Worksheet

FORMULA_STARTS = ("=", "+", "-", "@", "\t", "\r")
V = TypeVar("V")
# the control characters a worksheet cell cannot hold (as openpyxl refuses them)
ILLEGAL_CHARACTERS = re.compile(r"[\000-\010]|[\013-\014]|[\016-\037]")


def looks_like_formula(text: object) -> bool:
    """True for text Excel or a CSV reader would take as a formula (a plain number is not)."""
    if not isinstance(text, str) or not text.startswith(FORMULA_STARTS):
        return False
    try:
        float(text)
        return False
    except ValueError:
        return True


def csv_text(text: str) -> str:
    """``text`` made safe for a CSV field (a leading apostrophe when it looks like a formula)."""
    return "'" + text if looks_like_formula(text) else text


def excel_text(text: str) -> str:
    """``text`` for a cell written through Excel itself (xlwings): a leading apostrophe makes
    Excel keep it as text."""
    return "'" + text if isinstance(text, str) and text.startswith(FORMULA_STARTS) else text


def cell_text(value: V) -> V:
    """``value``, with the control characters a cell cannot hold replaced in text."""
    if isinstance(value, str) and ILLEGAL_CHARACTERS.search(value):
        return ILLEGAL_CHARACTERS.sub("\ufffd", value)  # type: ignore[return-value]  # str in, str out
    return value


def kept_as_text(cell: Cell) -> Cell:
    """``cell`` (openpyxl) with text that looks like a formula kept as text."""
    if cell.data_type == "f":
        cell.data_type = "s"
    return cell


def put(ws: Worksheet, row: int, column: int, value: CellValue) -> Cell:
    """Write one cell of an openpyxl sheet; text is always text, never a live formula (a
    point name ``=1+2``, a project ``=cmd|...``)."""
    return kept_as_text(ws.cell(row=row, column=column, value=cell_text(value)))
