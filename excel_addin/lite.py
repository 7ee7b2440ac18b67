"""The files to paste into xlwings Lite, generated from the package so they never drift.

Examples
--------
>>> files = lite_files()
>>> sorted(files)
['main.py', 'requirements.txt']
>>> "from excel_addin.udfs import" in files["main.py"]
True
"""
from __future__ import annotations

import engine


def lite_files() -> dict:
    """``main.py`` and ``requirements.txt`` for an xlwings Lite workbook."""
    from . import live, udfs

    funcs = [n for n in vars(udfs) if n.startswith("cf_")]
    scripts = [n for n in ("coordfit_run",) if hasattr(live, n)]
    main = (
        f"# coordfit {engine.__version__} for xlwings Lite, written by 'coordfit lite'.\n"
        "# Regenerate it rather than editing it, so it matches the installed package.\n"
        f"from excel_addin.udfs import {', '.join(sorted(funcs))}  # noqa: F401\n"
        f"from excel_addin.live import {', '.join(scripts)}  # noqa: F401\n")
    requirements = f"coordfit=={engine.__version__}\n"
    return {"main.py": main, "requirements.txt": requirements}
