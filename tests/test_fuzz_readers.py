"""Fuzzing the readers: whatever the bytes or cells, a reader returns points or raises
InputError (a message for the user), never anything else, and never changes its input.

CI runs these on a fixed (derandomized) sequence of examples; see conftest.py.
"""
import hashlib
import json
import math
import string

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from coordfit import engine
from coordfit.engine.errors import InputError
from coordfit.excel_addin.files.safe_write import save_workbook
from coordfit.excel_addin.files.template import build_template
from coordfit.excel_addin.files.workbook_io import read_input
from coordfit.excel_addin.frontends import udf_core
from coordfit.excel_addin.present.escaping import put
from coordfit.excel_addin.tables import read_table

# fuzzing: run by `make test-slow` (and CI)
pytestmark = pytest.mark.slow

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


# ---------------------------------------------------------------------- misread classes
# Each strategy writes a table whose intended points are known, then damages it the way
# users' files are damaged. The reader must read exactly the intended points or refuse
# with a message: never a shifted or silently changed reading.
ORACLE = settings(max_examples=300, deadline=None,
                  suppress_health_check=[HealthCheck.too_slow,
                                         HealthCheck.function_scoped_fixture])
plain_names = st.text(string.ascii_letters + string.digits + "-_.", min_size=1, max_size=6)\
    .filter(lambda n: not n.startswith(("-", ".", "_")))
coordinate = st.floats(-1e6, 1e6, allow_nan=False).map(lambda v: f"{v:.3f}")
sigma_value = st.floats(0.001, 10).map(lambda v: f"{v:.4f}")
file_separators = st.sampled_from([",", ";", "\t", " "])


@st.composite
def oracle_tables(draw, names=plain_names, sigma=None):
    """(names, rows of coordinate texts, sigma texts or None) of 1 to 6 points."""
    n = draw(st.integers(1, 6))
    point_names = draw(st.lists(names, min_size=n, max_size=n, unique=True))
    rows = draw(st.lists(st.lists(coordinate, min_size=3, max_size=3), min_size=n, max_size=n))
    with_sigma = draw(st.booleans()) if sigma is None else sigma
    sigmas = draw(st.lists(sigma_value, min_size=n, max_size=n)) if with_sigma else None
    return point_names, rows, sigmas


def file_text(names, rows, sigmas, sep, header, quote=False):
    title = ["name", "x", "y", "z"] + (["sigma"] if sigmas else [])
    lines = [sep.join(title)] if header else []
    for k, (name, xyz) in enumerate(zip(names, rows)):
        fields = [f'"{name}"' if quote else name, *xyz] + ([sigmas[k]] if sigmas else [])
        lines.append(sep.join(fields))
    return "\n".join(lines) + "\n"


def read_or_refuse(tmp_path, text):
    path = tmp_path / "p.txt"
    path.write_text(text)
    try:
        return engine.read_points(path)
    except InputError as exc:
        assert str(exc).startswith("p.txt")
        return None


def assert_intended(ps, names, rows, sigmas):
    assert ps.names == tuple(names)
    np.testing.assert_array_equal(ps.coords, np.array(rows, dtype=float))
    if sigmas:
        np.testing.assert_allclose(ps.weights, 1 / np.array(sigmas, dtype=float) ** 2,
                                   rtol=1e-15)
    else:
        assert ps.weights is None


@ORACLE
@given(table=oracle_tables(), sep=file_separators, header=st.booleans())
def test_well_formed_tables_read_exactly(tmp_path, table, sep, header):
    names, rows, sigmas = table
    if sep == "," and sigmas and not header:
        sigmas = None  # a fifth comma field is refused: it may be a decimal comma
    ps = read_or_refuse(tmp_path, file_text(names, rows, sigmas, sep, header))
    assert ps is not None
    assert_intended(ps, names, rows, sigmas)


names_with_spaces = st.builds(lambda word, number: f"{word} {number}",
                              st.text(string.ascii_uppercase, min_size=1, max_size=3),
                              st.one_of(st.integers(1, 999).map(str),
                                        st.text(string.ascii_uppercase, min_size=1,
                                                max_size=2)))


@ORACLE
@given(table=oracle_tables(names=st.one_of(names_with_spaces, plain_names)),
       header=st.booleans(), quote=st.booleans())
def test_names_with_spaces_are_read_whole_or_refused(tmp_path, table, header, quote):
    names, rows, sigmas = table
    ps = read_or_refuse(tmp_path, file_text(names, rows, sigmas, " ", header, quote=quote))
    if quote:
        assert ps is not None
    if ps is not None:
        assert_intended(ps, names, rows, sigmas)


@ORACLE
@given(table=oracle_tables(sigma=True), sep=st.sampled_from([";", "\t", " "]),
       header=st.booleans(), data=st.data())
def test_a_row_one_field_short_is_refused(tmp_path, table, sep, header, data):
    names, rows, sigmas = table
    # one headerless line of four fields is a point without a sigma: no example
    assume(header or len(names) >= 2)
    k = data.draw(st.integers(0, len(names) - 1))
    lines = file_text(names, rows, sigmas, sep, header).splitlines()
    fields = lines[k + header].split(sep)
    del fields[data.draw(st.integers(1, len(fields) - 1))]
    lines[k + header] = sep.join(fields)
    assert read_or_refuse(tmp_path, "\n".join(lines) + "\n") is None


@ORACLE
@given(table=oracle_tables(), sep=file_separators, header=st.booleans(), data=st.data())
def test_an_underscore_in_a_number_is_refused(tmp_path, table, sep, header, data):
    names, rows, sigmas = table
    if sep == "," and not header:
        sigmas = None
    k, axis = data.draw(st.integers(0, len(names) - 1)), data.draw(st.integers(0, 2))
    digits = [i for i, ch in enumerate(rows[k][axis]) if ch.isdigit()]
    at = data.draw(st.sampled_from(digits[1:] or digits))
    rows[k][axis] = rows[k][axis][:at] + "_" + rows[k][axis][at:]
    assert read_or_refuse(tmp_path, file_text(names, rows, sigmas, sep, header)) is None


@ORACLE
@given(table=oracle_tables(sigma=True), sep=st.sampled_from([",", ";", "\t"]),
       header=st.booleans(), data=st.data())
def test_a_partly_filled_sigma_column_is_refused(tmp_path, table, sep, header, data):
    names, rows, sigmas = table
    if len(names) < 2 or (sep == "," and not header):
        return
    blank = data.draw(st.sets(st.integers(0, len(names) - 1), min_size=1,
                              max_size=len(names) - 1))
    sigmas = ["" if k in blank else s for k, s in enumerate(sigmas)]
    assert read_or_refuse(tmp_path, file_text(names, rows, sigmas, sep, header)) is None
