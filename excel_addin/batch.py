"""Batch processing: one report per input, and a summary of them all.

An input is a template workbook (``job.xlsx``) or a pair of point files
written as ``MEASURED.csv,REFERENCE.csv``. The whole batch is planned before
anything is written: every report gets its own name (inputs of the same name
from different folders, and inputs that already carry a report's name, get
numbered names), no output is ever one of the inputs, coordfit's own reports
and summaries given as inputs are skipped, and an existing summary is only
replaced with ``force``. One bad input is reported in its summary row and
does not stop the others.

Examples
--------
>>> split_input("m.csv,r.csv")
('m.csv', 'r.csv')
>>> split_input("job.xlsx")
('job.xlsx', None)
"""
from __future__ import annotations

import csv
import functools
import io
import zipfile
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

from openpyxl import Workbook
from openpyxl.packaging.core import DocumentProperties
from openpyxl.xml.functions import fromstring
from tqdm import tqdm

import engine

from .escaping import csv_text
from .jobs import describe
from .layout import tolerance_verdict
from .report import REPORT_TITLE, make_report, put
from .safe_write import check_output, make_folder, write_text_atomically
from .settings import defaults
from .workbook_io import save_workbook

SUMMARY_TITLE = "coordfit batch summary"
SUMMARY_COLUMNS = ("input", "status", "exit_code", "verdict", "n_common", "rms", "max_ds",
                   "max_ds_point", "report", "message")
OWN_TITLES = (REPORT_TITLE, SUMMARY_TITLE)


@dataclass
class Job:
    """One input of a batch and the report it is to write."""

    item: str
    first: str
    second: str | None
    output: Path | None          # None: skipped
    skip_reason: str = ""


@dataclass
class BatchPlan:
    """Every input with its report path, and the summary files."""

    outdir: Path
    jobs: list = field(default_factory=list)
    summary_xlsx: Path | None = None
    summary_csv: Path | None = None
    inputs: list = field(default_factory=list)


def split_input(item: str):
    """``(workbook, None)`` or ``(measured.csv, reference.csv)``."""
    if "," in item:
        a, b = item.split(",", 1)
        return a.strip(), b.strip()
    return item, None


def default_settings(**overrides) -> dict:
    """The default settings, with ``overrides`` (None values ignored)."""
    settings = defaults()
    settings.update({k: v for k, v in overrides.items() if v is not None})
    return settings


def own_output_title(path, titles=OWN_TITLES) -> str | None:
    """The document title when ``path`` is a workbook coordfit wrote with one of
    ``titles`` (by default a report or a summary); None otherwise."""
    try:
        with zipfile.ZipFile(path) as zf:
            core = DocumentProperties.from_tree(fromstring(zf.read("docProps/core.xml")))
    except Exception:  # no properties part, or one that does not parse: not ours
        return None
    return core.title if core.title in titles else None


def plan_batch(inputs, outdir, *, force: bool = False) -> BatchPlan:
    """Name every output before anything is written.

    Raises
    ------
    InputError
        A summary file that is one of the inputs, or that exists without ``force``.
    """
    outdir = Path(outdir)
    plan = BatchPlan(outdir=outdir, summary_xlsx=outdir / "summary.xlsx",
                     summary_csv=outdir / "summary.csv")
    for item in inputs:
        first, second = split_input(item)
        title = own_output_title(first) if second is None else None
        if title is not None:  # coordfit's own output of an earlier run: not an input
            plan.jobs.append(Job(item, first, second, None,
                                 f"skipped: a {title} written by coordfit, not an input"))
            continue
        plan.jobs.append(Job(item, first, second, None))
        plan.inputs += [p for p in (first, second) if p]
    for summary in (plan.summary_xlsx, plan.summary_csv):
        check_output(summary, inputs=plan.inputs, force=force)
    # names in use: the inputs and the reports already planned (resolved once, so a large
    # batch is planned in linear time; writing still checks each output against its inputs)
    reserved = {Path(p).resolve() for p in plan.inputs}
    for job in plan.jobs:
        if not job.skip_reason:
            job.output = _free_name(outdir, Path(job.first).stem, reserved)
            reserved.add(job.output.resolve())
    return plan


