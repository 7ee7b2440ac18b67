"""Bringing points into an existing coordfit workbook: one table replaced, nothing else.

:func:`import_tables` loads the workbook with its formulas, styles and other
sheets, replaces the rows of the named tables (Measured, Reference) with the
points of a file, resizes the tables to them, and writes the result under the
output policy: to a new file, or atomically over the workbook itself when the
user asks for that (never half-written either way).

Examples
--------
>>> import tempfile, os
>>> import numpy as np
>>> import engine
>>> from excel_addin.template import build_template
>>> from excel_addin.workbook_io import read_input, save_workbook
>>> d = tempfile.mkdtemp(); job = os.path.join(d, "job.xlsx")
>>> save_workbook(build_template(example=True), job)
>>> pts = engine.PointSet.from_array(np.eye(3), names=["a", "b", "c"])
>>> out = import_tables(job, {"Reference": pts})
>>> os.path.basename(out), read_input(out).reference.names, len(read_input(out).measured)
('job_imported.xlsx', ('a', 'b', 'c'), 8)
"""
from __future__ import annotations

from pathlib import Path

from openpyxl.utils import get_column_letter, range_boundaries

from engine.errors import InputError

from .books import TABLE_NAMES
from .escaping import put
from .tables import table_rows
from .workbook_io import _find_table, _open, save_workbook


def default_import_output(workbook) -> Path:
    """``NAME_imported.xlsx`` beside the workbook (same suffix)."""
    p = Path(workbook)
    return p.with_name(f"{p.stem}_imported{p.suffix}")


def import_tables(workbook, tables: dict, output=None, *, in_place: bool = False,
                  force: bool = False, sources=()) -> Path:
    """Replace the point tables ``tables`` (table name -> PointSet) of ``workbook``.

    Parameters
    ----------
    output : path, optional
        Where the new workbook goes (default ``NAME_imported.xlsx``); not with
        ``in_place``, which replaces ``workbook`` itself.
    sources : sequence of paths
        The point files read, which the output must never be.

    Raises
    ------
    InputError
    """
    path = Path(workbook)
    if in_place and output is not None:
        raise InputError("write either to a new file or in place, not both", source=path.name)
    for name in tables:
        if name not in TABLE_NAMES:
            raise InputError(f"unknown table {name!r}: the tables are {', '.join(TABLE_NAMES)}")
    wb = _open(path, data_only=False)
    for name, points in tables.items():
        _replace_table(wb, name, table_rows(points), path.name)
    target = path if in_place else Path(output) if output else default_import_output(path)
    inputs = list(sources) + ([] if in_place else [path])
    save_workbook(wb, target, force=force or in_place, inputs=inputs)
    return target


def _replace_table(wb, name: str, rows: list, label: str) -> None:
    ws, table = _find_table(wb, name, label)
    min_col, min_row, max_col, max_row = range_boundaries(table.ref)
    last_col = min_col + len(rows[0]) - 1
    last_row = min_row + max(len(rows) - 1, 1)
    grown = [(r, c) for r in range(min_row, last_row + 1) for c in range(min_col, last_col + 1)
             if (r > max_row or c > max_col) and ws.cell(row=r, column=c).value is not None]
    if grown:
        r, c = grown[0]
        raise InputError(f"the {len(rows) - 1} points need the table to grow over cells that "
                         "hold values: move them away from below and beside the table",
                         source=f"{label}, sheet {ws.title}", row=r,
                         column=get_column_letter(c))
    for row in ws.iter_rows(min_row=min_row, max_row=max_row, min_col=min_col,
                            max_col=max(max_col, last_col)):
        for cell in row:
            cell.value = None
    for r, cells in enumerate(rows):
        for c, value in enumerate(cells):
            put(ws, min_row + r, min_col + c, value)
    table.ref = (f"{get_column_letter(min_col)}{min_row}:"
                 f"{get_column_letter(last_col)}{last_row}")
    table.autoFilter = None
    table.tableColumns = []  # rebuilt from the header cells when saved


__all__ = ["default_import_output", "import_tables"]
