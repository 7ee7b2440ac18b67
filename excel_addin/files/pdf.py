"""The printed report as PDF, through LibreOffice (``soffice``) when it is installed.

The PDF holds the sheets meant for paper (Summary, Residuals, Charts, and
Matching when it has something to say); the data sheets stay in the workbook.

Examples
--------
>>> soffice_path() is None or soffice_path().endswith(("soffice", "libreoffice", ".exe"))
True
"""
from __future__ import annotations

import shutil
import subprocess
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from ...engine.errors import CoordfitError
from .safe_write import check_output, write_atomically

if TYPE_CHECKING:
    from openpyxl import Workbook

CONVERT_SECONDS = 300


class MissingTool(CoordfitError):
    """A program coordfit needs for this output is not installed (exit code 5)."""

    exit_code = 5


def soffice_path() -> str | None:
    """LibreOffice's command, if it is on the PATH."""
    return shutil.which("soffice") or shutil.which("libreoffice")


def write_pdf(workbook: Workbook, output: Path | str, *, force: bool = False,
              inputs: Sequence[Path | str] = ()) -> Path:
    """Convert ``workbook`` (an unsaved openpyxl Workbook of the sheets to print) to the
    PDF ``output``, written under the output policy.

    Raises
    ------
    MissingTool
        LibreOffice is not installed.
    """
    output = Path(output)
    check_output(output, inputs=inputs, force=force)
    soffice = soffice_path()
    if soffice is None:
        raise MissingTool(f"{output.name}: the PDF needs LibreOffice (soffice), which is not "
                          "installed: install it (e.g. apt install libreoffice-calc), or print "
                          "the report workbook from Excel")
    with tempfile.TemporaryDirectory(prefix="coordfit-pdf-") as tmp:
        folder = Path(tmp)
        book = folder / f"{output.stem}.xlsx"
        workbook.save(book)
        try:
            done = subprocess.run(
                [soffice, f"-env:UserInstallation={(folder / 'profile').as_uri()}",
                 "--headless", "--convert-to", "pdf", "--outdir", str(folder), str(book)],
                capture_output=True, text=True, timeout=CONVERT_SECONDS)
        except subprocess.TimeoutExpired:
            raise MissingTool(f"{output.name}: LibreOffice did not finish the PDF in "
                              f"{CONVERT_SECONDS} s: print the report workbook from Excel") \
                from None
        made = folder / f"{output.stem}.pdf"
        if done.returncode != 0 or not made.exists():
            raise MissingTool(f"{output.name}: LibreOffice could not make the PDF "
                              f"({(done.stderr or done.stdout).strip()[:200]}): print the "
                              "report workbook from Excel")
        write_atomically(output, made.read_bytes(), force=force, inputs=inputs)
    return output
