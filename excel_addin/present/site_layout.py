"""What a site calibration adds to the report, the text table and the functions' tables.

The Summary gets a horizontal and a vertical block (values, standard deviations,
sigma0, dof, tests and the limits' verdicts) and the PROJ pipeline; the residual
table's own site titles (dE, dN, dV, :attr:`ResidualColumn.site_title`) head the
Residuals sheet, the text table and ``CF_RESIDUALS`` alike, the vertical adjustment's
statistics being columns of that table; the Charts sheet's plan view is in easting and
northing and its height chart is dV with the vertical tolerance lines. Everything comes
from the :class:`~coordfit.engine.site.SiteResult` of the job.

Examples
--------
>>> limit_text(None), limit_text({"value": 12.5, "limit": 10.0, "passed": False})
('no limit set', 'FAIL: 12.5 > 10')
"""
from __future__ import annotations

from typing import TYPE_CHECKING, TypeGuard

from ...engine.result import finite_or_none as clean
from .chart_layout import SeriesSpec

if TYPE_CHECKING:
    from ...engine.result import FitResult
    from ...engine.site.pipeline import SiteTransform
    from ...engine.site.result import SiteResult
    from .sheet import SheetLayout


def is_site(result: FitResult) -> TypeGuard[SiteResult]:
    return getattr(result, "model", None) == "site"


def _transform(result: SiteResult) -> SiteTransform:
    return result.transform


def limit_text(limit: dict | None) -> str:
    """PASS / FAIL of a limit (``max_scale_ppm``, ``max_slope_ppm``)."""
    if limit is None:
        return "no limit set"
    value, bound = abs(limit["value"]), limit["limit"]
    return (f"PASS: {value:.4g} <= {bound:g}" if limit["passed"]
            else f"FAIL: {value:.4g} > {bound:g}")


def _test_text(g: dict | None) -> str:
    if g is None:
        return "not made: no a-priori sigma0 (give sigmas or sigma0)"
    return (f"{'passed' if g['passed'] else 'FAILED'}: vTPv / sigma0^2 = {g['statistic']:.3f}, "
            f"dof {g['dof']}")


HORIZONTAL_ROWS = (("tx", "Translation E", "unit"), ("ty", "Translation N", "unit"),
                   ("rotation_deg", "Rotation", "deg"), ("scale", "Scale", ""),
                   ("ds_ppm", "Scale ds", "ppm"))
VERTICAL_ROWS = (("dh", "Offset dh", "unit"), ("slope_n_ppm", "Slope north", "ppm"),
                 ("slope_e_ppm", "Slope east", "ppm"), ("slope_lat_arcsec", "Slope (lat)",
                                                        "arcsec"),
                 ("slope_lon_arcsec", "Slope (lon)", "arcsec"), ("origin_lat", "Origin latitude",
                                                                 "deg"),
                 ("origin_lon", "Origin longitude", "deg"))


def summary_rows(result: FitResult, units: str) -> list:
    """The Summary's site rows: the CRSs, the horizontal and the vertical block."""
    if not is_site(result):
        return []
    T = _transform(result)
    h, v = result.horizontal_block(), result.vertical_block()

    def unit(u):
        return units if u == "unit" else u

    geoid_rows: list[list[object]] = ([["Geoid SHA-256", T.geoid_sha256]] if T.geoid_sha256
                                      else [])
    rows: list[list[object]] = [
        [], ["Site calibration", f"measured {T.crs.name}", f"projection {T.projection.name}"],
            ["Geoid", T.geoid_name or "none (heights are ellipsoidal)"],
            *geoid_rows, [],
            ["Horizontal adjustment", "plane Helmert, projected points to the grid"],
            ["Parameter", "Value", "Std dev", "Unit"]]
    rows += [[title, clean(h[key]), clean(h["std"].get(key)), unit(u)]
             for key, title, u in HORIZONTAL_ROWS]
    rows += [["sigma0 (horizontal)", clean(h["sigma0"]), None,
              "unitless (weighted)" if result.weighted else units],
             ["Degrees of freedom", h["dof"], f"2n - 4, n = {h['points']}"
              + (" (Use Y or H)" if result.uses else "")],
             ["Global test", _test_text(h["global_test"])],
             ["RMS dH", clean(h["rms_dH"]), None, units],
             ["Max scale deviation", limit_text(h["max_scale_ppm"])], [],
             ["Vertical adjustment", {"plane": "offset and slopes (EPSG 1046, vertoffset)",
                                      "shift": "offset only", "none": "none: heights pass "
                                                                      "through"}[v["mode"]]]]
    if v["mode"] != "none":
        rows.append(["Parameter", "Value", "Std dev", "Unit"])
        shown = VERTICAL_ROWS if v["mode"] == "plane" else (VERTICAL_ROWS[0], *VERTICAL_ROWS[5:])
        rows += [[title, clean(v[key]), clean(v["std"].get(key)), unit(u)]
                 for key, title, u in shown]
        rows += [["sigma0 (vertical)", clean(v["sigma0"]), None,
                  "unitless (weighted)" if result.weighted else units],
                 ["Degrees of freedom", v["dof"],
                  ("n - 3" if v["mode"] == "plane" else "n - 1") + f", n = {v['points']}"
                  + (" (Use Y or V)" if result.uses else "")],
                 ["Global test", _test_text(v["global_test"])],
                 ["RMS dV", clean(v["rms_dV"]), None, units],
                 ["Largest vertical MDB", clean(v["max_mdb"]),
                  f"at {v['max_mdb_point']}: the smallest vertical blunder the test detects "
                  "at every point" if v["max_mdb_point"] is not None else None, units],
                 ["Max slope", limit_text(v["max_slope_ppm"])]]
    return rows


