"""Distance matching from known pairs (Li et al. 2015, sec. 3.1.1): its tolerance and noise
floor, the nearest one-to-one pairs, rivals, chance pairs and near misses, against values
computed here with numpy (brute-force distances, the closed-form fits written out) and
the exact notes users read."""
from __future__ import annotations

import math
import re

import numpy as np
import pytest
from scipy import stats

from coordfit import engine
from coordfit.engine.errors import GeometryError, InputError, MatchError
from coordfit.engine.matching import distance
from coordfit.engine.matching.distance import (
    default_tolerance,
    expected_chance_pairs,
    match_by_distance,
    nearest_pairs,
    noise_floor,
    quick_fit,
)
from coordfit.engine.matching.pairing import Pairing
from coordfit.engine.models import ModelSpec

RIGID = ModelSpec.build("rigid")

def _median_chi(dims):
    """The median length of a vector of ``dims`` N(0, 1) components (scipy's chi)."""
    return float(stats.chi(dims).median())


def _rotation(axis, degrees):
    """Rotation matrix about ``axis`` (Rodrigues' formula)."""
    k = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    a = np.radians(degrees)
    return np.eye(3) + np.sin(a) * K + (1 - np.cos(a)) * K @ K


def _umeyama(P, Q, scale=False):
    """Closed-form least-squares fit Q ~ s R P + t (Umeyama 1991), reflection excluded;
    works in 2D and 3D. Returns a function applying it."""
    mp, mq = P.mean(axis=0), Q.mean(axis=0)
    pc, qc = P - mp, Q - mq
    U, sv, Vt = np.linalg.svd(qc.T @ pc)
    D = np.eye(P.shape[1])
    D[-1, -1] = np.sign(np.linalg.det(U @ Vt))
    R = U @ D @ Vt
    s = float(np.trace(np.diag(sv) @ D) / np.sum(pc * pc)) if scale else 1.0
    t = mq - s * R @ mp
    return lambda X: s * X @ R.T + t


def _noise_floor(ds, n_params, dims=3):
    n = len(ds)
    return 5.0 * float(np.median(ds)) / _median_chi(dims) * math.sqrt(
        n * dims / (n * dims - n_params))


def _median_spacing(points):
    d = np.linalg.norm(points[:, None, :] - points[None, :, :], axis=2)
    np.fill_diagonal(d, np.inf)
    return float(np.median(d.min(axis=1)))


def _threshold(note):
    found = re.fullmatch(r"(\w+) matching: threshold ([0-9.e+-]+) after (\d+) round\(s\)", note)
    assert found, note
    return found.group(1), float(found.group(2)), int(found.group(3))


# ---------------------------------------------------------------------- tolerances
def test_the_default_tolerance_is_five_percent_of_the_median_spacing():
    rng = np.random.default_rng(1)
    pts = rng.uniform(0, 50, (25, 3))
    assert default_tolerance(pts) == pytest.approx(0.05 * _median_spacing(pts), rel=1e-12)
    line = np.array([[0.0, 0, 0], [2, 0, 0], [3, 0, 0], [7, 0, 0]])  # spacings 2, 1, 1, 4
    assert default_tolerance(line) == pytest.approx(0.05 * 1.5, rel=1e-12)


@pytest.mark.parametrize("ds, n_params, dims", [
    ([1.0, 2.0, 3.0, 4.0], 7, 3), ([0.5, 0.1, 0.2], 6, 3), ([2.0], 0, 3), ([3.0], 2, 3),
    ([1.0, 2.0, 4.0], 8, 3), ([1.0, 1.5, 2.0, 9.0], 4, 2), ([0.3, 0.4], 3, 2)])
def test_the_noise_floor_is_five_sigma_from_the_median_residual(ds, n_params, dims):
    assert noise_floor(np.array(ds), n_params, dims) == pytest.approx(
        _noise_floor(ds, n_params, dims), rel=1e-12)


def test_the_noise_floor_counts_three_coordinates_per_point_by_default():
    ds = np.array([1.0, 2.0, 3.0])
    assert noise_floor(ds, 7) == pytest.approx(_noise_floor(ds, 7, 3), rel=1e-12)


