"""Length units of point tables, and the factors between them.

A table's unit says what its coordinates (and sigmas) are in. When the two
tables of a job are in different units, the measured coordinates are converted
to the reference unit before the fit, so every result is in the reference unit.

Examples
--------
>>> factor("mm", "m")
0.001
>>> round(factor("usft", "ft"), 9)
1.000002
>>> likely_mix_up(0.0010003)
('mm', 'm')
"""
from __future__ import annotations

from .errors import InputError

# metres per unit
METRES = {"m": 1.0, "mm": 1e-3, "um": 1e-6, "ft": 0.3048, "usft": 1200.0 / 3937.0}
UNIT_NAMES = tuple(METRES)
# the units a map grid (a site calibration's) may be in: metres, international and US
# survey feet
GRID_UNITS = ("m", "ft", "usft")
# PROJ's names of the units (unitconvert); a unit PROJ has no name for is given as its factor
PROJ_UNITS = {"m": "m", "mm": "mm", "ft": "ft", "usft": "us-ft"}
ALIASES = {"µm": "um", "μm": "um", "micron": "um", "us-ft": "usft", "us_ft": "usft",
           "survey_ft": "usft", "feet": "ft", "foot": "ft", "metre": "m", "meter": "m"}


def unit_name(unit: str | None) -> str | None:
    """The canonical name of ``unit`` (None or blank: no unit given).

    Raises
    ------
    InputError
        An unknown unit.
    """
    if unit is None or not str(unit).strip():
        return None
    text = str(unit).strip()
    text = ALIASES.get(text, ALIASES.get(text.lower(), text.lower()))
    if text not in METRES:
        raise InputError(f"unknown unit {unit!r}: choose one of {', '.join(UNIT_NAMES)}")
    return text


def factor(source_unit: str | None, target_unit: str | None) -> float:
    """What a coordinate in ``source_unit`` is multiplied by to be in ``target_unit``
    (1 when either is not given)."""
    a, b = unit_name(source_unit), unit_name(target_unit)
    if a is None or b is None or a == b:
        return 1.0
    return METRES[a] / METRES[b]


def proj_unit(unit: str) -> str:
    """The unit as PROJ's ``unitconvert`` takes it: its name, or metres per unit."""
    name = unit_name(unit)
    if name is None:
        raise InputError("a blank unit has no PROJ name: give a unit such as m or ft")
    return PROJ_UNITS.get(name, repr(METRES[name]))


MIX_UP_TOLERANCE = 0.005  # relative distance of a fitted scale from a unit ratio
# the ratios of two units far enough apart to be told from a scale, in the order searched
UNIT_RATIOS = tuple((a, b, METRES[a] / METRES[b]) for a in UNIT_NAMES for b in UNIT_NAMES
                    if a != b and abs(METRES[a] / METRES[b] - 1.0) > 1e-3)


def likely_mix_up(scale: float) -> tuple[str, str] | None:
    """The (measured, reference) unit pair whose ratio a fitted ``scale`` is near, if any:
    a measured set in mm fitted to a reference in m has a scale near 0.001."""
    if not scale or scale <= 0:
        return None
    for a, b, ratio in UNIT_RATIOS:
        if abs(scale / ratio - 1.0) < MIX_UP_TOLERANCE:
            return a, b
    return None
