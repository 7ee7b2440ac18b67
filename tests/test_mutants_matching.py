"""Common-point matching's entry point, known pairs, the Pairing record and name matching,
checked against pairings planted in the test (the test knows which measured point is
which reference point) and the exact messages users read."""
from __future__ import annotations

import re

import numpy as np
import pytest

from coordfit import engine
from coordfit.engine.errors import InputError, MatchError
from coordfit.engine.matching import find_pairs
from coordfit.engine.matching.by_name import (
    match_by_name,
    name_key,
    name_keys,
    near_miss_text,
    near_misses,
    normalised_names,
)
from coordfit.engine.matching.pairing import Pairing
from coordfit.engine.models import ModelSpec

RIGID = ModelSpec.build("rigid")


def _rotation(axis, degrees):
    """Rotation matrix about ``axis`` (Rodrigues' formula, written here)."""
    k = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    a = np.radians(degrees)
    return np.eye(3) + np.sin(a) * K + (1 - np.cos(a)) * K @ K


def _planted(n=12, seed=2, scale=1.0, noise=0.0):
    """Reference points ``r0 .. r{n-1}`` and the measured points ``m0 ..``: the reference
    moved by a known rotation, scale and shift, in the reversed order (measured ``m{k}``
    is reference ``r{n-1-k}``), with normal noise of ``noise`` per coordinate."""
    rng = np.random.default_rng(seed)
    ref = rng.uniform(0, 100, (n, 3))
    moved = scale * ref @ _rotation([1, -2, 3], 35).T + [40.0, -25.0, 7.0]
    measured = moved[::-1] + rng.normal(0, noise, (n, 3))
    return measured, ref


def _sets(measured_names, reference_names, seed=2, scale=1.0, noise=0.0):
    measured, ref = _planted(len(reference_names), seed, scale, noise)
    return (engine.PointSet.from_array(measured, measured_names),
            engine.PointSet.from_array(ref, reference_names))


def _pairs(pairing, source, target):
    return {source.names[i]: target.names[j]
            for i, j in zip(pairing.source_index, pairing.target_index)}


N = 12
REF_NAMES = [f"r{k}" for k in range(N)]
TRUTH = {f"m{k}": f"r{N - 1 - k}" for k in range(N)}


# ---------------------------------------------------------------------- find_pairs
def test_name_matching_is_the_default_mode_and_is_case_sensitive():
    """Without a mode the names pair, exactly as typed: ``P1`` and ``p1`` do not."""
    a = engine.PointSet.from_array(np.eye(3), ["B", "A", "C"])
    b = engine.PointSet.from_array(np.eye(3), ["A", "B", "X"])
    p = find_pairs(a, b)
    assert p.mode == "name" and p.how == ["name", "name"]
    assert p.source_index.tolist() == [0, 1] and p.target_index.tolist() == [1, 0]
    assert p.unmatched_source == ["C"] and p.unmatched_target == ["X"]
    lower = engine.PointSet.from_array(np.eye(3), ["b", "a", "z"])
    with pytest.raises(MatchError, match="differ only in case"):
        find_pairs(lower, b)
    p = find_pairs(lower, b, "name", ignore_case=True)
    assert p.source_index.tolist() == [0, 1] and p.target_index.tolist() == [1, 0]


@pytest.mark.parametrize("tolerance", [0.0, -1.0, float("inf"), float("-inf"), float("nan")])
def test_a_tolerance_that_is_not_a_positive_number_is_refused(tolerance):
    a = engine.PointSet.from_array(np.eye(3), "abc")
    with pytest.raises(InputError) as err:
        find_pairs(a, a, "name", tolerance=tolerance)
    assert str(err.value) == f"the tolerance must be a positive number, got {tolerance}"
    assert err.value.hint == (("tolerance", None),)


@pytest.mark.parametrize("tolerance", [1e-9, 0.5, 1.0, 3.0])
def test_a_positive_tolerance_is_taken(tolerance):
    a = engine.PointSet.from_array(np.eye(3), "abc")
    assert len(find_pairs(a, a, "name", tolerance=tolerance)) == 3


