"""Robust reweighting: the weight functions, the robust scale, the Danish start, and whole
reweighted translation fits against an independent reweighting written out here (each
point tested against the weighted mean of the others)."""
import warnings
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.stats import norm

from coordfit.engine import robust
from coordfit.engine.errors import InputError
from coordfit.engine.fit import fit
from coordfit.engine.points import PointSet
from coordfit.engine.robust import (
    DANISH_C,
    FLOOR,
    HUBER_K,
    MAD_CONSISTENCY,
    MAX_ROUNDS,
    danish_weights,
    huber_weights,
    reweighted,
    robust_scale,
    taken_out,
)


def test_the_constants_are_the_published_ones():
    """Huber's k = 1.5, Danish c = 2, the floor 1e-12, 50 rounds, and 1 / Phi^-1(3/4)."""
    assert (HUBER_K, DANISH_C, FLOOR, MAX_ROUNDS) == (1.5, 2.0, 1e-12, 50)
    assert MAD_CONSISTENCY == pytest.approx(1 / norm.ppf(0.75), rel=1e-15)


def test_huber_weights_are_one_within_k_and_k_over_e_beyond():
    e = np.array([0.0, 1.0, 1.5, -1.5, 1.5000001, 3.0, -6.0, 1e300])
    expected = [1.0, 1.0, 1.0, 1.0, 1.5 / 1.5000001, 0.5, 0.25, 1.5e-300]
    np.testing.assert_allclose(huber_weights(e), expected, rtol=1e-15)
    np.testing.assert_allclose(huber_weights(np.array([0.5, 2.0, -4.0]), k=1.0),
                               [1.0, 0.5, 0.25], rtol=1e-15)
    # a constant below 1: k / e for e between k and 1 as well
    np.testing.assert_allclose(huber_weights(np.array([0.25, 0.8]), k=0.5), [1.0, 0.625],
                               rtol=1e-15)


def test_danish_weights_are_one_within_c_and_fall_as_exp_beyond():
    e = np.array([0.0, 2.0, -2.0, 2.5, -3.0, 4.0, 8.0])
    expected = [1.0, 1.0, 1.0, np.exp(1 - 1.5625), np.exp(1 - 2.25), np.exp(-3.0),
                np.exp(-15.0)]
    np.testing.assert_allclose(danish_weights(e), expected, rtol=1e-14)
    np.testing.assert_allclose(danish_weights(np.array([1.0, 3.0]), c=1.0),
                               [1.0, np.exp(-8.0)], rtol=1e-14)


def test_danish_weights_are_continuous_at_c():
    above = danish_weights(np.array([2.0 * (1 + 1e-9)]))[0]
    assert above == pytest.approx(1.0, abs=1e-8) and above < 1.0


def test_robust_scale_is_the_consistent_mad_of_the_finite_components():
    u = np.array([[-1.0, 0.5, np.nan], [2.0, -100.0, np.inf]])
    assert robust_scale(u) == pytest.approx(1.482602218505602 * 1.5, rel=1e-15)
    assert robust_scale(np.array([-3.0])) == pytest.approx(1.482602218505602 * 3.0)
    # a missing component (None) is skipped as NaN is
    assert robust_scale([-1.0, None, 2.0, 0.5]) == pytest.approx(1.482602218505602, rel=1e-15)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no empty-slice warning: NaN, quietly
        assert np.isnan(robust_scale(np.array([np.nan, np.inf])))
        assert np.isnan(robust_scale(np.array([])))


# taken_out(e, factor, constant, dof, dims): the Danish start with a known scale


def test_the_start_takes_out_the_largest_e_while_more_than_half_lie_beyond():
    e = np.array([9.0, 30.0, 12.0, 5.0, 1.0])
    assert taken_out(e, np.ones(5), 2.0, 30, 3) == 1
    # a point taken out already is passed over
    assert taken_out(e, np.array([1.0, 1e-12, 1.0, 1.0, 1.0]), 2.0, 30, 3) == 2


def test_the_start_ends_when_half_or_fewer_lie_beyond():
    """Beyond means strictly above the constant, and exactly half is not more than half."""
    assert taken_out(np.array([3.0, 3.0, 1.0, 1.0]), np.ones(4), 2.0, 30, 3) is None
    assert taken_out(np.array([3.0, 3.0, 2.0, 1.0]), np.ones(4), 2.0, 30, 3) is None
    assert taken_out(np.array([3.0, 3.0, 2.5, 1.0]), np.ones(4), 2.0, 30, 3) == 0


