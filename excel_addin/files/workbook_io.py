"""Reading template workbooks and writing workbooks safely (openpyxl, no Excel needed).

The input workbook is opened with ``data_only=True`` (cached formula values)
and never written; before it is opened,
:func:`~coordfit.excel_addin.files.sheet_parts.check_package` refuses what is not a
workbook and a package that unpacks to more than ``MAX_UNPACKED_BYTES`` (512 MiB).
Output goes to a temporary file beside the target and is renamed into place, so a
crash leaves no half-written file, and an existing file is only replaced with
``force``.

Examples
--------
>>> import tempfile, os
>>> from coordfit.excel_addin.files.safe_write import save_workbook
>>> from coordfit.excel_addin.files.template import build_template
>>> path = os.path.join(tempfile.mkdtemp(), "t.xlsx")
>>> save_workbook(build_template(example=True), path)
>>> book = read_input(path)
>>> len(book.measured), book.settings["model"], book.settings["tolerance"]
(8, 'rigid', None)
"""
from __future__ import annotations

import contextlib
import gc
from collections.abc import Sequence
from pathlib import Path

from openpyxl import load_workbook
from openpyxl.utils.cell import (
    column_index_from_string,
    coordinate_from_string,
    get_column_letter,
)

from ...engine.errors import InputError
from ...engine.table_layout import header_key
from ..books import (
    TABLE_NAMES,
    InputBook,
    book_of_tables,
    settings_from,
    table_unit,
)
from ..tables import read_table
from .sheet_parts import (
    SheetParts,
    check_package,
    check_table_ref,
    table_bounds,
)

__all__ = ["InputBook", "TABLE_NAMES", "read_input", "settings_from"]

REQUIRED_COLUMNS = ("Name", "X", "Y", "Z")


def read_input(path: Path | str) -> InputBook:
    """Read the Measured and Reference tables and the settings of a workbook.

    The workbook is streamed read-only (values only, one pass over each table's
    sheet); its tables and merged ranges come from the package parts.

    Raises
    ------
    InputError
        With the file, sheet, row and column of whatever is wrong.
    """
    path = Path(path)
    label = path.name
    wb = _open(path, read_only=True)
    try:
        with SheetParts(path) as parts, _collector_paused():
            settings = _read_settings(wb, label, parts)
            tables = [(ws, parts.tables(ws)) for ws in wb.worksheets]
            notes: list[str]
            sets, raw, notes = {}, {}, []
            for table_name in TABLE_NAMES:
                ws, table = _find_table(wb, table_name, label, tables)
                source = f"{label}, sheet {ws.title}"
                rows, first_row = _table_rows(ws, table, source, notes,
                                              parts.uncached_formulas(ws),
                                              parts.merged_ranges(ws))
                raw[table_name] = rows
                sets[table_name] = read_table(rows, first_row=first_row, source=source,
                                              unit=table_unit(settings, table_name),
                                              notes=notes)
    finally:
        wb.close()
    return book_of_tables(sets, settings, path=path, raw=raw, notes=notes)


@contextlib.contextmanager
def _collector_paused():
    """Pause the cyclic garbage collector for a bulk read: the read allocates several
    containers a cell, none of them garbage, and the collector's passes over the growing
    heap cost a fifth of the read. What the read leaves in cycles is collected after."""
    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if enabled:
            gc.enable()


def _open(path: Path, *, data_only: bool = True, read_only: bool = False,
          keep_vba: bool = False):
    label = path.name
    suffix = path.suffix.lower()
    if suffix == ".xls":
        raise InputError("this is an old-format .xls workbook: open it in Excel and save it as "
                         ".xlsx", source=label)
    if not path.exists():
        raise InputError("file not found: check the path", source=str(path))
    if path.is_dir():
        raise InputError("this is a folder, not a workbook", source=str(path))
    try:
        check_package(path)
        return load_workbook(path, data_only=data_only, read_only=read_only, keep_vba=keep_vba)
    except InputError:
        raise
    except PermissionError:
        raise InputError("cannot read the workbook: check the file's permissions",
                         source=label) from None
    except Exception as exc:  # openpyxl raises many kinds on a damaged package
        raise InputError(f"cannot open the workbook ({type(exc).__name__}): save it again as "
                         ".xlsx from Excel", source=label) from None


