"""The statistical tests: critical values against scipy.stats quantiles, the global test's
verdict at its bounds, the verdicts of one round, and data snooping's rounds driven by
adjustments written out here."""
import importlib

import numpy as np
import pytest
from scipy import optimize
from scipy import stats as sps
from test_statistics import small_case, textbook

from coordfit import engine
from coordfit.engine import statistical_tests
from coordfit.engine.fit import fit
from coordfit.engine.points import PointSet
from coordfit.engine.quantiles import (
    DEFAULT_ALPHA,
    DEFAULT_ALPHA0,
    DEFAULT_BETA0,
    global_bounds,
    noncentrality,
    point_critical,
    point_level,
    tau_critical,
    w_critical,
)
from coordfit.engine.statistical_tests import (
    MAX_SNOOPING_ROUNDS,
    ONE_AT_A_TIME_MAX_POINTS,
    Snooping,
    _nan_as_zero,
    global_test,
    snooping,
    snooping_rounds,
)
from coordfit.engine.stats import Adjustment

fit_module = importlib.import_module("coordfit.engine.fit")


def lambda0(alpha0, beta0):
    return (sps.norm.isf(alpha0 / 2) + sps.norm.ppf(beta0)) ** 2


def alpha_d(d, alpha0, beta0):
    """The level of the d-dimensional test whose power at the 1-D test's lambda0 is beta0,
    found by root finding on scipy's non-central chi-square."""
    lam = lambda0(alpha0, beta0)
    power = lambda a: sps.ncx2.sf(sps.chi2.isf(a, d), d, lam) - beta0  # noqa: E731
    return optimize.brentq(power, 1e-12, 0.5, xtol=1e-16, rtol=1e-13)


def test_the_default_levels_are_baardas():
    assert (DEFAULT_ALPHA, DEFAULT_ALPHA0, DEFAULT_BETA0) == (0.05, 0.001, 0.80)


@pytest.mark.parametrize("alpha0, beta0", [(0.001, 0.80), (0.01, 0.80), (0.05, 0.5),
                                           (0.001, 0.95)])
def test_noncentrality_and_w_critical_are_normal_quantiles(alpha0, beta0):
    assert noncentrality(alpha0, beta0) == pytest.approx(lambda0(alpha0, beta0), rel=1e-12)
    assert w_critical(alpha0) == pytest.approx(sps.norm.isf(alpha0 / 2), rel=1e-12)


def test_the_b_method_lambda0_is_the_published_17_07():
    """Baarda's lambda0 for alpha0 = 0.1 % and beta0 = 80 %: 17.07."""
    assert round(noncentrality(0.001, 0.80), 2) == 17.07


@pytest.mark.parametrize("dof", [2, 3, 5, 17, 200])
@pytest.mark.parametrize("alpha0", [0.001, 0.05])
def test_tau_critical_is_the_root_of_r_times_a_beta_quantile(dof, alpha0):
    """tau² / r ~ Beta(1/2, (r - 1) / 2) (Pope 1976)."""
    expected = np.sqrt(dof * sps.beta.ppf(1 - alpha0, 0.5, (dof - 1) / 2))
    assert tau_critical(alpha0, dof) == pytest.approx(expected, rel=1e-9)


@pytest.mark.parametrize("dof", [1, 0, -3])
def test_tau_critical_below_two_degrees_of_freedom_is_nan(dof):
    assert np.isnan(tau_critical(0.001, dof))


def test_the_one_dimensional_point_level_is_alpha0():
    assert point_level(1, 0.001, 0.80) == 0.001
    assert point_level(1, 0.02, 0.5) == 0.02


@pytest.mark.parametrize("d", [2, 3])
@pytest.mark.parametrize("alpha0, beta0", [(0.001, 0.80), (0.01, 0.9)])
def test_the_point_level_gives_the_same_power_at_the_same_lambda0(d, alpha0, beta0):
    assert point_level(d, alpha0, beta0) == pytest.approx(alpha_d(d, alpha0, beta0),
                                                          rel=1e-8)


@pytest.mark.parametrize("d", [1, 2, 3])
def test_the_a_priori_point_critical_value_is_chi_square_over_d(d):
    level = alpha_d(d, 0.001, 0.80) if d > 1 else 0.001
    assert point_critical(d, 30, 0.001, 0.80, True) == pytest.approx(
        sps.chi2.isf(level, d) / d, rel=1e-8)
    # the degrees of freedom do not enter the a-priori test
    assert point_critical(d, 4, 0.001, 0.80, True) == point_critical(d, 30, 0.001, 0.80, True)


