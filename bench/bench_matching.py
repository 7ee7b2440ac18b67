"""Free-matching benchmark: time, success rate and memory, with Open3D as a peer.

Synthetic sets as in the tests: M reference points in a 100 m cube; measured =
a 70 % subset under a random rotation and translation with 1 mm noise, plus
20 % outliers, shuffled and renamed. Success = no wrong pair and >= 99 % of
the common points found. For each M the median time over the seeds is
printed, and as a ratio to a yardstick measured in the same run (building a
cKDTree of the reference points and querying the measured points once).

If ``open3d`` (or ``open3d-cpu``) is installed, its FPFH-feature RANSAC global
registration runs on the same sets, tuned as its users tune it: a grid over its
documented knobs (normal radius 3 or 5 spacings, feature radius 5 or 10, 3 or 4
points per sample, no mutual filter, 1e6 iterations at confidence 0.999) is
printed, and the best configuration's time and success rate go beside ours (an
optional bench dependency; coordfit never imports it). Then the hard cases at
M = 2,000 (30 % overlap, similarity at scale 0.5, noise at 2 % of the spacing,
judged there by the transformation found) against the standard case, each
with PASS/FAIL.

Targets: M = 2000 in <= 50 ms; M = 20,000 in <= 2 s; M = 100,000 in <= 15 s and
under 4 GiB peak memory.

Run: ``python bench/bench_matching.py [--sizes 200 1000 2000 20000 100000 1000000] [--seeds 10]``
"""
from __future__ import annotations

import argparse
import math
import os
import resource
import time
import tracemalloc

import numpy as np
from scipy.spatial import cKDTree

from coordfit import engine
from coordfit.engine.geometry import spacing
from coordfit.engine.matching.distance import default_tolerance, nearest_pairs
from coordfit.engine.models import ModelSpec
from coordfit.engine.synthetic import make_matching_case, score_pairs

RIGID = ModelSpec.build("rigid")
OPEN3D_MAX_SIZE = 20000  # above this the peer's 1e6 RANSAC iterations take minutes a case


def yardstick(case) -> float:
    t0 = time.perf_counter()
    cKDTree(case.reference.coords).query(case.measured.coords)
    return time.perf_counter() - t0


def run_coordfit(case, seed, spec=RIGID):
    t0 = time.perf_counter()
    try:
        p = engine.find_pairs(case.measured, case.reference, "free", spec=spec, seed=seed)
    except engine.CoordfitError:
        return time.perf_counter() - t0, False
    elapsed = time.perf_counter() - t0
    src = [case.measured.names[i] for i in p.source_index]
    tgt = [case.reference.names[j] for j in p.target_index]
    precision, recall = score_pairs(case, src, tgt)
    return elapsed, precision == 1.0 and recall >= 0.99


# Open3D's documented knobs for FPFH + RANSAC global registration, as its users tune them:
# normal and feature radii in multiples of the point spacing, points per RANSAC sample,
# the mutual filter; 1e6 iterations at confidence 0.999
OPEN3D_GRID = [dict(normal=n, feature=f, ransac_n=k, mutual=False)
               for n in (3, 5) for f in (5, 10) for k in (3, 4)]


def run_open3d(case, seed, normal=5, feature=10, ransac_n=3, mutual=False):
    import open3d as o3d

    reg = o3d.pipelines.registration
    o3d.utility.random.seed(seed)
    S, T = case.measured.coords, case.reference.coords
    step = spacing(T)
    tol = default_tolerance(T)
    t0 = time.perf_counter()
    clouds, features = [], []
    for pts in (S, T):
        pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
        pc.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=normal * step,
                                                                 max_nn=30))
        fpfh = reg.compute_fpfh_feature(pc, o3d.geometry.KDTreeSearchParamHybrid(
            radius=feature * step, max_nn=100))
        clouds.append(pc)
        features.append(fpfh)
    result = reg.registration_ransac_based_on_feature_matching(
        clouds[0], clouds[1], features[0], features[1], mutual, tol,
        reg.TransformationEstimationPointToPoint(False), ransac_n,
        [reg.CorrespondenceCheckerBasedOnEdgeLength(0.9),
         reg.CorrespondenceCheckerBasedOnDistance(tol)],
        reg.RANSACConvergenceCriteria(1_000_000, 0.999))
    elapsed = time.perf_counter() - t0
    M = np.asarray(result.transformation)
    moved = S @ M[:3, :3].T + M[:3, 3]
    s, t, _ = nearest_pairs(moved, T, tol)
    precision, recall = score_pairs(case, [case.measured.names[i] for i in s],
                                    [case.reference.names[j] for j in t])
    return elapsed, precision == 1.0 and recall >= 0.99


