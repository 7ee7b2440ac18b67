"""Report benchmark: a 10,000 + 10,000 point workbook, and a batch of small ones.

Prints the report time split into read / match / fit / write and peak memory
(tracemalloc), then two goals against baselines measured in the same run:

- reading the input workbook (tables, settings, every check of the cells) at
  most 1.2x openpyxl read-only, values only, over the same sheets;
- writing the report (laying it out, charts, formats, print set-up) at most
  1.4x openpyxl's own write-only mode writing the same cells with the same
  number formats and header style, as openpyxl's documentation writes styled
  cells in that mode (a ``WriteOnlyCell`` per styled cell): the floor of the
  library the report is written with (its charts and arrow heads need it).

XlsxWriter writing the same cells is printed beside them for information.

Then the throughput of ``batch`` over 100 small workbooks, serial and in parallel.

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

try:
    import xlsxwriter
except ImportError:  # the peer is optional: pip install xlsxwriter (the bench extra)
    xlsxwriter = None

from coordfit.engine.synthetic import make_matching_case
from coordfit.excel_addin.batch import default_settings, plan_batch, run_batch
from coordfit.excel_addin.files.report import write_report
from coordfit.excel_addin.files.safe_write import save_workbook
from coordfit.excel_addin.files.template import build_template
from coordfit.excel_addin.files.workbook_io import read_input
from coordfit.excel_addin.jobs import fit_book
from coordfit.excel_addin.present.layout import report_layout
from coordfit.excel_addin.reports import make_report

READ_LIMIT, WRITE_LIMIT = 1.2, 1.4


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


def openpyxl_write_only(sheets, path: Path) -> float:
    """openpyxl's write-only mode writing the report's cells, each column's number format
    and the header rows' style (a WriteOnlyCell per styled cell, as its documentation
    does), without charts or print set-up."""
    from openpyxl.cell import WriteOnlyCell
    from openpyxl.styles import Alignment, Font, PatternFill

    t0 = time.perf_counter()
    wb = Workbook(write_only=True)
    font, fill = Font(bold=True), PatternFill("solid", fgColor="DDEBF7")
    centre = Alignment(horizontal="center")
    for layout in sheets:
        ws = wb.create_sheet(layout.title[:31])
        headers = set(layout.header_rows)
        for r, row in enumerate(layout.rows, start=1):
            if r in headers:
                cells = []
                for value in row:
                    cell = WriteOnlyCell(ws, value)
                    cell.font, cell.fill, cell.alignment = font, fill, centre
                    cells.append(cell)
                ws.append(cells)
                continue
            out = []
            for c, value in enumerate(row, start=1):
                fmt = layout.formats.get(c)
                if fmt is not None and isinstance(value, float):
                    cell = WriteOnlyCell(ws, value)
                    cell.number_format = fmt
                    out.append(cell)
                else:
                    out.append(value)
            ws.append(out)
    wb.save(path)
    return time.perf_counter() - t0


def xlsxwriter_write(sheets, path: Path, *, constant_memory: bool) -> float:
    """XlsxWriter writing the report's cells, each column's number format and the header
    rows' style: the same cells as the report, without charts or print set-up."""
    t0 = time.perf_counter()
    wb = xlsxwriter.Workbook(str(path), {"constant_memory": constant_memory})
    header = wb.add_format({"bold": True, "bg_color": "#DDEBF7", "align": "center"})
    for layout in sheets:
        ws = wb.add_worksheet(layout.title[:31])
        formats = {c - 1: wb.add_format({"num_format": f}) for c, f in layout.formats.items()}
        headers = {r - 1 for r in layout.header_rows}
        for r, row in enumerate(layout.rows):
            for c, value in enumerate(row):
                if value is None:
                    continue
                if r in headers:
                    ws.write(r, c, value, header)
                elif isinstance(value, str):
                    ws.write_string(r, c, value)
                elif isinstance(value, float):
                    ws.write_number(r, c, value, formats.get(c))
                else:
                    ws.write(r, c, value)
    wb.close()
    return time.perf_counter() - t0


def openpyxl_read(path: Path) -> float:
    """openpyxl read-only, values only, over the sheets the report reads."""
    t0 = time.perf_counter()
    wb = load_workbook(path, read_only=True, data_only=True)
    for title in ("Measured", "Reference", "Settings"):
        for _ in wb[title].iter_rows(values_only=True):
            pass
    wb.close()
    return time.perf_counter() - t0


def best(fn, repeat: int) -> float:
    return min(fn() for _ in range(repeat))