@pytest.mark.parametrize("d, dof", [(1, 2), (2, 3), (3, 4), (3, 11), (2, 40)])
def test_the_a_posteriori_point_critical_value_is_an_f_quantile(d, dof):
    """F(d, dof - d); one degree of freedom left is enough."""
    level = alpha_d(d, 0.001, 0.80) if d > 1 else 0.001
    assert point_critical(d, dof, 0.001, 0.80, False) == pytest.approx(
        sps.f.isf(level, d, dof - d), rel=1e-8)


@pytest.mark.parametrize("d, dof", [(1, 1), (3, 3), (3, 2), (2, 0)])
def test_the_a_posteriori_point_critical_value_without_redundancy_is_nan(d, dof):
    assert np.isnan(point_critical(d, dof, 0.001, 0.80, False))


@pytest.mark.parametrize("dof, alpha", [(1, 0.05), (11, 0.05), (30, 0.01), (400, 0.1)])
def test_the_global_bounds_are_the_two_sided_chi_square_quantiles(dof, alpha):
    lower, upper = global_bounds(dof, alpha)
    assert lower == pytest.approx(sps.chi2.ppf(alpha / 2, dof), rel=1e-10)
    assert upper == pytest.approx(sps.chi2.isf(alpha / 2, dof), rel=1e-10)


def test_the_global_test_takes_vtpv_over_sigma0_squared():
    g = global_test(36.0, 12, 2.0, 0.05)
    assert g == {"statistic": 9.0, "dof": 12, "alpha": 0.05,
                 "lower": pytest.approx(sps.chi2.ppf(0.025, 12), rel=1e-10),
                 "upper": pytest.approx(sps.chi2.isf(0.025, 12), rel=1e-10),
                 "variance_ratio": 0.75, "passed": True,
                 "test": "chi-square of vTPv / sigma0_apriori^2, two-sided"}
    assert type(g["passed"]) is bool


def test_the_global_test_passes_at_its_bounds_and_fails_beyond():
    lower, upper = global_bounds(7, 0.05)
    assert global_test(lower, 7, 1.0, 0.05)["passed"] is True
    assert global_test(upper, 7, 1.0, 0.05)["passed"] is True
    assert global_test(np.nextafter(lower, 0), 7, 1.0, 0.05)["passed"] is False
    assert global_test(np.nextafter(upper, np.inf), 7, 1.0, 0.05)["passed"] is False
    # too small a vTPv fails as well (two-sided)
    assert global_test(0.1, 7, 1.0, 0.05)["passed"] is False


def test_one_degree_of_freedom_is_enough_for_the_global_test():
    g = global_test(2.0, 1, 1.0, 0.05)
    assert g["dof"] == 1 and g["statistic"] == 2.0 and g["passed"] is True
    assert g["upper"] == pytest.approx(sps.chi2.isf(0.025, 1), rel=1e-10)


@pytest.mark.parametrize("dof", [0, -1])
def test_no_global_test_without_redundancy(dof):
    assert global_test(3.0, dof, 1.0, 0.05) is None


def adjustment(stat, dof, sigma0_apriori=None, sigma0=1.0, vtpv=None):
    """An adjustment with the given point statistics (what snooping reads)."""
    stat = np.asarray(stat, dtype=float)
    n = len(stat)
    return Adjustment(dof=dof, sigma0=sigma0, cov=np.zeros((0, 0)), standardized=None,
                      qxx=np.zeros((0, 0)), redundancy=np.zeros((n, 3)),
                      point_statistic=stat, residuals=np.zeros((n, 3)),
                      vtpv=float(dof) if vtpv is None else vtpv,
                      sigma0_apriori=sigma0_apriori)


def test_one_round_with_a_priori_sigma0_is_the_w_test_and_the_chi_square_point_test():
    crit = sps.chi2.isf(alpha_d(3, 0.001, 0.8), 3) / 3
    adj = adjustment([0.5, crit * 1.001, np.nan, crit * 0.999, np.inf], 20, sigma0_apriori=1.0)
    tests = snooping(adj, 3, 0.001, 0.80)
    assert tests["w_kind"] == "w"
    assert tests["w_critical"] == pytest.approx(sps.norm.isf(0.0005), rel=1e-12)
    assert tests["point_critical"] == pytest.approx(crit, rel=1e-8)
    assert tests["outlier"].tolist() == [False, True, False, False, True]


