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
from coordfit.excel_addin.frontends.range_values import excel_cells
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
    # the functions take range values as xlwings hands them over: an integer that is a
    # COM error code is that error cell (Windows sends numbers as floats)
    try:
        used, _ = read_table(excel_cells(rows), source="measured range")
        unreadable = None
    except InputError as exc:
        unreadable = str(exc)
    try:
        rms = udf_core.rms(rows, rows, "rigid")
    except udf_core.ExcelFunctionError as exc:
        assert str(exc).startswith("coordfit error: ")
        if unreadable is not None:  # the reader's own message, its row and column kept
            assert str(exc) == "coordfit error: " + unreadable
    else:
        # a table that reads, fitted to itself: the identity, residuals of rounding only
        assert unreadable is None and len(used) >= 3
        size = max(1.0, float(np.abs(used.coords).max()))
        assert rms is not None and 0.0 <= rms <= 1e-12 * size


def rigid_truth(draw):
    R, _ = np.linalg.qr(np.array(draw(st.lists(st.floats(-1, 1), min_size=9, max_size=9)))
                        .reshape(3, 3) + 3 * np.eye(3))
    return R * np.sign(np.linalg.det(R)), np.array(draw(st.lists(
        st.floats(-1e3, 1e3), min_size=3, max_size=3)))


@st.composite
def function_jobs(draw):
    """Measured and reference ranges (header, Name, X, Y, Z, Use) of points whose rigid
    fit is known: the reference is a rotated, moved copy with noise of up to 1 cm."""
    n = draw(st.integers(3, 8))
    P = np.array(draw(st.lists(st.lists(st.floats(-500, 500), min_size=3, max_size=3),
                               min_size=n, max_size=n)))
    R, t = rigid_truth(draw)
    noise = np.array(draw(st.lists(st.lists(st.floats(-0.01, 0.01), min_size=3,
                                            max_size=3), min_size=n, max_size=n)))
    Q = P @ R.T + t + noise
    use = draw(st.lists(st.sampled_from(["Y", "N", None]), min_size=n, max_size=n))
    names = [f"p{k}" for k in range(n)]
    header = ["Name", "X", "Y", "Z", "Use"]
    measured = [header] + [[nm, *map(float, xyz), u] for nm, xyz, u in zip(names, P, use)]
    reference = [header] + [[nm, *map(float, xyz), None] for nm, xyz in zip(names, Q)]
    return measured, reference, P, Q, noise, [u != "N" for u in use]


def kabsch_rms(P, Q):
    """RMS of dS of the rigid least-squares fit, by numpy's SVD, independently."""
    pc, qc = P - P.mean(axis=0), Q - Q.mean(axis=0)
    U, _, Vt = np.linalg.svd(pc.T @ qc)
    R = Vt.T @ np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))]) @ U.T
    return float(np.sqrt(np.sum((qc - pc @ R.T) ** 2) / len(P)))


@FAST
@given(job=function_jobs())
def test_function_rms_is_the_fit_of_the_cells_written(job):
    """CF_RMS on ranges whose values are known: the RMS numpy's SVD gives on the points
    marked for use, or a refusal only where the points cannot fix the fit: fewer than 3,
    (nearly) on one line, or so flat that the noise may have mirrored them."""
    measured, reference, P, Q, noise, kept = job
    P, Q, noise = P[kept], Q[kept], noise[kept]
    try:
        rms = udf_core.rms(measured, reference, "rigid")
    except udf_core.ExcelFunctionError as exc:
        assert str(exc).startswith("coordfit error: ")
        if len(P) >= 3:
            spread = np.linalg.svd(P - P.mean(axis=0), compute_uv=False)
            if spread[1] >= 1e-3 * max(1.0, spread[0]):  # not on a line: only a mirror
                assert "opposite handedness" in str(exc)
                # a set thinner than its noise: the noise may flip it
                assert spread[2] < 10.0 * np.linalg.norm(noise)
    else:
        # the engine and numpy solve the same closed form: rounding apart (1e-9 relative,
        # 1e-12 of the coordinates' size absolute for a noise-free fit); a point read
        # wrongly moves the RMS by 1e-4 and more
        size = max(1.0, float(np.abs(P).max(initial=0.0)), float(np.abs(Q).max(initial=0.0)))
        assert rms == pytest.approx(kabsch_rms(P, Q), rel=1e-9, abs=1e-12 * size)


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
def test_workbook_reader(tmp_path, template_settings, cells, settings_cells):
    wb = build_template(example=True)
    for row, col, value in cells:
        put(wb["Measured"], row, col, storable(value))
    for row, value in settings_cells:
        put(wb["Settings"], row, 2, storable(value))
    path = tmp_path / "job.xlsx"
    save_workbook(wb, path, force=True)
    before = hashlib.sha256(path.read_bytes()).hexdigest()
    try:
        book = read_input(path)
    except InputError as exc:
        assert str(exc).startswith("job.xlsx")
    else:
        assert_read_as_written(book, cells, settings_cells, template_settings)
    assert hashlib.sha256(path.read_bytes()).hexdigest() == before


