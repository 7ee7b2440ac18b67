"""Which of a site calibration's two adjustments each common point is in.

A point's Use mark (:attr:`coordfit.engine.points.PointSet.uses`) puts it in both the
horizontal and the vertical adjustment (``Y``), in the horizontal one alone (``H``: its
height and elevation do not count) or in the vertical one alone (``V``: its grid easting
and northing do not count; its latitude and longitude still place it on the plane).
Either table may carry the mark; a pair takes the narrower one.

Examples
--------
>>> import numpy as np
>>> from coordfit.engine.matching import Pairing
>>> from coordfit.engine.points import PointSet
>>> m = PointSet(names=("a", "b", "c"), coords=np.zeros((3, 3)), uses=("Y", "H", "Y"))
>>> g = PointSet(names=("a", "b", "c"), coords=np.zeros((3, 3)), uses=("Y", "Y", "V"))
>>> parts = adjustments_of(m, g, Pairing([0, 1, 2], [0, 1, 2], ["name"] * 3), "plane")
>>> parts.marks, parts.vertical(Pairing([0, 1, 2], [0, 1, 2], ["name"] * 3)).source_index.tolist()
(('Y', 'H', 'V'), [0, 2])
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from ..errors import InputError
from ..matching import Pairing
from ..points import USE_MARKS, PointSet

IN_HORIZONTAL = frozenset({"Y", "H"})
IN_VERTICAL = frozenset({"Y", "V"})


@dataclass(frozen=True)
class Adjustments:
    """The Use mark of each common point (in the pairing's order): Y, H or V."""

    marks: tuple

    @property
    def partial(self) -> bool:
        """Some point is in one adjustment only."""
        return any(mark != "Y" for mark in self.marks)

    def horizontal(self, pairing: Pairing) -> Pairing:
        """The pairs of the horizontal adjustment (marked Y or H)."""
        return _pairs(pairing, marked(self.marks, IN_HORIZONTAL))

    def vertical(self, pairing: Pairing) -> Pairing:
        """The pairs of the vertical adjustment (marked Y or V)."""
        return _pairs(pairing, marked(self.marks, IN_VERTICAL))

    def rows(self, measured: PointSet, reference: PointSet, pairing: Pairing
             ) -> CommonRows | None:
        """The result's rows, every common point (None when every point is in both
        adjustments: the horizontal adjustment's rows are then the result's)."""
        if not self.partial:
            return None
        return CommonRows(marks=self.marks,
                          source_names=tuple(measured.names[i] for i in pairing.source_index),
                          target_names=tuple(reference.names[j] for j in pairing.target_index),
                          how=list(pairing.how),
                          target_coords=reference.coords[pairing.target_index])


@dataclass(frozen=True)
class CommonRows:
    """The rows of a site result whose points are not all in both adjustments: each
    common point's mark, names, how it was found and grid coordinates."""

    marks: tuple
    source_names: tuple
    target_names: tuple
    how: list
    target_coords: np.ndarray

    @property
    def horizontal(self) -> np.ndarray:
        """Which rows are in the horizontal adjustment."""
        return marked(self.marks, IN_HORIZONTAL)

    @property
    def vertical(self) -> np.ndarray:
        """Which rows are in the vertical adjustment."""
        return marked(self.marks, IN_VERTICAL)


def marked(marks: tuple, part: frozenset) -> np.ndarray:
    """Which of the points with Use ``marks`` are in an adjustment (``part``: the marks
    that put a point in it, :data:`IN_HORIZONTAL` or :data:`IN_VERTICAL`).

    Examples
    --------
    >>> marked(("Y", "H", "V"), IN_VERTICAL).tolist()
    [True, False, True]
    """
    return np.array([mark in part for mark in marks], dtype=bool)


def spread(values: ArrayLike | None, rows: np.ndarray) -> np.ndarray | None:
    """Per-point ``values`` of the points where ``rows`` holds, as one per row: NaN (False
    for flags, 0 for counts) where it does not; None stays None.

    Examples
    --------
    >>> spread(np.array([1.5, 2.5]), np.array([True, False, True]))
    array([1.5, nan, 2.5])
    """
    if values is None:
        return None
    values = np.asarray(values)
    fill = False if values.dtype == bool else 0 if values.dtype.kind in "iu" else np.nan
    out = np.full((len(rows),) + values.shape[1:], fill,
                  dtype=values.dtype if values.dtype.kind in "biu" else float)
    out[rows] = values
    return out


def adjustments_of(measured: PointSet, reference: PointSet, pairing: Pairing,
                   vertical: str) -> Adjustments:
    """The adjustments of each pair of ``pairing``, from the Use marks of both tables.

    Raises
    ------
    InputError
        A pair marked H in one table and V in the other (it would be in neither), a
        point marked V when there is no vertical adjustment, or an adjustment left
        without points.
    """
    marks = []
    for i, j in zip(pairing.source_index, pairing.target_index):
        mine, theirs = measured.use_of(i), reference.use_of(j)
        if "Y" not in (mine, theirs) and mine != theirs:
            raise InputError(f"point {measured.names[i]} is marked {mine} in the measured "
                             f"table and {theirs} in the reference table: it would be in "
                             "neither adjustment; give it one mark, or N to keep it out",
                             source=reference.label or None, row=reference.rows[j],
                             column="Use")
        marks.append(theirs if mine == "Y" else mine)
    parts = Adjustments(tuple(marks))
    if not parts.partial:
        return parts
    if vertical == "none" and "V" in marks:
        k = marks.index("V")
        ps, index = ((measured, pairing.source_index) if measured.use_of(pairing.source_index[k])
                     == "V" else (reference, pairing.target_index))
        raise InputError(f"point {ps.names[index[k]]} is marked V ({USE_MARKS['V']}), but "
                         "setting vertical is none: there is no vertical adjustment; mark "
                         "it Y, H or N, or choose vertical = shift or plane",
                         source=ps.label or None, row=ps.rows[index[k]], column="Use",
                         hint=(("vertical", "shift"),))
    if not any(mark in IN_HORIZONTAL for mark in marks):
        raise InputError("every common point is marked V (vertical only): the horizontal "
                         "adjustment has no point; mark at least 2 points Y or H",
                         source=reference.label or None, column="Use")
    if vertical != "none" and not any(mark in IN_VERTICAL for mark in marks):
        raise InputError("every common point is marked H (horizontal only): the vertical "
                         "adjustment has no point; mark points Y or V, or choose vertical = "
                         "none", source=reference.label or None, column="Use",
                         hint=(("vertical", "none"),))
    return parts


def _pairs(pairing: Pairing, keep: np.ndarray) -> Pairing:
    """The pairs of ``pairing`` where ``keep`` holds, with its unmatched points and notes."""
    if keep.all():
        return pairing
    k = np.flatnonzero(keep)
    return Pairing(source_index=pairing.source_index[k], target_index=pairing.target_index[k],
                   how=[pairing.how[i] for i in k], unmatched_source=pairing.unmatched_source,
                   unmatched_target=pairing.unmatched_target, mode=pairing.mode,
                   notes=pairing.notes, warnings=pairing.warnings)
