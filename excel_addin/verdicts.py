"""A job's verdict: PASS or FAIL, with the reasons it rests on.

Every front end (the command line's summary and JSON ``verdict``, the report's
Summary, ``CF_FIT``, the live sheet and the batch summary) shows :func:`job_verdict`
of the one result, so a job fails everywhere for the same reasons. A reason is one of

* ``outlier``: a used point flagged by the statistical tests (data snooping, or the
  ``outlier_threshold``), naming the points;
* ``global_test``: the global test rejects the fit (the horizontal or the vertical
  adjustment's, for a site calibration);
* ``tolerance``, ``h_v_tolerance``: used points beyond the dS, or the H / V,
  tolerance (each judged only when its setting is given);
* ``scale_limit``, ``slope_limit``: a site calibration's limits;
* ``check_point``: with ``check_in_verdict``, check points beyond a tolerance.

Without any reason the verdict is PASS; with no tolerance or limit set, a note says
that it rests on the statistical tests alone. Points that ``outliers = exclude`` left
out of the fit are noted, not failed.

Examples
--------
>>> from coordfit import engine
>>> a = engine.PointSet.from_array([[0, 0, 0], [10, 0, 0], [0, 10, 0], [0, 0, 10],
...                                 [10, 10, 0], [10, 0, 10]], "abcdef")
>>> b = engine.PointSet.from_array(a.coords + [[0, 0, 0.002], [0, 0.001, -0.001], [0.001, 0, 0],
...                                            [0, 0, -0.002], [-0.001, 0, 0.001], [0, -0.001, 0]],
...                                "abcdef")
>>> r = engine.fit(a, b, model="rigid")
>>> v = job_verdict(r, {"v_tolerance": 0.001})
>>> v.overall, v.failed, [reason.kind for reason in v.reasons]
('FAIL', ('h_v_tolerance',), ['h_v_tolerance'])
>>> v.lines()["verdict"]
'FAIL (h_v_tolerance: a, d)'
>>> job_verdict(r, {}).text
'PASS (the verdict rests on the statistical tests alone: no tolerance or limit is set)'
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..engine import residual_columns
from ..engine.result import FitResult
from .present.site_layout import limit_text

PART_TITLES = {"tolerance": "dS tolerance", "h_v_tolerance": "H / V tolerance",
               "scale_limit": "scale limit", "slope_limit": "slope limit"}
REASON_KINDS = ("outlier", "global_test", "tolerance", "h_v_tolerance", "scale_limit",
                "slope_limit", "check_point")
STATISTICS_ONLY = ("the verdict rests on the statistical tests alone: no tolerance or limit "
                   "is set")


@dataclass(frozen=True)
class Reason:
    """Why a job fails: its ``kind`` (one of :data:`REASON_KINDS`), a sentence, and the
    points it names (in the reference table's names)."""

    kind: str
    detail: str
    points: tuple = ()

    @property
    def short(self) -> str:
        """The kind and its points, as the one-line verdict names them."""
        if not self.points:
            return self.kind
        shown = ", ".join(self.points[:5]) + (f" and {len(self.points) - 5} more"
                                              if len(self.points) > 5 else "")
        return f"{self.kind}: {shown}"

    def to_dict(self) -> dict:
        return {"kind": self.kind, "detail": self.detail, "points": list(self.points)}


@dataclass(frozen=True)
class JobVerdict:
    """The verdict of a job: ``parts`` maps each judged tolerance or limit (keys of
    :data:`PART_TITLES`) to its text, ``PASS: ...`` or ``FAIL: ...`` (or why it could
    not be judged); ``reasons`` are the :class:`Reason` s it fails for, ``notes`` what
    it says besides."""

    parts: dict
    reasons: tuple = ()
    notes: tuple = ()

    @property
    def failed(self) -> tuple:
        """The tolerance and limit parts that failed, in order."""
        return tuple(k for k, text in self.parts.items() if text.startswith("FAIL"))

    @property
    def overall(self) -> str:
        """``FAIL`` when there is any reason, else ``PASS``."""
        return "FAIL" if self.reasons else "PASS"

    @property
    def reason_text(self) -> str:
        """The reasons in one line (blank for a PASS): the batch summary's ``reason``."""
        return "; ".join(r.short for r in self.reasons)

    @property
    def text(self) -> str:
        """The verdict in one line, naming the reasons' kinds and points."""
        if self.reasons:
            return f"FAIL ({self.reason_text})"
        return f"PASS ({STATISTICS_ONLY})" if STATISTICS_ONLY in self.notes else "PASS"

    def lines(self) -> dict:
        """Part -> text, then ``verdict`` -> :attr:`text` (what the command line prints
        and its JSON holds under ``tolerances``)."""
        return {**self.parts, "verdict": self.text}

    def to_dict(self) -> dict:
        """The JSON's ``verdict``: ``result``, ``reasons`` and ``notes``."""
        return {"result": self.overall, "reasons": [r.to_dict() for r in self.reasons],
                "notes": list(self.notes)}


def job_verdict(result: FitResult, settings: dict) -> JobVerdict:
    """The verdict of ``result`` under the job's ``settings`` (see the module)."""
    check = bool(settings.get("check_in_verdict"))
    parts = {}
    reasons = [*outlier_reasons(result), *global_test_reasons(result)]
    tolerance = settings.get("tolerance")
    if tolerance is not None:
        parts["tolerance"] = tolerance_verdict(result, tolerance, check=check)
        names, values = _beyond_tolerance(result, tolerance)
        reasons += _point_reasons("tolerance", names, values,
                                  f"dS above the tolerance {tolerance:g}")
    h_tol, v_tol = settings.get("h_tolerance"), settings.get("v_tolerance")
    if h_tol is not None or v_tol is not None:
        parts["h_v_tolerance"] = hv_verdict(result, h_tol, v_tol, check=check)
        bound = " / ".join(f"{name} {value:g}" for name, value in (
            ("dH", h_tol), (f"|{_vertical_title(result)}|", v_tol)) if value is not None)
        names, values = _beyond_hv(result, h_tol, v_tol)
        reasons += _point_reasons("h_v_tolerance", names, values,
                                  f"above the H / V tolerance ({bound})")
    limits = getattr(result, "limits", None) or {}
    for key, part in (("scale", "scale_limit"), ("slope", "slope_limit")):
        if limits.get(key) is not None:
            parts[part] = limit_text(limits[key])
            if not limits[key]["passed"]:
                reasons.append(Reason(part, f"{PART_TITLES[part]}: {parts[part][6:]}"))
    if v_tol is not None and _heights_not_adjusted(result):
        parts["h_v_tolerance"] = ("FAIL: the vertical tolerance cannot be judged: vertical = "
                                  "none adjusts no heights")
        reasons.append(Reason("h_v_tolerance", "the vertical tolerance cannot be judged: "
                              "vertical = none adjusts no heights, so no point has a dV; set "
                              "vertical = shift or plane, or leave v_tolerance blank"))
    if check:
        reasons += _check_point_reasons(result, tolerance, h_tol, v_tol)
    notes = []
    if not parts:
        notes.append(STATISTICS_ONLY)
    excluded = tuple(getattr(result, "excluded", ()) or ())
    if excluded:
        notes.append(f"left out of the fit as outliers (outliers = exclude), now check points: "
                     f"{', '.join(excluded)}")
    return JobVerdict(parts, tuple(reasons), tuple(notes))


def _vertical_title(result: FitResult) -> str:
    """The vertical residual's name in the job's own frame (dZ, a site's dV, dU in the
    local frame of a geocentric reference)."""
    if result.local_frame is not None:
        return "dU"
    return residual_columns.BY_KEY["dz"].title_for(result)


def _heights_not_adjusted(result: FitResult) -> bool:
    """A site calibration with vertical = none: its heights pass through unadjusted."""
    return result.model == "site" and getattr(result, "vertical_fit", None) is None


def outlier_reasons(result: FitResult) -> list:
    """An ``outlier`` reason naming the used points the tests flag, with each point's
    test against its critical value."""
    flags = np.asarray(result.outliers, dtype=bool)
    if not flags.any():
        return []
    vertical = getattr(result, "vertical_fit", None)
    shown = []
    for k in map(int, np.flatnonzero(flags)):
        name = result.target_names[k]
        if result.outlier_threshold is not None:  # flagged by the threshold, not a test
            test = _test_text(result.standardized, np.full(len(flags), result.outlier_threshold),
                              k, "largest standardized residual")
        elif vertical is not None and vertical.outliers[k] and not _flagged_in_plane(result, k):
            test = _test_text(vertical.point_statistic, vertical.point_test_critical, k,
                              "vertical point test")
        else:
            test = _test_text(result.point_statistic, result.point_test_critical, k,
                              "point test")
        shown.append(f"{name}{test}")
    names = tuple(result.target_names[k] for k in np.flatnonzero(flags))
    how = ("data snooping" if result.outlier_threshold is None
           else f"the threshold {result.outlier_threshold:g} on the standardized residuals")
    return [Reason("outlier", f"{len(names)} used point(s) flagged by {how}: "
                              f"{', '.join(shown)}", names)]


def _flagged_in_plane(result: FitResult, k: int) -> bool:
    """Whether common point ``k`` of a site calibration is flagged by its horizontal
    adjustment (a row per common point, whatever adjustments it is in)."""
    flags = getattr(result, "horizontal_outliers", None)
    return bool(flags[k]) if flags is not None else True


def _test_text(statistic, critical, k: int, name: str) -> str:
    if statistic is None or critical is None or not np.isfinite(statistic[k]):
        return ""
    return f" ({name} {float(statistic[k]):.4g} > {float(critical[k]):.4g})"


def global_test_reasons(result: FitResult) -> list:
    """A ``global_test`` reason for each adjustment whose global test rejects."""
    tests = [("", result.global_test)]
    vertical = getattr(result, "vertical_fit", None)
    if vertical is not None:
        tests = [("horizontal ", result.global_test), ("vertical ", vertical.global_test)]
    reasons = []
    for which, g in tests:
        if g is None or g["passed"]:
            continue
        reasons.append(Reason("global_test", f"the {which}global test rejects the fit: "
                              f"vTPv / sigma0^2 = {g['statistic']:.4g} outside "
                              f"{g['lower']:.4g} .. {g['upper']:.4g} (dof {g['dof']}, alpha "
                              f"{g['alpha']:g}): the residuals do not agree with the stated "
                              "sigmas"))
    return reasons


def _point_reasons(kind: str, names: list, values: list, what: str) -> list:
    if not names:
        return []
    shown = ", ".join(f"{n} ({v})" for n, v in zip(names, values))
    return [Reason(kind, f"{len(names)} used point(s) {what}: {shown}", tuple(names))]


def _beyond_tolerance(result: FitResult, tolerance: float, ds=None, names=None):
    ds = result.ds if ds is None else ds
    names = list(result.target_names) if names is None else names
    over = np.flatnonzero(np.nan_to_num(ds, nan=0.0) > tolerance)
    return [names[k] for k in over], [f"dS {ds[k]:.4f}" for k in over]


def _beyond_hv(result: FitResult, h_tol, v_tol, dh=None, dz=None, names=None):
    dh = result.dh if dh is None else dh
    dz = result.dv if dz is None else dz
    names = list(result.target_names) if names is None else names
    dz = np.abs(np.nan_to_num(dz, nan=0.0))
    out_names, values = [], []
    for k in range(len(names)):
        bad = []
        if h_tol is not None and dh[k] > h_tol:
            bad.append(f"dH {dh[k]:.4f}")
        if v_tol is not None and dz[k] > v_tol:
            bad.append(f"{_vertical_title(result)} {dz[k]:.4f}")
        if bad:
            out_names.append(names[k])
            values.append(", ".join(bad))
    return out_names, values


def _check_point_reasons(result: FitResult, tolerance, h_tol, v_tol) -> list:
    """A ``check_point`` reason for the check points beyond a tolerance."""
    c = result.check
    if not len(c):
        return []
    names = list(c.target_names)
    found: dict = {}
    if tolerance is not None:
        for n, v in zip(*_beyond_tolerance(result, tolerance, c.ds, names)):
            found.setdefault(n, []).append(v)
    if h_tol is not None or v_tol is not None:
        for n, v in zip(*_beyond_hv(result, h_tol, v_tol, c.dh, c.dv, names)):
            found.setdefault(n, []).append(v)
    if not found:
        return []
    shown = ", ".join(f"{n} ({', '.join(v)})" for n, v in found.items())
    return [Reason("check_point", f"{len(found)} check point(s) beyond a tolerance: {shown}",
                   tuple(found))]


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
    dh, dz = result.dh, result.dv
    if check and len(result.check):
        dh = np.concatenate([dh, result.check.dh])
        dz = np.concatenate([dz, result.check.dv])
    parts, failed = [], False
    if h_tol is not None:
        over = int(np.sum(dh > h_tol))
        failed |= over > 0
        parts.append(f"{over} point(s) with dH > {h_tol:g}")
    if v_tol is not None:
        dz = np.abs(np.nan_to_num(dz, nan=0.0))
        over = int(np.sum(dz > v_tol))
        failed |= over > 0
        parts.append(f"{over} point(s) with |{_vertical_title(result)}| > {v_tol:g}")
    scope = " (check points included)" if check and len(result.check) else ""
    return ("FAIL: " if failed else "PASS: ") + ", ".join(parts) + scope
