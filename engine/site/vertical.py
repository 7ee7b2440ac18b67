"""The vertical adjustment of a site calibration: EPSG method 1046, "Vertical Offset and
Slope", which PROJ runs as ``+proj=vertoffset``.

``H_grid = H + dh + I_phi * rho0 * (phi - phi0) + I_lam * nu0 * (lam - lam0) * cos(phi)``

with ``rho0``, ``nu0`` the meridian and prime-vertical radii of curvature at the
origin ``phi0`` and the slopes ``I_phi``, ``I_lam`` in radians (metres per metre:
``slope_n_ppm = 1e6 I_phi``; PROJ takes them in arc-seconds). ``plane`` estimates
``dh`` and both slopes (dof n - 3), ``shift`` only ``dh`` (dof n - 1). The model is
linear, so the adjustment's statistics (:func:`coordfit.engine.stats.adjust`) are exact.

Examples
--------
>>> import numpy as np
>>> lat = np.array([50.0, 50.01, 50.0, 50.01]); lon = np.array([8.0, 8.0, 8.02, 8.02])
>>> g = SlopeGeometry.about(lat, lon, 6378137.0, 298.257222101)
>>> u, v = g.arms(lat, lon)
>>> np.round(u, 1).tolist()[:2]
[-556.1, 556.1]
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import GeometryError
from ..geometry import spread_singular_values
from ..rotations import ARCSEC_PER_RAD
from ..solvers.normal import PointDerivatives, Rows
from .crs import site_centre, wrapped

MODES = ("plane", "shift", "none")
# Points whose spread across their main line in plan is below this share of its length
# are taken as on one line: the cross slope would rest on centimetres over kilometres
# (and on the difference between the slopes' lever arms and the grid), so the plane
# is refused. Below the second share it is kept with a warning.
PLANE_LINE_RATIO = 1e-3
PLANE_WEAK_RATIO = 1e-2
# elevations over heights that betray a unit mix-up (height_unit_mix_up)
UNIT_MIX_UPS = {"metres to feet": 1.0 / 0.3048, "metres to US survey feet": 3937.0 / 1200.0,
                "feet to metres": 0.3048, "US survey feet to metres": 1200.0 / 3937.0}
PARAMETERS = {"plane": ("dh", "slope_n", "slope_e"), "shift": ("dh",), "none": ()}


@dataclass(frozen=True)
class SlopeGeometry:
    """The origin of the slopes and the radii of curvature there."""

    lat0: float
    lon0: float
    a: float
    rf: float

    @classmethod
    def about(cls, lat: np.ndarray, lon: np.ndarray, a: float, rf: float,
              weights: ArrayLike | None = None) -> SlopeGeometry:
        """The geometry with its origin at the (weighted) centre of the points."""
        return cls(*site_centre(lat, lon, weights), float(a), float(rf))

    @property
    def radii(self) -> tuple[float, float]:
        """``rho0`` (meridian) and ``nu0`` (prime vertical) at the origin, metres."""
        f = 1.0 / self.rf if self.rf else 0.0
        e2 = f * (2.0 - f)
        s = np.sin(np.radians(self.lat0))
        w = 1.0 - e2 * s * s
        return self.a * (1.0 - e2) / w ** 1.5, self.a / np.sqrt(w)

    def arms(self, lat: ArrayLike, lon: ArrayLike
             ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The slopes' lever arms north ``rho0 (phi - phi0)`` and east
        ``nu0 (lam - lam0) cos(phi)``, metres."""
        rho, nu = self.radii
        lat = np.asarray(lat, dtype=float)
        dlon = wrapped(np.asarray(lon, dtype=float) - self.lon0)
        return (rho * np.radians(lat - self.lat0),
                nu * np.radians(dlon) * np.cos(np.radians(lat)))


