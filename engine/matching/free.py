"""Free matching: common points found from the geometry alone (Li et al. 2015, sec. 3.1.2).

A rigid motion keeps distances (a similarity keeps their ratios). RANSAC draws
4 spread-out points close together from one set and looks up pairs of the
other set whose distance agrees with the first distance in a sorted index of
pair distances (a range query, not a scan); the other five distances then
select the third and fourth points among the first point's neighbours. Each
consistent quadruple gives a transform, refitted on the points it brings within
the tolerance of a point of the sampled set while their number grows (local
optimisation, Chum, Matas & Kittler 2003) and scored by their number (a cKDTree
query). Sampling stops adaptively at the requested confidence. The best hypothesis then seeds
distance matching (:mod:`coordfit.engine.matching.distance`).

The samples come from the smaller set: the common points are the larger share
of it, so a sample of 4 common points is likelier (a measured set holding 30 %
of the reference points needs a few dozen samples, not some 850). An unknown
scale is searched near the ratio of the sets' spacings first, then over the
whole range, and closes in on the scale of the first hypothesis that explains a
fifth of the points.

Distances are only indexed within a neighbourhood (about ten neighbours per
point), so the index grows like ``n`` rather than ``n^2``.

When a second, different transform explains almost as many points (a
symmetric or regular layout), no answer is picked: :class:`MatchError` is
raised with the candidate transforms attached.

Examples
--------
>>> import numpy as np
>>> from coordfit.engine.points import PointSet
>>> from coordfit.engine.models import ModelSpec
>>> from coordfit.engine.rotations import axis_angle_to_matrix
>>> rng = np.random.default_rng(7)
>>> ref = rng.uniform(0, 100, (40, 3))
>>> order = rng.permutation(40)[:30]
>>> meas = ref[order] @ axis_angle_to_matrix([1, 2, 3], 180).T + 5.0
>>> p = match_free(PointSet.from_array(meas), PointSet.from_array(ref),
...                ModelSpec.build("rigid"), seed=1)
>>> bool(np.all(p.target_index == order[p.source_index])), len(p)
(True, 30)
"""
from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree

from ..errors import MatchError
from ..geometry import spacing
from ..models import ModelSpec
from ..points import PointSet
from ..solvers.closed_form import optimal_rotations
from ..transform import SimilarityTransform, Transform
from .distance import TOLERANCE_SHARE, match_by_distance, nearest_pairs, noise_floor, quick_fit
from .pairing import Pairing

NEIGHBOURS = 10          # reference neighbours a sample is drawn from
FULL_INDEX_BELOW = 100   # sets this small index all their pairwise distances
SCALE_SPREAD = 1.6       # similarity: scale searched within s0 / 1.6 .. s0 * 1.6
PROBE_POINTS = 256       # measured points a hypothesis is checked on first
AMBIGUOUS_SHARE = 0.9    # a rival explaining this share of the best's points is ambiguous
MIN_OVERLAP = 0.25       # share of common points free matching is sure to find before it gives up
SURE_SHARE = 0.2         # a hypothesis explaining this share of the points is no chance
SCALE_NARROW = 1.03      # then the scales searched are within 3 % of its scale
HELD_SCALE_MISFIT = 2.5  # spacings this far from a held scale's ratio: no overlap of 6 % or more
FIRST_SPREAD = 1.15      # an unknown scale is first searched within 15 % of the spacing ratio,
FIRST_SHARE = 0.5        # for as many samples as find sets sharing half their points
LO_ROUNDS = 3            # refits of a hypothesis on the points it explains, at most


