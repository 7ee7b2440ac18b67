"""One exception family whose messages are written for the person at the keyboard.

Every error carries the exit code the command line returns for it, so the CLI,
the report writer and the Excel functions can all turn it into a one-line
message without a traceback.

Examples
--------
>>> from coordfit.engine.errors import InputError
>>> err = InputError("'abc' is not a number", source="measured.csv", row=5, column="x")
>>> str(err)
"measured.csv, row 5, column x: 'abc' is not a number"
>>> err.exit_code
2
"""
from __future__ import annotations

from collections.abc import Iterable
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from .transform import Transform

Hint = tuple[str, str | bool | None]  # (setting name, value) the message suggests


class CoordfitError(Exception):
    """Base class of every error coordfit raises on purpose.

    Parameters
    ----------
    message : str
        What is wrong and what to do, in words that name no front end.
    hint : tuple of (str, str or None)
        The settings that would help, as (setting name, value) pairs, e.g.
        ``(("matching", "free"),)``. Each front end phrases them in its own
        terms: a command-line flag, a workbook setting, a function argument.
    """

    exit_code = 1

    def __init__(self, message: str = "", *, hint: Iterable[Hint] = ()):
        super().__init__(message)
        self.hint = tuple(hint)


class InputError(CoordfitError, ValueError):
    """The input cannot be read as intended (exit code 2).

    Parameters
    ----------
    message : str
        What is wrong and what to do, without the location prefix.
    source : str, optional
        File, sheet or table the value came from.
    row : int, optional
        Row (line) number as the user sees it (1-based, header included).
    column : str, optional
        Column name or letter as the user sees it.
    """

    exit_code = 2

    def __init__(self, message: str, *, source: str | None = None,
                 row: int | None = None, column: str | None = None,
                 hint: Iterable[Hint] = ()):
        self.reason = message
        self.source = source
        self.row = row
        self.column = column
        where = []
        if source:
            where.append(str(source))
        if row is not None:
            where.append(f"row {row}")
        if column is not None:
            where.append(f"column {column}")
        super().__init__(", ".join(where) + ": " + message if where else message, hint=hint)


class GeometryError(CoordfitError):
    """The points cannot determine the requested model (exit code 3).

    Too few points, collinear or coplanar points, mirror-image sets, or an
    underdetermined system.
    """

    exit_code = 3


class MatchError(CoordfitError):
    """Common-point matching found no (unique) solution (exit code 4).

    Attributes
    ----------
    candidates : list
        For an ambiguous layout, the transforms that explain the points
        equally well (empty otherwise).
    """

    exit_code = 4

    def __init__(self, message: str, candidates: Iterable[Transform] = (), *,
                 hint: Iterable[Hint] = ()):
        super().__init__(message, hint=hint)
        self.candidates = list(candidates)