@pytest.mark.parametrize("ds, n_params, dims", [([], 0, 3), ([], 7, 3), ([1.0, 2.0, 3.0], 9, 3),
                                                ([1.0, 2.0], 7, 3), ([1.0, 2.0], 4, 2)])
def test_no_noise_floor_without_degrees_of_freedom(ds, n_params, dims):
    assert noise_floor(np.array(ds), n_params, dims) == 0.0


# ---------------------------------------------------------------------- quick_fit
def test_quick_fit_of_each_model_reproduces_exact_points():
    rng = np.random.default_rng(4)
    P = rng.uniform(-20, 20, (6, 3))
    R = _rotation([2, -1, 0.5], 70)
    for name, Q in [("rigid", P @ R.T + [3, 4, 5]), ("similarity", 1.7 * P @ R.T - 9),
                    ("translation", P + [1, -2, 0.25])]:
        np.testing.assert_allclose(quick_fit(P, Q, ModelSpec.build(name))(P), Q, atol=1e-9)
    A = np.array([[1.1, 0.2, -0.1], [0.05, 0.9, 0.3], [0.0, -0.2, 1.3]])
    Q = P @ A.T + [7, 8, 9]
    np.testing.assert_allclose(quick_fit(P, Q, ModelSpec.build("affine"))(P), Q, atol=1e-9)
    assert np.abs(quick_fit(P, Q, ModelSpec.build("similarity"))(P) - Q).max() > 0.1


def test_quick_fit_holds_a_fixed_scale_and_locked_rotations():
    rng = np.random.default_rng(5)
    P = rng.uniform(-20, 20, (6, 3))
    Q = 1.8 * P @ _rotation([0, 0, 1], 30).T + [1, 2, 3]
    held = quick_fit(P, Q, ModelSpec.build("similarity", fixed_scale=2.0))
    assert held.scale == 2.0
    R = _rotation([1, 1, 1], 50)
    Q = P @ R.T + [1, 2, 3]
    about_z = quick_fit(P, Q, ModelSpec.build("rigid", locked=("rx", "ry")))
    assert about_z.rotation[2, 2] == pytest.approx(1.0, abs=1e-12)
    assert np.abs(about_z(P) - Q).max() > 1.0


def test_quick_fit_frees_locked_translations():
    """Locked translations are for the adjustment; the pairs' quick fit shifts freely (the
    closed-form solver could not hold them)."""
    rng = np.random.default_rng(6)
    P = rng.uniform(-20, 20, (6, 3))
    Q = P @ _rotation([1, 2, 3], 40).T + [10.0, -20.0, 30.0]
    spec = ModelSpec.build("rigid", locked=("tx", "ty", "tz"))
    np.testing.assert_allclose(quick_fit(P, Q, spec)(P), Q, atol=1e-9)
    spec = ModelSpec.build("rigid", locked=("tz", "rx", "ry"))
    Q = P @ _rotation([0, 0, 1], 25).T + [10.0, -20.0, 30.0]
    fit = quick_fit(P, Q, spec)
    np.testing.assert_allclose(fit(P), Q, atol=1e-9)


def test_quick_fit_refuses_collinear_pairs():
    P = np.array([[0.0, 0, 0], [1, 1, 1], [2, 2, 2], [5, 5, 5]])
    with pytest.raises(GeometryError):
        quick_fit(P, P + 1.0, RIGID)


# ---------------------------------------------------------------------- nearest_pairs
def _brute_nearest(moved, target, threshold, free_s, free_t):
    """Each free target point's nearest free moved point closer than ``threshold``; a
    moved point claimed twice goes to the nearer claim (the lower target index on a tie);
    the pairs in order of distance, then target index."""
    src = np.flatnonzero(free_s)
    claims = []
    for j in np.flatnonzero(free_t):
        if not len(src):
            break
        d = np.linalg.norm(moved[src] - target[j], axis=1)
        k = int(np.argmin(d))
        if d[k] < threshold:
            claims.append((float(d[k]), int(j), int(src[k])))
    claims.sort()
    taken, out = set(), []
    for d, j, i in claims:
        if i not in taken:
            taken.add(i)
            out.append((i, j, d))
    return out


