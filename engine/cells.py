"""The cells of a point table: one cell at a time with its message, and whole columns at once.

The column parsers (:func:`name_column`, :func:`number_column`,
:func:`optional_number_column`) read the usual cells of a column (text names,
numbers, numbers as plain text, blanks) in one pass and mark the cells they
leave alone; the cell readers (:func:`read_name`, :func:`read_number`,
:func:`read_weight`) read one cell and refuse a bad one with an
:class:`~coordfit.engine.errors.InputError` that names the source, row and
column. A table reader takes the columns first and sends only the marked rows
through the cell readers, so a bad cell gets the same message either way.

Examples
--------
>>> names, ok = name_column(["a", 12.0, " ", "#N/A"])
>>> names, ok.tolist()
(['a', '12', None, None], [True, True, False, False])
>>> values, ok = number_column([1.5, "2,5", None], ",")
>>> values[:2].tolist(), ok.tolist()
([1.5, 2.5], [True, True, False])
"""
from __future__ import annotations

import datetime
import math
import numbers
from collections.abc import Sequence

import numpy as np

from .errors import InputError

# Accepted range of a sigma (and 1 / sqrt of a weight): far beyond any real one, and
# small enough that sums of weighted squares cannot overflow.
SIGMA_RANGE = (1e-20, 1e20)

# The texts Excel shows for error cells (a formula that failed, a lookup that found nothing).
EXCEL_ERRORS = frozenset({"#N/A", "#VALUE!", "#REF!", "#DIV/0!", "#NUM!", "#NAME?", "#NULL!",
                          "#SPILL!", "#CALC!", "#GETTING_DATA", "#FIELD!", "#BLOCKED!",
                          "#CONNECT!", "#BUSY!", "#UNKNOWN!", "#N/A!"})


# ---------------------------------------------------------------- whole columns
def name_column(cells: Sequence[object]) -> tuple[list, np.ndarray]:
    """The names of a column's usual cells (text, or a number such as Excel's 12.0 for
    point 12), None for the others, and which cells were read.

    A blank, a text starting with ``#`` (perhaps an Excel error), a date or any other
    value is left to :func:`read_name`.
    """
    if set(map(type, cells)) == {str}:  # the usual column: text names, tested at once
        names = [c.strip() for c in cells]  # type: ignore[attr-defined]  # str, tested above
        # an empty name or one starting with # shows in the names joined by line breaks
        # (a name holding a line break may show too: it is then read cell by cell)
        joined = "\n".join(names)
        if not (joined[:1] in ("", "#", "\n") or joined.endswith("\n") or "\n\n" in joined
                or "\n#" in joined):
            return names, np.ones(len(names), dtype=bool)
    usual = [_usual_name(c) for c in cells]
    return usual, np.array([n is not None for n in usual], dtype=bool)


def _usual_name(cell: object) -> str | None:
    if type(cell) is str:
        text = cell.strip()
        return text if text and text[0] != "#" else None
    if type(cell) is float:
        return str(int(cell)) if cell.is_integer() else str(cell)
    if type(cell) is int:
        return str(cell)
    return None


def number_column(cells: Sequence[object], decimal: str = ".") -> tuple[np.ndarray, np.ndarray]:
    """The finite numbers of a column (float or int cells, or their plain text), and which
    cells were read; any other cell (blank, error, date, bool, inf) is NaN, left to
    :func:`read_number`."""
    kinds = set(map(type, cells))
    if kinds <= {float, int}:
        try:
            values = np.array(cells, dtype=float).reshape(len(cells))
        except OverflowError:  # an integer too large for a float: named cell by cell
            values = np.array([_usual_number(c, decimal) for c in cells], dtype=float)
    else:
        values = np.array([_usual_number(c, decimal) for c in cells], dtype=float)
    return values, np.isfinite(values)


