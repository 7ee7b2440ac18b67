"""Name matching as an array join, checked against a plain dictionary join written here.

Random name sets (shared and missing names, Unicode names, names that only differ in
case, spaces, Unicode form, invisible characters or a trailing NUL, duplicates once
case is ignored, empty sets) are matched with ``ignore_case`` off and on; the pairs,
their order, the unmatched lists, the warnings and the errors must be those of the
reference join; check points (names in both tables, not used in both fits) likewise.
The same runs again with a hash that collides all the time, so the exact paths the
hashes fall back to are held to the same answers.
"""
import pickle
import re
import unicodedata

import numpy as np
import pytest

import coordfit.engine.name_index  # noqa: F401  (engine.name_index, patched below)
from coordfit import engine
from coordfit.engine.checkpoints import check_pairs
from coordfit.engine.errors import InputError, MatchError
from coordfit.engine.matching.by_name import (
    match_by_name,
    name_key,
    name_keys,
    near_miss_text,
    near_misses,
)
from coordfit.engine.name_index import NameIndex

# names that are equal, or nearly, once trimmed, case-folded, in NFC and without
# invisible characters; and plain ones
NEAR = ["P1", "p1", " P1", "P1\t", "P\u200b1", "straße", "STRASSE", "Straße",
        "\u00e9", "e\u0301", "\u00c9 ", "a", "a\x00", "A", "\x1cb", "b", "ﬁ1", "FI1",
        "Ω", "\u2126", "点1", "点1 ", "cp07", "CP07", "P07", "P7", "\u00ad7", "7"]


def reference_join(source, target, ignore_case):
    """(pairs, unmatched source, unmatched target) by dictionaries, or the error text."""
    def keyed(names, label):
        keys = {}
        for row, name in enumerate(names, start=1):
            key = name_key(name, ignore_case)
            if key in keys:
                first = keys[key]
                if ignore_case:
                    return (f"{label}, row {row}, column Name: point names "
                            f"{names[first - 1]!r} (row {first}) and {name!r} (row {row}) "
                            "are the same when case and spaces are ignored: rename one, or "
                            "match names exactly")
                return None  # a PointSet refuses it first
            keys[key] = row
        return keys

    src, tgt = keyed(source, "measured"), keyed(target, "reference")
    for keys in (src, tgt):
        if isinstance(keys, str):
            return keys
    pairs = [(row - 1, tgt[key] - 1) for key, row in src.items() if key in tgt]
    paired_s = {i for i, _ in pairs}
    paired_t = {j for _, j in pairs}
    return (pairs, [n for i, n in enumerate(source) if i not in paired_s],
            [n for j, n in enumerate(target) if j not in paired_t])


def reference_near_misses(source, target):
    """Near-miss pairs as the matcher names them, name by name."""
    def zeros(name):
        return re.sub(r"(?<![0-9])0+(?=[0-9])", "", name_key(name, True))

    found = []
    for s in source:
        hits = [(s, t, "case") for t in target if t != s and name_key(t, True) == name_key(s, True)]
        found += hits or [(s, t, "zeros") for t in target if t != s and zeros(t) == zeros(s)]
    return found


def points(names, label):
    return engine.PointSet.from_array(np.zeros((len(names), 3)), names, label=label)


