"""Common-point matching: by name, by distance from known pairs, and free."""
import re

import numpy as np
import pytest

from coordfit import engine
from coordfit.engine.errors import InputError, MatchError
from coordfit.engine.models import ModelSpec
from coordfit.engine.synthetic import make_matching_case, score_pairs

RIGID = ModelSpec.build("rigid")
GRID = np.array([[x, y, z] for x in range(5) for y in range(5) for z in range(2)], float) * 10.0


def found(case, pairing):
    return ([case.measured.names[i] for i in pairing.source_index],
            [case.reference.names[j] for j in pairing.target_index])


def check_case(case, seed=0, spec=RIGID, min_recall=0.99, **kw):
    pairing = engine.find_pairs(case.measured, case.reference, "free", spec=spec, seed=seed, **kw)
    precision, recall = score_pairs(case, *found(case, pairing))
    assert precision == 1.0, f"wrong pairs (seed {seed})"
    assert recall >= min_recall, f"recall {recall} (seed {seed})"
    return pairing


@pytest.mark.parametrize("seed", range(6))
def test_table1_renamed_and_shuffled(table1, seed):
    measured, reference = table1
    perm = np.random.default_rng(seed).permutation(8)
    renamed = engine.PointSet.from_array(measured.coords[perm], [f"x{k}" for k in range(8)])
    result = engine.fit(renamed, reference, model="rigid", match="free", seed=seed)
    by_name = engine.fit(measured, reference, model="rigid")
    assert len(result.source_names) == 8
    for s, t in zip(result.source_names, result.target_names):
        assert measured.names[perm[int(s[1:])]] == t
    assert result.rms == pytest.approx(by_name.rms, rel=1e-12)
    assert set(result.how) == {"free"}
    assert result.match == "free"


@pytest.mark.parametrize("n_reference, seeds", [(30, range(20)), (300, range(10)),
                                                (2000, range(3))])
def test_synthetic_sets_every_seed(n_reference, seeds):
    for seed in seeds:
        angle = 180.0 if seed % 3 == 0 else None  # exactly 180 degrees in a third of the seeds
        check_case(make_matching_case(n_reference, seed=seed, angle_deg=angle), seed=seed)


@pytest.mark.parametrize("kind, kwargs", [
    ("30% overlap", {"overlap": 0.3}),
    ("50% outliers", {"outlier_share": 0.5}),
    ("1 cm noise", {"noise": 0.01}),
])
def test_harder_cases(kind, kwargs):
    for seed in range(3):
        check_case(make_matching_case(300, seed=seed, **kwargs), seed=seed)


def test_similarity_uses_distance_ratios():
    for seed in range(3):
        case = make_matching_case(300, scale=1.7, seed=seed)
        check_case(case, seed=seed, spec=ModelSpec.build("similarity"))
    # scaled points under the rigid model: refused (at most a chance agreement), not returned
    case = make_matching_case(300, scale=1.7, seed=0)
    with pytest.raises(MatchError, match=r"free matching found (only chance agreements \(no "
                                         r"transformation brings more than 4 measured points"
                                         r"|no 4 measured points whose distances agree)"):
        engine.find_pairs(case.measured, case.reference, "free", spec=RIGID, seed=0)


def test_regular_grid_is_ambiguous():
    case = make_matching_case(0, points=GRID, overlap=1.0, outlier_share=0.0, seed=1)
    with pytest.raises(MatchError) as err:
        engine.find_pairs(case.measured, case.reference, "free", spec=RIGID)
    assert str(err.value) == (
        "the layout is ambiguous: 8 different transformations each explain 50 of the 50 measured "
        "points (a symmetric or regular layout): give at least 3 known pairs (same names, or "
        "known pairs MEASURED=REFERENCE) and use distance matching")
    assert err.value.hint == (("known", None), ("matching", "distance"))
    assert err.value.exit_code == 4
    assert len(err.value.candidates) == 8
    # the candidates are the grid's symmetries: each maps the measured points onto the grid
    for T in err.value.candidates:
        moved = T(case.measured.coords)
        assert np.abs(moved - np.round(moved / 10) * 10).max() < 0.01


