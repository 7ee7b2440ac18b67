"""Reading point files (CSV or TXT): size limit, encoding, comments, separator.

One layout rule, with or without a header line:

* the separator is a semicolon if most lines have one, else a tab, else a
  comma (when the fields are written ``a,1,2,3`` or ``a, 1, 2, 3``), else
  white space (a name with a space in it is then written in double quotes);
  a first line ``sep=;`` (as Excel writes it) names it; a line without the
  separator is refused, naming the line and the separator;
* with a semicolon, tab or white space between fields, numbers may use a
  decimal comma; with commas between fields, only a decimal point;
* without a header the fields are ``name, x, y, z`` and, except in
  comma-separated files (where a fifth field may be a decimal comma), an
  optional fifth ``sigma`` (on every line, or on none); a header line names
  its columns (also ``use``: Y or N, N making a check point), and no line may
  have more fields than the header, nor fewer than its last column read;
* lines starting with ``#`` before the first header or data line are
  comments (one that reads as a point is named in a note); after it, ``#``
  is part of a point name.

Examples
--------
>>> import tempfile, os
>>> d = tempfile.mkdtemp(); p = os.path.join(d, "pts.txt")
>>> _ = open(p, "w").write("# site 7\\nA;1,5;2;3\\nB;4;5;6\\n")
>>> read_points(p).coords[0]
array([1.5, 2. , 3. ])
"""
from __future__ import annotations

import codecs
import csv
import io
import math
import re
from pathlib import Path

from .cells import number_text
from .errors import InputError
from .points import PointSet, used_points
from .table_layout import column_layout

MAX_FILE_BYTES = 256 * 2 ** 20
WORKBOOK_SUFFIXES = (".xlsx", ".xlsm", ".xls")
# Trimble coordinate-system and calibration files (engine.site.trimble reads them)
CALIBRATION_SUFFIXES = (".dc", ".cal")


def is_calibration_file(path: object) -> bool:
    """Whether ``path`` (a path, or a cell's text) names a Trimble .dc/.cal file.

    >>> is_calibration_file("site.CAL"), is_calibration_file("site.json")
    (True, False)
    """
    return isinstance(path, (str, Path)) and \
        Path(str(path).strip()).suffix.lower() in CALIBRATION_SUFFIXES
_CHUNK = 2 ** 20


def read_points(path: str | Path, notes: list | None = None) -> PointSet:
    """Read a CSV or TXT point file: ``name, x, y, z[, sigma]`` per line; every point
    (a ``use`` column's N included: see :func:`read_point_table`).

    Raises
    ------
    InputError
        A missing, unreadable, binary or too large file, or any bad line
        (with its line number and column).
    """
    return read_point_table(path, notes)[1]


def read_point_table(path: str | Path, notes: list | None = None, *,
                     unit: str | None = None) -> tuple[PointSet, PointSet]:
    """(the points marked for use, every point) of a CSV or TXT point file.

    A ``use`` column (Y or N, by header) marks the points left out of the fit
    (check points). Comment lines that read as points, and titled columns that
    are not read, are added to ``notes``; ``unit`` is the table's unit when a
    setting gives it (checked against units in the titles).

    Examples
    --------
    >>> import tempfile, os
    >>> p = os.path.join(tempfile.mkdtemp(), "pts.csv")
    >>> _ = open(p, "w").write("name,x,y,z,use\\na,0,0,0,Y\\nb,1,0,0,N\\n")
    >>> [ps.names for ps in read_point_table(p)]
    [('a',), ('a', 'b')]
    """
    path = Path(path)
    label = path.name
    if path.suffix.lower() in WORKBOOK_SUFFIXES:
        raise InputError("this is a workbook, which this text reader does not read: give it "
                         "as a workbook in the template format (its Measured and Reference "
                         "tables), or save the points as CSV (name, x, y, z)", source=label)
    text = decode(read_limited(path), label)
    lines = text.splitlines()
    named = _named_separator(lines)
    if named:
        lines[0] = ""  # Excel's "sep=;" line: not a point
    first = next((i for i, ln in enumerate(lines)
                  if ln.strip() and not ln.lstrip().startswith("#")), len(lines))
    _note_commented_points(lines[:first], label, notes)
    content = [ln for ln in lines[first:] if ln.strip()]
    separator = named or detect_separator(content)
    rows: list[list[str]] = [[] for _ in range(first)]
    for number, ln in enumerate(lines[first:], start=first + 1):
        rows.append(split_line(ln, separator, label, number) if ln.strip() else [])
    if first == len(rows):  # nothing but comments and blank lines: refused there
        PointSet.from_rows(rows, label=label, blank_rows="skip")
    columns, start = column_layout(rows[first], label=label, row=first + 1)
    _check_field_counts(rows, first, columns if start else None, separator, label)
    every = PointSet.from_rows(rows, label=label, blank_rows="skip",
                               decimal="." if separator == "comma" else ",",
                               max_fields=4 if separator == "comma" else 5,
                               separator=separator, columns=columns, header=bool(start),
                               unit=unit, notes=notes)
    return used_points(every, rows, columns.get("use") if start else None, label=label), every