@pytest.mark.parametrize("seed", [True, False, 1.5, 2.0, "3", -1, 2 ** 32, 2 ** 33, 3 ** 32,
                                  np.float64(2.0)])
def test_a_seed_that_is_not_a_whole_number_from_0_to_2_32_is_refused(seed):
    a = engine.PointSet.from_array(np.eye(3), "abc")
    with pytest.raises(InputError) as err:
        find_pairs(a, a, "name", seed=seed)
    assert str(err.value) == f"the seed must be a whole number from 0 to 4294967295, got {seed!r}"
    assert err.value.hint == (("seed", None),)


@pytest.mark.parametrize("seed", [0, 1, 64, 100, 2 ** 32 - 1, np.int64(7), np.uint32(2 ** 32 - 1)])
def test_whole_seeds_from_0_to_2_32_are_taken(seed):
    a = engine.PointSet.from_array(np.eye(3), "abc")
    assert len(find_pairs(a, a, "name", seed=seed)) == 3


def test_known_pairs_go_with_distance_matching_only():
    a = engine.PointSet.from_array(np.eye(3), "abc")
    with pytest.raises(InputError) as err:
        find_pairs(a, a, "name", known=[("a", "b")])
    assert str(err.value) == "known pairs go with distance matching"
    assert err.value.hint == (("matching", "distance"),)


@pytest.mark.parametrize("mode", ["Name", "NAME", "free ", "", "ransac"])
def test_an_unknown_mode_is_refused(mode):
    a = engine.PointSet.from_array(np.eye(3), "abc")
    with pytest.raises(InputError) as err:
        find_pairs(a, a, mode)
    assert str(err.value) == (f"unknown matching mode {mode!r}: choose one of name, distance, "
                              "free")
    assert err.value.hint == ()


def test_distance_mode_pairs_from_three_names_under_the_default_similarity():
    """Three names in common, the rest found by distance: a scale of 1.5 is no obstacle to
    the default model (a similarity), and every planted pair is found."""
    names = ["r11", "r10", "r9"] + [f"m{k}" for k in range(3, N)]
    source, target = _sets(names, REF_NAMES, scale=1.5)
    p = find_pairs(source, target, "distance")
    expected = {**{n: n for n in names[:3]}, **{f"m{k}": f"r{N - 1 - k}" for k in range(3, N)}}
    assert _pairs(p, source, target) == expected
    assert p.mode == "distance"
    assert sorted(p.how) == ["distance"] * (N - 3) + ["name"] * 3
    # in the reference table's order
    assert p.target_index.tolist() == list(range(N))


def test_distance_mode_takes_the_tolerance():
    """The tolerance is the floor of the threshold: 2.5 when the known pairs fit within
    millimetres."""
    names = ["r11", "r10", "r9"] + [f"m{k}" for k in range(3, N)]
    source, target = _sets(names, REF_NAMES, noise=0.001)
    p = find_pairs(source, target, "distance", spec=RIGID, tolerance=2.5)
    assert re.fullmatch(r"distance matching: threshold 2\.5 after \d+ round\(s\)", p.notes[0])
    assert len(p) == N


def test_distance_matching_stops_once_the_pairing_no_longer_changes():
    """Exact coordinates: the first round finds every pair, the second the same ones."""
    names = ["r11", "r10", "r9"] + [f"m{k}" for k in range(3, N)]
    source, target = _sets(names, REF_NAMES)
    p = find_pairs(source, target, "distance", spec=RIGID, tolerance=2.5)
    assert len(p) == N
    assert p.notes[0] == "distance matching: threshold 2.5 after 2 round(s)"


