"""The parts of free matching (Li et al. 2015, sec. 3.1.2) on small point sets: the RANSAC
stopping rule, the scale range, the pair-distance index, the samples, the closed-form fits
of quadruples, the consensus and the distinct solutions, against brute-force distances
and fits written here with numpy."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

from coordfit.engine.errors import MatchError
from coordfit.engine.matching.free import (
    _check_held_scale,
    _consensus,
    _count_within,
    _distinct_solutions,
    _draw_sample,
    _fit_quadruples,
    _hypotheses,
    _PairIndex,
    _samples_needed,
    _scale_range,
    _seen,
    _spacing_and_radius,
    _spread_indices,
    _within,
)
from coordfit.engine.models import ModelSpec
from coordfit.engine.transform import SimilarityTransform

RIGID = ModelSpec.build("rigid")
SIMILARITY = ModelSpec.build("similarity")


def _rotation(axis, degrees):
    """Rotation matrix about ``axis`` (Rodrigues' formula)."""
    k = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    a = np.radians(degrees)
    return np.eye(3) + np.sin(a) * K + (1 - np.cos(a)) * K @ K


def _umeyama(P, Q, scale=False):
    """(s, R, t) of the least-squares fit Q ~ s R P + t, reflection excluded."""
    mp, mq = P.mean(axis=0), Q.mean(axis=0)
    pc, qc = P - mp, Q - mq
    U, sv, Vt = np.linalg.svd(qc.T @ pc)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    R = U @ D @ Vt
    s = float(np.trace(np.diag(sv) @ D) / np.sum(pc * pc)) if scale else 1.0
    return s, R, mq - s * R @ mp


def _distances(P):
    return np.linalg.norm(P[:, None, :] - P[None, :, :], axis=2)


# ---------------------------------------------------------------------- stopping rule
@pytest.mark.parametrize("share, confidence", [(0.5, 0.999), (0.8, 0.999), (0.25, 0.999),
                                               (0.3, 0.99), (0.9, 0.5), (0.6, 0.95)])
def test_samples_needed_for_an_all_inlier_sample_at_the_confidence(share, confidence):
    """N = ln(1 - p) / ln(1 - w^4), rounded up."""
    expected = math.ceil(math.log(1 - confidence) / math.log(1 - share ** 4))
    assert _samples_needed(share, confidence) == expected


def test_samples_needed_at_full_and_beyond_full_inlier_share():
    assert _samples_needed(1.0, 0.999) == 1
    assert _samples_needed(1.7, 0.999) == 1
    assert _samples_needed(0.5, 0.999) == 108 and _samples_needed(0.25, 0.999) == 1765


def test_samples_needed_at_no_inlier_share_is_at_least_very_many():
    """A share of 0 is taken as 1e-9: 1 - 1e-36 rounds to 1, and the count is still
    ln(1 - c) / ln(1 - w^4), about 6.9e36, not a division by zero."""
    assert _samples_needed(0.0, 0.999) == pytest.approx(-math.log(0.001) / 1e-36, rel=1e-9)
    assert _samples_needed(0.001, 0.999) > 6e12


# ---------------------------------------------------------------------- scale
def test_the_scale_range_is_the_held_ratio_or_around_the_spacings():
    assert _scale_range(0.8, RIGID) == (1.0, 1.0)
    assert _scale_range(0.8, ModelSpec.build("similarity", fixed_scale=4.0)) == (0.25, 0.25)
    lo, hi = _scale_range(0.8, SIMILARITY)
    assert lo == pytest.approx(0.8 / 1.6, rel=1e-15) and hi == pytest.approx(0.8 * 1.6,
                                                                               rel=1e-15)


@pytest.mark.parametrize("spacing_ratio", [0.4, 0.41, 0.6, 1.0, 1.9, 2.49, 2.5])
def test_a_held_scale_within_2_5_of_the_spacings_passes(spacing_ratio):
    """Both ends included: 1 / 2.5 = 0.4 and 2.5."""
    assert _check_held_scale(spacing_ratio, 1.0, RIGID) is None
    fixed = ModelSpec.build("similarity", fixed_scale=0.5)
    assert _check_held_scale(2 * spacing_ratio, 2.0, fixed) is None


@pytest.mark.parametrize("spacing_ratio", [0.39, 0.1, 2.51, 1000.0])
def test_a_held_scale_the_spacings_contradict_is_refused(spacing_ratio):
    with pytest.raises(MatchError) as err:
        _check_held_scale(spacing_ratio, 1.0, RIGID)
    assert str(err.value) == (
        f"the measured points are spaced {spacing_ratio:.4g} times as far apart as the "
        "reference points, but the rigid model holds the scale at 1, which makes that 1: "
        "give each table its unit, or let the similarity model estimate the scale")
    assert err.value.hint == (("model", "similarity"),)


def test_a_fixed_scale_the_spacings_contradict_is_refused():
    spec = ModelSpec.build("similarity", fixed_scale=0.5)
    with pytest.raises(MatchError) as err:
        _check_held_scale(0.5, 2.0, spec)
    assert str(err.value) == (
        "the measured points are spaced 0.5 times as far apart as the reference points, but "
        "the similarity model holds the scale at 0.5, which makes that 2: give each table its "
        "unit, or check the fixed scale")
    assert err.value.hint == (("fixed_scale", None),)


# ---------------------------------------------------------------------- the index
def _cube(n, seed):
    return np.random.default_rng(seed).uniform(0, 20, (n, 3))


@pytest.mark.parametrize("m", [30, 100])
def test_small_sets_index_every_pair(m):
    T = _cube(m, 1)
    d = _distances(T)
    np.fill_diagonal(d, np.inf)
    spacing, radius = _spacing_and_radius(T, cKDTree(T))
    assert spacing == pytest.approx(float(np.median(d.min(axis=1))), rel=1e-12)
    assert radius == math.inf


def test_larger_sets_sample_within_the_tenth_neighbour():
    T = _cube(101, 2)
    d = np.sort(_distances(T), axis=1)  # column 0: the point itself
    spacing, radius = _spacing_and_radius(T, cKDTree(T))
    assert spacing == pytest.approx(float(np.median(d[:, 1])), rel=1e-12)
    assert radius == pytest.approx(float(np.median(d[:, 10])), rel=1e-12)


def _brute_pairs(P, radius):
    d = _distances(P)
    i, j = np.triu_indices(len(P), 1)
    keep = d[i, j] <= radius
    return i[keep], j[keep], d[i, j][keep]


@pytest.mark.parametrize("radius", [math.inf, 6.0])
def test_the_pair_index_holds_the_pairs_within_the_radius_by_distance(radius):
    P = _cube(40, 3)
    index = _PairIndex(P, radius)
    i, j, dist = _brute_pairs(P, radius)
    assert len(index.pairs) == len(i) and (radius == math.inf) == (len(i) == 40 * 39 // 2)
    assert sorted(map(tuple, np.sort(index.pairs, axis=1).tolist())) == sorted(
        zip(i.tolist(), j.tolist()))
    assert np.all(np.diff(index.dist) >= 0)
    np.testing.assert_allclose(index.dist, np.sort(dist), rtol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(P[index.pairs[:, 0]] - P[index.pairs[:, 1]],
                                              axis=1), index.dist, rtol=1e-12)
    d = _distances(P)
    for k in range(40):
        nb, nd = index.neighbours(k)
        expected = {int(x) for x in np.flatnonzero((d[k] <= radius) & (np.arange(40) != k))}
        assert set(nb.tolist()) == expected and len(nb) == len(expected)
        np.testing.assert_allclose(nd, d[k, nb], rtol=1e-12)
    assert len(index.indptr) == 41 and index.indptr[0] == 0


def test_the_pair_index_of_a_grid_keeps_equal_distances_in_pair_order():
    """Many pairs at exactly equal distances: they stay in the order (i, j), i < j."""
    grid = np.array([[x, y, 0.0] for x in range(4) for y in range(4)])
    index = _PairIndex(grid, math.inf)
    for value in np.unique(index.dist):
        same = index.pairs[index.dist == value].tolist()
        assert same == sorted(same)
    # the pairs exactly 1 and exactly 2 apart, both ends included
    pairs, dist = index.pairs_between(1.0, 2.0)
    d = _distances(grid)
    i, j = np.triu_indices(16, 1)
    assert len(pairs) == int(((d[i, j] >= 1.0) & (d[i, j] <= 2.0)).sum()) == 58
    assert dist.min() == 1.0 and dist.max() == 2.0
    pairs, dist = index.pairs_between(1.4, 1.9)
    assert len(pairs) == 18 and np.all(dist == math.sqrt(2))  # the diagonals
    # neighbours of the first point: every other point
    nb, nd = index.neighbours(0)
    assert sorted(nb.tolist()) == list(range(1, 16))
    np.testing.assert_allclose(nd, d[0, nb], rtol=1e-15)


def test_expand_lists_each_anchors_neighbours():
    P = _cube(25, 4)
    index = _PairIndex(P, 7.0)
    d = _distances(P)
    anchors = np.array([3, 0, 3, 24, 11])
    rows, nbr, dist = index.expand(anchors)
    got = sorted(zip(rows.tolist(), nbr.tolist()))
    expected = sorted((r, int(k)) for r, a in enumerate(anchors)
                      for k in np.flatnonzero((d[a] <= 7.0) & (np.arange(25) != a)))
    assert got == expected
    np.testing.assert_allclose(dist, d[anchors[rows], nbr], rtol=1e-12)
    assert np.all(np.diff(rows) >= 0)


# ---------------------------------------------------------------------- small helpers
def test_within_finds_the_points_closer_than_the_tolerance():
    A = np.array([[0.0, 0, 0], [10, 0, 0], [0, 10, 0]])
    moved = np.array([[0.5, 0, 0], [10, 1.5, 0], [0, 9.1, 0], [5, 5, 5]])
    near, nearest = _within(cKDTree(A), moved, 1.0)
    assert near.tolist() == [True, False, True, False]
    assert nearest[near].tolist() == [0, 2]
    assert _count_within(cKDTree(A), moved, 1.0) == 2
    assert _count_within(cKDTree(A), moved, 2.0) == 3


def test_spread_indices_are_the_extremes_along_the_axes():
    S = np.array([[0.0, 5, 5], [9, 5, 5], [5, 0, 5], [5, 9, 5], [5, 5, 0], [5, 5, 9],
                  [5, 5, 5], [4, 4, 4]])
    assert _spread_indices(S).tolist() == [0, 1, 2, 3, 4, 5]
    S = np.array([[0.0, 0, 0], [1, 1, 1], [0.5, 0.2, 0.7], [0.2, 0.5, 0.1]])
    assert _spread_indices(S).tolist() == [0, 1]
    S = np.array([[1.0, 0, 9], [0, 1, 0], [0.5, 0.5, 0.5]])
    assert _spread_indices(S).tolist() == [0, 1]


def test_a_transform_is_seen_when_its_probes_land_within_the_tolerance():
    spot = np.array([[0.0, 0, 0], [10, 0, 0]])
    clusters = [(5, 0.1, None, spot + [0.0, 0.0, 0.3], None)]
    assert _seen(spot, clusters, 0.3) and _seen(spot, clusters, 0.5)
    assert not _seen(spot, clusters, 0.29)
    assert not _seen(spot, [], 1.0)
    assert not _seen(-spot, [(5, 0.1, None, spot, None)], 0.5)  # opposite, not near


# ---------------------------------------------------------------------- samples
class _Scripted:
    """Stands in for the random generator: ``integers(n)`` returns the next scripted
    value (which must lie in 0 .. n-1)."""

    def __init__(self, values):
        self.values = list(values)

    def integers(self, n):
        value = self.values.pop(0)
        assert 0 <= value < n, (value, n)
        return value


OFFSET = np.array([7.0, -3.0, 2.0])


def _draw(points, script, offset=OFFSET):
    T = np.asarray(points, float) + offset
    return _draw_sample(_Scripted(script), T, _PairIndex(T, math.inf))


def test_a_sample_of_four_points_takes_each_point_from_the_right_half():
    """Point 0 and neighbours 1, 2 and 3 away: the second point is drawn from the farther
    half (2 or 3 away, here 3), the third from the half farther off the line (2 off it),
    the fourth from the half farther off the plane."""
    pts = [[0, 0, 0], [1, 0, 0], [0, 2, 0], [0, 0, 3]]
    idx, dist = _draw(pts, [0, 1, 0, 0])
    assert idx.tolist() == [0, 3, 2, 1]
    P = np.asarray(pts, float)[idx]
    assert dist == {(i, j): float(np.linalg.norm(P[i] - P[j]))
                    for i in range(4) for j in range(i + 1, 4)}
    assert dist == pytest.approx({(0, 1): 3.0, (0, 2): 2.0, (0, 3): 1.0,
                                  (1, 2): math.sqrt(13), (1, 3): math.sqrt(10),
                                  (2, 3): math.sqrt(5)})
    idx, _ = _draw(pts, [0, 0, 0, 0])  # the other half's first: 2 away
    assert idx.tolist()[:2] == [0, 2]


def test_the_third_point_may_be_the_median_distance_off_the_line():
    pts = [[0, 0, 0], [1, 0, 0], [0, 2, 0], [0, 0, 3], [4, 0, 0]]
    idx, _ = _draw(pts, [0, 1, 0, 0])  # b 4 away on x; off its line: 0, 2 and 3
    assert idx.tolist() == [0, 4, 2, 3]
    idx, _ = _draw(pts, [0, 1, 1, 0])
    assert idx.tolist() == [0, 4, 3, 2]


def test_the_fourth_point_is_the_one_off_the_plane_of_the_first_three():
    """b 4 away on x, c 3 away on y: of the two left, the one 1.5 off the plane z = 0 is
    taken, the one in the plane is not (the points shifted by (7, -1.5, 2))."""
    pts = [[0, 0, 0], [1, 0, 0], [0, 0, 1.5], [0, 3, 0], [4, 0, 0]]
    idx, dist = _draw(pts, [0, 1, 1, 0], offset=np.array([7.0, -1.5, 2.0]))
    assert idx.tolist() == [0, 4, 3, 2]
    assert dist[(0, 3)] == 1.5 and dist[(1, 2)] == 5.0


def test_no_sample_from_a_point_with_fewer_than_three_neighbours_or_on_a_line():
    assert _draw([[0, 0, 0], [1, 0, 0], [0, 2, 0]], [0]) is None
    assert _draw([[0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0]], [0, 1, 0]) is None
    # off the line by exactly 1e-9 of the base: still a line
    assert _draw([[0, 0, 0], [0.25, 0, 0], [0.5, 1e-9, 0], [1, 0, 0]], [0, 1, 0], 0.0) is None
    # the limit scales with the base: 5e-9 off a base of 10 is on the line, 5e-9 off a
    # base of 1 is not
    assert _draw([[0, 0, 0], [2.5, 0, 0], [5, 5e-9, 0], [10, 0, 0]], [0, 1, 0]) is None
    found = _draw([[0, 0, 0], [0.25, 0, 0], [0.5, 5e-9, 0], [1, 0, 0]], [0, 1, 0, 0], 0.0)
    assert found is not None and found[0].tolist() == [0, 3, 2, 1]


# ---------------------------------------------------------------------- fits
def _quads(n, seed):
    rng = np.random.default_rng(seed)
    return np.array([rng.choice(n, 4, replace=False) for _ in range(6)])


def test_quadruples_fit_as_the_closed_form_fit_of_each():
    rng = np.random.default_rng(9)
    S = rng.uniform(-30, 30, (12, 3))
    R = _rotation([1, 2, -1], 75)
    quads = _quads(12, 1)
    for spec, scale in ((RIGID, 1.0), (SIMILARITY, 1.6)):
        for q in quads:
            Tq = scale * S[q] @ R.T + [100.0, -50.0, 20.0] + rng.normal(0, 0.01, (4, 3))
            held = None if spec.estimates_scale else 1.0
            fitted = _fit_quadruples(q[None], S, Tq, 1.0, spec, held)
            assert len(fitted) == 1
            s, Rq, t = _umeyama(S[q], Tq, scale=spec.estimates_scale)
            assert fitted[0].scale == pytest.approx(s, rel=1e-12)
            np.testing.assert_allclose(fitted[0].rotation, Rq, atol=1e-12)
            np.testing.assert_allclose(fitted[0].translation, t, atol=1e-9)


def test_a_batch_of_quadruples_keeps_those_within_twice_the_tolerance():
    """Rows of the batch are fitted each on its own; only the right quadruple fits."""
    rng = np.random.default_rng(10)
    S = rng.uniform(-30, 30, (10, 3))
    R = _rotation([0, 1, 1], 50)
    true = np.array([2, 5, 7, 1])
    Tq = S[true] @ R.T + [3.0, 4.0, 5.0]
    batch = np.array([[0, 1, 2, 3], true, [5, 2, 7, 1], [9, 8, 6, 4]])
    fitted = _fit_quadruples(batch, S, Tq, 0.01, RIGID, 1.0)
    assert len(fitted) == 1
    np.testing.assert_allclose(fitted[0].rotation, R, atol=1e-12)
    np.testing.assert_allclose(fitted[0](S[true]), Tq, atol=1e-9)


def test_a_mirror_quadruple_does_not_fit():
    S = np.array([[0.0, 0, 0], [10, 0, 0], [0, 10, 0], [0, 0, 10]])
    Tq = S * [1, 1, -1]
    assert _fit_quadruples(np.array([[0, 1, 2, 3]]), S, Tq, 1.0, RIGID, 1.0) == []
    assert _fit_quadruples(np.array([[0, 1, 2, 3]]), S, Tq, 1.0, SIMILARITY) == []


def test_a_held_scale_is_kept_and_an_exact_fit_passes_a_zero_tolerance():
    P = np.array([[1.0, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]])
    fitted = _fit_quadruples(np.array([[0, 1, 2, 3]]), P, P + [8.0, -4.0, 2.0], 0.0, RIGID,
                             1.0)
    assert len(fitted) == 1 and fitted[0].translation.tolist() == [8.0, -4.0, 2.0]
    fitted = _fit_quadruples(np.array([[0, 1, 2, 3]]), P, 2.0 * P + 1.0, 1e-9,
                             ModelSpec.build("similarity", fixed_scale=2.0), 2.0)
    assert len(fitted) == 1 and fitted[0].scale == 2.0
    np.testing.assert_allclose(fitted[0].rotation, np.eye(3), atol=1e-15)
    assert _fit_quadruples(np.array([[0, 1, 2, 3]]), P, 2.0 * P + 1.0, 0.1, RIGID, 1.0) == []
    # a whole row of points refits (rows of any length)
    rng = np.random.default_rng(12)
    S = rng.uniform(-10, 10, (9, 3))
    R = _rotation([3, 1, 2], 20)
    fitted = _fit_quadruples(np.arange(9)[None], S, S @ R.T, math.inf, RIGID, 1.0)
    np.testing.assert_allclose(fitted[0].rotation, R, atol=1e-12)


def test_hypotheses_of_a_sample_include_the_true_motion():
    """The sample's 6 distances select the matching quadruple of the other set (scaled by
    1.5, rotated, shuffled), whose fit is the inverse motion."""
    rng = np.random.default_rng(13)
    A = rng.uniform(0, 40, (15, 3))
    perm = rng.permutation(15)
    R = _rotation([1, -1, 2], 60)
    B = (1.5 * A @ R.T + [5.0, 6.0, 7.0])[perm]  # B[k] is A[perm[k]] moved
    index = _PairIndex(B, math.inf)
    idx = np.array([0, 4, 9, 12])
    P = A[idx]
    d = {(i, j): float(np.linalg.norm(P[i] - P[j])) for i in range(4) for j in range(i + 1, 4)}
    for lo, hi, spec in ((1.5, 1.5, ModelSpec.build("similarity", fixed_scale=1 / 1.5)),
                         (1.2, 1.9, SIMILARITY), (1.45, 1.55, SIMILARITY)):
        found = _hypotheses((idx, d), B, A, index, 0.01, lo, hi, spec)
        right = [h for h in found if np.abs(h(B) - A[perm]).max() < 1e-6]
        assert len(right) == 1
        assert right[0].scale == pytest.approx(1 / 1.5, rel=1e-9)
    # a distance range holding the ratio 1.5 only at its edge still finds it
    assert len(_hypotheses((idx, d), B, A, index, 0.01, 1.5, 2.0, SIMILARITY)) >= 1
    assert _hypotheses((idx, d), B, A, index, 0.01, 1.0, 1.0, RIGID) == []
    assert _hypotheses((idx, d), B, A, index, 0.01, 2.0, 2.5, SIMILARITY) == []


def test_hypotheses_need_every_distance_to_agree():
    """A quadruple of the other set matching five of the six distances is no hypothesis."""
    A = np.array([[0.0, 0, 0], [10, 0, 0], [0, 7, 0], [0, 0, 5]])
    idx = np.arange(4)
    d = {(i, j): float(np.linalg.norm(A[i] - A[j])) for i in range(4) for j in range(i + 1, 4)}
    for moved_point, off in ((3, [0, 0, 0.5]), (2, [0, 0.5, 0]), (1, [0.5, 0, 0])):
        B = A.copy()
        B[moved_point] += off
        found = _hypotheses((idx, d), B, A, _PairIndex(B, math.inf), 0.01, 1.0, 1.0, RIGID)
        assert found == []
    found = _hypotheses((idx, d), A + 3.0, A, _PairIndex(A + 3.0, math.inf), 0.01, 1.0, 1.0,
                        RIGID)
    assert len(found) == 1
    np.testing.assert_allclose(found[0].translation, [-3.0, -3.0, -3.0], atol=1e-12)


# ---------------------------------------------------------------------- consensus
def _moved_sets(seed=14, n=20, common=14, noise=0.001):
    """S: ``common`` points of T moved rigidly, plus outliers; ``truth[k]`` the point of T
    that S[k] is (-1 for an outlier)."""
    rng = np.random.default_rng(seed)
    T = rng.uniform(0, 50, (n, 3))
    pick = rng.permutation(n)[:common]
    R = _rotation([2, 1, -1], 40)
    S = np.vstack([(T[pick] - [1.0, 2.0, 3.0]) @ R + rng.normal(0, noise, (common, 3)),
                   rng.uniform(0, 50, (4, 3))])  # T = S R^T + (1, 2, 3)
    truth = np.concatenate([pick, -np.ones(4, int)])
    true = SimilarityTransform(1.0, R, [1.0, 2.0, 3.0])
    return S, T, truth, true


def test_the_consensus_of_a_good_hypothesis_is_the_common_points():
    S, T, truth, true = _moved_sets()
    rough = SimilarityTransform(1.0, true.rotation @ _rotation([1, 0, 0], 0.05),
                                true.translation + 0.02)
    p = _consensus(rough, S, T, 0.05, RIGID)
    assert p.mode == "free" and p.how == ["free"] * 14
    assert sorted(zip(p.source_index.tolist(), p.target_index.tolist())) == [
        (k, int(truth[k])) for k in range(14)]


def test_no_consensus_from_fewer_than_four_pairs():
    S, T, _, true = _moved_sets()
    far = SimilarityTransform(1.0, true.rotation, true.translation + 500.0)
    p = _consensus(far, S, T, 0.05, RIGID)
    assert len(p) == 0 and p.source_index.dtype.kind == "i" and p.target_index.dtype.kind == "i"
    assert p.source_index.tolist() == [] and p.target_index.tolist() == []
    assert p.how == [] and p.mode == "free"
    four = S[:4], T[[int(k) for k in _moved_sets()[2][:4]]]
    p = _consensus(true, four[0], four[1], 0.05, RIGID)
    assert sorted(zip(p.source_index.tolist(), p.target_index.tolist())) == [
        (0, 0), (1, 1), (2, 2), (3, 3)]


def test_the_consensus_drops_pairs_beyond_the_noise_floor():
    """A pair 4 cm off (within the 5 cm tolerance, far beyond the 1 mm noise) is pruned."""
    S, T, truth, true = _moved_sets()
    S = S.copy()
    S[3] += [0.04, 0.0, 0.0] @ true.rotation  # 4 cm off where it lands
    p = _consensus(true, S, T, 0.05, RIGID)
    assert sorted(p.source_index.tolist()) == [k for k in range(14) if k != 3]


def _symmetric(extra=False):
    """Eighteen points symmetric under a half turn about z (and nothing else), plus (``extra``)
    one point only the identity keeps."""
    rng = np.random.default_rng(15)
    half = rng.uniform(-20, 20, (9, 3)) + [0.0, 0.0, 10.0]
    turn = half * [-1, -1, 1]
    pts = np.vstack([half, turn])
    if extra:
        pts = np.vstack([pts, [[25.0, -3.0, 31.0]]])
    return pts


def test_a_half_turn_symmetric_layout_has_two_solutions():
    T = _symmetric()
    identity = SimilarityTransform(1.0, np.eye(3), np.zeros(3))
    turn = SimilarityTransform(1.0, np.diag([-1.0, -1.0, 1.0]), np.zeros(3))
    hypotheses = [(18, identity), (18, turn), (17, identity), (2, turn)]
    solutions = _distinct_solutions(hypotheses, T, T, 0.05, RIGID, 18)
    assert [c for c, _ in solutions] == [18, 18]
    found = sorted(round(float(t.rotation[0, 0])) for _, t in solutions)
    assert found == [-1, 1]


def test_solutions_explaining_fewer_points_are_listed_after():
    T = _symmetric(extra=True)
    identity = SimilarityTransform(1.0, np.eye(3), np.zeros(3))
    turn = SimilarityTransform(1.0, np.diag([-1.0, -1.0, 1.0]), np.zeros(3))
    solutions = _distinct_solutions([(18, turn), (19, identity)], T, T, 0.05, RIGID, 19)
    assert [c for c, _ in solutions] == [19, 18]
    np.testing.assert_allclose(solutions[0][1].rotation, np.eye(3), atol=1e-9)
    # a hypothesis explaining less than 70 % of the best is not considered
    solutions = _distinct_solutions([(13, turn), (19, identity)], T, T, 0.05, RIGID, 19)
    assert [c for c, _ in solutions] == [19]


def test_a_single_strong_hypothesis_is_the_solution():
    S, T, truth, true = _moved_sets()
    weak = SimilarityTransform(1.0, np.eye(3), np.zeros(3))
    solutions = _distinct_solutions([(3, weak), (14, true), (14, true)], S, T, 0.05, RIGID, 14)
    assert len(solutions) == 1 and solutions[0][0] == 14
    np.testing.assert_allclose(solutions[0][1](S[:14]), T[truth[:14]], atol=0.01)
    # no hypothesis with a consensus: the best is returned as it is
    far = SimilarityTransform(1.0, np.eye(3), [900.0, 0, 0])
    solutions = _distinct_solutions([(4, far), (5, weak)], S, T, 0.05, RIGID, 5)
    assert solutions == [(5, weak)]


def _sample_of(A):
    idx = np.arange(4)
    return idx, {(i, j): float(np.linalg.norm(A[i] - A[j])) for i in range(4)
                 for j in range(i + 1, 4)}


BOX = np.array([[0.0, 0, 0], [4, 0, 0], [0, 3, 0], [0, 0, 12]])


@pytest.mark.parametrize("moved, to", [(2, [0, 3.5, 0]),      # |ac| off by exactly 0.5
                                       (1, [4.3, 0, 0]),      # |ab| 0.3 longer
                                       (1, [3.7, 0, 0]),      # |ab| 0.3 shorter
                                       (3, [0, 0, 12.5])])    # |ad| off by exactly 0.5
def test_distances_off_by_up_to_the_tolerance_agree(moved, to):
    """Rigid, tolerance 0.5: a quadruple whose distances are off by at most 0.5 (one of
    them by exactly 0.5, in exact arithmetic) is a hypothesis."""
    B = BOX.copy()
    B[moved] = to
    found = _hypotheses(_sample_of(BOX), B, BOX, _PairIndex(B, math.inf), 0.5, 1.0, 1.0, RIGID)
    assert len(found) == 1
    assert np.abs(found[0](B) - BOX).max() < 1.0
    assert found[0].scale == 1.0  # the rigid model's scale, not a fitted one


@pytest.mark.parametrize("moved, to", [(2, [0, 3.6, 0]), (1, [4.6, 0, 0]), (1, [3.4, 0, 0]),
                                       (3, [0, 0, 12.6])])
def test_distances_off_by_more_than_the_tolerance_do_not_agree(moved, to):
    B = BOX.copy()
    B[moved] = to
    assert _hypotheses(_sample_of(BOX), B, BOX, _PairIndex(B, math.inf), 0.5, 1.0, 1.0,
                       RIGID) == []


def test_the_tolerance_scales_with_the_distance_ratio():
    """The other set at 1.505 times the sample's distances, searched at the ratio 1.5: the
    distances are off by up to 0.005 x 25 = 0.125 of the other set's units, within the
    tolerance 0.1 scaled by 1.5 (not within 0.1 / 1.5)."""
    A = np.array([[0.0, 0, 0], [20, 0, 0], [0, 15, 0], [0, 0, 10]])
    B = 1.505 * A @ _rotation([1, 1, 1], 30).T + 4.0
    assert 0.1 / 1.5 < max(abs(1.505 - 1.5) * x for x in _sample_of(A)[1].values()) <= 0.15
    found = _hypotheses(_sample_of(A), B, A, _PairIndex(B, math.inf), 0.1, 1.5, 1.5,
                        SIMILARITY)
    assert len(found) == 1 and found[0].scale == pytest.approx(1 / 1.505, rel=1e-12)


@pytest.mark.parametrize("ratio, accepted", [(1.9, True), (2.0, True), (2.5, False),
                                             (2.9, False)])
def test_a_quadruple_fits_when_its_largest_residual_is_within_twice_the_tolerance(ratio,
                                                                                  accepted):
    """The fit's largest residual (from the fit written here) is ``ratio`` tolerances."""
    P = np.array([[0.0, 0, 0], [10, 0, 0], [0, 8, 0], [0, 0, 6]])
    Tq = P @ _rotation([1, 0, 2], 15).T + [1.0, 2.0, 3.0]
    Tq[1] += [0.3, -0.2, 0.1]
    s, R, t = _umeyama(P, Tq)
    worst = float(np.linalg.norm(Tq - (P @ R.T + t), axis=1).max())
    tol = worst / ratio * (1 + 1e-9 if ratio == 2.0 else 1)
    found = _fit_quadruples(np.array([[0, 1, 2, 3]]), P, Tq, tol, RIGID, 1.0)
    assert (len(found) == 1) is accepted


def test_a_quadruple_is_found_whichever_way_its_pair_is_indexed():
    """The other set in reverse order: its first two points are indexed as the pair (2, 3),
    the sample's as (0, 1); the hypothesis is found with the pair read backwards."""
    B = BOX[::-1] + 5.0
    found = _hypotheses(_sample_of(BOX), B, BOX, _PairIndex(B, math.inf), 0.01, 1.0, 1.0,
                        RIGID)
    assert len(found) == 1
    np.testing.assert_allclose(found[0](B), BOX[::-1], atol=1e-9)


def test_each_candidate_third_point_is_checked_on_its_own():
    """A point mirrored to the third across the line of the first two is a second candidate
    at the same distances; both are checked (the mirror quadruple then fails the fit)."""
    B = np.vstack([BOX, [[0.0, -3.0, 0.0]]])
    found = _hypotheses(_sample_of(BOX), B, BOX, _PairIndex(B, math.inf), 0.5, 1.0, 1.0, RIGID)
    assert len(found) == 1
    np.testing.assert_allclose(found[0](B[:4]), BOX, atol=1e-9)


@pytest.mark.parametrize("b, lo, hi", [(3.6, 1.0, 1.3), (4.4, 0.7, 1.0)])
def test_a_pair_off_the_ratio_range_is_compared_at_its_end(b, lo, hi):
    """The first distance 10 % short of (beyond) the range of ratios, within the tolerance:
    the others are compared at the range's end (1.0), where they agree, not at 0.9 (1.1),
    where the longest would be 1.2 off."""
    B = BOX.copy()
    B[1] = [b, 0.0, 0.0]
    found = _hypotheses(_sample_of(BOX), B, BOX, _PairIndex(B, math.inf), 0.5, lo, hi,
                        SIMILARITY)
    assert len(found) == 1
    assert np.abs(found[0](B) - BOX).max() < 1.0


@pytest.mark.parametrize("to, tol", [([0.5, 0.5, 12.57], 0.5),   # |ad| 0.59 off
                                     ([-2.0, 0.0, 12.0], 0.7)])  # |bd| 0.77 off
def test_a_fourth_point_with_one_distance_off_is_no_hypothesis(to, tol):
    """One of the fourth point's three distances off by more than the tolerance, the other
    two within it: no hypothesis, although the fit of the four would leave them within twice
    the tolerance (computed here)."""
    B = BOX.copy()
    B[3] = to
    off = {k: abs(v - _sample_of(BOX)[1][k]) for k, v in _sample_of(B)[1].items()}
    assert sorted(v > tol for v in (off[(0, 3)], off[(1, 3)], off[(2, 3)])) == [False, False,
                                                                                True]
    s, R, t = _umeyama(B, BOX)
    assert np.linalg.norm(BOX - (B @ R.T + t), axis=1).max() < 2 * tol
    assert _hypotheses(_sample_of(BOX), B, BOX, _PairIndex(B, math.inf), tol, 1.0, 1.0,
                       RIGID) == []
