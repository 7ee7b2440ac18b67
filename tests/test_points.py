"""Reading point tables: layouts, and the message for every kind of bad input."""
import numpy as np
import pytest

from coordfit import engine
from coordfit.engine.errors import InputError

TABLE = [("A", 1.5, 2.0, 3.0), ("B", 4.0, 5.25, -6.0), ("12", 7.0, 8.0, 9.0)]


def write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def check(ps):
    assert ps.names == ("A", "B", "12")
    np.testing.assert_array_equal(ps.coords, [[1.5, 2, 3], [4, 5.25, -6], [7, 8, 9]])


@pytest.mark.parametrize("text", [
    "name,x,y,z\nA,1.5,2,3\nB,4,5.25,-6\n12,7,8,9\n",
    "A,1.5,2,3\nB,4,5.25,-6\n12,7,8,9\n",
    "Point;East;North;Height\nA;1,5;2;3\nB;4;5,25;-6\n12;7;8;9\n",
    "A\t1.5\t2\t3\nB\t4\t5.25\t-6\n12\t7\t8\t9\n",
    "# exported points\nA   1.5 2 3\n\nB 4 5.25   -6\n12 7 8 9\n\n",
    "\ufeffName,X,Y,Z\r\nA,1.5,2,3\r\nB,4,5.25,-6\r\n12,7,8,9\r\n",
])
def test_file_layouts(tmp_path, text):
    check(engine.read_points(write(tmp_path, "p.txt", text)))


def test_rows_as_excel_delivers_them():
    rows = [["Name", "X", "Y", "Z"], ["A", 1.5, 2, 3], ["B", "4", 5.25, -6.0], [12.0, 7, 8, 9],
            [None, None, None, None], ["", "", "", ""]]
    check(engine.PointSet.from_rows(rows))


def test_sigma_and_weight_columns():
    ps = engine.PointSet.from_rows([["name", "x", "y", "z", "sigma"], ["a", 0, 0, 0, 0.5],
                                    ["b", 1, 0, 0, 2]])
    np.testing.assert_allclose(ps.weights, [4.0, 0.25])
    ps = engine.PointSet.from_rows([["name", "x", "y", "z", "weight"], ["a", 0, 0, 0, 3],
                                    ["b", 1, 0, 0, None]])
    np.testing.assert_allclose(ps.weights, [3.0, 1.0])


@pytest.mark.parametrize("rows, message", [
    ([["A", 1, "abc", 3]], "pts.csv, row 1, column Y: 'abc' is not a number"),
    ([["name", "x", "y", "z"], ["A", 1, 2, 3], ["B", 1, None, 3]],
     "pts.csv, row 3, column Y: the coordinate is missing: enter a number"),
    ([["A", 1, 2, float("nan")]], "pts.csv, row 1, column Z: nan is not a finite number: "
                                  "enter the measured value"),
    ([["A", 1, 2, "inf"]], "pts.csv, row 1, column Z: inf is not a finite number: "
                           "enter the measured value"),
    ([["A", 1, 2, 3], ["B", 1, 2, 3], ["A", 4, 5, 6]],
     "pts.csv, row 3, column Name: point name 'A' appears twice (rows 1 and 3): "
     "rename one of them"),
    ([["A", 1, 2, 3], [None, None, None], ["B", 1, 2, 3]],
     "pts.csv, row 2: the row is blank but more points follow: delete the blank row or "
     "move the points below it up"),
    ([[None, 1, 2, 3]], "pts.csv, row 1, column Name: the point has no name: enter a name "
                        "in the first column"),
    ([], "pts.csv: the table holds no points: enter name, x, y, z in each row"),
    ([["name", "x", "y", "z"]], "pts.csv: the table has a header but no points below it"),
    ([["name", "x", "y", "z", "sigma"], ["A", 1, 2, 3, -1]],
     "pts.csv, row 2, column Sigma: the sigma must be positive, got -1"),
    ([["A", 1, True, 3]], "pts.csv, row 1, column Y: True is not a number"),
])
def test_bad_rows(rows, message):
    with pytest.raises(InputError) as err:
        engine.PointSet.from_rows(rows, label="pts.csv")
    assert str(err.value) == message
    assert err.value.exit_code == 2


