"""Errors in both sets with full covariances, snooping rows that match their verdicts,
robust fits that report blunders, locked translations far from the origin, MDB ties.

The references are written here or in ``reference_lsq`` without coordfit code: a 50-digit
Gauss-Helmert adjustment (mpmath), an errors-in-variables adjustment with the adjusted
points as unknowns (``gauss_helmert_reference``, scipy's least squares), scipy.odr where
it still exists, and a Monte Carlo of a batched estimator.
"""
import warnings

import mpmath as mp
import numpy as np
import pytest
from gauss_helmert_reference import errors_in_variables_similarity, umeyama

from coordfit import engine
from coordfit.engine.rotations import ARCSEC_PER_RAD, matrix_to_helmert, rotvec_to_matrix

from reference_lsq import _rot, gauss_helmert_reference, helmert_reference

SOURCE_SIGMA = np.array([0.002, 0.010, 0.030])   # measured: (2, 10, 30) mm
TARGET_SIGMA = np.array([0.020, 0.005, 0.001])   # reference: (20, 5, 1) mm
TRUTH = engine.SimilarityTransform.from_helmert(10.0, -5.0, 2.0, 1080.0, -720.0, 432000.0,
                                                20.0)   # a 120-degree rotation about Z


def diagonal(sigmas, n):
    return np.repeat(np.diag(np.asarray(sigmas) ** 2)[None], n, axis=0)


def random_covariances(rng, n, sigmas):
    """Full covariances: the per-axis ones turned by a random rotation per point."""
    out = []
    for _ in range(n):
        R = rotvec_to_matrix(rng.normal(0, 1.0, 3))
        out.append(R @ np.diag(np.asarray(sigmas) ** 2) @ R.T)
    return np.array(out)


def both_sets_case(seed, cov_s, cov_t, n=8, size=25.0):
    """``n`` points on a 50 m site; noise drawn from the stated covariances."""
    rng = np.random.default_rng(seed)
    P0 = rng.uniform(-size, size, (n, 3))
    P = P0 if cov_s is None else P0 + np.einsum("kij,kj->ki", np.linalg.cholesky(cov_s),
                                                rng.normal(size=(n, 3)))
    Q = TRUTH(P0) + np.einsum("kij,kj->ki", np.linalg.cholesky(cov_t), rng.normal(size=(n, 3)))
    return P, Q


def start_of(T):
    rx, ry, rz = matrix_to_helmert(T.rotation, "position_vector")
    return {"tx": T.translation[0], "ty": T.translation[1], "tz": T.translation[2],
            "rx": rx / ARCSEC_PER_RAD, "ry": ry / ARCSEC_PER_RAD, "rz": rz / ARCSEC_PER_RAD,
            "s": T.scale}


def reference_points(x, P):
    """``s R p + t`` of a reference solution for the points ``P`` (floats)."""
    R = _rot(x["rx"], x["ry"], x["rz"])
    t = [x["tx"], x["ty"], x["tz"]]
    return np.array([[float(x["s"] * (R * mp.matrix([mp.mpf(repr(float(c))) for c in p]))[i]
                            + t[i]) for i in range(3)] for p in P])


def fit_with(P, Q, cov_s, cov_t, **kw):
    src = engine.PointSet.from_array(P, covariances=cov_s) if cov_s is not None \
        else engine.PointSet.from_array(P)
    dst = engine.PointSet.from_array(Q, names=src.names, covariances=cov_t)
    return engine.fit(src, dst, model=kw.pop("model", "similarity"), **kw)


CASES = {
    "per-axis": lambda rng, n: (diagonal(SOURCE_SIGMA, n), diagonal(TARGET_SIGMA, n)),
    "full covariance": lambda rng, n: (random_covariances(rng, n, SOURCE_SIGMA),
                                       random_covariances(rng, n, TARGET_SIGMA)),
}


