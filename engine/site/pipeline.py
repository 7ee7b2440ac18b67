"""The site calibration as one transformation: measured latitude, longitude, height (as
given) to the grid's easting, northing, elevation, and back.

:class:`SiteTransform` applies it step by step (PROJ for the datum change, the geoid
and the projection; the fitted plane Helmert and vertical offset and slope in numpy),
and :meth:`SiteTransform.proj_string` writes the same as one PROJ pipeline
(``axisswap``, the datum change, ``unitconvert``, ``vgridshift``, ``vertoffset``, the
projection, the 2D ``helmert``), which ``pyproj.Transformer.from_pipeline``, ``cct``
and QGIS run; the inverse runs that pipeline backwards.

Examples
--------
>>> from coordfit.engine.transform import Helmert2DTransform
>>> from coordfit.engine.site.crs import measured_crs, projection_of
>>> from coordfit.engine.site.vertical import SlopeGeometry
>>> crs = measured_crs("EPSG:4937")
>>> T = SiteTransform(crs, projection_of("local", crs, centre=(50.0, 8.0)), (), None,
...                   Helmert2DTransform(1.0, 0.0, 1000.0, 2000.0), "shift", (0.5,),
...                   SlopeGeometry(50.0, 8.0, 6378137.0, 298.257222101))
>>> np.round(T.apply([[50.0, 8.0, 100.0]])[0], 6).tolist()
[1000.0, 2000.0, 100.5]
>>> np.round(T.inverse_apply([[1000.0, 2000.0, 100.5]])[0], 9).tolist()
[50.0, 8.0, 100.0]
"""
from __future__ import annotations

import os
import re
from collections.abc import Iterable, Sequence
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InputError
from ..rotations import ARCSEC_PER_RAD
from ..transform import Helmert2DTransform
from ..units import METRES
from .crs import (
    Projection,
    c_library_output_hidden,
    check_geographic_points,
    check_geographic_range,
    check_grid_points,
    check_on_site,
    find_grid,
    geoid_step,
    grid_sha256,
    is_bare_name,
    lands_off_site,
    lat_first,
    lat_lon_swapped,
    proj_search_path,
    run_steps,
)
from .vertical import SlopeGeometry
from .views import check_views, grid_unit_step

if TYPE_CHECKING:
    from pyproj import CRS

    from ..points import PointSet

TO_RADIANS = "+proj=unitconvert +xy_in=deg +xy_out=rad"
TO_DEGREES = "+proj=unitconvert +xy_in=rad +xy_out=deg"
SWAP = "+proj=axisswap +order=2,1"


def _num(x) -> str:
    return repr(float(x) + 0.0)


