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
>>> from coordfit.engine.models import ModelSpec
>>> from coordfit.engine.rotations import axis_angle_to_matrix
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
                         "use the lsq solver", hint=(("solver", "lsq"),))
    mu_p, pc = centre(source, weights)
    mu_q, qc = centre(target, weights)
    w = weights
    if spec.name == "helmert2d":
        R2, s = _optimal_rotation_2d(pc[:, :2], qc[:, :2], w, spec)
        angle = float(np.degrees(np.arctan2(R2[1, 0], R2[0, 0])))
        c, sn = np.cos(np.radians(angle)), np.sin(np.radians(angle))
        txy = mu_q[:2] - s * np.array([[c, -sn], [sn, c]]) @ mu_p[:2]
        return Helmert2DTransform(s, angle, txy[0], txy[1])

    axes = spec.free_rotation_axes
    H = cross_covariance(pc, qc, w)
    if len(axes) == 3:
        R = optimal_rotation(H)
    elif len(axes) == 1:
        R = _rotation_about_axis(H, axes[0])
    else:
        R = np.eye(3)
    if spec.estimates_scale:
        # sum w q_c . (R p_c) = trace(R^T H); divided by sum w |p_c|^2
        s = float(np.add.reduce(R * H, axis=None) / weighted_sum_sq(pc, w))  # np.sum
        if s <= 0:
            raise GeometryError("the best-fitting scale is not positive: the point sets do not "
                                "correspond (check the pairing)")
    else:
        s = spec.held_scale
    t = mu_q - s * R @ mu_p
    return SimilarityTransform(s, R, t, kind=spec.name)


def cross_covariance(pc: np.ndarray, qc: np.ndarray, w: np.ndarray | None) -> np.ndarray:
    """``H = sum w q_c p_c^T`` (target rows, source columns)."""
    return (qc if w is None else qc * w[:, None]).T @ pc


def weighted_sum_sq(pc: np.ndarray, w: np.ndarray | None) -> float:
    """``sum w |p_c|^2``."""
    if w is None:
        return float(np.vdot(pc, pc))
    return float(w @ np.einsum("ij,ij->i", pc, pc))


def optimal_rotations(H: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Umeyama for a stack of cross-covariances ``H`` (k, d, d): the proper rotations
    maximising ``trace(R^T H)`` (det forced to +1), the singular values of ``H`` and the
    sign of ``det(U V^T)`` (-1 where the best orthogonal matrix is a reflection).

    Examples
    --------
    >>> R, sv, sign = optimal_rotations(np.stack([np.eye(3), np.diag([1.0, 1, -1])]))
    >>> np.allclose(R, np.eye(3)), sign.tolist()
    (True, [1.0, -1.0])
    """
    U, sv, Vt = np.linalg.svd(H)
    sign = np.sign(np.linalg.det(U @ Vt))
    sign[sign == 0] = 1.0
    U[:, :, -1] *= sign[:, None]  # U diag(1, 1, sign): exact, as the signs are +-1
    return U @ Vt, sv, sign


def optimal_rotation(H: np.ndarray) -> np.ndarray:
    """Proper rotation maximising ``trace(R^T H)`` (Umeyama, det forced to +1)."""
    return optimal_rotations(H[None])[0][0]


def handedness(pc: np.ndarray, qc: np.ndarray, w: np.ndarray) -> dict:
    """Compare the best proper rotation with the best reflection.

    Returns ``{"mirror": bool}``: True when the best reflection fits decisively
    better (least-squares sums at the optimal scale), which means the two sets have
    opposite handedness.

    Examples
    --------
    >>> import numpy as np
    >>> p = np.random.default_rng(0).normal(size=(6, 3))
    >>> handedness(p, p * [1, 1, -1], np.ones(6))["mirror"]
    True
    """
    H = cross_covariance(pc, qc, w)
    # det(U V^T) has the sign of det(H): only with det(H) < 0 is the best orthogonal
    # fit a reflection
    if np.linalg.det(H) >= 0:
        return {"mirror": False}
    sq, sp = weighted_sum_sq(qc, w), weighted_sum_sq(pc, w)
    if sp == 0:
        return {"mirror": False}
    sv = np.linalg.svd(H, compute_uv=False)
    reflection = sv.sum()
    rotation = reflection - 2 * sv[-1]  # the best proper rotation gives up the last one
    sse_rot = max(sq - rotation ** 2 / sp, 0.0)
    sse_ref = max(sq - reflection ** 2 / sp, 0.0)
    return {"mirror": bool(sse_rot > 4.0 * sse_ref + 1e-12 * sq)}


def _rotation_about_axis(H: np.ndarray, axis: int) -> np.ndarray:
    """Best rotation about coordinate axis ``axis`` only."""
    # Right-handed order of the plane axes: (Y, Z) for X, (Z, X) for Y, (X, Y) for Z.
    plane = {0: [1, 2], 1: [2, 0], 2: [0, 1]}[axis]
    R = np.eye(3)
    R[np.ix_(plane, plane)] = _plane_rotation(H[np.ix_(plane, plane)])
    return R


def _plane_rotation(H2: np.ndarray) -> np.ndarray:
    """2x2 rotation maximising ``trace(R^T H2)``."""
    # maximise cos(a) (H00 + H11) + sin(a) (H10 - H01)
    a = np.arctan2(H2[1, 0] - H2[0, 1], H2[0, 0] + H2[1, 1])
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s], [s, c]])


def _optimal_rotation_2d(pc2, qc2, w, spec: ModelSpec):
    """Plane rotation and scale of the helmert2d model in closed form."""
    H2 = cross_covariance(pc2, qc2, w)
    R2 = np.eye(2) if "rz" in spec.locked else _plane_rotation(H2)
    if spec.estimates_scale:
        scale = float(np.sum(R2 * H2) / weighted_sum_sq(pc2, w))
    else:
        scale = spec.held_scale
    return R2, scale
