"""Reading template workbooks and writing workbooks safely (openpyxl, no Excel needed).

The input workbook is opened with ``data_only=True`` (cached formula values)
and never written. Output goes to a temporary file beside the target and is
renamed into place, so a crash leaves no half-written file, and an existing
file is only replaced with ``force``.

Examples
--------
>>> import tempfile, os
>>> from excel_addin.template import build_template
>>> path = os.path.join(tempfile.mkdtemp(), "t.xlsx")
>>> save_workbook(build_template(example=True), path)
>>> book = read_input(path)
>>> len(book.measured), book.settings["model"], book.settings["tolerance"]
(8, 'rigid', None)
"""
from __future__ import annotations

import zipfile
from pathlib import Path

from openpyxl import load_workbook
from openpyxl.utils import get_column_letter, range_boundaries

from engine.errors import InputError

from . import safe_write
from .books import TABLE_NAMES, InputBook, book_of_tables, settings_from
from .tables import read_table

__all__ = ["InputBook", "TABLE_NAMES", "read_input", "save_workbook", "settings_from"]

REQUIRED_COLUMNS = ("Name", "X", "Y", "Z")


def read_input(path) -> InputBook:
    """Read the Measured and Reference tables and the settings of a workbook.

    Raises
    ------
    InputError
        With the file, sheet, row and column of whatever is wrong.
    """
    path = Path(path)
    label = path.name
    wb = _open(path)
    sets, raw, notes = {}, {}, []
    formulas = _FormulaView(path)
    for table_name in TABLE_NAMES:
        ws, table = _find_table(wb, table_name, label)
        source = f"{label}, sheet {ws.title}"
        rows, first_row = _table_rows(ws, table, source, notes, formulas)
        raw[table_name] = rows
        sets[table_name] = read_table(rows, first_row=first_row, source=source)
    settings = _read_settings(wb, label)
    return book_of_tables(sets, settings, path=path, raw=raw, notes=notes)


def _open(path: Path, *, data_only: bool = True):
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
        if not zipfile.is_zipfile(path):
            raise InputError("cannot open the workbook: it is not a valid .xlsx file (damaged, "
                             "or another format renamed)", source=label)
        return load_workbook(path, data_only=data_only)
    except InputError:
        raise
    except PermissionError:
        raise InputError("cannot read the workbook: check the file's permissions",
                         source=label) from None
    except Exception as exc:  # openpyxl raises many kinds on a damaged package
        raise InputError(f"cannot open the workbook ({type(exc).__name__}): save it again as "
                         ".xlsx from Excel", source=label) from None


class _FormulaView:
    """The workbook's formulas, loaded only when a blank cached value needs explaining."""

    def __init__(self, path: Path):
        self.path = path
        self._wb = None

    def formula(self, sheet: str, row: int, col: int):
        if self._wb is None:
            self._wb = _open(self.path, data_only=False)
        value = self._wb[sheet].cell(row=row, column=col).value
        return value if isinstance(value, str) and value.startswith("=") else None


def _find_table(wb, name: str, label: str):
    for ws in wb.worksheets:
        if name in ws.tables:
            return ws, ws.tables[name]
    found = [t for ws in wb.worksheets for t in ws.tables]
    where = f"tables present: {', '.join(found)}" if found else "the workbook has no tables"
    if name in wb.sheetnames:
        raise InputError(
            f"sheet {name} has no table named {name} ({where}): rename the table back to "
            f"{name} (Table Design > Table Name), or start from 'coordfit template'", source=label)
    raise InputError(f"no table named {name} ({where}; sheets: {', '.join(wb.sheetnames)}): use a "
                     "workbook made by 'coordfit template'", source=label)


