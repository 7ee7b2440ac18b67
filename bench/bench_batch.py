"""Batch benchmark: the same small workbooks serial, on local processes, and on dask.

Measured in one run, rounds interleaved (serial, local processes, dask), the median
of ``--rounds`` printed with the machine's load:

* a batch of ``--batch`` workbooks of ``--points`` points: serial, ``--jobs`` one
  per core, and a dask LocalCluster of one single-threaded worker per core (its
  start and stop included). Goal: the dask run takes at most the serial time, and
  gives the serial run's summary rows in its order;
* the parts of the dask run: the LocalCluster's start and stop, the workers'
  imports (what a spawned worker would import anew, timed in a fresh process),
  dask's cost per task (a round trip of a no-op task), serialising a summary row,
  and writing one report (the serial run's time per workbook);
* the crossover: for growing workbooks (``--sizes`` points), a batch of
  ``--crossover-batch`` of them serial and on dask; the smallest size at which
  dask is faster.

Run: ``python bench/bench_batch.py [--batch 40] [--rounds 3]`` (needs
``pip install coordfit[dask]``)
"""
from __future__ import annotations

import argparse
import os
import pickle
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench_report import make_workbook

from coordfit.engine.stderr import stderr_to_null
from coordfit.excel_addin.batch import default_settings, plan_batch, run_batch


def comparable(rows) -> list:
    """The summary without the output folder, which differs between the runs."""
    return [(r["input"], r["status"], r["exit_code"], r["verdict"], r["rms"],
             r["max_ds_point"], Path(r["report"]).name if r["report"] else "") for r in rows]


def workbooks(folder: Path, count: int, points: int) -> list[str]:
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for i in range(count):
        path = folder / f"job{i:03d}.xlsx"
        make_workbook(path, points, seed=i)
        paths.append(str(path))
    return paths


class Runs:
    """Batches of the same inputs, each into a folder of its own, timed."""

    def __init__(self, inputs: list[str], folder: Path):
        self.inputs, self.folder, self.count = inputs, folder, 0

    def run(self, **options) -> tuple[float, list]:
        self.count += 1
        plan = plan_batch(self.inputs, self.folder / f"reports{self.count}")
        t0 = time.perf_counter()
        rows = run_batch(plan, settings=default_settings(), progress=False, **options)
        return time.perf_counter() - t0, comparable(rows)


def interleaved(runs: Runs, modes: dict, rounds: int) -> tuple[dict, dict]:
    """The median time of each mode over ``rounds`` interleaved rounds, and its rows."""
    times: dict = {name: [] for name in modes}
    rows: dict = {}
    for _ in range(rounds):
        for name, options in modes.items():
            elapsed, rows[name] = runs.run(**options)
            times[name].append(elapsed)
    return {name: statistics.median(t) for name, t in times.items()}, rows


def parts(cores: int, rounds: int) -> None:
    """The parts of a dask run, each printed."""
    from dask.distributed import Client

    from coordfit.excel_addin.dask_batch import WORKER_PRELOAD, start_local_cluster

    starts, trips = [], []
    for _ in range(rounds):
        t0 = time.perf_counter()
        cluster = start_local_cluster(cores)
        client = Client(cluster)
        t1 = time.perf_counter()
        client.submit(int, 0, pure=False).result()  # the first task: connections made
        t2 = time.perf_counter()
        for k in range(20):
            client.submit(int, k, pure=False).result()
        trips.append((time.perf_counter() - t2) / 20)
        t3 = time.perf_counter()
        with stderr_to_null():  # a worker's heartbeat may complain of the closed scheduler
            client.close()
            cluster.close()
        starts.append((t1 - t0) + (time.perf_counter() - t3))
    print(f"  a LocalCluster's start and stop: {statistics.median(starts):.2f} s "
          "(its workers forked from a server that imported them once)")
    code = f"import time; t = time.perf_counter(); import {', '.join(WORKER_PRELOAD)}; " \
           "print(time.perf_counter() - t)"
    imports = [float(subprocess.run([sys.executable, "-c", code], capture_output=True,
                                    text=True, check=True).stdout) for _ in range(rounds)]
    print(f"  a worker's imports, timed in a fresh process: {statistics.median(imports):.2f} s "
          "(what each spawned worker would spend)")
    print(f"  dask's cost per task (a no-op's round trip): "
          f"{statistics.median(trips) * 1e3:.1f} ms")


def row_cost(rows: list) -> None:
    t0 = time.perf_counter()
    data = pickle.dumps(rows)
    print(f"  serialising the summary rows: {len(data) / len(rows):.0f} bytes and "
          f"{(time.perf_counter() - t0) / len(rows) * 1e6:.0f} us a row")


def crossover(folder: Path, sizes: list[int], batch: int, cores: int, rounds: int) -> None:
    """Serial and dask batches of growing workbooks; the smallest size dask wins."""
    won = None
    for points in sizes:
        runs = Runs(workbooks(folder / f"size{points}", batch, points), folder / f"out{points}")
        medians, _ = interleaved(runs, {"serial": dict(jobs=1),
                                        "dask": dict(jobs=cores, executor="dask")}, rounds)
        ratio = medians["serial"] / medians["dask"]
        print(f"  {batch} workbooks of {points} points: serial {medians['serial']:.2f} s, "
              f"dask {medians['dask']:.2f} s, {ratio:.2f}x")
        if won is None and ratio > 1.0:
            won = points
    print(f"crossover: dask is faster from {won} points a workbook ({batch} of them)"
          if won is not None else f"crossover: dask is not faster up to {sizes[-1]} points")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=40)
    ap.add_argument("--points", type=int, default=8)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--sizes", type=int, nargs="*", default=[8, 500, 5000])
    ap.add_argument("--crossover-batch", type=int, default=8)
    args = ap.parse_args()
    cores = os.cpu_count() or 1
    try:
        import distributed  # noqa: F401
    except ImportError:
        print("dask.distributed is not installed: pip install 'coordfit[dask]'")
        return
    print(f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())} on {cores} cores")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        runs = Runs(workbooks(tmp / "inputs", args.batch, args.points), tmp)
        modes = {"serial": dict(jobs=1), f"local --jobs {cores}": dict(jobs=cores),
                 f"dask LocalCluster, {cores} workers": dict(jobs=cores, executor="dask")}
        medians, rows = interleaved(runs, modes, args.rounds)
        for name, elapsed in medians.items():
            print(f"batch of {args.batch} workbooks ({args.points} points each), {name}: "
                  f"{elapsed:.2f} s, {args.batch / elapsed:.1f} workbooks/s "
                  f"(median of {args.rounds})")
        dask_name = list(modes)[-1]
        print("the parts of the dask run:")
        parts(cores, args.rounds)
        row_cost(rows["serial"])
        print(f"  writing one report (serial): {medians['serial'] / args.batch * 1e3:.0f} ms")
        same = rows[dask_name] == rows["serial"]
        ratio = medians["serial"] / medians[dask_name]
        print(f"goal batch --executor dask: the serial run's results in its order: "
              f"{'PASS' if same else 'FAIL'}; at most the serial time: {ratio:.2f}x the serial "
              f"run's speed {'PASS' if ratio >= 1.0 else 'FAIL'}")
        print(f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
        crossover(tmp, args.sizes, args.crossover_batch, cores, args.rounds)


if __name__ == "__main__":
    main()