@pytest.mark.parametrize("seed", range(4))
def test_nearest_pairs_are_the_brute_force_pairs(seed):
    rng = np.random.default_rng(seed)
    moved = rng.uniform(0, 10, (30, 3))
    target = np.vstack([moved[:20] + rng.normal(0, 0.2, (20, 3)), rng.uniform(0, 10, (15, 3))])
    target = target[rng.permutation(len(target))]
    free_s = rng.random(30) < 0.8
    free_t = rng.random(35) < 0.8
    for threshold in (0.3, 0.9, 50.0):
        for masks in ((None, None), (free_s, None), (None, free_t), (free_s, free_t)):
            s, t, d = nearest_pairs(moved, target, threshold, *masks)
            fs = np.ones(30, bool) if masks[0] is None else masks[0]
            ft = np.ones(35, bool) if masks[1] is None else masks[1]
            expected = _brute_nearest(moved, target, threshold, fs, ft)
            assert list(zip(s.tolist(), t.tolist())) == [(i, j) for i, j, _ in expected]
            np.testing.assert_allclose(d, [x for *_, x in expected], rtol=1e-12)


def test_nearest_pairs_ties_go_in_target_order():
    """Offsets of exactly 1, 2 or 3 (exact distances): pairs sorted by distance keep the
    target order among equal distances, and of two equally near claims the first wins."""
    n = 30
    moved = np.column_stack([10.0 * np.arange(n), np.zeros(n), np.zeros(n)])
    offsets = np.array([1.0, 3.0, 2.0] * (n // 3))
    target = moved + np.column_stack([offsets, np.zeros(n), np.zeros(n)])
    s, t, d = nearest_pairs(moved, target, 5.0)
    order = sorted(range(n), key=lambda j: (offsets[j], j))
    assert t.tolist() == order and s.tolist() == order
    assert d.tolist() == [offsets[j] for j in order]
    # two targets exactly 1 from moved point 0, on either side: the first takes it
    both = np.array([[1.0, 0, 0], [-1.0, 0, 0]])
    s, t, d = nearest_pairs(np.zeros((1, 3)), both, 5.0)
    assert s.tolist() == [0] and t.tolist() == [0] and d.tolist() == [1.0]


def test_nearest_pairs_of_a_single_point_and_under_a_small_threshold():
    s, t, d = nearest_pairs(np.array([[0.0, 0, 0]]), np.array([[0.3, 0, 0], [5, 0, 0]]), 0.5)
    assert s.tolist() == [0] and t.tolist() == [0] and d.tolist() == pytest.approx([0.3])
    s, t, d = nearest_pairs(np.array([[0.0, 0, 0], [9, 0, 0]]), np.array([[0.3, 0, 0]]), 0.5)
    assert s.tolist() == [0] and t.tolist() == [0]


@pytest.mark.parametrize("threshold, free_s, free_t", [
    (0.0, None, None), (-1.0, None, None), (1.0, [False, False], None),
    (1.0, None, [False, False, False]), (1.0, [False, False], [False, False, False])])
def test_nearest_pairs_none_when_nothing_can_pair(threshold, free_s, free_t):
    moved = np.array([[0.0, 0, 0], [1, 0, 0]])
    target = np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0]])
    masks = [None if m is None else np.array(m) for m in (free_s, free_t)]
    s, t, d = nearest_pairs(moved, target, threshold, *masks)
    assert s.shape == t.shape == d.shape == (0,)
    assert s.dtype.kind == "i" and t.dtype.kind == "i" and d.dtype.kind == "f"
    assert target[t].shape == (0, 3)  # usable as indices


# ---------------------------------------------------------------------- chance pairs
def _chance(moved, T, fs, ft, r):
    """Pairs of free points closer than 4 r, times (1 / 4)^dims."""
    d = np.linalg.norm(moved[fs][:, None, :] - T[ft][None, :, :], axis=2)
    return float((d <= 4 * r).sum()) * 0.25 ** moved.shape[1]


@pytest.mark.parametrize("dims", [2, 3])
def test_expected_chance_pairs_count_the_free_points_within_four_thresholds(dims):
    rng = np.random.default_rng(7)
    a, b = rng.uniform(0, 10, (60, dims)), rng.uniform(0, 10, (50, dims))
    fs, ft = rng.random(60) < 0.7, rng.random(50) < 0.6
    for r in (0.05, 0.4, 0.9, 3.0):
        expected = _chance(a, b, fs, ft, r)
        assert expected_chance_pairs(a, b, fs, ft, r) == pytest.approx(expected, rel=1e-12)
    assert _chance(a, b, fs, ft, 0.4) > 0