_DELIMITERS = {"semicolon": ";", "tab": "\t", "comma": ","}
_SEPARATOR_WORDS = {"semicolon": "semicolon (;)", "tab": "tab", "comma": "comma (,)",
                    "space": "white space"}
MAX_FIELD_CHARS = 10000  # longer than any name or number: not a point file's field
_QUOTED_OR_WORD = re.compile(r'"([^"]*)"|(\S+)')


def split_line(line: str, separator: str, label: str, number: int) -> list[str]:
    """The fields of one line; a line with one field, or a field of more than
    :data:`MAX_FIELD_CHARS` characters, is refused naming the line and the separator.

    Examples
    --------
    >>> split_line('"BM 1" 100.5 200 300', "space", "p.txt", 1)
    ['BM 1', '100.5', '200', '300']
    """
    if separator == "space":
        fields = ([m[1] if m[2] is None else m[2] for m in _QUOTED_OR_WORD.finditer(line)]
                  if '"' in line else line.split())
    else:
        reader = csv.reader(io.StringIO(line), delimiter=_DELIMITERS[separator])
        try:
            fields = next(reader)
        except csv.Error:  # a field over the csv module's limit (131072 characters)
            fields = [line]
    if any(len(f) > MAX_FIELD_CHARS for f in fields):
        raise InputError(f"a field of the line is longer than {MAX_FIELD_CHARS} characters, "
                         "which no point name or number is: check that this is a point file",
                         source=label, row=number)
    if len(fields) == 1:
        shown = line.strip() if len(line.strip()) <= 40 else line.strip()[:37] + "..."
        tried = (f"no {_SEPARATOR_WORDS[separator]}, the separator of the other lines"
                 if separator != "space" else
                 "no semicolon, tab, comma or white space between fields")
        raise InputError(f"the line {shown!r} is one field: it has {tried}: delete the line "
                         "(or start it with # above the points), or separate name, x, y, z "
                         "as on the other lines", source=label, row=number)
    return fields


def _named_separator(lines: list) -> str | None:
    """The separator a first line ``sep=;`` names (Excel's CSV hint), or None."""
    head = lines[0] if lines else ""
    if len(head) != 5 or not head.lower().startswith("sep="):
        return None
    return {";": "semicolon", "\t": "tab", ",": "comma"}.get(head[4])


def _note_commented_points(comments: list, label: str, notes: list | None) -> None:
    """Note the comment lines above the points that would read as a point (``#m1,1,2,3``):
    a point commented out, or a name that starts with ``#``."""
    for number, ln in enumerate(comments, start=1):
        body = ln.strip().lstrip("#").strip()
        if not body:
            continue
        fields = [f for f in re.split(r"[;,\t ]+", body) if f]
        if len(fields) >= 4 and all(number_text(f, ",") is not None for f in fields[1:4]):
            if notes is not None:
                notes.append(f"{label}, row {number}: {ln.strip()[:40]!r} starts with #, so it "
                             "was read as a comment, not as a point: delete the # to use it")