def test_decimal_comma_with_commas_is_explained(tmp_path):
    p = write(tmp_path, "m.csv", "A,1,5,2,3,4,5\n")
    with pytest.raises(InputError) as err:
        engine.read_points(p)
    assert str(err.value) == (
        "m.csv, row 1: the line has 7 comma-separated fields, expected 4 (name, x, y, z): "
        "if the numbers use decimal commas, separate the fields with semicolons; "
        "name extra columns in a header line")
    p = write(tmp_path, "h.csv", "name,x,y,z,code,sigma\nA,1,5,2,kerb,0.5\n")
    ps = engine.read_points(p)
    assert ps.coords.tolist() == [[1.0, 5.0, 2.0]] and ps.weights.tolist() == [4.0]
    # with tabs (or semicolons, or spaces) between fields a comma is a decimal comma
    p = write(tmp_path, "n.txt", "A\t1,5\t2\t3\n")
    assert engine.read_points(p).coords.tolist() == [[1.5, 2.0, 3.0]]
    # with commas between fields it is not
    p = write(tmp_path, "c.csv", "A,1.5,2,3\nB,1.5,2,x,5\n")
    with pytest.raises(InputError, match=r"c.csv, row 2: the line has 5 comma-separated fields"):
        engine.read_points(p)


def test_file_errors(tmp_path):
    with pytest.raises(InputError, match="file not found: check the path"):
        engine.read_points(tmp_path / "missing.csv")
    p = tmp_path / "x.csv"
    p.write_bytes(b"PK\x03\x04\x00\x00binary")
    with pytest.raises(InputError, match="x.csv: this is not a text file"):
        engine.read_points(p)
    with pytest.raises(InputError, match="book.xlsx: this is a workbook, which this text reader "
                                         "does not read: give it as a workbook in the template "
                                         "format"):
        engine.read_points(tmp_path / "book.xlsx")


def test_line_numbers_count_comments_and_blank_lines(tmp_path):
    p = write(tmp_path, "m.txt", "# header comment\n\nA 1 2 3\nB 1 two 3\n")
    with pytest.raises(InputError, match="m.txt, row 4, column Y: 'two' is not a number"):
        engine.read_points(p)


def test_array_validation():
    with pytest.raises(InputError, match=r"expected an \(n, 3\) coordinate array"):
        engine.PointSet.from_array(np.zeros((3, 2)))
    with pytest.raises(InputError, match="row 2, column X: nan is not a finite number"):
        engine.PointSet.from_array([[0, 0, 0], [np.nan, 0, 0]])


def test_per_axis_sigma_columns():
    ps = engine.PointSet.from_rows([["Name", "X", "Y", "Z", "sigma_x", "sigma_y", "sigma_z"],
                                    ["a", 0, 0, 0, 0.001, 0.002, 0.004]], label="m.csv")
    np.testing.assert_allclose(ps.weights, [[1e6, 2.5e5, 6.25e4]])
    assert ps.from_sigmas
    with pytest.raises(InputError) as err:
        engine.PointSet.from_rows([["Name", "X", "Y", "Z", "sx", "sy", "sz"],
                                   ["a", 0, 0, 0, 0.001, None, 0.002]], label="m.csv")
    assert str(err.value) == ("m.csv, row 2, column sigma_y: the sigma_y is blank, but the "
                              "other sigmas of the point are given: give all three of "
                              "sigma_x, sigma_y, sigma_z, or none")
    with pytest.raises(InputError) as err:
        engine.PointSet.from_rows([["Name", "X", "Y", "Z", "Sigma", "sigma_z"],
                                   ["a", 0, 0, 0, 0.001, 0.002]], label="m.csv")
    assert str(err.value) == ("m.csv, row 1: give either one Sigma per point or all three of "
                              "sigma_x, sigma_y, sigma_z (the header has sigma, sigma_z)")


@pytest.mark.parametrize("text, decimal, value", [
    ("1.5", ".", 1.5), (" -2e3 ", ".", -2000.0), ("1,5", ",", 1.5), ("+.5", ".", 0.5),
    ("12_34.5", ".", None), ("1_0", ",", None), ("\u0661\u0662", ".", None),
    ("\uff11", ".", None), ("0x10", ".", None), ("1,5", ".", None), ("", ".", None),
])
def test_number_text_takes_ascii_numbers_only(text, decimal, value):
    from coordfit.engine.cells import number_text

    assert number_text(text, decimal) == value


def test_number_text_keeps_non_finite_words_for_their_own_message():
    from coordfit.engine.cells import number_text

    assert [number_text(t) for t in ("-inf", "+Infinity")] == [-np.inf, np.inf]
    assert np.isnan(number_text("+nan"))


@pytest.mark.parametrize("title, key", [
    ("Use?", "use"), ("Use (Y/N)", "use"), ("use (yes/no)", "use"), ("Use [mm]", None),
    ("Sigma [mm]", "sigma"), ("Sigma (m)", "sigma"), ("sd [usft]", "sigma"),
    ("Sigma [1 sigma]", None), ("X [m]", "x"), ("Easting (ft)", "x"), ("Name:", "name"),
    ("Weight [mm]", None), ("Sigma_X [um]", "sigma_x"), ("Height [km]", None),
])
def test_header_spellings(title, key):
    from coordfit.engine.table_layout import header_key

    assert header_key(title) == key
