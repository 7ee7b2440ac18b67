"""What openpyxl's read-only mode leaves out of a worksheet: its tables and merged ranges.

Read-only mode streams the cell values (fast, one pass) but skips a sheet's
table definitions and merged cells. Both are small parts of the package:
the tables are their own XML files, named in the sheet's relationships, and
the merged ranges sit after the cell data as ``<mergeCell ref="A1:B2"/>``.

Examples
--------
>>> import tempfile, os
>>> from openpyxl import load_workbook
>>> from excel_addin.template import build_template
>>> from excel_addin.workbook_io import save_workbook
>>> path = os.path.join(tempfile.mkdtemp(), "t.xlsx")
>>> save_workbook(build_template(example=True), path)
>>> wb = load_workbook(path, read_only=True)
>>> with SheetParts(path) as parts:
...     sorted(parts.tables(wb["Measured"])), parts.merged_ranges(wb["Measured"])
(['Measured'], [])
>>> wb.close()
"""
from __future__ import annotations

import posixpath
import re
import zipfile

from openpyxl.packaging.relationship import get_dependents, get_rels_path
from openpyxl.worksheet.cell_range import CellRange
from openpyxl.worksheet.table import Table
from openpyxl.xml.constants import REL_NS
from openpyxl.xml.functions import fromstring

TABLE_RELATION = REL_NS + "/table"  # a sheet's relationship to one of its tables

# the element may carry a namespace prefix (x:mergeCell) and either quote
MERGE_CELL = re.compile(rb"<(?:\w+:)?mergeCell\s[^>]*?\bref\s*=\s*[\"']([A-Z]+\d+(?::[A-Z]+\d+)?)")


class SheetParts:
    """The package of a workbook opened read-only, for the parts read-only mode skips.

    Use as a context manager (it holds the zip file open).
    """

    def __init__(self, path):
        self._zip = zipfile.ZipFile(path)
        self._names = set(self._zip.namelist())

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self._zip.close()

    @staticmethod
    def _path(ws) -> str:
        # read-only worksheets know their part's name (no public accessor)
        return ws._worksheet_path.lstrip("/")

    def tables(self, ws) -> dict:
        """Table name -> openpyxl Table of the read-only worksheet ``ws``."""
        rels_path = get_rels_path(self._path(ws))
        if rels_path not in self._names:
            return {}
        found = {}
        for rel in get_dependents(self._zip, rels_path).find(TABLE_RELATION):
            target = posixpath.normpath(rel.target).lstrip("/")
            if target in self._names:
                table = Table.from_tree(fromstring(self._zip.read(target)))
                found[table.displayName] = table
        return found

    def merged_ranges(self, ws) -> list:
        """The merged cell ranges of ``ws`` as CellRange objects."""
        data = self._zip.read(self._path(ws))
        return [CellRange(ref.decode()) for ref in MERGE_CELL.findall(data)]
