"""The residual table, declared once: every column of the per-point results.

Each :class:`ResidualColumn` names its key (in the JSON rows), its title (the
report's Residuals sheet), its short title (the text table and
``CF_RESIDUALS``), its unit, its number format, the front ends that show it,
and how its values come from a :class:`~coordfit.engine.result.FitResult` (and, for
the columns a check point has, from its :class:`~coordfit.engine.checkpoints.CheckPoints`).
The JSON rows, the text table, the Residuals sheet and ``CF_RESIDUALS`` are all
rendered from :data:`COLUMNS`; a new column is one entry here plus its values
in the result.

Examples
--------
>>> [c.key for c in shown_in("function")][3:10]
['dx', 'dy', 'dz', 'dE', 'dN', 'dU', 'ds']
>>> BY_KEY["standardized"].title, BY_KEY["standardized"].short, BY_KEY["standardized"].decimals
('Std. residual', 'std. res.', 2)
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import numpy as np

from .stats import UNCONTROLLED_REDUNDANCY

if TYPE_CHECKING:
    from .checkpoints import CheckPoints


class PointTests(Protocol):
    """What the verdict columns read of an adjustment's point tests (a site
    calibration's vertical adjustment has them too)."""

    @property
    def outliers(self) -> np.ndarray: ...
    @property
    def point_critical(self) -> float: ...
    @property
    def point_test_critical(self) -> np.ndarray | None: ...


class VerticalTests(PointTests, Protocol):
    """What the vertical columns read of a site calibration's vertical adjustment."""

    @property
    def redundancy(self) -> np.ndarray: ...
    @property
    def point_statistic(self) -> np.ndarray: ...


class FitResidualSource(PointTests, Protocol):
    """What the residual table reads of a fit's result itself (a
    :class:`~coordfit.engine.result.FitResult`); the columns' ``values`` read the
    rest by name. The result classes satisfy it without naming it, so the schema
    imports none of them."""

    @property
    def model(self) -> str: ...
    @property
    def n_common(self) -> int: ...
    @property
    def redundancy(self) -> np.ndarray | None: ...
    @property
    def point_redundancy(self) -> np.ndarray | None: ...
    @property
    def point_statistic(self) -> np.ndarray | None: ...
    @property
    def check(self) -> CheckPoints: ...


class SiteResidualSource(FitResidualSource, Protocol):
    """A site calibration's result (a :class:`~coordfit.engine.site.result.SiteResult`):
    a fit's, with its vertical adjustment."""

    @property
    def vertical_fit(self) -> VerticalTests | None: ...

FRONT_ENDS = ("json", "text", "sheet", "function")
EVERYWHERE = FRONT_ENDS
CELLS = ("text", "sheet", "function")   # the tables a person reads
COORDINATE = None                      # number format: the job's ``decimals`` setting
CHECK = "check"                        # how a check point is marked (found by, verdict)


@dataclass(frozen=True)
class ResidualColumn:
    """One column of the residual table.

    Attributes
    ----------
    key : str
        Key of the value in a JSON residual row.
    title, short : str
        Heading on the Residuals sheet; heading in the text table and ``CF_RESIDUALS``.
    unit : str
        ``length`` (the job's unit), ``""`` (no unit) or a unit name.
    number_format : str or None
        Excel number format; None (:data:`COORDINATE`) for the job's ``decimals``.
    shown : tuple of str
        The front ends (of :data:`FRONT_ENDS`) that show the column.
    values : callable
        ``values(result, settings)`` -> one value per common point.
    check : callable, optional
        ``check(check_points, settings)`` -> one value per check point (None: the
        column is empty for check points).
    present : callable, optional
        ``present(result)``: whether the result has the column at all (JSON rows
        leave out a column it has not; the tables show it empty).
    model_only : bool
        The column belongs to the results of one model (the site calibration's
        vertical adjustment): the tables leave it out, rather than show it empty,
        for a result that has it not.
    site_title : str, optional
        Title and short title of the column in a site calibration, whose residuals are
        on the grid's axes (dE, dN, dV); None: the same as in any other fit.
    part : {"horizontal", "vertical"}, optional
        The site calibration adjustment the column belongs to: blank for a point that is
        not in it (Use H or V); None: every common point has it.
    """

    key: str
    title: str
    short: str
    unit: str
    number_format: str | None
    shown: tuple
    values: Callable
    check: Callable | None = None
    present: Callable | None = None
    model_only: bool = False
    site_title: str | None = None
    part: str | None = None

    def title_for(self, result: FitResidualSource) -> str:
        """The heading on the Residuals sheet for ``result`` (a site job's own names)."""
        return self._site(result) or self.title

    def short_for(self, result: FitResidualSource) -> str:
        """The heading in the text table and ``CF_RESIDUALS`` for ``result``."""
        return self._site(result) or self.short

    def _site(self, result: FitResidualSource) -> str | None:
        return self.site_title if getattr(result, "model", None) == "site" else None

    @property
    def decimals(self) -> int | None:
        """Decimals of a fixed number format (``0.00`` -> 2); None for :data:`COORDINATE`."""
        if self.number_format is None:
            return None
        return len(self.number_format.partition(".")[2])

    def column(self, result: FitResidualSource, settings: dict | None = None) -> list:
        """The column's values for the common points of ``result`` (None where absent)."""
        if self.present is not None and not self.present(result):
            return [None] * result.n_common
        values = list(self.values(result, settings or {}))
        if self.part is None or not getattr(result, "uses", ()):
            return values
        keep = getattr(result, f"in_{self.part}")
        return [value if kept else None for value, kept in zip(values, keep)]

    def check_column(self, check: CheckPoints, settings: dict | None = None) -> list:
        """The column's values for the check points (None where a check point has none)."""
        if self.check is None:
            return [None] * len(check)
        return list(self.check(check, settings or {}))