def test_grid_with_known_pairs_is_not_ambiguous():
    case = make_matching_case(0, points=GRID, overlap=1.0, outlier_share=0.0, seed=1)
    corner = [m for m, r in case.truth.items() if r in ("R0", "R9", "R40")]
    known = [(m, case.truth[m]) for m in corner]
    pairing = engine.find_pairs(case.measured, case.reference, "distance", spec=RIGID,
                                known=known)
    precision, recall = score_pairs(case, *found(case, pairing))
    assert precision == 1.0 and recall == 1.0
    assert pairing.how.count("known") == 3 and pairing.how.count("distance") == 47


def test_planar_set_and_four_points():
    rng = np.random.default_rng(3)
    flat = np.column_stack([rng.uniform(0, 100, (60, 2)), np.zeros(60)])
    check_case(make_matching_case(0, points=flat, seed=2), min_recall=1.0)
    four = rng.uniform(0, 100, (4, 3))
    pairing = check_case(make_matching_case(0, points=four, overlap=1.0, outlier_share=0.0,
                                            seed=2), min_recall=1.0)
    assert len(pairing) == 4


def test_distance_matching_from_three_named_pairs():
    case = make_matching_case(200, seed=4, outlier_share=0.1)
    three = list(case.truth.items())[:3]
    names = list(case.measured.names)
    for m, r in three:
        names[case.measured.index(m)] = r  # these three carry the reference names
    measured = engine.PointSet.from_array(case.measured.coords, names)
    pairing = engine.find_pairs(measured, case.reference, "distance", spec=RIGID)
    pairs = {measured.names[i]: case.reference.names[j]
             for i, j in zip(pairing.source_index, pairing.target_index)}
    expected = dict(case.truth)
    for m, r in three:
        expected[r] = expected.pop(m)
    assert pairs == expected
    assert pairing.how.count("name") == 3
    assert len(pairing.unmatched_source) == len(measured) - len(expected)


def test_distance_matching_needs_three_known_pairs(table1):
    measured, reference = table1
    renamed = engine.PointSet.from_array(measured.coords,
                                         ["m1", "m2"] + [f"q{i}" for i in range(6)])
    with pytest.raises(MatchError) as err:
        engine.fit(renamed, reference, match="distance")
    assert str(err.value) == (
        "distance matching needs at least 3 known pairs (points with the same name in both sets, "
        "or known pairs MEASURED=REFERENCE), found 2")
    result = engine.fit(renamed, reference, model="rigid", match="distance", known=[("q3", "m6")])
    assert result.n_common == 8
    assert dict(zip(result.target_names, result.how))["m6"] == "known"
    assert result.rms == pytest.approx(0.0880467, abs=1e-6)


def test_free_is_deterministic_for_a_seed():
    case = make_matching_case(300, seed=9)
    a = engine.find_pairs(case.measured, case.reference, "free", spec=RIGID, seed=5)
    b = engine.find_pairs(case.measured, case.reference, "free", spec=RIGID, seed=5)
    assert a.source_index.tolist() == b.source_index.tolist()
    assert a.notes == b.notes


def test_free_matching_refusals():
    case = make_matching_case(30, seed=1)
    with pytest.raises(MatchError, match="free matching relies on distances, which an affine "
                                         "transform does not keep"):
        engine.find_pairs(case.measured, case.reference, "free", spec=ModelSpec.build("affine"))
    # measured in mm against a reference in m: the spacings say so before any sampling
    far = engine.PointSet.from_array(case.measured.coords * 1000.0, case.measured.names)
    with pytest.raises(MatchError) as err:
        engine.find_pairs(far, case.reference, "free", spec=RIGID)
    assert re.fullmatch(r"the measured points are spaced [0-9.]+ times as far apart as the "
                        r"reference points, but the rigid model holds the scale at 1, which "
                        r"makes that 1: give each table its unit, or let the similarity model "
                        r"estimate the scale", str(err.value))
    assert err.value.hint == (("model", "similarity"),)
    other = engine.PointSet.from_array(np.random.default_rng(5).uniform(0, 100, (30, 3)))
    with pytest.raises(MatchError, match="free matching found no 4 measured points whose "
                                         "distances agree"):
        engine.find_pairs(other, case.reference, "free", spec=RIGID, tolerance=1e-6)
    tiny = engine.PointSet.from_array(np.eye(3), "abc")
    with pytest.raises(MatchError, match=r"free matching needs at least 4 points in each set "
                                         r"\(measured 3, reference 30\)"):
        engine.find_pairs(tiny, case.reference, "free", spec=RIGID)