def test_no_chance_pairs_without_free_points_or_threshold():
    a = np.zeros((3, 3))
    every, none = np.ones(3, bool), np.zeros(3, bool)
    assert expected_chance_pairs(a, a, every, every, 0.5) == pytest.approx(9 / 64)
    assert expected_chance_pairs(a, a, every, every, 0.0) == 0.0
    assert expected_chance_pairs(a, a, none, every, 0.5) == 0.0
    assert expected_chance_pairs(a, a, every, none, 0.5) == 0.0
    assert expected_chance_pairs(a, a, none, none, 0.5) == 0.0


def test_the_chance_note_is_written_from_one_percent():
    a = np.zeros((1, 3))
    one = np.ones(1, bool)
    assert distance._chance_note(a, a, one, one, 0.25, "distance") == [
        "distance matching: at the threshold 0.25 the points left without a partner would "
        "pair by chance about 0.016 times, so as many of the pairs found may be chance pairs: "
        "the ones with the largest residuals are the first to doubt (names or known pairs "
        "settle it)"]
    far = np.array([[100.0, 0, 0]])
    assert distance._chance_note(a, far, one, one, 0.25, "free") == []
    b = np.zeros((2, 3))
    two = np.ones(2, bool)
    note = distance._chance_note(b, b, two, two, 1.23456, "free")
    assert note[0].startswith("free matching: at the threshold 1.235 the points left without "
                              "a partner would pair by chance about 0.062 times")


# ---------------------------------------------------------------------- rivals
def _rival_layout():
    """Five pairs (measured s -> reference t, 1 cm apart) 10 m apart; around them points
    left free: a reference point 2.5 cm from measured 0, a measured point 2.5 cm from
    reference 1, a reference point 3.5 cm from measured 2 (too far to rival at sigma 1 cm),
    both kinds 2 cm from pair 3, and a measured point 3.5 cm from reference 7."""
    T = np.array([[0.0, 0, 0], [10, 0, 0], [20, 0, 0], [0, 0, 0], [0, 0, 0], [30, 0, 0],
                  [0, 0, 0], [40, 0, 0]])
    moved = np.zeros((8, 3))
    s = np.array([0, 1, 2, 4, 6])
    t = np.array([0, 1, 2, 5, 7])
    moved[s] = T[t] + [0.01, 0, 0]
    T[3] = moved[0] + [0, 0.025, 0]
    moved[3] = T[1] + [0, -0.025, 0]
    T[4] = moved[2] + [0, 0.035, 0]
    T[6] = moved[4] + [0, 0, 0.02]
    moved[5] = T[5] + [0, 0, -0.02]
    moved[7] = T[7] + [0, 0.035, 0]
    return moved, T, s, t


def test_a_pair_with_a_point_nearly_as_likely_has_a_rival():
    """sigma 1 cm, the pairs 1 cm apart: a free point within sqrt(d^2 + 2 ln(100) sigma^2)
    = 3.2 cm of the pair's other point is a rival; at 3.5 cm it is not."""
    moved, T, s, t = _rival_layout()
    every = np.ones(8, bool)
    assert math.sqrt(0.01 ** 2 + 2 * math.log(100) * 0.01 ** 2) == pytest.approx(0.03195, 1e-3)
    assert distance._rivals(moved, T, s, t, every, every, 0.05, 0.01) == {
        0: (3, -1), 1: (-1, 3), 3: (6, 5)}
    # measured points already taken are no rivals: only reference rivals remain
    only_t = every.copy()
    only_t[[3, 5, 7]] = False
    assert distance._rivals(moved, T, s, t, only_t, every, 0.05, 0.01) == {0: (3, -1),
                                                                           3: (6, -1)}
    only_s = every.copy()
    only_s[[3, 4, 6]] = False
    assert distance._rivals(moved, T, s, t, every, only_s, 0.05, 0.01) == {1: (-1, 3),
                                                                           3: (-1, 5)}
    # within the threshold only
    assert distance._rivals(moved, T, s, t, every, every, 0.022, 0.01) == {3: (6, 5)}