@pytest.mark.parametrize("layout", list(CASES))
def test_gauss_helmert_with_full_covariances_is_the_50_digit_optimum(layout):
    rng = np.random.default_rng(19)
    cov_s, cov_t = CASES[layout](rng, 8)
    P, Q = both_sets_case(7, cov_s, cov_t)
    if layout == "per-axis":  # given as sigma_x, sigma_y, sigma_z columns would give
        result = engine.fit(engine.PointSet.from_array(P, sigmas=np.tile(SOURCE_SIGMA, (8, 1))),
                            engine.PointSet.from_array(Q, sigmas=np.tile(TARGET_SIGMA, (8, 1))),
                            model="similarity")
    else:
        result = fit_with(P, Q, cov_s, cov_t)
    free = ["tx", "ty", "tz", "rx", "ry", "rz", "s"]
    x, std, sigma0 = gauss_helmert_reference(P, Q, cov_s, cov_t, start_of(TRUTH), free)
    np.testing.assert_allclose(result.transform(P), reference_points(x, P), rtol=0, atol=1e-6)
    assert result.sigma0 == pytest.approx(float(sigma0), rel=1e-6)
    for k in ("tx", "ty", "tz"):
        assert result.std[k] == pytest.approx(float(std[k]), rel=1e-4)
    for k in ("rx", "ry", "rz"):
        assert result.std[f"{k}_arcsec"] == pytest.approx(float(std[k]) * ARCSEC_PER_RAD,
                                                          rel=1e-4)
    assert result.std["scale"] == pytest.approx(float(std["s"]), rel=1e-4)
    # 6n observed coordinates (both sets), 3n adjusted points + 7 parameters unknown
    n = len(P)
    dof = 6 * n - (3 * n + 7)
    assert result.dof == dof == 17
    # the statistics with block weights: redundancies sum to the degrees of freedom
    assert np.sum(result.redundancy) == pytest.approx(dof, abs=1e-9)
    assert result.global_test["statistic"] == pytest.approx(float(sigma0) ** 2 * dof, rel=1e-6)
    # the errors-in-variables reference (the adjusted points unknowns too) is the optimum
    # the 50-digit one (the corrections eliminated) finds: the reference checked without ODR
    eiv = errors_in_variables_similarity(P, Q, cov_s, cov_t, umeyama(P, Q))
    assert eiv.dof == dof
    np.testing.assert_allclose(eiv(P), reference_points(x, P), rtol=0, atol=1e-10)
    assert eiv.sigma0 == pytest.approx(float(sigma0), rel=1e-9)
    for i, k in enumerate(("tx", "ty", "tz", "s")):
        assert np.sqrt(eiv.cov_ts[i, i]) == pytest.approx(float(std[k]), rel=1e-9), k
    assert_matches_reference(result, eiv, P)


def assert_matches_reference(result, ref, P):
    """The fit is the errors-in-variables reference's optimum: parameters, sigma0, the
    translation's and the scale's standard deviations, the degrees of freedom."""
    assert ref.result.success
    assert result.dof == ref.dof == 6 * len(P) - (3 * len(P) + 7)
    np.testing.assert_allclose(result.transform.rotation, ref.rotation, rtol=0, atol=1e-12)
    assert result.transform.scale == pytest.approx(ref.scale, rel=1e-12)
    np.testing.assert_allclose(result.transform.translation, ref.translation, rtol=0,
                               atol=1e-10)
    np.testing.assert_allclose(result.transform(P), ref(P), rtol=0, atol=1e-10)
    assert result.sigma0 == pytest.approx(ref.sigma0, rel=1e-9)
    std = np.sqrt(np.diag(ref.cov_ts))
    for i, k in enumerate(("tx", "ty", "tz", "scale")):
        assert result.std[k] == pytest.approx(std[i], rel=1e-9), k


def full_covariance_case():
    rng = np.random.default_rng(23)
    cov_s, cov_t = CASES["full covariance"](rng, 8)
    P, Q = both_sets_case(3, cov_s, cov_t)
    return P, Q, cov_s, cov_t, fit_with(P, Q, cov_s, cov_t)


def test_gauss_helmert_with_full_covariances_is_the_errors_in_variables_optimum():
    """Against tests/gauss_helmert_reference.py (no coordfit code, no scipy.odr): runs
    whether or not scipy.odr exists."""
    P, Q, cov_s, cov_t, result = full_covariance_case()
    ref = errors_in_variables_similarity(P, Q, cov_s, cov_t, umeyama(P, Q))
    assert (ref.n_observations, ref.n_unknowns, ref.dof) == (48, 31, 17)
    assert_matches_reference(result, ref, P)
    # vTPv of both sets' corrections is the eliminated form sum f' M^-1 f at the optimum
    T = result.transform
    f = Q - T(P)
    M = cov_t + T.scale ** 2 * np.einsum("ia,kab,jb->kij", T.rotation, cov_s, T.rotation)
    assert np.einsum("ki,ki->", f, np.linalg.solve(M, f[..., None])[..., 0]) == \
        pytest.approx(ref.vtpv, rel=1e-9)


