"""Excel-function benchmark: CF_* calls through xlwings' own Office.js path.

Measured in one run, best of ``--repeat``, on 8 points:

* a no-op function with the same two range arguments (the functions' own
  converter options), through the same path (xlwings' own overhead: argument
  conversion, dispatch, result conversion);
* the bare engine call (read the two tables, fit);
* CF_RMS on fresh ranges (a fit);
* a recalculation of CF_FIT, CF_RESIDUALS, CF_RMS and CF_TRANSFORM on the same
  ranges and options (one fit, shared through the functions' cache).

Goal: a CF_* call costs at most 2x the bare engine call plus xlwings' overhead.

Then on large ranges (``--sizes``, default 5,000 and 50,000 points): CF_RMS
against the no-op plus the bare engine call, and what xlwings' value converter
(``np.array``, ``ndim=2, dtype=object``) would cost per cell beside the ``raw``
converter the functions use. Goal at every size: CF_RMS <= 2x (no-op + bare
engine call), and CF_RMS less the no-op <= 2x the bare engine call (what coordfit
adds: reading the ranges, the cache key, the fit).

Last, the table of goals of the functions and their neighbours, each against its
baseline measured in the same run (rounds interleaved, the median of each, the load
printed): CF_FIT, CF_RMS and CF_TRANSFORM on fresh 5,000-point ranges against a no-op
taking the same raw ranges and returning the same table plus the bare engine call
(the fit of the point sets, read beforehand; for CF_TRANSFORM also the points moved),
goal <= 2x; CF_RMS recalculated on the same ranges against the no-op, goal <= 1.5x;
the 8-point site calibration against pyproj + numpy (``bench_site``), goal <= 1.0x;
``coordfit fit`` of the example in a fresh process against
``python -c "import numpy, scipy.linalg"``, goal <= 1.2x; a dask batch of 40 small
workbooks against ``--jobs 1`` (``bench_batch``), goal <= 1.0x.

Run: ``python bench/bench_udfs.py [--repeat 30] [--rounds 15]``
"""
from __future__ import annotations

import argparse
import asyncio
import gc
import os
import statistics
import subprocess
import sys
import tempfile
import time
import types
from pathlib import Path

os.environ.setdefault("XLWINGS_ON_SERVER", "true")
os.environ.setdefault("XLWINGS_LICENSE_KEY", "noncommercial")

import numpy as np  # noqa: E402
import xlwings as xw  # noqa: E402
import xlwings.server  # noqa: E402

from coordfit import engine  # noqa: E402
from coordfit.excel_addin.frontends import (
    udf_core,
    udfs,  # noqa: E402
)
from coordfit.excel_addin.tables import read_table  # noqa: E402

GOAL = 2.0
M = [["Name", "X", "Y", "Z"]] + [[f"m{k}", float(k), float(k * k % 7), float(k % 3)]
                                 for k in range(1, 9)]


def shifted(rows, dx):
    """The reference table: the same names, the points moved (a rigid shift)."""
    return [rows[0]] + [[r[0], r[1] + dx, r[2] - 0.5 * dx, r[3] + 0.1] for r in rows[1:]]


def range_options(name="measured"):
    """The converter options of the functions' range arguments (``doc`` left out)."""
    options = dict(udfs.cf_rms.__xlfunc__["argmap"][name]["options"])
    convert = options.pop("convert", None)
    return convert, options


def noop_module():
    """No-op functions on two ranges: with the functions' own converter, and with
    xlwings' value converter (numpy, object cells), for the per-cell cost."""
    module = types.ModuleType("noop_udfs")
    convert, options = range_options()

    @xw.func
    @xw.arg("measured", convert, **options)
    @xw.arg("reference", convert, **options)
    def cf_noop(measured, reference):
        return 0.0

    @xw.func
    @xw.arg("measured", np.array, ndim=2, dtype=object)
    @xw.arg("reference", np.array, ndim=2, dtype=object)
    def cf_noop_converted(measured, reference):
        return 0.0

    module.cf_noop = cf_noop
    module.cf_noop_converted = cf_noop_converted
    return module


