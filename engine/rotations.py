"""Views of a proper rotation matrix, each with its convention spelled out.

All functions take or return the matrix ``R`` of the canonical model
``target = s * R @ source + t`` (``R`` acts on column vectors of the source).

* Rodrigues (Cayley) parameters ``a, b, c`` of Li et al. 2015 (see :mod:`engine`):
  ``S = [[0, -c, b], [c, 0, -a], [-b, a, 0]]``, ``R = (I - S)^-1 (I + S)``;
  ``(a, b, c) = tan(angle / 2) * axis``, infinite at 180 degrees.
* Omega-phi-kappa of Fu et al. (see :mod:`engine`): ``R = M.T`` with
  ``M = M_kappa M_phi M_omega``, which is ``R = Rx(omega) Ry(phi) Rz(kappa)``
  with the active axis rotations ``Rx, Ry, Rz``.
* Helmert angles (exact, as PROJ's ``+exact``): position vector
  ``R = Rx(rx) Ry(ry) Rz(rz)``; coordinate frame ``R = Rz(-rz) Ry(-ry) Rx(-rx)``.
* Unit quaternion ``(w, x, y, z)`` with ``w >= 0``, and axis-angle.

Examples
--------
>>> R = rodrigues_to_matrix([0.0, 0.0, 1.0])   # tan(45 deg): 90 degrees about Z
>>> np.round(R @ [1.0, 0.0, 0.0], 12)
array([0., 1., 0.])
>>> np.round(matrix_to_opk_deg(R), 9) + 0.0  # + 0.0 folds -0 into 0
array([ 0.,  0., 90.])
"""
from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

ARCSEC_PER_RAD = 180.0 / np.pi * 3600.0
CONVENTIONS = ("position_vector", "coordinate_frame")


def skew(v: Sequence[float] | np.ndarray) -> NDArray[np.float64]:
    """Cross-product matrix: ``skew(v) @ u == np.cross(v, u)``."""
    a, b, c = v
    return np.array([[0.0, -c, b], [c, 0.0, -a], [-b, a, 0.0]])


def cross_sum(M: np.ndarray) -> NDArray[np.float64]:
    """``sum_i a_i x b_i`` from ``M = sum_i a_i b_i^T`` (a 3x3 matrix of sums).

    Examples
    --------
    >>> a, b = np.array([[1.0, 0, 0]]), np.array([[0.0, 1, 0]])
    >>> cross_sum(a.T @ b)
    array([0., 0., 1.])
    """
    return np.array([M[1, 2] - M[2, 1], M[2, 0] - M[0, 2], M[0, 1] - M[1, 0]])


def rodrigues_to_matrix(abc: ArrayLike) -> NDArray[np.float64]:
    """Rotation matrix from Rodrigues parameters (Li et al. 2015, eq. 3-4)."""
    S = skew(np.asarray(abc, dtype=float))
    eye = np.eye(3)
    return np.linalg.solve(eye - S, eye + S)  # type: ignore[return-value]  # float64 in, float64 out


def matrix_to_rodrigues(R: ArrayLike) -> NDArray[np.float64]:
    """Rodrigues parameters ``tan(angle/2) * axis``; ``inf`` entries at 180 degrees."""
    w, x, y, z = matrix_to_quaternion(R)
    if w < 1e-15:
        return np.full(3, np.inf)
    return np.array([x, y, z]) / w


def matrix_to_quaternion(R: ArrayLike) -> NDArray[np.float64]:
    """Unit quaternion ``(w, x, y, z)`` with ``w >= 0``, by Markley's method (as
    scipy's ``Rotation.from_matrix``): from the largest of the trace and the diagonal,
    so that no component is found by dividing by a small one.

    Examples
    --------
    >>> np.round(matrix_to_quaternion(rotvec_to_matrix([0, 0, np.pi / 2])), 12)
    array([0.70710678, 0.        , 0.        , 0.70710678])
    """
    R = np.asarray(R, dtype=float)
    trace = R[0, 0] + R[1, 1] + R[2, 2]
    largest = int(np.argmax([R[0, 0], R[1, 1], R[2, 2], trace]))
    q = np.empty(4)  # x, y, z, w
    if largest == 3:
        q[:] = R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1], 1.0 + trace
    else:
        i = largest
        j, k = (i + 1) % 3, (i + 2) % 3
        q[i] = 1.0 - trace + 2.0 * R[i, i]
        q[j] = R[j, i] + R[i, j]
        q[k] = R[k, i] + R[i, k]
        q[3] = R[k, j] - R[j, k]
    q /= np.linalg.norm(q)
    wxyz = q[[3, 0, 1, 2]]
    return -wxyz if wxyz[0] < 0 else wxyz


