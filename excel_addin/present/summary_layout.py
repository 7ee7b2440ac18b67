"""What a batch's summary looks like: one row per input, laid out as a report sheet.

The summary workbook is drawn by the report's own writer
(:func:`coordfit.excel_addin.files.report.render`) from the :class:`SummarySheet`
built here, so it gets the report's bold header row, fitted widths, print titles, and
the job header and footer on every printed page; each report's cell links to the
report. ``summary.csv`` has the same columns.

Examples
--------
>>> sheet = summary_layout([{"input": "job.xlsx", "status": "ok", "rms": 0.0123,
...                          "report": "out/job_report.xlsx"}], {}, n_inputs=1,
...                        folder="out")
>>> sheet.rows[0][:4], sheet.rows[1][5], sheet.header_rows, sheet.freeze
(['input', 'status', 'exit_code', 'verdict'], 0.0123, (1,), 'A2')
>>> sheet.links
{(2, 9): 'job_report.xlsx'}
"""
from __future__ import annotations

import datetime
import os
import signal
from dataclasses import dataclass, field
from pathlib import Path, PurePath
from typing import TYPE_CHECKING, cast

import numpy as np
from openpyxl.utils import get_column_letter

from .layout import page_header
from .sheet import SheetLayout

if TYPE_CHECKING:
    from ...engine.result import FitResult
    from ...engine.site.result import SiteResult
    from ..batch_job import Job

# the first ten columns keep the places they have always had (scripts read them by
# position); the columns added later follow
SUMMARY_COLUMNS = ("input", "status", "exit_code", "verdict", "n_common", "rms", "max_ds",
                   "max_ds_point", "report", "message", "model", "n_check", "outliers",
                   "warnings", "reason", "rms_dh", "rms_dv", "max_dh", "max_dv")
LENGTH_FORMAT = "0.0000"  # lengths (rms, max dS, dH and dV), in the units of each input
LENGTH_COLUMNS = ("rms", "max_ds", "rms_dh", "rms_dv", "max_dh", "max_dv")
TEXT_WIDTHS = {"input": 30, "report": 30, "message": 48, "warnings": 48, "outliers": 20,
               "reason": 40}
# a header's width per character, and beside it: the bold header font names no face,
# and LibreOffice prints it in a wide serif (DejaVu Serif Bold)
HEADER_CHAR, HEADER_MARGIN = 1.4, 2
# what Excel escapes in a link to a file (and # would start a place in the file)
LINK_ESCAPES = {c: f"%{ord(c):02X}" for c in '% "<>[]^`{}#'}


@dataclass
class SummarySheet(SheetLayout):
    """The summary's sheet: a :class:`SheetLayout` whose cells may link to files.

    It prints one page wide and on as many pages as its rows need, however few.
    """

    links: dict = field(default_factory=dict)  # (row, column) -> target (file_link)


def summary_layout(rows: list, settings: dict, *, n_inputs: int,
                   now: datetime.datetime | None = None,
                   folder: str | os.PathLike[str] = ".") -> SummarySheet:
    """The Summary sheet of a batch: a header row, then one row per input in order.

    Parameters
    ----------
    rows : list of dict
        The batch's summary rows (keys :data:`SUMMARY_COLUMNS`).
    settings : dict
        The batch's settings: their job fields (project, operator, ...) head every
        printed page, as in a report.
    n_inputs : int
        Shown in the page header beside the job.
    now : datetime, optional
        The date in the page header (today by default).
    folder : path, default the current folder
        The summary's folder: each row's report is linked relative to it.

    Returns
    -------
    SummarySheet
        Every column at least as wide as its header, the lengths in
        :data:`LENGTH_FORMAT`, and a link in the report cell of each row with a report.
    """
    column = {name: k for k, name in enumerate(SUMMARY_COLUMNS, start=1)}
    last = get_column_letter(len(SUMMARY_COLUMNS))
    return SummarySheet(
        title="Summary",
        rows=[list(SUMMARY_COLUMNS)] + [[row.get(name) for name in SUMMARY_COLUMNS]
                                        for row in rows],
        header_rows=(1,),
        formats={column[name]: LENGTH_FORMAT for name in LENGTH_COLUMNS},
        widths={column[name]: TEXT_WIDTHS.get(name, header_width(name))
                for name in SUMMARY_COLUMNS},
        freeze="A2",
        # the table alone: a long warning running on past the last column would
        # otherwise shrink the whole page to fit it in
        print_area=f"A1:{last}{len(rows) + 1}",
        page_header=page_header(settings, f"batch of {n_inputs} inputs", now),
        links={(r, column["report"]): file_link(row["report"], folder)
               for r, row in enumerate(rows, start=2) if row.get("report")},
    )