def test_one_round_without_sigma0_is_the_tau_test_and_the_f_point_test():
    crit = sps.f.isf(alpha_d(2, 0.01, 0.8), 2, 9 - 2)
    adj = adjustment([crit * 1.01, 0.1, crit * 0.99], 9)
    tests = snooping(adj, 2, 0.01, 0.80)
    assert tests["w_kind"] == "tau"
    assert tests["w_critical"] == pytest.approx(
        np.sqrt(9 * sps.beta.ppf(0.99, 0.5, 4.0)), rel=1e-9)
    assert tests["point_critical"] == pytest.approx(crit, rel=1e-8)
    assert tests["outlier"].tolist() == [True, False, False]


def test_one_round_without_redundancy_rejects_nothing():
    tests = snooping(adjustment([5.0, 1e9], 0, sigma0_apriori=1.0), 3, 0.001, 0.8)
    assert np.isnan(tests["point_critical"])
    assert tests["outlier"].tolist() == [False, False]


def test_nan_as_zero_keeps_infinities():
    np.testing.assert_array_equal(_nan_as_zero(np.array([np.nan, np.inf, -np.inf, 2.5])),
                                  [0.0, np.inf, -np.inf, 2.5])


def test_a_single_round_keeps_the_full_adjustments_statistics():
    adj = adjustment([1.0, 9.0, 2.0], 6, sigma0_apriori=1.0, sigma0=1.3, vtpv=10.14)
    tests = {"w_kind": "w", "w_critical": 3.29, "point_critical": 4.5,
             "outlier": np.array([False, True, False])}
    s = Snooping.single(adj, tests)
    assert s.flags.tolist() == [False, True, False] and s.flags.dtype == bool
    assert s.statistic.tolist() == [1.0, 9.0, 2.0]
    assert s.critical.tolist() == [4.5, 4.5, 4.5]
    assert s.round.tolist() == [1, 1, 1] and s.round.dtype == int
    assert s.first == s.final == (1.3, 10.14, 6)
    assert (s.rounds, s.note, s.downdates, s.refits) == (1, "", 0, 0)
    # copies: the adjustment's arrays are not changed by later rounds
    s.statistic[0] = 99.0
    s.flags[0] = True
    assert adj.point_statistic[0] == 1.0 and not tests["outlier"][0]


def test_a_single_round_from_plain_lists_holds_booleans_and_floats():
    """Verdicts given as 0/1 and integer statistics become boolean flags and float
    statistics."""
    adj = adjustment([1, 9, 2], 6)
    adj.point_statistic = [1, 9, 2]
    s = Snooping.single(adj, {"w_kind": "w", "w_critical": 3.29, "point_critical": 4.0,
                              "outlier": [0, 1, 0]})
    assert s.flags.dtype == bool and s.flags.tolist() == [False, True, False]
    assert s.statistic.dtype == float and s.statistic.tolist() == [1.0, 9.0, 2.0]


def test_the_summary_gives_the_first_and_final_rounds_with_their_global_tests():
    s = Snooping(np.zeros(2, bool), np.zeros(2), np.zeros(2), np.ones(2, int),
                 first=(1.5, 27.0, 12), final=(1.1, 9.68, 8), rounds=2)
    out = s.summary(1.0, 0.05)
    assert out == {"rounds": 2,
                   "first_round": {"round": 1, "sigma0": 1.5, "dof": 12,
                                   "global_test": global_test(27.0, 12, 1.0, 0.05)},
                   "final_round": {"round": 2, "sigma0": 1.1, "dof": 8,
                                   "global_test": global_test(9.68, 8, 1.0, 0.05)}}
    assert out["first_round"]["global_test"]["statistic"] == 27.0
    assert out["final_round"]["global_test"]["statistic"] == 9.68
    assert s.summary(2.0, 0.05)["final_round"]["global_test"]["statistic"] == 9.68 / 4
    plain = s.summary(None, 0.05)
    assert plain["first_round"]["global_test"] is None
    assert plain["final_round"]["global_test"] is None


def f_crit(d, dof):
    return sps.f.isf(alpha_d(d, 0.001, 0.8), d, dof - d)