def verdicts(result: FitResidualSource) -> list[str]:
    """Per common point: ``outlier`` (flagged by the test), ``uncontrolled`` (redundancy
    too small, or untestable), else ``ok``; blank without reliability numbers."""
    if result.redundancy is None:
        return [""] * result.n_common
    r = result.point_redundancy
    stat = result.point_statistic
    return ["outlier" if result.outliers[k] else
            "uncontrolled" if not np.isfinite(stat[k]) or r[k] < UNCONTROLLED_REDUNDANCY  # type: ignore[index]  # given with the redundancy
            else "ok" for k in range(result.n_common)]


def _axis(i: int) -> Callable:
    return lambda r, s: r.residuals[:, i].tolist()


def _check_axis(i: int) -> Callable:
    return lambda c, s: c.residuals[:, i].tolist()


def _padded(name: str) -> Callable:
    """A per-coordinate array as a list of three per point (None for a missing axis)."""
    def values(r, s):
        a = getattr(r, name)
        pad = [None] * (3 - a.shape[1])
        return [np.asarray(row, dtype=float).tolist() + pad for row in a]
    return values


def _local(i: int) -> Callable:
    return lambda r, s: r.enu[:, i].tolist()


def _check_local(i: int) -> Callable:
    return lambda c, s: c.enu[:, i].tolist()


def _has_local(r) -> bool:
    return getattr(r, "local_frame", None) is not None


def _tolerance(n: Callable) -> Callable:
    """The tolerance a point is judged by: the dS tolerance, else the H / V tolerances
    as text (``H 0.02 / V 0.03``), else blank."""
    def values(x, s):
        if s.get("tolerance") is not None:
            return [s.get("tolerance")] * n(x)
        hv = [f"{name} {s[key]:g}" for name, key in (("H", "h_tolerance"), ("V", "v_tolerance"))
              if s.get(key) is not None]
        return [" / ".join(hv) if hv else None] * n(x)
    return values


def _has_reliability(r) -> bool:
    return r.redundancy is not None


def point_criticals(r: FitResidualSource) -> list[float]:
    """Per common point: the critical value of the point test its verdict rests on (the
    round of data snooping that rejected it; else the final round's)."""
    if r.point_test_critical is None:
        return [r.point_critical] * r.n_common
    return [float(c) for c in r.point_test_critical]


def _point_tests(r, s) -> list:
    stat = np.nan_to_num(r.point_statistic, nan=0.0)
    critical = point_criticals(r)
    return [{"statistic": float(r.point_statistic[k]), "critical": critical[k],
             "outlier": bool(stat[k] > critical[k])} for k in range(r.n_common)]


def _has_vertical(r) -> bool:
    return getattr(r, "vertical_fit", None) is not None


def _vertical(name: str) -> Callable:
    """A per-point array of the site calibration's vertical adjustment as a list."""
    return lambda r, s: np.asarray(getattr(r.vertical_fit, name), dtype=float).tolist()


def vertical_criticals(r: SiteResidualSource) -> list[float]:
    """Per common point: the critical value of the vertical point test its vertical
    verdict rests on (the round that rejected it, else the final round's)."""
    v = r.vertical_fit
    assert v is not None, "a result without a vertical adjustment has no vertical column"
    if v.point_test_critical is None:
        return [v.point_critical] * r.n_common
    return [float(c) for c in v.point_test_critical]


def vertical_verdicts(r: SiteResidualSource) -> list[str]:
    """Per common point, the vertical adjustment's verdict: ``outlier``,
    ``uncontrolled`` (redundancy too small, or untestable) or ``ok``."""
    v = r.vertical_fit
    assert v is not None, "a result without a vertical adjustment has no vertical column"
    return ["outlier" if v.outliers[k] else
            "uncontrolled" if not np.isfinite(v.point_statistic[k])
            or v.redundancy[k] < UNCONTROLLED_REDUNDANCY else "ok" for k in range(r.n_common)]


