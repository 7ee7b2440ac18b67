"""The views of a stored site calibration checked against its pipeline.

A site parameter file (``coordfit fit --json``) states the calibration twice: as the
one PROJ pipeline that ``apply`` runs, and as its parts (the horizontal and vertical
blocks, the projection, the measured axis order, the parameters and the plane
Helmert). A file edited in one place has views that disagree: :func:`check_views`
refuses it, naming what disagrees, before a single point is transformed. A CF_FIT
table holds fewer views; what it holds is checked the same way.

Examples
--------
>>> steps = pipeline_steps("+proj=pipeline +step +proj=axisswap +order=2,1 "
...                        "+step +proj=helmert +x=1")
>>> steps
['+proj=axisswap +order=2,1', '+proj=helmert +x=1']
>>> step_values(steps[1])
{'x': '1'}
"""
from __future__ import annotations

import numpy as np

from ..errors import InputError
from ..rotations import ARCSEC_PER_RAD
from ..units import GRID_UNITS, METRES, PROJ_UNITS

SWAP = "+proj=axisswap +order=2,1"
TO_RADIANS = "+proj=unitconvert +xy_in=deg +xy_out=rad"
AGREE = 1e-9  # relative and absolute agreement of a stored number with its twin
# the units a site calibration's file may state: degrees (and metres of height) in,
# the grid's unit out
SITE_MEASURED_UNITS = (None, "deg")
SITE_REFERENCE_UNITS = (None, *GRID_UNITS)


def pipeline_steps(text: str) -> list[str]:
    """The steps of a ``+proj=pipeline`` string, each as written."""
    return [s.strip() for s in text.split(" +step ")[1:]]


def step_values(step: str) -> dict[str, str]:
    """The ``+key=value`` parameters of one step (a quoted value whole)."""
    values: dict[str, str] = {}
    for token in step.split()[1:]:
        if "=" in token:
            key, value = token.lstrip("+").split("=", 1)
            values[key] = value
    return values


def grid_unit_step(unit: str) -> str:
    """A pipeline's last step for a grid in feet: metres to the grid's unit.

    Examples
    --------
    >>> grid_unit_step("usft")
    '+proj=unitconvert +xy_in=m +xy_out=us-ft +z_in=m +z_out=us-ft'
    """
    name = PROJ_UNITS[unit]
    return f"+proj=unitconvert +xy_in=m +xy_out={name} +z_in=m +z_out={name}"


def grid_unit_of(steps: list[str]) -> tuple[list[str], str]:
    """A calibration's steps without the final conversion to a grid in feet, and the
    grid's unit (``m`` without one).

    Examples
    --------
    >>> grid_unit_of(["+proj=helmert +x=1", grid_unit_step("ft")])
    (['+proj=helmert +x=1'], 'ft')
    """
    for unit in GRID_UNITS[1:]:  # the feet
        if steps[-1:] == [grid_unit_step(unit)]:
            return steps[:-1], unit
    return steps, "m"


def _agree(got, want) -> bool:
    try:
        return bool(np.isclose(float(got), float(want), rtol=AGREE, atol=AGREE))
    except (TypeError, ValueError):
        return False


class _Refusal:
    """Builds the messages: a file's or a table's words."""

    def __init__(self, table: str | None):
        self.table = table

    def pipeline(self, what: str) -> InputError:
        if self.table is not None:
            return InputError("the parameter table's proj_string disagrees with its tx, ty, "
                              "scale, angle_deg, dh and slope rows: use the table a coordfit "
                              "fit returned, unedited", source=self.table)
        return InputError(f"the parameter file's proj_string disagrees with its {what}: use "
                          "the parameters a coordfit fit wrote, unedited")

    def view(self, block: str, key: str) -> InputError:
        return InputError(f"the parameter file's {block} block disagrees with its horizontal "
                          f"/ vertical blocks ({key}): the file was edited in one place; use "
                          "the parameters a coordfit fit wrote, unedited")


