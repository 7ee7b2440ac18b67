"""Rodrigues-matrix linear least squares and its iterative refinement.

First paper (Li et al., 2015): each pair gives three equations linear in
``D = [a, b, c, u, v, w]`` (eq. 8), solved by least squares (eq. 11);
``R = (I - S)^-1 (I + S)`` (eq. 3) and ``T = -(I - S)^-1 [u, v, w]`` (eq. 7).
The iterative "precise solution" (eq. 13-17) transforms the measured points
with the current estimate and solves again, accumulating ``R = prod R_i``.

The Rodrigues parameters are ``tan(angle/2) * axis`` and grow without bound
towards 180 degrees. The direct solve still finds the axis there, so when
``|(a, b, c)|`` exceeds :data:`PREROTATE_ABOVE` the source is first turned by
180 degrees about that axis and the remaining small rotation solved and
composed: any rotation is recovered.

For the similarity model the scale is taken first from the ratio of the
point spreads (and, when iterating, refined by least squares each round).

Examples
--------
>>> import numpy as np
>>> from engine.models import ModelSpec
>>> from engine.rotations import axis_angle_to_matrix
>>> p = np.array([[0.0, 0, 0], [10, 0, 0], [0, 10, 0], [0, 0, 10]])
>>> R = axis_angle_to_matrix([0, 1, 1], 180)
>>> T = solve_rodrigues(p, p @ R.T + 1.0, None, ModelSpec.build("rigid"))
>>> bool(np.allclose(T.rotation, R))
True
"""
from __future__ import annotations

import numpy as np

from ..errors import InputError
from ..geometry import centre
from ..models import ModelSpec
from ..rotations import axis_angle_to_matrix, rodrigues_to_matrix, rotation_angle_deg
from ..transform import SimilarityTransform

# tan(angle / 2) above which the source is pre-rotated by 180 degrees
# (about 178.9 degrees); below it the paper's direct solve is kept as is.
PREROTATE_ABOVE = 100.0


def rodrigues_step(source: np.ndarray, target: np.ndarray, weights: np.ndarray | None):
    """One Rodrigues linear least-squares solve: ``target ~ R source + T``.

    Coordinates are centred first, which leaves ``a, b, c`` unchanged (the
    shift is absorbed by ``u, v, w``) and keeps the normal equations well
    conditioned for coordinates of any size.

    Returns
    -------
    R : ndarray, shape (3, 3)
    T : ndarray, shape (3,)
    """
    mu_p, pc = centre(source, weights)
    mu_q, qc = centre(target, weights)
    R = _solve_centred(pc, qc, weights)
    if not np.all(np.isfinite(R)):
        raise InputError("the Rodrigues solve failed on these points")
    T = mu_q - R @ mu_p
    return R, T


def _solve_centred(pc, qc, weights) -> np.ndarray:
    abc = _linear_solve(pc, qc, weights)
    if np.linalg.norm(abc) <= PREROTATE_ABOVE:
        return rodrigues_to_matrix(abc)
    flip = axis_angle_to_matrix(abc, 180.0)
    return rodrigues_to_matrix(_linear_solve(pc @ flip.T, qc, weights)) @ flip


def _linear_solve(pc, qc, weights) -> np.ndarray:
    """Least-squares ``a, b, c`` of eq. (9)-(11) on centred coordinates."""
    n = len(pc)
    M = np.zeros((n, 3, 6))
    # eq. (8): the 3x3 block is skew(q + p), since -S (q + p) = skew(q + p) [a b c].
    M[:, :, :3] = _skew_stack(qc + pc)
    M[:, :, 3:] = np.eye(3)
    L = pc - qc
    if weights is not None:
        sw = np.sqrt(weights)[:, None]
        M = M * sw[:, :, None]
        L = L * sw
    D, *_ = np.linalg.lstsq(M.reshape(-1, 6), L.reshape(-1), rcond=None)
    return D[:3]


