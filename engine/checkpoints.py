"""Check points: points of both tables left out of the fit, with residuals against it.

A point kept out of the fit (Use = N) in either table but present in both is
an independent check of the transformation: it did not pull the parameters
towards itself, so its residual shows what a new point will see. Check points
are paired by name (trimmed and case-insensitively when asked).

Examples
--------
>>> import numpy as np
>>> from engine.points import PointSet
>>> from engine.transform import Transform
>>> every = PointSet.from_array(np.eye(3), names=["a", "b", "c"])
>>> used = every.subset([0, 1])
>>> cp = check_points(Transform(np.eye(3), [0, 0, 0.5]), every, every, used, every)
>>> cp.source_names, cp.ds.tolist()
(('c',), [0.5])
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .matching.by_name import name_key
from .points import PointSet
from .transform import Transform


@dataclass
class CheckPoints:
    """Residuals ``reference - transform(measured)`` of the check points (k, 3), and their
    reference coordinates (k, 3)."""

    source_names: tuple
    target_names: tuple
    residuals: np.ndarray
    ds: np.ndarray
    dh: np.ndarray
    target_coords: np.ndarray

    @classmethod
    def none(cls) -> CheckPoints:
        """No check points (a fit whose tables had none, or were not given whole)."""
        empty = np.zeros((0, 3))
        return cls((), (), empty, np.zeros(0), np.zeros(0), empty)

    def __len__(self) -> int:
        return len(self.source_names)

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


def check_points(transform: Transform, source_all: PointSet, target_all: PointSet,
                 source_used: PointSet, target_used: PointSet, *,
                 ignore_case: bool = False, dims: int = 3) -> CheckPoints:
    """The check points of a fit: in both tables, and left out of it in one of them.

    ``dims`` is 2 for a plane model, whose heights are not fitted (dZ is NaN).
    """
    def key(name):
        return name_key(name, ignore_case)

    used_s = {key(n) for n in source_used.names}
    used_t = {key(n) for n in target_used.names}
    target_at = {key(n): i for i, n in enumerate(target_all.names)}
    pairs = [(i, target_at[key(n)]) for i, n in enumerate(source_all.names)
             if key(n) in target_at and not (key(n) in used_s and key(n) in used_t)]
    si = np.array([p[0] for p in pairs], dtype=int)
    ti = np.array([p[1] for p in pairs], dtype=int)
    v = target_all.coords[ti] - transform.apply(source_all.coords[si]) if len(pairs) \
        else np.zeros((0, 3))
    if dims == 2:
        v[:, 2] = np.nan
    dh = np.hypot(v[:, 0], v[:, 1])
    ds = np.sqrt(np.sum(v[:, :dims] ** 2, axis=1))
    return CheckPoints(tuple(source_all.names[i] for i in si),
                       tuple(target_all.names[i] for i in ti), v, ds, dh,
                       target_all.coords[ti])