class VerticalParametrization(PointDerivatives):
    """The linear model ``z = H + A x`` for :func:`coordfit.engine.stats.adjust`: one observation
    per point (dims 1), the design affine in the lever arms ``pc = (u, v, 0)``.

    Parameters
    ----------
    arms : (ndarray, ndarray)
        North and east lever arms of each point (:meth:`SlopeGeometry.arms`).
    misclosure : ndarray
        ``z_grid - H`` per point.
    mode : {"plane", "shift"}
    theta0 : ndarray
        The estimate the residuals are taken at (``theta = 0`` reproduces it).
    """

    dims = 1

    def __init__(self, arms: tuple[np.ndarray, np.ndarray], misclosure: ArrayLike, mode: str,
                 theta0: ArrayLike):
        u, v = arms
        self.pc = np.column_stack([u, v, np.zeros(len(u))])
        self.mu_p = np.zeros(3)
        self.misclosure = np.asarray(misclosure, dtype=float)
        self.mode = mode
        self.internal_names = list(PARAMETERS[mode])
        self.theta0 = np.asarray(theta0, dtype=float)
        self.extent = 1.0

    @property
    def n_params(self) -> int:  # type: ignore[override]  # read-only: follows the mode
        return len(self.internal_names)

    def design(self, pc: np.ndarray) -> NDArray[np.float64]:
        """Rows ``[1, u, v]`` (plane) or ``[1]`` (shift) of the points ``pc``."""
        ones = np.ones((len(pc), 1))
        return np.hstack([ones, pc[:, :2]]) if self.mode == "plane" else ones

    def residuals(self, theta: np.ndarray, rows: Rows = slice(None)) -> NDArray[np.float64]:
        A = self.design(self.pc[rows])
        return (self.misclosure[rows] - A @ (self.theta0 + theta))[:, None]

    def jacobian(self, theta: np.ndarray, rows: Rows = slice(None)) -> NDArray[np.float64]:
        return self.jacobian_at(theta, self.pc[rows])

    def jacobian_at(self, theta: np.ndarray, pc: np.ndarray) -> NDArray[np.float64]:
        return -self.design(np.asarray(pc, dtype=float))[:, None, :]

    def transform(self, theta: np.ndarray) -> NDArray[np.float64]:
        return self.theta0 + theta


def plane_geometry(arms: tuple[np.ndarray, np.ndarray], weights: ArrayLike | None
                   ) -> str | None:
    """Check that the points span the inclined plane in plan: refuse points on one
    line (one meridian, one parallel, or any line), and warn when they are nearly so,
    as :func:`coordfit.engine.geometry.check_geometry` does for the 3D models.

    Returns
    -------
    str or None
        The warning for a thin set of points.

    Raises
    ------
    GeometryError
        The slope across the line is undetermined.

    Examples
    --------
    >>> u = np.array([-500.0, 0.0, 500.0, 200.0]); v = np.array([-1.0, 0.0, 1.0, 0.4])
    >>> plane_geometry((u, v), None)
    Traceback (most recent call last):
    ...
    coordfit.engine.errors.GeometryError: setting vertical is plane, but the 4 common points ...
    """
    pc = np.column_stack(arms)
    w = None if weights is None else np.asarray(weights, dtype=float)
    centred = pc - np.average(pc, axis=0, weights=w)
    sv = spread_singular_values(centred, w)
    # the extents along the points' main direction and across it, metres
    direction = np.linalg.svd(centred, full_matrices=False)[2]
    along, across = (float(e) for e in np.ptp(centred @ direction.T, axis=0))
    extent = f"{round(across, 4) + 0.0:.3g} m across it, {along:,.0f} m along it"
    if sv[1] <= PLANE_LINE_RATIO * sv[0]:
        raise GeometryError(
            f"setting vertical is plane, but the {len(pc)} common points lie on or near one "
            f"line in plan ({extent}), so the inclined plane's slope across that line is not "
            "determined; add points off "
            "the line, or use vertical = shift", hint=(("vertical", "shift"),))
    if sv[1] < PLANE_WEAK_RATIO * sv[0]:
        return (f"weak geometry: the common points lie nearly on one line in plan "
                f"({extent}), so the inclined plane's "
                "slope across that line is poorly determined; add points off the line, or use "
                "vertical = shift")
    return None