def _vertical_rounds(r, s) -> list:
    v = r.vertical_fit
    return [1] * r.n_common if v.snooping_round is None else [int(k) for k in v.snooping_round]


def _vertical_point_tests(r) -> list:
    v = r.vertical_fit
    critical = vertical_criticals(r)
    return [{"statistic": float(v.point_statistic[k]), "critical": critical[k],
             "outlier": bool(v.outliers[k])} for k in range(r.n_common)]


def _mdb_effect(r, s) -> list:
    names, effect = r.mdb_effect()
    return [dict(zip(names, row.tolist())) for row in effect]


COLUMNS: tuple[ResidualColumn, ...] = (
    ResidualColumn("source", "Measured", "measured", "", "@", EVERYWHERE,
                   lambda r, s: list(r.source_names), lambda c, s: list(c.source_names)),
    ResidualColumn("target", "Reference", "reference", "", "@", EVERYWHERE,
                   lambda r, s: list(r.target_names), lambda c, s: list(c.target_names)),
    ResidualColumn("how", "Found by", "found by", "", "@", ("json", "text", "sheet"),
                   lambda r, s: list(r.how), lambda c, s: [CHECK] * len(c)),
    # a site calibration whose points are not all in both adjustments: each point's
    # (Y both, H horizontal only, V vertical only; a check point N)
    ResidualColumn("use", "Use", "use", "", "@", EVERYWHERE, lambda r, s: list(r.uses),
                   lambda c, s: ["N"] * len(c), present=lambda r: bool(getattr(r, "uses", ())),
                   model_only=True),
    ResidualColumn("dx", "dX", "dX", "length", COORDINATE, EVERYWHERE, _axis(0), _check_axis(0),
                   site_title="dE", part="horizontal"),
    ResidualColumn("dy", "dY", "dY", "length", COORDINATE, EVERYWHERE, _axis(1), _check_axis(1),
                   site_title="dN", part="horizontal"),
    ResidualColumn("dz", "dZ", "dZ", "length", COORDINATE, EVERYWHERE, _axis(2), _check_axis(2),
                   site_title="dV", part="vertical"),
    # a geocentric reference: the residual in the local east-north-up frame at the
    # reference centroid (dS is the same; dH = hypot(dE, dN))
    ResidualColumn("dE", "dE", "dE", "length", COORDINATE, EVERYWHERE, _local(0),
                   _check_local(0), present=_has_local, model_only=True),
    ResidualColumn("dN", "dN", "dN", "length", COORDINATE, EVERYWHERE, _local(1),
                   _check_local(1), present=_has_local, model_only=True),
    ResidualColumn("dU", "dU", "dU", "length", COORDINATE, EVERYWHERE, _local(2),
                   _check_local(2), present=_has_local, model_only=True),
    ResidualColumn("ds", "dS", "dS", "length", COORDINATE, EVERYWHERE,
                   lambda r, s: r.ds.tolist(), lambda c, s: c.ds.tolist()),
    ResidualColumn("standardized", "Std. residual", "std. res.", "", "0.00",
                   ("json", "text", "sheet"), lambda r, s: r.standardized.tolist()),
    ResidualColumn("outlier", "Outlier", "outlier", "", "@", ("json", "sheet", "function"),
                   lambda r, s: [bool(v) for v in r.outliers]),
    ResidualColumn("tolerance", "Tolerance", "tolerance", "length", COORDINATE, ("sheet",),
                   _tolerance(lambda r: r.n_common), _tolerance(len)),
    ResidualColumn("dH", "dH", "dH", "length", COORDINATE, EVERYWHERE,
                   lambda r, s: r.dh.tolist(), lambda c, s: c.dh.tolist(), part="horizontal"),
    ResidualColumn("point_redundancy", "Redundancy", "redundancy", "", "0.00", EVERYWHERE,
                   lambda r, s: r.point_redundancy.tolist(), present=_has_reliability),
    ResidualColumn("point_statistic", "Point test", "point test", "", "0.00", CELLS,
                   lambda r, s: r.point_statistic.tolist(), present=_has_reliability,
                   part="horizontal"),
    ResidualColumn("point_critical", "Critical", "critical", "", "0.00", CELLS,
                   lambda r, s: point_criticals(r), present=_has_reliability,
                   part="horizontal"),
    # the round of data snooping whose test the verdict rests on (1 = the full fit)
    ResidualColumn("snooping_round", "Round", "round", "", "0", EVERYWHERE,
                   lambda r, s: [int(v) for v in r.snooping_round],
                   present=lambda r: r.redundancy is not None and r.snooping_round is not None,
                   part="horizontal"),
    ResidualColumn("verdict", "Verdict", "verdict", "", "@", EVERYWHERE,
                   lambda r, s: verdicts(r), lambda c, s: [CHECK] * len(c), part="horizontal"),
    # a site calibration's vertical adjustment (dV): its own statistics and data snooping
    ResidualColumn("vertical_standardized", "V std. residual", "V std. res.", "", "0.00",
                   ("json", "text", "sheet"), _vertical("standardized"),
                   present=_has_vertical, model_only=True, part="vertical"),
    ResidualColumn("vertical_redundancy", "V redundancy", "V redundancy", "", "0.00",
                   EVERYWHERE, _vertical("redundancy"), present=_has_vertical,
                   model_only=True, part="vertical"),
    ResidualColumn("vertical_point_statistic", "V point test", "V point test", "", "0.00",
                   CELLS, _vertical("point_statistic"), present=_has_vertical,
                   model_only=True, part="vertical"),
    ResidualColumn("vertical_point_critical", "V critical", "V critical", "", "0.00", CELLS,
                   lambda r, s: vertical_criticals(r), present=_has_vertical,
                   model_only=True, part="vertical"),
    ResidualColumn("vertical_mdb", "V MDB", "V MDB", "length", COORDINATE, EVERYWHERE,
                   _vertical("mdb"), present=_has_vertical, model_only=True, part="vertical"),
    ResidualColumn("vertical_snooping_round", "V round", "V round", "", "0", EVERYWHERE,
                   _vertical_rounds, present=_has_vertical, model_only=True, part="vertical"),
    ResidualColumn("vertical_verdict", "V verdict", "V verdict", "", "@", EVERYWHERE,
                   lambda r, s: vertical_verdicts(r), present=_has_vertical,
                   model_only=True, part="vertical"),
    # the JSON rows' detail: per-coordinate arrays and the point test as an object
    ResidualColumn("robust_weight", "Robust weight", "weight", "", "0.000", ("json",),
                   lambda r, s: [float(v) for v in r.robust["weights"]],
                   present=lambda r: r.robust is not None, part="horizontal"),
    ResidualColumn("redundancy", "Redundancy (X, Y, Z)", "r", "", "0.00", ("json",),
                   _padded("redundancy"), present=_has_reliability, part="horizontal"),
    ResidualColumn("w", "w (X, Y, Z)", "w", "", "0.00", ("json",), _padded("w"),
                   present=_has_reliability, part="horizontal"),
    ResidualColumn("point_test", "Point test", "point test", "", "0.00", ("json",),
                   _point_tests, present=_has_reliability, part="horizontal"),
    ResidualColumn("mdb", "MDB (X, Y, Z)", "MDB", "length", COORDINATE, ("json",),
                   _padded("mdb"), present=_has_reliability, part="horizontal"),
    ResidualColumn("mdb_effect", "Effect of the MDB", "MDB effect", "", "0.000000", ("json",),
                   _mdb_effect, present=lambda r: r.mdb_effect()[1] is not None,
                   part="horizontal"),
    # a site calibration's vertical adjustment: its own point test
    ResidualColumn("vertical_point_test", "V point test", "V point test", "", "0.00", ("json",),
                   lambda r, s: _vertical_point_tests(r), present=_has_vertical,
                   model_only=True, part="vertical"),
)