def test_snooping_rounds_flag_one_point_a_round_until_none_is_rejected():
    """Round 1 flags the largest rejected point; the next round's statistics are those of
    the adjustment without it, with that adjustment's critical value; each point keeps
    the round that decided it."""
    n_dof = 30
    c1 = f_crit(3, n_dof)
    full = adjustment([1.0, 50.0, 30.0, 2.0, np.nan], n_dof, sigma0=2.0, vtpv=120.0)
    tests = snooping(full, 3, 0.001, 0.8)
    subs = {1: adjustment([1.0, 40.0, 2.0, 0.5], 27, sigma0=1.5, vtpv=60.75),
            2: adjustment([1.5, 2.5, 0.25], 24, sigma0=1.1, vtpv=29.04)}
    calls = []

    def without(k, keep):
        calls.append((k, keep.tolist()))
        return subs[k]

    out = snooping_rounds(full, tests, 3, 0.001, 0.8, without)
    assert calls == [(1, [True, False, True, True, True]),
                     (2, [True, False, False, True, True])]
    c2, c3 = f_crit(3, 27), f_crit(3, 24)
    assert out.flags.tolist() == [False, True, True, False, False]
    np.testing.assert_allclose(out.statistic, [1.5, 50.0, 40.0, 2.5, 0.25])
    np.testing.assert_allclose(out.critical, [c3, c1, c2, c3, c3], rtol=1e-8)
    assert out.round.tolist() == [3, 1, 2, 3, 3]
    assert out.rounds == 3
    assert out.first == (2.0, 120.0, 30) and out.final == (1.1, 29.04, 24)
    assert out.note == ""


def test_snooping_rounds_without_a_rejection_are_one_round():
    full = adjustment([1.0, 2.0, 0.5], 20)

    def without(k, keep):
        raise AssertionError("no round without a point")

    out = snooping_rounds(full, snooping(full, 3, 0.001, 0.8), 3, 0.001, 0.8, without)
    assert out.flags.tolist() == [False, False, False] and out.rounds == 1
    assert out.round.tolist() == [1, 1, 1]


def test_a_statistic_at_the_critical_value_is_not_rejected():
    c = point_critical(3, 20, 0.001, 0.8, True)
    full = adjustment([c, 0.5, np.nextafter(c, 0)], 20, sigma0_apriori=1.0)
    tests = snooping(full, 3, 0.001, 0.8)
    assert tests["point_critical"] == c and tests["outlier"].tolist() == [False] * 3

    def without(k, keep):
        raise AssertionError("nothing is rejected")

    out = snooping_rounds(full, tests, 3, 0.001, 0.8, without)
    assert out.flags.tolist() == [False] * 3 and out.rounds == 1


def test_snooping_ends_where_the_points_left_cannot_be_adjusted():
    full = adjustment([1.0, 50.0, 60.0], 20)
    out = snooping_rounds(full, snooping(full, 3, 0.001, 0.8), 3, 0.001, 0.8,
                          lambda k, keep: None)
    # only the largest is flagged: without it nothing can be tested
    assert out.flags.tolist() == [False, False, True]
    assert out.round.tolist() == [1, 1, 1] and out.rounds == 1
    np.testing.assert_allclose(out.statistic, [1.0, 50.0, 60.0])


@pytest.mark.parametrize("sub_dof, rounds", [(3, 1), (4, 2)])
def test_snooping_ends_where_the_points_left_have_no_more_redundancy_than_one_point(
        sub_dof, rounds):
    """A round whose adjustment has dof <= d ends snooping (its F test has no
    denominator); one degree of freedom more goes on."""
    full = adjustment([1.0, 50.0, 2.0], 20)
    sub = adjustment([1.0, 2.0], sub_dof)
    out = snooping_rounds(full, snooping(full, 3, 0.001, 0.8), 3, 0.001, 0.8,
                          lambda k, keep: sub)
    assert out.rounds == rounds
    assert out.flags.tolist() == [False, True, False]
    assert out.round.tolist() == [rounds, 1, rounds]


def test_snooping_stops_after_twenty_rounds_and_flags_the_rest_still_rejected():
    n = 26
    full = adjustment(np.full(n, 1e6) + np.arange(n), 100, sigma0_apriori=1.0)
    # a statistic at the critical value itself is not rejected: the test is T > c
    at_bound = point_critical(3, 100, 0.001, 0.8, True)

    def without(k, keep):
        stat = np.full(keep.sum(), 1e6) + np.flatnonzero(keep)
        stat[-1] = at_bound  # the last point is not rejected in any later round
        return adjustment(stat, 100 - 3 * (n - keep.sum()), sigma0_apriori=1.0)

    out = snooping_rounds(full, snooping(full, 3, 0.001, 0.8), 3, 0.001, 0.8, without)
    assert MAX_SNOOPING_ROUNDS == 20
    assert out.rounds == 21
    # round 1 flags point 25, rounds 2..20 the points 23 down to 5, and the five points
    # 0..4 still rejected after round 20 are flagged in "round 21"; point 24 stays clean
    expected = np.full(n, 21)
    expected[25] = 1
    expected[5:24] = np.arange(20, 1, -1)
    assert out.round.tolist() == expected.tolist()
    assert out.flags.tolist() == [i != 24 for i in range(n)]
    assert out.statistic[24] == at_bound and out.statistic[0] == 1e6
    assert out.note == ("data snooping stopped after 20 rounds; the 5 points still "
                        "rejected then are flagged as well")


