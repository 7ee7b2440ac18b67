"""Raw range values of every xlwings engine read as the value converter read them."""
import numpy as np
import pytest

from coordfit.excel_addin.frontends.range_values import COM_ERRORS, excel_cells
from coordfit.excel_addin.tables import clean_cells, read_table


def test_office_js_blanks_errors_and_data_types():
    raw = [["Name", "X", "Y", "Z"],
           ["a", 1.5, 2, {"type": "FormattedNumber", "basicValue": 3.25, "numberFormat": "0.00"}],
           ["b", "", None, {"type": "Error", "basicValue": "#N/A", "errorType": "NotAvailable"}]]
    assert excel_cells(raw) == [["Name", "X", "Y", "Z"], ["a", 1.5, 2, 3.25],
                                ["b", None, None, "#N/A"]]


def test_windows_error_integers_become_their_text_and_numbers_stay():
    raw = (("p1", 10.0, -2146826246, 1.0), ("p2", 2.0, 3.0, True))
    assert excel_cells(raw) == [["p1", 10.0, "#N/A", 1.0], ["p2", 2.0, 3.0, True]]
    assert excel_cells((("p3", 1.0, 2.0, 3.0),)) == [("p3", 1.0, 2.0, 3.0)]  # kept as it came
    # an integer that is no error code, and a float equal to one, are numbers
    assert excel_cells([[-2146826245, float(-2146826246)]]) == [[-2146826245, -2146826246.0]]
    assert set(COM_ERRORS.values()) == {"#DIV/0!", "#N/A", "#NAME?", "#NULL!", "#NUM!",
                                        "#REF!", "#VALUE!"}


@pytest.mark.parametrize("raw, cells", [(None, []), (4.0, [[4.0]]), ("", [[None]]),
                                        (["a", 1.0, ""], [["a", 1.0, None]])])
def test_a_cell_or_a_row_becomes_a_table(raw, cells):
    assert excel_cells(raw) == cells


def test_a_named_error_cell_is_reported_as_the_value_converter_reported_it():
    raw = [["Name", "X", "Y", "Z"], ["a", 0.0, 0.0, 0.0], ["b", 1.0, -2146826246, 0.0],
           ["c", 0.0, 1.0, 0.0]]
    with pytest.raises(Exception, match="#N/A") as raw_error:
        read_table(excel_cells(raw), source="measured range")
    converted = np.array([["Name", "X", "Y", "Z"], ["a", 0.0, 0.0, 0.0], ["b", 1.0, "#N/A", 0.0],
                          ["c", 0.0, 1.0, 0.0]], dtype=object)
    with pytest.raises(Exception, match="#N/A") as converted_error:
        read_table(clean_cells(converted), source="measured range")
    assert str(raw_error.value) == str(converted_error.value)


def test_raw_and_converted_ranges_give_the_same_points():
    rows = [["Name", "X", "Y", "Z", "Use", "Sigma"]] + [
        [f"p{k}", float(k), 2.0 * k, k % 2, "" if k % 3 else "N", 0.002] for k in range(6)]
    raw_used, raw_all = read_table(excel_cells(rows))
    as_numpy = np.array([[np.nan if v == "" else v for v in r] for r in rows], dtype=object)
    np_used, np_all = read_table(clean_cells(as_numpy))
    assert raw_used.names == np_used.names == ("p1", "p2", "p4", "p5")
    assert raw_all.names == np_all.names
    np.testing.assert_array_equal(raw_all.coords, np_all.coords)
    np.testing.assert_array_equal(raw_all.weights, np_all.weights)