def height_unit_mix_up(arms: tuple[np.ndarray, np.ndarray], heights: ArrayLike,
                       z_grid: ArrayLike, mode: str) -> str | None:
    """A warning when the grid's elevations follow the heights times a foot/metre factor
    far better than the heights themselves (elevations in feet beside heights in
    metres, or the other way round), else None.

    The model is refitted with the heights times a free factor ``k``; the warning
    needs ``k`` within 1 % of a unit ratio and residuals at least ten times smaller
    than the plain fit's.

    Examples
    --------
    >>> u = np.array([0.0, 500.0, 0.0, 500.0, 250.0]); v = np.array([0.0, 0.0, 500.0, 500.0, 250.0])
    >>> h = np.array([100.0, 120.0, 95.0, 130.0, 110.0])
    >>> height_unit_mix_up((u, v), h, h / 0.3048 + 5.0, "plane")[:66]
    "the grid's elevations follow the heights times 3.28084 (metres to "
    """
    h = np.asarray(heights, dtype=float)
    z = np.asarray(z_grid, dtype=float)
    param = VerticalParametrization(arms, z - h, mode, np.zeros(len(PARAMETERS[mode])))
    A = param.design(param.pc)
    if len(h) < A.shape[1] + 2 or np.ptp(h) <= 0:
        return None
    plain = param.misclosure - A @ np.linalg.lstsq(A, param.misclosure, rcond=None)[0]
    B = np.column_stack([h, A])
    theta = np.linalg.lstsq(B, z, rcond=None)[0]
    scaled = z - B @ theta
    k = float(theta[0])
    rms_plain, rms_scaled = (float(np.sqrt(np.mean(r * r))) for r in (plain, scaled))
    what, ratio = min(UNIT_MIX_UPS.items(), key=lambda item: abs(np.log(abs(k) / item[1]))
                      if k else np.inf)
    if abs(k - ratio) > 0.01 * ratio or rms_plain <= 10.0 * rms_scaled:
        return None
    return (f"the grid's elevations follow the heights times {k:.6g} ({what}) with RMS dV "
            f"{rms_scaled:.3g}, against {rms_plain:.3g} without that factor: give the heights "
            "and the elevations in one unit")


def solve(arms: tuple[np.ndarray, np.ndarray], misclosure: ArrayLike,
          weights: ArrayLike | None, mode: str) -> np.ndarray:
    """The weighted least-squares offset (and slopes) of ``misclosure``."""
    param = VerticalParametrization(arms, misclosure, mode, np.zeros(len(PARAMETERS[mode])))
    A = param.design(param.pc)
    w = np.ones(len(A)) if weights is None else np.asarray(weights, dtype=float)
    sw = np.sqrt(w)
    theta, *_ = np.linalg.lstsq(A * sw[:, None], param.misclosure * sw, rcond=None)
    return theta


def reported(theta: np.ndarray, cov: np.ndarray | None, mode: str
             ) -> tuple[dict, dict, np.ndarray]:
    """The reported values (``dh``, slopes in arc-seconds and ppm), their standard
    deviations, and the covariance of ``(dh, slope_n_ppm, slope_e_ppm)``."""
    full = np.zeros(3)
    full[: len(theta)] = theta
    C = np.full((3, 3), np.nan) if cov is None else np.zeros((3, 3))
    if cov is not None:
        C[: len(theta), : len(theta)] = cov
    values = {"dh": float(full[0]),
              "slope_lat_arcsec": float(full[1] * ARCSEC_PER_RAD),
              "slope_lon_arcsec": float(full[2] * ARCSEC_PER_RAD),
              "slope_n_ppm": float(full[1] * 1e6), "slope_e_ppm": float(full[2] * 1e6)}
    variance = np.diag(C)
    # a variance that rounding made negative is unknown, never a standard deviation of 0
    sd = np.sqrt(np.where(variance >= 0.0, variance, np.nan))
    estimated = len(theta)
    std = {"dh": float(sd[0])} if estimated else {}
    if estimated == 3:
        std.update(slope_lat_arcsec=float(sd[1] * ARCSEC_PER_RAD),
                   slope_lon_arcsec=float(sd[2] * ARCSEC_PER_RAD),
                   slope_n_ppm=float(sd[1] * 1e6), slope_e_ppm=float(sd[2] * 1e6))
    scale = np.diag([1.0, 1e6, 1e6])
    return values, std, scale @ C @ scale
