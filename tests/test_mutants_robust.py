"""Robust reweighting: the weight functions, the robust scale, the Danish start, and whole
reweighted translation fits against an independent reweighting written out here (each
point tested against the weighted mean of the others)."""
import numpy as np
import pytest
from scipy.stats import norm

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
