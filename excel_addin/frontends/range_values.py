"""Range arguments of the Excel functions as plain cells, read once per range.

The functions take their ranges with xlwings' ``raw`` converter: xlwings' value
converter inspects every cell in Python (about 75 us a cell with xlwings 0.37
outside Pyodide, where it retries a failing ``pyodide`` import per cell), which
is 1.5 s for a 5,000-point range. :func:`excel_cells` does the little that
conversion did for coordfit, with xlwings' own rules for each engine:

* blank cells (``None``, ``""``, Pyodide's ``JsNull``) become ``None``;
* Office.js sends error cells and data types as dicts: an error becomes its text
  (``#N/A``), any other data type its ``basicValue``;
* Windows (COM) sends error cells as the integers of xlwings'
  ``_xlwindows.cell_errors``: they become their text (a number cell arrives as
  a float there, so an integer with such a value is an error);
* a single cell or a single row becomes a 2-D table.

Examples
--------
>>> excel_cells([[ "a", 1.5, "", {"type": "Error", "basicValue": "#N/A"}]])
[['a', 1.5, None, '#N/A']]
>>> excel_cells(-2146826246), excel_cells(None)
([['#N/A']], [])
"""
from __future__ import annotations

import itertools

try:  # Pyodide >= 0.28 (xlwings Lite) hands empty cells over as this sentinel
    from pyodide.ffi import JsNull
except ImportError:  # not in Pyodide: no such value can arrive
    JsNull = type("NoJsNull", (), {})

# Excel's error values as Windows (COM) hands them over, as in xlwings' _xlwindows
COM_ERRORS = {
    -2146826281: "#DIV/0!",
    -2146826246: "#N/A",
    -2146826259: "#NAME?",
    -2146826288: "#NULL!",
    -2146826252: "#NUM!",
    -2146826265: "#REF!",
    -2146826273: "#VALUE!",
}


def excel_cell(value: object) -> object:
    """One cell of a raw range value as a plain value (see the module's rules)."""
    if value is None or value == "" or isinstance(value, JsNull):
        return None
    if isinstance(value, dict):
        return value.get("basicValue")
    if type(value) is int and value in COM_ERRORS:
        return COM_ERRORS[value]
    return value


def _plain(value) -> bool:
    # the common case, tested without a function call: a number or non-empty text
    cls = type(value)
    return cls is float or (cls is str and value != "")


def excel_cells(raw: object) -> list:
    """A raw range value (a cell, a row or rows of cells) as a list of rows of plain cells.

    Rows of plain numbers and text are kept as they come (one pass over all cells finds
    a range of nothing else); only rows holding a blank, an error or a data type are
    rebuilt.
    """
    if raw is None or isinstance(raw, JsNull):
        return []
    if not isinstance(raw, (list, tuple)):
        return [[excel_cell(raw)]]
    if raw and not isinstance(raw[0], (list, tuple)):
        raw = [raw]
    cells = list(itertools.chain.from_iterable(raw))
    if set(map(type, cells)) <= {float, str} and "" not in cells:  # numbers and text only
        return list(raw)
    return [row if all(map(_plain, row)) else [excel_cell(v) for v in row] for row in raw]


__all__ = ["COM_ERRORS", "excel_cell", "excel_cells"]