def test_the_start_takes_out_fewer_than_half_of_the_points():
    """With n = 6 at most two are taken out: a third would make half of them."""
    e = np.full(6, 10.0) + np.arange(6)
    assert taken_out(e, np.array([1, 1, 1, 1, 1e-12, 1.0]), 2.0, 100, 3) == 5
    assert taken_out(e, np.array([1, 1, 1, 1, 1e-12, 1e-12]), 2.0, 100, 3) is None
    # n = 7: three may go (2 * 3 < 7), not a fourth
    e = np.full(7, 10.0) + np.arange(7)
    assert taken_out(e, np.array([1, 1, 1, 1, 1e-12, 1e-12, 1.0]), 2.0, 100, 3) == 6
    assert taken_out(e, np.array([1, 1, 1, 1e-12, 1e-12, 1e-12, 1.0]), 2.0, 100, 3) is None


def test_the_start_keeps_a_redundancy_of_dims():
    """After taking out ``k`` points of ``dims`` observations each, ``dof - dims k`` must
    stay at least ``dims``."""
    e = np.full(10, 10.0)
    assert taken_out(e, np.ones(10), 2.0, 6, 3) == 0       # 6 - 3 = 3 >= 3
    assert taken_out(e, np.ones(10), 2.0, 5, 3) is None    # 5 - 3 = 2 < 3
    one_out = np.r_[1e-12, np.ones(9)]
    assert taken_out(e, one_out, 2.0, 9, 3) == 1           # 9 - 6 = 3
    assert taken_out(e, one_out, 2.0, 8, 3) is None        # 8 - 6 = 2
    assert taken_out(e, np.ones(10), 2.0, 2, 1) == 0       # 2 - 1 = 1 >= 1


def test_an_unknown_method_is_refused():
    with pytest.raises(InputError) as caught:
        reweighted(None, None, "tukey")
    assert str(caught.value) == "unknown robust method 'tukey': choose one of huber, danish"


# whole reweighted fits of the translation model, against a reweighting written here


def independent(P, Q, sigma, kind, scale):
    """The reweighting of the translation model: each point's test quantity is that of
    ``d_k = Q_k - P_k`` against the weighted mean of the others, ``t_(-k)``, with
    variance ``s_k² + 1 / F_(-k)`` (``F`` the sum of the others' weights times their
    factors); ``e = sqrt(Omega / 3) / scale`` with ``scale`` the known sigma0 or the
    consistent MAD of the components. Returns (factors, rounds, translation, scale)."""
    d = Q - P
    n = len(d)
    w = 1.0 / sigma ** 2
    weigh = {"huber": lambda e: np.where(e <= 1.5, 1.0, 1.5 / e),
             "danish": lambda e: np.where(e <= 2.0, 1.0, np.exp(1.0 - (e / 2.0) ** 2))}[kind]
    f = np.ones(n)
    starting = kind == "danish" and scale is not None
    rounds = 0
    while rounds < 50:
        rounds += 1
        u = np.empty((n, 3))
        for k in range(n):
            others = np.arange(n) != k
            F = np.sum(f[others] * w[others])
            t = (f[others] * w[others]) @ d[others] / F
            u[k] = (d[k] - t) / np.sqrt(1.0 / w[k] + 1.0 / F)
        s = 1.482602218505602 * np.median(np.abs(u)) if scale is None else scale
        e = np.sqrt(np.sum(u * u, axis=1) / 3.0) / s
        if starting:
            out = np.count_nonzero(f < 1.0)
            if (np.count_nonzero(e > 2.0) * 2 > n and 2 * (out + 1) < n
                    and (3 * n - 3) - 3 * (out + 1) >= 3):
                f = f.copy()
                f[np.argmax(np.where(f < 1.0, -np.inf, e))] = 1e-12
                continue
            starting = False
        new = np.maximum(weigh(e), 1e-12)
        done = np.max(np.abs(new - f)) < 1e-6
        f = new
        if done:
            break
    return f, rounds, (f * w) @ d / np.sum(f * w), s


def translation_case(n, seed, blunders, sigma=0.003):
    rng = np.random.default_rng(seed)
    P = rng.uniform(-50, 50, (n, 3))
    s = rng.uniform(0.5, 1.5, n) * sigma
    Q = P + [12.0, -7.0, 3.0] + rng.normal(size=(n, 3)) * s[:, None]
    for k, size in blunders.items():
        Q[k] += size
    return P, Q, s


