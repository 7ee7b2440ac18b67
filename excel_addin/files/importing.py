"""Bringing points into an existing coordfit workbook: one table replaced, nothing else.

:func:`import_tables` loads the workbook with its formulas, styles and other
sheets, replaces the rows of the named tables (Measured, Reference) with the
points of a file, resizes the tables to them, and writes the result under the
output policy: to a new file, or atomically over the workbook itself when the
user asks for that (never half-written either way). In place through a symbolic
link, the workbook the link points to is replaced and the link stays. A
macro-enabled workbook (``.xlsm``) keeps its macros (its VBA project is copied
as it is), and is written only to a macro-enabled name.

The marks a user made in the table are kept for the points the file shares
with it: a Use = N stays N (unless the file has a ``use`` column of its own),
and the Sigma (Sigma_X..Z, Weight) column is kept when the file has none and
the table gives every imported point one; what was kept or reset is said in
the notes.

Examples
--------
>>> import tempfile, os
>>> import numpy as np
>>> from coordfit import engine
>>> from coordfit.excel_addin.files.template import build_template
>>> from coordfit.excel_addin.files.safe_write import save_workbook
>>> from coordfit.excel_addin.files.workbook_io import read_input
>>> d = tempfile.mkdtemp(); job = os.path.join(d, "job.xlsx")
>>> save_workbook(build_template(example=True), job)
>>> pts = engine.PointSet.from_array(np.eye(3), names=["a", "b", "c"])
>>> out = import_tables(job, {"Reference": pts})
>>> os.path.basename(out), read_input(out).reference.names, len(read_input(out).measured)
('job_imported.xlsx', ('a', 'b', 'c'), 8)
"""
from __future__ import annotations

import zipfile
from collections.abc import Iterable, Mapping
from pathlib import Path

from openpyxl.utils import get_column_letter

from ...engine.errors import InputError
from ...engine.points import PointSet, use_mark
from ...engine.table_layout import header_key
from ..books import TABLE_NAMES
from ..present.escaping import put
from ..tables import table_rows
from .safe_write import save_workbook
from .sheet_parts import table_bounds
from .workbook_io import _find_table, _open

SIGMA_KEYS = ("sigma", "sigma_x", "sigma_y", "sigma_z", "weight")


def default_import_output(workbook: Path | str) -> Path:
    """``NAME_imported.xlsx`` beside the workbook (same suffix)."""
    p = Path(workbook)
    return p.with_name(f"{p.stem}_imported{p.suffix}")


