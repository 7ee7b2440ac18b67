"""The CRSs of a 3D fit through pyproj: geographic or geocentric tables to the fit's
geocentric coordinates, and back.

:func:`frame_of` reads the settings ``measured_crs`` and ``reference_crs`` of a 3D
model (rigid, similarity, affine, translation): a geographic CRS (latitude,
longitude, ellipsoidal height) goes to geocentric coordinates on its own
ellipsoid (``+proj=cart``), a geocentric CRS is taken as it is. Every message
names the setting.

Examples
--------
>>> f = frame_of("EPSG:4937", "EPSG:4936")
>>> f.measured_steps[-1], f.reference_steps, f.reference_ellipsoid[0]
('+proj=cart +a=6378137.0 +rf=298.257222101', (), 'GRS 1980')
"""
from __future__ import annotations

from typing import TYPE_CHECKING

from ..errors import InputError
from ..frames import Frame
from ..points import PointSet
from .crs import (
    _known_crs,
    _num,
    c_library_output_hidden,
    check_geographic,
    check_geographic_range,
    in_axis_order,
    lat_lon_swapped,
    run_steps,
)
from .pipeline import StoredPipeline

if TYPE_CHECKING:
    from pyproj import CRS

KINDS = "a geographic CRS (latitude, longitude, ellipsoidal height: EPSG:4937, EPSG:4979) " \
        "or a geocentric one (EPSG:4936, EPSG:4978)"


def frame_crs(text: str, setting: str) -> CRS:
    """The geographic (3D) or geocentric CRS of ``setting``.

    Raises
    ------
    InputError
        PROJ does not know it, or it is neither geographic nor geocentric (a projected
        CRS: the site model calibrates onto a grid), or its axes are not in degrees and
        metres.
    """
    crs = _known_crs(text, setting, KINDS, "EPSG:4937")
    if crs.is_projected:
        raise InputError(f"setting {setting} is {text!r} ({crs.name}): a projected CRS (a "
                         "grid); a 3D model works on geographic or geocentric coordinates: "
                         "give " + KINDS + ", or use model = site to calibrate "
                         "GNSS points onto a grid", hint=(("model", "site"),))
    if not (crs.is_geographic or crs.is_geocentric) or crs.ellipsoid is None:
        raise InputError(f"setting {setting} is {text!r} ({crs.name}): it is neither "
                         f"geographic nor geocentric; give {KINDS}, or leave it blank for "
                         "plain coordinates", hint=((setting, None),))
    if crs.is_geographic and len(crs.axis_info) == 2:
        crs = crs.to_3d()
    units = [a.unit_name for a in crs.axis_info]
    want = ["degree", "degree", "metre"] if crs.is_geographic else ["metre"] * 3
    if units != want:
        raise InputError(f"setting {setting} is {text!r} ({crs.name}): its axes are in "
                         f"{', '.join(units)}, but coordfit converts degrees and metres only; "
                         f"give {KINDS}", hint=((setting, None),))
    return crs


def _ellipsoid(crs: CRS) -> tuple:
    e = crs.ellipsoid
    assert e is not None  # checked by frame_crs
    return (e.name, float(e.semi_major_metre), float(e.inverse_flattening))


def _lat_first(crs: CRS) -> bool:
    return crs.axis_info[0].direction.lower() == "north"


def _to_geocentric(crs: CRS) -> tuple:
    """PROJ steps from ``crs`` as given to geocentric coordinates on its ellipsoid."""
    if crs.is_geocentric:
        return ()
    name, a, rf = _ellipsoid(crs)
    steps = ["+proj=axisswap +order=2,1"] if _lat_first(crs) else []
    cart = f"+proj=cart +a={_num(a)} +rf={_num(rf)}" if rf else f"+proj=cart +R={_num(a)}"
    return (*steps, "+proj=unitconvert +xy_in=deg +xy_out=rad", cart)


def _inverted(steps: tuple) -> tuple:
    """The PROJ steps that undo ``steps``."""
    out = []
    for s in reversed(steps):
        if s.startswith("+proj=axisswap"):
            out.append(s)
        elif s.startswith("+proj=unitconvert"):
            out.append("+proj=unitconvert +xy_in=rad +xy_out=deg")
        else:
            out.append(f"+inv {s}")
    return tuple(out)