@pytest.mark.parametrize("kind", ["huber", "danish"])
@pytest.mark.parametrize("blunders", [{}, {2: [0.05, 0.0, 0.0]},
                                      {1: [0.0, 0.3, 0.0], 5: [-0.1, 0.1, 0.2]}])
def test_reweighting_with_stated_sigmas_is_the_independent_one(kind, blunders):
    """Stated sigmas of the reference points: the scale is sigma0 = 1; the factors, the
    number of rounds and the translation are those of the reweighting written above."""
    P, Q, s = translation_case(10, 4, blunders)
    result = fit(PointSet.from_array(P), PointSet.from_array(Q, sigmas=s),
                 model="translation", robust=kind)
    f, rounds, t, scale = independent(P, Q, s, kind, 1.0)
    info = result.robust
    assert info["method"] == kind
    assert info["constant"] == {"huber": 1.5, "danish": 2.0}[kind]
    assert info["scale"] == 1.0 and info["scale_source"] == "sigma0_apriori"
    assert info["iterations"] == rounds
    np.testing.assert_allclose(info["weights"], f, rtol=1e-7, atol=1e-13)
    np.testing.assert_allclose(result.transform.translation, t, rtol=0, atol=1e-9)
    if blunders:
        assert (f[list(blunders)] < 0.5).all()


@pytest.mark.parametrize("kind", ["huber", "danish"])
def test_reweighting_with_the_robust_scale_is_the_independent_one(kind):
    """Without sigmas or sigma0 the scale of each round is the consistent MAD of the
    standardized components, and the last round's scale is reported."""
    P, Q, _ = translation_case(12, 9, {3: [0.04, -0.03, 0.02]})
    ones = np.ones(len(P))
    result = fit(PointSet.from_array(P), PointSet.from_array(Q), model="translation",
                 robust=kind)
    f, rounds, t, scale = independent(P, Q, ones, kind, None)
    info = result.robust
    assert info["scale_source"] == "MAD"
    assert info["iterations"] == rounds
    assert info["scale"] == pytest.approx(scale, rel=1e-7)
    np.testing.assert_allclose(info["weights"], f, rtol=1e-7, atol=1e-13)
    np.testing.assert_allclose(result.transform.translation, t, rtol=0, atol=1e-9)


def test_danish_with_a_known_sigma0_takes_the_blunders_out_first():
    """Every point beyond c after least squares: the start takes out the largest, and
    the reweighting from there is the independent one."""
    P, Q, _ = translation_case(7, 1, {0: [2.0, 0.0, 0.0], 4: [0.0, -1.5, 0.5]}, sigma=0.001)
    ones = np.ones(len(P))
    result = fit(PointSet.from_array(P), PointSet.from_array(Q), model="translation",
                 robust="danish", sigma0_apriori=0.001)
    f, rounds, t, scale = independent(P, Q, ones, "danish", 0.001)
    info = result.robust
    assert info["scale"] == 0.001 and info["scale_source"] == "sigma0_apriori"
    assert info["iterations"] == rounds
    np.testing.assert_allclose(info["weights"], f, rtol=1e-7, atol=1e-13)
    np.testing.assert_allclose(result.transform.translation, t, rtol=0, atol=1e-9)
    assert f[0] < 1e-6 and f[4] < 1e-6


def test_the_info_names_the_test_quantity_and_keeps_the_note():
    P, Q, s = translation_case(6, 2, {})
    result = fit(PointSet.from_array(P, sigmas=s), PointSet.from_array(Q, sigmas=s),
                 model="translation", robust="huber")
    info = result.robust
    assert info["test_quantity"] == "e = sqrt(v_k' Qvv_k^-1 v_k / d) / scale"
    assert info["note"] == ("the estimate uses these weight factors; each point is tested "
                            "at its own weight, the others at theirs, with the scale as "
                            "sigma0, so a downweighted point is still reported")


# the rounds of reweighted, each round's tests given here (adjust replaced): what it does
# with the statistics, the scale, the start and its solver


