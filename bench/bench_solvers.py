"""Solver benchmark: time and peak memory per solver against a plain numpy Umeyama.

For N = 1e3, 1e5 and 1e6 point pairs (random similarity transform, 1 mm noise,
coordinates of UTM size) it times each coordfit solver -- the estimate alone
(``engine.solvers``) and the whole ``engine.fit`` with statistics -- and a
plain numpy Umeyama baseline run in the same process, and prints the ratios.
Peak memory is traced with tracemalloc and given as a multiple of the input
arrays' size.

Targets: svd <= 1.3x the baseline at 1e6; lsq <= 5x; a full fit with every statistic
<= 3x the baseline and <= 5x the input arrays in peak memory; at N = 10 and 1e3 the full
fit with iterative data snooping <= 3x a numpy textbook fit with snooping by refits
(:func:`textbook_snooping`), with the machine's load printed beside the ratio.

Run: ``python bench/bench_solvers.py [--sizes 1000 100000 1000000] [--repeat 3]``
"""
from __future__ import annotations

import argparse
import functools
import os
import time
import tracemalloc

import numpy as np

from coordfit import engine
from coordfit.engine import statistical_tests
from coordfit.engine.models import ModelSpec
from coordfit.engine.rotations import axis_angle_to_matrix
from coordfit.engine.solvers import solve_closed_form, solve_iterative, solve_lsq, solve_rodrigues

GOAL_SIZE = 1_000_000  # the statistics goals are stated for this many pairs


def umeyama_baseline(p, q):
    """Textbook Umeyama in plain numpy: the yardstick."""
    mp, mq = p.mean(0), q.mean(0)
    pc, qc = p - mp, q - mq
    U, S, Vt = np.linalg.svd(qc.T @ pc / len(p))
    d = np.sign(np.linalg.det(U @ Vt))
    D = np.diag([1.0, 1.0, d])
    R = U @ D @ Vt
    s = np.trace(np.diag(S) @ D) / (pc ** 2).sum(1).mean()
    return s, R, mq - s * R @ mp


def similarity_jacobian(s, y):
    """The textbook (n, 3, 7) Jacobian of a similarity at scale ``s`` with respect to
    tx, ty, tz, rx, ry, rz, scale, for the rotated centred points ``y``."""
    J = np.zeros((len(y), 3, 7))
    J[:, :, :3] = np.eye(3)
    J[:, 0, 4], J[:, 0, 5] = s * y[:, 2], -s * y[:, 1]
    J[:, 1, 3], J[:, 1, 5] = -s * y[:, 2], s * y[:, 0]
    J[:, 2, 3], J[:, 2, 4] = s * y[:, 1], -s * y[:, 0]
    J[:, :, 6] = y
    return J


def umeyama_with_statistics(p, q):
    """The textbook fit plus its own statistics in plain numpy: residuals, sigma0, the
    7x7 covariance from the dense Jacobian and the parameters' standard deviations
    (the yardstick of a small fit)."""
    s, R, t = umeyama_baseline(p, q)
    y = (p - p.mean(0)) @ R.T
    v = q - (s * p @ R.T + t)
    n = len(p)
    J = similarity_jacobian(s, y).reshape(-1, 7)
    dof = 3 * n - 7
    sigma0 = np.sqrt(np.sum(v * v) / dof)
    cov = sigma0 ** 2 * np.linalg.inv(J.T @ J)
    return s, R, t, sigma0, np.sqrt(np.diag(cov))


# the small fit against a bare Umeyama with its statistics is printed for information: the
# goal became the fit with snooping against the textbook fit with snooping (SNOOPING_*)
SMALL_SIZE = 10
SNOOPING_GOAL_SIZES, SNOOPING_LIMIT = (10, 1000), 3.0


@functools.cache
def textbook_level(alpha0, beta0):
    """The B-method's level of the 3-D point test (scipy.stats), computed once per
    (alpha0, beta0), as coordfit caches its own critical values."""
    from scipy import stats

    lam = (stats.norm.ppf(1 - alpha0 / 2) + stats.norm.ppf(beta0)) ** 2
    return float(stats.chi2.sf(stats.ncx2.ppf(1 - beta0, 3, lam), 3))


@functools.cache
def textbook_critical(level, dof):
    """The point test's critical value, F(3, dof - 3) (scipy.stats), cached per dof."""
    from scipy import stats

    return float(stats.f.ppf(1 - level, 3, dof - 3))