def test_distance_mode_with_ignore_case_pairs_names_typed_differently():
    """Three measured names equal to reference names but for case and spaces: with
    ignore_case they are the known pairs, and a known pair typed in yet another case
    is found on both sides."""
    names = ["R11 ", " r10", "R9 "] + [f"M{k}" for k in range(3, N)]
    reference_names = [n.upper() if k % 2 else n for k, n in enumerate(REF_NAMES)]
    source, target = _sets(names, reference_names)
    p = find_pairs(source, target, "distance", spec=RIGID, ignore_case=True,
                   known=[("m4 ", " r7")])
    got = _pairs(p, source, target)
    assert got == {names[k]: reference_names[N - 1 - k] for k in range(N)}
    assert dict(zip([source.names[i] for i in p.source_index], p.how)) == {
        **{n: "name" for n in names[:3]}, "M4": "known",
        **{f"M{k}": "distance" for k in range(3, N) if k != 4}}
    with pytest.raises(MatchError, match="found 0"):
        find_pairs(source, target, "distance", spec=RIGID)


def test_known_pairs_alone_start_distance_matching():
    """No name in common: three known pairs, one of them the first point of each table,
    start it."""
    names = [f"m{k}" for k in range(N)]
    source, target = _sets(names, REF_NAMES)
    p = find_pairs(source, target, "distance", spec=RIGID,
                   known=[("m0", "r11"), ("m11", "r0"), ("m4", "r7")])
    assert _pairs(p, source, target) == TRUTH
    how = dict(zip([source.names[i] for i in p.source_index], p.how))
    assert [n for n, h in how.items() if h == "known"] == ["m11", "m4", "m0"]
    assert list(how.values()).count("distance") == N - 3
    assert p.unmatched_source == [] and p.unmatched_target == []


def test_a_known_pair_naming_no_point_is_refused():
    names = [f"m{k}" for k in range(N)]
    source, target = _sets(names, REF_NAMES)
    with pytest.raises(InputError) as err:
        find_pairs(source, target, "distance", known=[("m1", "r10"), ("mx", "r3")])
    assert str(err.value) == "known pair mx=r3: no measured point is named 'mx'"
    assert err.value.hint == (("known", None),)
    with pytest.raises(InputError) as err:
        find_pairs(source, target, "distance", known=[("m1", "r10"), ("m3", "R8")])
    assert str(err.value) == "known pair m3=R8: no reference point is named 'R8'"
    assert err.value.hint == (("known", None),)


@pytest.mark.parametrize("known", [[("r11", "r5")],            # measured point paired by name
                                   [("m5", "r11")],            # reference point paired by name
                                   [("m5", "r6"), ("m5", "r4")],
                                   [("m5", "r6"), ("m4", "r6")]])
def test_a_known_pair_of_a_point_already_paired_is_refused(known):
    names = ["r11", "r10", "r9"] + [f"m{k}" for k in range(3, N)]
    source, target = _sets(names, REF_NAMES)
    a, b = known[-1]
    with pytest.raises(MatchError) as err:
        find_pairs(source, target, "distance", known=known)
    assert str(err.value) == (f"known pair {a}={b}: {a!r} or {b!r} is already paired (by name "
                              "or an earlier known pair)")
    assert err.value.hint == (("known", None),)


def test_free_mode_passes_model_tolerance_and_seed(monkeypatch):
    """The free matcher gets the model (an affine one is refused), the tolerance (the note
    states it) and the seed (seen by the random generator it builds; 0 by default)."""
    names = [f"m{k}" for k in range(N)]
    source, target = _sets(names, REF_NAMES)
    with pytest.raises(MatchError, match="free matching relies on distances"):
        find_pairs(source, target, "free", spec=ModelSpec.build("affine"))
    seeds = []
    real = np.random.default_rng

    def spy(seed=None):
        seeds.append(seed)
        return real(seed)

    monkeypatch.setattr(np.random, "default_rng", spy)
    p = find_pairs(source, target, "free", spec=RIGID, tolerance=0.75, seed=7)
    assert seeds == [7]
    assert p.notes[0].startswith("free matching: tolerance 0.75, ")
    assert _pairs(p, source, target) == TRUTH
    p = find_pairs(source, target, "free")  # the default model, a similarity, and seed 0
    assert seeds == [7, 0]
    assert _pairs(p, source, target) == TRUTH