BY_KEY = {c.key: c for c in COLUMNS}


def shown_in(front_end: str, columns: Sequence[ResidualColumn] | None = None) -> list:
    """The columns ``front_end`` shows, in table order."""
    return [c for c in (COLUMNS if columns is None else columns) if front_end in c.shown]


def table(result: FitResidualSource, front_end: str, settings: dict | None = None, *,
          check: bool = False
          ) -> tuple[list, list]:
    """(columns, rows) of ``front_end``'s residual table: a row per common point (with
    ``check``, a row per check point instead); a :attr:`ResidualColumn.model_only`
    column the result has not is left out."""
    columns = [c for c in shown_in(front_end)
               if not (c.model_only and c.present is not None and not c.present(result))]
    if check:
        data = [c.check_column(result.check, settings) for c in columns]
        n = len(result.check)
    else:
        data = [c.column(result, settings) for c in columns]
        n = result.n_common
    return columns, [[col[k] for col in data] for k in range(n)]


def json_rows(result: FitResidualSource, *, check: bool = False) -> list[dict]:
    """The JSON residual rows (check points: the columns a check point has)."""
    columns = [c for c in shown_in("json")
               if (c.check is not None or not check)
               and (c.present is None or c.present(result))]
    if check:
        data = [c.check_column(result.check) for c in columns]
        n = len(result.check)
    else:
        data = [c.column(result) for c in columns]
        n = result.n_common
    return [{c.key: col[k] for c, col in zip(columns, data)} for k in range(n)]