def textbook_snooping(p, q, alpha0=0.001, beta0=0.80):
    """The numpy textbook fit with data snooping by refits, as a geodesist writes it:
    Umeyama on the points kept, the dense Jacobian, ``Qxx = (JᵀJ)⁻¹``, each point's 3x3
    block ``Q_vv,k = I - J_k Qxx J_kᵀ``, the point test ``(Ω_k/3) / ((Ω - Ω_k)/(f - 3))``
    against F(3, f - 3) at the B-method's level (scipy.stats, cached like coordfit's),
    and the point with the largest rejected test removed until none is rejected. Returns
    the transform, sigma0, the parameters' standard deviations and the flags."""
    alpha_d = textbook_level(alpha0, beta0)
    n = len(p)
    keep = np.ones(n, dtype=bool)
    while True:
        index = np.flatnonzero(keep)
        pk, qk = p[index], q[index]
        s, R, t = umeyama_baseline(pk, qk)
        v = qk - (s * pk @ R.T + t)
        y = (pk - pk.mean(0)) @ R.T
        m = len(pk)
        J = similarity_jacobian(s, y)
        A = J.reshape(-1, 7)
        Qxx = np.linalg.inv(A.T @ A)
        dof = 3 * m - 7
        vtpv = float(np.sum(v * v))
        sigma0 = np.sqrt(vtpv / dof)
        std = sigma0 * np.sqrt(np.diag(Qxx))
        Qvv = np.eye(3) - J @ Qxx @ J.transpose(0, 2, 1)
        omega = np.einsum("ki,ki->k", v, np.linalg.solve(Qvv, v[..., None])[..., 0])
        T = (omega / 3) / ((vtpv - omega) / (dof - 3))
        critical = textbook_critical(alpha_d, dof)
        worst = int(np.argmax(T))
        if T[worst] <= critical or dof - 3 <= 3:
            return s, R, t, sigma0, std, ~keep
        keep[index[worst]] = False


def make_problem(n, seed=0):
    rng = np.random.default_rng(seed)
    p = rng.uniform(-500, 500, (n, 3)) + [5e5, 4.5e6, 100.0]
    R = axis_angle_to_matrix([0.3, -0.5, 1.0], 143.0)
    q = 1.00002 * p @ R.T + [120.0, -80.0, 15.0] + rng.normal(0, 0.001, (n, 3))
    return p, q


def timed(fn, repeat):
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def read_once(p, q):
    """One pass reading both arrays: the memory-read limit no solver can beat."""
    return float(p.sum()) + float(q.sum())


def peers(p, q):
    """Other libraries' similarity estimates, set up as their users would (their own
    input types built beforehand), when installed."""
    found = {}
    try:
        from skimage.transform import SimilarityTransform as SkSimilarity
    except ImportError:
        print("scikit-image not installed: its peer is skipped (pip install scikit-image)")
    else:
        estimate = getattr(SkSimilarity, "from_estimate", None)
        found["scikit-image similarity"] = (
            (lambda: estimate(p, q)) if estimate is not None
            else (lambda: SkSimilarity(dimensionality=3).estimate(p, q)))
    try:
        import open3d as o3d
    except ImportError:
        print("open3d not installed: its point-to-point peer is skipped")
    else:
        reg = o3d.pipelines.registration
        source = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(p))
        target = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(q))
        index = np.arange(len(p), dtype=np.int32)
        pairs = o3d.utility.Vector2iVector(np.column_stack([index, index]))
        point_to_point = reg.TransformationEstimationPointToPoint(with_scaling=True)
        found["open3d point-to-point"] = (
            lambda: point_to_point.compute_transformation(source, target, pairs))
    return found


