"""Free matching end to end on small planted sets: the test knows which measured point is
which reference point, computes the tolerance from the reference spacing and the number
of samples from the RANSAC stopping rule N = ln(1 - p) / ln(1 - w^4) (at least 10), and
checks the exact refusals."""
from __future__ import annotations

import math
import re

import numpy as np
import pytest

from coordfit import engine
from coordfit.engine.errors import MatchError
from coordfit.engine.matching import find_pairs
from coordfit.engine.matching.free import match_free
from coordfit.engine.models import ModelSpec

RIGID = ModelSpec.build("rigid")
SIMILARITY = ModelSpec.build("similarity")


def _rotation(axis, degrees):
    """Rotation matrix about ``axis`` (Rodrigues' formula)."""
    k = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    a = np.radians(degrees)
    return np.eye(3) + np.sin(a) * K + (1 - np.cos(a)) * K @ K


def _spacing(points):
    d = np.linalg.norm(points[:, None, :] - points[None, :, :], axis=2)
    np.fill_diagonal(d, np.inf)
    return float(np.median(d.min(axis=1)))


def _samples(common, sampled, confidence=0.999):
    """Samples drawn once the best hypothesis explains ``common`` of the ``sampled`` points:
    enough for an all-common sample at the confidence, at least 10."""
    w4 = (common / sampled) ** 4
    if w4 >= 1:
        return 10
    return max(10, math.ceil(math.log(1 - confidence) / math.log(1 - w4)))


def _case(n_ref, common, outliers, seed=4, scale=1.0, noise=0.0, outliers_ref=0):
    """``n_ref`` reference points in a 100 m cube; the measured points: ``common`` of them
    (a random choice) rotated, scaled and shifted, with noise, then ``outliers`` points of
    no reference point. Returns the sets and the truth {measured index: reference index}."""
    rng = np.random.default_rng(seed)
    ref = rng.uniform(0, 100, (n_ref, 3))
    order = rng.permutation(n_ref)[:common]
    moved = scale * ref[order] @ _rotation([1, 2, 3], 40).T + [5.0, -3.0, 2.0]
    meas = np.vstack([moved + rng.normal(0, noise, (common, 3)),
                      rng.uniform(0, 100 * scale, (outliers, 3))])
    source = engine.PointSet.from_array(meas, [f"m{k}" for k in range(len(meas))])
    target = engine.PointSet.from_array(ref, [f"r{k}" for k in range(n_ref)])
    return source, target, {k: int(j) for k, j in enumerate(order)}


def _pairs(p):
    return dict(zip(p.source_index.tolist(), p.target_index.tolist()))


def _head(tol, samples, consensus):
    return f"free matching: tolerance {tol:.6g}, {samples} samples, {consensus} consensus pairs"


# ---------------------------------------------------------------------- matches
def test_a_measured_subset_with_outliers_is_matched_from_the_measured_samples():
    """14 measured points, 10 of them of the 16 reference points: the measured set is
    sampled (w = 10/14: 23 samples), the tolerance is 5 % of the reference spacing."""
    source, target, truth = _case(16, 10, 4)
    p = match_free(source, target, RIGID)
    assert _pairs(p) == truth
    assert p.mode == "free" and p.how == ["free"] * 10
    tol = 0.05 * _spacing(target.coords)
    assert p.notes[0] == _head(tol, _samples(10, 14), 10) and _samples(10, 14) == 23
    assert p.notes[1].startswith("free matching: threshold ")
    assert sorted(p.unmatched_source) == sorted(f"m{k}" for k in range(10, 14))
    assert len(p.unmatched_target) == 6


def test_a_measured_set_larger_than_the_reference_is_matched_from_the_reference_samples():
    """18 measured points, 10 of the 16 reference points: the reference set is sampled
    (w = 10/16: 42 samples)."""
    source, target, truth = _case(16, 10, 8)
    p = find_pairs(source, target, "free", spec=RIGID)
    assert _pairs(p) == truth
    assert p.notes[0] == _head(0.05 * _spacing(target.coords), _samples(10, 16), 10)


def test_sets_of_equal_size_sample_the_reference():
    """8 and 8 points, 5 in common: 42 samples of the reference set, 5 pairs (5 is enough
    where each set has more than 5 points)."""
    source, target, truth = _case(8, 5, 3)
    p = match_free(source, target, RIGID)
    assert _pairs(p) == truth
    assert p.notes[0] == _head(0.05 * _spacing(target.coords), _samples(5, 8), 5)


