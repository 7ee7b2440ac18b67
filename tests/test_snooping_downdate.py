"""Data snooping by elimination (engine.downdate) gives the verdicts and statistics of the
full refits, round by round, and re-linearises where the model needs it.

These compare the engine with itself (the downdate with the refit): a consistency check of
the fast path, not of correctness. The statistics themselves are checked against
independent references in test_statistics.py and test_conditioning.py."""
from __future__ import annotations

import importlib

import numpy as np
import pytest

from coordfit import engine
from coordfit.engine import downdate
from coordfit.engine.models import ModelSpec
from coordfit.engine.solvers.affine import AffineParametrization, solve_affine
from coordfit.engine.stats import adjust

fit_module = importlib.import_module("coordfit.engine.fit")
tests_module = importlib.import_module("coordfit.engine.statistical_tests")
estimator_module = importlib.import_module("coordfit.engine.pair_estimator")

MODELS = ("rigid", "similarity", "helmert2d", "affine")
SIGMAS = ("none", "isotropic", "per_axis", "correlated", "both_sets")
NOISE = 0.002


def snooping_case(i: int):
    """Case ``i`` of 200: a model, a kind of sigmas (none, one per point, per axis, full
    covariances of the reference points, or sigmas in both sets), 0-3 blunders of 4-30
    sigma; one case
    in three has 600-1200 points over 200 m (where good points are rejected by chance and
    the linearisation holds), the others 8-15 over 100 m."""
    rng = np.random.default_rng(7000 + i)
    model, sigmas = MODELS[i % 4], SIGMAS[(i // 4) % 5]
    large = i % 3 == 0
    n = int(rng.integers(600, 1200)) if large else int(rng.integers(8, 16))
    half = 100.0 if large else 50.0
    P = rng.uniform(-half, half, (n, 3)) + [1000.0, 2000.0, 100.0]
    tz, rx, ry = (0.0, 0.0, 0.0) if model == "helmert2d" else (2.0, 3.0, -2.0)
    truth = engine.SimilarityTransform.from_helmert(10.0, -5.0, tz, rx, ry, 1200.0, 15.0)
    Q = truth(P) + rng.normal(0, NOISE, P.shape)
    source, target = {}, {}
    per_axis = np.tile([NOISE, 1.5 * NOISE, 0.7 * NOISE], (n, 1))
    if sigmas == "isotropic":
        target = {"sigmas": np.full(n, NOISE)}
    elif sigmas == "per_axis":
        target = {"sigmas": per_axis}
    elif sigmas == "correlated":  # full covariances of the reference points: 3x3 weights
        L = np.tril(rng.normal(0, 0.4, (n, 3, 3)), -1) + np.eye(3)
        target = {"covariances": L @ L.transpose(0, 2, 1) * NOISE ** 2}
    elif sigmas == "both_sets":  # errors in both sets: the Gauss-Helmert model
        source, target = {"sigmas": np.full(n, NOISE / 2)}, {"sigmas": per_axis}
    blunders = rng.choice(n, int(rng.integers(0, 4)), replace=False)
    for k in blunders:
        Q[k] += rng.normal(0, 1, 3) * NOISE * rng.uniform(4, 30)
    return (model, sigmas, engine.PointSet.from_array(P, **source),
            engine.PointSet.from_array(Q, **target))


def snooped(monkeypatch, step, source, target, model, method="svd", **options):
    """The fit with the snooping rounds found by ``step``, and its Snooping record."""
    seen = []
    loop = fit_module._iterative_snooping

    def recorded(*args, **kwargs):
        seen.append(loop(*args, **kwargs))
        return seen[-1]

    monkeypatch.setattr(tests_module, "SNOOPING_STEP", step)
    monkeypatch.setattr(fit_module, "_iterative_snooping", recorded)
    result = engine.fit(source, target, model=model, method=method, **options)
    return result, seen[-1]


def relative(a, b, scale):
    """|a - b| relative to max(|b|, scale); NaN where both are NaN."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    assert np.array_equal(np.isnan(a), np.isnan(b))
    ok = ~np.isnan(b)
    if not ok.any():
        return 0.0
    return float(np.max(np.abs(a[ok] - b[ok]) / np.maximum(np.abs(b[ok]), scale)))


# Every round is compared at 1e-9: the refits iterate until their step is at the rounding
# of the coordinates (engine.solvers.gauss_newton.converged), and the elimination of a
# linear model is the dense least squares to 1e-12 m (see the tests below). The refits'
# own rounding is a few 1e-10 of the statistics at 1e5 extent-to-noise, more where one
# point holds most of vTPv.
AGREEMENT = 1e-9


@pytest.mark.slow
def test_downdated_snooping_is_the_refits_over_200_cases(monkeypatch):
    """Same flags, rounds, round numbers, dofs and critical values; point statistics
    (relative to max(|T|, 1): T is 1 on average under the null hypothesis) and the final
    round's sigma0 to 1e-9, for every model and kind of sigmas. The
    elimination is the fast step in most rounds (linear models always; the rigid and
    similarity models where the linearisation holds), and the Gauss-Helmert cases
    re-linearise."""
    worst, counts = 0.0, {}
    for i in range(200):
        model, sigmas, source, target = snooping_case(i)
        fast, rounds = snooped(monkeypatch, "downdate", source, target, model)
        slow, reference = snooped(monkeypatch, "refit", source, target, model)
        assert reference.downdates == 0
        where = (i, model, sigmas)
        assert fast.outliers.tolist() == slow.outliers.tolist(), where
        assert fast.snooping_round.tolist() == slow.snooping_round.tolist(), where
        assert rounds.rounds == reference.rounds, where
        assert fast.snooping["rounds"] == slow.snooping["rounds"], where
        for part in ("first_round", "final_round"):
            assert fast.snooping[part]["dof"] == slow.snooping[part]["dof"], where
        diff = max(relative(fast.point_statistic, slow.point_statistic, 1.0),
                   relative(fast.point_test_critical, slow.point_test_critical, 0.0),
                   relative(fast.snooping["final_round"]["sigma0"],
                            slow.snooping["final_round"]["sigma0"], 0.0))
        assert diff <= AGREEMENT, (where, diff)
        worst = max(worst, diff)
        key = (model in ("helmert2d", "affine"), sigmas)
        done = counts.setdefault(key, [0, 0])
        done[0] += rounds.downdates
        done[1] += rounds.refits
    print(f"worst relative difference {worst:.2e}")
    # linear models with fixed weights never re-linearise
    for sigmas in ("none", "isotropic", "per_axis", "correlated"):
        assert counts[True, sigmas][1] == 0 and counts[True, sigmas][0] > 10
    # the Gauss-Helmert weights move with the estimate: it re-linearises
    assert counts[True, "both_sets"][1] > 10
    # the rotation models keep their linearisation in the large sets' chance rejections
    assert counts[False, "none"][0] > 5 and counts[False, "none"][1] > 5


def plane_similarity_residuals(P, Q, W):
    """The residuals of the weighted least squares of ``x' = a x - b y + tx, y' = b x + a y
    + ty`` (linear in a, b, tx, ty) with 2x2 weights ``W``, by numpy lstsq on the
    whitened rows and three rounds of iterative refinement (plain lstsq on the
    coordinates leaves 1e-9 m)."""
    x, y = (P[:, :2] - P[:, :2].mean(axis=0)).T
    one, zero = np.ones_like(x), np.zeros_like(x)
    A = np.stack([np.stack([x, -y, one, zero], 1), np.stack([y, x, zero, one], 1)], 1)
    L = np.linalg.cholesky(W).transpose(0, 2, 1)  # W = L Lᵀ: rows whitened by Lᵀ
    LA = np.einsum("kij,kju->kiu", L, A).reshape(-1, 4)
    v = Q[:, :2] - Q[:, :2].mean(axis=0)
    for _ in range(3):
        v = v - A @ np.linalg.lstsq(LA, np.einsum("kij,kj->ki", L, v).ravel(), rcond=None)[0]
    return v


def test_fits_with_sigmas_per_axis_or_covariances_reach_the_optimum():
    """The plane similarity with sigmas per axis (a Gauss-Newton refinement) and with
    covariances of the reference points (the Gauss-Helmert solve) is linear in its
    parameters: its weighted least squares is one linear solve. The fits of the snooping
    cases, with every point and without the points they flag (the refits of snooping),
    have its residuals to 2e-12 m over 100-200 m: their iterations end at the rounding
    of the coordinates, not at a predicted fall of the cost (which left up to 1e-9 m)."""
    checked = 0
    for i in range(200):
        model, sigmas, source, target = snooping_case(i)
        if model != "helmert2d" or sigmas not in ("per_axis", "correlated"):
            continue
        full = engine.fit(source, target, model=model)
        for rows in (np.arange(len(source)), np.flatnonzero(~full.outliers)):
            s, t = source.subset(rows), target.subset(rows)
            if sigmas == "per_axis":
                W = np.zeros((len(rows), 2, 2))
                W[:, [0, 1], [0, 1]] = t.weights[:, :2]
            else:  # the weights of the plane are those of the X, Y covariances
                W = np.linalg.inv(t.covariance[:, :2, :2])
            fitted = engine.fit(s, t, model=model).residuals[:, :2]
            np.testing.assert_allclose(fitted, plane_similarity_residuals(s.coords, t.coords, W),
                                       rtol=0, atol=2e-12, err_msg=f"case {i}")
            checked += 1
    assert checked == 40


def test_a_nonlinear_elimination_is_refused_beyond_the_criterion():
    """A 6 cm blunder among 12 points over 100 m turns the similarity by about 1e-4 rad:
    even with its Gauss-Newton correction the elimination's statistics then differ from
    the refit's by about 1e-8, and the criterion, which does not understate that, asks
    for the refit."""
    rng = np.random.default_rng(44)
    P = rng.uniform(-50, 50, (12, 3))
    Q = P @ engine.rotations.axis_angle_to_matrix([0.2, 0.1, 1.0], 30.0).T
    Q = Q + rng.normal(0, NOISE, P.shape)
    Q[3] += [0.06, 0.0, 0.0]
    spec = ModelSpec.build("similarity")
    T = fit_module.estimate(P, Q, None, spec, "svd").transform
    param = estimator_module._parametrization(P, Q, None, spec, T)
    curvature = downdate.Curvature(linear=False, turns=True)
    state = downdate.eliminate(downdate.start(param, None, adjust(param, None),
                                              curvature=curvature), 3)
    keep = np.arange(12) != 3
    T2 = fit_module.estimate(P[keep], Q[keep], None, spec, "svd").transform
    refit = adjust(estimator_module._parametrization(P[keep], Q[keep], None, spec, T2), None)
    error = relative(state.adjustment.point_statistic, refit.point_statistic, 1.0)
    measure = downdate.nonlinearity(state)
    assert error > 5e-9               # beyond what the rounds are compared at
    assert measure >= error           # the criterion does not understate it
    assert measure > downdate.RELINEARISE_TOLERANCE


def test_elimination_of_the_affine_model_is_the_refit_with_full_weights():
    """The closed-form elimination in the linear affine model with 3x3 block weights:
    residuals, sigma0, redundancy and point tests equal the refit's (Qxx is in the
    parameters of another centring)."""
    rng = np.random.default_rng(5)
    n = 10
    P = rng.uniform(-20, 20, (n, 3))
    Q = P @ np.array([[1.01, 0.02, 0.0], [0.0, 0.99, 0.01], [0.03, 0.0, 1.0]]).T
    Q = Q + rng.normal(0, 0.003, P.shape)
    L = np.tril(rng.normal(0, 0.3, (n, 3, 3)), -1) + np.eye(3)
    W = L @ L.transpose(0, 2, 1) * 1e5
    param = AffineParametrization(P, Q, None, solve_affine(P, Q, None))
    # the estimate with block weights: one Gauss-Newton step of the linear model is exact
    full = adjust(param, W)
    step = -full.qxx @ np.einsum("kiu,kij,kj->u", param.jacobian(np.zeros(12)), W,
                                 full.residuals)
    base = AffineParametrization(P, Q, None, param.transform(step))
    full = adjust(base, W)
    state = downdate.eliminate(downdate.start(base, W, full), 6)
    keep = np.arange(n) != 6
    sub = AffineParametrization(P[keep], Q[keep], None, base.transform(state.theta))
    refit = adjust(sub, W[keep])
    np.testing.assert_allclose(state.v[keep], refit.residuals, rtol=0, atol=1e-12)
    assert state.adjustment.sigma0 == pytest.approx(refit.sigma0, rel=1e-12)
    assert state.adjustment.dof == refit.dof == 3 * (n - 1) - 12
    np.testing.assert_allclose(state.adjustment.redundancy, refit.redundancy, atol=1e-12)
    np.testing.assert_allclose(state.adjustment.point_statistic, refit.point_statistic,
                               rtol=1e-9)
    # vTPv falls by the point's own Omega_k = v_k' Q_vv,k^-1 v_k (sigma0 = 1 a priori: T d)
    known = adjust(base, W, sigma0_apriori=1.0)
    assert full.vtpv - state.adjustment.vtpv == pytest.approx(
        3 * known.point_statistic[6], rel=1e-9)


def test_elimination_with_weights_per_axis_is_the_dense_least_squares():
    """helmert2d with per-axis sigmas: the eliminated solution is the textbook dense
    weighted least squares of the linearised model without the point, to 1e-12 m."""
    model, sigmas, source, target = snooping_case(10)
    assert (model, sigmas) == ("helmert2d", "per_axis")
    spec = ModelSpec.build(model)
    P, Q, w = source.coords, target.coords, target.weights
    T = fit_module.estimate(P, Q, w, spec, "svd").transform
    param = estimator_module._parametrization(P, Q, w, spec, T)
    full = adjust(param, w)
    k = int(np.nanargmax(full.point_statistic))
    state = downdate.eliminate(downdate.start(param, w, full), k)
    keep = np.arange(len(P)) != k
    u = param.n_params
    J = param.jacobian(np.zeros(u)).reshape(len(P), 2, u)[keep].reshape(-1, u)
    W = w[keep][:, :2].reshape(-1)
    v = full.residuals[keep].reshape(-1)
    step = np.linalg.solve(J.T @ (W[:, None] * J), -(J.T @ (W * v)))
    dense = (v + J @ step).reshape(-1, 2)
    np.testing.assert_allclose(state.v[keep], dense, rtol=0, atol=1e-12)


@pytest.mark.parametrize("method", ["rodrigues", "iterative", "lsq"])
def test_every_method_snoops_as_its_refits(monkeypatch, method):
    """The Rodrigues estimate is not the least-squares optimum with noise, so its rounds
    are refits; the other methods' rounds are eliminations and agree with their refits."""
    eliminated = 0
    for i in (0, 21, 33):  # large rigid and similarity sets with chance rejections
        model, sigmas, source, target = snooping_case(i)
        fast, rounds = snooped(monkeypatch, "downdate", source, target, model, method)
        slow, _ = snooped(monkeypatch, "refit", source, target, model, method)
        assert fast.outliers.tolist() == slow.outliers.tolist()
        assert fast.snooping_round.tolist() == slow.snooping_round.tolist()
        assert relative(fast.point_statistic, slow.point_statistic, 1.0) <= 1e-9
        eliminated += rounds.downdates
    assert (eliminated == 0) == (method == "rodrigues")


@pytest.mark.parametrize("locked", [("tz",), ("rx", "ry")])
def test_locked_parameters_snoop_as_their_refits(monkeypatch, locked):
    """A locked translation carries the rotation's lever arm (its Jacobian does not just
    turn) and a rotation about Z alone turns about that axis: both follow their refits."""
    eliminated = 0
    for i in range(0, 48):
        model, sigmas, source, target = snooping_case(i)
        if model not in ("rigid", "similarity") or sigmas == "both_sets":
            continue
        fast, rounds = snooped(monkeypatch, "downdate", source, target, model, "lsq",
                               locked=locked)
        slow, _ = snooped(monkeypatch, "refit", source, target, model, "lsq", locked=locked)
        assert fast.outliers.tolist() == slow.outliers.tolist(), i
        assert fast.snooping_round.tolist() == slow.snooping_round.tolist(), i
        diff = relative(fast.point_statistic, slow.point_statistic, 1.0)
        assert diff <= AGREEMENT, (i, diff)
        eliminated += rounds.downdates
    assert (eliminated > 0) == (locked == ("rx", "ry"))
