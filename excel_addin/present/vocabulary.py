"""One display vocabulary: how parameters are labelled, which angles are shown, and
their units, for the text table, the report's sheets and the Excel functions alike.

Examples
--------
>>> label("tx"), label("tx", short=True), unit_of("tx", "m"), unit_of("ds_ppm", "m")
('Translation X', 'tx', 'm', 'ppm')
"""
from __future__ import annotations

from typing import TYPE_CHECKING

from ...engine.result import UNITS

if TYPE_CHECKING:
    from ...engine.result import FitResult

# name -> (label on the sheets, label in the text table)
_LABELS = {
    "tx": ("Translation X", "tx"), "ty": ("Translation Y", "ty"),
    "tz": ("Translation Z", "tz"),
    "rx_arcsec": ("Rotation rx", "rx"), "ry_arcsec": ("Rotation ry", "ry"),
    "rz_arcsec": ("Rotation rz", "rz"),
    "omega_deg": ("Omega", "omega"), "phi_deg": ("Phi", "phi"), "kappa_deg": ("Kappa", "kappa"),
    "angle_deg": ("Plane rotation", "angle"),
    "scale": ("Scale", "scale"), "ds_ppm": ("Scale ds", "ds"),
    "xc": ("X_C", "X_C"), "yc": ("Y_C", "Y_C"), "zc": ("Z_C", "Z_C"),
    "dh": ("Vertical offset dh", "dh"), "slope_n_ppm": ("Slope north", "slope_n"),
    "slope_e_ppm": ("Slope east", "slope_e"), "slope_lat_arcsec": ("Slope (lat)", "slope_lat"),
    "slope_lon_arcsec": ("Slope (lon)", "slope_lon"),
}
OPK = ("omega_deg", "phi_deg", "kappa_deg")
SMALL_ROTATION_ARCSEC = 3600.0  # "auto": rotations below 1 degree in arc-seconds


def label(name: str, *, short: bool = False) -> str:
    """The label of a parameter (its name when it has none)."""
    pair = _LABELS.get(name)
    return name if pair is None else pair[1 if short else 0]


def unit_of(name: str, units: str) -> str:
    """The unit of a parameter: its own (deg, arcsec, ppm), or the coordinates' ``units``
    for lengths."""
    unit = UNITS.get(name, "")
    return units if unit == "unit" else unit


def shown_parameters(result: FitResult, angles: str | None) -> list:
    """The parameter names to show, with the rotation in one kind of angle: ``degrees``
    (omega-phi-kappa), ``arcsec`` (Helmert angles) or ``auto`` / None (arc-seconds for a
    rotation below 1 degree, as in a datum transformation, else degrees)."""
    names = list(result.values)
    helmert = [k for k in names if k.endswith("_arcsec")]
    opk = [k for k in names if k in OPK]
    if not helmert or not opk:
        return names
    if angles not in ("degrees", "arcsec"):
        small = max(abs(result.values[k]) for k in helmert) < SMALL_ROTATION_ARCSEC
        angles = "arcsec" if small else "degrees"
    hide = opk if angles == "arcsec" else helmert
    return [k for k in names if k not in hide]