def test_no_rivals_without_pairs_noise_level_or_free_points():
    moved, T, s, t = _rival_layout()
    every = np.ones(8, bool)
    assert distance._rivals(moved, T, s[:0], t[:0], every, every, 0.05, 0.01) == {}
    # sigma 0 (exact data): no rival, even one nearer than the partner
    near = T.copy()
    near[3] = moved[0] + [0, 0.005, 0]
    assert distance._rivals(moved, near, s, t, every, every, 0.05, 0.0) == {}
    paired_s, paired_t = np.zeros(8, bool), np.zeros(8, bool)
    paired_s[s], paired_t[t] = True, True
    assert distance._rivals(moved, T, s, t, paired_s, paired_t, 0.05, 0.01) == {}


def test_a_rival_exactly_at_the_reach_counts():
    """A free reference point exactly at sqrt(d^2 + 2 ln(100) sigma^2) (d = 0, a sigma
    found so that the reach is 3.0 to the last bit) is a rival."""
    sigma = 3.0 / math.sqrt(2 * math.log(100))
    while math.sqrt(0.0 + 2 * np.log(100.0) * sigma * sigma) != 3.0:
        sigma = math.nextafter(sigma, 0.0 if math.sqrt(2 * np.log(100.0)) * sigma > 3 else 9.0)
    assert float(np.sqrt(0.0 * 0.0 + 2 * np.log(100.0) * sigma * sigma)) == 3.0
    T = np.array([[0.0, 0, 0], [3.0, 0, 0]])
    moved = np.array([[0.0, 0, 0]])
    rival = distance._rivals(moved, T, np.array([0]), np.array([0]), np.ones(1, bool),
                             np.ones(2, bool), 10.0, sigma)
    assert rival == {0: (1, -1)}


def test_ambiguity_notes_name_ten_pairs_and_count_the_rest():
    doubtful = [(f"m{k}", f"r{k}", f"t{k}" if k % 2 else None, f"x{k}") for k in range(13)]
    notes = distance._ambiguity_notes(doubtful)
    assert notes[0] == ("measured m0 and reference r0 are not paired: measured x0 is about as "
                        "near, so the pair is ambiguous; give the right one as a known pair "
                        "(MEASURED=REFERENCE) to pair it")
    assert notes[1] == ("measured m1 and reference r1 are not paired: reference t1 is about as "
                        "near, so the pair is ambiguous; give the right one as a known pair "
                        "(MEASURED=REFERENCE) to pair it")
    assert len(notes) == 11 and notes[9].startswith("measured m9 and reference r9 ")
    assert notes[10] == "... and 3 more ambiguous pairs"
    assert len(distance._ambiguity_notes(doubtful[:10])) == 10
    assert distance._ambiguity_notes(doubtful[:11])[-1] == "... and 1 more ambiguous pairs"
    assert distance._ambiguity_notes([]) == []


# ---------------------------------------------------------------------- near misses
def test_near_misses_are_named_nearest_first_up_to_ten():
    n = 13
    T = np.column_stack([10.0 * np.arange(n), np.zeros(n), np.zeros(n)])
    gaps = 0.1 + 0.01 * np.array([5, 3, 12, 0, 7, 9, 1, 11, 2, 4, 8, 6, 10])
    moved = T + np.column_stack([np.zeros(n), gaps, np.zeros(n)])
    src = engine.PointSet.from_array(moved, [f"m{k}" for k in range(n)])
    dst = engine.PointSet.from_array(T, [f"r{k}" for k in range(n)])
    every = np.ones(n, bool)
    notes = distance._near_misses(src, dst, moved, T, every, every, 0.01, 0.5)
    order = np.argsort(gaps)
    assert notes[:10] == [f"measured m{k} lies {gaps[k]:.4g} from unmatched reference r{k}: a "
                          "common point with a gross error? Pair it by name or as a known pair "
                          "to see its residual" for k in order[:10]]
    assert notes[10:] == ["... and 3 more such points"]
    notes = distance._near_misses(src, dst, moved, T, every, every, 0.01, 0.205)
    assert len(notes) == 11 and notes[-1] == "... and 1 more such points"
    # within the threshold the points would have paired: no radius beyond it, no notes
    assert distance._near_misses(src, dst, moved, T, every, every, 0.5, 0.5) == []
    assert distance._near_misses(src, dst, moved, T, every, every, 0.6, 0.5) == []
    few = np.zeros(n, bool)
    few[:10] = True
    notes = distance._near_misses(src, dst, moved, T, few, few, 0.01, 0.5)
    assert len(notes) == 10 and not notes[-1].startswith("...")
    few[:2] = False
    notes = distance._near_misses(src, dst, moved, T, few, every, 0.01, 0.5)
    assert len(notes) == 8 and "measured m0 " not in " ".join(notes)


