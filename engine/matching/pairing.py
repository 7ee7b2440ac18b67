"""The result of common-point matching.

Examples
--------
>>> p = Pairing(source_index=[0, 2], target_index=[1, 0], how=["name", "name"],
...             unmatched_source=["B"], unmatched_target=[])
>>> len(p)
2
"""
from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from ..points import PointSet


@dataclass
class Pairing:
    """Index pairs into a source and a target :class:`~coordfit.engine.points.PointSet`.

    Attributes
    ----------
    source_index, target_index : ndarray of int
        ``source[source_index[k]]`` corresponds to ``target[target_index[k]]``.
    how : list of str
        For each pair how it was found: ``name``, ``known``, ``distance`` or ``free``.
    unmatched_source, unmatched_target : list of str
        Names of the points that found no partner.
    mode : str
        The matching mode that produced the pairing.
    notes : list of str
        What the matcher decided on its own (tolerances used, rounds).
    warnings : list of str
        What the user should look at (names that nearly agree but were not paired).
    """

    source_index: NDArray[np.intp]
    target_index: NDArray[np.intp]
    how: list
    unmatched_source: list = field(default_factory=list)
    unmatched_target: list = field(default_factory=list)
    mode: str = "name"
    notes: list = field(default_factory=list)
    warnings: list = field(default_factory=list)

    def __post_init__(self):
        self.source_index = np.asarray(self.source_index, dtype=int)
        self.target_index = np.asarray(self.target_index, dtype=int)
        self.how = list(self.how)

    def __len__(self) -> int:
        return len(self.source_index)

    @classmethod
    def with_unmatched(cls, source: PointSet, target: PointSet, source_index: NDArray[np.intp],
                       target_index: NDArray[np.intp], how: list[str], mode: str,
                       notes: Iterable[str] = ()) -> Pairing:
        """Build a pairing and list the points of both sets left without a partner."""
        def left_over(points, index):
            alone = np.ones(len(points), dtype=bool)
            alone[np.asarray(index, dtype=np.intp)] = False
            return [points.names[i] for i in np.flatnonzero(alone)]

        return cls(source_index=source_index, target_index=target_index, how=how,
                   unmatched_source=left_over(source, source_index),
                   unmatched_target=left_over(target, target_index),
                   mode=mode, notes=list(notes))