@pytest.mark.parametrize("n, rounds", [(2000, 3), (2001, 1)])
def test_above_two_thousand_points_snooping_flags_in_one_pass(n, rounds):
    """Up to 2,000 points one point a round; above, every point rejected by the full
    adjustment's test is flagged in its one round."""
    rng = np.random.default_rng(0)
    P = rng.uniform(-500, 500, (n, 3))
    Q = P + [1.0, 2.0, 3.0] + rng.normal(0, 0.0002, (n, 3))  # no chance rejection
    Q[[7, 1500]] += [[0.5, 0.0, 0.0], [0.0, 0.0, -0.4]]
    s = np.full(n, 0.001)
    result = fit(PointSet.from_array(P), PointSet.from_array(Q, sigmas=s), model="translation")
    assert ONE_AT_A_TIME_MAX_POINTS == 2000
    assert np.flatnonzero(result.outliers).tolist() == [7, 1500]
    assert result.snooping["rounds"] == rounds
    assert sorted(result.snooping_round[[7, 1500]].tolist()) == ([1, 2] if rounds == 3
                                                                 else [1, 1])
    assert set(np.delete(result.snooping_round, [7, 1500]).tolist()) == {rounds}


def helmert_vector(result):
    h = result.transform.helmert("position_vector")
    return np.array([h["tx"], h["ty"], h["tz"], h["rx_arcsec"], h["ry_arcsec"], h["rz_arcsec"],
                     h["ds_ppm"]])


@pytest.mark.parametrize("method", ["svd", "rodrigues", "lsq"])
def test_later_rounds_with_a_known_sigma0_are_the_adjustments_without_the_flagged(method):
    """Stated sigmas: every round tests against F(3, inf) (the a-priori sigma0 stays),
    the second blunder is judged by the adjustment without the first, the other points by
    the one without both: the fits of those points, and for the least-squares methods the
    dense textbook's statistics at their estimates (the Rodrigues closed form is no
    least-squares estimate, so the textbook's linearisation at it differs)."""
    P, Q, sig = small_case(seed=5, n=10)
    Q[2] += [0.08, 0.0, 0.0]
    Q[6] += [0.0, 0.0, -0.025]
    src = engine.PointSet.from_array(P)
    dst = engine.PointSet.from_array(Q, names=src.names, sigmas=sig)
    result = engine.fit(src, dst, model="similarity", method=method)
    assert result.outliers.tolist() == [k in (2, 6) for k in range(10)]
    assert result.snooping_round[2] == 1 and result.snooping_round[6] == 2
    crit = sps.chi2.isf(alpha_d(3, 0.001, 0.8), 3) / 3
    np.testing.assert_allclose(result.point_test_critical, crit, rtol=1e-8)
    without_2 = [k for k in range(10) if k != 2]
    sub = engine.fit(src.subset(without_2), dst.subset(without_2), model="similarity",
                     method=method)
    assert result.point_statistic[6] == pytest.approx(sub.point_statistic[5], rel=1e-8)
    keep = [k for k in range(10) if k not in (2, 6)]
    clean = engine.fit(src.subset(keep), dst.subset(keep), model="similarity", method=method)
    np.testing.assert_allclose(result.point_statistic[keep], clean.point_statistic, rtol=1e-8)
    if method != "rodrigues":
        ref = textbook(P[without_2], Q[without_2], 1 / sig[without_2] ** 2,
                       helmert_vector(sub), 1.0)
        assert result.point_statistic[6] == pytest.approx(ref["point"][5], rel=1e-5)
        ref = textbook(P[keep], Q[keep], 1 / sig[keep] ** 2, helmert_vector(clean), 1.0)
        np.testing.assert_allclose(result.point_statistic[keep], ref["point"], rtol=1e-5)
    assert set(result.snooping_round[keep]) == {3}
    assert result.snooping["final_round"]["dof"] == 3 * 8 - 7