def _free_name(outdir: Path, stem: str, reserved: set) -> Path:
    """``STEM_report.xlsx``, numbered when another job or an input has that name."""
    k = 1
    while True:
        candidate = outdir / (f"{stem}_report.xlsx" if k == 1 else f"{stem}_report_{k}.xlsx")
        if candidate.resolve() not in reserved:
            return candidate
        k += 1


def run_batch(plan: BatchPlan, *, settings: dict, force: bool = False, progress: bool = True,
              jobs: int = 1):
    """Process every job of ``plan``; returns the summary rows (dicts), in plan order.

    With ``jobs`` > 1 the inputs are processed by that many worker processes; the
    rows, the reports and their order are those of a serial run.
    """
    make_folder(plan.outdir)
    work = functools.partial(run_job_row, settings=settings, force=force)
    bar = functools.partial(tqdm, total=len(plan.jobs), desc="coordfit batch", unit="input",
                            disable=not progress)
    if jobs <= 1 or len(plan.jobs) <= 1:
        return list(bar(map(work, plan.jobs)))
    with ProcessPoolExecutor(max_workers=min(jobs, len(plan.jobs))) as pool:
        return list(bar(pool.map(work, plan.jobs, chunksize=_chunk(len(plan.jobs), jobs))))


def _chunk(n: int, jobs: int) -> int:
    """Inputs handed to a worker at a time: few enough to balance, enough to amortise."""
    return max(1, min(16, n // (4 * jobs)))


def run_job_row(job: Job, *, settings: dict, force: bool) -> dict:
    """Report one input of a batch; its summary row (a failure is a row, never raised)."""
    row = dict.fromkeys(SUMMARY_COLUMNS, None)
    row.update(input=job.item, status="ok", exit_code=0, verdict="", message="",
               report=str(job.output) if job.output else "")
    if job.output is None:
        row.update(status="skipped", exit_code=None, message=job.skip_reason)
        return row
    try:
        if job.second is None:
            _, result, book = make_report(job.first, job.output, force=force)
        else:
            _, result, book = make_report(job.first, job.output, force=force,
                                          reference_path=job.second,
                                          settings=functools.partial(_given, settings))
        max_ds, name = result.max_ds
        verdict = tolerance_verdict(result, book.settings["tolerance"],
                                    check=bool(book.settings.get("check_in_verdict")))
        row.update(n_common=result.n_common, rms=result.rms, max_ds=max_ds,
                   max_ds_point=name, verdict=verdict.split(":")[0]
                   if verdict.startswith(("PASS", "FAIL")) else "",
                   message="; ".join(book.notes + result.warnings))
    except engine.CoordfitError as exc:
        front_end = "workbook" if job.second is None else "cli"
        row.update(status="error", exit_code=exc.exit_code, report="",
                   message=describe(exc, front_end))
    except Exception as exc:  # one unforeseen failure must not stop the batch
        row.update(status="error", exit_code=1, report="",
                   message=f"failed unexpectedly ({type(exc).__name__}: {exc}); please "
                           "report it with this input")
    return row


def _given(settings: dict, _base: dict) -> dict:
    """A pair's settings are the batch's own (the defaults are its base already)."""
    return settings


def write_summary(rows, plan: BatchPlan) -> tuple[Path, Path]:
    """``summary.xlsx`` and ``summary.csv`` of the batch (planned, so allowed to be written)."""
    wb = Workbook()
    wb.properties.title = SUMMARY_TITLE
    wb.properties.creator = "coordfit"
    ws = wb.active
    ws.title = "Summary"
    for c, name in enumerate(SUMMARY_COLUMNS, start=1):
        put(ws, 1, c, name)
    for r, row in enumerate(rows, start=2):
        for c, name in enumerate(SUMMARY_COLUMNS, start=1):
            put(ws, r, c, row[name])
    save_workbook(wb, plan.summary_xlsx, force=True, inputs=plan.inputs)
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=SUMMARY_COLUMNS, lineterminator="\n")
    writer.writeheader()
    writer.writerows({k: csv_text(v) if isinstance(v, str) else v for k, v in r.items()}
                     for r in rows)
    write_text_atomically(plan.summary_csv, buf.getvalue(), force=True, inputs=plan.inputs)
    return plan.summary_xlsx, plan.summary_csv
