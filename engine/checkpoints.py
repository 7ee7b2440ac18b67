"""Check points: points of both tables left out of the fit, with residuals against it.

A point kept out of the fit (Use = N) in either table but present in both is
an independent check of the transformation: it did not pull the parameters
towards itself, so its residual shows what a new point will see. Check points
are paired by name (trimmed and case-insensitively when asked).

Examples
--------
>>> import numpy as np
>>> from coordfit.engine.points import PointSet
>>> from coordfit.engine.transform import Transform
>>> every = PointSet.from_array(np.eye(3), names=["a", "b", "c"])
>>> used = every.subset([0, 1])
>>> cp = check_points(Transform(np.eye(3), [0, 0, 0.5]), every, every, used, every)
>>> cp.source_names, cp.ds.tolist()
(('c',), [0.5])
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from .matching.by_name import name_keys
from .name_index import NameIndex
from .points import PointSet
from .transform import Transform

if TYPE_CHECKING:
    from .frames import LocalFrame
    from .site.pipeline import SiteTransform


@dataclass
class CheckPoints:
    """Residuals ``reference - transform(measured)`` of the check points (k, 3), and their
    reference coordinates (k, 3).

    ``alone_source`` and ``alone_target`` name the points kept out of the fit (Use = N)
    that have no partner in the other table: neither fitted nor checked, they are
    listed with the unmatched points.
    """

    source_names: tuple
    target_names: tuple
    residuals: np.ndarray
    ds: np.ndarray
    dh: np.ndarray
    target_coords: np.ndarray
    alone_source: tuple = ()
    alone_target: tuple = ()
    local: LocalFrame | None = None  # the local east-north-up frame of a geocentric reference

    @property
    def enu(self) -> np.ndarray | None:
        """The residuals as dE, dN, dU in the local frame (None without one)."""
        return None if self.local is None else self.local.enu(self.residuals)

    @property
    def dv(self) -> np.ndarray:
        """The vertical residual of each check point: dU in the local frame, else dZ."""
        enu = self.enu
        return self.residuals[:, 2] if enu is None else enu[:, 2]

    def in_frame(self, local: LocalFrame | None) -> CheckPoints:
        """These check points with their residuals also in ``local`` (dH = hypot(dE, dN))."""
        if local is None:
            return self
        enu = local.enu(self.residuals)
        return replace(self, local=local, dh=np.hypot(enu[:, 0], enu[:, 1]))

    @classmethod
    def none(cls) -> CheckPoints:
        """No check points (a fit whose tables had none, or were not given whole)."""
        empty = np.zeros((0, 3))
        return cls((), (), empty, np.zeros(0), np.zeros(0), empty)

    def __len__(self) -> int:
        return len(self.source_names)

    def joined(self, other: CheckPoints) -> CheckPoints:
        """These check points followed by ``other``'s (in this one's local frame)."""
        other = other.in_frame(self.local)
        return CheckPoints(self.source_names + other.source_names,
                           self.target_names + other.target_names,
                           np.vstack([self.residuals, other.residuals]),
                           np.concatenate([self.ds, other.ds]),
                           np.concatenate([self.dh, other.dh]),
                           np.vstack([self.target_coords, other.target_coords]),
                           self.alone_source, self.alone_target, self.local)

    @property
    def rms(self) -> float:
        """RMS of the check points' dS (NaN without check points)."""
        return float(np.sqrt(np.mean(self.ds ** 2))) if len(self.ds) else float("nan")

    def notes(self) -> list[str]:
        """What the result says of its check points (nothing without any)."""
        if not len(self):
            return []
        return [f"{len(self)} check point(s) left out of the fit (Use = N), in both tables: "
                f"{', '.join(self.target_names)}; RMS dS {self.rms:.6g}"]