def _table_rows(ws, table, source: str, notes: list, formulas: _FormulaView):
    """The cells of a table (header row first) and the sheet row of its header.

    The table's range is clipped to the sheet's used area (a table defined
    over the whole sheet is read to its last filled row), a Total row is left
    out, and rows typed below a table that did not grow are counted in
    ``notes``. A formula without a saved value is an error, not a blank.
    """
    min_col, min_row, max_col, max_row = range_boundaries(table.ref)
    used_row, used_col = ws.max_row, ws.max_column
    if max_row > used_row or max_col > used_col:
        if max_row > used_row + 1:
            notes.append(f"{source}: table {table.displayName} reaches row {max_row}; read to "
                         f"the last filled row {max(used_row, min_row)}")
        max_row, max_col = max(min(max_row, used_row), min_row), max(min(max_col, used_col),
                                                                     min_col)
    totals = int(table.totalsRowCount or 0)
    if totals and max_row - totals > min_row:
        notes.append(f"{source}: row {max_row - totals + 1} is the table's Total row: not read "
                     "as a point")
        max_row -= totals
    for merged in ws.merged_cells.ranges:
        if not (merged.max_row < min_row or merged.min_row > max_row or
                merged.max_col < min_col or merged.min_col > max_col):
            raise InputError(f"cells {merged.coord} are merged: unmerge them (Home > Merge & "
                             "Center) so each point has its own row", source=source,
                             row=merged.min_row)
    rows = [[c.value for c in row] for row in
            ws.iter_rows(min_row=min_row, max_row=max_row, min_col=min_col, max_col=max_col)]
    header = [str(v).strip() if v is not None else "" for v in rows[0]]
    missing = [c for c in REQUIRED_COLUMNS if c.lower() not in {h.lower() for h in header}]
    if missing:
        raise InputError(f"the table lacks the column{'s' if len(missing) > 1 else ''} "
                         f"{', '.join(missing)}: its columns must be "
                         f"{', '.join(REQUIRED_COLUMNS)} (then Use, Sigma)", source=source,
                         row=min_row)
    rows[0] = header
    _check_uncached_formulas(ws, rows, min_row, min_col, source, formulas)
    _count_rows_below(ws, max_row + totals, min_col, max_col, table.displayName, source, notes)
    return rows, min_row


def _check_uncached_formulas(ws, rows, min_row, min_col, source, formulas) -> None:
    """Refuse blank cached values that are formulas (files written by scripts).

    The formulas are loaded only when a Name, X, Y or Z cell is blank, or a Use
    or Sigma cell is blank in a column that holds values elsewhere.
    """
    header = [h.lower() for h in rows[0]]
    data = rows[1:]
    watched = [k for k, h in enumerate(header) if h in ("name", "x", "y", "z")]
    watched += [k for k, h in enumerate(header) if h in ("use", "sigma", "weight")
                and any(r[k] is not None for r in data)]
    for r, cells in enumerate(data, start=min_row + 1):
        for k in watched:
            if cells[k] is None and formulas.formula(ws.title, r, min_col + k) is not None:
                raise InputError(
                    "the cell holds a formula whose value was never saved (the workbook was "
                    "written by a program that does not calculate): open it in Excel or "
                    "LibreOffice and save it, or paste the values", source=source, row=r,
                    column=get_column_letter(min_col + k))


def _count_rows_below(ws, last_row, min_col, max_col, table_name, source, notes) -> None:
    """Note the filled rows typed below a table that did not grow to include them."""
    if ws.max_row <= last_row:
        return
    filled = [r for r, cells in enumerate(
        ws.iter_rows(min_row=last_row + 1, max_row=ws.max_row, min_col=min_col,
                     max_col=max_col, values_only=True), start=last_row + 1)
        if any(v is not None and str(v).strip() for v in cells)]
    if filled:
        notes.append(f"{source}: {len(filled)} filled row(s) below the table {table_name} "
                     f"(rows {filled[0]}-{filled[-1]}) are not part of it and were not read: "
                     "resize the table (Table Design > Resize Table) to include them")


def _read_settings(wb, label: str) -> dict:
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
        cell = wb[sheet][coord.replace("$", "")]
        return cell.value, sheet, cell.row

    return settings_from(lookup, label)


def save_workbook(wb, path, *, force: bool = False, inputs=()) -> None:
    """Save ``wb`` to ``path`` atomically; refuse to replace a file unless ``force``."""
    safe_write.save_workbook(wb, path, force=force, inputs=inputs)
