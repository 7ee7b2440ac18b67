"""Name-matching benchmark: a fit whose pairs come by name against the same fit with the
pairs given.

The problem is bench_solvers' (random similarity transform, 1 mm noise, coordinates of
UTM size), with point names ``"0" .. "N-1"`` (each table its own strings, as read from
two files), in two layouts: the reference table in the measured table's order, and the
reference table shuffled with 1 % of the names missing from each table. For each, fresh
point sets are built for every run (building them, which checks the names once, is timed
apart and printed), then ``engine.fit`` runs matching by name, and with a
:class:`~coordfit.engine.Pairing` of the same pairs built beforehand. The two fits are timed
alternately, best of ``--repeat`` (on a shared machine the best run is the one least
disturbed by other processes); matching alone (exact and with ``ignore_case``) is
printed for information.

Goal: at N = 1e6 the fit by name costs <= 1.5x the same fit with the pairs given.

Run: ``python bench/bench_names.py [--size 1000000] [--repeat 5]``
"""
from __future__ import annotations

import argparse
import os
import time

import numpy as np
from bench_solvers import make_problem, timed

from coordfit import engine
from coordfit.engine.matching import match_by_name

LIMIT = 1.5


def layouts(n, seed=1):
    """(label, target permutation, source kept, target kept): which measured point each
    reference row holds, and the rows of each table that keep their names."""
    rng = np.random.default_rng(seed)
    everything = np.ones(n, dtype=bool)
    yield "same order", np.arange(n), everything, everything
    yield ("shuffled, 1 % missing in each", rng.permutation(n), rng.random(n) >= 0.01,
           rng.random(n) >= 0.01)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=1_000_000)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    n = args.size
    print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    p, q = make_problem(n)
    for label, perm, keep_s, keep_t in layouts(n):
        # each table's names are its own strings, as when read from two files
        src_names = [str(i) if k else f"{i}-measured" for i, k in enumerate(keep_s)]
        tgt_names = [str(i) if k else f"{i}-reference" for i, k in zip(perm, keep_t)]
        target_coords = q[perm]

        def point_sets():
            t0 = time.perf_counter()
            sets = (engine.PointSet.from_array(p, src_names),
                    engine.PointSet.from_array(target_coords, tgt_names))
            return sets, time.perf_counter() - t0

        # the pairs, known from how the problem was made: source i is target row inv[i]
        inv = np.empty(n, dtype=np.intp)
        inv[perm] = np.arange(n)
        given_s = np.flatnonzero(keep_s & keep_t[inv])
        given_t = inv[given_s]
        best = {"build": np.inf, "name": np.inf, "given": np.inf}
        for _ in range(args.repeat):
            for how in ("name", "given"):
                (src, dst), built = point_sets()
                best["build"] = min(best["build"], built)
                pairing = (None if how == "name" else engine.Pairing.with_unmatched(
                    src, dst, given_s, given_t, ["name"] * len(given_s), mode="name"))
                t0 = time.perf_counter()
                result = engine.fit(src, dst, pairing=pairing)
                best[how] = min(best[how], time.perf_counter() - t0)
                if how == "name":
                    by_name = result
                else:
                    given = result
        assert by_name.source_names == given.source_names, "name matching found other pairs"
        assert by_name.target_names == given.target_names
        assert by_name.rms == given.rms
        matching = timed(lambda: match_by_name(src, dst), args.repeat)
        folded = timed(lambda: match_by_name(src, dst, ignore_case=True), 1)
        ratio = best["name"] / best["given"]
        print(f"{n:>9} {label}: two point sets built in {best['build']:.3f} s; matching by "
              f"name {matching:.3f} s, with ignore_case {folded:.3f} s (for information)")
        print(f"{n:>9} goal {n:.0e}-point fit by name vs the same fit with the pairs given "
              f"({label}): {ratio:.2f}x (limit {LIMIT:g}x) "
              f"{'PASS' if ratio <= LIMIT else 'FAIL'} "
              f"({best['name']:.3f} s vs {best['given']:.3f} s, {len(given_s)} pairs)")
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