def test_gauss_helmert_with_full_covariances_agrees_with_scipy_odr():
    """A second opinion where scipy.odr still exists (deprecated in scipy 1.17): the fit
    and the errors-in-variables reference both agree with ODRPACK."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # scipy >= 1.17 deprecates odr
        odr = pytest.importorskip("scipy.odr")
    P, Q, cov_s, cov_t, result = full_covariance_case()
    ref = errors_in_variables_similarity(P, Q, cov_s, cov_t, umeyama(P, Q))

    def f(beta, x):
        return beta[6] * rotvec_to_matrix(beta[3:6]) @ x + beta[:3, None]

    rv = engine.rotations.matrix_to_axis_angle(TRUTH.rotation)
    beta0 = np.r_[TRUTH.translation, np.asarray(rv[0]) * np.radians(rv[1]), TRUTH.scale]
    data = odr.RealData(P.T, Q.T, covx=cov_s.transpose(1, 2, 0), covy=cov_t.transpose(1, 2, 0))
    solver = odr.ODR(data, odr.Model(f), beta0=beta0, maxit=2000, sstol=1e-15, partol=1e-15)
    solver.set_job(deriv=1)
    out = solver.run()
    T_odr = engine.SimilarityTransform(out.beta[6], rotvec_to_matrix(out.beta[3:6]), out.beta[:3])
    np.testing.assert_allclose(result.transform(P), T_odr(P), rtol=0, atol=1e-6)
    # the reference against ODRPACK: parameters, the minimum and both sets' corrections
    np.testing.assert_allclose(ref.rotation, T_odr.rotation, rtol=0, atol=1e-10)
    assert ref.scale == pytest.approx(out.beta[6], rel=1e-12)
    np.testing.assert_allclose(ref.translation, out.beta[:3], rtol=0, atol=1e-9)
    assert ref.vtpv == pytest.approx(out.sum_square, rel=1e-9)
    np.testing.assert_allclose(ref.v_source, out.delta.T, rtol=0, atol=1e-9)
    np.testing.assert_allclose(ref.v_target, out.eps.T, rtol=0, atol=1e-9)
    # ODRPACK scales its covariance by sum_square / (n - p), counting a point as one
    # observation: unscaled, the translation's and the scale's standard deviations agree
    unscaled = out.sd_beta / np.sqrt(out.res_var) * result.sigma0
    for i, k in enumerate(("tx", "ty", "tz")):
        assert result.std[k] == pytest.approx(unscaled[i], rel=1e-4)
    assert result.std["scale"] == pytest.approx(unscaled[6], rel=1e-4)


def test_source_only_sigmas_give_the_gauss_helmert_scale():
    # a 1 m object: only the measured points carry sigmas
    rng = np.random.default_rng(5)
    n = 10
    cov_s = random_covariances(rng, n, [0.0005, 0.001, 0.002])
    P0 = rng.uniform(-0.5, 0.5, (n, 3))
    P = P0 + np.einsum("kij,kj->ki", np.linalg.cholesky(cov_s), rng.normal(size=(n, 3)))
    Q = TRUTH(P0)
    for cov, kw in ((cov_s, {"covariances": cov_s}),
                    (diagonal([0.001] * 3, n), {"sigmas": np.full(n, 0.001)})):
        result = engine.fit(engine.PointSet.from_array(P, **kw),
                            engine.PointSet.from_array(Q), model="similarity")
        free = ["tx", "ty", "tz", "rx", "ry", "rz", "s"]
        x, std, _ = gauss_helmert_reference(P, Q, cov, None, start_of(TRUTH), free)
        assert abs(result.transform.scale - float(x["s"])) < 1e-4 * float(std["s"])
        assert result.std["scale"] == pytest.approx(float(std["s"]), rel=1e-4)


@pytest.mark.parametrize("model", ["helmert2d", "affine"])
def test_gauss_helmert_of_plane_and_affine_models_is_the_optimum(model):
    """The misclosure covariance is S_t + A S_s A^T with the model's matrix A (its X, Y
    block for helmert2d): the fit minimises sum f' M^-1 f, as scipy's least squares on the
    whitened misclosures L^-1 f (L L' = M, M differentiated too) does."""
    from scipy.optimize import least_squares
    rng = np.random.default_rng(5)
    n = 9
    P0 = rng.uniform(-30, 30, (n, 3))
    cs, ct = random_covariances(rng, n, SOURCE_SIGMA), random_covariances(rng, n, TARGET_SIGMA)
    if model == "helmert2d":
        truth, d = engine.Helmert2DTransform(1.0001, 30.0, 5.0, -3.0), 2
        x0 = np.r_[1.0, np.radians(30.0), 5.0, -3.0]
    else:
        truth, d = engine.Transform(np.array([[1.01, 0.02, 0.0], [0.01, 0.99, 0.03],
                                              [0.0, 0.01, 1.0]]), np.array([1.0, 2, 3])), 3
        x0 = np.r_[truth.matrix.ravel(), truth.translation]
    P = P0 + np.einsum("kij,kj->ki", np.linalg.cholesky(cs), rng.normal(size=(n, 3)))
    Q = truth(P0) + np.einsum("kij,kj->ki", np.linalg.cholesky(ct), rng.normal(size=(n, 3)))
    result = fit_with(P, Q, cs, ct, model=model)

    def build(x):
        if model == "affine":
            return x[:9].reshape(3, 3), x[9:]
        c, s = x[0] * np.cos(x[1]), x[0] * np.sin(x[1])
        return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]]), np.array([x[2], x[3], 0])

    def whitened(x):
        A, t = build(x)
        f = (Q - P @ A.T - t)[:, :d]
        M = ct[:, :d, :d] + np.einsum("ia,kab,jb->kij", A[:d], cs, A[:d])
        return np.linalg.solve(np.linalg.cholesky(M), f[..., None])[..., 0].ravel()

    ref = least_squares(whitened, x0, method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15)
    A, t = build(ref.x)
    np.testing.assert_allclose(result.transform(P)[:, :d], (P @ A.T + t)[:, :d], rtol=0,
                               atol=1e-6)
    # observed coordinates less unknowns: helmert2d 4n (x, y of both sets; heights pass
    # through) less 2n adjusted x, y and 4 parameters; affine 6n less 3n points and 12
    dof = {"helmert2d": 4 * n - (2 * n + 4), "affine": 6 * n - (3 * n + 12)}[model]
    assert result.dof == dof == {"helmert2d": 14, "affine": 15}[model]
    assert result.sigma0 == pytest.approx(np.sqrt(ref.fun @ ref.fun / dof), rel=1e-9)


