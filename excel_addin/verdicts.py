"""A job's verdict: PASS or FAIL, and the parts it is made of.

Every front end (the command line, the report's Summary, the batch summary and
``CF_FIT``) shows :func:`job_verdict` of the one result, so a job that fails any
of its tolerances or limits fails everywhere. The parts are the dS tolerance
(``tolerance``), the horizontal / vertical tolerances (``h_tolerance``,
``v_tolerance``) and, for a site calibration, the scale and slope limits
(``max_scale_ppm``, ``max_slope_ppm``); each is judged only when its setting is
given, and ``check_in_verdict`` adds the check points to every part that judges
points.

Examples
--------
>>> from coordfit import engine
>>> a = engine.PointSet.from_array([[0, 0, 0], [10, 0, 0], [0, 10, 0], [0, 0, 10]], "abcd")
>>> b = engine.PointSet.from_array(a.coords + [[0, 0, 0.01], [0, 0, 0], [0, 0, 0], [0, 0, 0]],
...                                "abcd")
>>> v = job_verdict(engine.fit(a, b, model="rigid"), {"tolerance": 0.1, "v_tolerance": 0.001})
>>> v.overall, v.failed
('FAIL', ('h_v_tolerance',))
>>> v.lines()["verdict"]
'FAIL (h_v_tolerance)'
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coordfit.engine.result import FitResult
from coordfit.excel_addin.present.site_layout import limit_text

PART_TITLES = {"tolerance": "dS tolerance", "h_v_tolerance": "H / V tolerance",
               "scale_limit": "scale limit", "slope_limit": "slope limit"}


@dataclass(frozen=True)
class JobVerdict:
    """The verdict of a job: ``parts`` maps each judged part (keys of
    :data:`PART_TITLES`) to its text, ``PASS: ...`` or ``FAIL: ...`` (or why it could
    not be judged, e.g. ``no points to judge``)."""

    parts: dict

    @property
    def failed(self) -> tuple:
        """The parts that failed, in order."""
        return tuple(k for k, text in self.parts.items() if text.startswith("FAIL"))

    @property
    def overall(self) -> str:
        """``FAIL`` when any part fails, ``PASS`` when every judged part passes, and
        blank when nothing was judged (no tolerance or limit set)."""
        if self.failed:
            return "FAIL"
        return "PASS" if any(t.startswith("PASS") for t in self.parts.values()) else ""

    @property
    def text(self) -> str:
        """The overall verdict in words, naming the parts that failed."""
        if self.failed:
            return f"FAIL ({', '.join(self.failed)})"
        return self.overall or "no tolerance or limit set"

    def lines(self) -> dict:
        """Part -> text, then ``verdict`` -> :attr:`text` (what the command line prints
        and its JSON holds under ``tolerances``)."""
        return {**self.parts, "verdict": self.text}


def job_verdict(result: FitResult, settings: dict) -> JobVerdict:
    """The verdict of ``result`` under the job's ``settings`` (see the module)."""
    check = bool(settings.get("check_in_verdict"))
    parts = {}
    if settings.get("tolerance") is not None:
        parts["tolerance"] = tolerance_verdict(result, settings["tolerance"], check=check)
    if settings.get("h_tolerance") is not None or settings.get("v_tolerance") is not None:
        parts["h_v_tolerance"] = hv_verdict(result, settings.get("h_tolerance"),
                                            settings.get("v_tolerance"), check=check)
    limits = getattr(result, "limits", None) or {}
    for key, part in (("scale", "scale_limit"), ("slope", "slope_limit")):
        if limits.get(key) is not None:
            parts[part] = limit_text(limits[key])
    return JobVerdict(parts)


def tolerance_verdict(result: FitResult, tolerance: float | None, *, check: bool = False) -> str:
    """PASS / FAIL of the largest dS against the tolerance (with ``check``, the check
    points' dS count too)."""
    if tolerance is None:
        return "no tolerance set"
    ds, names = _verdict_points(result, check)
    if not len(ds):
        return "no points to judge"
    worst = int(np.nanargmax(ds)) if np.isfinite(ds).any() else 0
    max_ds, name = float(ds[worst]), names[worst]
    scope = " (check points included)" if check and len(result.check) else ""
    if max_ds <= tolerance:
        return f"PASS: max dS {max_ds:.4f} <= tolerance {tolerance:g}{scope}"
    over = int(np.sum(ds > tolerance))
    return (f"FAIL: {over} point(s) above tolerance {tolerance:g}, worst {name} "
            f"({max_ds:.4f}){scope}")


def _verdict_points(result: FitResult, check: bool):
    """dS and names of the points a verdict judges."""
    ds, names = result.ds, list(result.target_names)
    if check and len(result.check):
        ds = np.concatenate([ds, result.check.ds])
        names += list(result.check.target_names)
    return ds, names


def hv_verdict(result: FitResult, h_tol: float | None, v_tol: float | None, *,
               check: bool = False) -> str:
    """PASS / FAIL of dH and |dZ| against their tolerances (TBC site calibration style;
    with ``check``, the check points' dH and |dZ| count too)."""
    if h_tol is None and v_tol is None:
        return "no horizontal or vertical tolerance set"
    dh, dz = result.dh, result.residuals[:, 2]
    if check and len(result.check):
        dh = np.concatenate([dh, result.check.dh])
        dz = np.concatenate([dz, result.check.residuals[:, 2]])
    parts, failed = [], False
    if h_tol is not None:
        over = int(np.sum(dh > h_tol))
        failed |= over > 0
        parts.append(f"{over} point(s) with dH > {h_tol:g}")
    if v_tol is not None:
        dz = np.abs(np.nan_to_num(dz, nan=0.0))
        over = int(np.sum(dz > v_tol))
        failed |= over > 0
        parts.append(f"{over} point(s) with |dZ| > {v_tol:g}")
    scope = " (check points included)" if check and len(result.check) else ""
    return ("FAIL: " if failed else "PASS: ") + ", ".join(parts) + scope
