"""Batch processing: one report per input, and a summary of them all.

An input is a template workbook (``job.xlsx``) or a pair of point files
written as ``MEASURED.csv,REFERENCE.csv``. One bad input is reported in its
summary row and does not stop the others.

Examples
--------
>>> split_input("m.csv,r.csv")
('m.csv', 'r.csv')
>>> split_input("job.xlsx")
('job.xlsx', None)
"""
from __future__ import annotations

import csv
import io
from pathlib import Path

from openpyxl import Workbook
from tqdm import tqdm

import engine

from .report import fit_book, make_report, write_report
from .safe_write import write_text_atomically
from .template import SETTINGS
from .workbook_io import InputBook, save_workbook

SUMMARY_COLUMNS = ("input", "status", "n_common", "rms", "max_ds", "max_ds_point", "report",
                   "message")


def split_input(item: str):
    """``(workbook, None)`` or ``(measured.csv, reference.csv)``."""
    if "," in item:
        a, b = item.split(",", 1)
        return a.strip(), b.strip()
    return item, None


def default_settings(**overrides) -> dict:
    """The template's default settings, with ``overrides``."""
    settings = {key: default for key, default, _, _ in SETTINGS}
    settings.update({k: v for k, v in overrides.items() if v is not None})
    return settings


def book_from_csv(measured, reference, settings: dict) -> InputBook:
    """A pair of point files as an input book with the given settings."""
    src, dst = engine.read_points(measured), engine.read_points(reference)
    raw = {name: [["Name", "X", "Y", "Z"]] + [[n, *map(float, c)] for n, c in
                                              zip(ps.names, ps.coords)]
           for name, ps in (("Measured", src), ("Reference", dst))}
    return InputBook(measured=src, reference=dst, measured_all=src, reference_all=dst,
                     settings=settings, path=Path(measured), raw=raw)


def report_from_csv(measured, reference, output: Path, settings: dict, force: bool):
    """Fit a pair of point files and write their report workbook."""
    book = book_from_csv(measured, reference, settings)
    if output.exists() and not force:
        raise engine.InputError("the output file exists already: add --force",
                                source=str(output))
    result = fit_book(book)
    write_report(book, result, output, force=force,
                 input_name=f"{Path(measured).name}, {Path(reference).name}")
    return result


def run_batch(inputs, outdir, *, settings: dict, force: bool = False, progress: bool = True):
    """Process every input; returns the summary rows (dicts)."""
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    rows = []
    for item in tqdm(list(inputs), desc="coordfit batch", unit="input", disable=not progress):
        first, second = split_input(item)
        stem = Path(first).stem
        output = outdir / f"{stem}_report.xlsx"
        row = {"input": item, "status": "ok", "n_common": None, "rms": None, "max_ds": None,
               "max_ds_point": None, "report": str(output), "message": ""}
        try:
            if second is None:
                _, result = make_report(first, output, force=force)
            else:
                result = report_from_csv(first, second, output, settings, force)
            max_ds, name = result.max_ds
            row.update(n_common=result.n_common, rms=result.rms, max_ds=max_ds,
                       max_ds_point=name, message="; ".join(result.warnings))
        except engine.CoordfitError as exc:
            row.update(status=f"error {exc.exit_code}", report="", message=str(exc))
        rows.append(row)
    return rows


def write_summary(rows, outdir, *, force: bool = True) -> tuple[Path, Path]:
    """``summary.csv`` and ``summary.xlsx`` in ``outdir``."""
    outdir = Path(outdir)
    wb = Workbook()
    ws = wb.active
    ws.title = "Summary"
    ws.append(list(SUMMARY_COLUMNS))
    for r in rows:
        ws.append([r[c] for c in SUMMARY_COLUMNS])
    xlsx = outdir / "summary.xlsx"
    save_workbook(wb, xlsx, force=force)
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=SUMMARY_COLUMNS)
    writer.writeheader()
    writer.writerows(rows)
    csv_path = outdir / "summary.csv"
    write_text_atomically(csv_path, buf.getvalue(), force=force)
    return xlsx, csv_path
