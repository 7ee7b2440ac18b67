"""Rodrigues-matrix linear least squares and its iterative refinement.

Li et al. 2015, "Problems of coordinate transformation in practice and their
solutions" (see :mod:`engine`): each pair gives three equations linear in
``D = [a, b, c, u, v, w]`` (eq. 8), solved by least squares (eq. 11);
``R = (I - S)^-1 (I + S)`` (eq. 3) and ``T = -(I - S)^-1 [u, v, w]`` (eq. 7).
The iterative "precise solution" (eq. 13-17) transforms the measured points
with the current estimate and solves again, accumulating ``R = prod R_i``.

The Rodrigues parameters are ``tan(angle/2) * axis`` and grow without bound
towards 180 degrees. When the direct solve finds more than 90 degrees, the
solve is repeated after turning the source by 180 degrees (about the
estimated axis, and about X, Y and Z) and the remaining rotation composed. The
paper's direct answer is kept unless ``|(a, b, c)|`` exceeds
:data:`PREROTATE_ABOVE` or a turned solve fits more than four times better
in the sum of squares (as at exactly 180 degrees, where the direct system has
no finite solution): any rotation is recovered.

For the similarity model the scale is taken first from the ratio of the
point spreads (and, when iterating, refined by least squares each round).

Examples
--------
>>> import numpy as np
>>> from coordfit.engine.models import ModelSpec
>>> from coordfit.engine.rotations import axis_angle_to_matrix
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
from ..rotations import (
    axis_angle_to_matrix,
    cross_sum,
    rodrigues_to_matrix,
    rotation_angle_deg,
    skew,
)
from ..transform import SimilarityTransform
from .closed_form import cross_covariance, weighted_sum_sq

# tan(angle / 2) above which the source is pre-rotated by 180 degrees
# (about 178.9 degrees); below it the paper's direct solve is kept as is.
PREROTATE_ABOVE = 100.0


def rodrigues_step(source: np.ndarray, target: np.ndarray, weights: np.ndarray | None
                   ) -> tuple[np.ndarray, np.ndarray]:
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
    direct = rodrigues_to_matrix(abc)
    size = np.linalg.norm(abc)
    # Also solve after turning the source by 180 degrees about the estimated
    # axis and about X, Y and Z; one of these leaves at most 120 degrees to
    # solve. Exactly at 180 degrees the direct system has no finite solution
    # and returns a wrong (even small) rotation, which these candidates expose.
    axes = ([abc] if size > 1e-9 else []) + list(np.eye(3))
    flips = [axis_angle_to_matrix(axis, 180.0) for axis in axes]
    candidates = [rodrigues_to_matrix(_linear_solve(pc @ F.T, qc, weights)) @ F for F in flips]
    best = min(candidates, key=lambda R: _sum_sq(R, pc, qc, weights))
    if size <= PREROTATE_ABOVE and \
            _sum_sq(direct, pc, qc, weights) <= 4.0 * _sum_sq(best, pc, qc, weights):
        return direct
    return best


def _sum_sq(R, pc, qc, weights) -> float:
    v = qc - pc @ R.T
    w = 1.0 if weights is None else weights[:, None]
    return float(np.sum(w * v * v))


def _linear_solve(pc, qc, weights) -> np.ndarray:
    """Least-squares ``a, b, c`` of eq. (9)-(11) on centred coordinates.

    The rows of eq. (8) are ``[K | I] D = L`` with ``K = skew(q + p)`` (since
    ``-S (q + p) = skew(q + p) [a b c]``) and ``L = p - q``. The normal
    equations ``M^T M D = M^T L`` (eq. 11) are summed in closed form:
    ``K^T K = |s|^2 I - s s^T`` and ``K^T L = -(s x L)`` with ``s = q + p``.
    """
    s = qc + pc
    L = pc - qc
    ws = s if weights is None else weights[:, None] * s
    wL = L if weights is None else weights[:, None] * L
    sum_w = float(len(s)) if weights is None else float(weights.sum())
    ss = ws.T @ s                                    # sum w s s^T
    sL = s.T @ wL                                    # sum w s L^T
    sum_ws = ws.sum(axis=0)
    N = np.zeros((6, 6))
    N[:3, :3] = np.trace(ss) * np.eye(3) - ss
    N[:3, 3:] = -skew(sum_ws)
    N[3:, :3] = N[:3, 3:].T
    N[3:, 3:] = np.eye(3) * sum_w
    rhs = np.concatenate([-cross_sum(sL), wL.sum(axis=0)])
    D = np.linalg.lstsq(N, rhs, rcond=None)[0]
    return D[:3]


def check_supported(spec: ModelSpec, method: str) -> None:
    """Refuse models and options the Rodrigues solvers do not handle."""
    if spec.name not in ("rigid", "similarity"):
        raise InputError(f"the {method} solver applies to the rigid and similarity models; "
                         f"use svd or lsq for {spec.name}")
    if spec.locked:
        raise InputError(f"the {method} solver does not take locked parameters: use the lsq "
                         "solver", hint=(("solver", "lsq"),))


def _initial_scale(source, target, weights, spec: ModelSpec) -> float:
    """The spread ratio ``sqrt(sum w |q_c|^2 / sum w |p_c|^2)`` (fixed or 1 without scale)."""
    if not spec.estimates_scale:
        return spec.held_scale
    _, pc = centre(source, weights)
    _, qc = centre(target, weights)
    return float(np.sqrt(weighted_sum_sq(qc, weights) / weighted_sum_sq(pc, weights)))


def solve_rodrigues(source: np.ndarray, target: np.ndarray, weights: np.ndarray | None,
                    spec: ModelSpec) -> SimilarityTransform:
    """Li et al. 2015's single Rodrigues solve (eq. 8-11).

    Parameters
    ----------
    source, target : ndarray, shape (n, 3)
    weights : ndarray, shape (n,), optional
    spec : ModelSpec
        ``rigid`` or ``similarity`` (scale from the spread ratio first).
    """
    check_supported(spec, "rodrigues")
    s = _initial_scale(source, target, weights, spec)
    R, T = rodrigues_step(s * source, target, weights)
    return SimilarityTransform(s, R, T, kind=spec.name)


def solve_iterative(source: np.ndarray, target: np.ndarray, weights: np.ndarray | None,
                    spec: ModelSpec, *, tol: float = 1e-12, max_rounds: int = 10
                    ) -> tuple[SimilarityTransform, int, list[float]]:
    """Li et al. 2015's iterative precise solution (eq. 13-17).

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
    check_supported(spec, "iterative")
    s = _initial_scale(source, target, weights, spec)
    mu_p, pc = centre(source, weights)
    mu_q, qc = centre(target, weights)
    # least-squares scale for a rotation R: trace(R^T H) / sum w |p_c|^2
    H, spread = cross_covariance(pc, qc, weights), weighted_sum_sq(pc, weights)
    R_acc = np.eye(3)
    current = s * source
    history = []
    rounds = 0
    for rounds in range(1, max_rounds + 1):  # noqa: B007 - the count is returned
        R_k, _ = rodrigues_step(current, target, weights)
        R_acc = R_k @ R_acc
        previous_scale = s
        if spec.estimates_scale:
            s = float(np.sum(R_acc * H) / spread)
        # eq. (17): T = Coord1^(k+1) - R Coord1. Each solve closes the weighted
        # centroids, so the accumulated translation is mu_q - s R mu_p.
        T = mu_q - s * R_acc @ mu_p
        current = s * source @ R_acc.T + T
        history.append(float(np.sqrt(np.mean(np.sum((target - current) ** 2, axis=1)))))
        update = np.radians(rotation_angle_deg(R_k))
        if update < tol and abs(s - previous_scale) <= tol * s:
            break
    return SimilarityTransform(s, R_acc, T, kind=spec.name), rounds, history
