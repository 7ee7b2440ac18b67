"""The report's sheets as plain data: cell values, formats, highlights and charts.

Both writers use it: the openpyxl report workbook (:mod:`coordfit.excel_addin.files.report`)
and, in Excel, the live run script. Nothing here imports a spreadsheet
library.

Examples
--------
>>> from coordfit import engine
>>> from coordfit.excel_addin.present.layout import report_layout
>>> a = engine.PointSet.from_array([[0, 0, 0], [10, 0, 0], [0, 10, 0], [0, 0, 10]], "abcd")
>>> r = engine.fit(a, a, model="rigid")
>>> [s.title for s in report_layout(r, a, settings={"units": "m"})]
['Summary', 'Residuals', 'Charts', 'Transformed', 'Matching']
"""
from __future__ import annotations

import datetime
import os
from typing import cast

import numpy as np

from ...engine import residual_columns
from ...engine.points import PointSet
from ...engine.result import FitResult
from ...engine.result import finite_or_none as clean
from .. import settings as schema
from ..verdicts import JobVerdict, hv_verdict, job_verdict, tolerance_verdict
from . import site_layout
from .chart_layout import charts_sheet
from .frame_layout import frame_rows
from .sheet import SheetLayout, number_format
from .vocabulary import label, shown_parameters, unit_of


def report_layout(result: FitResult, measured_all: PointSet, *, settings: dict,
                  input_name: str = "",
                  raw_tables: dict | None = None, now: datetime.datetime | None = None
                  ) -> list:
    """The report sheets for ``result``.

    Parameters
    ----------
    result : FitResult
    measured_all : PointSet
        Every measured point, common or not: all go to the Transformed sheet.
    settings : dict
        The workbook settings (units, tolerance, angles, ...).
    input_name : str
        Shown on the Summary sheet.
    raw_tables : dict, optional
        Table name -> rows, copied to ``NAME (input)`` sheets.

    What the readers noted (a Total row, rows below a table) is in ``result.notes``,
    as every front end shows it.
    """
    units = settings.get("units") or ""
    fmt = number_format(settings.get("decimals"))
    sheets = [_summary(result, settings, input_name, units, now),
              _residuals(result, settings, units, fmt),
              charts_sheet(result, settings),
              _transformed(result, measured_all, fmt),
              _matching(result)]
    if units:  # every sheet states the unit of its coordinates and residuals
        for sheet in sheets[1:]:
            if sheet.title != "Charts":  # its axis titles carry the unit
                _state_unit(sheet, units)
    site_layout.adapt(sheets, result, settings)
    # the client's copy on paper: the job, its results and charts; the data sheets
    # (every transformed point, the input tables) stay in the workbook
    sheets[3].printed = False
    sheets[4].printed = _matching_worth_printing(result)
    header = page_header(settings, input_name, now)
    for name, rows in (raw_tables or {}).items():
        sheets.append(SheetLayout(f"{name} (input)", [list(r) for r in rows], header_rows=(1,),
                                  widths={1: 14, 2: 16, 3: 16, 4: 16}, freeze="A2",
                                  printed=False))
    for sheet in sheets:
        sheet.page_header = header
    return sheets


# the job header: the settings every printed page and the Summary name, with their titles
JOB_FIELDS = (("project", "Project"), ("operator", "Operator"), ("instrument", "Instrument"),
              ("survey_date", "Survey date"))


def page_header(settings: dict, input_name: str, now: datetime.datetime | None = None
                ) -> tuple[str, str, str]:
    """What every printed page carries at the top: the job (project, operator,
    instrument, survey date), the input file, and the date of the report."""
    now = now or datetime.datetime.now().replace(microsecond=0)
    job = " / ".join(str(settings[k]) for k, _ in JOB_FIELDS if settings.get(k))
    return (job or "coordfit report", input_name, f"report {now.date().isoformat()}")


def _matching_worth_printing(result: FitResult) -> bool:
    """The Matching sheet says more than the Residuals sheet when pairs were found other
    than by name, or points were left without a partner (check points have their own
    section)."""
    alone_s, alone_t = result.alone
    return bool(alone_s or alone_t or any(h != "name" for h in result.how))


def _state_unit(sheet: SheetLayout, units: str) -> None:
    """``Unit: mm`` one column right of the sheet's header row (its table)."""
    header = sheet.rows[0]
    used = max((i for i, v in enumerate(header) if v is not None), default=-1)
    col = used + 2
    if col >= len(header):
        header.extend([None] * (col + 1 - len(header)))
    header[col] = f"Unit: {units}"


