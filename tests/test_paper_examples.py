"""The two source papers' examples."""
import numpy as np
import pytest

from coordfit import engine
from coordfit.engine.errors import GeometryError

RIGID_OPTIMUM_RMS = 0.0880466920976  # rigid least-squares optimum of Table 1 (mm)


def test_table1_rodrigues_single_solve(table1):
    result = engine.fit(*table1, model="rigid", method="rodrigues")
    assert result.rms == pytest.approx(0.1343, abs=0.0005)  # paper: 0.134


def test_table1_iterative_reaches_rigid_optimum_within_three_rounds(table1):
    result = engine.fit(*table1, model="rigid", method="iterative")
    assert result.iterations <= 3
    first_round, *later = result.history
    assert first_round == pytest.approx(0.1343, abs=0.0005)
    assert later[0] == pytest.approx(RIGID_OPTIMUM_RMS, rel=1e-9)  # one refinement suffices
    assert result.rms == pytest.approx(0.0880, abs=5e-5)


def test_table1_svd_and_lsq_agree(table1):
    svd = engine.fit(*table1, model="rigid", method="svd")
    lsq = engine.fit(*table1, model="rigid", method="lsq")
    it = engine.fit(*table1, model="rigid", method="iterative")
    assert svd.rms == pytest.approx(RIGID_OPTIMUM_RMS, rel=1e-9)
    for other in (lsq, it):
        assert other.rms == pytest.approx(svd.rms, rel=1e-9)
        np.testing.assert_allclose(other.transform.rotation, svd.transform.rotation, atol=1e-9)
        np.testing.assert_allclose(other.transform.translation, svd.transform.translation,
                                   rtol=1e-9)
    assert svd.sum_sq == pytest.approx(0.0620178, rel=1e-5)
    assert svd.dof == 18
    assert svd.sigma0 == pytest.approx(np.sqrt(svd.sum_sq / 18), rel=1e-12)
    # the rotation is close to 180 degrees about Z: kappa 174.7 degrees
    assert svd.values["kappa_deg"] == pytest.approx(174.713, abs=1e-3)
    assert not svd.outliers.any()


def test_fu_example_is_not_a_similarity(fu_example):
    before, after = fu_example
    result = engine.fit(before, after, model="similarity")
    # inter-point distances disagree by up to a factor 2: residuals of hundreds of units
    assert result.rms > 400
    assert result.ds.min() > 300
    d_before = np.linalg.norm(before.coords[:, None] - before.coords[None], axis=2)
    d_after = np.linalg.norm(after.coords[:, None] - after.coords[None], axis=2)
    ratios = d_after[np.triu_indices(3, 1)] / d_before[np.triu_indices(3, 1)]
    assert ratios.max() / ratios.min() > 1.9


def test_fu_affine_three_points_refused_as_underdetermined(fu_example):
    with pytest.raises(GeometryError) as err:
        engine.fit(*fu_example, model="affine")
    assert str(err.value) == (
        "the 12-parameter affine transform is underdetermined: 3 points give 9 equations, "
        "rank 9 of 12, so infinitely many solutions fit; use at least 4 points that are not "
        "coplanar, or the similarity model")
    assert err.value.exit_code == 3
