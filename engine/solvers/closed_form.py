"""Closed-form weighted least-squares optimum (Horn / Umeyama), reflection excluded.

The rotation maximises ``sum w q_c . (R p_c)`` over the allowed rotations
(all of SO(3), or rotations about one axis), the scale is then the least-
squares optimum for that rotation, and the translation closes the centroids.

References
----------
Umeyama, S. (1991). Least-squares estimation of transformation parameters
between two point patterns. IEEE TPAMI 13(4), 376-380.

Examples
--------
>>> import numpy as np
>>> from engine.models import ModelSpec
>>> from engine.rotations import axis_angle_to_matrix
>>> p = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
>>> R = axis_angle_to_matrix([1, 1, 0], 180)
>>> q = 2 * p @ R.T + [5, 6, 7]
>>> T = solve_closed_form(p, q, None, ModelSpec.build("similarity"))
>>> round(T.scale, 12), bool(np.allclose(T.rotation, R))
(2.0, True)
"""
from __future__ import annotations

import numpy as np

from ..errors import GeometryError, InputError
from ..geometry import centre
from ..models import ModelSpec
from ..transform import Helmert2DTransform, SimilarityTransform


def solve_closed_form(source: np.ndarray, target: np.ndarray, weights: np.ndarray | None,
                      spec: ModelSpec) -> SimilarityTransform:
    """Least-squares optimum of ``spec`` (not affine) in closed form.

    Parameters
    ----------
    source, target : ndarray, shape (n, 3)
        Paired coordinates.
    weights : ndarray, shape (n,), optional
        Point weights.
    spec : ModelSpec
        Model; translations cannot be locked here (use ``lsq``).

    Returns
    -------
    SimilarityTransform or Helmert2DTransform
    """
    if spec.name == "affine":
        raise InputError("the affine model is solved by its own linear least squares")
    if any(p in spec.locked for p in ("tx", "ty", "tz")):
        raise InputError("the closed-form svd solver cannot hold translations fixed: "
                         "use --method lsq")
    mu_p, pc = centre(source, weights)
    mu_q, qc = centre(target, weights)
    w = np.ones(len(source)) if weights is None else weights
    if spec.name == "helmert2d":
        R2, s = _optimal_rotation_2d(pc[:, :2], qc[:, :2], w, spec)
        angle = float(np.degrees(np.arctan2(R2[1, 0], R2[0, 0])))
        c, sn = np.cos(np.radians(angle)), np.sin(np.radians(angle))
        txy = mu_q[:2] - s * np.array([[c, -sn], [sn, c]]) @ mu_p[:2]
        return Helmert2DTransform(s, angle, txy[0], txy[1])

    axes = spec.free_rotation_axes
    if len(axes) == 3:
        R = optimal_rotation(pc, qc, w)
    elif len(axes) == 1:
        R = _rotation_about_axis(pc, qc, w, axes[0])
    else:
        R = np.eye(3)
    if spec.estimates_scale:
        s = float(np.sum(w * np.einsum("ij,ij->i", qc, pc @ R.T)) / np.sum(w * np.einsum("ij,ij->i", pc, pc)))
        if s <= 0:
            raise GeometryError("the best-fitting scale is not positive: the point sets do not "
                                "correspond (check the pairing)")
    else:
        s = 1.0 if spec.fixed_scale is None else spec.fixed_scale
    t = mu_q - s * R @ mu_p
    return SimilarityTransform(s, R, t, kind=spec.name)


def cross_covariance(pc: np.ndarray, qc: np.ndarray, w: np.ndarray) -> np.ndarray:
    """``H = sum w q_c p_c^T`` (target rows, source columns)."""
    return (qc * w[:, None]).T @ pc


def optimal_rotation(pc: np.ndarray, qc: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Proper rotation maximising ``sum w q_c . R p_c`` (Umeyama, det forced to +1)."""
    U, _, Vt = np.linalg.svd(cross_covariance(pc, qc, w))
    d = np.sign(np.linalg.det(U @ Vt)) or 1.0
    return U @ np.diag([1.0, 1.0, d]) @ Vt


def handedness(pc: np.ndarray, qc: np.ndarray, w: np.ndarray) -> dict:
    """Compare the best proper rotation with the best reflection.

    Returns the least-squares sums (optimal scale) of both and whether the
    reflection fits decisively better, which means the two sets have opposite
    handedness.

    Examples
    --------
    >>> import numpy as np
    >>> p = np.random.default_rng(0).normal(size=(6, 3))
    >>> handedness(p, p * [1, 1, -1], np.ones(6))["mirror"]
    True
    """
    U, sv, Vt = np.linalg.svd(cross_covariance(pc, qc, w))
    det = np.linalg.det(U @ Vt)
    sq = float(np.sum(w * np.einsum("ij,ij->i", qc, qc)))
    sp = float(np.sum(w * np.einsum("ij,ij->i", pc, pc)))
    if sp == 0:
        return {"mirror": False, "sse_rotation": sq, "sse_reflection": sq}
    best = sv.sum()
    flipped = best - 2 * sv[-1]  # the best fit of the other handedness
    proper = best if det > 0 else flipped
    improper = best if det < 0 else flipped
    sse_rot = max(sq - proper ** 2 / sp, 0.0)
    sse_ref = max(sq - improper ** 2 / sp, 0.0)
    mirror = bool(det < 0 and sse_rot > 4.0 * sse_ref + 1e-12 * sq)
    return {"mirror": mirror, "sse_rotation": sse_rot, "sse_reflection": sse_ref}


def _rotation_about_axis(pc, qc, w, axis: int) -> np.ndarray:
    """Best rotation about coordinate axis ``axis`` only."""
    # Right-handed order of the plane axes: (Y, Z) for X, (Z, X) for Y, (X, Y) for Z.
    plane = {0: [1, 2], 1: [2, 0], 2: [0, 1]}[axis]
    R2, _ = _optimal_rotation_2d(pc[:, plane], qc[:, plane], w, None)
    R = np.eye(3)
    R[np.ix_(plane, plane)] = R2
    return R


def _optimal_rotation_2d(pc2, qc2, w, spec):
    """Plane rotation and (for helmert2d) scale in closed form."""
    if spec is not None and "rz" in spec.locked:
        R2 = np.eye(2)
    else:
        H = (qc2 * w[:, None]).T @ pc2
        # maximise cos(a) (H00 + H11) + sin(a) (H10 - H01)
        a = np.arctan2(H[1, 0] - H[0, 1], H[0, 0] + H[1, 1])
        c, s = np.cos(a), np.sin(a)
        R2 = np.array([[c, -s], [s, c]])
    scale = 1.0
    if spec is not None:
        if spec.estimates_scale:
            num = np.sum(w * np.einsum("ij,ij->i", qc2, pc2 @ R2.T))
            scale = float(num / np.sum(w * np.einsum("ij,ij->i", pc2, pc2)))
        elif spec.fixed_scale is not None:
            scale = spec.fixed_scale
    return R2, scale