def centroid_rows(result: FitResult, units: str) -> list:
    """The translation about the measured centroid (Molodensky-Badekas) with its std devs."""
    mb = result.centroid
    if not mb:
        return []
    return [[f"Translation {axis.upper()} about centroid", clean(mb["values"][f"t{axis}"]),
             clean(mb["std"][f"t{axis}"]), units] for axis in "xyz"]


def snooping_text(result: FitResult) -> str:
    """How the outlier flags were decided."""
    if result.outlier_threshold is not None:
        return f"standardized residual > {result.outlier_threshold:g}"
    test = "Baarda w-test" if result.w_kind == "w" else "Pope tau-test"
    return (f"data snooping ({test}, point test), alpha0 {result.alpha0:g}, "
            f"beta0 {result.beta0:g}")


def outliers_mode_text(result: FitResult, settings: dict) -> str:
    """Which ``outliers`` mode the job ran in, and what it did."""
    if settings.get("outliers") != "exclude":
        return "flag: flagged points stay in the fit and fail the verdict"
    if not result.excluded:
        return "exclude: no point was flagged, nothing left out"
    return (f"exclude: left out of the fit and reported as check points: "
            f"{', '.join(result.excluded)}")


def final_round_rows(result: FitResult) -> list:
    """The final round of data snooping (its sigma0 and dof) when there was more than one."""
    s = result.snooping or {}
    final = s.get("final_round")
    if not final or s.get("rounds", 1) <= 1:
        return []
    return [["sigma0 (final snooping round)", clean(final["sigma0"]),
             f"round {final['round']}, dof {final['dof']}"]]


def global_test_text(result: FitResult) -> str:
    """The global model test in one line."""
    g = result.global_test
    if g is None:
        return "not made: no a-priori sigma0 (give sigmas or sigma0)"
    verdict = "passed" if g["passed"] else "FAILED"
    return (f"{verdict}: vTPv / sigma0^2 = {g['statistic']:.3f}, dof {g['dof']}, bounds "
            f"{g['lower']:.3f} .. {g['upper']:.3f} (alpha {g['alpha']:g})")


PASS_FILL, FAIL_FILL, NOTE_FILL = "C6EFCE", "FFC7CE", "FFF2CC"
PARAMETER_HEADER = ["Parameter", "Value", "Std dev", "Unit"]


def correlation_rows(result: FitResult, angles: str | None = None) -> tuple[list, dict]:
    """The parameters' correlation matrix as a small table (as JAG3D reports it): a
    header of the shown parameters, a row each; and its shading by (row offset,
    column): the stronger the correlation, the deeper the red. A view that repeats a
    parameter (scale beside ds_ppm) is left out."""
    names = list(result.covariance[0])
    matrix = result.correlation()
    if matrix is None or len(names) < 2:
        return [], {}
    shown = [k for k in shown_parameters(result, angles) if k in names]
    if "ds_ppm" in shown and "scale" in shown:
        shown.remove("scale")
    at = [names.index(k) for k in shown]
    rows: list[list] = [["Correlations", *[label(k) for k in shown]]]
    fills = {}
    for i, k in enumerate(shown):
        row: list = [f"r {label(k)}"]
        for j in range(len(shown)):
            r = 1.0 if i == j else float(matrix[at[i], at[j]])
            row.append(clean(r))
            fills[(i + 1, j + 2)] = (DIAGONAL_FILL if i == j
                                     else correlation_fill(r if np.isfinite(r) else 0.0))
        rows.append(row)
    return rows, fills


DIAGONAL_FILL = "D9D9D9"


def correlation_fill(r: float) -> str:
    """White for no correlation to red (F8696B) for |r| = 1, as RRGGBB.

    Examples
    --------
    >>> correlation_fill(0.0), correlation_fill(-1.0), correlation_fill(0.5)
    ('FFFFFF', 'F8696B', 'FCB4B5')
    """
    t = min(abs(r), 1.0)
    red = (0xF8, 0x69, 0x6B)
    return "".join(f"{round(255 + (c - 255) * t):02X}" for c in red)


def verdict_rows(verdict: JobVerdict) -> tuple[list, dict]:
    """The Summary's first lines: the verdict and its reasons' kinds, a line per reason
    and per note; and their fills (green for PASS, red for FAIL and its reasons,
    yellow for notes), by (row offset, column)."""
    colour = FAIL_FILL if verdict.reasons else PASS_FILL
    rows = [["Verdict", verdict.overall, verdict.reason_text or None]]
    fills = {(0, 1): colour, (0, 2): colour}
    for r in verdict.reasons:
        fills[(len(rows), 2)] = FAIL_FILL
        rows.append([f"Reason: {r.kind}", r.detail])
    for note in verdict.notes:
        fills[(len(rows), 2)] = NOTE_FILL
        rows.append(["Verdict note", note])
    return rows, fills


