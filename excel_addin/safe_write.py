"""Writing output files safely: refuse to replace unless asked, never half-written.

The content goes to a temporary file in the target's folder, which is then
renamed into place, so a crash leaves the old file (or none) and no partial
one; a file locked by another program (Excel) gives a message saying so.

Examples
--------
>>> import tempfile, os
>>> path = os.path.join(tempfile.mkdtemp(), "a.txt")
>>> write_atomically(path, lambda tmp: open(tmp, "w").write("x"))
>>> open(path).read()
'x'
"""
from __future__ import annotations

import os
import tempfile
from pathlib import Path

from engine.errors import InputError


def write_atomically(path, write, *, force: bool = False) -> None:
    """Call ``write(temporary_path)``, then move the result to ``path``.

    Raises
    ------
    InputError
        ``path`` exists and ``force`` is not set, or it cannot be written.
    """
    path = Path(path)
    if path.exists() and not force:
        raise InputError("the output file exists already: choose another name or add --force",
                         source=str(path))
    tmp = None
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=path.suffix,
                                   dir=path.parent if str(path.parent) else ".")
        os.close(fd)
        write(tmp)
        os.replace(tmp, path)
        tmp = None
    except PermissionError:
        raise InputError(f"cannot write the file: close {path.name} in Excel (or any program "
                         "that has it open) and run again", source=str(path)) from None
    except OSError as exc:
        raise InputError(f"cannot write the file ({exc.strerror})", source=str(path)) from None
    finally:
        if tmp is not None and os.path.exists(tmp):
            os.unlink(tmp)


def write_text_atomically(path, text: str, *, force: bool = False) -> None:
    """Write ``text`` (UTF-8, line endings as given) to ``path`` atomically."""
    def write(tmp):
        with open(tmp, "w", encoding="utf-8", newline="") as fh:
            fh.write(text)

    write_atomically(path, write, force=force)