class SiteTransform:
    """Measured geographic coordinates (the CRS's axis order, degrees, metres) to the grid.

    Parameters
    ----------
    crs : pyproj.CRS
        The measured CRS (3D geographic).
    projection : Projection
    datum_steps : tuple of str
        PROJ steps from the measured datum to the projection's (longitude, latitude
        in degrees), empty when they are the same.
    geoid : str or None
        Absolute path of the geoid grid (heights become ``h - N``); the pipeline names
        it by its file's name (:attr:`geoid_name`), which PROJ finds in its search path.
    geoid_sha256 : str, optional
        The grid's SHA-256 when it was fitted (:func:`~coordfit.engine.site.crs.grid_sha256`).
    area : (float, float, float), optional
        The calibration's area: latitude, longitude of the common points' centre and
        the distance of the farthest from it (metres).
    unit : {"m", "ft", "usft"}
        The grid's unit. The projection runs in metres; the adjustments, and what
        :meth:`apply` gives, are in the grid's unit; the pipeline holds their lengths in
        metres and ends with the conversion to the grid's unit.
    horizontal : Helmert2DTransform
        Projected easting, northing (in the grid's unit) to the grid.
    vertical : {"plane", "shift", "none"}
    vertical_values : sequence of float
        ``dh`` (the grid's unit) and, for ``plane``, the slopes north and east (radians).
    slopes : SlopeGeometry
        The origin and ellipsoid of the slopes.
    """

    kind = "site"

    def __init__(self, crs: CRS, projection: Projection, datum_steps: Iterable[str],
                 geoid: str | None, horizontal: Helmert2DTransform, vertical: str,
                 vertical_values: Sequence[float] | np.ndarray, slopes: SlopeGeometry, *,
                 geoid_sha256: str | None = None,
                 area: tuple[float, float, float] | None = None, unit: str = "m"):
        self.crs = crs
        self.unit = unit
        self.metres = METRES[unit]  # metres per grid unit
        self.geoid_sha256 = geoid_sha256
        self.area = area
        self.projection = projection
        self.datum_steps = tuple(datum_steps)
        self.geoid = geoid
        self.horizontal = horizontal
        self.vertical = vertical
        full = np.zeros(3)
        full[: len(vertical_values)] = vertical_values
        self.dh, self.slope_n, self.slope_e = (float(v) for v in full)
        self.slopes = slopes

    @property
    def geoid_name(self) -> str | None:
        """The geoid grid's file name, as the pipeline and the JSON hold it (never a path
        of this machine)."""
        return os.path.basename(self.geoid) if self.geoid else None

    # the parts a report shows as for the plane models
    @property
    def rotation(self) -> NDArray[np.float64]:
        return self.horizontal.rotation

    @property
    def translation(self) -> NDArray[np.float64]:
        t = np.array(self.horizontal.translation, dtype=float)
        t[2] = self.dh
        return t

    @property
    def matrix(self) -> NDArray[np.float64]:
        return self.horizontal.matrix

    @staticmethod
    def lon_lat_first(crs: CRS, coords: ArrayLike) -> NDArray[np.float64]:
        """Coordinates in ``crs``'s axis order as longitude, latitude, height."""
        c = np.array(coords, dtype=float).reshape(-1, 3)
        return c[:, [1, 0, 2]] if lat_first(crs) else c

    def geographic(self, coords: ArrayLike) -> np.ndarray:
        """Longitude, latitude (degrees) in the projection's datum and the height the
        vertical adjustment works on (``h``, or ``h - N`` with a geoid)."""
        lonlat = run_steps(self.datum_steps, self.lon_lat_first(self.crs, coords))
        if self.geoid:
            lonlat = run_steps((TO_RADIANS, geoid_step(self.geoid), TO_DEGREES), lonlat)
        return lonlat

    def projected(self, lonlat: np.ndarray) -> NDArray[np.float64]:
        """Easting, northing of longitude, latitude (degrees) by the projection, in the
        grid's unit."""
        return run_steps((TO_RADIANS, *self.projection.steps), lonlat)[:, :2] / self.metres

    def arms(self, lonlat: np.ndarray) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The slopes' lever arms north and east (the grid's unit) at longitude, latitude
        (degrees)."""
        u, v = self.slopes.arms(lonlat[:, 1], lonlat[:, 0])
        return u / self.metres, v / self.metres

    def vertical_offset(self, lonlat: np.ndarray) -> NDArray[np.float64]:
        """The offset plus slopes (the grid's unit) at longitude, latitude (degrees)."""
        u, v = self.arms(lonlat)
        return self.dh + self.slope_n * u + self.slope_e * v

    def apply(self, points: ArrayLike) -> NDArray[np.float64]:
        """Grid easting, northing, elevation of measured points (n, 3)."""
        lonlat = self.geographic(points)
        en = self.projected(lonlat)
        xy = self.horizontal.apply(np.column_stack([en, np.zeros(len(en))]))[:, :2]
        z = lonlat[:, 2] / self.metres + (self.vertical_offset(lonlat)
                                          if self.vertical != "none" else 0.0)
        return np.column_stack([xy, z])

    __call__ = apply

    def inverse_apply(self, points: ArrayLike) -> NDArray[np.float64]:
        """Measured latitude, longitude, height (the CRS's axis order) of grid points,
        by the pipeline run backwards."""
        import pyproj

        pts = np.array(points, dtype=float).reshape(-1, 3)
        # the grid by its path: it need not be in PROJ's search path where it was fitted
        tr = pyproj.Transformer.from_pipeline(self.proj_string(grid_path=True))
        x, y, z = tr.transform(pts[:, 0], pts[:, 1], pts[:, 2],
                               direction=pyproj.enums.TransformDirection.INVERSE,
                               errcheck=False)
        return np.column_stack([x, y, z])

    def inverse(self) -> StoredPipeline:
        """The grid back to the measured coordinates (the pipeline run backwards)."""
        return StoredPipeline(self.proj_string(grid_path=True), inverse=True)

    def vertoffset_step(self) -> str:
        """The ``vertoffset`` step (EPSG 1046): the offset in metres, slopes in
        arc-seconds."""
        g = self.slopes
        return (f"+proj=vertoffset +lat_0={_num(g.lat0)} +lon_0={_num(g.lon0)} "
                f"+dh={_num(self.dh * self.metres)} "
                f"+slope_lat={_num(self.slope_n * ARCSEC_PER_RAD)} "
                f"+slope_lon={_num(self.slope_e * ARCSEC_PER_RAD)} +a={_num(g.a)} "
                f"+rf={_num(g.rf)}")

    def steps(self, *, grid_path: bool = False) -> list:
        """The pipeline's steps, in order (the geoid grid by its name, or by its path
        with ``grid_path``)."""
        steps = [SWAP] if lat_first(self.crs) else []
        steps += list(self.datum_steps)
        steps.append(TO_RADIANS)
        if self.geoid:
            steps.append(geoid_step(self.geoid if grid_path else os.path.basename(self.geoid)))
        if self.vertical != "none":
            steps.append(self.vertoffset_step())
        steps += list(self.projection.steps)
        h = self.horizontal.helmert()
        # in metres: s R (E, N) + t in the grid's unit is that in metres over its metres
        steps.append(f"+proj=helmert +x={_num(h['tx'] * self.metres)} "
                     f"+y={_num(h['ty'] * self.metres)} "
                     f"+s={_num(h['scale'])} +theta={_num(h['theta_arcsec'])}")
        if self.unit != "m":
            steps.append(grid_unit_step(self.unit))
        return steps

    def proj_string(self, *, grid_path: bool = False) -> str:
        """One PROJ pipeline from the measured coordinates as given to the grid (its geoid
        grid by name, as PROJ's search path finds it; by its path with ``grid_path``)."""
        return " ".join(["+proj=pipeline",
                         *[f"+step {s}" for s in self.steps(grid_path=grid_path)]])


def pipeline_grids(text: str) -> list[str]:
    """The grid files a PROJ string names (``+grids=``, a quoted path whole).

    Examples
    --------
    >>> pipeline_grids('+proj=pipeline +step +proj=vgridshift +grids="/a b/g.gtx" +multiplier=-1')
    ['/a b/g.gtx']
    """
    return [m.group(1) if m.group(1) is not None else m.group(2)
            for m in re.finditer(r'\+grids=(?:"([^"]*)"|(\S+))', text)]


def grid_file(grid: str) -> str | None:
    """The file of a grid a pipeline names: a path as it is, a bare name where PROJ's
    search path holds it; None when there is none."""
    if is_bare_name(grid):
        return find_grid(grid)
    return grid if os.path.isfile(grid) else None


def _check_grid(text: str, sha256: str | None, table: str | None) -> None:
    """Refuse a pipeline whose geoid grid is not the file it was fitted with."""
    if not sha256:
        return
    for grid in pipeline_grids(text):
        path = grid_file(grid)
        try:
            now = grid_sha256(path) if path is not None else None
        except OSError:
            now = None
        if now is None:
            continue  # a missing grid: PROJ's own refusal names it
        if now != sha256:
            where = f" ({path})" if path != grid else ""
            raise InputError(f"the geoid grid {grid}{where} is not the one the calibration was "
                             "fitted "
                             f"with: its SHA-256 is {now[:12]}..., the parameters record "
                             f"{sha256[:12]}...; use the grid the calibration was fitted with, "
                             "or fit it again", source=table)


class StoredPipeline:
    """A site calibration read back from its JSON: the ``proj_string`` run by PROJ,
    forward (measured to grid) or inverse (grid to measured).

    Examples
    --------
    >>> T = StoredPipeline("+proj=pipeline +step +proj=helmert +x=1 +y=2 +s=1 +theta=0")
    >>> T.apply([[0.0, 0.0, 5.0]]).tolist(), T.inverse().apply([[1.0, 2.0, 5.0]]).tolist()
    ([[1.0, 2.0, 5.0]], [[0.0, 0.0, 5.0]])
    """

    kind = "site"

    def __init__(self, text: str, *, inverse: bool = False):
        import pyproj

        if not isinstance(text, str) or not text.startswith("+proj=pipeline"):
            raise InputError("the parameter file's proj_string is not a PROJ pipeline: use the "
                             "parameters as coordfit wrote them, unedited")
        try:
            with c_library_output_hidden():
                self._transformer = pyproj.Transformer.from_pipeline(text)
        except pyproj.exceptions.ProjError:
            grids = pipeline_grids(text)
            why = (f"is the geoid grid it names ({', '.join(grids)}) still there?" if grids
                   else "use the parameters as coordfit wrote them, unedited")
            raise InputError(f"PROJ cannot run the parameter file's proj_string: {why}") \
                from None
        self.text = text
        self.inverted = inverse
        self.lat_first = True
        self.area: tuple[float, float, float] | None = None

    def _off_site(self, grid: PointSet) -> bool:
        """Whether grid points taken back through the calibration land off its area:
        beyond twice its radius, and at least a kilometre, from its centre."""
        assert self.area is not None
        return lands_off_site(self.inverse().apply(grid.coords), 0 if self.lat_first else 1,
                              self.area)

    def given_points(self, points: PointSet, *, inverse: bool = False) -> PointSet:
        """``points`` as :meth:`apply` takes them: forward, latitude and longitude in the
        measured CRS's axis order (the parameter file's ``measured_axis_order``; columns
        titled lat, lon are put in it); with ``inverse``, grid points.

        Raises
        ------
        InputError
            A table titled as a grid given forward, or latitude and longitude given for
            the inverse.
        """
        if inverse:
            check_grid_points(points, None if self.area is None else self._off_site)
            return points
        check_geographic_points(points)
        if points.lat_lon_titled and not self.lat_first:
            points = lat_lon_swapped(points)
        lat_col = 0 if self.lat_first else 1
        check_geographic_range(points, lat_col, self.lat_first)
        if self.area is not None:
            check_on_site(points, lat_col, self.area)
        return points

    @classmethod
    def from_dict(cls, data: dict, *, table: str | None = None) -> StoredPipeline:
        """The pipeline of a site JSON, after checking that its ``horizontal`` and
        ``vertical`` blocks agree with it (a file edited in one place is refused).

        ``table`` names a parameter table (a CF_FIT range) whose rows were gathered
        into those blocks; its message then speaks of the table's rows.
        """

        text = data.get("proj_string")
        missing = [g for g in pipeline_grids(text) if is_bare_name(g) and grid_file(g) is None
                   ] if isinstance(text, str) else []
        if missing:
            raise InputError(f"the parameter file's geoid grid {missing[0]} is not in PROJ's "
                             f"search path ({'; '.join(proj_search_path())}): put it into one "
                             "of those folders, or set PROJ_DATA to the folder that holds it",
                             source=table)
        stored = cls(text)  # type: ignore[arg-type]  # refused there unless a pipeline string
        stored.lat_first = not str(data.get("measured_axis_order", "")).startswith("longitude")
        area = data.get("calibration_area")
        if isinstance(area, dict):
            try:
                stored.area = (float(area["lat"]), float(area["lon"]), float(area["radius_m"]))
            except (KeyError, TypeError, ValueError):
                raise InputError("the parameter file's calibration_area is not the latitude, "
                                 "longitude and radius_m a coordfit fit wrote: use the "
                                 "parameters unedited") from None
        check_views(data, stored.text, table=table)
        _check_grid(stored.text, data.get("geoid_sha256"), table)
        return stored

    def apply(self, points: ArrayLike) -> NDArray[np.float64]:
        import pyproj

        pts = np.array(points, dtype=float).reshape(-1, 3)
        direction = (pyproj.enums.TransformDirection.INVERSE if self.inverted
                     else pyproj.enums.TransformDirection.FORWARD)
        with c_library_output_hidden():
            x, y, z = self._transformer.transform(pts[:, 0], pts[:, 1], pts[:, 2],
                                                  direction=direction, errcheck=False)
        return np.column_stack([x, y, z])

    __call__ = apply

    def inverse(self) -> StoredPipeline:
        return StoredPipeline(self.text, inverse=not self.inverted)
