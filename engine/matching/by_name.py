"""Pair points whose names agree.

Examples
--------
>>> from coordfit.engine.points import PointSet
>>> a = PointSet.from_array([[0, 0, 0], [1, 0, 0], [2, 0, 0]], names=["1", "2", "x"])
>>> b = PointSet.from_array([[0, 0, 0], [1, 0, 0]], names=["2", "1"])
>>> p = match_by_name(a, b)
>>> p.source_index.tolist(), p.target_index.tolist(), p.unmatched_source
([0, 1], [1, 0], ['x'])
>>> match_by_name(PointSet.from_array([[0, 0, 0]], ["P1 "]),
...               PointSet.from_array([[0, 0, 0]], ["p1"]), ignore_case=True).how
['name']
>>> near_misses(["cp07", "P7", "q"], ["CP07", "P07", "r"])
[('cp07', 'CP07', 'case'), ('P7', 'P07', 'zeros')]
"""
from __future__ import annotations

import re
import unicodedata
from collections.abc import Iterable, Sequence
from operator import methodcaller

import numpy as np

from ..errors import InputError, MatchError
from ..name_index import NameIndex
from ..points import PointSet
from .pairing import Pairing

# zero-width space, non-joiner, joiner, word joiner, byte-order mark, soft hyphen
INVISIBLE = dict.fromkeys(map(ord, "\u200b\u200c\u200d\u2060\ufeff\u00ad"))
LEADING_ZEROS = re.compile(r"(?<![0-9])0+(?=[0-9])")
NAMED_PAIRS = 10  # near-miss pairs named in a message, the rest counted


def name_key(name: str, ignore_case: bool) -> str:
    """The key names are compared by: the name as typed, or with ``ignore_case`` trimmed,
    case-folded, in Unicode NFC and without invisible (zero-width) characters.

    Examples
    --------
    >>> name_key(" P\u200b1 ", True), name_key(" P1", False)
    ('p1', ' P1')
    """
    if not ignore_case:
        return name
    text = unicodedata.normalize("NFC", name).translate(INVISIBLE).strip().casefold()
    return unicodedata.normalize("NFC", text)


def near_misses(source_names: Iterable[str], target_names: Iterable[str]
                ) -> list[tuple[str, str, str]]:
    """Pairs (measured, reference, kind) of names that are not equal but nearly: equal
    once trimmed, case-folded, in NFC and without invisible characters (kind ``case``),
    or once leading zeros of numbers are dropped too (``zeros``: P7 and P07)."""
    target_names, source_names = tuple(target_names), tuple(source_names)
    t_keys, s_keys = name_keys(target_names, True), name_keys(source_names, True)
    # keys equal once leading zeros are dropped are equal once every zero is: only names
    # whose zero-free key appears on the other side can be near misses
    t_loose, s_loose = (list(map(methodcaller("replace", "0", ""), k)) for k in (t_keys, s_keys))
    common = set(t_loose).intersection(s_loose)
    by_key: dict = {}
    for name, key, loose in zip(target_names, t_keys, t_loose):
        if loose in common:
            by_key.setdefault(key, []).append(name)
            by_key.setdefault(("zeros", LEADING_ZEROS.sub("", key)), []).append(name)
    found = []
    for name, key, loose in zip(source_names, s_keys, s_loose):
        if loose not in common:
            continue
        for kind, near in (("case", key), ("zeros", ("zeros", LEADING_ZEROS.sub("", key)))):
            hits = [(name, t, kind) for t in by_key.get(near, ()) if t != name]
            if hits:
                found += hits
                break
    return found


def _shown(name: str, other: str) -> str:
    """``name`` quoted, with its code points escaped where it would look like ``other``
    (NFD against NFC: ``'Pe\\u0301'`` beside ``'P\\xe9'``)."""
    same_look = unicodedata.normalize("NFC", name) == unicodedata.normalize("NFC", other)
    return ascii(name) if same_look else repr(name)


