"""Distance matching from known pairs (Li et al. 2015, sec. 3.1.1).

From at least 3 known pairs (not collinear) fit ``R0, T0``; the matching
threshold is the largest residual of the known pairs (eq. 12), but never
below a floor: the matching tolerance when given, else five times the noise level
the fit shows. All measured points are transformed, and each reference point
is paired with its nearest transformed measured point within the threshold,
one to one (a conflict goes to the nearer pair). The transform is refitted on
all pairs and the pairing repeated until it no longer changes. A pair with a
rival (a point left free in either set that is nearly as likely a partner,
e.g. two reference points a few millimetres apart) is not made: a note names
both, and a known pair settles it.

Examples
--------
>>> import numpy as np
>>> from coordfit.engine.points import PointSet
>>> from coordfit.engine.models import ModelSpec
>>> rng = np.random.default_rng(3)
>>> ref = PointSet.from_array(rng.uniform(0, 100, (12, 3)), [f"r{i}" for i in range(12)])
>>> names = ["r0", "r1", "r2"] + [f"m{i}" for i in range(3, 12)]
>>> meas = PointSet.from_array(ref.coords + [10.0, 0, 0], names)
>>> known = match_by_name(meas, ref)
>>> p = match_by_distance(meas, ref, ModelSpec.build("rigid"), known)
>>> len(p), p.how.count("distance")
(12, 9)
"""
from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ..errors import MatchError
from ..geometry import check_geometry, spacing
from ..models import ModelSpec
from ..points import PointSet
from ..solvers import solve_affine, solve_closed_form
from ..transform import Transform
from .by_name import match_by_name
from .pairing import Pairing

# Median of the length of a 2D or 3D vector of N(0, sigma^2) components, in sigmas: the
# median of the chi distribution, sqrt(2 ln 2) in 2D
_MEDIAN_CHI = {2: 1.1774100225154747, 3: 1.5381722544550522}
TOLERANCE_SHARE = 0.05   # default matching tolerance: this share of the reference spacing
NEAR_MISSES_LISTED = 10

__all__ = ["default_tolerance", "match_by_distance", "match_by_name", "nearest_pairs",
           "noise_floor", "quick_fit"]


def default_tolerance(target: np.ndarray) -> float:
    """5 % of the reference points' median spacing."""
    return TOLERANCE_SHARE * spacing(target)


def quick_fit(P: np.ndarray, Q: np.ndarray, spec: ModelSpec) -> Transform:
    """Closed-form estimate of ``spec`` on paired coordinates (no statistics)."""
    check_geometry(P, None, spec)
    if spec.name == "affine":
        return solve_affine(P, Q, None)
    free_translation = ModelSpec(spec.name, spec.fixed_scale,
                                 tuple(p for p in spec.locked if not p.startswith("t")))
    return solve_closed_form(P, Q, None, free_translation)


def noise_floor(ds: np.ndarray, n_params: int, dims: int = 3) -> float:
    """Five times the per-coordinate noise level shown by residual lengths ``ds``.

    The noise is taken from the median residual (robust against a few wrong
    pairs), corrected for the parameters the fit absorbed.
    """
    n = len(ds)
    dof = n * dims - n_params
    if n == 0 or dof <= 0:
        return 0.0
    sigma = float(np.median(ds)) / _MEDIAN_CHI[dims] * np.sqrt(n * dims / dof)
    return 5.0 * sigma


def nearest_pairs(moved: np.ndarray, target: np.ndarray, threshold: float,
                  free_source: np.ndarray | None = None, free_target: np.ndarray | None = None
                  ) -> tuple[NDArray[np.intp], NDArray[np.intp], NDArray[np.float64]]:
    """One-to-one pairs of target points with their nearest moved source point.

    Each target point takes its nearest moved source point closer than
    ``threshold``; a source point claimed by several target points goes to
    the nearest of them. ``free_source`` / ``free_target`` (boolean masks)
    exclude points that are already paired.

    Returns
    -------
    source_index, target_index, distance : ndarray
    """
    n, m = len(moved), len(target)
    free_source = np.ones(n, bool) if free_source is None else free_source
    free_target = np.ones(m, bool) if free_target is None else free_target
    src_ids = np.flatnonzero(free_source)
    tgt_ids = np.flatnonzero(free_target)
    if len(src_ids) == 0 or len(tgt_ids) == 0 or threshold <= 0:
        empty = np.zeros(0, int)
        return empty, empty, np.zeros(0)
    from scipy.spatial import cKDTree  # loaded when matching first runs

    tree = cKDTree(moved[src_ids])
    dist, k = tree.query(target[tgt_ids], distance_upper_bound=threshold)
    ok = np.isfinite(dist)
    s, t, d = src_ids[k[ok]], tgt_ids[ok], dist[ok]
    order = np.argsort(d, kind="stable")
    s, t, d = s[order], t[order], d[order]
    _, first = np.unique(s, return_index=True)  # the nearest claim on each source point
    keep = np.sort(first)
    return s[keep], t[keep], d[keep]


