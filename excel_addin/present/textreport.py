"""Plain-text summary of a fit, as ``coordfit fit`` prints it.

Examples
--------
>>> format_number(1234.56789, 2)
'1234.57'
>>> format_number(float("nan"), 3)
'-'
"""
from __future__ import annotations

import math

from ...engine import residual_columns
from ...engine.result import FitResult
from . import site_layout
from .layout import cell_value, global_test_text, snooping_text
from .vocabulary import label, shown_parameters, unit_of


def format_number(value: float | None, decimals: int) -> str:
    """Fixed-point text, ``-`` for a missing value."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    return f"{value:.{decimals}f}"


def _decimals_for(name: str, decimals: int) -> int:
    if name in ("scale",) or name.startswith("a"):
        return 10
    if name.endswith("_deg"):
        return 8
    if name.endswith("_arcsec") or name == "ds_ppm":
        return 4
    return decimals + 2


def summary_lines(result: FitResult, *, source_label: str = "", target_label: str = "",
                  decimals: int = 4, units: str = "", angles: str | None = None) -> list[str]:
    """Lines of the human-readable report of ``result``; ``units`` labels coordinates;
    ``angles`` (``degrees``, ``arcsec``, ``auto`` or None: by size) chooses the angles."""
    lines = _summary_lines(result, source_label, target_label, decimals, units, angles)
    return [line.rstrip() for line in lines]


def residual_text(result: FitResult, decimals: int = 4, *, check: bool = False) -> list[str]:
    """The residual table as text lines (the columns the text shows; with ``check``, the
    check points' rows): numbers right-aligned, names left-aligned, widths that fit."""
    columns, rows = residual_columns.table(result, "text", check=check)
    if check:  # a check point has no statistics: their columns are left out
        keep = [i for i, c in enumerate(columns) if c.check is not None]
        columns, rows = [columns[i] for i in keep], [[r[i] for i in keep] for r in rows]
    cells = [[_text_cell(v, c, decimals) for v, c in zip(row, columns)] for row in rows]
    heads = [c.short_for(result) for c in columns]
    widths = [max([len(h)] + [len(row[i]) for row in cells])
              for i, h in enumerate(heads)]
    numeric = [c.number_format != "@" for c in columns]

    def line(values):
        return "  ".join(v.rjust(w) if right else v.ljust(w)
                        for v, w, right in zip(values, widths, numeric))
    return [line(heads)] + [line(row) for row in cells]


def _text_cell(value, column, decimals: int) -> str:
    if column.number_format == "@":
        value = cell_value(value)
        return "" if value is None else str(value)
    places = column.decimals if column.decimals is not None else decimals
    # a numeric column's cells are numbers or None (yes / no only in text columns)
    return format_number(cell_value(value), places)  # type: ignore[arg-type]


def _summary_lines(result, source_label, target_label, decimals, units, angles) -> list[str]:
    lines = []
    stats_note = ("statistics from the rigorous least-squares model at this estimate"
                  if result.method != "lsq" else "rigorous least squares")
    lines.append(f"coordfit: {result.model} model, {result.method} solver ({stats_note})")
    if source_label or target_label:
        lines.append(f"source (measured): {source_label}   target (reference): {target_label}")
    how = {"name": "name", "distance": "distance from known pairs",
           "free": "free matching (no names needed)"}.get(result.match, result.match)
    lines.append(f"{result.n_common} common points matched by {how}"
                 + (", weighted" if result.weighted else ""))
    lines.extend(result.notes)
    shown = shown_parameters(result, angles)
    if result.model in ("rigid", "similarity"):
        if any(k.endswith("_arcsec") for k in shown):
            convention = result.convention.replace("_", "-")
            lines.append(f"rotation below 1 degree: Helmert angles, {convention} "
                         "convention, exact rotation matrix")
        else:
            lines.append("omega-phi-kappa: R = Rx(omega) Ry(phi) Rz(kappa) "
                         "(Helmert angles in --json)")
    lines.append("")
    lines.append(f"{'parameter':<10} {'value':>22} {'std dev':>16}  unit")
    for name in shown:
        d = _decimals_for(name, decimals)
        lines.append(f"{label(name, short=True):<10} {format_number(result.values[name], d):>22} "
                     f"{format_number(result.std.get(name), d):>16}  {unit_of(name, units)}")
    lines.append("")
    max_ds, max_name = result.max_ds
    lines.append(f"RMS {format_number(result.rms, decimals)}   sum dS^2 "
                 f"{result.sum_sq:.6g}   sigma0 {format_number(result.sigma0, decimals)} "
                 f"({'unitless, ' if result.weighted else ''}dof {result.dof})   "
                 f"max dS {format_number(max_ds, decimals)} at {max_name}")
    axes = result.rms_axes
    lines.append(f"RMS dX {format_number(axes['x'], decimals)}   dY "
                 f"{format_number(axes['y'], decimals)}   dZ {format_number(axes['z'], decimals)}"
                 f"   dH {format_number(axes['h'], decimals)}")
    lines.append(f"global test: {global_test_text(result)}")
    lines.append(f"outliers: {int(result.outliers.sum())} flagged by {snooping_text(result)}"
                 + (f"; the test would remove {result.suspect} first" if result.suspect else ""))
    lines.extend(site_layout.text_lines(result, decimals, units))
    lines.append("")
    lines.append("residuals = reference - transformed measured; redundancy of the point, "
                 "point test against its critical value "
                 f"{format_number(result.point_critical, 2)}")
    lines += residual_text(result, decimals)
    alone_s, alone_t = result.alone
    if alone_s:
        lines.append(f"unmatched measured points: {', '.join(alone_s)}")
    if alone_t:
        lines.append(f"unmatched reference points: {', '.join(alone_t)}")
    if len(result.check):
        lines.append("")
        lines.append(f"check points (not in the fit): {len(result.check)}, RMS dS "
                     f"{format_number(result.check.rms, decimals)}")
        lines += residual_text(result, decimals, check=True)
    for w in result.warnings:
        lines.append(f"warning: {w}")
    return lines
