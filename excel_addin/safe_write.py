"""The one output policy for every file coordfit writes.

* An output is never one of the inputs, whatever ``force`` says (same resolved
  path, or the same file through a link).
* An existing file is replaced only with ``force``.
* The content is complete in memory first, then written to a temporary file
  beside the target, flushed to disk (``fsync``) and renamed into place: a
  crash or a full disk leaves the old file (or none), never a partial one.
* The file gets the permissions of any new file of the user (the umask), not
  those of a private temporary file.
* Temporary files of earlier runs that were killed are removed on the next
  write to the same target.

Examples
--------
>>> import tempfile, os
>>> path = os.path.join(tempfile.mkdtemp(), "a.txt")
>>> write_text_atomically(path, "x")
>>> open(path).read()
'x'
>>> write_text_atomically(path, "y", inputs=[path])
Traceback (most recent call last):
...
engine.errors.InputError: ...a.txt: the output would overwrite the input file a.txt: ...
"""
from __future__ import annotations

import errno
import io
import os
import secrets
import time
from pathlib import Path

from engine.errors import InputError

TEMP_SUFFIX = ".coordfit-tmp"
STALE_SECONDS = 3600  # where process ids cannot be checked, a temporary this old is stale


def same_file(a, b) -> bool:
    """True when ``a`` and ``b`` name the same file (resolved path or file identity)."""
    pa, pb = Path(a), Path(b)
    try:
        if pa.resolve() == pb.resolve():
            return True
        return pa.exists() and pb.exists() and os.path.samefile(pa, pb)
    except OSError:
        return False


def check_output(path, *, inputs=(), force: bool = False) -> Path:
    """Refuse ``path`` as an output if it is an input, a folder, or exists without ``force``.

    Raises
    ------
    InputError
    """
    path = Path(path)
    for item in inputs:
        if item is not None and same_file(path, item):
            raise InputError(f"the output would overwrite the input file {Path(item).name}: "
                             "choose another output name", source=str(path))
    if path.is_dir():
        raise InputError("this is a folder: give a file name for the output", source=str(path))
    if path.exists() and not force:
        raise InputError("the output file exists already: choose another name or add --force",
                         source=str(path))
    return path


def write_atomically(path, data: bytes, *, force: bool = False, inputs=()) -> None:
    """Write ``data`` to ``path`` under the output policy (see the module).

    Raises
    ------
    InputError
        ``path`` is an input, exists without ``force``, or cannot be written
        (the message says why: folder not writable, disk full, file open in
        another program).
    """
    path = check_output(path, inputs=inputs, force=force)
    folder = path.parent if str(path.parent) else Path(".")
    remove_stale_temporaries(path)
    tmp = folder / f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}{TEMP_SUFFIX}"
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0),
                     0o666)
    except FileNotFoundError:
        raise InputError(f"the folder {folder} does not exist: create it or choose another "
                         "output name", source=str(path)) from None
    except PermissionError:
        raise InputError(f"cannot write in the folder {folder}: permission denied; choose a "
                         "folder you can write to", source=str(path)) from None
    except OSError as exc:
        raise _write_error(exc, path) from None
    try:
        try:
            view = memoryview(data)
            while view:
                view = view[os.write(fd, view):]
            os.fsync(fd)
        finally:
            os.close(fd)
        try:
            os.replace(tmp, path)
        except PermissionError:
            raise InputError(f"cannot replace the file: close {path.name} in Excel (or any "
                             "program that has it open) and run again", source=str(path)) from None
        _fsync_folder(folder)
    except OSError as exc:
        raise _write_error(exc, path) from None
    finally:
        if tmp.exists():
            tmp.unlink()


def write_text_atomically(path, text: str, *, force: bool = False, inputs=()) -> None:
    """Write ``text`` (UTF-8, line endings as given) to ``path`` atomically."""
    write_atomically(path, text.encode("utf-8"), force=force, inputs=inputs)


def save_workbook(wb, path, *, force: bool = False, inputs=()) -> None:
    """Save an openpyxl workbook to ``path`` atomically (built in memory first)."""
    buffer = io.BytesIO()
    wb.save(buffer)
    write_atomically(path, buffer.getvalue(), force=force, inputs=inputs)


def remove_stale_temporaries(path) -> list[Path]:
    """Delete temporaries of ``path`` left by writers that no longer run; returns them."""
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    removed = []
    try:
        candidates = list(folder.glob(f".{_glob_escape(path.name)}.*{TEMP_SUFFIX}"))
    except OSError:
        return removed
    for tmp in candidates:
        if _is_stale(tmp, path.name):
            try:
                tmp.unlink()
                removed.append(tmp)
            except OSError:
                pass
    return removed


def _is_stale(tmp: Path, name: str) -> bool:
    middle = tmp.name[len(name) + 2: -len(TEMP_SUFFIX)]
    pid_text = middle.split(".")[0]
    if os.name == "posix" and pid_text.isdigit():
        try:
            os.kill(int(pid_text), 0)
        except ProcessLookupError:
            return True
        except OSError:
            return False
        return False
    try:
        return time.time() - tmp.stat().st_mtime > STALE_SECONDS
    except OSError:
        return False


def _glob_escape(name: str) -> str:
    return "".join(f"[{c}]" if c in "*?[]" else c for c in name)


def _fsync_folder(folder: Path) -> None:
    """Make the rename durable (POSIX; Windows has no directory handles for this)."""
    if os.name != "posix":
        return
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _write_error(exc: OSError, path: Path) -> InputError:
    if exc.errno in (errno.ENOSPC, getattr(errno, "EDQUOT", -1)):
        return InputError("the disk is full: free some space (or choose another folder) and "
                          "run again; nothing was written", source=str(path))
    if isinstance(exc, PermissionError):
        return InputError(f"cannot write in the folder {path.parent}: permission denied; "
                          "choose a folder you can write to", source=str(path))
    return InputError(f"cannot write the file ({exc.strerror or exc})", source=str(path))