def test_match_free_is_loaded_on_first_use():
    """``matching.match_free`` is the free matcher; other names are not attributes."""
    from coordfit.engine import matching
    from coordfit.engine.matching import free

    assert matching.match_free is free.match_free
    with pytest.raises(AttributeError) as err:
        matching.MATCH_FREE  # noqa: B018
    assert str(err.value) == "module 'coordfit.engine.matching' has no attribute 'MATCH_FREE'"
    with pytest.raises(AttributeError) as err:
        matching.nothing_here  # noqa: B018
    assert str(err.value) == "module 'coordfit.engine.matching' has no attribute 'nothing_here'"


# ---------------------------------------------------------------------- Pairing
def test_a_pairing_holds_integer_indices_and_a_list_of_how():
    p = Pairing([0.0, 2.0], (1.0, 0.0), ("name", "known"))
    assert p.source_index.dtype.kind == "i" and p.target_index.dtype.kind == "i"
    assert p.source_index.tolist() == [0, 2] and p.target_index.tolist() == [1, 0]
    assert p.how == ["name", "known"] and len(p) == 2
    empty = Pairing([], [], [])
    assert empty.source_index.dtype.kind == "i" and empty.target_index.dtype.kind == "i"
    assert len(empty) == 0 and empty.how == []
    assert (empty.unmatched_source, empty.unmatched_target, empty.mode, empty.notes,
            empty.warnings) == ([], [], "name", [], [])


def test_with_unmatched_lists_the_points_left_over():
    a = engine.PointSet.from_array(np.zeros((4, 3)), ["a", "b", "c", "d"])
    b = engine.PointSet.from_array(np.zeros((3, 3)), ["x", "y", "z"])
    p = Pairing.with_unmatched(a, b, [3, 1], [0, 2], ["free", "free"], "free",
                               notes=("one", "two"))
    assert p.source_index.tolist() == [3, 1] and p.target_index.tolist() == [0, 2]
    assert p.how == ["free", "free"] and p.mode == "free"
    assert p.unmatched_source == ["a", "c"] and p.unmatched_target == ["y"]
    assert p.notes == ["one", "two"] and isinstance(p.notes, list)
    none = Pairing.with_unmatched(a, b, [], [], [], "distance")
    assert none.unmatched_source == ["a", "b", "c", "d"]
    assert none.unmatched_target == ["x", "y", "z"]
    assert none.notes == [] and none.mode == "distance"


# ---------------------------------------------------------------------- names
def test_name_key_folds_case_spaces_unicode_form_and_invisible_characters():
    assert name_key(" P1 ", False) == " P1 "
    assert name_key("Ab\u200b", False) == "Ab\u200b"
    assert name_key(" P1 ", True) == "p1"
    assert name_key("STRASSE", True) == "strasse" and name_key("Straße", True) == "strasse"
    assert name_key("\u200bP\u00ad\u200c\u200d\u2060\ufeff1\t", True) == "p1"
    assert name_key("E\u0301", True) == "\u00e9"          # NFD to NFC
    # casefold decomposes U+01F0 (j with caron): the key is in NFC again
    assert name_key("\u01f0", True) == "\u01f0"
    assert name_key("\u01f0".upper(), True) == "\u01f0"


def test_name_keys_fold_ascii_and_other_names_alike():
    names = (" Ab ", "ÄB\u200b ", "x\u0301Y", "q")
    assert name_keys(names, False) == names
    assert name_keys(iter(names), False) == names
    assert name_keys(iter(names), True) == ("ab", "äb", "x\u0301y", "q")
    assert name_keys(["\u01f0", "J\u030c", "P1"], True) == ("\u01f0", "\u01f0", "p1")
    assert name_keys([], True) == ()


