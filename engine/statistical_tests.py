"""The statistical tests of an adjustment, in one place: the global test, Baarda's w or
Pope's tau per coordinate, the point test, their critical values, and the rounds of data
snooping.

* Global model test (GNU Gama's test on the reference standard deviation):
  ``T = vᵀPv / σ0²`` against the χ² distribution with the degrees of freedom,
  two-sided at level ``alpha``.
* Data snooping per coordinate: Baarda's w-test (σ0 known a priori, normal
  distribution, Baarda 1968) or Pope's τ-test (σ0 estimated, τ distribution,
  Pope 1976), at level ``alpha0``.
* Per point (JAG3D's multi-dimensional test): ``T = v_kᵀ Q_vv,k⁻¹ v_k / (d σ0²)``
  over the point's d×d block of Q_vv, against F(d, ∞) a priori or
  F(d, dof − d) a posteriori, at the level ``alpha_d`` that gives it the same
  non-centrality ``λ0`` (and so the same power ``beta0``) as the 1-D test
  (Baarda's B-method).
* Minimal detectable bias of a coordinate: ``∇ = σ_i sqrt(λ0 / r_i)``.
* Data snooping in rounds (:func:`_iterative_snooping`): the point with the largest
  rejected point test is flagged and the tests repeated without it; each round's
  adjustment comes from :class:`SnoopingRounds`, by the closed-form elimination of
  :mod:`coordfit.engine.downdate` or a refit.

The statistics tested here (w or τ, the point statistic, the redundancy numbers and the
minimal detectable biases) are computed with the adjustment, point block by point
block, in :func:`coordfit.engine.stats.statistics_of`.

Examples
--------
>>> round(noncentrality(0.001, 0.80), 2)
17.07
>>> round(w_critical(0.001), 3)
3.291
>>> round(tau_critical(0.001, 8), 3)
2.541
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TypedDict

import numpy as np

from . import downdate
from .errors import GeometryError
from .geometry import check_geometry
from .models import ModelSpec
from .pair_estimator import PairEstimator, Solution
from .quantiles import (  # the critical values, here with the tests that use them
    global_bounds,
    noncentrality,
    point_critical,
    tau_critical,
    w_critical,
)
from .solvers.estimate import point_weights
from .stats import Adjustment, adjust


class SnoopingTests(TypedDict):
    """The critical values and verdicts :func:`snooping` gives."""

    w_kind: str
    w_critical: float
    point_critical: float
    outlier: np.ndarray

def global_test(vtpv: float, dof: int, sigma0_apriori: float, alpha: float) -> dict | None:
    """The global model test, or None without redundancy.

    Examples
    --------
    >>> g = global_test(10.0, 8, 1.0, 0.05)
    >>> g["passed"], round(g["lower"], 3), round(g["upper"], 3)
    (True, 2.18, 17.535)
    """
    if dof < 1:
        return None
    lower, upper = global_bounds(dof, alpha)
    statistic = vtpv / sigma0_apriori ** 2
    return {"statistic": statistic, "dof": dof, "alpha": alpha, "lower": lower, "upper": upper,
            "variance_ratio": statistic / dof, "passed": bool(lower <= statistic <= upper),
            "test": "chi-square of vTPv / sigma0_apriori^2, two-sided"}


MAX_SNOOPING_ROUNDS = 20
# Above this many points data snooping flags in one pass. A round is an elimination now,
# not a refit, but it still tests every point (O(n)), and good points rejected by chance
# grow with n (about 0.55 % at the default levels), so one point at a time costs O(n^2):
# at 5,000 points 44 rounds take about 20 times the fit itself.
ONE_AT_A_TIME_MAX_POINTS = 2000


@dataclass
class Snooping:
    """The verdicts of data snooping and the statistics they rest on, per point: the point
    test's statistic and critical value of the round that rejected the point (for the
    others the final round's), and that round's number (1 = the full adjustment).
    ``first`` and ``final`` hold each of those rounds' ``(sigma0, vTPv, dof)``."""

    flags: np.ndarray
    statistic: np.ndarray
    critical: np.ndarray
    round: np.ndarray
    first: tuple
    final: tuple
    rounds: int = 1
    note: str = ""
    downdates: int = 0  # rounds eliminated in closed form
    refits: int = 0     # rounds re-estimated (re-linearised)

    @classmethod
    def single(cls, adjustment: Adjustment, tests: SnoopingTests) -> Snooping:
        """One round: the full adjustment's tests."""
        n = len(adjustment.residuals)
        stats = (adjustment.sigma0, adjustment.vtpv, adjustment.dof)
        return cls(np.asarray(tests["outlier"], dtype=bool).copy(),
                   np.asarray(adjustment.point_statistic, dtype=float).copy(),
                   np.full(n, tests["point_critical"]), np.ones(n, dtype=int), stats, stats)

    def summary(self, sigma0_apriori: float | None, alpha: float) -> dict[str, object]:
        """The first and the final round's sigma0 and global test (for the JSON)."""
        def one(number, stats):
            sigma0, vtpv, dof = stats
            return {"round": number, "sigma0": sigma0, "dof": dof,
                    "global_test": (global_test(vtpv, dof, sigma0_apriori, alpha)
                                    if sigma0_apriori is not None else None)}
        return {"rounds": self.rounds, "first_round": one(1, self.first),
                "final_round": one(self.rounds, self.final)}