class _PairIndex:
    """Pairs of points closer than ``radius``: sorted distances and neighbour lists."""

    def __init__(self, pts: np.ndarray, radius: float):
        n = len(pts)
        if math.isinf(radius):
            i, j = np.triu_indices(n, 1)
            pairs = np.column_stack([i, j])
        else:
            pairs = cKDTree(pts).query_pairs(radius, output_type="ndarray")
        # a million points index some ten million pairs: 32-bit indices and no more
        # temporaries than needed keep that within memory
        pairs = pairs.astype(np.int32 if n < 2 ** 31 else np.int64, copy=False)
        diff = pts[pairs[:, 0]]
        diff -= pts[pairs[:, 1]]
        d = np.sqrt(np.einsum("ij,ij->i", diff, diff))
        del diff
        order = np.argsort(d, kind="stable")
        self.pairs, self.dist = pairs[order], d[order]
        del order
        a = np.concatenate([pairs[:, 0], pairs[:, 1]])
        b = np.concatenate([pairs[:, 1], pairs[:, 0]])
        del pairs
        order = np.argsort(a, kind="stable")
        self.nbr = b[order]
        del b
        self.nbr_dist = np.concatenate([d, d])[order]
        self.indptr = np.searchsorted(a[order], np.arange(n + 1))

    def pairs_between(self, lo: float, hi: float):
        a = np.searchsorted(self.dist, lo, side="left")
        b = np.searchsorted(self.dist, hi, side="right")
        return self.pairs[a:b], self.dist[a:b]

    def neighbours(self, i: int):
        sl = slice(self.indptr[i], self.indptr[i + 1])
        return self.nbr[sl], self.nbr_dist[sl]

    def expand(self, anchors: np.ndarray):
        """All (row, neighbour, distance) for the neighbours of ``anchors[row]``."""
        starts = self.indptr[anchors]
        counts = self.indptr[anchors + 1] - starts
        total = int(counts.sum())
        rows = np.repeat(np.arange(len(anchors)), counts)
        offsets = np.arange(total) - np.repeat(np.cumsum(counts) - counts, counts)
        pos = np.repeat(starts, counts) + offsets
        return rows, self.nbr[pos], self.nbr_dist[pos]


