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
* An output is a regular file or absent: a device, a FIFO or a socket is never
  replaced. A symbolic link is written through: its target gets the new
  content by the same atomic rule, and the link stays.
* Files that belong together (a summary's workbook and CSV) are written all
  or none: every temporary is complete before the first is renamed.
* Every failure of the operating system on an output (a full disk, a name too
  long, a folder that is a file, a read-only place, a file size limit) becomes
  one :class:`InputError` naming the path.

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
coordfit.engine.errors.InputError: ...a.txt: the output would overwrite the input file a.txt: ...
"""
from __future__ import annotations

import errno
import gc
import io
import os
import re
import secrets
import stat
import sys
import time
import traceback
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING

from ...engine.errors import InputError

if TYPE_CHECKING:
    from openpyxl import Workbook

TEMP_SUFFIX = ".coordfit-tmp"
STALE_SECONDS = 3600  # where process ids cannot be checked, a temporary this old is stale


def same_file(a: Path | str, b: Path | str) -> bool:
    """True when ``a`` and ``b`` name the same file (resolved path or file identity)."""
    pa, pb = Path(a), Path(b)
    try:
        if pa.resolve() == pb.resolve():
            return True
        return pa.exists() and pb.exists() and os.path.samefile(pa, pb)
    except OSError:
        return False


def check_output(path: Path | str, *, inputs: Sequence[Path | str] = (), force: bool = False
                 ) -> Path:
    """Refuse ``path`` as an output if it is an input, a folder, a device or FIFO, or
    exists without ``force``.

    Raises
    ------
    InputError
    """
    path = Path(path)
    for item in inputs:
        if item is not None and same_file(path, item):
            raise InputError(f"the output would overwrite the input file {Path(item).name}: "
                             "choose another output name", source=str(path))
    try:
        info = path.stat()  # through a link: its target is what would be written
    except FileNotFoundError:
        return path
    except OSError as exc:
        raise output_error(exc, path) from None
    if stat.S_ISDIR(info.st_mode):
        raise InputError("this is a folder: give a file name for the output", source=str(path))
    if not stat.S_ISREG(info.st_mode):
        raise InputError("this is not a regular file (a device, a FIFO or a socket): coordfit "
                         "writes only regular files; choose another output name",
                         source=str(path))
    if not force:
        raise InputError("the output file exists already: choose another name or add --force",
                         source=str(path))
    return path


def make_folder(path: Path | str) -> Path:
    """Create the output folder ``path`` (and its parents) if needed.

    Raises
    ------
    InputError
        Naming the folder and why it cannot be made (a part of it is a file, the
        place is read-only, a name is too long).

    Examples
    --------
    >>> import tempfile, os
    >>> make_folder(os.path.join(tempfile.mkdtemp(), "a", "b")).is_dir()
    True
    """
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise output_error(exc, path, folder=True) from None
    return path


@contextmanager
def writing_to(path: Path | str) -> Iterator[None]:
    """Turn the operating system's errors while an output is built (openpyxl streams
    sheets through temporary files) into an :class:`InputError` naming ``path``."""
    try:
        yield
    except OSError as exc:
        _release_quietly(exc)
        raise output_error(exc, Path(path)) from None
    except Exception as exc:
        code = _serialisation_errno(exc)
        if code is None:
            raise
        _release_quietly(exc)
        raise output_error(OSError(code, os.strerror(code)), Path(path)) from None


def _release_quietly(exc: BaseException) -> None:
    """Free the half-written streams a failed save left in its frames now, without the
    "Exception ignored" lines their own failing close would print at exit."""
    hook = sys.unraisablehook
    sys.unraisablehook = lambda unraisable: None
    try:
        traceback.clear_frames(exc.__traceback__)
        gc.collect()
    finally:
        sys.unraisablehook = hook


def write_atomically(path: Path | str, data: bytes, *, force: bool = False,
                     inputs: Sequence[Path | str] = ()) -> None:
    """Write ``data`` to ``path`` under the output policy (see the module).

    Raises
    ------
    InputError
        ``path`` is an input, exists without ``force``, or cannot be written
        (the message says why: folder not writable, disk full, file open in
        another program).
    """
    write_all_atomically({path: data}, force=force, inputs=inputs)


def write_all_atomically(files: Mapping[Path | str, bytes], *, force: bool = False,
                         inputs: Sequence[Path | str] = ()) -> None:
    """Write every ``path -> data`` of ``files`` under the output policy, all or none:
    should one temporary fail (a full disk), no file is replaced.

    Raises
    ------
    InputError
    """
    planned = [(_real_target(check_output(path, inputs=inputs, force=force)), data)
               for path, data in files.items()]
    written = []
    try:
        for target, data in planned:
            written.append((_write_temporary(target, data), target))
        for tmp, target in written:
            try:
                os.replace(tmp, target)
            except PermissionError:
                raise InputError(f"cannot replace the file: close {target.name} in Excel (or "
                                 "any program that has it open) and run again",
                                 source=str(target)) from None
            except OSError as exc:
                raise output_error(exc, target) from None
            _fsync_folder(_folder(target))
    finally:
        for tmp, _ in written:
            if tmp.exists():
                tmp.unlink()


def _real_target(path: Path) -> Path:
    """The file a link points to (the link stays a link); ``path`` itself otherwise."""
    return Path(os.path.realpath(path)) if path.is_symlink() else path


def _folder(path: Path) -> Path:
    return path.parent if str(path.parent) else Path(".")


def _write_temporary(path: Path, data: bytes) -> Path:
    """``data`` in a complete, flushed temporary beside ``path``; returns its path."""
    folder = _folder(path)
    remove_stale_temporaries(path)
    tmp = folder / f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}{TEMP_SUFFIX}"
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0),
                     0o666)
    except FileNotFoundError:
        if folder.is_dir():  # /proc and the like
            raise InputError(f"the folder {folder} does not take new files: choose another "
                             "folder", source=str(path)) from None
        raise InputError(f"the folder {folder} does not exist: create it or choose another "
                         "output name", source=str(path)) from None
    except PermissionError:
        raise InputError(f"cannot write in the folder {folder}: permission denied; choose a "
                         "folder you can write to", source=str(path)) from None
    except OSError as exc:
        raise output_error(exc, path) from None
    try:
        try:
            view = memoryview(data)
            while view:
                view = view[os.write(fd, view):]
            os.fsync(fd)
        finally:
            os.close(fd)
    except OSError as exc:
        tmp.unlink()
        raise output_error(exc, path) from None
    return tmp


def write_text_atomically(path: Path | str, text: str, *, force: bool = False,
                          inputs: Sequence[Path | str] = ()) -> None:
    """Write ``text`` (UTF-8, line endings as given) to ``path`` atomically."""
    write_atomically(path, text.encode("utf-8"), force=force, inputs=inputs)


def workbook_bytes(wb: Workbook, path: Path | str) -> bytes:
    """The saved bytes of an openpyxl workbook meant for ``path`` (errors name it)."""
    buffer = io.BytesIO()
    with writing_to(path):
        wb.save(buffer)
    return buffer.getvalue()


def save_workbook(wb: Workbook, path: Path | str, *, force: bool = False,
                  inputs: Sequence[Path | str] = ()) -> None:
    """Save an openpyxl workbook to ``path`` atomically (built in memory first)."""
    check_output(path, inputs=inputs, force=force)
    write_atomically(path, workbook_bytes(wb, path), force=force, inputs=inputs)


def remove_stale_temporaries(path: Path | str) -> list[Path]:
    """Delete temporaries of ``path`` left by writers that no longer run; returns them."""
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    removed: list[Path] = []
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


def output_error(exc: OSError, path: Path, *, folder: bool = False) -> InputError:
    """One message for an operating-system error on the output ``path``.

    Examples
    --------
    >>> err = output_error(OSError(errno.ENAMETOOLONG, "File name too long"), Path("a/b"))
    >>> err.source, err.reason.split(":")[0]
    ('a/b', 'a name in this path is longer than the file system allows (255 characters)')
    """
    code = exc.errno
    what = "folder" if folder else "file"
    if code in (errno.ENOSPC, getattr(errno, "EDQUOT", -1)):
        return InputError("the disk is full: free some space (or choose another folder) and "
                          "run again; nothing was written", source=str(path))
    if code == errno.ENAMETOOLONG:
        return InputError("a name in this path is longer than the file system allows (255 "
                          "characters): choose a shorter name", source=str(path))
    if code == errno.EFBIG:
        return InputError(f"the {what} would pass the file size limit of this system or "
                          "process (ulimit -f): raise the limit or choose another place; "
                          "nothing was written", source=str(path))
    if code == errno.EROFS:
        return InputError(f"this place is read-only: cannot write the {what} here; choose a "
                          "folder you can write to", source=str(path))
    if code in (errno.ENOTDIR, errno.EEXIST) and folder:
        return InputError("a part of this path is a file, not a folder: choose another "
                          "output folder", source=str(path))
    if code == errno.ENOTDIR:
        return InputError("a part of this path is a file, not a folder: choose another "
                          "output name", source=str(path))
    if isinstance(exc, PermissionError):
        where = path if folder else path.parent
        return InputError(f"cannot write in the folder {where}: permission denied; "
                          "choose a folder you can write to", source=str(path))
    if code == errno.ENOENT and folder:
        return InputError("this folder cannot be made here (the place does not take new "
                          "folders): choose another output folder", source=str(path))
    return InputError(f"cannot write the {what} ({exc.strerror or exc})", source=str(path))


def _serialisation_errno(exc: Exception) -> int | None:
    """The errno of lxml's ``SerialisationError('IO_EFBIG')`` and the like, else None."""
    if type(exc).__name__ != "SerialisationError":
        return None
    match = re.search(r"IO_(E[A-Z0-9]+)", str(exc))
    return getattr(errno, match.group(1), None) if match else None
