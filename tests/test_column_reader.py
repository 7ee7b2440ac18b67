"""The table reader reads a column at a time: the same points, and the same message for
the same bad cell, as reading the table's rows one at a time (where every row goes
through the cell readers' checks)."""
import datetime

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from coordfit.engine.cells import is_blank_row, name_column, number_column, optional_number_column
from coordfit.engine.errors import InputError
from coordfit.engine.points import PointSet

HEADER = ["Name", "X", "Y", "Z", "Sigma"]

names = st.one_of(st.sampled_from(["a", " b ", "#1", "#N/A", "", "  ", "c\nd", "12"]),
                  st.text("pq#7 ", min_size=1, max_size=3), st.integers(0, 5),
                  st.sampled_from([3.0, 2.5, None, True, datetime.date(2020, 1, 2)]))
numbers = st.one_of(st.floats(-1e6, 1e6), st.integers(-10 ** 6, 10 ** 6),
                    st.sampled_from(["1.5", " 2 ", "1,5", "x", "", None, "inf", float("nan"),
                                     float("inf"), "#VALUE!", False, 10 ** 400, "1_0",
                                     datetime.date(2020, 1, 2)]))
sigmas = st.one_of(st.floats(1e-3, 10), st.sampled_from([0.0, -1.0, "0.5", 1e30, "#N/A"]))


def read(rows, **kw):
    """The points of ``rows``, or the message they are refused with."""
    try:
        return PointSet.from_rows(rows, **kw)
    except InputError as exc:
        return str(exc)


def row_by_row(rows, **kw):
    """The table read one row at a time (each with the header, in its own row number):
    the first refused row's message, else the points together."""
    parts = []
    last = max(k for k, row in enumerate(rows) if not is_blank_row(row))
    for k, row in enumerate(rows[1:last + 1], start=1):
        if is_blank_row(row):
            return str(InputError("the row is blank but more points follow: delete the blank "
                                  "row or move the points below it up",
                                  row=kw.get("first_row", 1) + k))
        got = read([rows[0], row], first_row=kw.get("first_row", 1) + k - 1,
                   **{key: v for key, v in kw.items() if key != "first_row"})
        if isinstance(got, str):
            return got
        parts.append(got)
    return parts or str(InputError("the table has a header but no points below it"))


def same(table, parts):
    """Whether the table's points are the row reads' points, row for row."""
    assert isinstance(table, PointSet), table
    assert table.names == tuple(p.names[0] for p in parts)
    assert table.rows == tuple(p.rows[0] for p in parts)
    np.testing.assert_array_equal(table.coords, np.vstack([p.coords for p in parts]))
    if table.weights is None:
        assert all(p.weights is None for p in parts)
    else:
        np.testing.assert_array_equal(table.weights, np.concatenate([p.weights for p in parts]))


@settings(max_examples=300, deadline=None)
@given(body=st.lists(st.one_of(st.tuples(names, numbers, numbers, numbers),
                               st.just((None, "", " ", None))), min_size=1, max_size=6),
       sigma=st.one_of(st.none(), sigmas), decimal=st.sampled_from([".", ","]))
def test_columns_read_as_the_rows_one_at_a_time(body, sigma, decimal):
    rows = [HEADER] + [[*cells, sigma if cells[0] is not None else None] for cells in body]
    table = read(rows, decimal=decimal, first_row=3)
    parts = row_by_row(rows, decimal=decimal, first_row=3)
    if isinstance(parts, str):
        assert table == parts  # the first bad row's message, row and column named
    elif isinstance(table, str):  # a refusal of the whole table: a repeated name
        assert "appears twice" in table
    else:
        same(table, parts)


def test_a_range_of_plain_cells_is_read_without_the_cell_readers(monkeypatch):
    from coordfit.engine import points
    calls = []
    monkeypatch.setattr(points._RowReader, "read", lambda *a: calls.append(a))
    rows = [HEADER] + [[f"p{k}", float(k), 2 * k, "3.5", 0.01] for k in range(200)]
    ps = PointSet.from_rows(rows)
    assert calls == [] and len(ps) == 200
    np.testing.assert_array_equal(ps.coords[7], [7.0, 14.0, 3.5])
    np.testing.assert_allclose(ps.weights, 1e4)


def test_the_first_bad_cell_in_row_order_is_named_whatever_its_column():
    rows = [HEADER, ["a", 1, 2, 3, None], ["b", 1, "x", 3, None], ["#N/A", 1, 2, 3, None]]
    with pytest.raises(InputError, match=r"row 3, column Y: 'x' is not a number"):
        PointSet.from_rows(rows)
    rows[2][2] = 2.0
    with pytest.raises(InputError, match=r"row 4, column Name: the cell holds the Excel error"):
        PointSet.from_rows(rows)


def test_blank_rows_of_a_text_file_are_skipped_and_the_rows_keep_their_numbers():
    rows = [["# a comment"], [], HEADER[:4], ["a", "1", "2", "3"], ["  "], ["b", "4", "5", "6"]]
    rows[0] = []
    ps = PointSet.from_rows(rows, blank_rows="skip", first_row=10)
    assert ps.names == ("a", "b") and ps.rows == (13, 15)
    np.testing.assert_array_equal(ps.coords, [[1, 2, 3], [4, 5, 6]])


def test_column_parsers_mark_what_they_leave_to_the_cell_readers():
    got, ok = name_column(("a", " b", "", "#x", 4.0, 4.5, 7, None, False))
    assert got == ["a", "b", None, None, "4", "4.5", "7", None, None]
    assert ok.tolist() == [True, True, False, False, True, True, True, False, False]
    values, ok = number_column((1.0, 2, "3e2", "1,5", True, None, "nan", 10 ** 400), ",")
    assert values[:4].tolist() == [1.0, 2.0, 300.0, 1.5]
    assert ok.tolist() == [True, True, True, True, False, False, False, False]
    values, blank, ok = optional_number_column((None, " ", 0.5, "x"))
    assert blank.tolist() == [True, True, False, False]
    assert ok.tolist() == [True, True, True, False] and values[2] == 0.5