def match_free(source: PointSet, target: PointSet, spec: ModelSpec, *,
               tolerance: float | None = None, seed: int = 0, confidence: float = 0.999,
               max_samples: int = 20000) -> Pairing:
    """Find the common points of two sets without names.

    Parameters
    ----------
    source, target : PointSet
        Measured and reference points.
    spec : ModelSpec
        ``rigid`` and ``translation`` match distances; ``similarity`` and
        ``helmert2d`` (on x, y) match distance ratios. Not ``affine``.
    tolerance : float, optional
        How far a distance or a transformed point may be off, in coordinate
        units (default: 5 % of the reference spacing).
    seed : int
        Seed of the random sampling; the result is the same for the same seed.
    confidence : float
        Probability of having drawn at least one all-common sample at stop.
    max_samples : int
        Samples drawn at most.

    Returns
    -------
    Pairing
        Pairs labelled ``free`` (the consensus) and ``distance`` (added by
        the final distance matching).

    Raises
    ------
    MatchError
        No consistent hypothesis, or an ambiguous layout (``.candidates``).
    """
    if spec.name == "affine":
        raise MatchError("free matching relies on distances, which an affine transform does not "
                         "keep: give known pairs and use distance matching",
                         hint=(("known", None), ("matching", "distance")))
    plane = spec.dims
    S, T = source.coords[:, :plane], target.coords[:, :plane]
    if plane == 2:  # helmert2d matches in the plane
        S = np.column_stack([S, np.zeros(len(S))])
        T = np.column_stack([T, np.zeros(len(T))])
    n, m = len(S), len(T)
    if n < 4 or m < 4:
        raise MatchError(f"free matching needs at least 4 points in each set "
                         f"(measured {n}, reference {m}): give known pairs instead")
    ref_tree = cKDTree(T)
    ref_spacing, ref_radius = _spacing_and_radius(T, ref_tree)
    if ref_spacing == 0:
        raise MatchError("the reference set has points at identical coordinates: remove the "
                         "duplicates before free matching")
    tol = TOLERANCE_SHARE * ref_spacing if tolerance is None else float(tolerance)

    def measured_spread(points: np.ndarray, tree: cKDTree) -> tuple[float, float | None]:
        # the sampling radius is needed only when the measured points are sampled
        return _spacing_and_radius(points, tree) if n < m else (spacing(points, tree), None)

    meas_tree = cKDTree(S)
    meas_spacing, meas_radius = measured_spread(S, meas_tree)
    if meas_spacing == 0:  # points repeated: the spacing of the distinct ones
        distinct = np.unique(S, axis=0)
        meas_spacing, meas_radius = measured_spread(distinct, cKDTree(distinct))
    s_lo, s_hi = _scale_range(meas_spacing / ref_spacing, spec)  # measured / reference
    rng = np.random.default_rng(seed)
    if not spec.estimates_scale and meas_spacing > 0:
        _check_held_scale(meas_spacing / ref_spacing, s_lo, spec)
    if n < m:
        # the common points are the larger share of the smaller set: sample the measured
        # points (4 common points in a sample are then likelier) and look for reference
        # quadruples; the transforms found map reference to measured
        ratio = math.sqrt(s_lo * s_hi)
        search = _Search(S, T, tol * ratio, 1.0 / s_hi, 1.0 / s_lo, spec, rng, meas_tree,
                         meas_radius)  # type: ignore[arg-type]  # n < m: the radius is found
    else:
        search = _Search(T, S, tol, s_lo, s_hi, spec, rng, ref_tree, ref_radius)
    search.run(confidence, max_samples)
    best, samples = search.best, search.samples
    hypotheses = [(score, t.inverse() if n < m else t) for score, t in search.hypotheses]
    if best < 4:
        raise MatchError(
            f"free matching found no 4 measured points whose distances agree with 4 reference "
            f"points within {tol:.4g} (after {samples} samples): check that the sets overlap "
            "and use the same units, or raise the matching tolerance",
            hint=(("tolerance", None),))
    if best < min(5, n, m):
        # a sample's own 4 points agree by construction; a real solution explains more
        raise MatchError(
            f"free matching found only chance agreements (no transformation brings more than "
            f"{best} measured points within {tol:.4g} of reference points, after {samples} "
            f"samples, enough to find sets sharing {MIN_OVERLAP:.0%} of their points): check "
            "that the sets overlap, are not mirror images, and use the same units, or raise "
            "the matching tolerance; with less overlap give known pairs",
            hint=(("tolerance", None),))
    solutions = _distinct_solutions(hypotheses, S, T, tol, spec, best)
    if len(solutions) > 1:
        counts = [c for c, _ in solutions]
        explained = str(max(counts)) if min(counts) == max(counts) else \
            f"{min(counts)} to {max(counts)}"
        raise MatchError(
            f"the layout is ambiguous: {len(solutions)} different transformations each explain "
            f"{explained} of the {n} measured points (a symmetric or regular layout): give at "
            "least 3 known pairs (same names, or known pairs MEASURED=REFERENCE) and use "
            "distance matching", candidates=[t for _, t in solutions],
            hint=(("known", None), ("matching", "distance")))
    consensus = _consensus(solutions[0][1], S, T, tol, spec)
    if len(consensus) < max(3, spec.min_points):
        # distances agreed (a mirror image keeps them) but no transformation of the model
        # holds the points together
        raise MatchError(
            f"free matching found measured points whose distances agree with reference "
            f"points, but no {spec.name} transformation holds them together ({len(consensus)} "
            "pairs): the sets may be mirror images of each other (swap two axes of one set), "
            "or they do not overlap; give known pairs instead",
            hint=(("known", None), ("matching", "distance")))
    notes = [f"free matching: tolerance {tol:.6g}, {samples} samples, "
             f"{len(consensus)} consensus pairs"]
    result = match_by_distance(source, target, spec, consensus, tolerance=None, mode="free",
                               near_miss_radius=tol)
    result.notes = notes + result.notes
    return result


