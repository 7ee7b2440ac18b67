"""The process's standard error stream (file descriptor 2) on the null device for a
while: what C libraries and child processes write there stays out of the user's view,
and coordfit's own message says what went wrong.

Examples
--------
>>> with stderr_to_null():
...     pass
>>> with c_library_output_hidden():
...     pass
"""
from __future__ import annotations

import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager


@contextmanager
def stderr_to_null() -> Iterator[None]:
    """Descriptor 2 on the null device while the block runs (a process started
    meanwhile inherits it); what Python wrote before is flushed first."""
    try:
        fd = sys.__stderr__.fileno() if sys.__stderr__ is not None else 2
        saved = os.dup(fd)
    except (OSError, ValueError):  # no real stream to hide (an embedded interpreter)
        yield
        return
    try:
        if sys.stderr is not None:
            sys.stderr.flush()
        with open(os.devnull, "wb") as null:
            os.dup2(null.fileno(), fd)
        yield
    finally:
        os.dup2(saved, fd)
        os.close(saved)


@contextmanager
def c_library_output_hidden() -> Iterator[None]:
    """:func:`stderr_to_null` unless ``COORDFIT_DEBUG`` is set: a developer sees the
    libraries' own lines (libtiff's under PROJ, say)."""
    if os.environ.get("COORDFIT_DEBUG"):
        yield
        return
    with stderr_to_null():
        yield
