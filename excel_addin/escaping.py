"""Text that another program must not run: formula injection in workbooks and CSV files.

A cell or CSV field whose text starts with ``=`` (also ``+``, ``-``, ``@``, a
tab or a carriage return, OWASP's CSV-injection rule) would become a live
formula in Excel. coordfit never writes a formula the user did not type:
workbook cells get the text type, CSV fields a leading apostrophe.

Examples
--------
>>> csv_text("=HYPERLINK(\\"http://x\\")"), csv_text("-12.5"), csv_text("P1")
('\\'=HYPERLINK("http://x")', '-12.5', 'P1')
"""
from __future__ import annotations

FORMULA_STARTS = ("=", "+", "-", "@", "\t", "\r")


def looks_like_formula(text) -> bool:
    """True for text Excel or a CSV reader would take as a formula (a plain number is not)."""
    if not isinstance(text, str) or not text.startswith(FORMULA_STARTS):
        return False
    try:
        float(text)
        return False
    except ValueError:
        return True


def csv_text(text: str) -> str:
    """``text`` made safe for a CSV field (a leading apostrophe when it looks like a formula)."""
    return "'" + text if looks_like_formula(text) else text


def excel_text(text: str) -> str:
    """``text`` for a cell written through Excel itself (xlwings): a leading apostrophe makes
    Excel keep it as text."""
    return "'" + text if isinstance(text, str) and text.startswith(FORMULA_STARTS) else text