class Script:
    """``adjust`` giving, round by round, the point statistics (per point) and the
    standardized components ``w`` listed; records the factors it was asked about."""

    def __init__(self, statistics, w=None, dof=30, dims=3):
        self.statistics, self.w, self.dof, self.dims = statistics, w, dof, dims
        self.factors = []

    def __call__(self, param, weights, *, sigma0_apriori, factor, lambda0=17.07):
        assert sigma0_apriori == 1.0  # the tests take the scale as sigma0 themselves
        k = min(len(self.factors), len(self.statistics) - 1)
        self.factors.append(np.array(factor))
        stat = np.asarray(self.statistics[k], dtype=float)
        n = len(stat)
        w = np.ones((n, self.dims)) if self.w is None else np.asarray(self.w[k], dtype=float)
        return SimpleNamespace(point_statistic=stat, w=w, dof=self.dof,
                               residuals=np.zeros((n, self.dims)))


class Solver:
    """``solve(factor=..., start=...)``: a new solution each call, the calls recorded."""

    def __init__(self, n):
        self.first = SimpleNamespace(param=SimpleNamespace(pc=np.zeros((n, 3))), weights=None,
                                     transform=("start",))
        self.calls = []

    def __call__(self, *, factor, start):
        self.calls.append((np.array(factor), start))
        return SimpleNamespace(param=self.first.param, weights=None,
                               transform=("estimate", len(self.calls)))


def run(monkeypatch, script, n, kind, sigma0_apriori):
    monkeypatch.setattr(robust, "adjust", script)
    solver = Solver(n)
    solution, info = reweighted(solver, solver.first, kind, sigma0_apriori, 17.07)
    return solver, solution, info


def test_each_round_starts_from_the_last_estimate(monkeypatch):
    """The solver is given the factors of the round and the estimate it replaces; the
    result is the last estimate."""
    script = Script([[9.0, 0.0, 0.0], [16.0, 0.0, 0.0]])
    solver, solution, info = run(monkeypatch, script, 3, "huber", 1.0)
    assert [start for _, start in solver.calls] == [("start",), ("estimate", 1),
                                                    ("estimate", 2)]
    np.testing.assert_allclose(solver.calls[0][0], [0.5, 1.0, 1.0])
    np.testing.assert_allclose(solver.calls[1][0], [0.375, 1.0, 1.0])
    np.testing.assert_allclose(solver.calls[2][0], [0.375, 1.0, 1.0])
    assert solution.transform == ("estimate", 3)
    assert info["iterations"] == 3
    np.testing.assert_allclose(info["weights"], [0.375, 1.0, 1.0])


def test_the_rounds_stop_at_fifty(monkeypatch):
    """Factors that keep alternating: 50 rounds, 50 estimates."""
    alternating = [[100.0, 0.0], [0.0, 100.0]] * 30
    solver, solution, info = run(monkeypatch, Script(alternating), 2, "huber", 1.0)
    assert info["iterations"] == 50 and len(solver.calls) == 50
    assert solution.transform == ("estimate", 50)
    np.testing.assert_allclose(info["weights"], [1.0, 0.15])  # round 50's


def boundary_statistic(weight):
    """A point statistic (already per dimension; scale 1) whose Huber weight is exactly
    ``weight``: ``e = sqrt(statistic)``."""
    e = 1.5 / weight
    for step in range(-50, 51):
        x = e + step * np.spacing(e)
        if 1.5 / x == weight:
            ps = x * x
            for s2 in range(-50, 51):
                y = ps + s2 * np.spacing(ps)
                if np.sqrt(y) == x:
                    return y
    raise AssertionError("no statistic found")


def test_a_factor_change_of_exactly_1e_6_is_not_yet_converged(monkeypatch):
    """Convergence is a change of less than 1e-6: a change of exactly 1e-6 takes one more
    round."""
    t = 1e-6
    first, second = boundary_statistic(2 * t), boundary_statistic(t)
    assert abs(1.5 / np.sqrt(second) - 1.5 / np.sqrt(first)) == t
    solver, _, info = run(monkeypatch, Script([[first, 0.0], [second, 0.0]]), 2, "huber", 1.0)
    assert info["iterations"] == 3
    np.testing.assert_allclose(info["weights"], [t, 1.0], rtol=1e-15)


def test_an_untestable_point_keeps_its_full_weight(monkeypatch):
    """A point test of NaN (a point that alone determines a direction) counts as e = 0,
    however small the scale."""
    solver, _, info = run(monkeypatch, Script([[np.nan, 0.0, 0.0]]), 3, "danish", 0.001)
    np.testing.assert_array_equal(info["weights"], [1.0, 1.0, 1.0])