# ---------------------------------------------------------------------- match_by_distance
def _scene(seed=3, n=12, noise=0.001, blunder=0.3):
    """n reference points ``r*``; the measured points: a rigid motion of them plus noise,
    three of them named as their reference points (the known pairs), ``m*`` the others,
    the last with a gross error of ``blunder`` (m); one measured outlier far off and a
    reference point not measured."""
    rng = np.random.default_rng(seed)
    ref = rng.uniform(0, 100, (n, 3))
    R = _rotation([1, -2, 3], 35)
    meas = ref @ R.T + [40.0, -25.0, 7.0] + rng.normal(0, noise, (n, 3))
    meas[n - 1] += [blunder, 0, 0]
    meas = np.vstack([meas, [[500.0, 500.0, 500.0]]])
    ref = np.vstack([ref, [[-300.0, 0.0, 0.0]]])
    names = ["r0", "r1", "r2"] + [f"m{k}" for k in range(3, n)] + ["out"]
    return (engine.PointSet.from_array(meas, names),
            engine.PointSet.from_array(ref, [f"r{k}" for k in range(n)] + ["extra"]))


def test_distance_matching_pairs_all_but_the_gross_error_and_says_so():
    """The threshold is the larger of the known pairs' largest residual and the noise floor
    of the final pairs (both from the fits written here); the measured point with a 30 cm
    error is named with its distance to its reference point, not paired."""
    source, target = _scene()
    n = 12
    known = engine.match_by_name(source, target)
    p = match_by_distance(source, target, RIGID, known)
    assert p.mode == "distance"
    assert p.source_index.tolist() == list(range(n - 1))
    assert p.target_index.tolist() == list(range(n - 1))
    assert p.how == ["name"] * 3 + ["distance"] * (n - 4)
    assert p.unmatched_source == [f"m{n - 1}", "out"] and p.unmatched_target == [
        f"r{n - 1}", "extra"]
    S, T = source.coords, target.coords
    fit3 = _umeyama(S[:3], T[:3])
    hold = np.linalg.norm(T[:3] - fit3(S[:3]), axis=1).max()
    fit = _umeyama(S[:n - 1], T[:n - 1])
    ds = np.linalg.norm(T[:n - 1] - fit(S[:n - 1]), axis=1)
    floor = _noise_floor(ds, 6)
    mode, threshold, rounds = _threshold(p.notes[0])
    assert mode == "distance" and 2 <= rounds < 20  # settled before the cap
    assert threshold == pytest.approx(max(hold, floor), rel=2e-6)
    assert floor > hold  # the noise floor decides here
    gap = np.linalg.norm(T[n - 1] - fit(S[n - 1]))
    assert p.notes[1:] == [
        f"measured m{n - 1} lies {gap:.4g} from unmatched reference r{n - 1}: a common "
        "point with a gross error? Pair it by name or as a known pair to see its residual"]


def test_distance_matching_takes_mode_label_tolerance_and_radius():
    """Called as free matching does: the notes and the labels of the pairs found say so; a
    given tolerance is the floor of the threshold and the near-miss radius by default (a
    point beyond it is not named), or the radius given."""
    source, target = _scene()
    known = engine.match_by_name(source, target)
    p = match_by_distance(source, target, RIGID, known, tolerance=0.05, mode="free",
                          found_label="free")
    assert p.mode == "free" and p.how == ["name"] * 3 + ["free"] * 8
    assert p.notes[0] in ("free matching: threshold 0.05 after 2 round(s)",
                          "free matching: threshold 0.05 after 3 round(s)")
    assert len(p.notes) == 1
    p = match_by_distance(source, target, RIGID, known, tolerance=0.05, near_miss_radius=0.4)
    assert len(p.notes) == 2 and p.notes[1].startswith("measured m11 lies 0.29")
    p = match_by_distance(source, target, RIGID, known, near_miss_radius=0.2)
    assert len(p.notes) == 1
    p = match_by_distance(source, target, RIGID, known, tolerance=0.5)
    assert len(p) == 12 and p.how[-1] == "distance" and len(p.notes) == 1