# A rival this much less likely than the pair found (Gaussian noise) is no rival:
# d_rival^2 - d^2 > 2 ln(100) sigma^2
RIVAL_ODDS = 100.0


def _rivals(moved, T, s, t, free_s, free_t, threshold: float, sigma: float) -> dict:
    """The found pairs ``(s, t)`` with a rival: a point the pairing left free in either
    set, within the threshold and nearly as likely a partner (its distance ``d_r`` with
    ``d_r^2 < d^2 + 2 ln(RIVAL_ODDS) sigma^2``). Returns pair position -> (rival reference
    index or -1, rival measured index or -1)."""
    left_s, left_t = free_s.copy(), free_t.copy()
    left_s[s], left_t[t] = False, False
    if not len(s) or sigma <= 0 or not (left_s.any() or left_t.any()):
        return {}
    from scipy.spatial import cKDTree

    d = np.linalg.norm(T[t] - moved[s], axis=1)
    reach = np.minimum(np.sqrt(d * d + 2 * np.log(RIVAL_ODDS) * sigma * sigma), threshold)
    found: dict[int, tuple[int, ...]] = {}
    for left, points, near, other in ((left_t, T, moved[s], 0), (left_s, moved, T[t], 1)):
        ids = np.flatnonzero(left)
        if not len(ids):
            continue
        dist, k = cKDTree(points[ids]).query(near, distance_upper_bound=threshold)
        for pos in np.flatnonzero(dist <= reach):
            pair = list(found.get(int(pos), (-1, -1)))
            pair[other] = int(ids[k[pos]])
            found[int(pos)] = tuple(pair)
    return found


def _ambiguity_notes(doubtful) -> list:
    """Notes on the pairs left out because a second point was about as near."""
    notes = []
    for measured, reference, other_reference, other_measured in doubtful[:NEAR_MISSES_LISTED]:
        rival = (f"reference {other_reference}" if other_reference is not None
                 else f"measured {other_measured}")
        notes.append(f"measured {measured} and reference {reference} are not paired: {rival} "
                     "is about as near, so the pair is ambiguous; give the right one as a "
                     "known pair (MEASURED=REFERENCE) to pair it")
    if len(doubtful) > NEAR_MISSES_LISTED:
        notes.append(f"... and {len(doubtful) - NEAR_MISSES_LISTED} more ambiguous pairs")
    return notes


CHANCE_NOTED = 0.01   # chance pairs expected at the threshold worth a note
CHANCE_REACH = 4.0    # the unpaired points' density is counted within this many thresholds


def expected_chance_pairs(moved: np.ndarray, T: np.ndarray, free_s: np.ndarray,
                          free_t: np.ndarray, threshold: float) -> float:
    """How many pairs the points left unpaired would form by chance within ``threshold``.

    A point with no partner (an outlier, a point the other set lacks) pairs with any
    point of the other set within the threshold ``r``. With the unpaired points'
    local density counted within ``R = CHANCE_REACH * r`` (``N`` pairs of unpaired
    points closer than ``R``), ``N (r / R)^d`` such pairs are expected; as many as that
    may hide among the pairs found.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> a, b = rng.uniform(0, 10, (500, 3)), rng.uniform(0, 10, (500, 3))
    >>> free = np.ones(500, bool)
    >>> e = expected_chance_pairs(a, b, free, free, 0.1)  # 500 * 500 / 1000 * 4/3 pi 0.001
    >>> 0.5 < e < 1.6
    True
    """
    if threshold <= 0 or not free_s.any() or not free_t.any():
        return 0.0
    from scipy.spatial import cKDTree

    reach = CHANCE_REACH * threshold
    count = cKDTree(moved[free_s]).count_neighbors(cKDTree(T[free_t]), reach)
    return float(count) * (threshold / reach) ** moved.shape[1]


def _chance_note(moved, T, free_s, free_t, threshold: float, mode: str) -> list:
    """A note when the unpaired points are dense enough to pair by chance."""
    expected = expected_chance_pairs(moved, T, free_s, free_t, threshold)
    if expected < CHANCE_NOTED:
        return []
    return [f"{mode} matching: at the threshold {threshold:.4g} the points left without a "
            f"partner would pair by chance about {expected:.2g} times, so as many of the "
            "pairs found may be chance pairs: the ones with the largest residuals are the "
            "first to doubt (names or known pairs settle it)"]