@pytest.mark.parametrize("confidence", [0.99, 0.9, 0.9999])
def test_the_confidence_sets_the_number_of_samples(confidence):
    source, target, truth = _case(16, 10, 4)
    p = match_free(source, target, RIGID, confidence=confidence)
    assert _pairs(p) == truth
    assert p.notes[0] == _head(0.05 * _spacing(target.coords), _samples(10, 14, confidence),
                               10)


def test_the_sample_budget_caps_the_samples():
    source, target, truth = _case(16, 10, 4)
    p = match_free(source, target, RIGID, max_samples=5)
    assert _pairs(p) == truth
    assert p.notes[0] == _head(0.05 * _spacing(target.coords), 5, 10)


def test_a_given_tolerance_is_the_tolerance():
    source, target, truth = _case(16, 10, 4, noise=0.05)
    p = match_free(source, target, RIGID, tolerance=0.4)
    assert _pairs(p) == truth
    assert p.notes[0] == _head(0.4, 23, 10)


@pytest.mark.parametrize("n_ref, common, outliers", [(10, 4, 0), (4, 4, 6), (4, 4, 0)])
def test_four_points_in_common_suffice_when_a_set_has_only_four(n_ref, common, outliers):
    source, target, truth = _case(n_ref, common, outliers, seed=6)
    p = match_free(source, target, RIGID)
    assert _pairs(p) == truth


def test_same_seed_same_result():
    source, target, truth = _case(16, 10, 4, noise=0.01)
    a = match_free(source, target, RIGID, seed=3)
    b = find_pairs(source, target, "free", spec=RIGID, seed=3)
    assert _pairs(a) == _pairs(b) == truth and a.notes == b.notes


@pytest.mark.parametrize("scale", [2.5, 0.25])
def test_a_similarity_is_matched_whatever_the_scale(scale):
    """All 16 reference points measured at scale 2.5 (or 0.25): the spacing ratio gives
    the scale, a hypothesis explains every point at once (10 samples)."""
    source, target, truth = _case(16, 16, 0, scale=scale)
    p = match_free(source, target, SIMILARITY)
    assert _pairs(p) == truth
    assert p.notes[0] == _head(0.05 * _spacing(target.coords), 10, 16)
    result = engine.fit(source, target, model="similarity", pairing=p)
    assert result.transform.scale == pytest.approx(1 / scale, rel=1e-9)


@pytest.mark.parametrize("scale, noise", [(10.0, 0.2), (0.1, 0.002)])
def test_the_tolerance_of_the_measured_samples_is_in_measured_units(scale, noise):
    """The measured points at 10 times (a tenth of) the reference scale, with noise of 2 %
    of the tolerance in measured units: matched, the measured set sampled."""
    source, target, truth = _case(16, 10, 4, scale=scale, noise=noise, seed=7)
    p = match_free(source, target, SIMILARITY)
    assert _pairs(p) == truth


def test_a_held_scale_is_searched_at_its_ratio():
    source, target, truth = _case(16, 10, 4, scale=2.0, noise=0.01)
    p = match_free(source, target, ModelSpec.build("similarity", fixed_scale=0.5))
    assert _pairs(p) == truth
    with pytest.raises(MatchError):
        match_free(source, target, ModelSpec.build("similarity", fixed_scale=0.45),
                   confidence=0.9)


def test_helmert2d_matches_in_the_plane_whatever_the_heights():
    rng = np.random.default_rng(8)
    xy = rng.uniform(0, 100, (16, 2))
    order = rng.permutation(16)[:12]
    c, s = math.cos(0.7), math.sin(0.7)
    moved = 1.2 * xy[order] @ np.array([[c, -s], [s, c]]).T + [30.0, -10.0]
    meas = np.column_stack([moved, rng.uniform(-300, 300, 12)])
    ref = np.column_stack([xy, rng.uniform(0, 5, 16)])
    p = match_free(engine.PointSet.from_array(meas), engine.PointSet.from_array(ref),
                   ModelSpec.build("helmert2d"))
    assert _pairs(p) == {k: int(j) for k, j in enumerate(order)}


def test_the_points_pair_whatever_the_order_of_the_sets():
    """Reversed roles: the measured set is the reference and the other way round."""
    source, target, truth = _case(16, 10, 4, noise=0.01)
    p = match_free(target, source, RIGID)
    assert _pairs(p) == {j: k for k, j in truth.items()}


# ---------------------------------------------------------------------- refusals
def test_an_affine_model_is_refused():
    source, target, _ = _case(16, 10, 4)
    with pytest.raises(MatchError) as err:
        match_free(source, target, ModelSpec.build("affine"))
    assert str(err.value) == ("free matching relies on distances, which an affine transform "
                              "does not keep: give known pairs and use distance matching")
    assert err.value.hint == (("known", None), ("matching", "distance"))


