"""One reader for point tables given as cells: workbooks, Excel functions, the live script.

A table is Name, X, Y, Z, then optionally Use and Sigma (also Weight), found
by their header titles when the first row is a header, else by position in
that order (as the template's tables are). Use is Y or N (blank, yes/no,
TRUE/FALSE and 1/0 also work): N keeps a point out of the fit. Excel error
cells (``#N/A``) are bad cells and are named; only blank rows at the end are
ignored.

Examples
--------
>>> used, every = read_table([["Name", "X", "Y", "Z", "Use"], ["a", 0, 0, 0, "Y"],
...                           ["b", 1, 0, 0, "N"]], source="measured range")
>>> used.names, every.names
(('a',), ('a', 'b'))
"""
from __future__ import annotations

import itertools

import numpy as np

from ..engine.errors import InputError
from ..engine.points import PointSet, use_flag, used_points
from ..engine.table_layout import column_layout

TABLE_COLUMNS = ("Name", "X", "Y", "Z", "Use", "Sigma")
POSITIONAL = ("name", "x", "y", "z", "use", "sigma")


def clean_cells(values: object) -> list:
    """A range value (2-D list, numpy array or one row) as rows of cells, NaN as blank.

    xlwings' numpy converter delivers empty cells as NaN; no cell holds NaN otherwise.
    """
    if values is None:
        return []
    if hasattr(values, "tolist"):
        values = values.tolist()
    if not isinstance(values, (list, tuple)):
        values = [[values]]
    if values and not isinstance(values[0], (list, tuple)):
        values = [values]
    # v != v only for NaN: looked for over all cells in one pass; rows without one are
    # kept as they are (tuples stay tuples, which the garbage collector need not follow)
    if not [v for v in itertools.chain.from_iterable(values) if v != v]:
        return list(values)
    return [row if all(v is None or v == v for v in row) else
            [None if v is not None and v != v else v for v in row] for row in values]


def layout(first_row_cells: list, *, source: str, row: int) -> tuple[dict, bool]:
    """Column positions of a table and whether its first row is a header."""
    columns, start = column_layout(first_row_cells, label=source, row=row,
                                   positional=POSITIONAL)
    return columns, bool(start)


def read_table(rows: object, *, first_row: int = 1, source: str = "",
               unit: str | None = None,
               notes: list | None = None) -> tuple[PointSet, PointSet]:
    """The points marked for use, and every point, of a table of cells (``rows``: a range
    value as :func:`clean_cells` takes it).

    ``unit`` is the table's unit when a setting gives it (checked against units in the
    titles); columns the header names but this reader does not read go to ``notes``.

    Raises
    ------
    InputError
        Naming the source, row and column of a bad cell.
    """
    rows = clean_cells(rows)
    if not any(any(c is not None and str(c).strip() for c in r) for r in rows):
        raise InputError("the table holds no points: enter name, x, y, z in each row",
                         source=source or None)
    columns, header = layout(rows[0], source=source, row=first_row)
    every = PointSet.from_rows(rows, label=source, first_row=first_row, blank_rows="error",
                               columns=columns, header=header, unit=unit, notes=notes)
    return used_points(every, rows, columns.get("use"), first_row=first_row,
                       label=source), every


def table_rows(points: PointSet, used: PointSet | None = None) -> list[list]:
    """The cells of a point table for ``points`` (header first): Name, X, Y, Z, Use, then
    Sigma (or Sigma_X, Sigma_Y, Sigma_Z with Sigma_XY, Sigma_XZ, Sigma_YZ when they have
    covariances, or Weight) as the points carry them. Use is N for
    points not in ``used`` (default: all used). The template's tables and the report's
    copies of point files are made from these rows, so both read back the same.

    Examples
    --------
    >>> import numpy as np
    >>> ps = PointSet.from_array(np.zeros((2, 3)), names=["a", "b"], sigmas=[0.5, 2.0])
    >>> for row in table_rows(ps, ps.subset([0])):
    ...     print(row)
    ['Name', 'X', 'Y', 'Z', 'Use', 'Sigma']
    ['a', 0.0, 0.0, 0.0, 'Y', 0.5]
    ['b', 0.0, 0.0, 0.0, 'N', 2.0]
    """
    w = points.weights
    extra: list[list]  # the Sigma-like cells of each point
    if w is None:
        titles, extra = ["Sigma"], [[None]] * len(points)
    elif not points.from_sigmas:
        titles, extra = ["Weight"], [[float(v)] for v in w]
    elif w.ndim == 2 and points.covariance is not None:  # with covariances (units squared)
        C = points.covariance
        titles = ["Sigma_X", "Sigma_Y", "Sigma_Z", "Sigma_XY", "Sigma_XZ", "Sigma_YZ"]
        extra = np.column_stack([np.sqrt(np.einsum("kii->ki", C)), C[:, 0, 1], C[:, 0, 2],
                                 C[:, 1, 2]]).tolist()
    elif w.ndim == 2:
        titles, extra = ["Sigma_X", "Sigma_Y", "Sigma_Z"], (1.0 / np.sqrt(w)).tolist()
    else:
        titles, extra = ["Sigma"], [[float(v)] for v in 1.0 / np.sqrt(w)]
    taken = points if used is None else used
    marks = {name: taken.use_of(k) for k, name in enumerate(taken.names)}  # Y, H or V
    rows: list[list] = [[*TABLE_COLUMNS[:5], *titles]]
    for name, xyz, more in zip(points.names, points.coords.tolist(), extra):
        rows.append([name, *xyz, marks.get(name, "N"), *more])
    return rows


__all__ = ["TABLE_COLUMNS", "clean_cells", "layout", "read_table", "table_rows", "use_flag"]
