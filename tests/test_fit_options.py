"""engine.fit takes its options in three groups (Matching, Observations, Tests) or as the
keywords of their fields, with the same answer either way."""
import numpy as np
import pytest
from scipy import stats

from coordfit import engine
from coordfit.engine.fit_options import Matching, Observations, Tests


def blundered_case():
    rng = np.random.default_rng(11)
    P = rng.uniform(-50, 50, (12, 3)) + [4.0e5, 5.6e6, 300.0]  # UTM-sized coordinates
    truth = engine.SimilarityTransform.from_helmert(12.0, -3.0, 1.5, 2.0, -1.0, 40.0, 8.0)
    Q = truth(P) + rng.normal(0, 0.002, P.shape)
    Q[4] += [0.05, -0.04, 0.03]
    names = [f"p{k}" for k in range(12)]
    measured = engine.PointSet.from_array(P * 1000.0, [n.upper() for n in names])
    reference = engine.PointSet.from_array(Q, names, sigmas=np.full(12, 0.002))
    return measured, reference


def test_the_groups_give_the_answer_of_the_flat_keywords():
    measured, reference = blundered_case()
    flat = engine.fit(measured, reference, model="similarity", ignore_case=True,
                      units={"measured": "mm", "reference": "m"}, alpha=0.01, alpha0=0.005,
                      beta0=0.9, sigma0_apriori=1.5)
    grouped = engine.fit(measured, reference, model="similarity",
                         matching=Matching(ignore_case=True),
                         observations=Observations(units={"measured": "mm", "reference": "m"}),
                         tests=Tests(alpha=0.01, alpha0=0.005, beta0=0.9, sigma0_apriori=1.5))
    assert grouped.to_dict() == flat.to_dict()
    assert grouped.outliers.tolist() == [k == 4 for k in range(12)]
    # the point test of the first round at the groups' levels (B-method, a priori sigma0)
    lam = (stats.norm.isf(0.005 / 2) + stats.norm.ppf(0.9)) ** 2
    level = stats.chi2.sf(stats.ncx2.ppf(0.1, 3, lam), 3)
    assert grouped.point_critical == pytest.approx(stats.chi2.isf(level, 3) / 3, rel=1e-10)
    assert grouped.sigma0_apriori == 1.5 and grouped.alpha0 == 0.005
    assert grouped.units == {"measured": "mm", "reference": "m"}


def test_a_group_defaults_to_the_flat_defaults():
    measured, reference = blundered_case()
    plain = engine.fit(measured, reference, ignore_case=True)
    default_tests = engine.fit(measured, reference, tests=Tests(), ignore_case=True)
    assert default_tests.to_dict() == plain.to_dict()
    assert (plain.alpha, plain.alpha0, plain.beta0) == (0.05, 0.001, 0.80)


def test_an_option_given_both_ways_or_unknown_is_refused():
    measured, reference = blundered_case()
    with pytest.raises(TypeError, match=r"^fit\(\) got alpha0 both in tests= and as keyword "
                                        r"arguments$"):
        engine.fit(measured, reference, tests=Tests(), alpha0=0.01)
    with pytest.raises(TypeError, match=r"^fit\(\) got an unexpected keyword argument "
                                        r"'alpha_0'$"):
        engine.fit(measured, reference, alpha_0=0.01)
    with pytest.raises(TypeError, match=r"^fit\(\) argument matching must be a Matching, "
                                        r"not dict$"):
        engine.fit(measured, reference, matching={"match": "free"})