@pytest.mark.parametrize("n, m", [(3, 12), (12, 3), (3, 3)])
def test_fewer_than_four_points_in_a_set_are_refused(n, m):
    rng = np.random.default_rng(1)
    with pytest.raises(MatchError) as err:
        match_free(engine.PointSet.from_array(rng.uniform(0, 9, (n, 3))),
                   engine.PointSet.from_array(rng.uniform(0, 9, (m, 3))), RIGID)
    assert str(err.value) == (f"free matching needs at least 4 points in each set (measured "
                              f"{n}, reference {m}): give known pairs instead")


def test_a_reference_of_doubled_points_is_refused():
    source, target, _ = _case(16, 10, 4)
    doubled = engine.PointSet.from_array(np.vstack([target.coords, target.coords]))
    with pytest.raises(MatchError) as err:
        match_free(source, doubled, RIGID)
    assert str(err.value) == ("the reference set has points at identical coordinates: remove "
                              "the duplicates before free matching")


def test_no_agreeing_quadruple_is_refused_after_the_samples_for_a_quarter_overlap():
    """Noise of 1 cm and a tolerance of 1 micrometre: no 4 distances agree; sampling stops
    after ln(0.1) / ln(1 - 0.25^4) = 589 samples at 90 % confidence."""
    source, target, _ = _case(16, 10, 4, noise=0.01)
    with pytest.raises(MatchError) as err:
        match_free(source, target, RIGID, tolerance=1e-6, confidence=0.9)
    assert _samples(0.25, 1, 0.9) == 589
    assert str(err.value) == (
        "free matching found no 4 measured points whose distances agree with 4 reference "
        "points within 1e-06 (after 589 samples): check that the sets overlap and use the "
        "same units, or raise the matching tolerance")
    assert err.value.hint == (("tolerance", None),)


def test_four_points_agreeing_by_chance_are_refused():
    """Five points each, four of them common: a sample's own four points agree, no fifth
    does (at least 5 needed when both sets have 5); the stopping rule for w = 4/5 ends the
    sampling."""
    source, target, _ = _case(5, 4, 1, seed=0)
    with pytest.raises(MatchError) as err:
        match_free(source, target, RIGID, confidence=0.9)
    tol = 0.05 * _spacing(target.coords)
    assert _samples(4, 5, 0.9) == 10
    assert str(err.value) == (
        f"free matching found only chance agreements (no transformation brings more than 4 "
        f"measured points within {tol:.4g} of reference points, after 10 samples, enough to "
        "find sets sharing 25% of their points): check that the sets overlap, are not mirror "
        "images, and use the same units, or raise the matching tolerance; with less overlap "
        "give known pairs")
    assert err.value.hint == (("tolerance", None),)


def _half_turn(extra=False):
    """18 points symmetric under a half turn about a vertical axis (``extra``: and one
    more point, which only the identity keeps)."""
    rng = np.random.default_rng(15)
    half = rng.uniform(-40, 40, (9, 3)) + [0.0, 0.0, 20.0]
    pts = np.vstack([half, half * [-1, -1, 1]])
    if extra:
        pts = np.vstack([pts, [[45.0, -6.0, 62.0]]])
    return pts


@pytest.mark.parametrize("extra, explained", [(False, "18"), (True, "18 to 19")])
def test_a_symmetric_layout_is_ambiguous(extra, explained):
    ref = _half_turn(extra)
    n = len(ref)
    perm = np.random.default_rng(2).permutation(n)
    meas = ref[perm] @ _rotation([1, 1, 0], 30).T + [3.0, 4.0, 5.0]
    with pytest.raises(MatchError) as err:
        match_free(engine.PointSet.from_array(meas), engine.PointSet.from_array(ref), RIGID)
    assert str(err.value) == (
        f"the layout is ambiguous: 2 different transformations each explain {explained} of "
        f"the {n} measured points (a symmetric or regular layout): give at least 3 known "
        "pairs (same names, or known pairs MEASURED=REFERENCE) and use distance matching")
    assert err.value.hint == (("known", None), ("matching", "distance"))
    assert len(err.value.candidates) == 2
    for T in err.value.candidates:  # each maps the measured points onto the reference
        moved = T(meas[: 18 if not extra else n])
        d = np.linalg.norm(moved[:, None, :] - ref[None, :, :], axis=2).min(axis=1)
        assert np.sort(d)[:18].max() < 1e-6