def captured_snooping(monkeypatch, source, target, **options):
    """The fit, the arguments of its data snooping and the Snooping record it returned."""
    seen = []
    loop = fit_module._iterative_snooping

    def recorded(*args):
        seen.append((args, loop(*args)))
        return seen[-1][1]

    monkeypatch.setattr(fit_module, "_iterative_snooping", recorded)
    result = engine.fit(source, target, **options)
    return result, seen[-1][0], seen[-1][1]


def two_blunder_affine(n=12):
    rng = np.random.default_rng(17)
    P = rng.uniform(-50, 50, (n, 3))
    A = np.array([[1.001, 0.002, 0.0], [-0.001, 0.999, 0.003], [0.0, 0.001, 1.002]])
    Q = P @ A.T + [5.0, -3.0, 1.0] + rng.normal(0, 0.002, (n, 3))
    Q[4] += [0.1, 0.0, 0.0]
    Q[9] += [0.0, -0.05, 0.03]
    return engine.PointSet.from_array(P), engine.PointSet.from_array(Q)


def test_the_rounds_of_a_linear_model_are_eliminations(monkeypatch):
    """The default step eliminates the flagged point in closed form: a linear model
    (affine, fixed weights) never refits."""
    src, dst = two_blunder_affine()
    result, _, rounds = captured_snooping(monkeypatch, src, dst, model="affine")
    assert result.outliers.tolist() == [k in (4, 9) for k in range(12)]
    assert rounds.rounds == 3
    assert (rounds.downdates, rounds.refits) == (2, 0)


@pytest.mark.parametrize("step, counts", [("refit", (0, 1)), ("downdate", (1, 0)),
                                          (None, (1, 0))])
def test_the_step_of_a_round_is_the_one_asked_for(monkeypatch, step, counts):
    """``step`` chooses how a round's adjustment is found (None: the module's default,
    the elimination); both give the adjustment without the point."""
    src, dst = two_blunder_affine()
    result, args, _ = captured_snooping(monkeypatch, src, dst, model="affine")
    estimator, spec, solution, adjustment, tests, sigma0_apriori, alpha0, beta0 = args
    rounds = statistical_tests.SnoopingRounds(estimator, spec, solution, adjustment,
                                              sigma0_apriori, noncentrality(alpha0, beta0),
                                              step=step)
    keep = np.arange(12) != 4
    sub = rounds.without(4, keep)
    assert (rounds.downdates, rounds.refits) == counts
    # the fit of those points, its first round (no snooping of its own)
    clean = engine.fit(src.subset(np.flatnonzero(keep)), dst.subset(np.flatnonzero(keep)),
                       model="affine", outlier_threshold=1e9)
    np.testing.assert_allclose(sub.point_statistic, clean.point_statistic, rtol=1e-8)
    assert sub.dof == clean.dof == 3 * 11 - 12


def blunder_pair(model, both_sets=False, n=12, seed=23, turned=True):
    """``n`` points over 100 m, 2 mm noise, blunders of 80 mm at point 3 and 30 mm at
    point 8 (the plane model's in the plane); sigmas of the reference points, and of the
    measured ones too with ``both_sets`` (the Gauss-Helmert model); ``turned``: the
    truth turns by 20 arc-minutes."""
    rng = np.random.default_rng(seed)
    P = rng.uniform(-50, 50, (n, 3)) + [1000.0, 2000.0, 100.0]
    tz, rx, ry = (0.0, 0.0, 0.0) if model == "helmert2d" else (2.0, 3.0, -2.0)
    rx, ry, rz = (rx, ry, 1200.0) if turned else (0.0, 0.0, 0.0)
    truth = engine.SimilarityTransform.from_helmert(10.0, -5.0, tz, rx, ry, rz, 15.0)
    Q = truth(P) + rng.normal(0, 0.002, P.shape)
    Q[3] += [0.08, 0.0, 0.0]
    Q[8] += [0.0, 0.03, 0.0]
    source = {"sigmas": np.full(n, 0.001)} if both_sets else {}
    return (engine.PointSet.from_array(P, **source),
            engine.PointSet.from_array(Q, sigmas=np.full(n, 0.002)))


def round_statistics(src, dst, keep, **options):
    """The point statistics of the fit of the points ``keep`` alone, without its own
    snooping rounds."""
    keep = np.flatnonzero(keep)
    return engine.fit(src.subset(keep), dst.subset(keep), outlier_threshold=1e9,
                      **options).point_statistic