# ---------------------------------------------------------------- Monte Carlo
def _rodrigues(w):
    """exp([w]x) for a stack of rotation vectors (k, 3)."""
    theta = np.linalg.norm(w, axis=1)[:, None, None]
    K = np.zeros((len(w), 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -w[:, 2], w[:, 1], -w[:, 0]
    K -= K.transpose(0, 2, 1)
    with np.errstate(invalid="ignore", divide="ignore"):
        a = np.where(theta > 0, np.sin(theta) / theta, 1.0)
        b = np.where(theta > 0, (1 - np.cos(theta)) / theta ** 2, 0.5)
    return np.eye(3) + a * K + b * (K @ K)


def _batched_gauss_helmert(P, Q, Ss, St, R0, iterations=8):
    """The Gauss-Helmert optimum of many realisations at once: Gauss-Newton on the whitened
    misclosures L^-1 (q - s R p - t), L L' = S_t + s^2 R S_s R', with central differences.
    ``x = (t, w, s)``, ``R = exp([w]x) R0``. Returns the transforms' parts and the costs."""
    runs = len(P)
    x = np.zeros((runs, 7))
    x[:, :3] = (Q - P @ R0.T).mean(axis=1)
    x[:, 6] = 1.0

    def whitened(x):
        R = _rodrigues(x[:, 3:6]) @ R0
        s = x[:, 6][:, None, None]
        f = Q - s * np.einsum("rij,rkj->rki", R, P) - x[:, None, :3]
        M = St + (s ** 2)[:, None] * np.einsum("ria,kab,rjb->rkij", R, Ss, R)
        L = np.linalg.cholesky(M)
        return np.linalg.solve(L, f[..., None])[..., 0].reshape(runs, -1)

    steps = np.array([1e-6] * 3 + [1e-8] * 3 + [1e-8])
    for _ in range(iterations):
        r = whitened(x)
        J = np.empty((runs, r.shape[1], 7))
        for j in range(7):
            e = np.zeros(7)
            e[j] = steps[j]
            J[:, :, j] = (whitened(x + e) - whitened(x - e)) / (2 * steps[j])
        N = np.einsum("rmi,rmj->rij", J, J)
        g = np.einsum("rmi,rm->ri", J, r)
        x = x - np.linalg.solve(N, g[..., None])[..., 0]
    r = whitened(x)
    return _rodrigues(x[:, 3:6]) @ R0, x[:, :3], x[:, 6], np.einsum("rm,rm->r", r, r)


def _angles(R):
    """rx, ry, rz of R = Rx Ry Rz (arc-seconds), for a stack of matrices."""
    rx = np.arctan2(-R[:, 1, 2], R[:, 2, 2])
    ry = np.arcsin(np.clip(R[:, 0, 2], -1, 1))
    rz = np.arctan2(-R[:, 0, 1], R[:, 0, 0])
    return np.column_stack([rx, ry, rz]) * ARCSEC_PER_RAD


def test_per_axis_standard_deviations_are_the_monte_carlo_scatter():
    """2000 realisations of the per-axis case: the scatter of the Gauss-Helmert estimates
    is what the fit states (its std divided by its sigma0 is the a-priori one), and
    sigma0^2 averages 1."""
    runs, n = 2000, 8
    rng = np.random.default_rng(2019)
    P0 = rng.uniform(-25, 25, (n, 3))
    Ss, St = diagonal(SOURCE_SIGMA, n), diagonal(TARGET_SIGMA, n)
    P = P0 + rng.normal(size=(runs, n, 3)) * SOURCE_SIGMA
    Q = TRUTH(P0) + rng.normal(size=(runs, n, 3)) * TARGET_SIGMA
    R, t, s, cost = _batched_gauss_helmert(P, Q, Ss, St, TRUTH.rotation)
    fits = [engine.fit(engine.PointSet.from_array(P[k], sigmas=np.tile(SOURCE_SIGMA, (n, 1))),
                       engine.PointSet.from_array(Q[k], sigmas=np.tile(TARGET_SIGMA, (n, 1))),
                       model="similarity") for k in range(5)]
    for k, result in enumerate(fits):  # the batched estimator is the fit's estimator
        moved = s[k] * P[k] @ R[k].T + t[k]
        np.testing.assert_allclose(result.transform(P[k]), moved, rtol=0, atol=1e-8)
    values = np.column_stack([t, _angles(R), s])
    scatter = values.std(axis=0, ddof=1)
    stated = fits[0]
    names = ("tx", "ty", "tz", "rx_arcsec", "ry_arcsec", "rz_arcsec", "scale")
    for i, k in enumerate(names):
        apriori = stated.std[k] / stated.sigma0
        assert scatter[i] == pytest.approx(apriori, rel=0.05), k
    assert np.mean(cost) / stated.dof == pytest.approx(1.0, abs=0.04)


# ---------------------------------------------------------------- data snooping rows
def test_every_rows_point_test_agrees_with_its_flag():
    rounds_seen = set()
    for trial in range(100):
        rng = np.random.default_rng(1000 + trial)
        n = int(rng.integers(8, 14))
        P = rng.uniform(-50, 50, (n, 3))
        Q = TRUTH(P) + rng.normal(0, 0.002, P.shape)
        for k in rng.choice(n, 2, replace=False):
            Q[k] += rng.normal(0, 1, 3) / np.sqrt(3) * rng.uniform(0.01, 0.08)
        sigmas = {"sigmas": np.full(n, 0.002)} if trial % 2 else {}
        result = engine.fit(engine.PointSet.from_array(P),
                            engine.PointSet.from_array(Q, **sigmas), model="similarity")
        rows = result.to_dict()["residuals"]
        for k, row in enumerate(rows):
            assert row["point_test"]["outlier"] == row["outlier"], (trial, k)
            assert row["snooping_round"] == result.snooping_round[k]
        rounds_seen.update(int(r) for r, f in zip(result.snooping_round, result.outliers) if f)
    assert {1, 2} <= rounds_seen  # points were rejected in later rounds too


def two_blunders(n=12):
    """12 points, 2 mm noise; 60 mm off at point 3 (P4), 30 mm at point 8 (P9)."""
    rng = np.random.default_rng(44)
    P = rng.uniform(-50, 50, (n, 3))
    Q = TRUTH(P) + rng.normal(0, 0.002, P.shape)
    Q[3] += [0.06, 0.0, 0.0]
    Q[8] += [0.0, 0.0, 0.03]
    return P, Q


def test_later_rounds_are_the_refits_without_the_flagged_points():
    n = 12
    P, Q = two_blunders(n)
    src, dst = engine.PointSet.from_array(P), engine.PointSet.from_array(Q)
    result = engine.fit(src, dst, model="similarity")
    assert result.outliers.tolist() == [k in (3, 8) for k in range(n)]
    assert result.snooping_round[3] == 1 and result.snooping_round[8] == 2
    keep = [k for k in range(n) if k not in (3, 8)]
    clean = engine.fit(src.subset(keep), dst.subset(keep), model="similarity")
    without_3 = engine.fit(src.subset([k for k in range(n) if k != 3]),
                           dst.subset([k for k in range(n) if k != 3]), model="similarity")
    # the second blunder's verdict rests on round 2, the others' on round 3
    assert result.point_statistic[8] == pytest.approx(without_3.point_statistic[7], rel=1e-9)
    assert result.point_test_critical[8] == pytest.approx(without_3.point_critical, rel=1e-12)
    np.testing.assert_allclose(result.point_statistic[keep], clean.point_statistic, rtol=1e-8)
    assert set(result.snooping_round[keep]) == {3}
    block = result.to_dict()["data_snooping"]
    assert block["rounds"] == 3
    assert block["first_round"]["sigma0"] == pytest.approx(result.sigma0, rel=1e-12)
    assert block["final_round"]["sigma0"] == pytest.approx(clean.sigma0, rel=1e-9)
    assert block["final_round"]["dof"] == clean.dof
    assert block["first_round"]["global_test"] is None  # no a-priori sigma0 here
    weighted = engine.fit(src, engine.PointSet.from_array(Q, sigmas=np.full(n, 0.002)),
                          model="similarity").to_dict()["data_snooping"]
    assert weighted["final_round"]["global_test"]["passed"]
    assert not weighted["first_round"]["global_test"]["passed"]


# ---------------------------------------------------------------- robust estimation
def blunder_case(seed=8, n=8, noise=0.002, blunder=0.5):
    rng = np.random.default_rng(seed)
    P = rng.uniform(-30, 30, (n, 3))
    truth = engine.SimilarityTransform.from_helmert(5.0, 6.0, 7.0, 30.0, -20.0, 400.0, 0.0)
    Q = truth(P) + rng.normal(0, noise, P.shape)
    Q[2] += np.array([1.0, -1.0, 1.0]) / np.sqrt(3) * blunder
    return P, Q


@pytest.mark.parametrize("kind", ["huber", "danish"])
@pytest.mark.parametrize("method", ["svd", "lsq", "rodrigues", "iterative"])
def test_robust_fit_flags_a_gross_error_and_no_statistic_is_negative(kind, method):
    P, Q = blunder_case()
    result = engine.fit(engine.PointSet.from_array(P), engine.PointSet.from_array(Q),
                        model="rigid", method=method, robust=kind)
    assert result.outliers.tolist() == [k == 2 for k in range(8)]
    assert np.all(result.point_statistic >= 0)
    row = result.to_dict()["residuals"][2]
    assert row["outlier"] and row["point_test"]["outlier"]
    assert row["robust_weight"] < 0.05
    # the robust estimate is not pulled by the blunder: the other residuals stay small
    assert np.abs(np.delete(result.residuals, 2, axis=0)).max() < 0.01


def test_robust_with_sigmas_is_robust_with_sigma0_one():
    P, Q = blunder_case(blunder=0.02)
    sig = np.random.default_rng(1).uniform(0.001, 0.003, 8)
    src = engine.PointSet.from_array(P, sigmas=sig)
    dst = engine.PointSet.from_array(Q, sigmas=sig)
    for kind in ("huber", "danish"):
        given = engine.fit(src, dst, model="rigid", robust=kind)
        explicit = engine.fit(src, dst, model="rigid", robust=kind, sigma0_apriori=1.0)
        assert given.robust["scale"] == 1.0
        np.testing.assert_array_equal(given.robust["weights"], explicit.robust["weights"])
        np.testing.assert_array_equal(given.transform.translation,
                                      explicit.transform.translation)
        assert given.robust["weights"][2] < 1.0  # the robust weights did act


@pytest.mark.parametrize("kind", ["huber", "danish"])
def test_robust_scale_of_clean_points_is_their_sigma(kind):
    rng = np.random.default_rng(77)
    sigma = 0.003
    P = rng.uniform(-100, 100, (2000, 3))
    Q = TRUTH(P) + rng.normal(0, sigma, P.shape)
    result = engine.fit(engine.PointSet.from_array(P), engine.PointSet.from_array(Q),
                        model="similarity", robust=kind)
    assert result.robust["scale"] == pytest.approx(sigma, rel=0.05)
    assert result.robust["scale_source"] == "MAD"


def test_robust_weights_of_clean_points_with_sigmas_follow_the_chi_square_per_dimension():
    """With sigmas the scale is sigma0 = 1 and e^2 = Omega_k / d ~ chi2(3) / 3 for clean
    points: Huber's k = 1.5 downweights P(chi2(3) > 6.75) = 8 % of them (the largest
    component against 1.5 would downweight 35 %)."""
    from scipy.stats import chi2
    rng = np.random.default_rng(12)
    n = 2000
    sig = rng.uniform(0.002, 0.006, n)
    P = rng.uniform(-100, 100, (n, 3))
    Q = TRUTH(P) + rng.normal(size=(n, 3)) * sig[:, None]
    result = engine.fit(engine.PointSet.from_array(P), engine.PointSet.from_array(Q, sigmas=sig),
                        model="similarity", robust="huber")
    expected = chi2.sf(3 * 1.5 ** 2, 3)
    share = np.mean(result.robust["weights"] < 1.0)
    assert share == pytest.approx(expected, abs=0.02)
    assert result.robust["scale"] == 1.0 and result.robust["scale_source"] == "sigma0_apriori"


# ---------------------------------------------------------------- locked translations
@pytest.mark.parametrize("seed", [0, 1, 4])
def test_locked_tz_at_ecef_is_the_50_digit_optimum(seed):
    rng = np.random.default_rng(seed)
    P = np.array([4_027_894.0, 307_045.0, 4_919_474.0]) + rng.uniform(-500, 500, (8, 3))
    truth = engine.SimilarityTransform.from_helmert(-84.0, -96.0, 0.0, 1.2, -0.4, 2.5, 7.0)
    Q = truth(P) + rng.normal(0, 0.001, (8, 3))
    result = engine.fit(engine.PointSet.from_array(P), engine.PointSet.from_array(Q),
                        model="similarity", method="lsq", locked=("tz",))
    start = start_of(truth)
    start["tz"] = 0.0
    x, _, _ = helmert_reference(P, Q, start, ["tx", "ty", "rx", "ry", "rz", "s"])
    np.testing.assert_allclose(result.transform(P), reference_points(x, P), rtol=0, atol=1e-8)


def test_gauss_helmert_at_ecef_with_a_locked_tz_is_the_50_digit_optimum():
    rng = np.random.default_rng(1)
    n = 8
    P0 = np.array([4_027_894.0, 307_045.0, 4_919_474.0]) + rng.uniform(-500, 500, (n, 3))
    truth = engine.SimilarityTransform.from_helmert(-84.0, -96.0, 0.0, 1.2, -0.4, 2.5, 7.0)
    cs = random_covariances(rng, n, [0.002, 0.004, 0.006])
    ct = random_covariances(rng, n, [0.003, 0.001, 0.002])
    P = P0 + np.einsum("kij,kj->ki", np.linalg.cholesky(cs), rng.normal(size=(n, 3)))
    Q = truth(P0) + np.einsum("kij,kj->ki", np.linalg.cholesky(ct), rng.normal(size=(n, 3)))
    result = fit_with(P, Q, cs, ct, method="lsq", locked=("tz",))
    start = start_of(truth)
    start["tz"] = 0.0
    x, std, sigma0 = gauss_helmert_reference(P, Q, cs, ct, start,
                                             ["tx", "ty", "rx", "ry", "rz", "s"])
    np.testing.assert_allclose(result.transform(P), reference_points(x, P), rtol=0, atol=1e-8)
    assert result.std["tx"] == pytest.approx(float(std["tx"]), rel=1e-6)
    assert result.std["rz_arcsec"] == pytest.approx(float(std["rz"]) * ARCSEC_PER_RAD, rel=1e-6)
    assert result.sigma0 == pytest.approx(float(sigma0), rel=1e-8)


# ---------------------------------------------------------------- MDB ties
@pytest.mark.parametrize("model", ["translation", "affine"])
def test_mdb_effect_of_tied_axes_is_the_largest(model):
    rng = np.random.default_rng(3)
    n = 7
    P = rng.uniform(-10, 10, (n, 3))
    Q = P + [1.0, 2.0, 3.0] + rng.normal(0, 0.002, P.shape)
    result = engine.fit(engine.PointSet.from_array(P), engine.PointSet.from_array(Q),
                        model=model)
    names, effect = result.mdb_effect()
    mdb = result.mdb
    assert np.ptp(mdb, axis=1).max() <= 1e-9 * mdb.max()  # every point's MDBs tie
    if model == "translation":
        for axis, k in enumerate(("tx", "ty", "tz")):  # a bias in that axis moves it by MDB/n
            np.testing.assert_allclose(effect[:, names.index(k)], mdb[:, axis] / n, rtol=1e-9)
    else:
        # the largest over the tied axes: at least each single axis' effect
        from coordfit.engine.stats import weight_blocks
        param, D, Qxx = result._parametrization, result._value_jacobian, result._qxx
        J = param.jacobian(np.zeros(param.n_params))
        for axis in range(3):
            single = np.abs((J[:, axis] @ Qxx) * mdb[:, axis:axis + 1] @ D.T)
            assert np.all(effect >= single * (1 - 1e-12))
        assert weight_blocks(None, n, 3).shape == (n, 3, 3)


# ---------------------------------------------------------------- covariance columns
COVARIANCE_HEADER = ["Name", "X", "Y", "Z", "sigma_x", "sigma_y", "sigma_z", "sigma_xy",
                     "sigma_xz", "sigma_yz"]


def covariance_rows(names, coords, cov):
    rows = [list(COVARIANCE_HEADER)]
    for name, xyz, C in zip(names, coords, cov):
        rows.append([name, *map(float, xyz), *np.sqrt(np.diag(C)).tolist(),
                     float(C[0, 1]), float(C[0, 2]), float(C[1, 2])])
    return rows


def test_covariance_columns_reach_files_ranges_functions_and_the_command_line(tmp_path):
    from click.testing import CliRunner

    from coordfit.excel_addin import tables
    from coordfit.excel_addin.frontends import udf_core
    from coordfit.excel_addin.frontends.cli import main

    rng = np.random.default_rng(31)
    cov_s, cov_t = CASES["full covariance"](rng, 8)
    P, Q = both_sets_case(11, cov_s, cov_t)
    names = [f"p{k}" for k in range(8)]
    direct = fit_with(P, Q, cov_s, cov_t)
    measured, reference = covariance_rows(names, P, cov_s), covariance_rows(names, Q, cov_t)
    for path, rows in ((tmp_path / "m.csv", measured), (tmp_path / "r.csv", reference)):
        path.write_text("\n".join(",".join(repr(c) if isinstance(c, float) else c
                                           for c in row) for row in rows) + "\n")
    from_file = engine.read_points(tmp_path / "m.csv")
    np.testing.assert_allclose(from_file.covariance, cov_s, rtol=1e-12, atol=0)
    assert from_file.from_sigmas
    from_files = engine.fit(from_file, engine.read_points(tmp_path / "r.csv"),
                            model="similarity")
    np.testing.assert_allclose(from_files.transform(P), direct.transform(P), rtol=0, atol=1e-9)
    assert from_files.sigma0 == pytest.approx(direct.sigma0, rel=1e-9)
    # the command line
    out = CliRunner().invoke(main, ["fit", str(tmp_path / "m.csv"), str(tmp_path / "r.csv"),
                                    "--model", "similarity", "--json"])
    assert out.exit_code == 0, out.output
    assert json_sigma0(out.stdout) == pytest.approx(direct.sigma0, rel=1e-9)
    # workbook tables and function ranges: the same cells through tables.read_table
    used, every = tables.read_table(measured, source="Measured")
    np.testing.assert_allclose(used.covariance, cov_s, rtol=1e-12, atol=0)
    again, _ = tables.read_table(tables.table_rows(used), source="copy")
    np.testing.assert_allclose(again.covariance, cov_s, rtol=1e-12, atol=0)
    table = {r[0]: r for r in udf_core.fit_table(measured, reference, "similarity")}
    assert table["sigma0"][1] == pytest.approx(direct.sigma0, rel=1e-9)
    # transformed points' precision carries the full covariance of the point
    rows = direct.transformed_precision(P[:1], cov_s[:1])
    A = direct.transform.matrix
    own = A @ cov_s[0] @ A.T
    assert rows[0]["sx"] ** 2 > own[0, 0] and rows[0]["sz"] ** 2 > own[2, 2]


def json_sigma0(text):
    import json
    return json.loads(text)["sigma0"]


def test_the_suspect_is_the_first_rounds_rejection():
    # the second blunder's later-round statistic is larger than the first's round-1 one
    P, Q = two_blunders()
    result = engine.fit(engine.PointSet.from_array(P), engine.PointSet.from_array(Q),
                        model="similarity")
    assert result.point_statistic[8] > result.point_statistic[3]
    assert result.suspect == "P4"


def test_robust_errors_in_both_sets_weigh_at_the_robust_estimate():
    """With sigmas in both sets the misclosure weights 1 / (s_t^2 + s^2 s_s^2) move with the
    scale: a robust fit's statistics take them at its own final estimate, not at the
    least-squares estimate it started from."""
    rng = np.random.default_rng(3)
    n = 12
    P = rng.uniform(-50, 50, (n, 3))
    truth = engine.SimilarityTransform.from_helmert(10, -5, 2, 3, -2, 1200, 15)
    Q = truth(P) + rng.normal(0, 0.003, P.shape)
    Q[4] += 0.05
    source = engine.PointSet.from_array(P, sigmas=np.full(n, 0.002))
    target = engine.PointSet.from_array(Q, sigmas=np.full(n, 0.003))
    r = engine.fit(source, target, model="similarity", robust="huber")
    s = r.transform.scale
    want = np.eye(3) / (0.003 ** 2 + s * s * 0.002 ** 2)
    np.testing.assert_allclose(np.asarray(r._weights), np.broadcast_to(want, (n, 3, 3)),
                               rtol=1e-12, atol=1e-12 * want[0, 0])