def _near_misses(source, target, moved, T, free_s, free_t, threshold, radius) -> list:
    """Notes on unmatched measured points close to an unmatched reference point."""
    if radius <= threshold:
        return []
    s, t, d = nearest_pairs(moved, T, radius, free_s, free_t)
    notes = [f"measured {source.names[i]} lies {dist:.4g} from unmatched reference "
             f"{target.names[j]}: a common point with a gross error? Pair it by name or "
             f"as a known pair to see its residual"
             for i, j, dist in sorted(zip(s, t, d), key=lambda x: x[2])[:NEAR_MISSES_LISTED]]
    if len(s) > NEAR_MISSES_LISTED:
        notes.append(f"... and {len(s) - NEAR_MISSES_LISTED} more such points")
    return notes


def match_by_distance(source: PointSet, target: PointSet, spec: ModelSpec, known: Pairing, *,
                      tolerance: float | None = None, max_rounds: int = 20,
                      mode: str = "distance", found_label: str = "distance",
                      near_miss_radius: float | None = None) -> Pairing:
    """Pair all points from ``known`` pairs by the paper's distance matching.

    Parameters
    ----------
    source, target : PointSet
        Measured and reference points.
    spec : ModelSpec
        Model fitted to the pairs in each round.
    known : Pairing
        At least 3 pairs known to correspond (kept as they are).
    tolerance : float, optional
        Floor of the matching threshold, in coordinate units.
    max_rounds : int
        Refit-and-pair rounds at most.
    near_miss_radius : float, optional
        Unmatched measured points that land this close to an unmatched reference
        point are named in the notes (a common point with a gross error looks
        like that); default: the tolerance, or 5 % of the reference spacing.

    Returns
    -------
    Pairing
        The known pairs plus those found, labelled ``found_label``.

    Raises
    ------
    MatchError
        Fewer than 3 known pairs.
    GeometryError
        The known pairs cannot determine the model (e.g. collinear).
    """
    if len(known) < 3:
        raise MatchError(
            f"distance matching needs at least 3 known pairs (points with the same name in both "
            f"sets, or known pairs MEASURED=REFERENCE), found {len(known)}",
            hint=(("known", None),))
    S, T = source.coords, target.coords
    ks, kt = known.source_index, known.target_index
    plane = slice(0, spec.dims)  # helmert2d pairs on x, y: its heights pass through
    transform = quick_fit(S[ks], T[kt], spec)
    known_ds = np.linalg.norm((T[kt] - transform(S[ks]))[:, plane], axis=1)
    hold = float(known_ds.max())                      # eq. (12)
    floor = tolerance if tolerance is not None else noise_floor(known_ds, spec.n_free, spec.dims)
    free_s = np.ones(len(S), bool)
    free_t = np.ones(len(T), bool)
    free_s[ks] = False
    free_t[kt] = False
    previous = None
    rounds = 0
    for rounds in range(1, max_rounds + 1):  # noqa: B007 - the count is returned
        threshold = max(hold, floor)
        s, t, _ = nearest_pairs(transform(S)[:, plane], T[:, plane], threshold, free_s, free_t)
        # the pairs as a set: nearest_pairs orders them by distance, which at rounding
        # noise changes with every refit
        key = tuple(sorted(zip(s.tolist(), t.tolist())))
        if key == previous:
            break
        previous = key
        all_s = np.concatenate([ks, s])
        all_t = np.concatenate([kt, t])
        transform = quick_fit(S[all_s], T[all_t], spec)
        if tolerance is None:
            ds = np.linalg.norm((T[all_t] - transform(S[all_s]))[:, plane], axis=1)
            floor = noise_floor(ds, spec.n_free, spec.dims)
    moved = transform(S)[:, plane]
    rival = _rivals(moved, T[:, plane], s, t, free_s, free_t, threshold, floor / 5.0)
    doubtful = [(source.names[s[k]], target.names[t[k]], target.names[j] if j >= 0 else None,
                 source.names[i] if i >= 0 else None) for k, (j, i) in rival.items()]
    keep = np.ones(len(s), bool)
    keep[list(rival)] = False
    free_s[s[~keep]] = free_t[t[~keep]] = False  # named as ambiguous, not as near misses
    s, t = s[keep], t[keep]
    how = np.array(list(known.how) + [found_label] * len(s), dtype=object)
    all_s, all_t = np.concatenate([ks, s]), np.concatenate([kt, t])
    order = np.argsort(all_t, kind="stable")  # in the reference table's order
    notes = [f"{mode} matching: threshold {threshold:.6g} after {rounds} round(s)"]
    notes += _ambiguity_notes(doubtful)
    free_s[s] = False
    free_t[t] = False
    notes += _chance_note(moved, T[:, plane], free_s, free_t, threshold, mode)
    radius = near_miss_radius or tolerance or default_tolerance(T[:, plane])
    notes += _near_misses(source, target, moved, T[:, plane], free_s, free_t, threshold, radius)
    return Pairing.with_unmatched(source, target, all_s[order], all_t[order],
                                  list(how[order]), mode=mode, notes=notes)