# ---------------------------------------------------------------------- sampling
class _Search:
    """RANSAC over samples of 4 points of ``A`` and the quadruples of ``B`` whose
    distances fit them, at the distance ratio ``B / A`` within ``r_lo .. r_hi``.

    ``tol`` is in the units of ``A``; the hypotheses are transforms from ``B`` to
    ``A``, each with the number of ``B`` points it brings within ``tol`` of a point
    of ``A``. ``tree`` is the cKDTree of ``A`` and ``radius`` its sampling radius
    (:func:`_spacing_and_radius`).
    """

    def __init__(self, A, B, tol, r_lo, r_hi, spec: ModelSpec, rng, tree: cKDTree,
                 radius: float):
        self.A, self.B, self.tol, self.spec, self.rng = A, B, tol, spec, rng
        self.r_lo, self.r_hi = r_lo, r_hi
        self.tree = tree
        self.index_a = _PairIndex(A, radius)
        radius_b = radius * r_hi + 2 * tol * r_hi
        self.index_b = _PairIndex(B, math.inf if len(B) <= FULL_INDEX_BELOW else radius_b)
        self.probe = rng.choice(len(B), size=min(len(B), PROBE_POINTS), replace=False)
        self.hypotheses: list[tuple[int, SimilarityTransform]] = []
        self.best = self.best_probe = self.samples = 0

    def run(self, confidence: float, max_samples: int) -> None:
        A, B, tol, rng = self.A, self.B, self.tol, self.rng
        needed, attempts = max_samples, 0
        common_max = min(len(A), len(B))
        # an unknown scale is searched near the sets' spacing ratio first (where it lies
        # unless one set is much sparser), then over the whole range
        full, sure, widen_at = (self.r_lo, self.r_hi), False, 0
        if self.r_lo < self.r_hi:
            centre = math.sqrt(self.r_lo * self.r_hi)
            self.r_lo, self.r_hi = centre / FIRST_SPREAD, centre * FIRST_SPREAD
            widen_at = _samples_needed(FIRST_SHARE, confidence)
        # with no consensus by then, the sets share less than MIN_OVERLAP of their points (or
        # none at all): drawing the rest of the budget would not change the answer
        give_up = _samples_needed(MIN_OVERLAP, confidence)
        best_pairs = None  # the probe points the best explains, and their partners
        while (self.samples < min(max(needed, 10), max_samples)
               and attempts < 20 * max_samples):
            if self.samples >= give_up and self.best < min(5, common_max):
                break
            attempts += 1
            if self.samples == widen_at and not sure:
                self.r_lo, self.r_hi = full
            quad = _draw_sample(rng, A, self.index_a)
            if quad is None:
                continue
            self.samples += 1
            for transform in _hypotheses(quad, B, A, self.index_b, tol, self.r_lo, self.r_hi,
                                         self.spec):
                near, nearest = self._probe(transform)
                probe_score = int(near.sum())
                if probe_score < 0.5 * self.best_probe or probe_score < min(3, len(self.probe)):
                    continue
                # scored, compared and kept refined: the raw score of a sample from 4 close
                # points understates a true overlap when the noise is a sizeable share of
                # the tolerance, and would keep the adaptive stop far off. A hypothesis
                # explaining only probe points the best explains, with the same partners,
                # is the best's solution: refined, it would be the best again
                if best_pairs is None or not (best_pairs[0][near].all() and np.array_equal(
                        best_pairs[1][near], nearest[near])):
                    transform, probe_score, near, nearest = self._refine(transform, near,
                                                                         nearest)
                score = (probe_score if len(self.probe) == len(B)
                         else _count_within(self.tree, transform(B), tol))
                self.hypotheses.append((score, transform))
                if score > self.best:
                    self.best, self.best_probe = score, probe_score
                    best_pairs = (near, nearest)
                    needed = _samples_needed(score / len(A), confidence)
                    if not sure and score >= SURE_SHARE * common_max and full[0] < full[1]:
                        sure = True
                        # no chance agreement explains this many points: the scale is known
                        # to a few per cent, and the rest of the samples need not search
                        # wider (the transform maps B to A: the ratio B / A is its inverse)
                        ratio = 1.0 / float(transform.scale)
                        self.r_lo = max(full[0], ratio / SCALE_NARROW)
                        self.r_hi = min(full[1], ratio * SCALE_NARROW)

    def _probe(self, transform: SimilarityTransform) -> tuple[np.ndarray, np.ndarray]:
        """Which probe points ``transform`` brings within the tolerance of a point of ``A``
        (a mask), and the nearest point of ``A`` to each."""
        return _within(self.tree, transform(self.B[self.probe]), self.tol)

    def _refine(self, transform: SimilarityTransform, near: np.ndarray,
                nearest: np.ndarray
                ) -> tuple[SimilarityTransform, int, np.ndarray, np.ndarray]:
        """Local optimisation (LO-RANSAC, Chum, Matas & Kittler 2003): refit ``transform``
        on the probe points it brings within the tolerance, keep the refit while it brings
        more of them in, for at most LO_ROUNDS refits. Returns the transform, its probe
        score and the probe points it explains with their partners (as :meth:`_probe`).

        A hypothesis from 4 close points is off far from them by its points' noise times
        the lever; the refit on the points it explains brings the far ones in. The probe
        points suffice for the refit (they are spread over ``B``), so a refinement costs a
        few probe queries, not counts over all of ``B``.
        """
        held = None if self.spec.estimates_scale else float(transform.scale)
        score = int(near.sum())
        for _ in range(LO_ROUNDS):
            if score < 4:
                break
            # no residual check: the tolerance chose the points (a fit that is not finite,
            # from degenerate points, fails it)
            fitted = _fit_quadruples(self.probe[near][None], self.B, self.A[nearest[near]],
                                     math.inf, self.spec, held)
            if not fitted:
                break
            refit = fitted[0]
            refit_near, refit_nearest = self._probe(refit)
            if refit_near.sum() <= score:
                break
            transform, near, nearest = refit, refit_near, refit_nearest
            score = int(near.sum())
        return transform, score, near, nearest