def test_a_mirrored_plane_is_refused_as_a_mirror():
    rng = np.random.default_rng(3)
    P = np.column_stack([rng.uniform(0, 100, (20, 2)), np.zeros(20)])
    with pytest.raises(MatchError) as err:
        match_free(engine.PointSet.from_array(P), engine.PointSet.from_array(P * [1, -1, 1]),
                   ModelSpec.build("helmert2d"))
    assert str(err.value) == (
        "free matching found measured points whose distances agree with reference points, but "
        "no helmert2d transformation holds them together (0 pairs): the sets may be mirror "
        "images of each other (swap two axes of one set), or they do not overlap; give known "
        "pairs instead")
    assert err.value.hint == (("known", None), ("matching", "distance"))


@pytest.mark.parametrize("factor, refused", [(2.4, False), (2.6, True), (1 / 2.6, True),
                                             (1 / 2.4, False), (1000.0, True)])
def test_a_held_scale_far_from_the_spacing_ratio_is_refused(factor, refused):
    """Measured coordinates ``factor`` times the reference ones under the rigid model:
    refused before sampling beyond a factor 2.5 of the spacings either way; within it,
    sampled, and held at scale 1 they never agree."""
    rng = np.random.default_rng(9)
    ref = rng.uniform(0, 10, (12, 3))
    source = engine.PointSet.from_array(ref * factor)
    target = engine.PointSet.from_array(ref)
    ratio = _spacing(ref * factor) / _spacing(ref)
    expected = (f"the measured points are spaced {ratio:.4g} times as far apart as the "
                "reference points, but the rigid model holds the scale at 1, which makes that "
                "1: give each table its unit, or let the similarity model estimate the scale")
    # the default tolerance, 5 % of the reference spacing; the samples that find a
    # quadruple of common points at confidence 0.9 were the sets to share a quarter of
    # their points
    samples = math.ceil(math.log(1 - 0.9) / math.log(1 - 0.25 ** 4))
    sampled = ("free matching found no 4 measured points whose distances agree with 4 "
               f"reference points within {0.05 * _spacing(ref):.4g} (after {samples} "
               "samples): check that the sets overlap and use the same units, or raise the "
               "matching tolerance")
    with pytest.raises(MatchError) as err:
        match_free(source, target, RIGID, confidence=0.9)
    # within the factor the sets are sampled (and, held at scale 1, never agree)
    assert str(err.value) == (expected if refused else sampled)


def test_a_fixed_scale_far_from_the_spacing_ratio_is_refused():
    source, target, _ = _case(16, 16, 0, scale=2.0)
    spec = ModelSpec.build("similarity", fixed_scale=2.0)  # maps measured to reference
    with pytest.raises(MatchError) as err:
        match_free(source, target, spec)
    assert str(err.value) == (
        "the measured points are spaced 2 times as far apart as the reference points, but the "
        "similarity model holds the scale at 2, which makes that 0.5: give each table its "
        "unit, or check the fixed scale")
    assert err.value.hint == (("fixed_scale", None),)


def test_small_coordinates_in_another_unit_are_refused():
    """Spacings below 1 unit are checked too."""
    rng = np.random.default_rng(10)
    ref = rng.uniform(0, 0.05, (12, 3))
    with pytest.raises(MatchError, match="times as far apart as the reference points"):
        match_free(engine.PointSet.from_array(ref * 10.0), engine.PointSet.from_array(ref),
                   RIGID)


def test_a_similarity_on_a_measured_set_of_doubled_points_is_answered():
    source, target, truth = _case(30, 10, 0)
    doubled = engine.PointSet.from_array(np.vstack([source.coords, source.coords]))
    assert len(match_free(doubled, target, RIGID)) == 10
    try:
        p = match_free(doubled, target, SIMILARITY)
    except MatchError:
        return
    assert {k % 10: j for k, j in _pairs(p).items()} == truth


def _log_ratio(a, b):
    return abs(math.log(a / b))


def test_a_scale_outside_the_first_window_is_found_after_it():
    """Measured at scale 2.5 with outliers that make the spacing ratio lie 15-60 % from
    2.5: the first window (15 % around the spacing ratio) finds nothing, the full range
    (60 %) does once the samples for a half overlap (108) are drawn."""
    source, target, truth = _case(16, 10, 4, scale=2.5, seed=0)
    ratio = _spacing(source.coords) / _spacing(target.coords)
    assert math.log(1.15) < _log_ratio(ratio, 2.5) < math.log(1.6)
    p = match_free(source, target, SIMILARITY)
    assert _pairs(p) == truth
    samples = int(p.notes[0].split(", ")[1].split()[0])
    assert 108 < samples < 108 + _samples(10, 14)
    # where the spacing ratio lies within 15 % of the scale, the stopping rule ends it
    source, target, truth = _case(16, 10, 4, scale=2.5, seed=1)
    ratio = _spacing(source.coords) / _spacing(target.coords)
    assert _log_ratio(ratio, 2.5) < math.log(1.15)
    p = match_free(source, target, SIMILARITY)
    assert _pairs(p) == truth
    assert p.notes[0] == _head(0.05 * _spacing(target.coords), _samples(10, 14), 10)