def verdict(ratio: float, limit: float) -> str:
    return f"{ratio:.2f}x (limit {limit:g}x) {'PASS' if ratio <= limit else 'FAIL'}"


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=10000)
    ap.add_argument("--batch", type=int, default=100)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        book_path = tmp / "big.xlsx"
        make_workbook(book_path, args.points)

        # reading first, while nothing else is held in memory (a job reads at its start)
        def ours_read():
            t0 = time.perf_counter()
            read_input(book_path)
            return time.perf_counter() - t0

        read, peer_read = best(ours_read, args.repeat), best(
            lambda: openpyxl_read(book_path), args.repeat)
        print(f"read: coordfit {read:.2f} s, openpyxl read-only values only {peer_read:.2f} s")
        print(f"goal read vs openpyxl read-only: {verdict(read / peer_read, READ_LIMIT)}")
        timings = {}
        t0 = time.perf_counter()
        make_report(book_path, tmp / "big_report.xlsx", force=True, timings=timings)
        total = time.perf_counter() - t0
        book = read_input(book_path)
        result = fit_book(book)
        sheets = report_layout(result, book.measured_all, settings=book.settings,
                               input_name="big.xlsx", raw_tables=book.raw)
        tracemalloc.start()
        make_report(book_path, tmp / "big_report2.xlsx", force=True)
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        print(f"report of {args.points} + {args.points} points: {total:.2f} s "
              f"(read {timings['read']:.2f}, match {timings['match']:.3f}, "
              f"fit {timings['fit']:.3f}, write {timings['write']:.2f})")
        print(f"peak memory (tracemalloc): {peak / 1e6:.0f} MB")

        def ours_write():
            t0 = time.perf_counter()
            write_report(book, result, tmp / "big_report3.xlsx", force=True,
                         input_name="big.xlsx")
            return time.perf_counter() - t0

        write = best(ours_write, args.repeat)
        plain = plain_write(sheets, tmp / "plain.xlsx")
        floor = best(lambda: openpyxl_write_only(sheets, tmp / "wo.xlsx"), args.repeat)
        print(f"write: coordfit {write:.2f} s, openpyxl write-only with the same formats "
              f"{floor:.2f} s (plain openpyxl cells, no formats: {plain:.2f} s); "
              f"load {os.getloadavg()[0]:.1f}")
        print(f"goal write vs openpyxl write-only: {verdict(write / floor, WRITE_LIMIT)}")
        if xlsxwriter is None:
            print("xlsxwriter not installed: its figures are not printed "
                  "(pip install xlsxwriter)")
        else:
            modes = {mode: best(lambda: xlsxwriter_write(sheets, tmp / "xw.xlsx",
                                                         constant_memory=mode), args.repeat)
                     for mode in (False, True)}
            for mode, t in modes.items():
                print(f"  XlsxWriter constant_memory={mode}: {t:.2f} s")
            print(f"write vs XlsxWriter (its faster mode), for information: "
                  f"{write / min(modes.values()):.2f}x")
        written = load_workbook(tmp / "big_report.xlsx", read_only=True)
        assert sum(1 for _ in written["Residuals"].iter_rows(values_only=True)) > args.points
        written.close()

        small = []
        for i in range(args.batch):
            p = tmp / f"job{i:03d}.xlsx"
            make_workbook(p, 30, seed=i)
            small.append(str(p))
        cores = os.cpu_count() or 1
        elapsed, summaries = {}, {}
        for jobs in (1, cores):
            t0 = time.perf_counter()
            plan = plan_batch([str(p) for p in small], tmp / f"reports{jobs}")
            rows = run_batch(plan, settings=default_settings(), progress=False, jobs=jobs)
            elapsed[jobs] = time.perf_counter() - t0
            # the summary without the output folder, which differs between the two runs
            summaries[jobs] = [(r["input"], r["status"], r["rms"], r["max_ds_point"],
                                Path(r["report"]).name if r["report"] else "") for r in rows]
            ok = sum(r["status"] == "ok" for r in rows)
            print(f"batch of {args.batch} workbooks (30 points each), --jobs {jobs}: "
                  f"{elapsed[jobs]:.2f} s, {args.batch / elapsed[jobs]:.1f} workbooks/s, {ok} ok")
        same = summaries[1] == summaries[cores]
        print(f"goal batch --jobs {cores}: the serial run's results in its order: "
              f"{'PASS' if same else 'FAIL'}, {elapsed[1] / elapsed[cores]:.2f}x faster on "
              f"{cores} cores")


if __name__ == "__main__":
    main()