def best_open3d(cases, grid_seeds: int):
    """Every configuration of the grid on the first ``grid_seeds`` cases (printed), then
    the best (most successes, then fastest) on all of them: (time, success, config)."""
    scored = []
    for config in OPEN3D_GRID:
        runs = [run_open3d(c, seed, **config) for seed, c in enumerate(cases[:grid_seeds])]
        ok = float(np.mean([good for _, good in runs]))
        t = float(np.median([el for el, _ in runs]))
        print(f"        open3d grid {config}: {t * 1e3:.0f} ms, success {ok:.0%}")
        scored.append((-ok, t, config))
    _, _, config = min(scored, key=lambda x: (x[0], x[1]))
    runs = [run_open3d(c, seed, **config) for seed, c in enumerate(cases)]
    return (float(np.median([el for el, _ in runs])),
            float(np.mean([good for _, good in runs])), config)


def peak_memory(case) -> float:
    tracemalloc.start()
    engine.find_pairs(case.measured, case.reference, "free", spec=RIGID, seed=0)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return peak


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+",
                    default=[200, 1000, 2000, 20000, 100000, 1000000])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--open3d-seeds", type=int, default=None,
                    help="seeds for the Open3D peer (default: same as --seeds)")
    ap.add_argument("--no-peer", action="store_true", help="skip the Open3D peer")
    args = ap.parse_args()
    have_open3d = False
    if not args.no_peer:
        try:
            import open3d  # noqa: F401
            have_open3d = True
        except ImportError:
            print("open3d not installed: peer comparison skipped (pip install open3d-cpu)")
    print(f"{'M':>7} {'coordfit ms':>12} {'x yardstick':>12} {'success':>8} "
          f"{'peak MB':>8} {'open3d ms':>10} {'success':>8} {'open3d/ours':>11}")
    medians = {}
    for M in args.sizes:
        seeds = args.seeds if M < 500_000 else 1  # a million points: one case
        cases = [make_matching_case(M, seed=seed) for seed in range(seeds)]
        ours = [run_coordfit(c, seed) for seed, c in enumerate(cases)]
        ruler = np.median([yardstick(c) for c in cases])
        t_ours = np.median([t for t, _ in ours])
        medians[M] = float(t_ours)
        ok_ours = np.mean([ok for _, ok in ours])
        peak = peak_memory(cases[0]) / 1e6
        line = (f"{M:>7} {t_ours * 1e3:>12.1f} {t_ours / ruler:>12.1f} {ok_ours:>8.0%} "
                f"{peak:>8.1f}")
        if have_open3d and M <= OPEN3D_MAX_SIZE:
            n3 = args.open3d_seeds or args.seeds
            t_peer, ok_peer, config = best_open3d(cases[:n3], min(n3, 3))
            line += (f" {t_peer * 1e3:>10.1f} {ok_peer:>8.0%} {t_peer / t_ours:>11.1f}"
                     f"  (best of the grid: {config})")
        print(line, flush=True)
    if len(medians) > 1:
        lo, hi = (1000 if 1000 in medians else min(medians)), max(medians)
        slope = math.log(medians[hi] / medians[lo]) / math.log(hi / lo)
        mlogm = math.log(hi * math.log(hi) / (lo * math.log(lo))) / math.log(hi / lo)
        print(f"growth from M = {lo} to {hi}: time ~ M^{slope:.2f} (M log M would be "
              f"M^{mlogm:.2f} over this range)")
        if hi >= 1_000_000:
            rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
            ok = medians[hi] <= 60 and rss <= 2048
            print(f"goal M = {hi}: {medians[hi]:.1f} s (limit 60 s), process peak {rss:.0f} MB "
                  f"(limit 2048 MB) {'PASS' if ok else 'FAIL'}")
    hard_cases(args.seeds)
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"process peak resident memory: {rss:.0f} MB")