def test_huber_with_a_known_scale_takes_no_point_out(monkeypatch):
    """Only Danish with a known scale starts by taking points out: Huber reweights every
    point from the first round, whatever lies beyond c."""
    stats = [[81.0, 900.0, 144.0, 25.0, 0.0, 0.0, 0.0]]
    solver, _, info = run(monkeypatch, Script(stats), 7, "huber", 1.0)
    np.testing.assert_allclose(solver.calls[0][0], [1.5 / 9, 1.5 / 30, 1.5 / 12, 1.5 / 5,
                                                    1.0, 1.0, 1.0])
    assert info["iterations"] == 2


def test_danish_takes_points_out_only_at_the_start(monkeypatch):
    """Once the start is over (at most half of the points beyond c), later rounds only
    reweight, even when more than half of the points lie beyond c again."""
    e2 = lambda e: e * e  # noqa: E731 - the statistic of e (scale 1)
    stats = [[e2(3.0), e2(3.0), 0, 0, 0, 0, 0],
             [e2(2.5), e2(2.5), e2(4.0), e2(5.0), e2(6.0), e2(7.0), 0]]
    solver, _, info = run(monkeypatch, Script(stats), 7, "danish", 1.0)
    danish = lambda e: np.exp(1 - (e / 2) ** 2)  # noqa: E731
    np.testing.assert_allclose(solver.calls[0][0], [danish(3.0), danish(3.0), 1, 1, 1, 1, 1])
    np.testing.assert_allclose(solver.calls[1][0], [danish(2.5), danish(2.5), danish(4.0),
                                                    danish(5.0), danish(6.0), danish(7.0), 1])


def test_danish_with_a_known_scale_starts_by_taking_the_largest_out(monkeypatch):
    e2 = lambda e: e * e  # noqa: E731
    stats = [[e2(9.0), e2(30.0), e2(12.0), e2(5.0), 0.0],
             [e2(9.0), 0.0, e2(12.0), e2(5.0), 0.0],
             [0.0, 0.0, 0.0, 0.0, 0.0]]
    solver, _, info = run(monkeypatch, Script(stats), 5, "danish", 1.0)
    np.testing.assert_array_equal(solver.calls[0][0], [1.0, 1e-12, 1.0, 1.0, 1.0])
    assert solver.calls[0][1] == ("start",)
    # three of five still beyond c: a second point may go (two of five is fewer than half)
    np.testing.assert_array_equal(solver.calls[1][0], [1.0, 1e-12, 1e-12, 1.0, 1.0])
    assert solver.calls[1][1] == ("estimate", 1)
    # then the weight function takes over, for the points taken out too
    np.testing.assert_array_equal(solver.calls[2][0], np.ones(5))
    assert solver.calls[2][1] == ("estimate", 2)
    assert info["iterations"] == 4


def test_a_known_scale_of_zero_ends_at_once(monkeypatch):
    solver, solution, info = run(monkeypatch, Script([[4.0, 0.0]]), 2, "huber", 0.0)
    assert solver.calls == [] and solution is solver.first
    assert info["iterations"] == 1 and info["scale"] == 0.0
    np.testing.assert_array_equal(info["weights"], [1.0, 1.0])


@pytest.mark.parametrize("w", [np.zeros((2, 3)), np.full((2, 3), np.nan)])
def test_a_robust_scale_of_zero_or_nan_ends_at_once_without_a_scale(monkeypatch, w):
    """Residuals of exactly zero (or no finite component) give no robust scale: the
    least-squares estimate stays, and no scale is reported."""
    solver, solution, info = run(monkeypatch, Script([[4.0, 0.0]], w=[w]), 2, "huber", None)
    assert solver.calls == [] and solution is solver.first
    assert info["iterations"] == 1 and info["scale"] is None
    assert info["scale_source"] == "MAD"
    np.testing.assert_array_equal(info["weights"], [1.0, 1.0])


def test_an_exact_fit_keeps_least_squares(monkeypatch):
    """Through the fit: coordinates shifted exactly give residuals of zero."""
    P = np.array([[0.0, 0.0, 0.0], [8.0, 0.0, 0.0], [0.0, 4.0, 0.0], [2.0, 2.0, 2.0],
                  [4.0, 8.0, 1.0]])
    result = fit(PointSet.from_array(P), PointSet.from_array(P + [1.0, 2.0, 4.0]),
                 model="translation", robust="huber")
    assert result.robust["iterations"] == 1 and result.robust["scale"] is None
    np.testing.assert_array_equal(result.robust["weights"], np.ones(5))
    np.testing.assert_allclose(result.transform.translation, [1.0, 2.0, 4.0], atol=1e-12)
