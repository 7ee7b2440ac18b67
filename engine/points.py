"""Point sets: names, an (n, 3) coordinate array and optional weights.

A :class:`PointSet` is built from an array, from rows as a spreadsheet range
delivers them (lists holding numbers, strings, ``None``), or from a CSV/TXT
file. Every value is validated on the way in, and a bad one raises
:class:`~engine.errors.InputError` naming the source, row and column.

Examples
--------
>>> ps = PointSet.from_rows([["Name", "X", "Y", "Z"], ["A", 1, 2, 3], ["B", "4.5", 5, 6]])
>>> ps.names
('A', 'B')
>>> ps.coords[1]
array([4.5, 5. , 6. ])
"""
from __future__ import annotations

import csv
import io
import math
import numbers
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np

from .errors import InputError

AXES = ("x", "y", "z")

# Header spellings accepted for each column (compared case-insensitively).
_HEADER_ALIASES = {
    "name": {"name", "point", "pt", "id", "pointname", "point name", "station", "label"},
    "x": {"x", "e", "east", "easting"},
    "y": {"y", "n", "north", "northing"},
    "z": {"z", "h", "height", "elevation", "elev", "up"},
    "sigma": {"sigma", "sd", "std", "stddev", "std dev", "s"},
    "weight": {"weight", "w", "wt"},
}