HARD_SIZE, HARD_LIMIT = 2000, 3.0
RIGHT_TRANSFORM = 1.1  # the fit's RMS at the true pairs against the true motion's


def right_transformation(case, seed, spec=RIGID):
    """Free matching at noise near the point spacing, judged by the transformation: the fit
    of the pairs found leaves at the true pairs at most RIGHT_TRANSFORM x the RMS the true
    motion leaves there (the noise), and a chance pair it keeps is announced by the
    matching's chance-pair note. (Zero chance pairs is no criterion at this density: the
    points without a partner pair by chance about 0.08 times a case.)"""
    t0 = time.perf_counter()
    try:
        p = engine.find_pairs(case.measured, case.reference, "free", spec=spec, seed=seed)
        elapsed = time.perf_counter() - t0  # the matching's time, as for the other cases
        r = engine.fit(case.measured, case.reference, model="rigid", pairing=p)
    except engine.CoordfitError:
        return time.perf_counter() - t0, False
    by_name = {n: i for i, n in enumerate(case.reference.names)}
    src = case.measured.coords[[case.measured.names.index(m) for m in case.truth]]
    dst = case.reference.coords[[by_name[t] for t in case.truth.values()]]
    fitted = np.sqrt(np.mean(np.sum((dst - r.transform.apply(src)) ** 2, axis=1)))
    true = np.sqrt(np.mean(np.sum((dst - case.transform.inverse().apply(src)) ** 2, axis=1)))
    kept_wrong = any(case.truth.get(case.measured.names[i]) != case.reference.names[j]
                     for i, j in zip(p.source_index, p.target_index))
    noted = any("pair by chance" in n for n in p.notes)
    return elapsed, fitted <= RIGHT_TRANSFORM * true and (noted or not kept_wrong)


def hard_cases(seeds: int) -> None:
    """The hard cases at M = 2,000 against the standard case of the same run: time at most
    3x the standard's, and every seed a success (for the noise case: the right
    transformation, see :func:`right_transformation`)."""
    spec_similarity = ModelSpec.build("similarity")
    step = spacing(make_matching_case(HARD_SIZE, seed=0).reference.coords)
    runs = {"standard": ({}, RIGID), "30 % overlap": ({"overlap": 0.3}, RIGID),
            "similarity, scale 0.5": ({"scale": 0.5}, spec_similarity),
            "noise 2 % of the spacing": ({"noise": 0.02 * step}, RIGID)}
    results = {}
    for label, (kwargs, spec) in runs.items():
        judge = right_transformation if label.startswith("noise") else run_coordfit
        out = [judge(make_matching_case(HARD_SIZE, seed=seed, **kwargs), seed, spec)
               for seed in range(seeds)]
        results[label] = (float(np.median([t for t, _ in out])),
                          float(np.mean([ok for _, ok in out])))
    base = results["standard"][0]
    print("load average {:.2f} {:.2f} {:.2f} on {} cores".format(*os.getloadavg(),
                                                               os.cpu_count()))
    for label, (t, ok) in results.items():
        ratio = t / base
        verdict = "PASS" if (label == "standard" or ratio <= HARD_LIMIT) and ok == 1.0 else "FAIL"
        print(f"goal M = {HARD_SIZE} {label}: {t * 1e3:.0f} ms = {ratio:.2f}x the standard case "
              f"(limit {HARD_LIMIT:g}x), success {ok:.0%} (goal 100 %) {verdict}")


if __name__ == "__main__":
    main()