def import_tables(workbook: Path | str,
                  tables: Mapping[str, PointSet | tuple[PointSet, PointSet]],
                  output: Path | str | None = None, *, in_place: bool = False,
                  force: bool = False, sources: Iterable[Path | str] = (),
                  notes: list | None = None) -> Path:
    """Replace the point tables ``tables`` of ``workbook``.

    Parameters
    ----------
    tables : dict
        Table name -> the points: a PointSet, or (points marked for use, every
        point) as a point file with a ``use`` column gives them.
    output : path, optional
        Where the new workbook goes (default ``NAME_imported.xlsx``); not with
        ``in_place``, which replaces ``workbook`` itself.
    sources : sequence of paths
        The point files read, which the output must never be.
    notes : list, optional
        Receives a line for each table whose Use marks or sigmas were kept or reset.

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
    target = path if in_place else Path(output) if output else default_import_output(path)
    macros = has_macros(path)
    if macros and target.suffix.lower() not in MACRO_SUFFIXES:
        raise InputError(f"{path.name} holds macros, which a {target.suffix or 'suffix-less'} "
                         f"file cannot keep: give the output the suffix {path.suffix or '.xlsm'}",
                         source=str(target))
    wb = _open(path, data_only=False, keep_vba=macros)
    for name, points in tables.items():
        used, every = points if isinstance(points, tuple) else (points, points)
        ws, table = _find_table(wb, name, path.name)
        rows, said = _kept_marks(table_rows(every, used), _old_marks(ws, table),
                                 own_use=used is not every)
        if notes is not None:
            notes.extend(f"{path.name}, table {name}: {line}" for line in said)
        _replace_table(ws, table, rows, path.name)
    inputs = list(sources) + ([] if in_place else [path])
    save_workbook(wb, target, force=force or in_place, inputs=inputs)
    return target


MACRO_SUFFIXES = (".xlsm", ".xltm")


def has_macros(path: Path | str) -> bool:
    """True when the workbook package at ``path`` holds a VBA project (its macros)."""
    try:
        with zipfile.ZipFile(path) as zf:
            return any(n.lower().endswith("vbaproject.bin") for n in zf.namelist())
    except (OSError, zipfile.BadZipFile):
        return False  # not readable as a package: opening it says why


def _old_marks(ws, table) -> dict:
    """What the table holds now: ``use`` (name -> the Use cell), ``sigma`` (name -> its
    Sigma-like cells) and ``titles`` (of those cells)."""
    min_col, min_row, max_col, max_row = table_bounds(table)
    rows = [[c.value for c in r] for r in ws.iter_rows(min_row=min_row, max_row=max_row,
                                                        min_col=min_col, max_col=max_col)]
    keys = [header_key(t) for t in rows[0]] if rows else []
    name_col = keys.index("name") if "name" in keys else 0
    use_col = keys.index("use") if "use" in keys else None
    sigma_cols = [k for k, key in enumerate(keys) if key in SIGMA_KEYS]
    marks: dict  # use and sigma: name -> cells; titles: list
    marks = {"use": {}, "sigma": {}, "titles": [rows[0][k] for k in sigma_cols] if rows else []}
    for cells in rows[1:]:
        name = cells[name_col]
        if name is None or not str(name).strip():
            continue
        name = str(int(name)) if isinstance(name, float) and name.is_integer() else \
            str(name).strip()
        if use_col is not None:
            marks["use"][name] = cells[use_col]
        values = [cells[k] for k in sigma_cols]
        if any(v is not None for v in values):
            marks["sigma"][name] = values
    return marks


def _kept_marks(rows: list, old: dict, *, own_use: bool) -> tuple[list, list]:
    """``rows`` (a new table, header first) with the Use marks and sigmas of ``old`` kept
    for the points in both, and what was kept or reset, in words."""
    said = []
    names = [r[0] for r in rows[1:]]
    if not own_use:
        kept = []
        for row in rows[1:]:
            cell = old["use"].get(row[0])
            try:
                mark = use_mark(cell) if cell is not None else "Y"
            except InputError:
                said.append(f"the Use cell {cell!r} of {row[0]} is not Y, N, H or V: reset "
                            "to Y")
                continue
            if mark != "Y":
                row[4] = mark
                kept.append((row[0], mark))
        if kept and {mark for _, mark in kept} == {"N"}:
            said.append(f"kept Use = N of {len(kept)} point(s) from the workbook: "
                        f"{_listed([name for name, _ in kept])}")
        elif kept:
            said.append(f"kept the Use marks of {len(kept)} point(s) from the workbook: "
                        f"{_listed([f'{name} ({mark})' for name, mark in kept])}")
    has_sigma = any(v is not None for r in rows[1:] for v in r[5:])
    if has_sigma or not old["sigma"]:
        return rows, said
    shared = [n for n in names if n in old["sigma"]]
    missing = [n for n in names if n not in old["sigma"]]
    formulas = [n for n in shared if any(isinstance(v, str) and v.startswith("=")
                                         for v in old["sigma"][n])]
    if missing or formulas:
        why = (f"the workbook has none for {_listed(missing)}" if missing else
               f"{_listed(formulas)} hold formulas")
        said.append(f"Sigma reset to blank for {len(shared)} point(s) the workbook gave one "
                    f"({_listed(shared)}): the file gives no sigmas, and {why}")
        return rows, said
    header = [*rows[0][:5], *old["titles"]]
    body = [[*r[:5], *old["sigma"][r[0]]] for r in rows[1:]]
    said.append(f"kept the {', '.join(map(str, old['titles']))} of the {len(body)} point(s) "
                "from the workbook (the file gives none)")
    return [header, *body], said


def _listed(names: list, most: int = 8) -> str:
    return ", ".join(map(str, names[:most])) + (f" and {len(names) - most} more"
                                                 if len(names) > most else "")


def _replace_table(ws, table, rows: list, label: str) -> None:
    """Put ``rows`` into ``table`` of sheet ``ws``, resizing the table to them."""
    min_col, min_row, max_col, max_row = table_bounds(table)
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