@dataclass(frozen=True)
class PointSet:
    """Named 3D points with optional per-point weights.

    Parameters
    ----------
    names : tuple of str
        Unique point names.
    coords : ndarray, shape (n, 3)
        Coordinates in the user's unit.
    weights : ndarray, shape (n,), optional
        Relative weights (``1 / sigma**2`` when built from sigmas). ``None``
        means equal weights.
    label : str
        Where the points came from (file, sheet), used in messages.
    rows : tuple of int
        The row (line) number of each point in its source, for messages.

    Examples
    --------
    >>> ps = PointSet.from_array([[0, 0, 0], [1, 0, 0]], names=["a", "b"])
    >>> len(ps), ps.index("b")
    (2, 1)
    """

    names: tuple
    coords: np.ndarray
    weights: np.ndarray | None = None
    label: str = ""
    rows: tuple = field(default=())

    def __post_init__(self):
        coords = np.asarray(self.coords, dtype=float)
        if coords.ndim != 2 or coords.shape[1] != 3:
            raise InputError(f"expected an (n, 3) coordinate array, got shape {coords.shape}",
                             source=self.label or None)
        object.__setattr__(self, "coords", coords)
        object.__setattr__(self, "names", tuple(str(n) for n in self.names))
        if len(self.names) != len(coords):
            raise InputError(f"{len(self.names)} names for {len(coords)} points",
                             source=self.label or None)
        if not self.rows:
            object.__setattr__(self, "rows", tuple(range(1, len(coords) + 1)))
        if self.weights is not None:
            w = np.asarray(self.weights, dtype=float)
            if w.shape != (len(coords),):
                raise InputError(f"expected {len(coords)} weights, got shape {w.shape}",
                                 source=self.label or None)
            object.__setattr__(self, "weights", w)
        _check_finite(self)
        _check_unique_names(self)

    def __len__(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        """Position of the point called ``name``."""
        try:
            return self._positions[name]
        except KeyError:
            raise KeyError(f"no point named {name!r} in {self.label or 'the point set'}") from None

    @property
    def _positions(self) -> dict:
        cached = self.__dict__.get("_pos")
        if cached is None:
            cached = {n: i for i, n in enumerate(self.names)}
            object.__setattr__(self, "_pos", cached)
        return cached

    def subset(self, indices: Sequence[int]) -> "PointSet":
        """The points at ``indices``, in that order."""
        idx = np.asarray(indices, dtype=int)
        return PointSet(
            names=tuple(self.names[i] for i in idx),
            coords=self.coords[idx],
            weights=None if self.weights is None else self.weights[idx],
            label=self.label,
            rows=tuple(self.rows[i] for i in idx),
        )

    # ------------------------------------------------------------------ builders
    @classmethod
    def from_array(cls, coords, names: Iterable | None = None, weights=None,
                   label: str = "") -> "PointSet":
        """Build from an (n, 3) array; names default to ``P1 .. Pn``.

        Examples
        --------
        >>> PointSet.from_array(np.zeros((2, 3))).names
        ('P1', 'P2')
        """
        coords = np.asarray(coords, dtype=float)
        if names is None:
            names = [f"P{i + 1}" for i in range(len(coords))]
        return cls(names=tuple(names), coords=coords, weights=weights, label=label)

    @classmethod
    def from_rows(cls, rows: Sequence[Sequence[Any]], *, label: str = "",
                  first_row: int = 1, blank_rows: str = "error",
                  decimal: str = ".", max_fields: int | None = None) -> "PointSet":
        """Build from rows of cells: ``name, x, y, z[, sigma | weight]``.

        Parameters
        ----------
        rows : sequence of sequences
            Cells as a spreadsheet range or CSV reader delivers them: numbers,
            strings, ``None`` or ``""`` for blanks. An optional first row of
            column titles is recognised (Name, X, Y, Z, Sigma, Weight, and
            common synonyms such as Easting/Northing/Height).
        label : str
            Name of the file or sheet, used in messages.
        first_row : int
            Row number of ``rows[0]`` as the user sees it.
        blank_rows : {"error", "skip"}
            Blank rows at the end are always ignored (a table sized larger
            than its data). A blank row followed by more data is an error with
            ``"error"`` (a spreadsheet table should be contiguous) and is
            skipped with ``"skip"`` (blank lines in a text file).
        decimal : {".", ","}
            Decimal separator of numbers given as text.
        max_fields : int, optional
            Without a header row, refuse rows with more fields than this
            (used for comma-separated files, where extra fields usually mean
            decimal commas).

        Returns
        -------
        PointSet

        Raises
        ------
        InputError
            On a non-numeric, missing or non-finite coordinate, a missing or
            duplicate name, a negative weight, or an empty table.

        Examples
        --------
        >>> PointSet.from_rows([["p1", "1,5", "2", "3"]], decimal=",").coords
        array([[1.5, 2. , 3. ]])
        """
        rows = [list(r) if r is not None else [] for r in rows]
        last = max((i for i, r in enumerate(rows) if not _is_blank_row(r)), default=-1)
        rows = rows[: last + 1]
        if not rows:
            raise InputError("the table holds no points: enter name, x, y, z in each row",
                             source=label or None)

        columns, start = _column_layout(rows[0])
        names, coords, weights, line_numbers = [], [], [], []
        has_weight_column = "sigma" in columns or "weight" in columns
        for offset, row in enumerate(rows[start:], start=start):
            line = first_row + offset
            if _is_blank_row(row):
                if blank_rows == "skip":
                    continue
                raise InputError(
                    "the row is blank but more points follow: delete the blank row "
                    "or move the points below it up", source=label or None, row=line)
            if start == 0 and max_fields is not None:
                _check_width(row, max_fields, label, line)
            names.append(_read_name(row, columns["name"], label, line))
            coords.append([_read_number(row, columns[a], a.upper(), label, line, decimal)
                           for a in AXES])
            if has_weight_column:
                weights.append(_read_weight(row, columns, label, line, decimal))
            line_numbers.append(line)
        if not names:
            raise InputError("the table has a header but no points below it", source=label or None)
        w = None
        if has_weight_column:
            w = np.array([1.0 if v is None else v for v in weights])
            if all(v is None for v in weights):
                w = None
        return cls(names=tuple(names), coords=np.array(coords, dtype=float), weights=w,
                   label=label, rows=tuple(line_numbers))


def read_points(path: str | Path) -> PointSet:
    """Read a CSV or TXT point file: ``name, x, y, z[, sigma]`` per line.

    The separator is detected: semicolon (then a decimal comma is allowed),
    tab, comma or white space. A header line is optional; lines starting with
    ``#`` are comments; blank lines are skipped.

    Examples
    --------
    >>> import tempfile, os
    >>> d = tempfile.mkdtemp(); p = os.path.join(d, "pts.txt")
    >>> _ = open(p, "w").write("A;1,5;2;3\\nB;4;5;6\\n")
    >>> read_points(p).coords[0]
    array([1.5, 2. , 3. ])
    """
    path = Path(path)
    label = path.name
    if path.suffix.lower() in {".xlsx", ".xlsm", ".xls"}:
        raise InputError("this is a workbook, which this text reader does not read: give it "
                         "to 'coordfit fit' or 'coordfit report' (template format), or save the "
                         "points as CSV (name, x, y, z)", source=label)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise InputError("file not found: check the path", source=str(path)) from None
    except OSError as exc:
        raise InputError(f"cannot read the file ({exc.strerror})", source=str(path)) from None
    if b"\x00" in raw[:4096]:
        raise InputError("this is not a text file: save the points as CSV (name, x, y, z)",
                         source=label)
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        text = raw.decode("latin-1")
    lines = text.splitlines()
    data_lines = [ln for ln in lines if ln.strip() and not ln.lstrip().startswith("#")]
    delimiter = _detect_delimiter(data_lines)
    rows = []
    for ln in lines:
        if not ln.strip() or ln.lstrip().startswith("#"):
            rows.append([])
        elif delimiter is None:
            rows.append(ln.split())
        else:
            rows.append(next(csv.reader(io.StringIO(ln), delimiter=delimiter)))
    return PointSet.from_rows(rows, label=label, blank_rows="skip",
                              decimal="," if delimiter == ";" else ".",
                              max_fields=4 if delimiter == "," else None)


# ---------------------------------------------------------------------- helpers
def _detect_delimiter(lines: list[str]) -> str | None:
    sample = lines[:50]
    for delim in (";", "\t", ","):
        if sample and all(delim in ln for ln in sample):
            return delim
    return None


def _is_blank_row(row) -> bool:
    return all(c is None or (isinstance(c, str) and not c.strip()) for c in row)


def _is_number_text(cell) -> bool:
    if isinstance(cell, bool):
        return False
    if isinstance(cell, numbers.Real):
        return True
    if isinstance(cell, str):
        try:
            float(cell.strip().replace(",", "."))
            return True
        except ValueError:
            return False
    return False


def _column_layout(first: list) -> tuple[dict, int]:
    """Column positions, and 1 if ``first`` is a header row else 0."""
    texts = [str(c).strip().lower() if c is not None else "" for c in first]
    looks_like_header = len(first) >= 4 and not any(_is_number_text(c) for c in first[1:4])
    if not looks_like_header:
        # A sigma or weight column must be named in a header.
        return {"name": 0, "x": 1, "y": 2, "z": 3}, 0
    columns = {}
    for key, aliases in _HEADER_ALIASES.items():
        for pos, text in enumerate(texts):
            if text in aliases and pos not in columns.values():
                columns[key] = pos
                break
    if not all(k in columns for k in ("name", "x", "y", "z")):
        # Unrecognised titles: take the columns by position.
        columns = {"name": 0, "x": 1, "y": 2, "z": 3}
    return columns, 1


def _check_width(row, max_fields, label, line) -> None:
    used = len(row)
    while used and (row[used - 1] is None or not str(row[used - 1]).strip()):
        used -= 1
    if used > max_fields:
        raise InputError(
            f"the line has {used} comma-separated fields, expected {max_fields} (name, x, y, z): "
            "if the numbers use decimal commas, separate the fields with semicolons; "
            "name extra columns in a header line", source=label or None, row=line)


def _cell(row, pos):
    return row[pos] if pos < len(row) else None


def _read_name(row, pos, label, line) -> str:
    cell = _cell(row, pos)
    if cell is None or (isinstance(cell, str) and not cell.strip()):
        raise InputError("the point has no name: enter a name in the first column",
                         source=label or None, row=line, column="Name")
    if isinstance(cell, float) and cell.is_integer():
        return str(int(cell))  # Excel delivers point number 12 as 12.0
    return str(cell).strip()


def _read_number(row, pos, column, label, line, decimal) -> float:
    cell = _cell(row, pos)
    if cell is None or (isinstance(cell, str) and not cell.strip()):
        raise InputError("the coordinate is missing: enter a number",
                         source=label or None, row=line, column=column)
    if isinstance(cell, bool) or not isinstance(cell, (numbers.Real, str)):
        raise InputError(f"{cell!r} is not a number", source=label or None, row=line,
                         column=column)
    if isinstance(cell, str):
        text = cell.strip()
        if decimal == ",":
            text = text.replace(",", ".")
        try:
            value = float(text)
        except ValueError:
            hint = " (use a decimal point, or semicolons between fields)" if "," in text else ""
            raise InputError(f"{cell.strip()!r} is not a number{hint}", source=label or None,
                             row=line, column=column) from None
    else:
        value = float(cell)
    if not math.isfinite(value):
        raise InputError(f"{value} is not a finite number: enter the measured value",
                         source=label or None, row=line, column=column)
    return value


def _read_weight(row, columns, label, line, decimal) -> float | None:
    key = "weight" if "weight" in columns else "sigma"
    cell = _cell(row, columns[key])
    if cell is None or (isinstance(cell, str) and not cell.strip()):
        return None
    value = _read_number(row, columns[key], key.capitalize(), label, line, decimal)
    if value <= 0:
        raise InputError(f"the {key} must be positive, got {value:g}", source=label or None,
                         row=line, column=key.capitalize())
    return value if key == "weight" else 1.0 / value ** 2


def _check_finite(ps: PointSet) -> None:
    bad = ~np.isfinite(ps.coords)
    if bad.any():
        i, j = np.argwhere(bad)[0]
        raise InputError(f"{ps.coords[i, j]} is not a finite number", source=ps.label or None,
                         row=ps.rows[i], column=AXES[j].upper())
    if ps.weights is not None:
        badw = ~np.isfinite(ps.weights) | (ps.weights <= 0)
        if badw.any():
            i = int(np.argmax(badw))
            raise InputError(f"weight {ps.weights[i]} must be a positive number",
                             source=ps.label or None, row=ps.rows[i], column="Weight")


def _check_unique_names(ps: PointSet) -> None:
    seen: dict[str, int] = {}
    for name, row in zip(ps.names, ps.rows):
        if name in seen:
            raise InputError(
                f"point name {name!r} appears twice (rows {seen[name]} and {row}): "
                "rename one of them", source=ps.label or None, row=row, column="Name")
        seen[name] = row