def check_views(data: dict, text: str, *, table: str | None = None) -> None:
    """Refuse a site calibration whose views disagree with its pipeline ``text``.

    ``table`` names a CF_FIT range whose rows were gathered into ``data`` (its
    ``horizontal`` and ``vertical`` blocks, and the vertical mode when it has the row);
    a file (``table`` None) must hold every view.

    Raises
    ------
    InputError
        Naming what disagrees.
    """
    refuse = _Refusal(table)
    steps, unit = grid_unit_of(pipeline_steps(text))
    reference = (data.get("units") or {}).get("reference") if isinstance(
        data.get("units"), dict) else None
    if reference in SITE_REFERENCE_UNITS[1:] and reference != unit:  # others: _check_units
        raise refuse.pipeline(f"units (a grid in {reference}; the pipeline ends in {unit})")
    h, v = data.get("horizontal") or {}, data.get("vertical") or {}
    _check_numbers(steps, h, v, refuse, METRES[unit])
    _check_order(steps, data, v, refuse)
    if table is None:
        _check_blocks(data, h, v, refuse)
        _check_units(data)


def _named(steps: list[str], proj: str) -> list[str]:
    return [s for s in steps if s.split()[0] == f"+proj={proj}"]


def _theta_arcsec(rotation_deg) -> float | None:
    """PROJ's helmert theta (arc-seconds, clockwise) of the block's counter-clockwise
    degrees; None (which agrees with no step) for anything but a number, such as a
    rotation an editor wrote as text."""
    if isinstance(rotation_deg, (int, float)) and not isinstance(rotation_deg, bool):
        return -3600.0 * rotation_deg
    return None


def _check_numbers(steps, h: dict, v: dict, refuse: _Refusal, metres: float = 1.0) -> None:
    """The helmert and vertoffset steps' numbers against the horizontal and vertical
    blocks (whose lengths are in the grid's unit, ``metres`` per unit; the steps' in
    metres)."""
    helmert = step_values((_named(steps, "helmert") or [""])[-1])
    want = [(helmert.get("x"), _times(h.get("tx"), metres)),
            (helmert.get("y"), _times(h.get("ty"), metres)),
            (helmert.get("s"), h.get("scale")),
            (helmert.get("theta"), _theta_arcsec(h.get("rotation_deg")))]
    offsets = _named(steps, "vertoffset")
    if offsets:
        offset = step_values(offsets[0])
        want += [(offset.get("dh"), _times(v.get("dh"), metres)),
                 (offset.get("slope_lat"), v.get("slope_lat_arcsec")),
                 (offset.get("slope_lon"), v.get("slope_lon_arcsec"))]
        for key, name in (("lat_0", "origin_lat"), ("lon_0", "origin_lon")):
            if name in v:  # a table has no origin rows
                want.append((offset.get(key), v.get(name)))
    for got, expected in want:
        if not _agree(got, expected):
            raise refuse.pipeline("horizontal / vertical blocks")


