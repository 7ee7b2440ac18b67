"""Report benchmark: a 10,000 + 10,000 point workbook, and a batch of small ones.

Prints the report time split into read / match / fit / write, peak memory
(tracemalloc), and the write time as a ratio to openpyxl writing the same
cells without charts or formatting, measured in the same run. Then the
throughput of ``batch`` over 100 small workbooks.

Targets: whole report under 10 s; write (charts, formats, print set-up included) at most
1.5x the plain openpyxl write of the same cells.

Run: ``python bench/bench_report.py [--points 10000] [--batch 100]``
"""
from __future__ import annotations

import argparse
import os
import tempfile
import time
import tracemalloc
from pathlib import Path

from openpyxl import Workbook, load_workbook

from engine.synthetic import make_matching_case
from excel_addin.batch import default_settings, plan_batch, run_batch
from excel_addin.layout import report_layout
from excel_addin.report import fit_book, make_report
from excel_addin.template import build_template
from excel_addin.workbook_io import read_input, save_workbook

WRITE_LIMIT = 1.5


def make_workbook(path: Path, n: int, seed: int = 0) -> None:
    """A template workbook with n reference and n measured points (same names)."""
    case = make_matching_case(n, overlap=1.0, outlier_share=0.0, seed=seed)
    wb = build_template()
    for sheet, ps in (("Measured", case.measured), ("Reference", case.reference)):
        ws = wb[sheet]
        names = ps.names if sheet == "Reference" else [case.truth[m] for m in ps.names]
        for i, (name, (x, y, z)) in enumerate(zip(names, ps.coords), start=2):
            ws.cell(i, 1, name), ws.cell(i, 2, float(x)), ws.cell(i, 3, float(y))
            ws.cell(i, 4, float(z)), ws.cell(i, 5, "Y")
        ws.tables[sheet].ref = f"A1:F{n + 1}"
    wb["Settings"]["B2"] = "rigid"
    save_workbook(wb, path, force=True)


def plain_write(sheets, path: Path) -> float:
    """openpyxl writing the same cell values, no formats or charts."""
    t0 = time.perf_counter()
    wb = Workbook()
    wb.remove(wb.active)
    for layout in sheets:
        ws = wb.create_sheet(layout.title[:31])
        for r, row in enumerate(layout.rows, start=1):
            for c, value in enumerate(row, start=1):
                if value is not None:  # the same non-empty cells the report writes
                    ws.cell(row=r, column=c, value=value)
    wb.save(path)
    return time.perf_counter() - t0


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=10000)
    ap.add_argument("--batch", type=int, default=100)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        book_path = tmp / "big.xlsx"
        make_workbook(book_path, args.points)
        timings = {}
        t0 = time.perf_counter()
        make_report(book_path, tmp / "big_report.xlsx", force=True, timings=timings)
        total = time.perf_counter() - t0
        book = read_input(book_path)
        result = fit_book(book)
        sheets = report_layout(result, book.measured_all, settings=book.settings,
                               input_name="big.xlsx", raw_tables=book.raw)
        plain = plain_write(sheets, tmp / "plain.xlsx")
        tracemalloc.start()
        make_report(book_path, tmp / "big_report2.xlsx", force=True)
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        print(f"report of {args.points} + {args.points} points: {total:.2f} s "
              f"(read {timings['read']:.2f}, match {timings['match']:.3f}, "
              f"fit {timings['fit']:.3f}, write {timings['write']:.2f})")
        ratio = timings["write"] / plain
        print(f"write / plain openpyxl write of the same cells: {timings['write']:.2f} / "
              f"{plain:.2f} s = {ratio:.2f}x")
        print(f"goal report write with charts and formats vs openpyxl plain cells: "
              f"{ratio:.2f}x (limit {WRITE_LIMIT:g}x) {'PASS' if ratio <= WRITE_LIMIT else 'FAIL'}")
        print(f"peak memory (tracemalloc): {peak / 1e6:.0f} MB")
        assert load_workbook(tmp / "big_report.xlsx", read_only=True)["Residuals"].max_row \
            >= args.points

        small = []
        for i in range(args.batch):
            p = tmp / f"job{i:03d}.xlsx"
            make_workbook(p, 30, seed=i)
            small.append(str(p))
        cores = os.cpu_count() or 1
        elapsed = {}
        for jobs in (1, cores):
            t0 = time.perf_counter()
            plan = plan_batch([str(p) for p in small], tmp / f"reports{jobs}")
            rows = run_batch(plan, settings=default_settings(), progress=False, jobs=jobs)
            elapsed[jobs] = time.perf_counter() - t0
            ok = sum(r["status"] == "ok" for r in rows)
            print(f"batch of {args.batch} workbooks (30 points each), --jobs {jobs}: "
                  f"{elapsed[jobs]:.2f} s, {args.batch / elapsed[jobs]:.1f} workbooks/s, {ok} ok")
        print(f"batch speed-up with --jobs {cores} over --jobs 1: "
              f"{elapsed[1] / elapsed[cores]:.2f}x on {cores} cores")


if __name__ == "__main__":
    main()
