"""The private members of openpyxl that coordfit relies on, in one place.

openpyxl has no public call for four things the report writer and the workbook reader
need: removing a streamed sheet's temporary file when a save fails, sharing one style
between many streamed cells, merging cells of a streamed sheet, and the part name of a
read-only sheet. Every use goes through this module, which checks on import that the
members are still there and fails with a message naming the installed openpyxl version
otherwise (a new openpyxl that moved them is found at once, not in a user's report).

>>> from openpyxl import Workbook
>>> ws = Workbook(write_only=True).create_sheet("Sheet")
>>> style = column_style(ws, "0.000")
>>> styled_cell(ws, 1.5, style).number_format
'0.000'
"""
from __future__ import annotations

import inspect
from collections.abc import Callable, Iterable
from typing import TYPE_CHECKING

import openpyxl
from openpyxl.cell.cell import Cell, WriteOnlyCell
from openpyxl.styles.styleable import StyleableObject
from openpyxl.worksheet._read_only import ReadOnlyWorksheet
from openpyxl.worksheet._write_only import WriteOnlyWorksheet
from openpyxl.worksheet._writer import WorksheetWriter
from openpyxl.worksheet.cell_range import CellRange
from openpyxl.worksheet.worksheet import Worksheet

if TYPE_CHECKING:
    from openpyxl.cell import _CellSetValue as CellValue  # what a cell takes
    from openpyxl.styles.cell_style import StyleArray


class OpenpyxlChanged(RuntimeError):
    """The installed openpyxl lacks a private member coordfit uses."""


# (owner, member, what coordfit uses it for); a member an instance gets in __init__ is
# checked through the parameter that sets it
MEMBERS = (
    (WriteOnlyWorksheet, "_writer", "a streamed sheet's writer"),
    (WorksheetWriter, "cleanup", "removing a streamed sheet's temporary file"),
    (StyleableObject, "_style", "one style shared by a column's streamed cells"),
    (Cell.__init__, "style_array", "a cell made with a shared style"),
    (WriteOnlyWorksheet, "_setup", "the merged cells of a streamed sheet"),
    # private, so not in the type stubs: check() itself is what guards it
    (Worksheet._setup, "merged_cells",  # type: ignore[attr-defined]
     "the merged cells of a streamed sheet"),
    (WorksheetWriter, "write_merged_cells", "the merged cells of a streamed sheet"),
    (ReadOnlyWorksheet.__init__, "_worksheet_path", "the part name of a read-only sheet"),
)


def _has(owner, member: str) -> bool:
    if inspect.isfunction(owner):
        if member in inspect.signature(owner).parameters:
            return True
        return member in owner.__code__.co_names  # an attribute the function sets
    return hasattr(owner, member)


def check(members: Iterable[tuple[type | Callable[..., object], str, str]] = MEMBERS,
          version: str = openpyxl.__version__) -> None:
    """Raise :class:`OpenpyxlChanged` unless every private member in ``members`` exists.

    Examples
    --------
    >>> check()  # the installed openpyxl has them
    >>> class Stand_in:
    ...     pass
    >>> try:
    ...     check(((Stand_in, "_writer", "a streamed sheet's writer"),), "9.0")
    ... except OpenpyxlChanged as exc:
    ...     print(str(exc)[:38])
    openpyxl 9.0 has no Stand_in._writer (
    """
    missing = [(owner, member, use) for owner, member, use in members
               if not _has(owner, member)]
    if missing:
        names = "; ".join(f"{owner.__qualname__}.{member} ({use})"
                          for owner, member, use in missing)
        raise OpenpyxlChanged(
            f"openpyxl {version} has no {names}: coordfit was written against "
            f"openpyxl 3.1; install a version that has them (pip install 'openpyxl~=3.1')")


def _member(obj, name: str):
    """``obj.name``, or :class:`OpenpyxlChanged` naming the openpyxl version."""
    try:
        return getattr(obj, name)
    except AttributeError:
        raise OpenpyxlChanged(f"openpyxl {openpyxl.__version__} has no "
                              f"{type(obj).__qualname__}.{name}") from None


def remove_stream_file(ws: WriteOnlyWorksheet) -> None:
    """Remove the temporary file of the closed streamed sheet ``ws``."""
    _member(_member(ws, "_writer"), "cleanup")()


def column_style(ws: WriteOnlyWorksheet, number_format: str) -> StyleArray:
    """A style (openpyxl's style array) with ``number_format``, to share between cells."""
    prototype = WriteOnlyCell(ws)
    prototype.number_format = number_format
    return _member(prototype, "_style")


def styled_cell(ws: WriteOnlyWorksheet, value: CellValue, style: StyleArray) -> Cell:
    """A cell of ``value`` with the shared ``style`` of :func:`column_style`."""
    return Cell(ws, row=1, column=1, value=value, style_array=style)


def merge_streamed(ws: WriteOnlyWorksheet, min_row: int, min_col: int, max_row: int,
                   max_col: int) -> None:
    """Merge a range of the streamed sheet ``ws`` (before its rows are sent)."""
    _member(ws, "merged_cells").add(CellRange(min_row=min_row, min_col=min_col,
                                              max_row=max_row, max_col=max_col))


def part_name(ws: ReadOnlyWorksheet) -> str:
    """The package part name of the read-only sheet ``ws`` (``xl/worksheets/sheet1.xml``)."""
    return _member(ws, "_worksheet_path").lstrip("/")


check()