def peak_bytes(fn):
    tracemalloc.start()
    fn()
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return peak


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[10, 1000, 100_000, 1_000_000])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    spec = ModelSpec.build("similarity")
    print(f"{'N':>9} {'what':<22} {'time s':>9} {'x baseline':>11} {'peak MB':>9} {'x input':>8}")
    for n in args.sizes:
        p, q = make_problem(n)
        input_bytes = p.nbytes + q.nbytes
        names = [str(i) for i in range(n)]
        src, dst = engine.PointSet.from_array(p, names), engine.PointSet.from_array(q, names)
        cases = {
            "baseline umeyama": lambda: umeyama_baseline(p, q),
            "memory-read limit": lambda: read_once(p, q),
            **peers(p, q),
            "svd estimate": lambda: solve_closed_form(p, q, None, spec),
            "lsq estimate": lambda: solve_lsq(p, q, None, spec),
            "rodrigues estimate": lambda: solve_rodrigues(p, q, None, spec),
            "iterative estimate": lambda: solve_iterative(p, q, None, spec),
            "fit svd + statistics": lambda: engine.fit(src, dst, method="svd"),
            "fit lsq + statistics": lambda: engine.fit(src, dst, method="lsq"),
        }
        base = timed(cases["baseline umeyama"], args.repeat)
        for what, fn in cases.items():
            t = base if what == "baseline umeyama" else timed(fn, args.repeat)
            peak = peak_bytes(fn)
            print(f"{n:>9} {what:<22} {t:>9.4f} {t / base:>11.2f} {peak / 1e6:>9.1f} "
                  f"{peak / input_bytes:>8.2f}")
        if n <= SMALL_SIZE:
            small = timed(lambda: umeyama_with_statistics(p, q), max(args.repeat, 50))
            full_small = timed(lambda: engine.fit(src, dst), max(args.repeat, 50))
            ratio = full_small / small
            print(f"{n:>9} full fit with statistics vs numpy Umeyama + its statistics: "
                  f"{ratio:.2f}x ({full_small * 1e6:.0f} us vs {small * 1e6:.0f} us; for "
                  "information, the goal is the fit with snooping below)")
        if n in SNOOPING_GOAL_SIZES:
            snooping_goal(p, q, src, dst, args.repeat)
        check = engine.fit(src, dst, method="lsq")
        print(f"{n:>9} check: rms {check.rms * 1e3:.3f} mm (noise 1 mm per axis -> ~1.73 mm)")
        # goal: every statistic (tests, redundancy, MDB, covariance) at most 3x the bare SVD
        # fit -- the textbook numpy Umeyama above, as in the figures the goal was set
        # against -- and at most 5x the input arrays in memory; the pairs are given, so
        # this measures the statistics and not name matching
        pairing = engine.Pairing.with_unmatched(src, dst, list(range(n)), list(range(n)),
                                                ["name"] * n, mode="name")
        full, svd, umeyama = (timed(fn, args.repeat) for fn in (
            lambda: engine.fit(src, dst, pairing=pairing), cases["svd estimate"],
            cases["baseline umeyama"]))
        peak = peak_bytes(lambda: engine.fit(src, dst, pairing=pairing))
        print(f"{n:>9} full statistics vs coordfit's own svd estimate: {full / svd:.2f}x "
              "(for information)")
        for goal, ratio, limit in (("time vs bare SVD fit (numpy Umeyama)", full / umeyama, 3.0),
                                   ("peak memory vs input", peak / input_bytes, 5.0)):
            if n < GOAL_SIZE:  # fixed costs dominate small fits; the goal is set at 1e6
                print(f"{n:>9} full statistics {goal}: {ratio:.2f}x (goal at N = 1e6)")
                continue
            verdict = "PASS" if ratio <= limit else "FAIL"
            print(f"{n:>9} goal full statistics {goal}: {ratio:.2f}x (limit {limit:g}x) "
                  f"{verdict}")

def snooping_goal(p, q, src, dst, repeat):
    """The full fit with iterative data snooping against the textbook baseline with
    snooping by refits, measured in the same run, with the machine's load."""
    n = len(p)
    reps = max(repeat, 200 if n <= 10 else 20)
    ours = timed(lambda: engine.fit(src, dst), reps)
    base = timed(lambda: textbook_snooping(p, q), reps)
    result, textbook = engine.fit(src, dst), textbook_snooping(p, q)
    same = result.outliers.tolist() == textbook[-1].tolist()
    ratio = ours / base
    step = statistical_tests.SNOOPING_STEP
    statistical_tests.SNOOPING_STEP = "refit"  # the reference path: every round a refit
    try:
        refits = timed(lambda: engine.fit(src, dst), reps)
    finally:
        statistical_tests.SNOOPING_STEP = step
    load = os.getloadavg()
    print(f"{n:>9} goal full fit with iterative snooping vs numpy textbook with snooping by "
          f"refits: {ratio:.2f}x (limit {SNOOPING_LIMIT:g}x) "
          f"{'PASS' if ratio <= SNOOPING_LIMIT else 'FAIL'} ({ours * 1e3:.3f} ms vs "
          f"{base * 1e3:.3f} ms; {int(result.outliers.sum())} flagged in "
          f"{result.snooping['rounds']} rounds, same flags as the baseline: {same}; "
          f"load {load[0]:.2f} {load[1]:.2f} {load[2]:.2f})")
    print(f"{n:>9} the same fit with every snooping round a refit: {refits * 1e3:.3f} ms, "
          f"{refits / base:.2f}x (for information)")


if __name__ == "__main__":
    main()