def random_names(rng, size, near=True):
    """Unique names: plain ones, Unicode ones and (``near``) the near ones above."""
    pool = [f"P{k}" for k in rng.integers(0, 3 * size + 1, size)]
    pool += [f"Ü{k}" for k in rng.integers(0, size + 1, size // 4)]
    if near:
        pool += [NEAR[k] for k in rng.choice(len(NEAR), min(len(NEAR), size // 3 + 1),
                                              replace=False)]
    pool = [pool[k] for k in rng.permutation(len(pool))]
    return list(dict.fromkeys(pool))[:size]


def check_join(source, target, ignore_case):
    expected = reference_join(source, target, ignore_case)
    a, b = points(source, "measured"), points(target, "reference")
    if isinstance(expected, str):
        with pytest.raises(InputError) as err:
            match_by_name(a, b, ignore_case=ignore_case, require=False)
        assert str(err.value) == expected
        return
    pairs, alone_s, alone_t = expected
    got = match_by_name(a, b, ignore_case=ignore_case, require=False)
    assert list(zip(got.source_index.tolist(), got.target_index.tolist())) == pairs
    assert got.how == ["name"] * len(pairs)
    assert got.unmatched_source == alone_s and got.unmatched_target == alone_t
    near = reference_near_misses(alone_s, alone_t)
    assert near == (near_misses(alone_s, alone_t) if alone_s and alone_t else [])
    assert got.warnings == ([near_miss_text(near, ignore_case)] if near else [])
    if not pairs:
        with pytest.raises(MatchError):
            match_by_name(a, b, ignore_case=ignore_case)


@pytest.fixture(params=["python hash", "colliding hash"])
def hashing(request, monkeypatch):
    if request.param == "colliding hash":  # three hash values for all names
        monkeypatch.setattr(engine.name_index, "_hash", lambda name: len(name) % 3)
    return request.param


@pytest.mark.parametrize("ignore_case", [False, True])
def test_random_name_sets_join_as_the_dictionary_join(hashing, ignore_case):
    rng = np.random.default_rng(21)
    variants = (str.lower, str.upper, lambda n: f" {n}", lambda n: f"{n}\u200b", str)
    for trial in range(90):
        source = random_names(rng, int(rng.integers(0, 40)), near=trial % 2 == 0)
        target = random_names(rng, int(rng.integers(0, 40)), near=trial % 2 == 0)
        if trial % 3 == 0:  # the same points, in another order, some missing
            target = [source[k] for k in rng.permutation(len(source)) if rng.random() < 0.9]
        elif trial % 3 == 1:  # names typed differently (paired when case is ignored)
            target = list(dict.fromkeys(variants[rng.integers(len(variants))](source[k])
                                        for k in rng.permutation(len(source))))
        check_join(source, target, ignore_case)


@pytest.mark.parametrize("ignore_case", [False, True])
def test_edge_sets_join_as_the_dictionary_join(hashing, ignore_case):
    for source, target in [([], []), (["A"], []), ([], ["A"]), (["A"], ["A"]),
                           (["A", "B"], ["B", "A"]), (["a", "a\x00"], ["a\x00"]),
                           (NEAR, NEAR[::-1]), (NEAR[:14], NEAR[14:]),
                           (["P1", "x"], ["p1", "y"]), (["e\u0301"], ["\u00e9"])]:
        check_join(source, target, ignore_case)


def test_duplicate_names_are_refused_as_before(hashing):
    rng = np.random.default_rng(5)
    for _ in range(40):
        names = [f"N{k}" for k in rng.integers(0, 30, int(rng.integers(2, 40)))]
        seen, expected = {}, None
        for row, name in enumerate(names, start=1):
            if name in seen:
                expected = (f"pts, row {row}, column Name: point name {name!r} appears twice "
                            f"(rows {seen[name]} and {row}): rename one of them")
                break
            seen[name] = row
        if expected is None:
            assert points(names, "pts").names == tuple(names)
            continue
        with pytest.raises(InputError) as err:
            points(names, "pts")
        assert str(err.value) == expected
    # names equal only under a colliding hash are not duplicates
    assert points(["ab", "cd", "a\x00", "a"], "pts").index("a") == 3


def test_ascii_keys_are_name_key_exactly():
    chars = [chr(c) for c in range(128)]
    names = [f"{a}P{b}q{a}" for a in chars for b in chars[::7]] + chars
    assert name_keys(names, True) == tuple(name_key(n, True) for n in names)
    assert name_keys(names, False) == tuple(names)
    other = ["ÄB ", " straße", "e\u0301", "\u200bX", "Ω1"]
    assert name_keys(other, True) == ("äb", "strasse", "\u00e9", "x", "ω1")
    assert all(unicodedata.is_normalized("NFC", k) for k in name_keys(other, True))


def test_index_lookups_and_pickling():
    ps = points(["b", "a", "c"], "pts")
    assert [ps.index(n) for n in "abc"] == [1, 0, 2]
    with pytest.raises(KeyError, match="no point named 'x' in pts"):
        ps.index("x")
    copy = pickle.loads(pickle.dumps(ps))
    assert "_name_index" not in copy.__dict__ and copy.index("c") == 2
    assert copy.names == ps.names
    joined = NameIndex.of(["c", "z", "b"]).positions_in(ps.name_index)
    assert joined.tolist() == [2, -1, 0]


def test_many_names_join_in_order_and_shuffled():
    n = 200_000
    names = [str(k) for k in range(n)]
    perm = np.random.default_rng(0).permutation(n)
    src = NameIndex.of(names)
    assert (src.positions_in(NameIndex.of(names)) == np.arange(n)).all()
    shuffled = NameIndex.of([names[k] for k in perm[: n // 2]] + ["x"])
    found = src.positions_in(shuffled)
    expected = np.full(n, -1)
    expected[perm[: n // 2]] = np.arange(n // 2)
    assert (found == expected).all()


def reference_check_pairs(source_all, target_all, source_used, target_used, ignore_case):
    """Check points by dictionaries: names in both tables and not used in both fits."""
    def key(name):
        return name_key(name, ignore_case)

    used_s = {key(n) for n in source_used}
    used_t = {key(n) for n in target_used}
    target_at = {key(n): j for j, n in enumerate(target_all)}  # the last of equal keys
    return [(i, target_at[key(n)]) for i, n in enumerate(source_all)
            if key(n) in target_at and not (key(n) in used_s and key(n) in used_t)]


@pytest.mark.parametrize("ignore_case", [False, True])
def test_check_points_pair_as_the_dictionary_join(hashing, ignore_case):
    rng = np.random.default_rng(8)
    for _ in range(60):
        source = random_names(rng, int(rng.integers(0, 30)), near=bool(rng.integers(2)))
        target = random_names(rng, int(rng.integers(0, 30)), near=bool(rng.integers(2)))
        if rng.random() < 0.5:
            target = [source[k] for k in rng.permutation(len(source))] + target[:3]
            target = list(dict.fromkeys(target))
        a, b = points(source, "measured"), points(target, "reference")
        used_a = a.subset(np.flatnonzero(rng.random(len(source)) < 0.7))
        used_b = b.subset(np.flatnonzero(rng.random(len(target)) < 0.7))
        si, ti = check_pairs(a, b, used_a, used_b, ignore_case=ignore_case)
        assert list(zip(si.tolist(), ti.tolist())) == reference_check_pairs(
            source, target, used_a.names, used_b.names, ignore_case)
