"""Transform value types for ``target = A @ source + t``.

:class:`Transform` is the general (affine) case with a 3x3 matrix ``A``.
:class:`SimilarityTransform` keeps ``A = s * R`` factored (rigid when
``s == 1``), and :class:`Helmert2DTransform` is the plane 4-parameter form
whose heights pass through. All share ``apply`` (also ``__call__``),
``inverse`` and ``compose``.

Examples
--------
>>> from coordfit.engine.rotations import axis_angle_to_matrix
>>> T = SimilarityTransform(2.0, axis_angle_to_matrix([0, 0, 1], 90), [1.0, 0.0, 0.0])
>>> np.round(T([[1.0, 0.0, 0.0]]), 12)
array([[1., 2., 0.]])
>>> np.round(T.inverse()(T([[3.0, 4.0, 5.0]])), 12)
array([[3., 4., 5.]])
"""
from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import rotations as rot

PAPER_FORM_MAX_CONDITION = 1e12  # beyond this, X_C = -C^-1 t is meaningless


class Transform:
    """General affine transform ``target = matrix @ source + translation``.

    Parameters
    ----------
    matrix : array_like, shape (3, 3)
    translation : array_like, shape (3,)

    Examples
    --------
    >>> T = Transform(np.diag([1.0, 2.0, 3.0]), [0.0, 0.0, 1.0])
    >>> T([[1.0, 1.0, 1.0]])
    array([[1., 2., 4.]])
    """

    kind = "affine"

    def __init__(self, matrix: ArrayLike, translation: ArrayLike):
        self._matrix = np.array(matrix, dtype=float).reshape(3, 3)
        self.translation = np.array(translation, dtype=float).reshape(3)

    @property
    def matrix(self) -> NDArray[np.float64]:
        """The 3x3 linear part ``A``."""
        return self._matrix

    def apply(self, points: ArrayLike) -> NDArray[np.float64]:
        """Transform an (n, 3) array (or one point) into the target system."""
        pts = np.asarray(points, dtype=float)
        return pts @ self.matrix.T + self.translation

    __call__ = apply

    def inverse(self) -> Transform:
        """The transform from target back to source."""
        Ainv = np.linalg.inv(self.matrix)
        return Transform(Ainv, -Ainv @ self.translation)

    def compose(self, first: Transform) -> Transform:
        """``self ∘ first``: apply ``first``, then ``self``."""
        return Transform(self.matrix @ first.matrix,
                         self.matrix @ first.translation + self.translation)

    def paper_form(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Fu et al.'s 12 parameters: ``X_A = C (X_B - X_C)``.

        Returns ``C`` (3x3, C1..C9 row by row) and ``X_C = -C^-1 t``. When ``C``
        is singular (a planar target, say design heights all 0) the form does
        not exist and ``X_C`` is NaN; ``target = A source + t`` still holds.
        """
        A = self.matrix
        if not np.isfinite(A).all() or np.linalg.cond(A) > PAPER_FORM_MAX_CONDITION:
            return A.copy(), np.full(3, np.nan)
        return A.copy(), -np.linalg.solve(A, self.translation)

    @property
    def has_paper_form(self) -> bool:
        """False when ``X_C`` does not exist (singular matrix)."""
        return bool(np.isfinite(self.paper_form()[1]).all())

    def __repr__(self) -> str:
        return (f"{type(self).__name__}(matrix={self.matrix.tolist()}, "
                f"translation={self.translation.tolist()})")


class SimilarityTransform(Transform):
    """``target = scale * rotation @ source + translation`` with a proper rotation.

    Parameters
    ----------
    scale : float
        Positive scale factor (1 for a rigid motion).
    rotation : array_like, shape (3, 3)
        Proper rotation matrix (orthogonal, determinant +1).
    translation : array_like, shape (3,)
    kind : str
        Model name for display: ``"similarity"``, ``"rigid"`` or ``"translation"``.
    """

    def __init__(self, scale: float, rotation: ArrayLike, translation: ArrayLike,
                 kind: str = "similarity"):
        self.scale = float(scale)
        self.rotation = np.array(rotation, dtype=float).reshape(3, 3)
        self.kind = kind
        super().__init__(self.scale * self.rotation, translation)

    @property
    def matrix(self) -> NDArray[np.float64]:
        return self.scale * self.rotation

    def inverse(self) -> SimilarityTransform:
        Rt = self.rotation.T
        return SimilarityTransform(1.0 / self.scale, Rt, -(Rt @ self.translation) / self.scale,
                                   self.kind)

    def compose(self, first: Transform) -> Transform:
        if isinstance(first, SimilarityTransform) and not isinstance(first, Helmert2DTransform):
            kind = self.kind if self.kind == first.kind else "similarity"
            return SimilarityTransform(self.scale * first.scale, self.rotation @ first.rotation,
                                       self.scale * self.rotation @ first.translation
                                       + self.translation, kind)
        return super().compose(first)

    # ------------------------------------------------------------------ views
    @property
    def ds_ppm(self) -> float:
        """Scale as parts per million: ``scale = 1 + ds_ppm * 1e-6``."""
        return (self.scale - 1.0) * 1e6

    def rodrigues(self) -> NDArray[np.float64]:
        """Rodrigues ``a, b, c`` (infinite at 180 degrees)."""
        return rot.matrix_to_rodrigues(self.rotation)

    def opk_deg(self) -> NDArray[np.float64]:
        """Omega, phi, kappa in degrees (Fu et al.: ``R = M.T``)."""
        return rot.matrix_to_opk_deg(self.rotation)

    def quaternion(self) -> NDArray[np.float64]:
        """Unit quaternion ``(w, x, y, z)``, ``w >= 0``."""
        return rot.matrix_to_quaternion(self.rotation)

    def axis_angle(self) -> tuple[NDArray[np.float64], float]:
        """Unit axis and angle in degrees."""
        return rot.matrix_to_axis_angle(self.rotation)

    def helmert(self, convention: str = "position_vector") -> dict:
        """Helmert parameters: translations, exact angles in arc-seconds, scale in ppm."""
        rx, ry, rz = rot.matrix_to_helmert(self.rotation, convention)
        tx, ty, tz = self.translation
        return {"tx": tx, "ty": ty, "tz": tz, "rx_arcsec": rx, "ry_arcsec": ry,
                "rz_arcsec": rz, "ds_ppm": self.ds_ppm, "convention": convention}

    @classmethod
    def from_helmert(cls, tx: float, ty: float, tz: float, rx_arcsec: float, ry_arcsec: float,
                     rz_arcsec: float, ds_ppm: float,
                     convention: str = "position_vector") -> SimilarityTransform:
        """Build from Helmert parameters with the exact rotation matrix.

        Examples
        --------
        >>> T = SimilarityTransform.from_helmert(0, 0, 4.5, 0, 0, 0.554, 0.219)
        >>> np.round(T([3657660.66, 255768.55, 5201382.11]), 3)
        array([3657660.774,  255778.43 , 5201387.749])
        """
        R = rot.helmert_to_matrix(rx_arcsec, ry_arcsec, rz_arcsec, convention)
        return cls(1.0 + ds_ppm * 1e-6, R, [tx, ty, tz])

    def __repr__(self) -> str:
        return (f"SimilarityTransform(scale={self.scale!r}, rotation={self.rotation.tolist()}, "
                f"translation={self.translation.tolist()}, kind={self.kind!r})")


class Helmert2DTransform(SimilarityTransform):
    """Plane 4-parameter Helmert: ``xy' = s R(angle) xy + (tx, ty)``, ``z' = z``.

    ``angle`` is counter-clockwise (X towards Y) in degrees. PROJ's 2D
    ``theta`` turns the other way: ``theta_arcsec = -angle * 3600``.

    Examples
    --------
    >>> T = Helmert2DTransform(1.0, 90.0, 10.0, 0.0)
    >>> T([[1.0, 0.0, 5.0]])
    array([[10.,  1.,  5.]])
    """

    def __init__(self, scale: float, angle_deg: float, tx: float, ty: float):
        self.angle_deg = float(angle_deg)
        self.scale = float(scale)
        self.rotation = rot.axis_angle_to_matrix([0, 0, 1], angle_deg)
        self.kind = "helmert2d"
        Transform.__init__(self, self.matrix, [tx, ty, 0.0])

    @property
    def matrix(self) -> NDArray[np.float64]:
        A = self.scale * self.rotation
        A[2, 2] = 1.0  # heights pass through unscaled
        return A

    def helmert(self, convention: str = "position_vector") -> dict:
        """The 2D Helmert parameters as PROJ's 2D ``helmert`` takes them (``+x +y +s
        +theta``, where ``+s`` is the scale factor itself): no ``tz``, ``rx``, ``ry``;
        heights pass through. ``convention`` does not apply to a plane rotation."""
        return {"tx": float(self.translation[0]), "ty": float(self.translation[1]),
                "theta_arcsec": -self.angle_deg * 3600.0, "scale": self.scale,
                "ds_ppm": self.ds_ppm,
                "convention": "helmert2d (PROJ theta = -angle, clockwise positive)"}

    def inverse(self) -> Helmert2DTransform:
        a = np.radians(-self.angle_deg)
        c, s = np.cos(a), np.sin(a)
        tx, ty = self.translation[:2]
        return Helmert2DTransform(1.0 / self.scale, -self.angle_deg,
                                  -(c * tx - s * ty) / self.scale,
                                  -(s * tx + c * ty) / self.scale)

    def compose(self, first: Transform) -> Transform:
        if isinstance(first, Helmert2DTransform):
            t = self.matrix @ first.translation + self.translation
            return Helmert2DTransform(self.scale * first.scale,
                                      self.angle_deg + first.angle_deg, t[0], t[1])
        return Transform.compose(self, first)

    def __repr__(self) -> str:
        return (f"Helmert2DTransform(scale={self.scale!r}, angle_deg={self.angle_deg!r}, "
                f"tx={self.translation[0]!r}, ty={self.translation[1]!r})")