@SLOW
@given(cells=st.lists(st.tuples(st.integers(2, 9), st.integers(2, 4),
                                st.one_of(st.floats(-1e9, 1e9, allow_nan=False),
                                          st.integers(-10 ** 9, 10 ** 9))), max_size=6),
       use=st.lists(st.tuples(st.integers(2, 9), st.sampled_from(["Y", "N", "y", "n", None])),
                    max_size=3))
def test_workbook_reader_reads_the_numbers_written(tmp_path, template_settings, cells, use):
    """Coordinates typed into the Measured table are read as those numbers, in their rows,
    and the Use column picks the points marked for use (those with N out)."""
    wb = build_template(example=True)
    for row, col, value in cells:
        put(wb["Measured"], row, col, value)
    for row, flag in use:
        put(wb["Measured"], row, 5, flag)
    path = tmp_path / "job.xlsx"
    save_workbook(wb, path, force=True)
    book = read_input(path)
    assert_read_as_written(book, cells, [], template_settings)
    names = [r[0] for r in TEMPLATE_POINTS["Measured"]]
    assert list(book.measured_all.names) == names
    # a later write wins; writing None leaves the cell as it was (openpyxl's ws.cell)
    flags = {row: flag for row, flag in use if flag is not None}
    assert list(book.measured.names) == [
        n for row, n in enumerate(names, start=2) if str(flags.get(row, "Y")).upper() != "N"]


TEMPLATE = build_template(example=True)
TEMPLATE_POINTS = {name: [row[:4] for row in TEMPLATE[name].iter_rows(
    min_row=2, max_row=9, values_only=True)] for name in ("Measured", "Reference")}


def assert_read_as_written(book, cells, settings_cells, template_settings):
    """A workbook that reads gives the points its cells hold: the untouched Reference table
    and Measured rows as the template wrote them, a coordinate cell written with a number
    as that number; and the settings not written as the template's."""
    last = {(row, col): value for row, col, value in cells}  # a later write wins
    touched_rows = {row for row, _ in last}
    reference = book.reference_all
    assert list(reference.names) == [r[0] for r in TEMPLATE_POINTS["Reference"]]
    np.testing.assert_array_equal(reference.coords, [r[1:] for r in TEMPLATE_POINTS[
        "Reference"]])
    measured = dict(zip(book.measured_all.names, book.measured_all.coords))
    for row, (name, *xyz) in enumerate(TEMPLATE_POINTS["Measured"], start=2):
        if row not in touched_rows:
            np.testing.assert_array_equal(measured[name], xyz)
        elif (row, 1) not in last:  # the name stayed: the coordinates are the cells'
            for col in (2, 3, 4):
                value = last.get((row, col), xyz[col - 2])
                if isinstance(value, (int, float)) and not isinstance(value, bool):
                    # openpyxl stores a number with 16 significant digits ("%.16g"), so
                    # a double that needs 17 comes back within one unit in the last place
                    assert measured[name][col - 2] == pytest.approx(float(value), rel=1e-15,
                                                                    abs=0.0)
    # rows 10 to 12 are below the table (A1:F9), which does not grow: never read
    assert len(book.measured_all) <= 8
    written = {row for row, _ in settings_cells}
    for key, (value, row) in template_settings.items():
        if row not in written:
            assert book.settings[key] == value, key


@pytest.fixture(scope="module")
def template_settings(tmp_path_factory):
    """Setting name -> (value as the untouched template reads, its Settings row)."""
    path = tmp_path_factory.mktemp("template") / "job.xlsx"
    save_workbook(build_template(example=True), path, force=True)
    values = read_input(path).settings
    found = {}
    for name in TEMPLATE.defined_names:
        sheet, coord = next(iter(TEMPLATE.defined_names[name].destinations))
        key, coord = name.removeprefix("cf_"), coord.replace("$", "")
        if sheet == "Settings" and coord.startswith("B") and key in values:
            found[key] = (values[key], int(coord[1:]))
    assert len(found) > 30  # every setting of the sheet, not none by a wrong lookup
    return found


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