def header_width(header: str) -> float:
    """The width of a column that prints ``header`` whole (in characters of the sheet's
    font); the values widen it further where they need (their numbers in their format).

    Examples
    --------
    >>> header_width("n_common"), header_width("max_ds_point")
    (13.2, 18.8)
    """
    return round(len(header) * HEADER_CHAR + HEADER_MARGIN, 1)


def file_link(path: str | os.PathLike[str], folder: str | os.PathLike[str]) -> str:
    """The hyperlink target of the file ``path`` in a workbook saved in ``folder``.

    Relative to ``folder`` (with ``../`` where ``path`` is not below it), separated by
    ``/`` and escaped as Excel escapes a link to a file; an absolute ``file:`` link
    where no relative path leads (another drive).

    Examples
    --------
    >>> file_link("out/job_report.xlsx", "out")
    'job_report.xlsx'
    >>> file_link("reports/site #2 [a]_report.xlsx", "out/summaries")
    '../../reports/site%20%232%20%5Ba%5D_report.xlsx'
    """
    target = os.path.abspath(path)
    try:
        relative = PurePath(os.path.relpath(target, os.path.abspath(folder))).as_posix()
    except ValueError:  # Windows: a report on another drive than the summary
        return Path(target).as_uri()
    return _escaped(relative)


def _escaped(link: str) -> str:
    return "".join(LINK_ESCAPES.get(c, c) for c in link)


def fit_columns(result: FitResult) -> dict:
    """The summary's columns that come from one input's fit: model, check points,
    outliers (their names), warnings, and the RMS and largest of dH and dV
    (:func:`dh_dv_columns`)."""
    flagged = [name for name, out in zip(result.target_names, result.outliers) if out]
    return {"model": result.model, "n_check": len(result.check),
            "outliers": ", ".join(flagged), "warnings": "; ".join(result.warnings),
            **dh_dv_columns(result)}


def dh_dv_columns(result: FitResult) -> dict:
    """``rms_dh``, ``rms_dv``, ``max_dh`` and ``max_dv`` of a fit's used points.

    dH is the horizontal residual ``hypot(dX, dY)`` (a site calibration's from its
    horizontal adjustment; ``rms_dh`` is the result's ``rms_axes["h"]``), dV the
    vertical one: the residuals of a site calibration's vertical adjustment, dZ of a 3D
    model. With no vertical (helmert2d, a site with ``vertical = none``) ``rms_dv`` and
    ``max_dv`` are None, as are all four without points.
    """
    dv: np.ndarray | None
    if result.model == "site":
        vertical = cast("SiteResult", result).vertical_fit
        dv = None if vertical is None else np.asarray(vertical.residuals, dtype=float)
    else:
        dv = result.dv if result.spec.dims == 3 else None
    dh = np.asarray(result.dh, dtype=float)
    return {"rms_dh": _rms(dh), "max_dh": _largest(dh),
            "rms_dv": None if dv is None else _rms(dv),
            "max_dv": None if dv is None else _largest(dv)}


def _rms(values: np.ndarray) -> float | None:
    return float(np.sqrt(np.mean(values ** 2))) if len(values) else None


def _largest(values: np.ndarray) -> float | None:
    return float(np.max(np.abs(values))) if len(values) else None


def blank_row(job: Job) -> dict:
    """The row of ``job`` (a batch job: its ``item`` and ``output``) before it is run."""
    row = dict.fromkeys(SUMMARY_COLUMNS, None)
    row.update(input=job.item, status="ok", exit_code=0, verdict="", reason="", message="",
               report=str(job.output) if job.output else "")
    return row


def died_row(job: Job, exitcode: int | None = None, how: str | None = None) -> dict:
    """The row of an input whose worker process ended while working on it (its exit
    code, or ``how`` it was lost, in words)."""
    how = how or (f"killed by {signal.Signals(-exitcode).name}" if exitcode and exitcode < 0
                  else f"exit status {exitcode}")
    row = blank_row(job)
    row.update(status="error", exit_code=1, report="",
               message=f"the process working on this input ended unexpectedly ({how}); no "
                       "report is listed for it: run it again, and report it with this input "
                       "if it happens again")
    return row


def stopped_row(job: Job, signum: int, *, written: bool = False) -> dict:
    """The row of an input the batch did not get to (or did not finish) when stopped;
    ``written``: its report was complete when the stop came, its figures not yet sent."""
    row = blank_row(job)
    name = signal.Signals(signum).name
    row.update(status="stopped", exit_code=None, report=str(job.output) if written else "",
               message=(f"stopped by {name} just after its report was written: the report is "
                        "complete, its figures are not in this summary") if written
               else f"not done: the batch was stopped by {name}")
    return row