def export_rows(result: SiteResult) -> list:
    """The calibration for other software: the projection and the one PROJ pipeline."""
    return [[], ["Projection (PROJ)", _transform(result).projection.proj_string],
            ["PROJ string", result.proj_string()],
            ["", "measured latitude, longitude, height as given -> grid E, N, elevation; "
                 "pyproj.Transformer.from_pipeline, cct and QGIS run it (inverse too)"]]


def adapt(sheets: list[SheetLayout], result: FitResult, settings: dict) -> None:
    """The Residuals and Charts sheets of a site job (in place)."""
    if not is_site(result):
        return
    by_title = {s.title: s for s in sheets}
    _charts(by_title["Charts"], result, settings)
    transformed = by_title.get("Transformed")
    if transformed is not None:
        transformed.rows[0][1:4] = ["E", "N", "Elevation"]


def _charts(sheet, result, settings: dict) -> None:
    units = settings.get("units") or ""
    u = f" ({units})" if units else ""
    n = result.n_common
    tol = settings.get("v_tolerance")
    for chart in sheet.charts:
        if chart.title.startswith("Plan-view"):
            chart.x_title, chart.y_title = f"E{u}", f"N{u}"
        elif chart.title.startswith("Height residual"):
            chart.title = "Vertical residual dV per point (flagged points named)" + (
                f", tolerance +-{tol:g}" if tol is not None else "")
            if tol is not None and n:
                col = len(sheet.rows[0]) + 1
                for r, row in enumerate(sheet.rows):
                    row.extend([None, None])
                    if r == 0:
                        row[-2:] = ["V tolerance", "-V tolerance"]
                    elif r <= n:
                        row[-2:] = [float(tol), -float(tol)]
                chart.series += [SeriesSpec("V tolerance", (col, 2, n + 1), role="tolerance"),
                                 SeriesSpec("-V tolerance", (col + 1, 2, n + 1),
                                            role="tolerance")]


def function_rows(result: FitResult) -> list:
    """Rows CF_FIT's table adds for a site job (after its own): the vertical
    adjustment's statistics, the projection and the PROJ pipeline CF_TRANSFORM_PARAMS
    runs."""
    if not is_site(result):
        return []
    v = result.vertical_block()
    return [["vertical", v["mode"], "", ""],
            ["vertical_sigma0", v.get("sigma0"), "", ""],
            ["vertical_dof", v.get("dof"), "", ""],
            ["projection", _transform(result).projection.name, "", ""],
            ["proj_string", result.proj_string(), "", ""],
            *([["geoid_sha256", _transform(result).geoid_sha256, "", ""]]
              if _transform(result).geoid_sha256 else [])]


def text_lines(result: FitResult, decimals: int, units: str) -> list:
    """The text table's site lines: both adjustments' statistics and the pipeline."""
    if not is_site(result):
        return []
    h, v = result.horizontal_block(), result.vertical_block()
    T = _transform(result)
    lines = ["", f"site calibration: measured {T.crs.name}, projection {T.projection.name}, "
                 f"geoid {T.geoid_name or 'none'}"
                 + (f" (SHA-256 {T.geoid_sha256})" if T.geoid_sha256 else ""),
             f"horizontal (plane Helmert): sigma0 {h['sigma0']:.{decimals}f}, dof {h['dof']}, "
             f"RMS dH {h['rms_dH']:.{decimals}f}; scale limit: {limit_text(h['max_scale_ppm'])}"]
    if v["mode"] == "none":
        lines.append("vertical: none (heights pass through)")
    else:
        lines.append(f"vertical ({v['mode']}): dh {v['dh']:.{decimals}f}, slopes north "
                     f"{v['slope_n_ppm']:.3f} ppm, east {v['slope_e_ppm']:.3f} ppm about "
                     f"{v['origin_lat']:.8f}, {v['origin_lon']:.8f}; sigma0 "
                     f"{v['sigma0']:.{decimals}f}, dof {v['dof']}, RMS dV "
                     f"{v['rms_dV']:.{decimals}f}; slope limit: "
                     f"{limit_text(v['max_slope_ppm'])}")
        if v["max_mdb"] is not None:
            lines.append(f"vertical MDB: largest {v['max_mdb']:.{decimals}f} at "
                         f"{v['max_mdb_point']} (the smallest vertical blunder the test "
                         "detects at every point)")
    lines.append(f"PROJ pipeline: {result.proj_string()}")
    return lines