def _spacing_and_radius(T: np.ndarray, tree: cKDTree) -> tuple[float, float]:
    """The reference spacing (median nearest-neighbour distance, as
    :func:`coordfit.engine.geometry.spacing`) and the sampling radius (median distance to the
    NEIGHBOURS-th neighbour; all pairs for small sets), from one query of the tree."""
    m = len(T)
    if m <= FULL_INDEX_BELOW:
        return spacing(T, tree), math.inf
    k = min(NEIGHBOURS, m - 1)
    d, _ = tree.query(T, k=k + 1)
    return float(np.median(d[:, 1])), float(np.median(d[:, k]))


def _scale_range(spacing_ratio: float, spec: ModelSpec) -> tuple[float, float]:
    """Ratios of measured to reference distances searched: that of a held scale (which
    maps measured to reference, so the ratio is its inverse), or around the ratio of the
    sets' spacings (measured over reference)."""
    if not spec.estimates_scale:
        ratio = 1.0 / spec.held_scale
        return ratio, ratio
    return spacing_ratio / SCALE_SPREAD, spacing_ratio * SCALE_SPREAD


def _check_held_scale(spacing_ratio: float, ratio: float, spec: ModelSpec) -> None:
    """Refuse a held scale the spacings contradict beyond what partial overlap explains
    (a searched ratio this far off makes every sample match thousands of chance pairs)."""
    off = spacing_ratio / ratio
    if 1.0 / HELD_SCALE_MISFIT <= off <= HELD_SCALE_MISFIT:
        return
    fixed = spec.fixed_scale is not None
    raise MatchError(
        f"the measured points are spaced {spacing_ratio:.4g} times as far apart as the "
        f"reference points, but the {spec.name} model holds the scale at "
        f"{spec.held_scale:g}, which makes that {ratio:.4g}: give each table its unit, "
        + ("or check the fixed scale" if fixed else "or let the similarity model estimate "
           "the scale"),
        hint=(("fixed_scale", None),) if fixed else (("model", "similarity"),))


def _draw_sample(rng, T, ref_index: _PairIndex):
    """Four reference points close together but spread out: (indices, 6 distances)."""
    a = int(rng.integers(len(T)))
    nb, nd = ref_index.neighbours(a)
    if len(nb) < 3:
        return None
    far = nb[nd >= np.median(nd)]
    b = int(far[rng.integers(len(far))])
    rest = nb[nb != b]
    ab = T[b] - T[a]
    off_line = np.linalg.norm(np.cross(T[rest] - T[a], ab), axis=1) / np.linalg.norm(ab)
    off = off_line > 1e-9 * np.linalg.norm(ab)
    if not off.any():
        return None  # all neighbours on one line
    # with most neighbours on the line the median is 0: c is still drawn off it, so
    # that a, b and c span the plane d is drawn off
    wide = rest[off & (off_line >= np.median(off_line))]
    c = int(wide[rng.integers(len(wide))])
    rest = rest[rest != c]
    if len(rest) == 0:
        return None
    normal = np.cross(ab, T[c] - T[a])
    off_plane = np.abs((T[rest] - T[a]) @ normal) / np.linalg.norm(normal)
    high = rest[off_plane >= np.median(off_plane)]
    d = int(high[rng.integers(len(high))])
    idx = np.array([a, b, c, d])
    P = T[idx]
    dist = {(i, j): float(np.linalg.norm(P[i] - P[j])) for i in range(4) for j in range(i + 1, 4)}
    return idx, dist