def test_distance_matching_repeats_until_the_pairing_holds():
    """A pairing is only known to hold once a second round finds it again; with a single
    round the count says 1."""
    source, target = _scene()
    known = engine.match_by_name(source, target)
    rounds = _threshold(match_by_distance(source, target, RIGID, known).notes[0])[2]
    assert rounds >= 2
    one = match_by_distance(source, target, RIGID, known, max_rounds=1)
    assert _threshold(one.notes[0])[2] == 1


def test_exact_coordinates_take_at_most_twenty_rounds():
    source, target = _scene(noise=0.0, blunder=0.0)
    p = match_by_distance(source, target, RIGID, engine.match_by_name(source, target))
    assert len(p) == 12
    assert _threshold(p.notes[0])[2] <= 20


def test_distance_matching_needs_three_known_pairs():
    source, target = _scene()
    known = engine.match_by_name(source, target)
    two = Pairing(known.source_index[:2], known.target_index[:2], known.how[:2])
    with pytest.raises(MatchError) as err:
        match_by_distance(source, target, RIGID, two)
    assert str(err.value) == (
        "distance matching needs at least 3 known pairs (points with the same name in both "
        "sets, or known pairs MEASURED=REFERENCE), found 2")
    assert err.value.hint == (("known", None),)
    assert len(match_by_distance(source, target, RIGID, known)) == 11


def test_helmert2d_pairs_in_the_plane_whatever_the_heights():
    """Heights unrelated between the sets: the plane similarity pairs on x, y, with its noise
    floor counted for 2 coordinates and 4 parameters."""
    rng = np.random.default_rng(8)
    n = 14
    xy = rng.uniform(0, 100, (n, 2))
    c, s_ = math.cos(0.4), math.sin(0.4)
    R2 = np.array([[c, -s_], [s_, c]])
    meas_xy = 1.3 * xy @ R2.T + [10.0, -5.0] + rng.normal(0, 0.002, (n, 2))
    ref = np.column_stack([xy, rng.uniform(0, 50, n)])
    meas = np.column_stack([meas_xy, rng.uniform(-500, 500, n)])
    names = ["r0", "r1", "r2"] + [f"m{k}" for k in range(3, n)]
    source = engine.PointSet.from_array(meas, names)
    target = engine.PointSet.from_array(ref, [f"r{k}" for k in range(n)])
    spec = ModelSpec.build("helmert2d")
    p = match_by_distance(source, target, spec, engine.match_by_name(source, target))
    assert p.source_index.tolist() == list(range(n)) and p.target_index.tolist() == list(
        range(n))
    fit = _umeyama(meas[:, :2], ref[:, :2], scale=True)
    ds = np.linalg.norm(ref[:, :2] - fit(meas[:, :2]), axis=1)
    fit3 = _umeyama(meas[:3, :2], ref[:3, :2], scale=True)
    hold = np.linalg.norm(ref[:3, :2] - fit3(meas[:3, :2]), axis=1).max()
    threshold = _threshold(p.notes[0])[1]
    # the note prints 6 significant digits
    assert threshold == pytest.approx(max(hold, _noise_floor(ds, 4, 2)), rel=5e-6)


def test_a_reference_twin_at_index_zero_is_named_as_the_rival():
    """Reference point 0 a twin of reference 5, 2 mm apart: the measured point of reference
    5 is about as near to both and left out, with the twin named."""
    rng = np.random.default_rng(11)
    ref = rng.uniform(0, 100, (20, 3))
    twin = ref[5] + [0.002, 0, 0]
    reference = engine.PointSet.from_array(np.vstack([twin, ref]),
                                           ["TWIN"] + [f"P{k}" for k in range(20)])
    names = [f"P{k}" for k in range(20)]
    names[5] = "X5"
    measured = engine.PointSet.from_array(ref + rng.normal(0, 0.001, ref.shape), names)
    p = match_by_distance(measured, reference, RIGID,
                          engine.match_by_name(measured, reference, require=False))
    assert "X5" in p.unmatched_source and len(p) == 19
    x5 = measured.coords[5]
    nearer, rival = sorted(("P5", "TWIN"), key=lambda k: np.linalg.norm(
        reference.coords[reference.index(k)] - x5))
    assert p.notes[1:] == [
        f"measured X5 and reference {nearer} are not paired: reference {rival} is about as "
        "near, so the pair is ambiguous; give the right one as a known pair "
        "(MEASURED=REFERENCE) to pair it"]


