"""Point files in and out for the command line: reader dispatch, CSV writing, parameter files.

Examples
--------
>>> import numpy as np
>>> print(points_csv_text(["a", "c,1"], np.array([[1.0, 2, 3], [4, 5, 6]]), 2), end="")
name,x,y,z
a,1.00,2.00,3.00
"c,1",4.00,5.00,6.00
"""
from __future__ import annotations

import codecs
import csv
import io
import json
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from ... import engine
from ...engine.errors import InputError
from ...engine.pointfile import (
    WORKBOOK_SUFFIXES,
    is_calibration_file,
    read_limited,
    read_point_table,
)
from ..books import (
    MEASURED,
    REFERENCE,
    InputBook,
    book_of_tables,
    table_unit,
)
from ..present.escaping import csv_text
from ..settings import defaults
from ..tables import read_table, table_rows
from .safe_write import write_text_atomically

PARAMS_MAX_BYTES = 64 * 2 ** 20


def is_workbook(path: Path | str) -> bool:
    return Path(path).suffix.lower() in WORKBOOK_SUFFIXES


def _read_book(path):
    """A workbook read once per command, however many of its tables and settings are used."""
    from .workbook_io import read_input

    key = (str(Path(path).resolve()), Path(path).stat().st_mtime_ns if Path(path).exists()
           else None)
    if _BOOKS.get("key") != key:
        _BOOKS.clear()
        _BOOKS.update(key=key, book=read_input(path))
    return _BOOKS["book"]


_BOOKS: dict = {}


def load_points(path: Path | str, table: str, notes: list | None = None,
                settings: dict | None = None) -> engine.PointSet:
    """The points to transform of a CSV/TXT file, or of a template workbook's ``table``:
    every row, a Use column included (it marks a fit's check points, not points to
    skip); rows the workbook reader skipped are added to ``notes``."""
    return load_table(path, table, notes, settings)[1]


def load_table(path: Path | str, table: str, notes: list | None = None,
               settings: dict | None = None) -> tuple[engine.PointSet, engine.PointSet]:
    """(points marked for use, every point) of a point file (its ``use`` column) or of a
    template workbook's ``table``; notes of the reader go to ``notes``. A point file's
    unit, from the job's ``settings``, is checked against units in its titles."""
    if is_calibration_file(path):
        return calibration_file_table(path, table, table_unit(settings or {}, table))
    if is_workbook(path):
        book = _read_book(path)
        if notes is not None:
            notes.extend(n for n in book.notes if n not in notes)
        if table == MEASURED:
            return book.measured, book.measured_all
        return book.reference, book.reference_all
    return read_point_table(path, notes, unit=table_unit(settings or {}, table))


def calibration_file_table(path: Path | str, table: str, unit: str | None = None
                           ) -> tuple[engine.PointSet, engine.PointSet]:
    """(the points marked for use, every point) of a Trimble .dc/.cal file's calibration
    points: its WGS 84 latitudes, longitudes and heights (records 66) as the Measured
    table, its grid points (69: easting, northing, elevation in the file's unit) as the
    Reference table, each with the use the file gives it.

    ``unit`` is the table's unit as the job's settings give it: a grid table in the
    file's other unit is refused.

    Raises
    ------
    InputError
        A file without calibration points on that side, or its grid in another unit
        than ``unit``.
    """
    from ...engine.site.trimble import read_dc_file

    dc = read_dc_file(path)
    label = Path(path).name
    if table == MEASURED:
        rows = [["Name", "Lat", "Lon", "h", "Use"],
                *[[p.name, *p.geographic, p.use] for p in dc.points if p.geographic]]
    else:
        rows = [["Name", f"E [{dc.unit}]", f"N [{dc.unit}]", f"Elev [{dc.unit}]", "Use"],
                *[[p.name, p.grid[1], p.grid[0], p.grid[2], p.use] for p in dc.points
                  if p.grid]]
    if len(rows) == 1:
        record = "66 (WGS 84)" if table == MEASURED else "69 (grid)"
        raise InputError(f"the file holds no calibration points of record {record}: give a "
                         "calibration file with its points, or the points as two point files",
                         source=label)
    if table != MEASURED and unit is not None and unit != dc.unit:
        raise InputError(f"the file's grid is in {dc.unit} (its header's distance unit), but "
                         f"the job's grid unit is {unit}: set reference_units = {dc.unit}",
                         source=label, hint=(("reference_units", dc.unit),))
    return read_table(rows, source=label)