def _skew_stack(v: np.ndarray) -> np.ndarray:
    """``skew(v_i)`` for every row of ``v``, shape (n, 3, 3)."""
    out = np.zeros((len(v), 3, 3))
    out[:, 0, 1], out[:, 0, 2] = -v[:, 2], v[:, 1]
    out[:, 1, 0], out[:, 1, 2] = v[:, 2], -v[:, 0]
    out[:, 2, 0], out[:, 2, 1] = -v[:, 1], v[:, 0]
    return out


def _prepare(spec: ModelSpec, method: str):
    if spec.name not in ("rigid", "similarity"):
        raise InputError(f"the {method} solver applies to the rigid and similarity models; "
                         f"use svd or lsq for {spec.name}")
    if spec.locked:
        raise InputError(f"the {method} solver does not take locked parameters: use --method lsq")


def _initial_scale(source, target, weights, spec: ModelSpec) -> float:
    if not spec.estimates_scale:
        return 1.0 if spec.fixed_scale is None else spec.fixed_scale
    _, pc = centre(source, weights)
    _, qc = centre(target, weights)
    w = np.ones(len(pc)) if weights is None else weights
    return float(np.sqrt(np.sum(w * (qc ** 2).sum(1)) / np.sum(w * (pc ** 2).sum(1))))


def _ls_scale(R, source, target, weights) -> float:
    _, pc = centre(source, weights)
    _, qc = centre(target, weights)
    w = np.ones(len(pc)) if weights is None else weights
    return float(np.sum(w * np.einsum("ij,ij->i", qc, pc @ R.T)) / np.sum(w * (pc ** 2).sum(1)))


def solve_rodrigues(source, target, weights, spec: ModelSpec) -> SimilarityTransform:
    """The first paper's single Rodrigues solve (eq. 8-11).

    Parameters
    ----------
    source, target : ndarray, shape (n, 3)
    weights : ndarray, shape (n,), optional
    spec : ModelSpec
        ``rigid`` or ``similarity`` (scale from the spread ratio first).
    """
    _prepare(spec, "rodrigues")
    s = _initial_scale(source, target, weights, spec)
    R, T = rodrigues_step(s * source, target, weights)
    return SimilarityTransform(s, R, T, kind=spec.name)


def solve_iterative(source, target, weights, spec: ModelSpec, *, tol: float = 1e-12,
                    max_rounds: int = 10):
    """The first paper's iterative precise solution (eq. 13-17).

    Repeats the Rodrigues solve on the transformed measured points until the
    rotation update is below ``tol`` radians and the translation update below
    ``tol`` times the point spread, or ``max_rounds`` solves.

    Returns
    -------
    transform : SimilarityTransform
    rounds : int
        Number of Rodrigues solves made.
    history : list of float
        RMS of the residuals after each round.
    """
    _prepare(spec, "iterative")
    s = _initial_scale(source, target, weights, spec)
    mu_p = np.average(source, axis=0, weights=weights)
    mu_q = np.average(target, axis=0, weights=weights)
    R_acc = np.eye(3)
    current = s * source
    history = []
    rounds = 0
    for rounds in range(1, max_rounds + 1):
        R_k, _ = rodrigues_step(current, target, weights)
        R_acc = R_k @ R_acc
        previous_scale = s
        if spec.estimates_scale:
            s = _ls_scale(R_acc, source, target, weights)
        # eq. (17): T = Coord1^(k+1) - R Coord1. Each solve closes the weighted
        # centroids, so the accumulated translation is mu_q - s R mu_p.
        T = mu_q - s * R_acc @ mu_p
        current = s * source @ R_acc.T + T
        history.append(float(np.sqrt(np.mean(np.sum((target - current) ** 2, axis=1)))))
        update = np.radians(rotation_angle_deg(R_k))
        if update < tol and abs(s - previous_scale) <= tol * s:
            break
    return SimilarityTransform(s, R_acc, T, kind=spec.name), rounds, history