def test_normalised_names_refuse_names_equal_once_case_is_ignored():
    ps = engine.PointSet.from_array(np.zeros((3, 3)), ["A", "b", "c "])
    assert normalised_names(ps, False).position("c ") == 2
    assert normalised_names(ps, False).position("a") == -1
    keys = normalised_names(ps, True)
    assert keys.position("a") == 0 and keys.position("c") == 2 and keys.position("c ") == -1
    with pytest.raises(InputError) as err:
        normalised_names(engine.PointSet.from_array(np.zeros((3, 3)), ["x", "P1", "p1"]),
                         True)
    assert str(err.value) == ("row 3, column Name: point names 'P1' (row 2) and 'p1' (row 3) "
                              "are the same when case and spaces are ignored: rename one, or "
                              "match names exactly")
    labelled = engine.PointSet.from_array(np.zeros((2, 3)), ["Ü", "ü"], label="ref.csv")
    with pytest.raises(InputError) as err:
        normalised_names(labelled, True)
    assert err.value.source == "ref.csv" and err.value.row == 2 and err.value.column == "Name"
    assert str(err.value) == ("ref.csv, row 2, column Name: point names 'Ü' (row 1) and 'ü' "
                              "(row 2) are the same when case and spaces are ignored: rename "
                              "one, or match names exactly")


def _named(names, label=""):
    return engine.PointSet.from_array(np.zeros((len(names), 3)), names, label=label)


def test_the_same_names_in_the_same_order_pair_one_to_one():
    p = match_by_name(_named(["a", "b", "c"]), _named(["a", "b", "c"]))
    assert p.source_index.tolist() == [0, 1, 2] and p.target_index.tolist() == [0, 1, 2]
    assert p.how == ["name"] * 3 and p.mode == "name"
    assert p.unmatched_source == [] and p.unmatched_target == [] and p.warnings == []


def test_names_pair_in_source_order_with_the_rest_unmatched():
    p = match_by_name(_named(["c", "x", "a", "b"]), _named(["a", "b", "y", "c"]))
    assert p.source_index.tolist() == [0, 2, 3] and p.target_index.tolist() == [3, 0, 1]
    assert p.how == ["name"] * 3 and p.mode == "name"
    assert p.unmatched_source == ["x"] and p.unmatched_target == ["y"]
    p = match_by_name(_named(["z", "a"]), _named(["a", "q"]))  # partner at position 0
    assert p.source_index.tolist() == [1] and p.target_index.tolist() == [0]


def test_empty_sets_have_no_name_in_common():
    with pytest.raises(MatchError) as err:
        match_by_name(_named([]), _named([]))
    assert str(err.value) == ("no point name appears in both the source and the target: give "
                              "common points the same names, or use free matching")
    p = match_by_name(_named([]), _named([]), require=False)
    assert len(p) == 0 and p.unmatched_source == [] and p.unmatched_target == []


def test_no_common_name_is_refused_unless_not_required():
    a, b = _named(["a", "b"], "meas.csv"), _named(["x", "y"], "ref.csv")
    with pytest.raises(MatchError) as err:
        match_by_name(a, b)
    assert str(err.value) == ("no point name appears in both meas.csv and ref.csv: give common "
                              "points the same names, or use free matching")
    assert err.value.hint == (("matching", "free"),)
    p = match_by_name(a, b, require=False)
    assert len(p) == 0 and p.unmatched_source == ["a", "b"] and p.unmatched_target == ["x", "y"]
    assert p.warnings == []


def test_no_common_name_but_names_differing_in_case_suggests_ignore_case():
    a, b = _named(["P1", "Q07"], "meas.csv"), _named(["p1", "Q7"], "ref.csv")
    with pytest.raises(MatchError) as err:
        match_by_name(a, b)
    assert str(err.value) == (
        "no point name appears in both meas.csv and ref.csv; measured / reference names that "
        "differ only in case, spaces, Unicode form or invisible characters are not paired: "
        "'P1' / 'p1'; set ignore_case to TRUE to pair them, or correct the names; measured / "
        "reference names that differ only by leading zeros are not paired: 'Q07' / 'Q7'; "
        "correct the names (ignore_case does not pair them)")
    assert err.value.hint == (("ignore_case", True),)