def optional_number_column(cells: Sequence[object], decimal: str = "."
                           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A column that may be blank (sigmas, weights, covariances): its numbers (NaN where
    blank or not read), which cells are blank, and which were read (blank ones included)."""
    blank = np.array([is_blank(c) for c in cells], dtype=bool)
    if blank.all():
        return np.full(len(cells), np.nan), blank, blank.copy()
    values, ok = number_column([None if b else c for c, b in zip(cells, blank)], decimal)
    return values, blank, ok | blank


def _usual_number(cell: object, decimal: str) -> float:
    if type(cell) is float:
        return cell
    if type(cell) is str:
        value = number_text(cell, decimal)
        return math.nan if value is None else value
    if type(cell) is int:
        try:
            return float(cell)
        except OverflowError:
            return math.nan
    return math.nan


# ---------------------------------------------------------------- one cell
def weight_range(key: str) -> tuple[float, float]:
    """The accepted range of a sigma (``sigma``, ``sigma_x``, ...) or of a ``weight``
    (1 / sigma^2 of the sigmas' range).

    Examples
    --------
    >>> weight_range("sigma"), weight_range("weight")
    ((1e-20, 1e+20), (1e-40, 1e+40))
    """
    low, high = SIGMA_RANGE
    return (1.0 / high ** 2, 1.0 / low ** 2) if key == "weight" else (low, high)


def is_blank(cell: object) -> bool:
    """True for an empty cell: None or text of spaces only."""
    return cell is None or (isinstance(cell, str) and not cell.strip())


def is_blank_row(row: Sequence[object]) -> bool:
    """True when every cell of ``row`` is empty."""
    return all(map(is_blank, row))


def is_excel_error(cell: object) -> bool:
    """True for the text of an Excel error cell (``#N/A``, ``#VALUE!``, ...)."""
    return isinstance(cell, str) and cell.strip().upper() in EXCEL_ERRORS


def number_text(text: str, decimal: str = ".") -> float | None:
    """The number a text holds, or None: ASCII digits with an optional sign, decimal
    point (also a comma with ``decimal=","``) and exponent, or inf / infinity / nan.
    Python's own ``float`` also takes ``12_34.5`` and other scripts' digits; a
    coordinate must not.

    Examples
    --------
    >>> number_text("1,5", ","), number_text("12_34.5"), number_text("-Infinity")
    (1.5, None, -inf)
    """
    if decimal == ",":
        text = text.replace(",", ".")
    try:
        value = float(text)
    except ValueError:
        return None
    # what float takes besides ASCII digits, sign, point, exponent and inf / nan
    return None if "_" in text or not text.isascii() else value


def cell_at(row: Sequence[object], pos: int) -> object:
    """The cell at ``pos`` of ``row``; None past its end (a short row)."""
    return row[pos] if pos < len(row) else None


def _error_cell(cell, label, line, column) -> None:
    if is_excel_error(cell):
        raise InputError(f"the cell holds the Excel error {cell.strip()}: correct the formula "
                         "or enter the value", source=label or None, row=line, column=column)


def read_name(row: Sequence[object], pos: int, label: str, line: int) -> str:
    cell = cell_at(row, pos)
    if is_blank(cell):
        raise InputError("the point has no name: enter a name in the first column",
                         source=label or None, row=line, column="Name")
    _error_cell(cell, label, line, "Name")
    if isinstance(cell, (datetime.date, datetime.time)):
        raise InputError(f"the name is a date or time ({cell}): the spreadsheet turned the "
                         "name into a date; format the column as Text and type the name again",
                         source=label or None, row=line, column="Name")
    if isinstance(cell, float) and cell.is_integer():
        return str(int(cell))  # Excel delivers point number 12 as 12.0
    return str(cell).strip()


def read_number(row: Sequence[object], pos: int, column: str, label: str, line: int,
                decimal: str) -> float:
    cell = cell_at(row, pos)
    if type(cell) is str:  # the usual text of a number, read at once
        value = number_text(cell, decimal)
        if value is not None and math.isfinite(value):
            return value
    if is_blank(cell):
        raise InputError("the coordinate is missing: enter a number",
                         source=label or None, row=line, column=column)
    _error_cell(cell, label, line, column)
    if isinstance(cell, (datetime.date, datetime.time, datetime.timedelta)):
        raise InputError(f"the cell holds a date or time ({cell}), not a number: format the "
                         "column as Number and enter the value", source=label or None,
                         row=line, column=column)
    if isinstance(cell, bool) or not isinstance(cell, (numbers.Real, str)):
        raise InputError(f"{cell!r} is not a number", source=label or None, row=line,
                         column=column)
    if isinstance(cell, str):
        value = number_text(cell, decimal)
        if value is None:
            text = cell.strip()
            hint = (" (use a decimal point, or semicolons between fields)" if "," in text else
                    " (a number holds no underscore)" if "_" in text else "")
            raise InputError(f"{text!r} is not a number{hint}", source=label or None,
                             row=line, column=column)
    else:
        try:
            value = float(cell)
        except OverflowError:
            value = math.inf
    if not math.isfinite(value):
        raise InputError(f"{value} is not a finite number: enter the measured value",
                         source=label or None, row=line, column=column)
    return value


def read_weight(row: Sequence[object], pos: int, key: str, label: str, line: int,
                decimal: str) -> float | None:
    """The weight of a row from its sigma (``1 / sigma**2``) or weight column."""
    cell = cell_at(row, pos)
    if is_blank(cell):
        return None
    column = key if key.startswith("sigma_") else key.capitalize()
    value = read_number(row, pos, column, label, line, decimal)
    if value <= 0:
        raise InputError(f"the {key} must be positive, got {value:g}", source=label or None,
                         row=line, column=column)
    low, high = weight_range(key)
    if not low <= value <= high:
        raise InputError(f"the {key} {value:g} is outside the range {low:g} to {high:g}: "
                         "check its unit", source=label or None, row=line, column=column)
    return value if key == "weight" else 1.0 / (value * value)  # sigma, sigma_x, ...