def near_miss_text(pairs: Sequence[tuple[str, str, str]], ignore_case: bool) -> str:
    """What to say of near-miss name pairs (see :func:`near_misses`)."""
    def listed(kind):
        shown = [f"{_shown(s, t)} / {_shown(t, s)}" for s, t, k in pairs if k == kind]
        more = len(shown) - NAMED_PAIRS
        return ", ".join(shown[:NAMED_PAIRS]) + (f" and {more} more" if more > 0 else "")

    parts = []
    if any(k == "case" for *_, k in pairs):
        parts.append(f"measured / reference names that differ only in case, spaces, Unicode "
                     f"form or invisible characters are not paired: {listed('case')}; set "
                     "ignore_case to TRUE to pair them, or correct the names")
    if any(k == "zeros" for *_, k in pairs):
        parts.append(f"measured / reference names that differ only by leading zeros are not "
                     f"paired: {listed('zeros')}; correct the names (ignore_case "
                     f"{'is TRUE and ' if ignore_case else ''}does not pair them)")
    return "; ".join(parts)


def name_keys(names: Iterable[str], ignore_case: bool) -> tuple[str, ...]:
    """:func:`name_key` of each name; ASCII names (the usual ones) at C speed.

    Examples
    --------
    >>> name_keys(("P1 ", " Ä​"), True)
    ('p1', 'ä')
    """
    names = tuple(names)
    if not ignore_case:
        return names
    # an ASCII name's key is the name stripped and lower-cased (NFC leaves it, it holds no
    # invisible characters, and casefold is lower); the others take name_key
    keys = list(map(str.lower, map(str.strip, names)))
    for i in np.flatnonzero(~np.fromiter(map(str.isascii, names), dtype=bool,
                                         count=len(names))):
        keys[i] = name_key(names[i], True)
    return tuple(keys)


def normalised_names(points: PointSet, ignore_case: bool) -> NameIndex:
    """The points' name keys (:func:`name_key`), indexed for lookups; with ``ignore_case``
    keys are trimmed, case-folded, in NFC and without invisible characters.

    Raises
    ------
    InputError
        When two names become equal once trimmed and case-folded.
    """
    if not ignore_case:
        return points.name_index
    keys = NameIndex.of(name_keys(points.names, True))
    repeat = keys.first_repeat()
    if repeat is not None:
        j, i = repeat
        raise InputError(
            f"point names {points.names[j]!r} (row {points.rows[j]}) and {points.names[i]!r} "
            f"(row {points.rows[i]}) are the same when case and spaces are ignored: "
            "rename one, or match names exactly", source=points.label or None,
            row=points.rows[i], column="Name")
    return keys


def match_by_name(source: PointSet, target: PointSet, *, ignore_case: bool = False,
                  require: bool = True) -> Pairing:
    """Pairs of points with the same name, in source order.

    Parameters
    ----------
    source, target : PointSet
    ignore_case : bool
        Compare names trimmed and case-insensitively.
    require : bool
        Raise when no name is common (otherwise return an empty pairing).

    Raises
    ------
    MatchError
        When no name appears in both sets and ``require`` is set.
    """
    src_keys = normalised_names(source, ignore_case)
    tgt_keys = normalised_names(target, ignore_case)
    if len(src_keys) and src_keys.names == tgt_keys.names:  # the same names, in order
        every = np.arange(len(src_keys))
        return Pairing(every, every.copy(), ["name"] * len(every), mode="name")
    partner = src_keys.positions_in(tgt_keys)
    src_idx = np.flatnonzero(partner >= 0)  # source order
    tgt_idx = partner[src_idx]
    pairing = Pairing.with_unmatched(source, target, src_idx, tgt_idx,
                                     ["name"] * len(src_idx), mode="name")
    near = (near_misses(pairing.unmatched_source, pairing.unmatched_target)
            if pairing.unmatched_source and pairing.unmatched_target else [])
    if not len(src_idx) and require:
        where = (f"no point name appears in both {source.label or 'the source'} and "
                 f"{target.label or 'the target'}")
        if any(k == "case" for *_, k in near) and not ignore_case:
            raise MatchError(f"{where}; {near_miss_text(near, ignore_case)}",
                             hint=(("ignore_case", True),))
        if near:
            raise MatchError(f"{where}; {near_miss_text(near, ignore_case)}, or use free "
                             "matching", hint=(("matching", "free"),))
        raise MatchError(f"{where}: give common points the same names, or use free matching",
                         hint=(("matching", "free"),))
    if near:
        pairing.warnings.append(near_miss_text(near, ignore_case))
    return pairing