def _find_table(wb, name: str, label: str, tables=None):
    """The sheet holding the table ``name`` and the table; ``tables`` lists (sheet,
    {table name: table}) for a read-only workbook (the sheets' own ``tables`` otherwise)."""
    if tables is None:
        tables = [(ws, ws.tables) for ws in wb.worksheets]
    for ws, held in tables:
        if name in held:
            check_table_ref(held[name], f"{label}, sheet {ws.title}")
            return ws, held[name]
    found = [t for _, held in tables for t in held]
    where = f"tables present: {', '.join(found)}" if found else "the workbook has no tables"
    if name in wb.sheetnames:
        raise InputError(
            f"sheet {name} has no table named {name} ({where}): rename the table back to "
            f"{name} (Table Design > Table Name), or start from 'coordfit template'", source=label)
    raise InputError(f"no table named {name} ({where}; sheets: {', '.join(wb.sheetnames)}): use a "
                     "workbook made by 'coordfit template'", source=label)


def _sheet_values(ws, min_row: int, label: str) -> list:
    """Every row of a read-only sheet from ``min_row`` down, as tuples of values, in one
    pass; the sheet's own dimension record is not trusted (other programs write it wrong).

    Raises
    ------
    InputError
        The sheet's part is not XML that can be read (a damaged or cut-off file).
    """
    ws.reset_dimensions()
    blank = ()  # one object for every empty row (a sheet may hold a million of them)
    try:
        return [row if any(v is not None for v in row) else blank
                for row in ws.iter_rows(min_row=min_row, values_only=True)]
    except InputError:
        raise
    except Exception as exc:  # ElementTree's ParseError, lxml's, openpyxl's on bad cells
        raise InputError(f"sheet {ws.title} is damaged ({type(exc).__name__}: its cells "
                         "cannot be read): open the workbook in Excel or LibreOffice and save "
                         "it again", source=label) from None


def _table_rows(ws, table, source: str, notes: list, uncached: set, merged_ranges):
    """The cells of a table (header row first) and the sheet row of its header.

    The table's range is clipped to the sheet's used area (a table defined
    over the whole sheet is read to its last filled row), a Total row is left
    out, and rows typed below a table that did not grow are counted in
    ``notes``. A formula without a saved value is an error, not a blank.
    """
    min_col, min_row, max_col, max_row = table_bounds(table)
    below_header = _sheet_values(ws, min_row, source.partition(", sheet ")[0])
    used_row = min_row + len(below_header) - 1
    used_col = max((len(r) for r in below_header), default=0)
    if max_row > used_row or max_col > used_col:
        if max_row > used_row + 1:
            # the sheet's used area may end in formatted but empty rows
            filled = next((k for k in range(len(below_header) - 1, -1, -1)
                           if below_header[k]), 0)
            notes.append(f"{source}: table {table.displayName} reaches row {max_row}; read to "
                         f"the last filled row {min_row + filled}")
        max_row, max_col = max(min(max_row, used_row), min_row), max(min(max_col, used_col),
                                                                     min_col)
    totals = int(table.totalsRowCount or 0)
    if totals and max_row - totals > min_row:
        notes.append(f"{source}: row {max_row - totals + 1} is the table's Total row: not read "
                     "as a point")
        max_row -= totals
    for merged in merged_ranges:
        if not (merged.max_row < min_row or merged.min_row > max_row or
                merged.max_col < min_col or merged.min_col > max_col):
            raise InputError(f"cells {merged.coord} are merged: unmerge them (Home > Merge & "
                             "Center) so each point has its own row", source=source,
                             row=merged.min_row)
    width = max_col - min_col + 1

    def cells(values) -> tuple:
        row = tuple(values[min_col - 1:max_col])  # a row without cells may come as a list
        return row + (None,) * (width - len(row))

    rows: list[Sequence]  # the header row becomes a list of titles
    rows = [cells(v) for v in below_header[:max_row - min_row + 1]] or [(None,) * width]
    header = [str(v).strip() if v is not None else "" for v in rows[0]]
    keys = {header_key(h) for h in header}
    missing = [c for c in REQUIRED_COLUMNS if c.lower() not in keys]
    if missing:
        raise InputError(f"the table lacks the column{'s' if len(missing) > 1 else ''} "
                         f"{', '.join(missing)}: its columns must be "
                         f"{', '.join(REQUIRED_COLUMNS)} (then Use, Sigma)", source=source,
                         row=min_row)
    rows[0] = header
    _check_uncached_formulas(rows, min_row, min_col, source, uncached)
    below = [cells(v) for v in below_header[max_row + totals - min_row + 1:]]
    _count_rows_below(below, max_row + totals, table.displayName, source, notes)
    return rows, min_row