@pytest.mark.parametrize("model, options, counts", [
    ("helmert2d", {}, (2, 0)),                                   # linear in its parameters
    ("similarity", {"locked": ("rx", "ry", "rz")}, (2, 0)),      # no rotation: linear
    ("affine", {}, (2, 0)),
    ("similarity", {}, None),
    ("rigid", {"method": "lsq"}, None),
])
def test_snooping_rounds_are_the_adjustments_without_the_flagged_points(
        monkeypatch, model, options, counts):
    """Round 2 judges the second blunder by the adjustment without the first, round 3 the
    others by the one without both: those fits' statistics to 1e-9; models linear in
    their parameters get there by elimination alone."""
    src, dst = blunder_pair(model, turned="locked" not in options)
    result, _, rounds = captured_snooping(monkeypatch, src, dst, model=model, **options)
    n = len(result.outliers)
    assert result.outliers.tolist() == [k in (3, 8) for k in range(n)]
    assert result.snooping_round[3] == 1 and result.snooping_round[8] == 2
    without_3 = np.arange(n) != 3
    second = round_statistics(src, dst, without_3, model=model, **options)
    assert result.point_statistic[8] == pytest.approx(second[7], rel=1e-9)
    keep = without_3 & (np.arange(n) != 8)
    np.testing.assert_allclose(result.point_statistic[keep],
                               round_statistics(src, dst, keep, model=model, **options),
                               rtol=1e-9)
    if counts is not None:
        assert (rounds.downdates, rounds.refits) == counts


@pytest.mark.parametrize("model", ["helmert2d", "affine", "similarity"])
def test_snooping_rounds_with_errors_in_both_sets_follow_the_moving_weights(
        monkeypatch, model):
    """The Gauss-Helmert weights move with the estimate: each round is the adjustment
    without the flagged points all the same (to 1e-9)."""
    src, dst = blunder_pair(model, both_sets=True)
    result, _, rounds = captured_snooping(monkeypatch, src, dst, model=model)
    n = len(result.outliers)
    assert result.outliers.tolist() == [k in (3, 8) for k in range(n)]
    without_3 = np.arange(n) != 3
    second = round_statistics(src, dst, without_3, model=model)
    assert result.point_statistic[8] == pytest.approx(second[7], rel=1e-9)
    keep = without_3 & (np.arange(n) != 8)
    np.testing.assert_allclose(result.point_statistic[keep],
                               round_statistics(src, dst, keep, model=model), rtol=1e-9)


def large_case(sigmas="isotropic", both_sets=False, tz=2.0, noise=0.3, n=400, seed=3,
               first=0.08):
    """``n`` points over 200 m, blunders of ``first`` (80 mm) at point 30 and 30 mm at
    point 300; noise of ``noise`` times the stated sigmas (none: 2 mm)."""
    rng = np.random.default_rng(seed)
    P = rng.uniform(-100, 100, (n, 3)) + [1000.0, 2000.0, 100.0]
    truth = engine.SimilarityTransform.from_helmert(10.0, -5.0, tz, 3.0, -2.0, 1200.0, 15.0)
    sig = rng.uniform(0.0015, 0.003, n)
    Q = truth(P) + rng.normal(size=(n, 3)) * (sig[:, None] * noise if sigmas else 0.002)
    Q[30] += [first, 0.0, 0.0]
    Q[300] += [0.0, 0.0, 0.03]
    target = ({} if not sigmas else {"sigmas": sig} if sigmas == "isotropic"
              else {"sigmas": np.column_stack([sig, 1.5 * sig, 0.7 * sig])})
    source = {"sigmas": sig / 2} if both_sets else {}
    return engine.PointSet.from_array(P, **source), engine.PointSet.from_array(Q, **target)