def check_pairs(source_all: PointSet, target_all: PointSet, source_used: PointSet,
                target_used: PointSet, *, ignore_case: bool = False
                ) -> tuple[np.ndarray, np.ndarray]:
    """Positions in ``source_all`` and ``target_all`` of the check points, in measured
    order: names in both tables, and not used in both fits.

    Examples
    --------
    >>> from coordfit.engine.points import PointSet
    >>> every = PointSet.from_array(np.eye(3), names=["a", "b", "c"])
    >>> [i.tolist() for i in check_pairs(every, every, every.subset([0, 1]), every)]
    [[2], [2]]
    """
    def index(points, reverse=False):
        if not ignore_case and not reverse:
            return points.name_index
        keys = name_keys(points.names, ignore_case)
        return NameIndex.of(keys[::-1] if reverse else keys)

    every_s, every_t = index(source_all), index(target_all)
    if every_t.first_repeat() is None:
        at = every_s.positions_in(every_t)
    else:  # reference names equal once case is ignored: the last of them
        at = every_s.positions_in(index(target_all, reverse=True))
        at = np.where(at >= 0, len(target_all) - 1 - at, -1)
    used_in_both = ((every_s.positions_in(index(source_used)) >= 0)
                    & (every_s.positions_in(index(target_used)) >= 0))
    si = np.flatnonzero((at >= 0) & ~used_in_both)
    return si, at[si]


def kept_out_alone(every: PointSet, used: PointSet, other_every: PointSet, *,
                   ignore_case: bool = False) -> tuple:
    """Names of the points of ``every`` kept out of the fit (not in ``used``) whose name
    is not in the other table at all.

    Examples
    --------
    >>> from coordfit.engine.points import PointSet
    >>> every = PointSet.from_array(np.eye(3), names=["a", "b", "x"])
    >>> kept_out_alone(every, every.subset([0]), every.subset([0, 1]))
    ('x',)
    """
    keys = name_keys(every.names, ignore_case)
    index = NameIndex.of(keys)
    out = ((index.positions_in(NameIndex.of(name_keys(used.names, ignore_case))) < 0)
           & (index.positions_in(NameIndex.of(name_keys(other_every.names, ignore_case))) < 0))
    return tuple(every.names[i] for i in np.flatnonzero(out))


def paired_check_points(moved: np.ndarray, target: np.ndarray, source_names: Sequence[str],
                        target_names: Sequence[str], *, dims: int = 3) -> CheckPoints:
    """Check points of given pairs: ``moved`` (the measured points transformed) against
    their ``target`` coordinates (each (k, 3)); ``dims`` 2 leaves dZ unjudged (NaN).

    Examples
    --------
    >>> cp = paired_check_points(np.zeros((1, 3)), np.array([[0.3, 0.4, 1.0]]), ["a"], ["A"])
    >>> cp.target_names, cp.ds.tolist(), cp.dh.tolist()
    (('A',), [1.118033988749895], [0.5])
    """
    v = np.asarray(target, dtype=float) - np.asarray(moved, dtype=float)
    if dims == 2:
        v[:, 2] = np.nan
    return CheckPoints(tuple(source_names), tuple(target_names), v,
                       np.sqrt(np.sum(v[:, :dims] ** 2, axis=1)), np.hypot(v[:, 0], v[:, 1]),
                       np.asarray(target, dtype=float))


def check_points(transform: Transform | SiteTransform, source_all: PointSet, target_all: PointSet,
                 source_used: PointSet, target_used: PointSet, *,
                 ignore_case: bool = False, dims: int = 3) -> CheckPoints:
    """The check points of a fit: in both tables, and left out of it in one of them.

    ``dims`` is 2 for a plane model, whose heights are not fitted (dZ is NaN).
    """
    if source_used is source_all and target_used is target_all:  # no point was kept out
        return CheckPoints((), (), np.zeros((0, 3)), np.zeros(0), np.zeros(0), np.zeros((0, 3)))
    si, ti = check_pairs(source_all, target_all, source_used, target_used,
                         ignore_case=ignore_case)
    v = target_all.coords[ti] - transform.apply(source_all.coords[si]) if len(si) \
        else np.zeros((0, 3))
    if dims == 2:
        v[:, 2] = np.nan
    dh = np.hypot(v[:, 0], v[:, 1])
    ds = np.sqrt(np.sum(v[:, :dims] ** 2, axis=1))
    return CheckPoints(tuple(source_all.names[i] for i in si),
                       tuple(target_all.names[i] for i in ti), v, ds, dh,
                       target_all.coords[ti],
                       kept_out_alone(source_all, source_used, target_all,
                                      ignore_case=ignore_case),
                       kept_out_alone(target_all, target_used, source_all,
                                      ignore_case=ignore_case))