def test_a_measured_twin_at_index_zero_is_named_as_the_rival():
    """Two measured points 2 mm apart by reference P5, the farther one first in the table:
    P5 goes to neither, and the note names the farther as the rival."""
    rng = np.random.default_rng(12)
    ref = rng.uniform(0, 100, (20, 3))
    meas = ref + rng.normal(0, 0.001, ref.shape)
    meas[5] = ref[5] + [0.0005, 0, 0]
    farther = ref[5] + [-0.0015, 0, 0]
    names = [f"P{k}" for k in range(20)]
    names[5] = "X5"
    measured = engine.PointSet.from_array(np.vstack([farther, meas]), ["Y5"] + names)
    reference = engine.PointSet.from_array(ref, [f"P{k}" for k in range(20)])
    p = match_by_distance(measured, reference, RIGID, engine.match_by_name(measured, reference))
    assert "X5" in p.unmatched_source and "Y5" in p.unmatched_source and len(p) == 19
    assert p.notes[1:] == [
        "measured X5 and reference P5 are not paired: measured Y5 is about as near, so the "
        "pair is ambiguous; give the right one as a known pair (MEASURED=REFERENCE) to pair it"]


def test_find_pairs_refuses_a_tolerance_before_distance_matching():
    source, target = _scene()
    with pytest.raises(InputError, match="the tolerance must be a positive number"):
        engine.find_pairs(source, target, "distance", tolerance=0.0)


def _twin_case(where):
    """Twenty points, 1 mm noise, the measured point of P5 named X5; a reference twin placed
    on the far side of X5 (as moved by the final fit, computed here) at ``where`` times the
    rival reach sqrt(d^2 + 2 ln(100) sigma^2), sigma a fifth of the noise floor."""
    rng = np.random.default_rng(21)
    n = 20
    ref = rng.uniform(0, 100, (n, 3))
    meas = ref + rng.normal(0, 0.001, ref.shape)
    names = [f"P{k}" for k in range(n)]
    names[5] = "X5"
    fit = _umeyama(meas, ref)
    floor = _noise_floor(np.linalg.norm(ref - fit(meas), axis=1), 6)
    x5 = fit(meas[5])
    d = float(np.linalg.norm(ref[5] - x5))
    reach = math.sqrt(d * d + 2 * math.log(100) * (floor / 5) ** 2)
    away = (x5 - ref[5]) / d
    twin = x5 + away * where(reach, math.sqrt(d * d + 2 * math.log(100) * (floor / 6) ** 2))
    reference = engine.PointSet.from_array(np.vstack([twin, ref]),
                                           ["TWIN"] + [f"P{k}" for k in range(n)])
    measured = engine.PointSet.from_array(meas, names)
    assert np.linalg.norm(twin - x5) < floor  # within the threshold: a candidate
    return match_by_distance(measured, reference, RIGID,
                             engine.match_by_name(measured, reference, require=False))


def test_a_twin_just_within_the_rival_reach_is_a_rival():
    """Placed between the reach at sigma / 6 and at sigma / 5 (the noise floor's fifth)."""
    p = _twin_case(lambda reach, smaller: (reach + smaller) / 2)
    assert len(p) == 19 and "X5" in p.unmatched_source
    assert p.notes[1:] == [
        "measured X5 and reference P5 are not paired: reference TWIN is about as near, so the "
        "pair is ambiguous; give the right one as a known pair (MEASURED=REFERENCE) to pair it"]


def test_a_twin_just_beyond_the_rival_reach_is_no_rival():
    p = _twin_case(lambda reach, smaller: 1.1 * reach)
    assert len(p) == 20 and p.unmatched_source == [] and p.unmatched_target == ["TWIN"]
    assert dict(zip(p.target_index.tolist(), p.source_index.tolist()))[6] == 5
    assert len(p.notes) == 1
    assert all(type(h) is str for h in p.how) and p.how.count("distance") == 1
