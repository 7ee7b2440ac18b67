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

from typing import cast

from openpyxl.worksheet.header_footer import HeaderFooterItem
from openpyxl.worksheet.properties import PageSetupProperties
from openpyxl.worksheet.worksheet import Worksheet

from .openpyxl_compat import WriteOnlyWorksheet

PAGE_NUMBER = "page &P of &N"


def print_one_page_wide(ws: Worksheet | WriteOnlyWorksheet, *, landscape: bool, title_row: bool,
                        one_page: bool = False,
                        footer_left: str = "&A", footer_centre: str | None = None) -> None:
    """A4, one page wide (and one page high with ``one_page``), the header row repeated
    on every page with ``title_row``, and the page number at the bottom right."""
    # a streamed sheet gets the same print settings (openpyxl's Worksheet._setup), and the
    # parts below are made with the sheet: the type stubs list neither
    ws = cast(Worksheet, ws)
    page_fit = cast(PageSetupProperties, ws.sheet_properties.pageSetUpPr)
    footer = cast(HeaderFooterItem, ws.oddFooter)
    page_fit.fitToPage = True
    ws.page_setup.fitToWidth = 1
    ws.page_setup.fitToHeight = 1 if one_page else 0
    ws.page_setup.paperSize = Worksheet.PAPERSIZE_A4
    ws.page_setup.orientation = "landscape" if landscape else "portrait"
    if title_row:
        ws.print_title_rows = "1:1"
    footer.left.text = footer_left
    if footer_centre is not None:
        footer.center.text = footer_centre
    footer.right.text = PAGE_NUMBER
