"""Formula injection (:mod:`coordfit.excel_addin.present.escaping`): which text counts as a
formula, how CSV fields and Excel cells keep it as text, and what openpyxl cells get."""
from __future__ import annotations

import pytest
from openpyxl import Workbook

from coordfit.excel_addin.present.escaping import (
    cell_text,
    csv_text,
    excel_text,
    kept_as_text,
    looks_like_formula,
    put,
)

# OWASP's CSV-injection starts: = + - @ tab, carriage return
FORMULAS = ["=1+2", "+A1", "-A1", "@SUM(A1)", "\t=1", "\r=1", "=HYPERLINK(\"http://x\")",
            "-", "+"]
NUMBERS = ["-12.5", "+3", "-1e-3", "-inf", "+nan"]
PLAIN = ["P1", "a=b", "", " =1", "1-2", "x@y"]


@pytest.mark.parametrize("text", FORMULAS)
def test_text_starting_like_a_formula_looks_like_one(text):
    assert looks_like_formula(text) is True
    assert csv_text(text) == "'" + text
    assert excel_text(text) == "'" + text


@pytest.mark.parametrize("text", NUMBERS)
def test_a_signed_number_is_no_formula_in_csv_but_kept_as_text_in_excel(text):
    """A CSV reader reads -12.5 as the number it is; Excel, written to directly, would
    evaluate it, so a cell gets the apostrophe all the same."""
    assert looks_like_formula(text) is False
    assert csv_text(text) == text
    assert excel_text(text) == "'" + text


@pytest.mark.parametrize("text", PLAIN)
def test_plain_text_stays_as_it_is(text):
    assert looks_like_formula(text) is False
    assert csv_text(text) == text
    assert excel_text(text) == text


@pytest.mark.parametrize("value", [5, -2.5, None, True, b"=1"])
def test_values_other_than_text_are_no_formulas_and_pass_unchanged(value):
    assert looks_like_formula(value) is False
    assert excel_text(value) is value
    assert cell_text(value) is value


def test_cell_text_replaces_the_control_characters_a_cell_cannot_hold():
    """Characters 0-8, 11, 12 and 14-31 become U+FFFD; tab, newline and carriage
    return stay."""
    assert cell_text("a\x00b\x08c\x0bd\x0ce\x0ef\x1fg") == ("a\ufffdb\ufffdc\ufffdd\ufffde"
                                                            "\ufffdf\ufffdg")
    assert cell_text("a\tb\nc\rd") == "a\tb\nc\rd"
    assert cell_text("P1") == "P1"


def test_kept_as_text_turns_a_formula_cell_into_text_only():
    ws = Workbook().active
    formula = ws.cell(row=1, column=1, value="=1+2")
    assert formula.data_type == "f"
    assert kept_as_text(formula) is formula
    assert (formula.value, formula.data_type) == ("=1+2", "s")
    number = ws.cell(row=1, column=2, value=3.5)
    assert kept_as_text(number).data_type == "n"
    text = ws.cell(row=1, column=3, value="P1")
    assert kept_as_text(text).data_type == "s"


def test_put_writes_the_value_at_its_row_and_column_as_text():
    ws = Workbook().active
    c = put(ws, 3, 2, "=cmd|' /C calc'!A0")
    assert c is ws["B3"]
    assert (c.row, c.column, c.value, c.data_type) == (3, 2, "=cmd|' /C calc'!A0", "s")
    n = put(ws, 4, 5, 12.25)
    assert n is ws["E4"] and (n.value, n.data_type) == (12.25, "n")


def test_put_replaces_the_characters_a_cell_cannot_hold():
    ws = Workbook().active
    c = put(ws, 1, 1, "P\x01 1")
    assert (c.value, c.data_type) == ("P\ufffd 1", "s")
