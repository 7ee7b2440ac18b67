"""The user's frame of a 3D fit: the CRSs of the tables and the local frame of its residuals.

A 3D fit between geographic or geocentric CRSs runs in geocentric coordinates
(:class:`Frame` holds the PROJ steps from the measured CRS as given into them, and
from them to the reference CRS as given; :mod:`coordfit.engine.site.frames` makes
them with pyproj). Whenever the reference is geocentric, the residual vectors are
also given in the local east-north-up frame at the reference centroid
(:class:`LocalFrame`): ``dE, dN, dU``, and ``dH = hypot(dE, dN)``.

This module is numpy only; PROJ runs the steps when points are converted.

Examples
--------
>>> import numpy as np
>>> f = LocalFrame.at(np.array([[6378137.0, 0.0, 0.0]]))
>>> round(f.lat, 9), round(f.lon, 9), f.enu(np.array([[0.0, 1.0, 2.0]])).tolist()
(0.0, 0.0, [[1.0, 2.0, 0.0]])
>>> looks_geocentric(np.array([[4157870.2, 664818.7, 4775416.5]]))
True
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

if TYPE_CHECKING:
    from .points import PointSet

GRS80 = ("GRS 1980", 6378137.0, 298.257222101)
# every point of a geocentric table lies this far from the earth's centre (metres) ...
EARTH_DISTANCE_M = (6_300_000.0, 6_400_000.0)
# ... within this of the ellipsoid: a projected grid far north (its northing near the
# earth's radius) is not taken for geocentric coordinates
EARTH_HEIGHT_M = (-1_000.0, 10_000.0)


def geodetic(xyz: ArrayLike, a: float = GRS80[1], rf: float = GRS80[2]
             ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Geodetic latitude, longitude (degrees) and ellipsoidal height of geocentric points
    on the ellipsoid of semi-major axis ``a`` and inverse flattening ``rf``.

    Examples
    --------
    >>> lat, lon, h = geodetic([[0.0, 0.0, 6356752.314140356]])
    >>> round(float(lat[0]), 9), round(float(h[0]), 6)
    (90.0, 0.0)
    """
    p = np.atleast_2d(np.asarray(xyz, dtype=float))
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    f = 1.0 / rf
    e2 = f * (2.0 - f)
    r = np.hypot(x, y)
    lat = np.arctan2(z, r * (1.0 - e2))
    for _ in range(10):  # converges to below a micrometre in three or four rounds
        n = a / np.sqrt(1.0 - e2 * np.sin(lat) ** 2)
        lat = np.arctan2(z + e2 * n * np.sin(lat), r)
    n = a / np.sqrt(1.0 - e2 * np.sin(lat) ** 2)
    cos = np.cos(lat)
    h = np.where(np.abs(cos) > 1e-12, r / np.where(cos == 0, 1.0, cos) - n,
                 np.abs(z) - n * (1.0 - e2))
    return np.degrees(lat), np.degrees(np.arctan2(y, x)), h


def enu_rotation(lat: float, lon: float) -> NDArray[np.float64]:
    """The rotation (rows east, north, up) from geocentric vectors to the local frame at
    geodetic latitude ``lat`` and longitude ``lon`` (degrees).

    Examples
    --------
    >>> enu_rotation(90.0, 0.0).round(12).tolist()
    [[-0.0, 1.0, 0.0], [-1.0, -0.0, 0.0], [0.0, 0.0, 1.0]]
    """
    p, lam = np.radians(lat), np.radians(lon)
    sp, cp, sl, cl = np.sin(p), np.cos(p), np.sin(lam), np.cos(lam)
    return np.array([[-sl, cl, 0.0],
                     [-sp * cl, -sp * sl, cp],
                     [cp * cl, cp * sl, sp]])


def looks_geocentric(coords: ArrayLike, a: float = GRS80[1], rf: float = GRS80[2]) -> bool:
    """Whether every point lies 6,300 to 6,400 km from the origin and near the ellipsoid
    (-1 to +10 km): geocentric coordinates of points on the earth."""
    p = np.asarray(coords, dtype=float)
    if not len(p) or p.ndim != 2 or p.shape[1] != 3 or not np.isfinite(p).all():
        return False
    r = np.linalg.norm(p, axis=1)
    if not ((r >= EARTH_DISTANCE_M[0]) & (r <= EARTH_DISTANCE_M[1])).all():
        return False
    h = geodetic(p, a, rf)[2]
    return bool(((h >= EARTH_HEIGHT_M[0]) & (h <= EARTH_HEIGHT_M[1])).all())


