"""Reading point files (CSV or TXT): size limit, encoding, comments, separator.

One layout rule, with or without a header line:

* the separator is a semicolon if every line has one, else a tab, else a
  comma (when the fields are written ``a,1,2,3`` or ``a, 1, 2, 3``), else
  white space;
* with a semicolon, tab or white space between fields, numbers may use a
  decimal comma; with commas between fields, only a decimal point;
* without a header the fields are ``name, x, y, z`` and, except in
  comma-separated files (where a fifth field may be a decimal comma), an
  optional fifth ``sigma``; a header line names its columns, and no line may
  have more fields than the header;
* lines starting with ``#`` before the first header or data line are
  comments; after it, ``#`` is part of a point name.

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
import re
from pathlib import Path

from .errors import InputError
from .points import PointSet

MAX_FILE_BYTES = 256 * 2 ** 20
WORKBOOK_SUFFIXES = (".xlsx", ".xlsm", ".xls")
_CHUNK = 2 ** 20


def read_points(path: str | Path) -> PointSet:
    """Read a CSV or TXT point file: ``name, x, y, z[, sigma]`` per line.

    Raises
    ------
    InputError
        A missing, unreadable, binary or too large file, or any bad line
        (with its line number and column).
    """
    path = Path(path)
    label = path.name
    if path.suffix.lower() in WORKBOOK_SUFFIXES:
        raise InputError("this is a workbook, which this text reader does not read: give it "
                         "to 'coordfit fit' or 'coordfit report' (template format), or save the "
                         "points as CSV (name, x, y, z)", source=label)
    text = decode(read_limited(path), label)
    lines = text.splitlines()
    first = next((i for i, ln in enumerate(lines)
                  if ln.strip() and not ln.lstrip().startswith("#")), len(lines))
    content = [ln for ln in lines[first:] if ln.strip()]
    separator = detect_separator(content)
    rows = [[] for _ in range(first)]
    for ln in lines[first:]:
        if not ln.strip():
            rows.append([])
        elif separator == "space":
            rows.append(ln.split())
        else:
            rows.append(next(csv.reader(io.StringIO(ln), delimiter=_DELIMITERS[separator])))
    return PointSet.from_rows(rows, label=label, blank_rows="skip",
                              decimal="." if separator == "comma" else ",",
                              max_fields=4 if separator == "comma" else 5,
                              separator=separator)


_DELIMITERS = {"semicolon": ";", "tab": "\t", "comma": ","}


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
    for sep in ("semicolon", "tab"):
        if all(_DELIMITERS[sep] in ln for ln in sample):
            return sep
    if all("," in ln for ln in sample) and any(
            re.search(r",\s|\s,", ln.strip()) or len(ln.split()) < 4 for ln in sample):
        return "comma"
    return "space"