def _times(value, metres: float):
    """A block's length in metres; anything but a number as it is (it agrees with no
    step)."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return value * metres
    return value


def _check_order(steps, data: dict, v: dict, refuse: _Refusal) -> None:
    """The steps a calibration has, in their order: the axis swap (for a CRS that holds
    latitude first), the datum change, the geoid, the vertical offset, the projection
    and the plane Helmert last."""
    if TO_RADIANS not in steps or not steps or not steps[-1].startswith("+proj=helmert"):
        raise refuse.pipeline("steps (a step is missing, or one was added after the plane "
                              "Helmert)")
    order = data.get("measured_axis_order")
    if order is not None and (steps[0] == SWAP) != str(order).startswith("latitude"):
        raise refuse.pipeline(f"measured_axis_order ({order}: the axis swap)")
    after = steps[steps.index(TO_RADIANS) + 1:-1]
    if after[:1] and after[0].startswith("+proj=vgridshift"):
        geoid, after = True, after[1:]
    else:
        geoid = False
    if "geoid" in data and geoid != bool(data.get("geoid")):
        raise refuse.pipeline("geoid")
    mode = v.get("mode")
    offset = bool(after[:1]) and after[0].startswith("+proj=vertoffset")
    if offset:
        after = after[1:]
    if mode is not None:
        if offset != (mode != "none"):
            raise refuse.pipeline(f"vertical mode ({mode})")
        if mode == "shift" and not all(_agree(step_values(s).get(k), 0.0)
                                        for s in _named(steps, "vertoffset")
                                        for k in ("slope_lat", "slope_lon")):
            raise refuse.pipeline("vertical mode (shift: no slopes)")
    projection = data.get("projection")
    if projection is not None:
        want = [s for s in pipeline_steps(str(projection)) if s != TO_RADIANS]
        if after != want:
            raise refuse.pipeline("projection")


def _check_blocks(data: dict, h: dict, v: dict, refuse: _Refusal) -> None:
    """The other views of a file: the parameters and helmert2d blocks, and the derived
    numbers of the horizontal and vertical blocks."""
    for key, kind in (("projection", str), ("measured_axis_order", str),
                      ("parameters", dict), ("helmert2d", dict)):
        if not isinstance(data.get(key), kind):
            raise InputError(f"the parameter file lacks its {key}: use the parameters a coordfit "
                             "fit wrote, unedited")
    twins = {"tx": h.get("tx"), "ty": h.get("ty"), "scale": h.get("scale"),
             "angle_deg": h.get("rotation_deg")}
    for block in ("parameters", "helmert2d"):
        stored = data[block]
        for key, want in twins.items():
            if key in stored and not _agree(stored[key], want):
                raise refuse.view(block, key)
    params = data["parameters"]
    vertical = {"dh": v.get("dh"), "slope_lat_arcsec": v.get("slope_lat_arcsec"),
                "slope_lon_arcsec": v.get("slope_lon_arcsec"),
                "slope_n_ppm": v.get("slope_n_ppm"), "slope_e_ppm": v.get("slope_e_ppm")}
    for key, want in vertical.items():
        if key in params and not _agree(params[key], want):
            raise refuse.view("parameters", key)
    if "ds_ppm" in params and not _agree(params["ds_ppm"], h.get("ds_ppm")):
        raise refuse.view("parameters", "ds_ppm")
    derived = [("horizontal", "ds_ppm", h.get("ds_ppm"),
                None if h.get("scale") is None else (float(h["scale"]) - 1.0) * 1e6)]
    for name, arcsec in (("slope_n_ppm", "slope_lat_arcsec"), ("slope_e_ppm", "slope_lon_arcsec")):
        if name in v:
            derived.append(("vertical", name, v.get(name), None if v.get(arcsec) is None
                            else float(v[arcsec]) / ARCSEC_PER_RAD * 1e6))
    theta = data["helmert2d"].get("proj_theta_arcsec")
    if theta is not None:
        derived.append(("helmert2d", "proj_theta_arcsec", theta,
                        _theta_arcsec(h.get("rotation_deg"))))
    for block, key, got, want in derived:
        # a derived number keeps 1e-9 of its source's digits
        if want is None or not _near(got, want):
            raise refuse.view(block, key)


def _near(got: object, want: float) -> bool:
    try:
        return bool(np.isclose(float(got), want, rtol=1e-7, atol=1e-6))  # type: ignore[arg-type]  # a wrong type is refused below
    except (TypeError, ValueError):
        return False


def _check_units(data: dict) -> None:
    units = data.get("units")
    if units is None:
        return
    if not isinstance(units, dict) or units.get("measured") not in SITE_MEASURED_UNITS \
            or units.get("reference") not in SITE_REFERENCE_UNITS:
        raise InputError(f"the parameter file's units ({units!r}) are not a site "
                         "calibration's: latitude and longitude in degrees, heights in "
                         "metres, the grid in its own unit; use the parameters a coordfit fit "
                         "wrote, unedited")