def point_file_book(measured_path: Path | str, reference_path: Path | str,
                    settings: Callable[[dict], dict] | None = None) -> InputBook:
    """An :class:`~coordfit.excel_addin.books.InputBook` of two point files (default settings;
    the points their ``use`` columns mark), with the tables as a template would hold them.

    ``settings(base)``, when given, makes the job's settings (as ``make_report`` takes
    them): the units in the files' titles are checked against its table units.
    """
    for path in (measured_path, reference_path):
        if is_workbook(path):
            raise InputError("give one workbook, or two point files (measured and "
                             "reference), not a workbook in a pair", source=Path(path).name)
    notes: list = []
    job = settings(defaults()) if settings is not None else {}
    tables = {name: (calibration_file_table(path, name, table_unit(job, name))
                     if is_calibration_file(path)
                     else read_point_table(path, notes, unit=table_unit(job, name)))
              for name, path in ((MEASURED, measured_path), (REFERENCE, reference_path))}
    return book_of_tables(tables, defaults(), path=Path(measured_path),
                          raw={name: table_rows(every, used)
                               for name, (used, every) in tables.items()}, notes=notes)


def point_file_rows(path: Path | str) -> list[list]:
    """The cells of a template table holding the points of a point file (its ``use``
    column's N marks included)."""
    used, every = read_point_table(path)
    return table_rows(every, used)


def workbook_settings(path: Path | str) -> dict | None:
    """The validated Settings of a template workbook, or None for a point file."""
    if not is_workbook(path):
        return None
    return _read_book(path).settings


def read_params(path: Path | str) -> dict:
    """The JSON object of a parameter file (checked further by the engine)."""
    raw = read_limited(Path(path), PARAMS_MAX_BYTES)
    try:
        # PowerShell 5's "> file" writes UTF-16 with a byte-order mark
        text = (raw.decode("utf-16") if raw[:2] in (codecs.BOM_UTF16_LE, codecs.BOM_UTF16_BE)
                else raw.decode("utf-8-sig"))
    except UnicodeDecodeError:
        raise InputError("the parameter file is not UTF-8 text: use the JSON written by "
                         "'coordfit fit --json'", source=str(path)) from None
    try:
        return json.loads(text, parse_int=_json_integer)
    except _HugeNumber as exc:
        raise InputError(f"the parameter file holds a number of {exc} digits, which no "
                         "parameter has: use the output of 'coordfit fit --json'",
                         source=str(path)) from None
    except json.JSONDecodeError as exc:
        raise InputError(f"not valid JSON (line {exc.lineno}): use the output of "
                         "'coordfit fit --json'", source=str(path)) from None
    except RecursionError:
        raise InputError("the JSON is nested too deeply: use the output of "
                         "'coordfit fit --json'", source=str(path)) from None


class _HugeNumber(ValueError):
    pass


def _json_integer(text: str) -> int:
    """An integer of a parameter file; one too large for a float is refused (the JSON
    reader would otherwise take thousands of digits)."""
    if len(text.lstrip("-")) > 300:
        raise _HugeNumber(len(text.lstrip("-")))
    return int(text)


SEPARATORS = {"comma": ",", "semicolon": ";", "tab": "\t", "space": " "}


def points_csv_text(names: Sequence[str], coords: np.ndarray, decimals: int, *,
                    separator: str = "comma", decimal_comma: bool = False) -> str:
    """``name,x,y,z`` lines with a header; names quoted where needed and never formulas.

    ``separator`` is one of :data:`SEPARATORS`; ``decimal_comma`` writes ``1,5`` for
    1.5 (not with the comma separator).

    Examples
    --------
    >>> print(points_csv_text(["a"], np.array([[1.0, 2, 3]]), 1, separator="semicolon",
    ...                       decimal_comma=True), end="")
    name;x;y;z
    a;1,0;2,0;3,0
    """
    if decimal_comma and separator == "comma":
        raise InputError("decimal commas need another separator than the comma: use "
                         "semicolon, tab or space")
    buffer = io.StringIO()
    writer = csv.writer(buffer, delimiter=SEPARATORS[separator], lineterminator="\n")
    writer.writerow(["name", "x", "y", "z"])
    for n, xyz in zip(names, coords):
        numbers = [f"{v:.{decimals}f}" for v in xyz]
        if decimal_comma:
            numbers = [v.replace(".", ",") for v in numbers]
        writer.writerow([csv_text(n), *numbers])
    return buffer.getvalue()


def write_points_csv(path: Path | str, names: Sequence[str], coords: np.ndarray, *,
                     force: bool, decimals: int, inputs: Sequence[Path | str] = (),
                     separator: str = "comma", decimal_comma: bool = False) -> None:
    """Write ``name,x,y,z`` atomically under the output policy (see :func:`points_csv_text`)."""
    write_text_atomically(path, points_csv_text(names, coords, decimals, separator=separator,
                                                decimal_comma=decimal_comma),
                          force=force, inputs=inputs)