def _summary(result, settings, input_name, units, now) -> SheetLayout:
    now = now or datetime.datetime.now().replace(microsecond=0)
    tol = settings.get("tolerance")
    verdict = job_verdict(result, settings)
    top, top_fills = verdict_rows(verdict)
    fills = {(2 + r, c): colour for (r, c), colour in top_fills.items()}
    cell_formats: dict = {}
    rows = [["coordfit report"], *top, [],
            ["Input", input_name], ["Date", now.isoformat(sep=" ")],
            *[[title, settings[key]] for key, title in JOB_FIELDS if settings.get(key)],
            ["Model", result.model], ["Solver", result.method + (
                "" if result.method == "lsq" else " (statistics: rigorous least squares)")],
            ["Matching", result.match], ["Helmert convention", result.convention],
            ["Units", units], *unit_rows(result), ["Common points", result.n_common],
            *check_summary_rows(result, units), *frame_rows(result)]
    site = site_layout.is_site(result)
    header = []
    if not site:  # a site's parameters are in its horizontal and vertical blocks below
        rows += [[], PARAMETER_HEADER]
        for key in shown_parameters(result, settings.get("angles")):
            rows.append([label(key), clean(result.values[key]), clean(result.std.get(key)),
                         unit_of(key, units)])
    max_ds, max_name = result.max_ds
    h_v_set = settings.get("h_tolerance") is not None or settings.get("v_tolerance") is not None
    axes = [residual_columns.BY_KEY[k].title_for(result) for k in ("dx", "dy", "dz")]
    # a site's sigma0 and dof are its adjustments' (below); dS mixes dH and dV
    rows += [[]] + ([] if site else [
             ["RMS", clean(result.rms), None, units],
             ["Sum dS^2", clean(result.sum_sq), None, f"{units}^2" if units else ""],
             ["sigma0", clean(result.sigma0), None,
              "unitless (weighted)" if result.weighted else units],
             ["Degrees of freedom", result.dof]]) + [
             ["Max dS", clean(max_ds), None, units],
             ["Max dS at point", max_name],
             *([] if tol is None and h_v_set else [
                 ["Tolerance", clean(tol), None, units],
                 ["Result", verdict.parts.get("tolerance") or tolerance_verdict(result, None)]]),
             ["Outliers flagged", int(result.outliers.sum()), snooping_text(result)],
             ["Outliers mode", outliers_mode_text(result, settings)],
             *final_round_rows(result),
             ["Most suspicious point", result.suspect or "none"],
             *centroid_rows(result, units),
             ["sigma0 a priori", clean(result.sigma0_apriori) if result.sigma0_apriori
              else "unknown (no sigmas given)"],
             *([] if site else [["Global test", global_test_text(result)]]),
             [f"RMS {', '.join(axes)}", *[clean(result.rms_axes[a]) for a in "xyz"]],
             ["RMS dH", clean(result.rms_axes["h"]), None, units],
             [f"RMS {axes[2]}", clean(result.rms_axes["z"]), None, units],
             *([] if tol is not None and not h_v_set else [
                 ["H / V tolerance", clean(settings.get("h_tolerance")),
                  clean(settings.get("v_tolerance")), units],
                 ["H / V result", verdict.parts.get("h_v_tolerance")
                  or hv_verdict(result, None, None)]])]
    block, shades = correlation_rows(result, settings.get("angles"))
    if block:
        first = len(rows) + 2  # after a blank row
        rows += [[], *block]
        header.append(first)
        fills.update({(first + r, c): colour for (r, c), colour in shades.items()})
        cell_formats.update({(first + r, c): "0.00" for r in range(1, len(block))
                             for c in range(2, len(block) + 1)})
    rows += site_layout.summary_rows(result, units)
    T = result.transform
    if not site:  # a site's horizontal and vertical blocks carry rotation and translations
        matrix = ("Matrix A", T.matrix) if result.model == "affine" else \
            ("Rotation matrix R", T.rotation)
        rows += [[], [matrix[0]]] + [[None] + [clean(v) for v in row] for row in matrix[1]]
        rows += [["Translation t", *[clean(v) for v in T.translation]]]
    rows += export_rows(result)
    rows += settings_rows(settings)
    rows += [["Note", note] for note in result.notes]
    rows += [["Warning", warning] for warning in result.warnings]
    # the PROJ string is long: wrapped over the columns B:F, so the sheet prints legibly
    wrapped = [(r, 2, 6) for r, row in enumerate(rows, start=1)
               if row[:1] in (["PROJ string"], ["Projection (PROJ)"])
               or str(row[0] if row else "").startswith(("Reason: ", "Verdict note"))]
    # the site's horizontal and vertical blocks head their parameters the same way
    header += [r for r, row in enumerate(rows, start=1) if row == PARAMETER_HEADER]
    return SheetLayout("Summary", rows, header_rows=(1,) + tuple(sorted(set(header))),
                       formats={2: "0.000000", 3: "0.000000", 4: "0.000000"},
                       widths={1: 22, 2: 20, 3: 18, 4: 12, 5: 18, 6: 12}, freeze=None,
                       wrapped=wrapped, fills=fills, cell_formats=cell_formats)


