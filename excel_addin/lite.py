"""The files to paste into xlwings Lite, generated from the package so they never drift.

coordfit is not on a package index, so ``requirements.txt`` names the wheel the
user builds (``pip wheel . --no-deps -w dist``) and puts where the workbook can
fetch it: a URL (xlwings Lite installs wheels from URLs with micropip).

Examples
--------
>>> files = lite_files("https://example.org/coordfit-0.1.0-py3-none-any.whl")
>>> sorted(files)
['main.py', 'requirements.txt']
>>> "from excel_addin.udfs import" in files["main.py"]
True
>>> files["requirements.txt"]
'https://example.org/coordfit-0.1.0-py3-none-any.whl\\n'
"""
from __future__ import annotations

import engine
from engine.errors import InputError

NO_WHEEL = ("coordfit is not on a package index, so xlwings Lite cannot install it by name: "
            "build the wheel (pip wheel . --no-deps -w dist), put it where the workbook can "
            "fetch it (a web server, a GitHub release), and give its URL with --wheel URL")


def lite_files(wheel: str | None) -> dict:
    """``main.py`` and ``requirements.txt`` for an xlwings Lite workbook, installing
    coordfit from ``wheel`` (the URL of a built wheel).

    Raises
    ------
    InputError
        No wheel, or one that is not a ``.whl`` file.
    """
    from . import live, udfs

    if not wheel or not str(wheel).strip():
        raise InputError(NO_WHEEL)
    wheel = str(wheel).strip()
    if not wheel.split("?")[0].endswith(".whl") or any(c.isspace() for c in wheel):
        raise InputError(f"{wheel!r} is not a wheel: give the URL of a coordfit-*.whl file")
    funcs = [n for n in vars(udfs) if n.startswith("cf_")]
    scripts = [n for n in ("coordfit_run",) if hasattr(live, n)]
    main = (
        f"# coordfit {engine.__version__} for xlwings Lite, written by 'coordfit lite'.\n"
        "# Regenerate it rather than editing it, so it matches the installed package.\n"
        f"from excel_addin.udfs import {', '.join(sorted(funcs))}  # noqa: F401\n"
        f"from excel_addin.live import {', '.join(scripts)}  # noqa: F401\n")
    return {"main.py": main, "requirements.txt": wheel + "\n"}
