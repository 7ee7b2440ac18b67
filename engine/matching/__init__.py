"""Common-point matching: which source point corresponds to which target point.

Modes: ``name`` (equal names), ``distance`` (from at least 3 known pairs,
Li et al. 2015 sec. 3.1.1) and ``free`` (no names: RANSAC on inter-point
distances, sec. 3.1.2). Every matcher returns a :class:`Pairing`, which
records for each pair how it was found and lists the points left unmatched.

Examples
--------
>>> from coordfit.engine.points import PointSet
>>> a = PointSet.from_array([[0, 0, 0], [1, 0, 0]], names=["A", "B"])
>>> find_pairs(a, a, "name").how
['name', 'name']
"""
from __future__ import annotations

import math
import numbers
from collections.abc import Sequence

import numpy as np

from ..errors import InputError, MatchError
from ..models import ModelSpec
from ..points import PointSet
from .by_name import match_by_name, name_key, normalised_names
from .distance import match_by_distance
from .pairing import Pairing

MATCH_MODES = ("name", "distance", "free")


def __getattr__(name):
    # free matching needs scipy.spatial, whose import is most of importing the engine:
    # it is loaded when first used
    if name == "match_free":
        from .free import match_free

        return match_free
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

__all__ = ["MATCH_MODES", "Pairing", "find_pairs", "match_by_distance", "match_by_name",
           "match_free"]


def find_pairs(source: PointSet, target: PointSet, mode: str = "name", *,
               spec: ModelSpec | None = None, known: Sequence[tuple[str, str]] = (),
               tolerance: float | None = None,
               seed: int = 0, ignore_case: bool = False) -> Pairing:
    """Pair the points of ``source`` and ``target`` by ``mode``.

    Parameters
    ----------
    mode : {"name", "distance", "free"}
    spec : ModelSpec
        The model the pairs are for (distance and free matching fit it).
    known : iterable of (str, str)
        Extra known pairs ``(measured name, reference name)`` for distance matching.
    tolerance : float, optional
        Matching tolerance in coordinate units (see the modes).
    seed : int
        Seed of free matching's sampling.
    ignore_case : bool
        Compare names trimmed and case-insensitively.
    """
    spec = spec or ModelSpec.build("similarity")
    if tolerance is not None and not (math.isfinite(tolerance) and tolerance > 0):
        raise InputError(f"the tolerance must be a positive number, got {tolerance}",
                         hint=(("tolerance", None),))
    if type(seed) is not int and (  # the usual case first, without the abstract number check
            isinstance(seed, bool) or not isinstance(seed, numbers.Integral)) or not (
            0 <= seed < 2 ** 32):
        raise InputError(f"the seed must be a whole number from 0 to {2 ** 32 - 1}, got {seed!r}",
                         hint=(("seed", None),))
    if mode == "name":
        if known:
            raise InputError("known pairs go with distance matching",
                             hint=(("matching", "distance"),))
        return match_by_name(source, target, ignore_case=ignore_case)
    if mode == "distance":
        return match_by_distance(source, target, spec,
                                 _known_pairs(source, target, known, ignore_case),
                                 tolerance=tolerance)
    if mode == "free":
        from .free import match_free  # with scipy.spatial, loaded when first needed

        return match_free(source, target, spec, tolerance=tolerance, seed=seed)
    raise InputError(f"unknown matching mode {mode!r}: choose one of {', '.join(MATCH_MODES)}")


def _known_pairs(source, target, known, ignore_case) -> Pairing:
    """Pairs with equal names plus the explicit ``known`` pairs."""
    by_name = match_by_name(source, target, ignore_case=ignore_case, require=False)
    src_keys = normalised_names(source, ignore_case)
    tgt_keys = normalised_names(target, ignore_case)
    s_idx, t_idx, how = list(by_name.source_index), list(by_name.target_index), list(by_name.how)
    for a, b in known:
        i = src_keys.position(name_key(a, ignore_case))
        j = tgt_keys.position(name_key(b, ignore_case))
        if i < 0:
            raise InputError(f"known pair {a}={b}: no measured point is named {a!r}",
                             hint=(("known", None),))
        if j < 0:
            raise InputError(f"known pair {a}={b}: no reference point is named {b!r}",
                             hint=(("known", None),))
        if i in s_idx or j in t_idx:
            raise MatchError(f"known pair {a}={b}: {a!r} or {b!r} is already paired (by name or "
                             "an earlier known pair)", hint=(("known", None),))
        s_idx.append(i)
        t_idx.append(j)
        how.append("known")
    return Pairing(np.asarray(s_idx), np.asarray(t_idx), how, mode="distance")