def table(n, dx=0.0):
    """A Name, X, Y, Z range of ``n`` points (a header row first), moved by ``dx``."""
    rng = np.random.default_rng(n)
    xyz = rng.uniform(0, 500, (n, 3)) + [dx, -0.5 * dx, 0.1]
    return [["Name", "X", "Y", "Z"]] + [[f"p{k}", *map(float, c)] for k, c in enumerate(xyz)]


def call(module, name, *args):
    data = {"func_name": name, "args": [a if isinstance(a, list) else [[a]] for a in args],
            "version": xlwings.__version__, "runtime": "1.4", "client": "Office.js",
            "caller_address": "Sheet1!A1", "culture_info_name": "en-US",
            "date_format": "M/d/yyyy"}
    return asyncio.run(xlwings.server.custom_functions_call(data, module))


def best(fn, repeat):
    times = []
    for k in range(repeat):
        t0 = time.perf_counter()
        fn(k)
        times.append(time.perf_counter() - t0)
    return min(times)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=30)
    ap.add_argument("--sizes", type=int, nargs="*", default=[5_000, 50_000])
    ap.add_argument("--rounds", type=int, default=15, help="rounds of the table of goals")
    ap.add_argument("--no-batch", action="store_true", help="leave the dask batch row out")
    args = ap.parse_args()
    noop = noop_module()
    ref = shifted(M, 100.0)

    def fresh(k):  # ranges no earlier call has seen: the cache cannot help
        return M, shifted(M, 100.0 + k)

    def engine_call(k):
        m, r = fresh(k)
        engine.fit(read_table(m)[0], read_table(r)[0])

    def cf_rms(k):
        m, r = fresh(k + 10_000)
        call(udfs, "cf_rms", m, r)

    def recalculation(k):
        m, r = fresh(k + 20_000)
        for name in ("cf_fit", "cf_residuals", "cf_rms"):
            call(udfs, name, m, r)
        call(udfs, "cf_transform", m[:3], m, r)

    call(udfs, "cf_rms", M, ref)  # warm up imports and caches of xlwings
    overhead = best(lambda k: call(noop, "cf_noop", M, ref), args.repeat)
    bare = best(engine_call, args.repeat)
    one = best(cf_rms, args.repeat)
    four = best(recalculation, args.repeat)
    print(f"load average {os.getloadavg()[0]:.1f}")
    print(f"xlwings overhead (no-op function, 2 ranges): {overhead * 1e3:.2f} ms")
    print(f"bare engine call (read 2 tables, fit 8 points): {bare * 1e3:.2f} ms")
    print(f"CF_RMS, fresh ranges: {one * 1e3:.2f} ms")
    print(f"CF_FIT + CF_RESIDUALS + CF_RMS + CF_TRANSFORM on the same ranges: "
          f"{four * 1e3:.2f} ms ({four / one:.2f}x one call)")
    ratio = (one - overhead) / bare
    print(f"goal CF_RMS minus xlwings' overhead vs the bare engine call: {ratio:.2f}x "
          f"(limit {GOAL:g}x) {'PASS' if ratio <= GOAL else 'FAIL'}")
    shared = (four - 4 * overhead) / bare
    print(f"four functions on the same ranges minus 4x xlwings' overhead: {shared:.2f}x one "
          "bare engine call (one fit, shared; the rest is each function's own table)")
    assert udf_core.FIT_CACHE_SIZE >= 4
    for n in args.sizes:
        large(noop, n, max(1, args.repeat // 10))
    goals_table(noop, args.rounds, batch=not args.no_batch)


def large(noop, n, repeat):
    """CF_RMS on ``n`` points against the no-op with the same arguments plus the bare
    engine call, and xlwings' value converter per cell."""
    m = table(n)
    # ranges made before the clock runs, each new to the cache
    ranges = {k: table(n, 100.0 + k) for k in range(repeat)}
    ranges.update({k + 1000: table(n, 100.0 + k + 1000) for k in range(repeat)})
    gc.collect()
    gc.freeze()  # the bench's own tables out of the garbage collector's sight
    overhead = best(lambda k: call(noop, "cf_noop", m, ranges[k]), repeat)
    converted = best(lambda k: call(noop, "cf_noop_converted", m, ranges[k]), 1)
    bare = best(lambda k: engine.fit(read_table(m)[0], read_table(ranges[k])[0]), repeat)
    one = best(lambda k: call(udfs, "cf_rms", m, ranges[k + 1000]), repeat)
    cells = 2 * 4 * (n + 1)
    ratio = one / (overhead + bare)
    print(f"N = {n}: no-op {overhead * 1e3:.1f} ms, bare engine {bare * 1e3:.1f} ms, "
          f"CF_RMS {one * 1e3:.1f} ms; xlwings' value converter would take "
          f"{converted * 1e3:.0f} ms ({converted / cells * 1e6:.1f} us a cell)")
    print(f"goal N = {n}: CF_RMS vs no-op + bare engine call: {ratio:.2f}x (limit {GOAL:g}x) "
          f"{'PASS' if ratio <= GOAL else 'FAIL'}")
    added = (one - overhead) / bare
    print(f"goal N = {n}: what coordfit adds to xlwings' call (CF_RMS - no-op) vs the bare "
          f"engine call: {added:.2f}x (limit {GOAL:g}x) {'PASS' if added <= GOAL else 'FAIL'}")


def medians(runs: dict, rounds: int) -> dict:
    """The median time of each callable of ``runs`` over interleaved rounds (each called
    with the round's number, after one call to warm it)."""
    for run in runs.values():
        run(-1)
    times: dict = {name: [] for name in runs}
    for k in range(rounds):
        for name, run in runs.items():
            t0 = time.perf_counter()
            run(k)
            times[name].append(time.perf_counter() - t0)
    return {name: statistics.median(t) for name, t in times.items()}


def report(work: str, ours: float, base: float, base_text: str, goal: float,
           unit: str = "ms") -> None:
    scale = 1e3 if unit == "ms" else 1.0
    ratio = ours / base
    print(f"| {work} | {ours * scale:.2f} {unit} | {base_text} | {ratio:.2f}x | "
          f"<= {goal:g}x | {'PASS' if ratio <= goal else 'FAIL'} |")


def goals_table(noop: types.ModuleType, rounds: int, n: int = 5_000,
                batch: bool = True) -> None:
    """The table of goals, each row against its baseline of this run (``noop``: the
    module of :func:`noop_module`, whose ``cf_noop`` returns CF_RMS's scalar)."""
    print(f"\nload average {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print("| work | coordfit | baseline | ratio | goal | |")
    print("|---|---|---|---|---|---|")
    m = table(n)
    m_points = read_table(m)[0]
    references = {k: table(n, 100.0 + k) for k in range(-1, rounds)}
    r_points = {k: read_table(r)[0] for k, r in references.items()}
    fitted = engine.fit(m_points, r_points[-1])
    tables = {"cf_fit": call(udfs, "cf_fit", m, references[-1]),
              "cf_transform": call(udfs, "cf_transform", m, m, references[-1])}
    module = types.ModuleType("noop_tables")
    convert, options = range_options()

    @xw.func
    @xw.arg("measured", convert, **options)
    @xw.arg("reference", convert, **options)
    def cf_noop_fit(measured, reference):
        return tables["cf_fit"]

    @xw.func
    @xw.arg("points", convert, **options)
    @xw.arg("measured", convert, **options)
    @xw.arg("reference", convert, **options)
    def cf_noop_transform(points, measured, reference):
        return tables["cf_transform"]

    module.cf_noop_fit = cf_noop_fit
    module.cf_noop_transform = cf_noop_transform
    # ranges no earlier call has seen, made before the clock runs: the cache cannot help
    fresh = {(name, k): table(n, 100.0 + k + shift) for k in range(-1, rounds)
             for name, shift in (("fit", 0.25), ("rms", 0.5), ("transform", 0.75))}
    # the bench's own tables out of the garbage collector's sight: a function's process
    # holds only the ranges of its call (the collection of all of them would cost ours)
    gc.collect()
    gc.freeze()
    t = medians({
        "CF_FIT": lambda k: call(udfs, "cf_fit", m, fresh["fit", k]),
        "CF_RMS": lambda k: call(udfs, "cf_rms", m, fresh["rms", k]),
        "CF_TRANSFORM": lambda k: call(udfs, "cf_transform", m, m, fresh["transform", k]),
        "no-op fit": lambda k: call(module, "cf_noop_fit", m, references[k]),
        "no-op rms": lambda k: call(noop, "cf_noop", m, references[k]),  # returns 0.0
        "no-op transform": lambda k: call(module, "cf_noop_transform", m, m, references[k]),
        "engine fit": lambda k: engine.fit(m_points, r_points[k]),
        "engine transform": lambda k: engine.fit(m_points, r_points[k]).moved(
            m_points.coords),
        "CF_RMS, cache hit": lambda k: call(udfs, "cf_rms", m, references[-1]),
    }, rounds)
    assert fitted.n_common == n
    for name, noop, bare in (("CF_FIT", "no-op fit", "engine fit"),
                             ("CF_RMS", "no-op rms", "engine fit"),
                             ("CF_TRANSFORM", "no-op transform", "engine transform")):
        report(f"{name}, {n:,} points, fresh ranges", t[name], t[noop] + t[bare],
               f"no-op {t[noop] * 1e3:.2f} ms + {bare} {t[bare] * 1e3:.2f} ms", 2.0)
    report("CF_RMS recalculated on the same ranges (cache hit)", t["CF_RMS, cache hit"],
           t["no-op rms"], f"no-op {t['no-op rms'] * 1e3:.2f} ms", 1.5)
    site_row(rounds * 10)
    cold_start_row(max(5, rounds // 2))
    if batch:
        batch_row(max(3, rounds // 5))
    print(f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


def site_row(rounds: int) -> None:
    import pyproj
    from bench_site import EXAMPLES, peer

    from coordfit.engine.pointfile import read_points
    from coordfit.engine.site import fit_site

    gnss, grid = read_points(EXAMPLES / "site_gnss.csv"), read_points(EXAMPLES / "site_grid.csv")
    t = medians({"coordfit": lambda k: fit_site(gnss, grid, crs="EPSG:4937",
                                                projection="EPSG:25832"),
                 "peer": lambda k: peer(gnss.coords, grid.coords)}, rounds)
    assert pyproj.__version__
    report("site calibration, 8 points", t["coordfit"], t["peer"],
           f"pyproj Transformer + numpy plane Helmert + vertical plane {t['peer'] * 1e3:.2f} ms",
           1.0)


def cold_start_row(rounds: int) -> None:
    root = Path(__file__).resolve().parents[1]
    fit = [sys.executable, "-m", "coordfit", "fit", str(root / "examples/seed1_measured.csv"),
           str(root / "examples/seed1_reference.csv")]
    base = [sys.executable, "-c", "import numpy, scipy.linalg"]
    t = medians({"coordfit": lambda k: subprocess.run(fit, capture_output=True, check=True),
                 "base": lambda k: subprocess.run(base, capture_output=True, check=True)},
                rounds)
    report("`coordfit fit` of 8 points, a fresh process", t["coordfit"], t["base"],
           f"`python -c \"import numpy, scipy.linalg\"` {t['base']:.2f} s", 1.2, unit="s")


def batch_row(rounds: int) -> None:
    try:
        import distributed  # noqa: F401
    except ImportError:
        print("| batch of 40 small jobs, dask | dask.distributed is not installed | | | | |")
        return
    from bench_batch import Runs, interleaved, workbooks

    cores = os.cpu_count() or 1
    with tempfile.TemporaryDirectory() as tmp:
        runs = Runs(workbooks(Path(tmp) / "inputs", 40, 8), Path(tmp))
        t, rows = interleaved(runs, {"dask": dict(jobs=cores, executor="dask"),
                                     "serial": dict(jobs=1)}, rounds)
    assert rows["dask"] == rows["serial"]
    report(f"batch of 40 small jobs, dask with {cores} workers (cluster start included)",
           t["dask"], t["serial"], f"`--jobs 1` {t['serial']:.2f} s", 1.0, unit="s")


if __name__ == "__main__":
    main()