@pytest.mark.parametrize("case, options, counts", [
    ({}, {"model": "similarity"}, (2, 0)),
    ({}, {"model": "similarity", "method": "rodrigues"}, (0, 2)),
    ({}, {"model": "rigid"}, (2, 0)),
    # a blunder of a metre turns the estimate beyond the linearisation: a refit, from
    # which the next round eliminates again
    ({"first": 1.0}, {"model": "similarity"}, (1, 1)),
    ({"sigmas": None, "seed": 12}, {"model": "similarity"}, (2, 0)),
    ({"sigmas": "per_axis"}, {"model": "similarity"}, (0, 2)),
    ({"tz": 0.0}, {"model": "similarity", "locked": ("tz",), "method": "lsq"}, (0, 2)),
    ({"both_sets": True}, {"model": "similarity"}, (0, 2)),
])
def test_a_large_fit_snoops_by_elimination_where_the_jacobian_turns(monkeypatch, case,
                                                                    options, counts):
    """400 points: one point hardly moves the rotation, so the rounds of a least-squares
    rigid or similarity fit with isotropic weights (or none) and free translations are
    eliminations, the Jacobian turned with the estimate; per-axis weights, a held
    translation or errors in both sets take refits, as does the Rodrigues closed form (no
    least-squares estimate). Either way each round is the fit without the flagged points
    (to 1e-9 of max(T, 1): T is 1 on average for a good point)."""
    src, dst = large_case(**case)
    result, _, rounds = captured_snooping(monkeypatch, src, dst, **options)
    n = len(result.outliers)
    assert np.flatnonzero(result.outliers).tolist() == [30, 300]
    assert (rounds.downdates, rounds.refits) == counts
    without_30 = np.arange(n) != 30
    second = round_statistics(src, dst, without_30, **options)
    assert result.point_statistic[300] == pytest.approx(second[299], rel=1e-9, abs=1e-9)
    keep = without_30 & (np.arange(n) != 300)
    np.testing.assert_allclose(result.point_statistic[keep],
                               round_statistics(src, dst, keep, **options),
                               rtol=1e-9, atol=1e-9)


def test_a_refined_rodrigues_estimate_snoops_by_elimination(monkeypatch):
    """With per-axis sigmas the Rodrigues closed form is refined to the least-squares
    optimum, so a round may be an elimination: here the blunder sits at the centroid of
    the others, and taking it out moves no rotation."""
    n = 30
    rng = np.random.default_rng(5)
    P = rng.uniform(-50, 50, (n, 3)) + [1000.0, 2000.0, 100.0]
    P[7] = np.delete(P, 7, axis=0).mean(axis=0)
    truth = engine.SimilarityTransform.from_helmert(10.0, -5.0, 2.0, 3.0, -2.0, 1200.0, 15.0)
    Q = truth(P) + rng.normal(size=(n, 3)) * 0.0005
    Q[7] += [0.05, -0.02, 0.03]
    sig = np.tile([0.002, 0.003, 0.0014], (n, 1))
    src, dst = engine.PointSet.from_array(P), engine.PointSet.from_array(Q, sigmas=sig)
    options = {"model": "similarity", "method": "rodrigues"}
    result, _, rounds = captured_snooping(monkeypatch, src, dst, **options)
    assert np.flatnonzero(result.outliers).tolist() == [7]
    assert (rounds.downdates, rounds.refits) == (1, 0)
    keep = np.arange(n) != 7
    np.testing.assert_allclose(result.point_statistic[keep],
                               round_statistics(src, dst, keep, **options),
                               rtol=1e-9, atol=1e-9)


def test_an_affine_fit_with_covariances_snoops_by_elimination(monkeypatch):
    """Full covariances of the reference points (a 3x3 weight per point): the affine
    model is linear in its parameters, so its rounds are eliminations, each the fit
    without the flagged points."""
    src, dst = two_blunder_affine()
    n = len(dst.coords)
    rng = np.random.default_rng(4)
    L = np.tril(rng.normal(0, 0.4, (n, 3, 3)), -1) + np.eye(3)
    dst = engine.PointSet.from_array(dst.coords, covariances=L @ L.transpose(0, 2, 1) * 4e-6)
    result, _, rounds = captured_snooping(monkeypatch, src, dst, model="affine")
    assert np.flatnonzero(result.outliers).tolist() == [4, 9]
    assert (rounds.downdates, rounds.refits) == (2, 0)
    keep = ~np.isin(np.arange(n), [4, 9])
    np.testing.assert_allclose(result.point_statistic[keep],
                               round_statistics(src, dst, keep, model="affine"),
                               rtol=1e-9, atol=1e-9)


def test_one_degree_of_freedom_gives_an_a_priori_point_test():
    """With sigma0 known the point test needs no redundancy beyond one degree of
    freedom: chi-square of one degree at alpha0."""
    tests = snooping(adjustment([12.0, 0.5], 1, sigma0_apriori=1.0), 1, 0.001, 0.8)
    assert tests["point_critical"] == pytest.approx(sps.chi2.isf(0.001, 1), rel=1e-9)
    assert tests["outlier"].tolist() == [True, False]