def settings_rows(settings: dict) -> list:
    """The job's settings that differ from their defaults (what was asked, for the record)."""
    changed = [(s.name, settings[s.name]) for s in schema.SETTINGS
               if s.name in settings and settings[s.name] != s.default]
    if not changed:
        return []
    return [[], ["Setting (not default)", "Value"]] + [
        [name, schema.shown_value(os.path.basename(str(value)) if name == "geoid" else value)]
        for name, value in changed]  # a grid by its name: no path of this machine


def unit_rows(result: FitResult) -> list:
    """The tables' units, when they were given."""
    units = result.units or {}
    if not units.get("measured") and not units.get("reference"):
        return []
    f = result.measured_unit_factor
    how = f"converted x {f:g} to the reference unit" if f != 1.0 else "no conversion"
    return [["Table units", f"measured {units.get('measured') or units.get('reference')}, "
                            f"reference {units.get('reference') or units.get('measured')}",
             how]]


def check_summary_rows(result: FitResult, units: str) -> list:
    """Count and RMS of the check points (left out of the fit, in both tables)."""
    if not len(result.check):
        return []
    return [["Check points", len(result.check), "RMS dS", clean(result.check.rms), units]]


def export_rows(result: FitResult) -> list:
    """The transformation for other software: PROJ string, 4x4 matrix, inverse."""
    if site_layout.is_site(result):
        return site_layout.export_rows(result)
    rows: list[list]  # of cell values
    rows = [[], ["PROJ string", result.proj_string()],
            ["4x4 matrix", "acts on measured coordinates as given: [x' 1] = M [x 1]"]]
    rows += [[None, *[clean(v) for v in row]] for row in result.matrix_4x4()]
    inverse = result.inverse_parameters()
    if inverse is not None:
        rows += [["Inverse 4x4", "reference -> measured"]]
        rows += [[None, *[clean(v) for v in row]] for row in inverse["matrix_4x4"]]
        rows += [["Inverse parameter", "Value"]]
        rows += [[f"{label(k)} (inverse)", clean(v)]
                 for k, v in inverse["parameters"].items()]
    return rows


def column_letter(col: int) -> str:
    """The spreadsheet letters of a 1-based column number (1 -> A, 27 -> AA)."""
    letters = ""
    while col:
        col, rest = divmod(col - 1, 26)
        letters = chr(65 + rest) + letters
    return letters


def cell_value(value: object) -> str | float | None:
    """A residual-table value as a cell: yes / no for a flag, NaN and inf as blank."""
    if isinstance(value, (bool, np.bool_)):
        return "yes" if value else "no"
    # the table's other values are numbers, names and blanks
    return cast("str | float | None", clean(value))


