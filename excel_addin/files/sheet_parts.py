"""The package of a workbook: what openpyxl's read-only mode leaves out of a worksheet
(its tables, merged ranges and formulas without a saved value), and the checks made
before anything is parsed.

Read-only mode streams the cell values (fast, one pass) but skips a sheet's
table definitions and merged cells, and shows a formula whose value was never
saved as a blank. All three are read from the package parts: the tables are
their own XML files, named in the sheet's relationships; the merged ranges sit
after the cell data as ``<mergeCell ref="A1:B2"/>``; a formula is an ``<f>``
in a cell without a ``<v>``.

Before a workbook is opened, :func:`check_package` refuses what is not one
(an encrypted workbook, an OpenDocument file, a zip of something else), a
package whose parts declare more than :data:`MAX_UNPACKED_BYTES` bytes
unpacked, or more than :data:`SUSPICIOUS_UNPACKED_BYTES` at over
:data:`MAX_PACKING_RATIO` times their packed size (a few hundred kB of blank
cells can unpack to gigabytes; sheets of numbers pack about ten to one), and
XML with a document type declaration (entities, which no Office part has).

Examples
--------
>>> import tempfile, os
>>> from openpyxl import load_workbook
>>> from coordfit.excel_addin.files.template import build_template
>>> from coordfit.excel_addin.files.safe_write import save_workbook
>>> path = os.path.join(tempfile.mkdtemp(), "t.xlsx")
>>> save_workbook(build_template(example=True), path)
>>> check_package(path)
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
from pathlib import Path
from typing import cast

from openpyxl.packaging.relationship import get_dependents, get_rels_path
from openpyxl.utils.cell import column_index_from_string, range_boundaries
from openpyxl.worksheet.cell_range import CellRange
from openpyxl.worksheet.table import Table
from openpyxl.xml.constants import REL_NS
from openpyxl.xml.functions import fromstring

from ...engine.errors import InputError
from .openpyxl_compat import ReadOnlyWorksheet, part_name

TABLE_RELATION = REL_NS + "/table"  # a sheet's relationship to one of its tables
# What the parts of a workbook may unpack to in all, as for point files: a sheet of 100,000
# points is about 30 MB of XML; more is refused before it is parsed.
MAX_UNPACKED_BYTES = 256 * 2 ** 20
SUSPICIOUS_UNPACKED_BYTES = 32 * 2 ** 20
MAX_PACKING_RATIO = 200
OLE_MAGIC = b"\xd0\xcf\x11\xe0\xa1\xb1\x1a\xe1"  # Compound File: .xls, or an encrypted .xlsx
OPENDOCUMENT = b"application/vnd.oasis.opendocument."
_HEAD_BYTES = 4096  # a document type declaration comes before the root element

# the element may carry a namespace prefix (x:mergeCell) and either quote
MERGE_CELL = re.compile(rb"<(?:\w+:)?mergeCell\s[^>]*?\bref\s*=\s*[\"']([A-Z]+\d+(?::[A-Z]+\d+)?)")
TABLE_REF = re.compile(r"^\$?[A-Z]{1,3}\$?[1-9][0-9]{0,6}:\$?[A-Z]{1,3}\$?[1-9][0-9]{0,6}$")
_CELL = re.compile(rb"<(?:\w+:)?c\b([^>]*?)(?:/>|>(.*?)</(?:\w+:)?c>)", re.S)
_CELL_REF = re.compile(rb"""\br\s*=\s*["']([A-Z]+)([0-9]+)["']""")
_FORMULA = re.compile(rb"<(?:\w+:)?f\b")
_VALUE = re.compile(rb"<(?:\w+:)?v>[^<]")
_DOCTYPE = re.compile(rb"<!\s*(?:DOCTYPE|ENTITY)", re.I)


def check_package(path: Path | str) -> None:
    """Refuse a file that is not an Excel workbook, or one that unpacks too large.

    Raises
    ------
    InputError
        Saying what the file is (encrypted, OpenDocument, another zip) or why it is
        refused.
    """
    path = Path(path)
    label = path.name
    with open(path, "rb") as fh:
        head = fh.read(8)
    if head == OLE_MAGIC:
        if _is_encrypted(path):
            raise InputError("the workbook is protected by a password (encrypted): open it in "
                             "Excel, remove the password (File > Info > Protect Workbook > "
                             "Encrypt with Password) and save it", source=label)
        raise InputError("this is an old-format .xls workbook renamed: open it in Excel and "
                         "save it as .xlsx", source=label)
    if not zipfile.is_zipfile(path):
        raise InputError("cannot open the workbook: it is not a valid .xlsx file (damaged, "
                         "or another format renamed)", source=label)
    try:
        with zipfile.ZipFile(path) as zf:
            infos = zf.infolist()
            names = {i.filename for i in infos}
            if "mimetype" in names and zf.read("mimetype")[:64].startswith(OPENDOCUMENT):
                raise InputError("this is an OpenDocument spreadsheet (.ods) renamed: save it "
                                 "as Excel 2007-365 (.xlsx) in LibreOffice", source=label)
            if "[Content_Types].xml" not in names or not any(
                    n.startswith("xl/workbook") for n in names):
                raise InputError("this zip file is not an Excel workbook (it has no "
                                 "xl/workbook part): give a .xlsx saved by Excel or LibreOffice",
                                 source=label)
            unpacked = sum(i.file_size for i in infos)
            packed = max(1, sum(i.compress_size for i in infos))
            if unpacked > SUSPICIOUS_UNPACKED_BYTES and unpacked > MAX_PACKING_RATIO * packed:
                raise InputError(f"the workbook unpacks to {unpacked / 2 ** 20:.0f} MiB from "
                                 f"{packed / 2 ** 20:.1f} MiB, which only blank cells do: delete "
                                 "the unused rows and columns (a sheet formatted to its last "
                                 "row) and save it again", source=label)
            if unpacked > MAX_UNPACKED_BYTES:
                raise InputError(f"the workbook unpacks to {unpacked / 2 ** 20:.0f} MiB, more "
                                 f"than the {MAX_UNPACKED_BYTES // 2 ** 20} MiB a point workbook "
                                 "needs: delete the unused rows and columns (a sheet formatted "
                                 "to its last row) and save it again", source=label)
            for info in infos:
                if info.filename.endswith((".xml", ".rels", ".vml")):
                    with zf.open(info) as part:
                        if _DOCTYPE.search(part.read(_HEAD_BYTES)):
                            raise InputError(f"the part {info.filename} declares a document "
                                             "type (XML entities), which no workbook saved by "
                                             "Excel has: the file is damaged or crafted; save "
                                             "the points into a new workbook", source=label)
    except (zipfile.BadZipFile, OSError, EOFError, NotImplementedError) as exc:
        raise InputError(f"cannot open the workbook: its zip package is damaged ({exc}): save "
                         "it again as .xlsx", source=label) from None


def _is_encrypted(path: Path) -> bool:
    """An Office file encrypted with a password: a Compound File holding the streams
    EncryptionInfo and EncryptedPackage (their names are stored in UTF-16)."""
    with open(path, "rb") as fh:
        data = fh.read(64 * 2 ** 20)
    return "EncryptedPackage".encode("utf-16-le") in data


class SheetParts:
    """The package of a workbook opened read-only, for the parts read-only mode skips.

    Use as a context manager (it holds the zip file open).
    """

    def __init__(self, path: Path | str):
        self._zip = zipfile.ZipFile(path)
        self._names = set(self._zip.namelist())
        self._label = Path(path).name
        # part name -> its bytes, read once for merged cells and formulas
        self._sheets: dict[str, bytes] = {}

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self._zip.close()

    def tables(self, ws: ReadOnlyWorksheet) -> dict[str, Table]:
        """Table name -> openpyxl Table of the read-only worksheet ``ws``.

        Raises
        ------
        InputError
            A table part that is not valid XML, or whose range is not a range.
        """
        rels_path = get_rels_path(part_name(ws))
        if rels_path not in self._names:
            return {}
        found = {}
        source = f"{self._label}, sheet {ws.title}"
        try:
            targets = [posixpath.normpath(rel.target).lstrip("/") for rel in
                       get_dependents(self._zip, rels_path).find(TABLE_RELATION)]
        except Exception:  # lxml or openpyxl, on a damaged relationships part
            raise InputError(f"the part {rels_path} is damaged: save the workbook again in "
                             "Excel", source=source) from None
        for target in targets:
            if target not in self._names:
                continue
            try:
                # an ElementTree element, as openpyxl's reader passes (the stubs' protocol
                # names members only charts use)
                table = Table.from_tree(fromstring(self._zip.read(target)))  # type: ignore[arg-type]
            except Exception:  # lxml's XMLSyntaxError, or openpyxl's TypeError on a bad tree
                raise InputError(f"the table part {target} is damaged: save the workbook "
                                 "again in Excel", source=source) from None
            assert table is not None  # from_tree makes one (the stubs allow None)
            check_table_ref(table, source)
            found[table.displayName] = table
        return found

    def _sheet(self, ws) -> bytes:
        name = part_name(ws)
        if name not in self._sheets:
            self._sheets[name] = self._zip.read(name)
        return self._sheets[name]

    def merged_ranges(self, ws: ReadOnlyWorksheet) -> list[CellRange]:
        """The merged cell ranges of ``ws`` as CellRange objects."""
        data = self._sheet(ws)
        return [CellRange(ref.decode()) for ref in MERGE_CELL.findall(data)]

    def uncached_formulas(self, ws: ReadOnlyWorksheet) -> set[tuple[int, int]]:
        """The (row, column) of the cells of ``ws`` that hold a formula without a saved
        value (read-only mode shows them as blanks)."""
        data = self._sheet(ws)
        if not _FORMULA.search(data):
            return set()
        found = set()
        for attrs, inner in _CELL.findall(data):
            if inner and _FORMULA.search(inner) and not _VALUE.search(inner):
                ref = _CELL_REF.search(attrs)
                if ref:
                    found.add((int(ref[2]), column_index_from_string(ref[1].decode())))
        return found


def table_bounds(table: Table) -> tuple[int, int, int, int]:
    """(min_col, min_row, max_col, max_row) of ``table``'s range, two cell references (as
    :func:`check_table_ref` holds it, and as openpyxl writes it)."""
    return cast("tuple[int, int, int, int]", range_boundaries(table.ref))


def check_table_ref(table: Table, source: str) -> None:
    """Refuse a table whose range is not two cell references (``A1:F``, say)."""
    if not isinstance(table.ref, str) or not TABLE_REF.match(table.ref):
        raise InputError(f"the table {table.displayName}'s range {table.ref!r} is damaged (it "
                         "must be like A1:F9): resize the table in Excel (Table Design > "
                         "Resize Table) and save it", source=source)
