"""Pair points whose names agree.

Examples
--------
>>> from engine.points import PointSet
>>> a = PointSet.from_array([[0, 0, 0], [1, 0, 0], [2, 0, 0]], names=["1", "2", "x"])
>>> b = PointSet.from_array([[0, 0, 0], [1, 0, 0]], names=["2", "1"])
>>> p = match_by_name(a, b)
>>> p.source_index.tolist(), p.target_index.tolist(), p.unmatched_source
([0, 1], [1, 0], ['x'])
>>> match_by_name(PointSet.from_array([[0, 0, 0]], ["P1 "]),
...               PointSet.from_array([[0, 0, 0]], ["p1"]), ignore_case=True).how
['name']
"""
from __future__ import annotations

from itertools import repeat

import numpy as np

from ..errors import InputError, MatchError
from ..points import PointSet
from .pairing import Pairing


def normalised_names(points: PointSet, ignore_case: bool) -> dict:
    """Name key -> index; with ``ignore_case`` keys are trimmed and case-folded.

    Raises
    ------
    InputError
        When two names become equal once trimmed and case-folded.
    """
    if not ignore_case:
        return points._positions
    keys: dict[str, int] = {}
    for i, name in enumerate(points.names):
        key = name.strip().casefold()
        if key in keys:
            j = keys[key]
            raise InputError(
                f"point names {points.names[j]!r} (row {points.rows[j]}) and {name!r} "
                f"(row {points.rows[i]}) are the same when case and spaces are ignored: "
                "rename one, or match names exactly", source=points.label or None,
                row=points.rows[i], column="Name")
        keys[key] = i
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
    positions = normalised_names(target, ignore_case)
    # the keys are in source order (index i ascending); look all of them up at C speed
    tgt = np.fromiter(map(positions.get, src_keys, repeat(-1)), dtype=np.intp,
                      count=len(src_keys))
    found = tgt >= 0
    src_idx = np.fromiter(src_keys.values(), dtype=np.intp, count=len(src_keys))[found]
    tgt_idx = tgt[found]
    if not len(src_idx) and require:
        raise MatchError(
            f"no point name appears in both {source.label or 'the source'} and "
            f"{target.label or 'the target'}: give common points the same names, or use "
            "free matching", hint=(("matching", "free"),))
    return Pairing.with_unmatched(source, target, src_idx, tgt_idx, ["name"] * len(src_idx),
                                  mode="name")