def matrix_to_axis_angle(R: ArrayLike) -> tuple[NDArray[np.float64], float]:
    """Unit axis and angle in degrees (0..180); the axis is +Z for no rotation.

    Examples
    --------
    >>> axis, angle = matrix_to_axis_angle(rotvec_to_matrix([0, 0.3, 0]))
    >>> np.round(axis, 12) + 0.0, round(angle, 9)
    (array([0., 1., 0.]), 17.188733854)
    """
    w, *xyz = matrix_to_quaternion(R)
    v = np.array(xyz)
    half_sine = float(np.linalg.norm(v))
    angle = 2.0 * math.atan2(half_sine, w)
    axis = v / half_sine if half_sine > 0 else np.array([0.0, 0.0, 1.0])
    return axis, math.degrees(angle)


def axis_angle_to_matrix(axis: ArrayLike, angle_deg: float) -> NDArray[np.float64]:
    """Rotation of ``angle_deg`` about ``axis`` (right-hand rule)."""
    axis = np.asarray(axis, dtype=float)
    return rotvec_to_matrix(axis / np.linalg.norm(axis) * np.radians(angle_deg))


def rotvec_to_matrix(rv: Sequence[float] | np.ndarray) -> NDArray[np.float64]:
    """Rotation matrix of a rotation vector (axis times angle in radians), by Rodrigues'
    formula ``I + sin(a)/a K + (1 - cos(a))/a^2 K^2`` with ``K = [rv]x``; near zero the
    series of both factors keeps it exact to rounding.

    Examples
    --------
    >>> np.round(rotvec_to_matrix([0, 0, np.pi / 2]), 12)
    array([[ 0., -1.,  0.],
           [ 1.,  0.,  0.],
           [ 0.,  0.,  1.]])
    """
    x, y, z = (float(v) for v in rv)
    a2 = x * x + y * y + z * z
    if a2 < 1e-8:  # sin(a)/a and (1 - cos(a))/a^2 by their series (error below 1e-17)
        s = 1.0 - a2 / 6.0 + a2 * a2 / 120.0
        c = 0.5 - a2 / 24.0 + a2 * a2 / 720.0
    else:
        a = math.sqrt(a2)
        s = math.sin(a) / a
        c = (1.0 - math.cos(a)) / a2
    K = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return np.eye(3) + s * K + c * (K @ K)


def opk_deg_to_matrix(omega: float, phi: float, kappa: float) -> NDArray[np.float64]:
    """``R = M.T = Rx(omega) Ry(phi) Rz(kappa)`` (Fu et al.), angles in degrees."""
    return _xyz_matrix(math.radians(omega), math.radians(phi), math.radians(kappa))


def matrix_to_opk_deg(R: ArrayLike) -> NDArray[np.float64]:
    """Omega, phi, kappa in degrees (phi in [-90, 90], the others in (-180, 180])."""
    return _euler_xyz(R, degrees=True)


def helmert_to_matrix(rx: float, ry: float, rz: float,
                      convention: str = "position_vector") -> NDArray[np.float64]:
    """Exact rotation matrix of Helmert angles given in arc-seconds."""
    _check_convention(convention)
    angles = np.array([rx, ry, rz], dtype=float) / ARCSEC_PER_RAD
    R = _xyz_matrix(*angles)
    return R if convention == "position_vector" else R.T


def matrix_to_helmert(R: ArrayLike, convention: str = "position_vector") -> NDArray[np.float64]:
    """Helmert angles ``rx, ry, rz`` in arc-seconds, by the exact formula.

    Examples
    --------
    >>> R = helmert_to_matrix(0.1, -0.2, 0.3, "coordinate_frame")
    >>> np.round(matrix_to_helmert(R, "coordinate_frame"), 12)
    array([ 0.1, -0.2,  0.3])
    """
    _check_convention(convention)
    R = np.asarray(R, dtype=float)
    M = R if convention == "position_vector" else R.T
    return _euler_xyz(M, degrees=False) * ARCSEC_PER_RAD


