"""How a sheet prints, for every workbook coordfit writes (reports and the template).

Examples
--------
>>> from openpyxl import Workbook
>>> ws = Workbook().active
>>> print_one_page_wide(ws, landscape=True, title_row=True)
>>> ws.page_setup.fitToWidth, ws.page_setup.orientation, ws.oddFooter.right.text
(1, 'landscape', 'page &P of &N')
"""
from __future__ import annotations

from openpyxl.worksheet.worksheet import Worksheet

PAGE_NUMBER = "page &P of &N"


def print_one_page_wide(ws, *, landscape: bool, title_row: bool, one_page: bool = False,
                        footer_left: str = "&A", footer_centre: str | None = None) -> None:
    """A4, one page wide (and one page high with ``one_page``), the header row repeated
    on every page with ``title_row``, and the page number at the bottom right."""
    ws.sheet_properties.pageSetUpPr.fitToPage = True
    ws.page_setup.fitToWidth = 1
    ws.page_setup.fitToHeight = 1 if one_page else 0
    ws.page_setup.paperSize = Worksheet.PAPERSIZE_A4
    ws.page_setup.orientation = "landscape" if landscape else "portrait"
    if title_row:
        ws.print_title_rows = "1:1"
    ws.oddFooter.left.text = footer_left
    if footer_centre is not None:
        ws.oddFooter.center.text = footer_centre
    ws.oddFooter.right.text = PAGE_NUMBER
