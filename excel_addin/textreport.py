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

from engine.result import FitResult

from . import site_layout
from .layout import global_test_text, reliability_cells, snooping_text
from .vocabulary import label, shown_parameters, unit_of


def format_number(value, decimals: int) -> str:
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
    lines.append("residuals = reference - transformed measured; r = redundancy of the point, "
                 "test = point test (critical "
                 f"{format_number(result.point_critical, 2)})")
    width = max([6] + [len(n) for n in (*result.source_names, *result.target_names)])
    lines.append(f"{'source':<{width}} {'target':<{width}} {'dX':>10} {'dY':>10} {'dZ':>10} "
                 f"{'dS':>10} {'std.res':>8}  {'found by':<8} {'r':>5} {'test':>7}  flag")
    for k in range(result.n_common):
        dx, dy, dz = result.residuals[k]
        redundancy, statistic, _, verdict = reliability_cells(result, k)
        flag = {"outlier": "OUTLIER?", "uncontrolled": "uncontrolled"}.get(verdict, "")
        lines.append(
            f"{result.source_names[k]:<{width}} {result.target_names[k]:<{width}} "
            f"{format_number(dx, decimals):>10} {format_number(dy, decimals):>10} "
            f"{format_number(dz, decimals):>10} {format_number(result.ds[k], decimals):>10} "
            f"{format_number(float(result.standardized[k]), 2):>8}  {result.how[k]:<8} "
            f"{format_number(redundancy, 2):>5} {format_number(statistic, 2):>7}  {flag}")
    if result.unmatched_source:
        lines.append(f"unmatched measured points: {', '.join(result.unmatched_source)}")
    if result.unmatched_target:
        lines.append(f"unmatched reference points: {', '.join(result.unmatched_target)}")
    for w in result.warnings:
        lines.append(f"warning: {w}")
    return lines