def _xyz_matrix(a: float, b: float, c: float) -> NDArray[np.float64]:
    """``Rx(a) Ry(b) Rz(c)`` of the active axis rotations, angles in radians.

    Examples
    --------
    >>> np.round(_xyz_matrix(0.0, 0.0, np.pi / 2) @ [1.0, 0.0, 0.0], 12) + 0.0
    array([0., 1., 0.])
    """
    ca, sa = math.cos(a), math.sin(a)
    cb, sb = math.cos(b), math.sin(b)
    cc, sc = math.cos(c), math.sin(c)
    return np.array([[cb * cc, -cb * sc, sb],
                     [ca * sc + sa * sb * cc, ca * cc - sa * sb * sc, -sa * cb],
                     [sa * sc - ca * sb * cc, sa * cc + ca * sb * sc, ca * cb]])


def _euler_xyz(R, degrees: bool) -> NDArray[np.float64]:
    """Angles ``a, b, c`` with ``R = Rx(a) Ry(b) Rz(c)``, rebuilding ``R`` to rounding.

    ``a`` comes from the third column; ``b`` and ``c`` from ``Rx(-a) R = Ry(b) Rz(c)``,
    so even at gimbal lock (``b`` at +-90 degrees, where ``a`` and ``c`` are not
    separable) the three angles rebuild the matrix to ~1e-16. Angles are in
    (-180, 180] degrees, ``b`` in [-90, 90].

    Examples
    --------
    >>> R = opk_deg_to_matrix(10.0, 90.0 - 1e-9, -30.0)
    >>> bool(np.abs(opk_deg_to_matrix(*_euler_xyz(R, True)) - R).max() < 1e-15)
    True
    """
    (_, _, r02), (r10, r11, r12), (r20, r21, r22) = np.asarray(R, dtype=float).tolist()
    a = math.atan2(-r12, r22)
    ca, sa = math.cos(a), math.sin(a)
    # rows 1 and 2 of Rx(-a) R (as much of them as is used); row 0 is R's own
    b = math.atan2(r02, -sa * r12 + ca * r22)
    c = math.atan2(ca * r10 + sa * r20, ca * r11 + sa * r21)
    angles = np.array([a, b, c])
    angles[angles <= -np.pi] = np.pi  # the range is (-180, 180]
    return np.degrees(angles) if degrees else angles


GIMBAL_COS = 1e-6  # |cos b| below this: the outer angles are not separable


def euler_xyz_rates(R: ArrayLike) -> NDArray[np.float64] | None:
    """``d(a, b, c) / d omega`` of the angles of :func:`_euler_xyz` (radians) for a
    small rotation ``exp([omega]x) R`` (``omega`` in the fixed frame); None at gimbal
    lock, where the derivatives do not exist.

    ``R = Rx(a) Ry(b) Rz(c)`` turns by ``omega = e_x da + Rx(a) e_y db + Rx(a) Ry(b) e_z dc``
    when its angles change, so the rates are the inverse of that 3x3 map.

    Examples
    --------
    >>> R = opk_deg_to_matrix(10.0, 20.0, 30.0)
    >>> h = 1e-7
    >>> numeric = (_euler_xyz(rotvec_to_matrix([0, 0, h]) @ R, False)
    ...            - _euler_xyz(rotvec_to_matrix([0, 0, -h]) @ R, False)) / (2 * h)
    >>> bool(np.allclose(euler_xyz_rates(R)[:, 2], numeric, atol=1e-8))
    True
    """
    a, b, _ = _euler_xyz(R, degrees=False)
    ca, sa, cb, sb = math.cos(a), math.sin(a), math.cos(b), math.sin(b)
    if abs(cb) < GIMBAL_COS:
        return None
    # the inverse of [[1, 0, sb], [0, ca, -sa cb], [0, sa, ca cb]] (its determinant is cb)
    return np.array([[1.0, sa * sb / cb, -ca * sb / cb],
                     [0.0, ca, sa],
                     [0.0, -sa / cb, ca / cb]])


def rotation_angle_deg(R: ArrayLike) -> float:
    """Angle of the rotation in degrees (0..180)."""
    return matrix_to_axis_angle(R)[1]


def _check_convention(convention: str) -> None:
    if convention not in CONVENTIONS:
        raise ValueError(f"convention must be one of {CONVENTIONS}, got {convention!r}")
