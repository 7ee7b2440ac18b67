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

Run: ``python bench/bench_udfs.py [--repeat 30]``
"""
from __future__ import annotations

import argparse
import asyncio
import os
import time
import types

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


def large(noop, n, repeat):
    """CF_RMS on ``n`` points against the no-op with the same arguments plus the bare
    engine call, and xlwings' value converter per cell."""
    m = table(n)

    def fresh(k):
        return table(n, 100.0 + k)

    overhead = best(lambda k: call(noop, "cf_noop", m, fresh(k)), repeat)
    converted = best(lambda k: call(noop, "cf_noop_converted", m, fresh(k)), 1)
    bare = best(lambda k: engine.fit(read_table(m)[0], read_table(fresh(k))[0]), repeat)
    one = best(lambda k: call(udfs, "cf_rms", m, fresh(k + 1000)), repeat)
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


if __name__ == "__main__":
    main()