UNCACHED_FORMULA = ("the cell holds a formula whose value was never saved (the workbook was "
                    "written by a program that does not calculate): open it in Excel or "
                    "LibreOffice and save it, or paste the values")


def _check_uncached_formulas(rows, min_row, min_col, source, uncached: set) -> None:
    """Refuse the blank cells of the columns read (Name, X, Y, Z, Use, Sigma, ...) that
    hold a formula without a saved value (files written by scripts): ``uncached`` holds
    the sheet's (row, column) of such formulas."""
    if not uncached:
        return
    watched = [k for k, h in enumerate(rows[0]) if header_key(h) is not None]
    for r, cells in enumerate(rows[1:], start=min_row + 1):
        for k in watched:
            if cells[k] is None and (r, min_col + k) in uncached:
                raise InputError(UNCACHED_FORMULA, source=source, row=r,
                                 column=get_column_letter(min_col + k))


def _count_rows_below(below: list, last_row: int, table_name, source, notes) -> None:
    """Note the filled rows typed below a table (``below``: the table's columns of the
    rows after ``last_row``) that did not grow to include them."""
    filled = [r for r, cells in enumerate(below, start=last_row + 1)
              if any(v is not None and str(v).strip() for v in cells)]
    if filled:
        notes.append(f"{source}: {len(filled)} filled row(s) below the table {table_name} "
                     f"(rows {filled[0]}-{filled[-1]}) are not part of it and were not read: "
                     "resize the table (Table Design > Resize Table) to include them")


def _read_settings(wb, label: str, parts: SheetParts) -> dict:
    sheets = {}  # sheet -> {(row, col): value}, each read in one pass when first named
    uncached = {}  # sheet -> the (row, col) of its formulas without a saved value

    def value_at(sheet: str, coord: str):
        if sheet not in sheets:
            values = _sheet_values(wb[sheet], 1, label)
            sheets[sheet] = {(r, c): v for r, row in enumerate(values, 1)
                             for c, v in enumerate(row, 1) if v is not None}
            uncached[sheet] = parts.uncached_formulas(wb[sheet])
        col, row = coordinate_from_string(coord)
        at = (row, column_index_from_string(col))
        if at not in sheets[sheet] and at in uncached[sheet]:
            raise InputError(UNCACHED_FORMULA, source=f"{label}, sheet {sheet}", row=row,
                             column=col)
        return sheets[sheet].get(at), row

    def lookup(name):
        if name not in wb.defined_names:
            return None
        defined = wb.defined_names[name]
        try:
            dests = list(defined.destinations)
        except Exception:  # a constant or a formula rather than a cell reference
            dests = []
        if len(dests) != 1 or ":" in dests[0][1]:
            raise InputError(f"the name {name} refers to {defined.attr_text!r}: it must refer "
                             "to one cell (Formulas > Name Manager)", source=label)
        sheet, coord = dests[0]
        if sheet not in wb.sheetnames:
            raise InputError(f"setting {name[3:]} points to a missing sheet {sheet}", source=label)
        value, row = value_at(sheet, coord.replace("$", ""))
        return value, sheet, row

    return settings_from(lookup, label)