def _check_field_counts(rows: list, first: int, header_columns: dict | None, separator: str,
                        label: str) -> None:
    """Refuse the lines whose fields cannot be placed: a line shorter than the header's
    last column read (a missing field shifts the ones after it), lines of a headerless
    file with and without a fifth field, and a headerless white-space file whose fifth
    field may be a sigma or the rest of a name (``BM 1 100 200 300``)."""
    data = [(n, r) for n, r in enumerate(rows[first:], start=first + 1) if r]
    if header_columns is not None:
        need = max(header_columns.values()) + 1
        data = data[1:]
        short = next(((n, r) for n, r in data if len(r) < need), None)
        if short is not None:
            raise InputError(f"the line has {len(short[1])} fields, but the header names "
                             f"{need} columns: a missing field would shift the ones after it "
                             "(leave a blank field empty between its separators)",
                             source=label, row=short[0])
        return
    def filled(r):  # fields up to the last that holds something ("a;1;2;3;" has 4)
        return len(r) - next((k for k, f in enumerate(reversed(r)) if f.strip()), len(r))

    counts = {min(filled(r), 5) for _, r in data}
    if 5 in counts and (counts - {5}) and separator != "comma":
        n, r = next((n, r) for n, r in data if filled(r) < 5)
        m = next(n for n, r in data if filled(r) >= 5)
        raise InputError(f"the line has {filled(r)} fields where row {m} has 5 (name, x, y, z, "
                         "sigma): give every point a sigma or none, and write a name with a "
                         'space in double quotes ("BM 1"), or add a header line',
                         source=label, row=n)
    if separator == "space" and data and all(len(r) == 5 for _, r in data) and all(
            not _finite_number(r[0]) and re.fullmatch(r"[+-]?[0-9]+", r[1])
            for _, r in data):
        n, r = data[0]
        raise InputError(f"the line {' '.join(r)!r} has 5 fields: is {r[0] + ' ' + r[1]!r} a "
                         f"name with a space, or is {r[4]!r} a sigma? Write the name in double "
                         f'quotes ("{r[0]} {r[1]}"), or add a header line (name x y z sigma)',
                         source=label, row=n)


def _finite_number(text: str) -> bool:
    """Whether ``text`` is a finite number (``INF`` or ``nan`` can only be a name here)."""
    value = number_text(text)
    return value is not None and math.isfinite(value)


def read_limited(path: Path, limit: int | None = None) -> bytes:
    """The bytes of ``path``, refusing binary files and anything over ``limit`` bytes
    (an endless stream such as ``/dev/zero`` included)."""
    limit = MAX_FILE_BYTES if limit is None else limit
    if path.is_dir():
        raise InputError("this is a folder, not a point file", source=str(path))
    try:
        with open(path, "rb") as fh:
            head = fh.read(_CHUNK)
            if b"\x00" in head[:4096] and not head.startswith((codecs.BOM_UTF16_LE,
                                                              codecs.BOM_UTF16_BE)):
                raise InputError("this is not a text file: save the points as CSV "
                                 "(name, x, y, z)", source=path.name)
            parts, size = [head], len(head)
            while size <= limit:
                chunk = fh.read(_CHUNK)
                if not chunk:
                    break
                parts.append(chunk)
                size += len(chunk)
    except FileNotFoundError:
        raise InputError("file not found: check the path", source=str(path)) from None
    except OSError as exc:
        raise InputError(f"cannot read the file ({exc.strerror})", source=str(path)) from None
    if size > limit:
        raise InputError(f"the file is larger than {limit // 2 ** 20} MiB, more than a point "
                         "file holds: check that this is the right file, or split it",
                         source=path.name)
    return b"".join(parts)


def decode(raw: bytes, label: str) -> str:
    """Text of a point file: UTF-8 (with or without BOM), UTF-16 with a BOM (Excel's
    "Unicode Text"), else Windows-1252 / Latin-1."""
    if raw.startswith((codecs.BOM_UTF16_LE, codecs.BOM_UTF16_BE)):
        try:
            text = raw.decode("utf-16")
        except UnicodeDecodeError:
            raise InputError("the file starts as UTF-16 text but is damaged: save it again "
                             "as CSV (UTF-8)", source=label) from None
    else:
        try:
            text = raw.decode("utf-8-sig")
        except UnicodeDecodeError:
            text = raw.decode("latin-1")
    if "\x00" in text:
        raise InputError("this is not a text file: save the points as CSV (name, x, y, z)",
                         source=label)
    return text


def detect_separator(lines: list[str]) -> str:
    """``semicolon``, ``tab``, ``comma`` or ``space``, from the first 50 lines.

    Examples
    --------
    >>> detect_separator(["a,1,2,3"]), detect_separator(["a 1,5 2,5 3"])
    ('comma', 'space')
    """
    sample = lines[:50]
    if not sample:
        return "space"

    def most(char):  # every line, or all but a trailer or remark in a longer file
        having = sum(char in ln for ln in sample)
        return having == len(sample) or (len(sample) >= 3 and having >= len(sample) - 2)

    for sep in ("semicolon", "tab"):
        if most(_DELIMITERS[sep]):
            return sep
    with_comma = [ln for ln in sample if "," in ln]
    if most(",") and any(re.search(r",\s|\s,", ln.strip()) or len(ln.split()) < 4
                         for ln in with_comma):
        return "comma"
    return "space"
