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
from dataclasses import dataclass, field
from pathlib import Path

from openpyxl import load_workbook
from openpyxl.utils import range_boundaries

import engine
from engine.errors import InputError

from .safe_write import write_atomically
from .template import SETTINGS

REQUIRED_COLUMNS = ("Name", "X", "Y", "Z")


@dataclass
class InputBook:
    """What a template workbook holds.

    Attributes
    ----------
    measured, reference : PointSet
        The points marked for use (Use = Y or blank).
    measured_all, reference_all : PointSet
        Every point of each table (those marked N included).
    settings : dict
        Setting name -> value (``None`` where blank).
    path : Path
    """

    measured: engine.PointSet
    reference: engine.PointSet
    measured_all: engine.PointSet
    reference_all: engine.PointSet
    settings: dict
    path: Path
    raw: dict = field(default_factory=dict)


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
    sets, raw = {}, {}
    for table_name in ("Measured", "Reference"):
        ws, ref = _find_table(wb, table_name, label)
        rows, first_row = _table_rows(ws, ref, f"{label}, sheet {ws.title}")
        raw[table_name] = rows
        sets[table_name] = point_sets(rows, first_row, f"{label}, sheet {ws.title}")
    settings = _read_settings(wb, label)
    return InputBook(measured=sets["Measured"][0], reference=sets["Reference"][0],
                     measured_all=sets["Measured"][1], reference_all=sets["Reference"][1],
                     settings=settings, path=path, raw=raw)


def _open(path: Path):
    label = path.name
    suffix = path.suffix.lower()
    if suffix == ".xls":
        raise InputError("this is an old-format .xls workbook: open it in Excel and save it as "
                         ".xlsx", source=label)
    if not path.exists():
        raise InputError("file not found: check the path", source=str(path))
    if not zipfile.is_zipfile(path):
        raise InputError("cannot open the workbook: it is not a valid .xlsx file (damaged, or "
                         "another format renamed)", source=label)
    try:
        return load_workbook(path, data_only=True)
    except PermissionError:
        raise InputError("cannot read the workbook: check the file's permissions",
                         source=label) from None
    except Exception as exc:  # openpyxl raises many kinds on a damaged package
        raise InputError(f"cannot open the workbook ({type(exc).__name__}): save it again as "
                         ".xlsx from Excel", source=label) from None


def _find_table(wb, name: str, label: str):
    for ws in wb.worksheets:
        if name in ws.tables:
            return ws, ws.tables[name].ref
    found = [t for ws in wb.worksheets for t in ws.tables]
    where = f"tables present: {', '.join(found)}" if found else "the workbook has no tables"
    if name in wb.sheetnames:
        raise InputError(
            f"sheet {name} has no table named {name} ({where}): rename the table back to "
            f"{name} (Table Design > Table Name), or start from 'coordfit template'", source=label)
    raise InputError(f"no table named {name} ({where}; sheets: {', '.join(wb.sheetnames)}): use a "
                     "workbook made by 'coordfit template'", source=label)


def _table_rows(ws, ref: str, source: str):
    min_col, min_row, max_col, max_row = range_boundaries(ref)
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
    return rows, min_row


def point_sets(rows, first_row: int, source: str):
    """The points marked for use, and all points."""
    header = [h.lower() for h in rows[0]]
    use_col = header.index("use") if "use" in header else None
    data = rows[1:]
    all_points = engine.PointSet.from_rows([rows[0]] + data, label=source, first_row=first_row,
                                           blank_rows="error")
    used = []
    for offset, row in enumerate(data, start=1):
        flag = row[use_col] if use_col is not None else None
        text = "" if flag is None else str(flag).strip().upper()
        if text not in ("", "Y", "YES", "N", "NO"):
            raise InputError(f"Use must be Y or N, got {flag!r}", source=source,
                             row=first_row + offset, column="Use")
        used.append(text not in ("N", "NO"))
    rows_by_line = dict(zip(all_points.rows, range(len(all_points))))
    picked = [rows_by_line[first_row + k + 1] for k, u in enumerate(used)
              if u and (first_row + k + 1) in rows_by_line]
    return all_points.subset(picked), all_points


def _read_settings(wb, label: str) -> dict:
    def lookup(name):
        if name not in wb.defined_names:
            return None
        dests = list(wb.defined_names[name].destinations)
        if not dests:
            return None
        sheet, coord = dests[0]
        if sheet not in wb.sheetnames:
            raise InputError(f"setting {name[3:]} points to a missing sheet {sheet}", source=label)
        coord = coord.replace("$", "")
        return wb[sheet][coord].value, sheet, int("".join(ch for ch in coord if ch.isdigit()))

    return settings_from(lookup, label)


def settings_from(lookup, label: str) -> dict:
    """Validated settings; ``lookup(defined_name)`` gives (value, sheet, row) or None."""
    settings = {}
    for key, default, choices, _ in SETTINGS:
        value = default
        found = lookup(f"cf_{key}")
        if found is not None:
            value, sheet, row = found
            if isinstance(value, str):
                value = value.strip() or None
            if choices and value not in choices:
                raise InputError(f"setting {key} is {value!r}: choose one of "
                                 f"{', '.join(choices)}", source=f"{label}, sheet {sheet}",
                                 row=row, column="Value")
        settings[key] = value
    for key in ("tolerance", "seed"):
        value = settings[key]
        if value is not None and not isinstance(value, (int, float)):
            raise InputError(f"setting {key} must be a number, got {value!r}",
                             source=f"{label}, sheet Settings", column="Value")
    return settings


def save_workbook(wb, path, *, force: bool = False) -> None:
    """Save ``wb`` to ``path`` atomically; refuse to replace a file unless ``force``."""
    write_atomically(path, wb.save, force=force)