def test_names_trimmed_and_case_insensitive():
    a = engine.PointSet.from_array(np.eye(3), [" P1", "p2 ", "P3"])
    b = engine.PointSet.from_array(np.eye(3), ["p1", "P2", "p3"])
    with pytest.raises(MatchError):
        engine.match_by_name(a, b)
    assert len(engine.match_by_name(a, b, ignore_case=True)) == 3
    dup = engine.PointSet.from_array(np.eye(3), ["A", "a ", "b"], label="meas.csv")
    with pytest.raises(InputError) as err:
        engine.match_by_name(dup, b, ignore_case=True)
    assert str(err.value) == ("meas.csv, row 2, column Name: point names 'A' (row 1) and 'a ' "
                              "(row 2) are the same when case and spaces are ignored: rename one, "
                              "or match names exactly")


def test_common_point_with_a_gross_error_is_named_not_paired():
    case = make_matching_case(40, seed=3, noise=0.002)
    coords = case.measured.coords.copy()
    blunder = next(iter(case.truth))
    coords[case.measured.index(blunder)] += [0.05, 0.0, 0.0]
    measured = engine.PointSet.from_array(coords, case.measured.names)
    result = engine.fit(measured, case.reference, model="rigid", match="free")
    assert blunder not in result.source_names          # no wrong or doubtful pair
    assert blunder in result.unmatched_source
    note = next(n for n in result.notes if n.startswith(f"measured {blunder} lies"))
    import re

    found = re.fullmatch(rf"measured {blunder} lies ([0-9.]+) from unmatched reference "
                         rf"{case.truth[blunder]}: a common point with a gross error\? Pair it by "
                         r"name or as a known pair to see its residual", note)
    assert found and float(found.group(1)) == pytest.approx(0.05, abs=0.004)  # 2 mm noise


def test_mirrored_plane_under_helmert2d_is_refused_as_a_mirror():
    rng = np.random.default_rng(3)
    P = rng.uniform(0, 100, (300, 3))
    mirrored = engine.PointSet.from_array(P * [1, -1, 1], names=[f"q{i}" for i in range(300)])
    with pytest.raises(MatchError) as err:
        engine.find_pairs(engine.PointSet.from_array(P), mirrored, "free",
                          spec=ModelSpec.build("helmert2d"))
    assert str(err.value) == (
        "free matching found measured points whose distances agree with reference points, but "
        "no helmert2d transformation holds them together (0 pairs): the sets may be mirror "
        "images of each other (swap two axes of one set), or they do not overlap; give known "
        "pairs instead")
    assert err.value.hint == (("known", None), ("matching", "distance"))


def test_refusal_stops_before_the_whole_sample_budget():
    """Scaled points under the rigid model have no consensus: free matching gives up after
    the samples that would find a quarter overlap, not after its whole budget (a number
    that does not depend on the size of the sets: 500 points cost a fifth of 2,000)."""
    case = make_matching_case(500, scale=1.7, seed=0)
    with pytest.raises(MatchError) as err:
        engine.find_pairs(case.measured, case.reference, "free", spec=RIGID)
    samples = int(re.search(r"after (\d+) samples", str(err.value)).group(1))
    assert samples == engine.matching.free._samples_needed(0.25, 0.999) < 20000


def _samples_of(pairing) -> int:
    return int(re.search(r"(\d+) samples", " ".join(pairing.notes)).group(1))


def test_low_overlap_is_sampled_from_the_smaller_set():
    """30 % of the reference points measured (plus 20 % outliers): sampled from the measured
    set, where 80 % are common, a handful of samples finds them; sampled from the reference
    set (30 % common) it would take some 850."""
    for seed in range(3):
        case = make_matching_case(2000, overlap=0.3, seed=seed)
        pairing = check_case(case, seed=seed)
        assert _samples_of(pairing) <= 60