@dataclass(frozen=True)
class LocalFrame:
    """The local east-north-up frame of a fit's residuals.

    Attributes
    ----------
    lat, lon : float
        Geodetic latitude and longitude (degrees) of the reference centroid.
    ellipsoid : str
        The ellipsoid they are on.
    rotation : ndarray, shape (3, 3)
        Rows east, north, up in geocentric components (:func:`enu_rotation`).
    how : str
        Why the frame is geocentric: ``reference_crs`` or ``recognised``.
    """

    lat: float
    lon: float
    ellipsoid: str
    rotation: np.ndarray
    how: str = "reference_crs"

    @classmethod
    def at(cls, reference: ArrayLike, ellipsoid: tuple = GRS80, how: str = "reference_crs"
           ) -> LocalFrame:
        """The frame at the centroid of the geocentric ``reference`` points on
        ``ellipsoid`` (name, a, 1/f)."""
        c = np.asarray(reference, dtype=float).mean(axis=0)
        lat, lon, _ = geodetic(c[None], ellipsoid[1], ellipsoid[2])
        return cls(float(lat[0]), float(lon[0]), str(ellipsoid[0]),
                   enu_rotation(float(lat[0]), float(lon[0])), how)

    def enu(self, vectors: ArrayLike) -> NDArray[np.float64]:
        """Geocentric vectors (n, 3) as east, north, up components."""
        return np.asarray(vectors, dtype=float) @ self.rotation.T

    def note(self) -> str:
        """What the result says of the frame."""
        why = ("every reference point lies 6,300-6,400 km from the origin, so the reference "
               "is taken as geocentric (set reference_crs to say so)"
               if self.how == "recognised" else "the reference is geocentric")
        return (f"{why}: the residuals are also given as dE, dN, dU in the local frame at the "
                f"reference centroid (latitude {self.lat:.6f}, longitude {self.lon:.6f} on "
                f"{self.ellipsoid}); dH = hypot(dE, dN)")

    def to_dict(self) -> dict:
        """The JSON's ``local_frame``."""
        return {"lat": self.lat, "lon": self.lon, "ellipsoid": self.ellipsoid,
                "rotation": self.rotation.tolist(), "how": self.how,
                "note": "dE, dN, dU = rotation @ (dX, dY, dZ); rows east, north, up"}


@dataclass(frozen=True)
class Frame:
    """The CRSs of a 3D fit and the PROJ steps in and out of its geocentric coordinates.

    Attributes
    ----------
    measured_crs, reference_crs : str
        The settings as given (blank: plain coordinates).
    measured_steps : tuple of str
        PROJ steps from the measured CRS as given to the fit's geocentric coordinates.
    reference_steps : tuple of str
        PROJ steps from the fit's geocentric coordinates to the reference CRS as given.
    to_reference_steps : tuple of str
        PROJ steps from the reference CRS as given to the fit's coordinates (the inverse
        of ``reference_steps``).
    measured_lat_first, reference_lat_first : bool
        Whether the measured (reference) CRS gives latitude before longitude.
    reference_ellipsoid : tuple or None
        (name, a, 1/f) of the reference CRS's datum; None without a reference CRS.
    local : LocalFrame or None
        The residuals' local frame (set with the fit's reference centroid).
    """

    measured_crs: str = ""
    reference_crs: str = ""
    measured_steps: tuple = ()
    reference_steps: tuple = ()
    to_reference_steps: tuple = ()
    measured_lat_first: bool = True
    reference_lat_first: bool = True
    reference_ellipsoid: tuple | None = None
    local: LocalFrame | None = None

    @property
    def converts(self) -> bool:
        """Whether the tables are converted (a measured or reference CRS is given)."""
        return bool(self.measured_crs or self.reference_crs)

    def pipeline(self, step: str) -> str:
        """The PROJ pipeline from the measured CRS as given through ``step`` (the fit's
        transformation) to the reference CRS as given.

        Examples
        --------
        >>> Frame("EPSG:4937", "", ("+proj=cart +ellps=GRS80",)).pipeline("+proj=helmert +x=1")
        '+proj=pipeline +step +proj=cart +ellps=GRS80 +step +proj=helmert +x=1'
        """
        steps = [*self.measured_steps, step, *self.reference_steps]
        return " ".join(["+proj=pipeline", *[f"+step {s}" for s in steps]])

    def measured_points(self, points: PointSet) -> PointSet:
        """``points`` of the measured table with columns titled lat, lon put in the
        measured CRS's axis order."""
        if not (self.measured_steps and points.lat_lon_titled and not self.measured_lat_first):
            return points
        from .site.crs import lat_lon_swapped  # PROJ's CRSs: for a fit between CRSs only

        return lat_lon_swapped(points)

    def measured_in_fit(self, coords: ArrayLike) -> NDArray[np.float64]:
        """Measured coordinates as given, in the fit's geocentric coordinates."""
        return _run(self.measured_steps, coords)

    def reference_in_fit(self, coords: ArrayLike) -> NDArray[np.float64]:
        """Reference coordinates as given, in the fit's geocentric coordinates."""
        return _run(self.to_reference_steps, coords)

    def fit_in_reference(self, coords: ArrayLike) -> NDArray[np.float64]:
        """The fit's coordinates in the reference CRS as given."""
        return _run(self.reference_steps, coords)

    def to_dict(self) -> dict:
        """The JSON's ``frame``."""
        return {"measured_crs": self.measured_crs or None,
                "reference_crs": self.reference_crs or None,
                "measured_axis_order": ("latitude, longitude, height" if self.measured_lat_first
                                        else "longitude, latitude, height")
                if self.measured_steps else None,
                "fit": "geocentric",
                "note": "the parameters act on geocentric coordinates; proj_string goes from "
                        "the measured CRS as given to the reference CRS as given"}


def _run(steps: tuple, coords: ArrayLike) -> NDArray[np.float64]:
    if not steps:
        return np.array(coords, dtype=float)
    from .site.crs import run_steps  # PROJ, through pyproj, for the CRSs' conversions

    return run_steps(steps, np.asarray(coords, dtype=float))