def frame_of(measured_crs: str = "", reference_crs: str = "") -> Frame:
    """The frame of a 3D fit from the settings ``measured_crs`` and ``reference_crs``
    (either may be blank: plain coordinates).

    Raises
    ------
    InputError
        Naming the setting (see :func:`frame_crs`), or both when PROJ cannot run the
        conversions between them.
    """
    import pyproj

    m = frame_crs(measured_crs, "measured_crs") if measured_crs else None
    r = frame_crs(reference_crs, "reference_crs") if reference_crs else None
    into = _to_geocentric(m) if m is not None else ()
    to_ref = _to_geocentric(r) if r is not None else ()
    out = _inverted(to_ref)
    text = " ".join(["+proj=pipeline", *[f"+step {s}" for s in (*into, *out)]])
    try:
        if into or out:
            with c_library_output_hidden():
                pyproj.Transformer.from_pipeline(text)
    except pyproj.exceptions.ProjError:
        raise InputError(f"PROJ cannot convert between setting measured_crs = {measured_crs!r} "
                         f"and setting reference_crs = {reference_crs!r}; give {KINDS} for "
                         "each", hint=(("measured_crs", "EPSG:4937"),
                                       ("reference_crs", "EPSG:4937"))) from None
    return Frame(measured_crs, reference_crs, into, out, to_ref,
                 measured_lat_first=m is None or not m.is_geographic or _lat_first(m),
                 reference_lat_first=r is None or not r.is_geographic or _lat_first(r),
                 reference_ellipsoid=None if r is None else _ellipsoid(r))


def table_in_fit(ps: PointSet, text: str, setting: str, steps: tuple) -> PointSet:
    """The points of a table in ``setting``'s CRS ``text``, in the fit's geocentric
    coordinates (columns titled lat, lon put in the CRS's axis order first)."""
    if not text:
        return ps
    crs = frame_crs(text, setting)
    if crs.is_geographic:
        ps = in_axis_order(ps, crs)
        check_geographic(ps, crs, setting=setting)
    elif ps.lat_lon_titled:
        raise InputError(f"the columns are titled latitude and longitude, but setting "
                         f"{setting} = {text!r} is geocentric (X, Y, Z in metres): give the "
                         "table's geographic CRS, or its geocentric coordinates",
                         source=ps.label or None, hint=((setting, None),))
    if not steps:
        return ps
    if ps.covariance is not None or (ps.weights is not None and ps.weights.ndim == 2):
        raise InputError(f"the points of setting {setting} = {text!r} carry per-axis sigmas "
                         "or covariances, which do not carry over to geocentric axes: give "
                         "one sigma per point (metres), or none", source=ps.label or None)
    return PointSet(names=ps.names, coords=run_steps(steps, ps.coords), weights=ps.weights,
                    label=ps.label, rows=ps.rows, from_sigmas=ps.from_sigmas, uses=ps.uses)


class FramePipeline(StoredPipeline):
    """A 3D fit between CRSs read back from its JSON: the ``proj_string`` run by PROJ,
    after checking that its Helmert (or affine) step is the one the parameters give.

    Examples
    --------
    >>> T = FramePipeline("+proj=pipeline +step +proj=helmert +x=1 +y=2 +z=3")
    >>> T.apply([[0.0, 0.0, 0.0]]).tolist()
    [[1.0, 2.0, 3.0]]
    """

    kind = "frame"

    def given_points(self, points: PointSet, *, inverse: bool = False) -> PointSet:
        """``points`` as :meth:`apply` takes them: columns titled lat, lon in the
        measured CRS's axis order (forward)."""
        if inverse or not self.geographic:
            return points
        if points.lat_lon_titled and not self.lat_first:
            points = lat_lon_swapped(points)
        check_geographic_range(points, 0 if self.lat_first else 1, self.lat_first)
        return points

    @classmethod
    def from_frame_dict(cls, data: dict, step: str) -> FramePipeline:
        """The pipeline of a fit's JSON with a ``frame``; ``step`` is the transformation
        its parameters give, which the pipeline must hold.

        Raises
        ------
        InputError
            The pipeline is not one PROJ runs, or does not hold ``step``.
        """
        text = data.get("proj_string")
        stored = cls(text)  # type: ignore[arg-type]  # refused there unless a pipeline string
        if f"+step {step}" not in stored.text:
            raise InputError("the parameter file's proj_string disagrees with its parameters: "
                             "use the parameters as coordfit wrote them, unedited")
        frame = data.get("frame") or {}
        order = str(frame.get("measured_axis_order") or "")
        stored.geographic = bool(order)
        stored.lat_first = not order.startswith("longitude")
        return stored

    geographic = False