def test_the_scale_search_closes_in_on_the_scale_found():
    """Sampling the reference (the measured set is the larger): once a hypothesis explains a
    fifth of the points, the ratios searched (reference / measured distances) are held
    within 3 % of its scale, around the true 1 / 1.5."""
    from scipy.spatial import cKDTree

    from coordfit.engine.matching.free import _scale_range, _Search, _spacing_and_radius

    source, target, truth = _case(16, 12, 8, scale=1.5, seed=3)
    S, T = source.coords, target.coords
    lo, hi = _scale_range(_spacing(S) / _spacing(T), SIMILARITY)
    assert lo < 1.5 < hi
    tree = cKDTree(T)
    search = _Search(T, S, 0.05 * _spacing(T), lo, hi, SIMILARITY,
                     np.random.default_rng(0), tree, _spacing_and_radius(T, tree)[1])
    search.run(0.999, 20000)
    assert search.best == 12 and search.samples == _samples(12, 16)
    assert search.r_lo < 1.5 < search.r_hi
    assert search.r_hi / search.r_lo == pytest.approx(1.03 ** 2, rel=1e-12)
    assert lo <= search.r_lo and search.r_hi <= hi


def test_a_measured_set_of_doubled_points_is_matched_under_a_held_scale():
    """Every measured point twice: the measured spacing is 0, which says nothing about the
    scale (no unit mix-up is claimed); each reference point takes one of the two."""
    source, target, truth = _case(30, 10, 0)
    doubled = engine.PointSet.from_array(np.vstack([source.coords, source.coords]))
    p = match_free(doubled, target, RIGID)
    assert {k % 10: j for k, j in _pairs(p).items()} == truth


def test_the_tolerance_of_a_held_scale_is_in_measured_units():
    """Measured at 10 times the reference scale (fixed scale 0.1) with 1 unit of noise: the
    reference tolerance of ~1 is ~10 in measured units, where the noise fits."""
    source, target, truth = _case(16, 10, 4, scale=10.0, noise=1.0, seed=5)
    tol = 0.05 * _spacing(target.coords)
    assert 0.5 < tol < 2.0
    p = match_free(source, target, ModelSpec.build("similarity", fixed_scale=0.1))
    assert _pairs(p) == truth


def test_the_near_miss_radius_is_the_tolerance_given():
    """A measured point 0.7 off its reference point: beyond a given tolerance of 0.4 it is
    neither paired nor named; under the default tolerance (~1) it is named."""
    source, target, truth = _case(16, 10, 4, noise=0.001, seed=4)
    coords = source.coords.copy()
    coords[0] += [0.7, 0.0, 0.0] @ _rotation([1, 2, 3], 40).T
    source = engine.PointSet.from_array(coords, source.names)
    p = match_free(source, target, RIGID, tolerance=0.4)
    assert _pairs(p) == {k: j for k, j in truth.items() if k != 0}
    assert len(p.notes) == 2 and not any(n.startswith("measured m0 lies") for n in p.notes)
    p = match_free(source, target, RIGID)
    assert _pairs(p) == {k: j for k, j in truth.items() if k != 0}
    assert re.fullmatch(rf"measured m0 lies 0\.70\d* from unmatched reference r{truth[0]}: .*",
                        p.notes[2])


def test_a_mostly_collinear_layout_is_answered():
    """Six points on a line and two off it (a road surveyed with two points beside it):
    every point matched. Most of a point's neighbours lie on the line to the second
    point, so the third is drawn among those off it, whatever the seed."""
    pts = np.array([[0.0, 0, 0], [1, 0, 0], [2.5, 0, 0], [4, 0, 0], [6, 0, 0], [7.5, 0, 0],
                    [3, 2, 0], [3, 1, 5]])
    for seed in range(5):
        p = match_free(engine.PointSet.from_array(pts + [10.0, 0, 0]),
                       engine.PointSet.from_array(pts), RIGID, seed=seed)
        assert _pairs(p) == {k: k for k in range(8)}