def test_a_measured_set_larger_than_the_reference_is_matched():
    # the reference is the smaller set here: its points are sampled
    for seed in range(3):
        case = make_matching_case(400, overlap=0.8, outlier_share=0.6, seed=seed)
        assert len(case.measured) > len(case.reference)
        check_case(case, seed=seed)


def test_the_scale_search_narrows_around_the_scale_found():
    """Once a hypothesis explains a fifth of the points, the distance ratios searched close in
    on its scale: the band holds the true ratio of measured to reference distances."""
    from scipy.spatial import cKDTree

    from coordfit.engine.matching.free import _scale_range, _Search, _spacing_and_radius

    case = make_matching_case(600, scale=0.5, seed=2)
    spec = ModelSpec.build("similarity")
    T, S = case.reference.coords, case.measured.coords
    tol = 0.05 * engine.geometry.spacing(T)
    lo, hi = _scale_range(engine.geometry.spacing(S) / engine.geometry.spacing(T), spec)
    tree = cKDTree(T)
    search = _Search(T, S, tol, lo, hi, spec, np.random.default_rng(0), tree,
                     _spacing_and_radius(T, tree)[1])
    search.run(0.999, 20000)
    assert lo < 0.5 < hi and search.r_lo < 0.5 < search.r_hi
    assert search.r_hi / search.r_lo == pytest.approx(1.03 ** 2)
    assert len(check_case(case, seed=2, spec=spec)) > 400


@pytest.mark.parametrize("offset, ambiguous", [(0.002, True), (0.05, False)])
def test_a_point_with_two_partners_about_as_near_is_not_paired(offset, ambiguous):
    """Reference P5 has a twin ``offset`` away; the measured point of P5 (1 mm noise) is then
    about as near to both (2 mm) and is left out with a note, or clearly P5's (5 cm)."""
    rng = np.random.default_rng(11)
    ref = rng.uniform(0, 100, (30, 3))
    names = [f"P{k}" for k in range(30)]
    reference = engine.PointSet.from_array(np.vstack([ref, ref[5] + [offset, 0.0, 0.0]]),
                                           names + ["TWIN"])
    measured_names = names.copy()
    measured_names[5] = "X5"  # found by distance, not by name
    measured = engine.PointSet.from_array(ref + rng.normal(0, 0.001, ref.shape), measured_names)
    pairing = engine.find_pairs(measured, reference, "distance", spec=RIGID)
    paired = dict(zip([measured.names[i] for i in pairing.source_index],
                      [reference.names[j] for j in pairing.target_index]))
    assert len(paired) == 29 + (not ambiguous)
    if ambiguous:
        assert "X5" in pairing.unmatched_source
        # the nearer of the two was found first, the other is its rival (no rotation here)
        x5 = measured.coords[5]
        nearer, rival = sorted(("P5", "TWIN"), key=lambda n: np.linalg.norm(
            reference.coords[reference.index(n)] - x5))
        assert (f"measured X5 and reference {nearer} are not paired: reference {rival} is "
                "about as near, so the pair is ambiguous; give the right one as a known pair "
                "(MEASURED=REFERENCE) to pair it") in pairing.notes
        assert not any(n.startswith("measured X5 lies") for n in pairing.notes)
    else:
        assert paired["X5"] == "P5"
        assert not any("ambiguous" in n for n in pairing.notes)


@pytest.mark.parametrize("outliers", [0.2, 0.6])  # the measured set smaller / larger
def test_free_matching_at_a_held_scale(outliers):
    """A held scale maps measured to reference (target = s R source): the distances searched
    are the reference's divided by it, whichever set is sampled."""
    case = make_matching_case(300, scale=1.7, outlier_share=outliers, seed=1)
    held = ModelSpec.build("similarity", fixed_scale=1 / 1.7)
    assert (len(case.measured) < len(case.reference)) == (outliers == 0.2)
    pairing = check_case(case, seed=1, spec=held)
    assert len(pairing) == len(case.truth)
    result = engine.fit(case.measured, case.reference, model="similarity", fixed_scale=1 / 1.7,
                        pairing=pairing)
    assert result.transform.scale == pytest.approx(1 / 1.7, rel=1e-15)
    if outliers == 0.2:  # the wrong held scale finds no consistent quadruples
        small = make_matching_case(60, scale=1.7, seed=1)
        with pytest.raises(MatchError):
            engine.find_pairs(small.measured, small.reference, "free",
                              spec=ModelSpec.build("similarity", fixed_scale=1.7), seed=1)


