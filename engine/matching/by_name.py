"""Pair points whose names agree.

Examples
--------
>>> from engine.points import PointSet
>>> a = PointSet.from_array([[0, 0, 0], [1, 0, 0], [2, 0, 0]], names=["1", "2", "x"])
>>> b = PointSet.from_array([[0, 0, 0], [1, 0, 0]], names=["2", "1"])
>>> p = match_by_name(a, b)
>>> p.source_index.tolist(), p.target_index.tolist(), p.unmatched_source
([0, 1], [1, 0], ['x'])
"""
from __future__ import annotations

from ..errors import MatchError
from ..points import PointSet
from .pairing import Pairing


def match_by_name(source: PointSet, target: PointSet) -> Pairing:
    """Pairs of points with identical names, in source order.

    Raises
    ------
    MatchError
        When no name appears in both sets.
    """
    positions = target._positions
    src_idx, tgt_idx = [], []
    for i, name in enumerate(source.names):
        j = positions.get(name)
        if j is not None:
            src_idx.append(i)
            tgt_idx.append(j)
    if not src_idx:
        raise MatchError(
            f"no point name appears in both {source.label or 'the source'} and "
            f"{target.label or 'the target'}: give common points the same names")
    paired_s, paired_t = set(src_idx), set(tgt_idx)
    return Pairing(
        source_index=src_idx, target_index=tgt_idx, how=["name"] * len(src_idx),
        unmatched_source=[n for i, n in enumerate(source.names) if i not in paired_s],
        unmatched_target=[n for j, n in enumerate(target.names) if j not in paired_t],
        mode="name")
