"""Synthetic matching problems with a known answer, for tests, benchmarks and demos.

Examples
--------
>>> case = make_matching_case(50, seed=1)
>>> len(case.reference), len(case.measured), len(case.truth)
(50, 44, 35)
"""
from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from .points import PointSet
from .transform import SimilarityTransform


@dataclass
class MatchingCase:
    """Reference and measured sets and the true correspondence.

    Attributes
    ----------
    reference, measured : PointSet
    truth : dict
        Measured name -> reference name, for the points the sets share.
    transform : SimilarityTransform
        Maps reference coordinates to measured ones (the measured set's frame).
    """

    reference: PointSet
    measured: PointSet
    truth: dict
    transform: SimilarityTransform


def make_matching_case(n_reference: int, *, overlap: float = 0.7, outlier_share: float = 0.2,
                       noise: float = 0.001, size: float = 100.0, scale: float = 1.0,
                       angle_deg: float | None = None, points: np.ndarray | None = None,
                       seed: int = 0) -> MatchingCase:
    """Reference points in a cube; measured = a shuffled, renamed, moved subset plus outliers.

    Parameters
    ----------
    n_reference : int
        Reference points, uniform in a cube of edge ``size`` (unless ``points``).
    overlap : float
        Share of the reference points that were measured.
    outlier_share : float
        Share of the measured set that are outliers (points with no partner).
    noise : float
        Standard deviation of the noise added to each measured coordinate.
    scale : float
        Scale between the systems (1 for a rigid motion).
    angle_deg : float, optional
        Rotation angle about a random axis; random rotation by default.
    points : ndarray, optional
        Reference coordinates to use instead of random ones.
    seed : int
    """
    rng = np.random.default_rng(seed)
    ref = rng.uniform(0, size, (n_reference, 3)) if points is None else np.asarray(points, float)
    m = len(ref)
    if angle_deg is None:
        R = Rotation.random(random_state=rng).as_matrix()
    else:
        axis = rng.normal(size=3)
        R = Rotation.from_rotvec(axis / np.linalg.norm(axis) * np.radians(angle_deg)).as_matrix()
    motion = SimilarityTransform(scale, R, rng.uniform(-1000, 1000, 3))
    common = rng.choice(m, size=int(round(overlap * m)), replace=False)
    n_out = (int(round(outlier_share / (1 - outlier_share) * len(common)))
             if outlier_share < 1 else 0)
    lo, hi = ref.min(axis=0), ref.max(axis=0)
    outliers = rng.uniform(lo, hi, (n_out, 3))
    moved = motion(np.vstack([ref[common], outliers]))
    moved += rng.normal(0, noise, moved.shape)
    order = rng.permutation(len(moved))
    ref_names = [f"R{i}" for i in range(m)]
    meas_names = [f"M{k}" for k in range(len(moved))]
    truth = {}
    for new_pos, old_pos in enumerate(order):
        if old_pos < len(common):
            truth[meas_names[new_pos]] = ref_names[common[old_pos]]
    return MatchingCase(
        reference=PointSet.from_array(ref, ref_names, label="reference"),
        measured=PointSet.from_array(moved[order], meas_names, label="measured"),
        truth=truth, transform=motion)


def score_pairs(case: MatchingCase, source_names: Iterable[str],
                target_names: Iterable[str]) -> tuple[float, float]:
    """Precision and recall of found pairs against ``case.truth``."""
    found = list(zip(source_names, target_names))
    correct = sum(case.truth.get(s) == t for s, t in found)
    precision = correct / len(found) if found else 0.0
    recall = correct / len(case.truth) if case.truth else 1.0
    return precision, recall
