"""Build templates/coordfit_template.xlsx (run from the repository root).

The workbook is made by :func:`coordfit.excel_addin.files.template.build_template`; a test
checks that this script reproduces the committed file.

Usage: ``python templates/build_template.py [OUTPUT]``
"""
import sys
from pathlib import Path

from coordfit.excel_addin.files.safe_write import save_workbook
from coordfit.excel_addin.files.template import build_template

TEMPLATE = Path(__file__).resolve().parent / "coordfit_template.xlsx"

if __name__ == "__main__":
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else TEMPLATE
    save_workbook(build_template(), out, force=True)
    print(f"wrote {out}")