def _hypotheses(quad, S, T, index: _PairIndex, tol, s_lo, s_hi, spec: ModelSpec):
    """Transforms from measured quadruples whose 6 distances fit the sample's."""
    idx, d = quad
    d_ab = d[(0, 1)]
    pairs, dij = index.pairs_between(s_lo * (d_ab - tol), s_hi * (d_ab + tol))
    if len(pairs) == 0:
        return []
    A = np.concatenate([pairs[:, 0], pairs[:, 1]])
    B = np.concatenate([pairs[:, 1], pairs[:, 0]])
    if s_lo == s_hi:
        scale = np.full(len(A), s_lo)
    else:
        scale = np.clip(np.concatenate([dij, dij]) / d_ab, s_lo, s_hi)

    def close(measured, ref_distance, rows):
        return np.abs(measured - scale[rows] * ref_distance) <= tol * scale[rows]

    # third point: a neighbour of A at the right distance from A and from B
    rows, C, dAC = index.expand(A)
    keep = close(dAC, d[(0, 2)], rows) & (C != B[rows])
    rows, C = rows[keep], C[keep]
    keep = close(np.linalg.norm(S[B[rows]] - S[C], axis=1), d[(1, 2)], rows)
    rows, C = rows[keep], C[keep]
    if len(rows) == 0:
        return []
    # fourth point: a neighbour of A fitting the distances to A, B and C
    sub, D, dAD = index.expand(A[rows])
    r4 = rows[sub]
    keep = close(dAD, d[(0, 3)], r4) & (D != B[r4]) & (D != C[sub])
    sub, D, r4 = sub[keep], D[keep], r4[keep]
    keep = close(np.linalg.norm(S[B[r4]] - S[D], axis=1), d[(1, 3)], r4) & \
        close(np.linalg.norm(S[C[sub]] - S[D], axis=1), d[(2, 3)], r4)
    sub, D, r4 = sub[keep], D[keep], r4[keep]
    if len(D) == 0:
        return []
    quads = np.column_stack([A[r4], B[r4], C[sub], D])
    # a held scale maps the probed set to the sampled one: the inverse of their ratio
    return _fit_quadruples(quads, S, T[idx], tol, spec,
                           None if spec.estimates_scale else 1.0 / s_lo)


def _fit_quadruples(quads: np.ndarray, S, Tq, tol, spec: ModelSpec, held=None):
    """Batch closed-form fits of quadruples of ``S`` onto the sample ``Tq`` (at the scale
    ``held`` when the model holds it); mirrors fail. The rows of ``quads`` may be of any
    length: one row of all the points a hypothesis explains refits it."""
    P = S[quads]                                         # (h, 4, 3)
    pc = P - P.mean(axis=1, keepdims=True)
    qc = Tq - Tq.mean(axis=0)
    H = np.einsum("kj,hki->hji", qc, pc)                 # sum q_c p_c^T per hypothesis
    R, _, _ = optimal_rotations(H)
    y = np.einsum("hij,hkj->hki", R, pc)
    if held is None:
        s = np.einsum("kj,hkj->h", qc, y) / np.einsum("hkj,hkj->h", pc, pc)
    else:
        s = np.full(len(H), held)
    t = Tq.mean(axis=0) - s[:, None] * np.einsum("hij,hj->hi", R, P.mean(axis=1))
    resid = np.linalg.norm(Tq[None] - (s[:, None, None] * np.einsum("hij,hkj->hki", R, P)
                                       + t[:, None, :]), axis=2).max(axis=1)
    ok = resid <= 2 * tol
    return [SimilarityTransform(s[k], R[k], t[k]) for k in np.flatnonzero(ok)]


def _within(tree: cKDTree, moved: np.ndarray, tol: float) -> tuple[np.ndarray, np.ndarray]:
    """Which of the points ``moved`` lie within ``tol`` of a point of ``tree`` (a mask),
    and the nearest point of ``tree`` to each."""
    d, nearest = tree.query(moved, distance_upper_bound=tol)
    return np.isfinite(d), nearest


