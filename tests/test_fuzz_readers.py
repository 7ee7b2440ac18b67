"""Fuzzing the readers: whatever the bytes or cells, a reader returns points or raises
InputError (a message for the user), never anything else, and never changes its input.

CI runs these on a fixed (derandomized) sequence of examples; see conftest.py.
"""
import hashlib
import json
import math
import string

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import engine
from engine.errors import InputError
from excel_addin import udf_core
from excel_addin.escaping import put
from excel_addin.tables import read_table
from excel_addin.template import build_template
from excel_addin.workbook_io import read_input, save_workbook

FAST = settings(max_examples=1000, deadline=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
SLOW = settings(max_examples=60, deadline=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])

numbers_text = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(-10 ** 30, 10 ** 30).map(str),
    st.sampled_from(["1,5", "1.000,5", "-0", "1e-200", "1e200", "nan", "#N/A", "", " ", "x"]))
names_text = st.one_of(st.text(string.printable, max_size=8),
                       st.sampled_from(["#x", "=1+2", "@a", "-3", "Name", "Total"]))
field = st.one_of(numbers_text, names_text)
separators = st.sampled_from([",", ";", "\t", " ", ", "])


@st.composite
def point_files(draw):
    sep = draw(separators)
    lines = draw(st.lists(st.lists(field, min_size=0, max_size=7), max_size=12))
    header = draw(st.sampled_from([[], ["name", "x", "y", "z"], ["Point", "E", "N", "H", "sd"],
                                   ["# comment"]]))
    text = "\n".join(sep.join(row) for row in ([header] if header else []) + lines)
    encoding = draw(st.sampled_from(["utf-8", "utf-8-sig", "utf-16", "latin-1"]))
    return text.encode(encoding, errors="replace")


@FAST
@given(raw=point_files())
def test_point_file_parser(tmp_path, raw):
    path = tmp_path / "p.csv"
    path.write_bytes(raw)
    before = hashlib.sha256(raw).hexdigest()
    try:
        ps = engine.read_points(path)
    except InputError as exc:
        assert str(exc)
    else:
        assert np.isfinite(ps.coords).all() and len(set(ps.names)) == len(ps.names)
    assert hashlib.sha256(path.read_bytes()).hexdigest() == before


cell = st.one_of(st.none(), st.booleans(), st.floats(allow_nan=True, allow_infinity=True),
                 st.integers(-10 ** 20, 10 ** 20), names_text, numbers_text)


@FAST
@given(rows=st.lists(st.lists(cell, min_size=0, max_size=7), max_size=10),
       header=st.sampled_from([None, ["Name", "X", "Y", "Z"], ["Name", "X", "Y", "Z", "Use",
                                                               "Sigma"]]))
def test_function_cell_reader(rows, header):
    table = ([header] if header else []) + rows
    try:
        used, every = read_table(table, source="measured range")
    except InputError as exc:
        assert str(exc).startswith("measured range")
    else:
        assert set(used.names) <= set(every.names)


@FAST
@given(rows=st.lists(st.lists(cell, min_size=0, max_size=6), max_size=8))
def test_function_raises_only_excel_errors(rows):
    try:
        udf_core.rms(rows, rows, "rigid")
    except udf_core.ExcelFunctionError as exc:
        assert str(exc).startswith("coordfit error: ")


json_leaf = st.one_of(st.none(), st.booleans(), st.floats(allow_nan=False),
                      st.integers(-10 ** 6, 10 ** 6), st.text(max_size=5))
json_value = st.recursive(json_leaf, lambda inner: st.one_of(
    st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=6), inner, max_size=4)),
    max_leaves=20)


def fitted():
    a = engine.PointSet.from_array([[0, 0, 0], [10, 0, 0], [0, 10, 0], [0, 0, 10], [3, 4, 5]])
    b = engine.PointSet.from_array(a.coords * 1.01 + [5, 6, 7], names=a.names)
    return engine.fit(a, b).to_dict()


BASE = json.loads(json.dumps(fitted()))


@FAST
@given(data=st.one_of(json_value, st.builds(
    lambda key, value: {**BASE, key: value},
    st.sampled_from(sorted(BASE)), json_value)))
def test_params_reader(data):
    try:
        T = engine.transform_from_dict(data)
        moved = engine.transformed(T, np.array([[1.0, 2.0, 3.0]]))
    except InputError as exc:
        assert str(exc)
    else:
        assert np.isfinite(moved).all()


def storable(value):
    """What a workbook cell can hold: no NaN; text is kept as text."""
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    return value


@SLOW
@given(cells=st.lists(st.tuples(st.integers(2, 12), st.integers(1, 6), cell), max_size=6),
       settings_cells=st.lists(st.tuples(st.integers(2, 16), cell), max_size=3))
def test_workbook_reader(tmp_path, cells, settings_cells):
    wb = build_template(example=True)
    for row, col, value in cells:
        put(wb["Measured"], row, col, storable(value))
    for row, value in settings_cells:
        put(wb["Settings"], row, 2, storable(value))
    path = tmp_path / "job.xlsx"
    save_workbook(wb, path, force=True)
    before = hashlib.sha256(path.read_bytes()).hexdigest()
    try:
        read_input(path)
    except InputError as exc:
        assert str(exc).startswith("job.xlsx")
    assert hashlib.sha256(path.read_bytes()).hexdigest() == before