def _residuals(result, settings, units, fmt) -> SheetLayout:
    """Residual table (the columns of :data:`coordfit.engine.residual_columns.COLUMNS` the sheet
    shows) and, below it, the check points (the charts have their own sheet,
    :mod:`coordfit.excel_addin.present.chart_layout`)."""
    columns, common = residual_columns.table(result, "sheet", settings)
    _, checked = residual_columns.table(result, "sheet", settings, check=True)
    width = len(columns)
    titles = [c.title_for(result) for c in columns]
    rows = [titles] + [[cell_value(v) for v in row] for row in common]
    n, m = len(common), len(checked)
    check_top = n + 3  # the check-point section starts two rows below the table
    if m:
        rows += [[None] * width, ["Check points (not in the fit)",
                                  f"RMS dS {result.check.rms:.6g}"] + [None] * (width - 2)]
        rows += [[title if c.check is not None else None for c, title in zip(columns, titles)]]
        rows += [[cell_value(v) for v in row] for row in checked]
    position = {c.key: i for i, c in enumerate(columns, start=1)}
    formats = {i: fmt if c.number_format is None else c.number_format
               for i, c in enumerate(columns, start=1) if c.number_format != "@"}
    last = n + 1
    flag, ds = column_letter(position["outlier"]), column_letter(position["ds"])
    # names as wide as they are (within reason), numbers and words as their titles
    name_width = min(30, max([10] + [len(str(v)) + 2 for row in common + checked
                                     for v in row[:2]]))
    widths = {i: name_width if c.key in ("source", "target") else max(9, len(c.title) + 3)
              for i, c in enumerate(columns, start=1)}
    scale: str | None = f"{ds}2:{ds}{last}"
    limits: list = []
    if site_layout.is_site(result) and n:
        # a site is judged by dH and dV against their tolerances: those carry the colours
        dh, dv = column_letter(position["dH"]), column_letter(position["dz"])
        h_tol, v_tol = settings.get("h_tolerance"), settings.get("v_tolerance")
        scale = None if h_tol is not None else f"{dh}2:{dh}{last}"
        limits = ([(f"{dh}2:{dh}{last}", float(h_tol), False)] if h_tol is not None else []) \
            + ([(f"{dv}2:{dv}{last}", float(v_tol), True)] if v_tol is not None else [])
    return SheetLayout("Residuals", rows, header_rows=(1,) + ((check_top + 1,) if m else ()),
                       formats=formats, freeze="A2", widths=widths,
                       color_scale=scale if n else None, limit_scales=limits,
                       highlight=(f"A2:{flag}{last}", f'${flag}2="yes"') if n else None)


def _transformed(result, measured_all, fmt) -> SheetLayout:
    measured_all = result.measured_points(measured_all)
    moved = result.moved(measured_all.coords)
    paired = dict(zip(result.source_names, range(result.n_common)))
    precision = result.transformed_precision(measured_all.coords, measured_all.variances)
    rows: list[list]  # of cell values
    residual_titles = [residual_columns.BY_KEY[k].title_for(result)
                       for k in ("dx", "dy", "dz", "ds")]
    rows = [["Name", "X", "Y", "Z", "Common point", "Reference", *residual_titles,
             *PRECISION_TITLES]]
    for name, xyz, p in zip(measured_all.names, moved, precision):
        k = paired.get(name)
        shown = [clean(p.get(key)) for key in PRECISION_KEYS]
        if k is None:
            rows.append([name, *[clean(v) for v in xyz], "no", None, None, None, None, None,
                         *shown])
        else:
            rows.append([name, *[clean(v) for v in xyz], "yes", result.target_names[k],
                         *[clean(v) for v in result.residuals[k]], clean(result.ds[k]), *shown])
    return SheetLayout("Transformed", rows, header_rows=(1,),
                       formats={2: fmt, 3: fmt, 4: fmt, 7: fmt, 8: fmt, 9: fmt, 10: fmt,
                                11: fmt, 12: fmt, 13: fmt, 14: fmt, 15: fmt, 16: "0.0"},
                       widths={1: 12, 2: 16, 3: 16, 4: 16, 5: 15, 6: 12, 14: 11, 15: 11,
                               16: 11}, freeze="A2")


PRECISION_KEYS = ("sx", "sy", "sz", "ellipse_a", "ellipse_b", "ellipse_azimuth_deg")
PRECISION_TITLES = ("sX", "sY", "sZ", "Ellipse a", "Ellipse b", "Azimuth a (deg)")


def _matching(result) -> SheetLayout:
    rows: list[list]  # of cell values
    rows = [["Measured", "Reference", "Found by", "dS", None, "Unmatched measured",
             "Unmatched reference"]]
    # a check point left out of one table is not unmatched: it has its own section
    alone_s, alone_t = result.alone
    n = max(result.n_common, len(alone_s), len(alone_t))
    for k in range(n):
        row = [None] * 7
        if k < result.n_common:
            row[:4] = [result.source_names[k], result.target_names[k], result.how[k],
                       clean(result.ds[k])]
        if k < len(alone_s):
            row[5] = alone_s[k]
        if k < len(alone_t):
            row[6] = alone_t[k]
        rows.append(row)
    if len(result.check):
        rows += [[], [f"{len(result.check)} check point(s) (Use = N): see the Residuals sheet"]]
    return SheetLayout("Matching", rows, header_rows=(1,), formats={4: number_format(None)},
                       widths={1: 12, 2: 12, 3: 10, 6: 20, 7: 20}, freeze="A2")