def _count_within(tree: cKDTree, moved: np.ndarray, tol: float) -> int:
    return int(_within(tree, moved, tol)[0].sum())


def _samples_needed(inlier_share: float, confidence: float) -> int:
    w4 = min(max(inlier_share, 1e-9), 1.0) ** 4
    if w4 >= 1.0:
        return 1
    # log1p: for a tiny share, 1 - w4 rounds to 1 and its log to 0
    return int(math.ceil(math.log1p(-confidence) / math.log1p(-w4)))


# ---------------------------------------------------------------------- solutions
def _consensus(transform, S, T, tol, spec: ModelSpec, rounds: int = 10) -> Pairing:
    """Pairs a hypothesis explains, refitted and pruned to the noise level.

    A hypothesis from 4 close points may be imprecise far away, so the pairs
    within the tolerance are refitted until their number stops growing.
    """
    pairs = (np.zeros(0, int), np.zeros(0, int))
    previous = -1
    for _ in range(rounds):
        s_idx, t_idx, _ = nearest_pairs(transform(S), T, tol)
        if len(s_idx) < 4 or len(s_idx) <= previous:
            break
        previous = len(s_idx)
        transform = quick_fit(S[s_idx], T[t_idx], spec)
        d = np.linalg.norm(T[t_idx] - transform(S[s_idx]), axis=1)
        keep = d <= max(noise_floor(d, spec.n_free, spec.dims), 1e-12 * max(1.0, np.abs(T).max()))
        if keep.sum() >= 4:
            s_idx, t_idx = s_idx[keep], t_idx[keep]
            transform = quick_fit(S[s_idx], T[t_idx], spec)
        pairs = (s_idx, t_idx)
    return Pairing(pairs[0], pairs[1], ["free"] * len(pairs[0]), mode="free")


def _distinct_solutions(hypotheses, S, T, tol, spec: ModelSpec, best: int):
    """Refined hypotheses that explain nearly as many points as the best, one per solution.

    Each distinct hypothesis is refitted on its consensus; the rivals are then
    counted at the noise level of the best-fitting one, so a near-symmetric
    layout measured precisely is told apart, while a truly symmetric one is not.
    """
    strong = sorted((h for h in hypotheses if h[0] >= 0.7 * best), key=lambda h: -h[0])
    probes = S[_spread_indices(S)]
    # (consensus size, rms, transform, probe positions, residual lengths)
    clusters: list[tuple[int, float, Transform, np.ndarray, np.ndarray]] = []
    for _, transform in strong:
        if _seen(transform(probes), clusters, tol):
            continue
        pairing = _consensus(transform, S, T, tol, spec, rounds=2)
        if len(pairing) < 4:
            continue
        P, Q = S[pairing.source_index], T[pairing.target_index]
        refined = quick_fit(P, Q, spec)
        spot = refined(probes)
        if _seen(spot, clusters, tol):
            continue
        ds = np.linalg.norm(Q - refined(P), axis=1)
        clusters.append((len(pairing), float(np.sqrt(np.mean(ds ** 2))), refined, spot, ds))
    if not clusters:
        return [(best, strong[0][1])]
    leader = max(clusters, key=lambda c: (c[0], -c[1]))
    level = max(noise_floor(leader[4], spec.n_free, spec.dims), 1e-12 * max(1.0, np.abs(T).max()))
    counted = [(len(nearest_pairs(c[2](S), T, level)[0]), c[2]) for c in clusters]
    top = max(count for count, _ in counted)
    chosen = [(count, t) for count, t in counted if count >= AMBIGUOUS_SHARE * top]
    return sorted(chosen, key=lambda ct: -ct[0])


def _seen(spot, clusters, tol) -> bool:
    return any(np.abs(spot - c[3]).max() <= tol for c in clusters)


def _spread_indices(S: np.ndarray) -> np.ndarray:
    """A few points far apart (extremes along the axes), to compare transforms."""
    idx = {int(np.argmin(S[:, k])) for k in range(3)} | {int(np.argmax(S[:, k])) for k in range(3)}
    return np.array(sorted(idx))
