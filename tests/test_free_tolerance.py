"""Free matching takes the user's tolerance: the same noisy sets match whole under a
generous tolerance and not under one below the noise (the default lies between)."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from coordfit import engine
from coordfit.engine.errors import MatchError
from coordfit.engine.models import ModelSpec

RIGID = ModelSpec.build("rigid")


def _noisy_sets(noise_share, n=30, seed=5):
    """A reference of ``n`` points, and the measured points: a rigid motion of them
    shuffled, with noise of ``noise_share`` of the reference spacing per coordinate;
    the spacing is the median nearest-neighbour distance, computed here."""
    rng = np.random.default_rng(seed)
    ref = rng.uniform(0, 100, (n, 3))
    d, _ = cKDTree(ref).query(ref, k=2)
    spacing = float(np.median(d[:, 1]))
    R = engine.SimilarityTransform.from_helmert(0, 0, 0, 0, 0, 3600.0 * 25, 0).rotation
    order = rng.permutation(n)
    measured = (ref @ R.T + [5.0, -3.0, 1.0])[order] + rng.normal(0, noise_share * spacing,
                                                                   (n, 3))
    src = engine.PointSet.from_array(measured, names=[f"m{k}" for k in range(n)])
    dst = engine.PointSet.from_array(ref, names=[f"r{k}" for k in range(n)])
    truth = {f"m{k}": f"r{j}" for k, j in enumerate(order)}
    return src, dst, spacing, truth


@pytest.mark.parametrize("share", [0.3, 0.5])
def test_a_generous_tolerance_pairs_every_point_rightly(share):
    """Noise of 15 % of the spacing per coordinate: so far beyond the default tolerance
    (5 %) that it finds only chance agreements, within 30 % or 50 %."""
    src, dst, spacing, truth = _noisy_sets(0.15)
    with pytest.raises(MatchError, match="only chance agreements"):
        engine.find_pairs(src, dst, "free", spec=RIGID, seed=1)
    p = engine.find_pairs(src, dst, "free", spec=RIGID, tolerance=share * spacing, seed=1)
    assert len(p) == len(src)
    assert all(truth[src.names[i]] == dst.names[j]
               for i, j in zip(p.source_index, p.target_index))


@pytest.mark.parametrize("share", [0.002, 0.005])
def test_a_tolerance_below_the_noise_finds_no_consensus(share):
    """The noise (2 % of the spacing per coordinate) passes the default tolerance (5 %)
    but not one of a tenth of it or less."""
    src, dst, spacing, _ = _noisy_sets(0.02)
    assert len(engine.find_pairs(src, dst, "free", spec=RIGID, seed=1)) >= 0.8 * len(src)
    try:
        found = len(engine.find_pairs(src, dst, "free", spec=RIGID, tolerance=share * spacing,
                                      seed=1))
    except MatchError:
        found = 0
    assert found < 0.5 * len(src)  # refused, or a few pairs at most


def _kabsch(P, Q):
    """The closed-form rigid fit of P onto Q (rotation, translation), written here from the
    SVD, independent of the engine."""
    pc, qc = P - P.mean(axis=0), Q - Q.mean(axis=0)
    U, _, Vt = np.linalg.svd(qc.T @ pc)
    R = U @ np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))]) @ Vt
    return R, Q.mean(axis=0) - R @ P.mean(axis=0)


@pytest.mark.parametrize("ratio, accepted", [(0.5, True), (1.9, True), (2.1, False),
                                             (3.0, False), (10.0, False)])
def test_a_quadruple_is_a_hypothesis_within_twice_the_tolerance(ratio, accepted):
    """A sample of four points proposes a transformation only if their closed-form fit
    leaves every point within twice the tolerance (a point and its partner may each be
    off by the tolerance). The fit's largest residual is computed here; the tolerance is
    set so that it is ``ratio`` times the tolerance."""
    from coordfit.engine.matching.free import _fit_quadruples

    rng = np.random.default_rng(3)
    S = rng.uniform(0, 50, (4, 3))
    rotation = engine.SimilarityTransform.from_helmert(0, 0, 0, 3600.0 * 10, -3600.0 * 5,
                                                       3600.0 * 40, 0).rotation
    T = S @ rotation.T + [100.0, 200.0, 30.0]
    T[2] += [0.03, -0.02, 0.04]                      # one point off: residuals of cm
    R, t = _kabsch(S, T)
    worst = float(np.linalg.norm(T - (S @ R.T + t), axis=1).max())
    assert 0.01 < worst < 0.1
    found = _fit_quadruples(np.array([[0, 1, 2, 3]]), S, T, worst / ratio, RIGID, held=1.0)
    assert (len(found) == 1) is accepted
    if accepted:
        np.testing.assert_allclose(found[0].rotation, R, atol=1e-12)
        np.testing.assert_allclose(found[0].translation, t, atol=1e-9)
        assert found[0].scale == 1.0


@pytest.mark.parametrize("dims", [2, 3])
def test_the_noise_floor_is_five_sigma_in_the_plane_and_in_space(dims):
    """The floor is 5 sigma, sigma from the median residual length through the median
    of the chi distribution of ``dims`` degrees of freedom (scipy's), corrected for the
    parameters absorbed; on 200,000 simulated residual vectors it recovers the noise."""
    from scipy import stats

    from coordfit.engine.matching.distance import noise_floor

    ds = np.array([0.3, 0.5, 0.8, 1.1, 2.0, 0.2, 0.9])
    n_params = 4
    median_chi = stats.chi(dims).median()
    expected = 5.0 * np.median(ds) / median_chi * np.sqrt(7 * dims / (7 * dims - n_params))
    assert noise_floor(ds, n_params, dims) == pytest.approx(expected, rel=1e-12)
    sigma = 0.004
    lengths = np.linalg.norm(np.random.default_rng(8).normal(0, sigma, (200_000, dims)), axis=1)
    assert noise_floor(lengths, 0, dims) == pytest.approx(5 * sigma, rel=0.01)


def test_the_samples_needed_for_a_tiny_inlier_share_are_finite():
    """Where 1 - w^4 rounds to 1 the count is still ln(1 - c) / ln(1 - w^4)."""
    from coordfit.engine.matching.free import _samples_needed

    for share in (0.0, 1e-6, 1e-3):
        w4 = max(share, 1e-9) ** 4
        assert _samples_needed(share, 0.99) == pytest.approx(np.log(0.01) / -w4, rel=1e-9)
    assert _samples_needed(0.5, 0.99) == int(np.ceil(np.log(0.01) / np.log(1 - 0.5 ** 4)))
    assert _samples_needed(1.0, 0.99) == 1