@pytest.mark.parametrize("ignore_case", [False, True])
def test_no_common_name_but_leading_zeros_suggests_correcting_them(ignore_case):
    a, b = _named(["P07", "b"]), _named(["P7", "c"])
    with pytest.raises(MatchError) as err:
        match_by_name(a, b, ignore_case=ignore_case)
    assert str(err.value) == (
        "no point name appears in both the source and the target; measured / reference names "
        "that differ only by leading zeros are not paired: 'P07' / 'P7'; correct the names "
        f"(ignore_case {'is TRUE and ' if ignore_case else ''}does not pair them), or use "
        "free matching")
    assert err.value.hint == (("matching", "free"),)


def test_near_misses_beside_pairs_are_a_warning():
    p = match_by_name(_named(["a", "P1", "x"]), _named(["p1", "a", "y"]))
    assert p.source_index.tolist() == [0] and p.target_index.tolist() == [1]
    assert p.warnings == [
        "measured / reference names that differ only in case, spaces, Unicode form or "
        "invisible characters are not paired: 'P1' / 'p1'; set ignore_case to TRUE to pair "
        "them, or correct the names"]
    p = match_by_name(_named(["a", "P01"]), _named(["p1", "a"]), ignore_case=True)
    assert p.warnings == [
        "measured / reference names that differ only by leading zeros are not paired: "
        "'P01' / 'p1'; correct the names (ignore_case is TRUE and does not pair them)"]


def test_near_misses_name_case_before_zeros_and_every_partner():
    assert near_misses(["cp07", "P7", "q"], ["CP07", "P07", "r"]) == [
        ("cp07", "CP07", "case"), ("P7", "P07", "zeros")]
    # a case near miss hides a zeros one of the same name; identical names are no near miss
    assert near_misses(["P07"], ["P7", "p07"]) == [("P07", "p07", "case")]
    assert near_misses(["P1"], ["P1"]) == []
    # names not near anything before one that is; several partners each
    assert near_misses(["x", "p1", "Q7"], iter(["P1", " p1", "Q007", "q07"])) == [
        ("p1", "P1", "case"), ("p1", " p1", "case"), ("Q7", "Q007", "zeros"),
        ("Q7", "q07", "zeros")]
    # zeros inside a number are kept: P0070 is P70, not P7
    assert near_misses(["P0070", "A10"], ["P7", "A1"]) == []
    assert near_misses(["P0070"], ["P70"]) == [("P0070", "P70", "zeros")]
    assert near_misses([], ["P1"]) == [] and near_misses(["P1"], []) == []


def test_near_miss_text_names_ten_pairs_and_counts_the_rest():
    def pairs(k, kind):
        return [(f"a{i}", f"A{i}", kind) for i in range(k)]

    head = ("measured / reference names that differ only in case, spaces, Unicode form or "
            "invisible characters are not paired: ")
    tail = "; set ignore_case to TRUE to pair them, or correct the names"
    ten = ", ".join(f"'a{i}' / 'A{i}'" for i in range(10))
    assert near_miss_text(pairs(10, "case"), False) == head + ten + tail
    assert near_miss_text(pairs(11, "case"), False) == head + ten + " and 1 more" + tail
    assert near_miss_text(pairs(13, "case"), True) == head + ten + " and 3 more" + tail
    zeros = ("measured / reference names that differ only by leading zeros are not paired: "
             + ten + " and 2 more; correct the names (ignore_case does not pair them)")
    assert near_miss_text(pairs(12, "zeros"), False) == zeros
    both = pairs(1, "case") + [("b07", "b7", "zeros")]
    assert near_miss_text(both, False) == (
        head + "'a0' / 'A0'" + tail + "; measured / reference names that differ only by "
        "leading zeros are not paired: 'b07' / 'b7'; correct the names (ignore_case does not "
        "pair them)")
    assert near_miss_text([], False) == ""


def test_near_miss_text_escapes_names_that_look_alike():
    """An NFD name beside its NFC twin is shown by code points; names that differ visibly
    are shown as typed."""
    text = near_miss_text([("Pe\u0301", "P\u00e9", "case"), ("Ä1", "ä1", "case")], False)
    assert "'Pe\\u0301' / 'P\\xe9', 'Ä1' / 'ä1';" in text