def _iterative_snooping(estimator: PairEstimator, spec: ModelSpec, solution: Solution,
                        adjustment: Adjustment, tests: SnoopingTests,
                        sigma0_apriori: float | None, alpha0: float, beta0: float) -> Snooping:
    """Baarda's data snooping of the fit (:func:`snooping_rounds`), each round's
    adjustment from :class:`SnoopingRounds`; a round whose points no longer determine
    the model ends it."""
    n = len(adjustment.residuals)
    if n > ONE_AT_A_TIME_MAX_POINTS:
        # one blunder hardly moves a fit of this many points: one pass flags them all
        return Snooping.single(adjustment, tests)
    rounds = SnoopingRounds(estimator, spec, solution, adjustment, sigma0_apriori,
                            noncentrality(alpha0, beta0))

    def without(k, keep):
        try:
            check_geometry(estimator.P[keep], point_weights(
                None if estimator.w is None else estimator.w[keep]), spec)
            return rounds.without(k, keep)
        except GeometryError:
            return None

    out = snooping_rounds(adjustment, tests, spec.dims, alpha0, beta0, without)
    out.downdates, out.refits = rounds.downdates, rounds.refits
    return out


def snooping_rounds(adjustment: Adjustment, tests: SnoopingTests, dims: int, alpha0: float,
                    beta0: float, without: Callable[[int, np.ndarray], Adjustment | None]
                    ) -> Snooping:
    """Baarda's data snooping, one point at a time: the point with the largest rejected
    test is flagged, the test is repeated without it, until no test rejects. The result
    keeps every point (flagged, never removed); each point keeps the statistics of the
    round that decided it.

    Parameters
    ----------
    adjustment, tests
        The full adjustment and its :func:`snooping` tests (round 1).
    dims : int
        Observations per point.
    without : callable
        ``without(k, keep)``: the adjustment of the points ``keep`` (the current ones
        without the point ``k`` just flagged), or None when they cannot be adjusted
        (snooping ends there).
    """
    out = Snooping.single(adjustment, tests)
    n = len(out.flags)
    flags = np.zeros(n, dtype=bool)
    stat, crit = out.statistic.copy(), float(tests["point_critical"])

    def settle(number):  # the points not flagged keep this round's values
        out.flags = flags
        open_ = ~flags
        out.statistic[open_], out.critical[open_], out.round[open_] = stat[open_], crit, number
        out.rounds = number
        return out

    for number in range(1, MAX_SNOOPING_ROUNDS + 1):
        with np.errstate(invalid="ignore"):
            rejected = ~flags & (_nan_as_zero(stat) > crit)
        if not rejected.any():
            return settle(number)
        k = int(np.argmax(np.where(rejected, stat, -np.inf)))
        flags[k] = True
        out.statistic[k], out.critical[k], out.round[k] = stat[k], crit, number
        keep = ~flags
        sub = without(k, keep)
        if sub is None or sub.dof <= dims:
            return settle(number)
        stat = np.full(n, np.nan)
        stat[keep] = sub.point_statistic
        crit = snooping(sub, dims, alpha0, beta0)["point_critical"]
        out.final = (sub.sigma0, sub.vtpv, sub.dof)
    number = MAX_SNOOPING_ROUNDS + 1
    with np.errstate(invalid="ignore"):
        rest = ~flags & (_nan_as_zero(stat) > crit)
    out.statistic[rest], out.critical[rest], out.round[rest] = stat[rest], crit, number
    flags |= rest
    settle(number)
    out.note = (f"data snooping stopped after {MAX_SNOOPING_ROUNDS} rounds; the "
                f"{int(rest.sum())} points still rejected then are flagged as well")
    return out


# How each snooping round's adjustment is found: "downdate" eliminates the flagged point
# from the current adjustment in closed form and refits only when the linearisation no
# longer holds (engine.downdate); "refit" re-estimates and re-adjusts every round (the
# textbook way, kept as the reference the downdate is tested against).
SNOOPING_STEP = "downdate"


