"""Site calibration benchmark: ``fit_site`` on the bundled 8-point job against its peer.

The peer does the arithmetic of a calibration with the libraries alone: a pyproj
Transformer from ETRS89 to UTM 32, a numpy least-squares plane Helmert and a numpy
least-squares vertical plane; once with the Transformer built per call (a job's own
cost, the goal's baseline: ratio <= 1.0), once with one Transformer reused across calls
(as a pyproj user tunes repeated work: the floor of what coordfit adds, printed for
the record). coordfit adds the checks, the pairing, data snooping and the statistics of
both adjustments. Rounds interleave the three, the median of each is taken, and the
load average is printed beside them.

Run: ``python bench/bench_site.py [--rounds 200]``
"""
from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path

import numpy as np
import pyproj

from coordfit.engine.pointfile import read_points
from coordfit.engine.site import fit_site

GOAL = 1.0
EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def peer(gnss: np.ndarray, grid: np.ndarray, tr: pyproj.Transformer | None = None
         ) -> tuple[np.ndarray, np.ndarray]:
    """Project, then the plane similarity and the vertical plane by least squares."""
    tr = tr or pyproj.Transformer.from_crs("EPSG:4937", "EPSG:25832")
    e, n, _ = tr.transform(gnss[:, 0], gnss[:, 1], gnss[:, 2])
    de, dn = e - e.mean(), n - n.mean()
    M = np.zeros((2 * len(e), 4))
    M[0::2] = np.column_stack([de, -dn, np.ones_like(e), np.zeros_like(e)])
    M[1::2] = np.column_stack([dn, de, np.zeros_like(e), np.ones_like(e)])
    h = np.linalg.lstsq(M, grid[:, :2].reshape(-1), rcond=None)[0]
    V = np.column_stack([np.ones_like(e), dn, de])
    v = np.linalg.lstsq(V, grid[:, 2] - gnss[:, 2], rcond=None)[0]
    return h, v


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rounds", type=int, default=200)
    args = parser.parse_args(argv)
    gnss, grid = read_points(EXAMPLES / "site_gnss.csv"), read_points(EXAMPLES / "site_grid.csv")

    def ours():
        fit_site(gnss, grid, crs="EPSG:4937", projection="EPSG:25832")

    reused = pyproj.Transformer.from_crs("EPSG:4937", "EPSG:25832")

    def theirs():
        peer(gnss.coords, grid.coords)

    def theirs_reused():
        peer(gnss.coords, grid.coords, reused)

    runs = {"coordfit": ours, "peer": theirs, "peer, Transformer reused": theirs_reused}
    for run in runs.values():
        run()  # warm: imports, PROJ's database
    times: dict = {name: [] for name in runs}
    for _ in range(args.rounds):
        for name, run in runs.items():
            t = time.perf_counter()
            run()
            times[name].append(time.perf_counter() - t)
    ms = {name: statistics.median(t) * 1e3 for name, t in times.items()}
    ratio = ms["coordfit"] / ms["peer"]
    print(f"site calibration, 8 points: coordfit {ms['coordfit']:.2f} ms, peer (pyproj + numpy, "
          f"Transformer per call) {ms['peer']:.2f} ms: ratio {ratio:.2f}x (goal <= {GOAL:.1f}x) "
          f"{'PASS' if ratio <= GOAL else 'FAIL'}; load {os.getloadavg()[0]:.1f}")
    print(f"  for the record: peer with one Transformer reused {ms['peer, Transformer reused']:.2f}"
          f" ms, coordfit {ms['coordfit'] / ms['peer, Transformer reused']:.1f}x that")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
