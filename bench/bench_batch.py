"""Batch benchmark: the same small workbooks serial, on local processes, and on dask.

Prints the time of each run and the goal of the dask executor: the serial run's
summary rows, in its order, from a LocalCluster of one single-threaded worker per
core (its start and stop included, and also shown apart). The machine's load is
printed with the figures.

Run: ``python bench/bench_batch.py [--batch 60]`` (needs ``pip install coordfit[dask]``)
"""
from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from bench_report import make_workbook

from coordfit.excel_addin.batch import default_settings, plan_batch, run_batch


def comparable(rows) -> list:
    """The summary without the output folder, which differs between the runs."""
    return [(r["input"], r["status"], r["exit_code"], r["verdict"], r["rms"],
             r["max_ds_point"], Path(r["report"]).name if r["report"] else "") for r in rows]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=60)
    ap.add_argument("--points", type=int, default=30)
    args = ap.parse_args()
    cores = os.cpu_count() or 1
    print(f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())} on {cores} cores")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        inputs = []
        for i in range(args.batch):
            path = tmp / f"job{i:03d}.xlsx"
            make_workbook(path, args.points, seed=i)
            inputs.append(str(path))
        runs = {"serial": dict(jobs=1), f"local --jobs {cores}": dict(jobs=cores),
                f"dask LocalCluster, {cores} workers": dict(jobs=cores, executor="dask")}
        elapsed, rows = {}, {}
        for k, (name, options) in enumerate(runs.items()):
            plan = plan_batch(inputs, tmp / f"reports{k}")
            t0 = time.perf_counter()
            rows[name] = comparable(run_batch(plan, settings=default_settings(),
                                              progress=False, **options))
            elapsed[name] = time.perf_counter() - t0
            print(f"batch of {args.batch} workbooks ({args.points} points each), {name}: "
                  f"{elapsed[name]:.2f} s, {args.batch / elapsed[name]:.1f} workbooks/s")
        try:
            from coordfit.excel_addin.dask_batch import start_local_cluster
        except ImportError:
            print("dask.distributed is not installed: pip install 'coordfit[dask]'")
            return
        t0 = time.perf_counter()
        start_local_cluster(cores).close()
        print(f"  of which a LocalCluster's start and stop: {time.perf_counter() - t0:.2f} s")
        serial, dask = rows["serial"], rows[list(runs)[-1]]
        print(f"goal batch --executor dask: the serial run's results in its order: "
              f"{'PASS' if dask == serial else 'FAIL'}, "
              f"{elapsed['serial'] / elapsed[list(runs)[-1]]:.2f}x the serial run's speed")


if __name__ == "__main__":
    main()