class SnoopingRounds:
    """The adjustments of the snooping rounds, each without the points flagged so far.

    The fast step eliminates the newly flagged point from the current adjustment
    (:func:`coordfit.engine.downdate.eliminate`); when the eliminations have moved the estimate
    beyond its linearisation (:func:`coordfit.engine.downdate.nonlinearity` above
    :data:`~coordfit.engine.downdate.RELINEARISE_TOLERANCE`), or the point cannot be eliminated,
    the round is a refit on the points kept, which becomes the new linearisation. The
    elimination's start is set up at the first round (a fit that rejects no point needs
    none)."""

    def __init__(self, estimator: PairEstimator, spec: ModelSpec, solution: Solution,
                 adjustment: Adjustment, sigma0_apriori: float | None, lambda0: float,
                 step: str | None = None):
        self.estimator, self.spec = estimator, spec
        self.solution, self.adjustment = solution, adjustment
        self.sigma0_apriori, self.lambda0 = sigma0_apriori, lambda0
        self.step = SNOOPING_STEP if step is None else step
        self.started = False
        self.state: downdate.Elimination | None = None
        self.downdates = self.refits = 0

    def _start(self) -> None:
        self.started = True
        self.curvature = _curvature(self.estimator, self.spec)
        solution = self.solution
        if self.step == "downdate" and solution.param.n_params and _least_squares(
                self.estimator):
            self.state = downdate.start(solution.param, solution.weights, self.adjustment,
                                        curvature=self.curvature, lambda0=self.lambda0)

    def without(self, k: int, keep: np.ndarray) -> Adjustment:
        """The adjustment of the points ``keep`` (the current ones without ``k``)."""
        if not self.started:
            self._start()
        if self.state is not None:
            tolerance = downdate.RELINEARISE_TOLERANCE
            nxt = downdate.eliminate(self.state, k, tolerance)
            if nxt is not None and downdate.nonlinearity(nxt) <= tolerance:
                self.state = nxt
                self.downdates += 1
                return nxt.adjustment
        sol = self.estimator.solve(keep=keep)
        sub = adjust(sol.param, sol.weights, sigma0_apriori=self.sigma0_apriori,
                     lambda0=self.lambda0)
        self.refits += 1
        if self.state is not None:
            self.state = downdate.start(sol.param, sol.weights, sub, np.flatnonzero(keep),
                                        curvature=self.curvature, lambda0=self.lambda0)
        return sub


def _curvature(estimator: PairEstimator, spec: ModelSpec) -> downdate.Curvature:
    """How the pairs' adjustment moves with its estimate (see
    :class:`coordfit.engine.downdate.Curvature`): the weights move with it when the measured points
    carry errors (Gauss-Helmert); the Jacobian's column space does unless the model is
    linear in its parameters (translation, helmert2d as ``[a -b; b a]``, affine, a
    similarity without rotation)."""
    errors = estimator.errors
    source = None if errors is None else errors.source
    linear = source is None and (spec.name in ("translation", "helmert2d", "affine")
                                 or not spec.free_rotation_axes)
    turns = (not linear and errors is None and spec.name in ("rigid", "similarity")
             and not spec.locked_translation_axes
             and (estimator.w is None or np.ndim(estimator.w) == 1))
    return downdate.Curvature(linear=linear, turns=turns, source_covariance=source)


def _least_squares(estimator: PairEstimator) -> bool:
    """Whether the estimator's refits are the least-squares optimum, which an elimination
    gives: every method but the Rodrigues closed form (exact only without noise), which
    is least squares only where it is refined (weights per axis, errors in both sets)
    or not used (affine)."""
    return (estimator.method != "rodrigues" or estimator.spec.name == "affine"
            or estimator.errors is not None
            or (estimator.w is not None and np.ndim(estimator.w) == 2))


def snooping(adjustment: Adjustment, dims: int, alpha0: float, beta0: float) -> SnoopingTests:
    """Critical values and verdicts of data snooping for an adjustment."""
    apriori = adjustment.sigma0_apriori is not None
    dof = adjustment.dof
    w_crit = w_critical(alpha0) if apriori else tau_critical(alpha0, dof)
    p_crit = point_critical(dims, dof, alpha0, beta0, apriori) if dof > 0 else float("nan")
    with np.errstate(invalid="ignore"):
        outlier = _nan_as_zero(adjustment.point_statistic) > p_crit
    return {"w_kind": "w" if apriori else "tau", "w_critical": w_crit,
            "point_critical": p_crit, "outlier": outlier}


def _nan_as_zero(a: np.ndarray) -> np.ndarray:
    """``a`` with NaN (an untestable point) as 0; infinities stay (unlike nan_to_num,
    which costs several times more on the small arrays of a fit)."""
    return np.where(np.isnan(a), 0.0, a)