def test_a_measured_set_of_doubled_points_is_still_matched_freely():
    # every measured point twice (a repeated export): the measured spacing is 0, which
    # says nothing about the scale, so it is not taken for a unit mix-up
    case = make_matching_case(60, seed=3)
    c = case.measured.coords
    doubled = engine.PointSet.from_array(
        np.vstack([c, c]), list(case.measured.names) + [f"{n}b" for n in case.measured.names])
    pairing = engine.find_pairs(doubled, case.reference, "free", spec=RIGID, seed=3)
    paired = {doubled.names[i].rstrip("b"): case.reference.names[j]
              for i, j in zip(pairing.source_index, pairing.target_index)}
    assert paired == case.truth


def test_matching_says_when_unpaired_points_would_pair_by_chance():
    """Noise at 2 % of the spacing with 30 % of the reference and 20 % of the measured points
    unpaired: about 350 x 600 / 1e6 m^3 x 4/3 pi (5 sigma)^3 = 0.075 chance pairs are
    expected at the threshold, and the notes say so; at 1 mm noise they do not."""
    step = engine.geometry.spacing(make_matching_case(2000, seed=0).reference.coords)
    noisy = make_matching_case(2000, seed=2, noise=0.02 * step)
    pairing = engine.find_pairs(noisy.measured, noisy.reference, "free", spec=RIGID, seed=2)
    note = next(n for n in pairing.notes if "by chance" in n)
    found = re.fullmatch(r"free matching: at the threshold ([0-9.]+) the points left without "
                         r"a partner would pair by chance about ([0-9.]+) times, so as many of "
                         r"the pairs found may be chance pairs: the ones with the largest "
                         r"residuals are the first to doubt \(names or known pairs settle it\)",
                         note)
    threshold, expected = map(float, found.groups())
    assert threshold == pytest.approx(5 * 0.02 * step, rel=0.1)
    assert 0.03 < expected < 0.2
    quiet = make_matching_case(2000, seed=2)
    pairing = engine.find_pairs(quiet.measured, quiet.reference, "free", spec=RIGID, seed=2)
    assert not any("by chance" in n for n in pairing.notes)


def test_noise_at_two_percent_of_the_spacing_stops_as_early_as_without_noise():
    """Noise at 2 % of the spacing (the tolerance is 5 %): a hypothesis from 4 close points
    explains a fraction of the common points far from them, which would keep the adaptive
    stop waiting for hundreds of samples (274 and 315 on these seeds); refitted on the points
    it explains, it explains them all, and a few dozen samples suffice, as without noise."""
    for seed in range(2):
        step = engine.geometry.spacing(make_matching_case(2000, seed=seed).reference.coords)
        case = make_matching_case(2000, noise=0.02 * step, seed=seed)
        pairing = check_case(case, seed=seed)
        assert _samples_of(pairing) <= 60


def test_a_regular_grid_measured_with_noise_is_ambiguous():
    """At noise of 2 % of the grid step the refitted hypotheses still show the grid's 8
    symmetries."""
    case = make_matching_case(0, points=GRID, overlap=1.0, outlier_share=0.0, noise=0.2,
                              seed=1)
    with pytest.raises(MatchError, match="the layout is ambiguous: 8 different "
                                         "transformations each explain 50 of the 50 ") as err:
        engine.find_pairs(case.measured, case.reference, "free", spec=RIGID)
    assert len(err.value.candidates) == 8
    for T in err.value.candidates:
        moved = T(case.measured.coords)
        assert np.abs(moved - np.round(moved / 10) * 10).max() < 1.0
