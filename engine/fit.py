"""``fit``: pair the points, check the geometry, estimate, and compute the statistics.

Data flows one way: point sets -> pairing -> solver -> statistics -> FitResult.

Examples
--------
>>> from engine.points import PointSet
>>> import numpy as np
>>> src = PointSet.from_array([[0, 0, 0], [10, 0, 0], [0, 10, 0], [0, 0, 10]], names="abcd")
>>> dst = PointSet.from_array(src.coords + [100.0, 200.0, 300.0], names="abcd")
>>> r = fit(src, dst, model="rigid")
>>> np.round(r.transform.translation, 9).tolist(), round(r.rms, 12)
([100.0, 200.0, 300.0], 0.0)
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from . import downdate
from .checkpoints import CheckPoints, check_points
from .errors import GeometryError, InputError
from .geometry import centre, centring_reused, check_geometry
from .limits import check_fit_ranges
from .matching import Pairing, find_pairs
from .models import ModelSpec
from .points import PointSet
from .result import ANGULAR, PAPER_FORM_MISSING, FitResult, parameter_values
from .robust import reweighted
from .rotations import CONVENTIONS
from .solvers import METHODS
from .solvers.affine import AffineParametrization
from .solvers.closed_form import handedness
from .solvers.estimate import estimate, point_weights
from .solvers.gauss_helmert import ErrorModel, solve_gauss_helmert
from .solvers.gauss_newton import SimilarityParametrization
from .solvers.rodrigues import check_supported
from .stats import UNCONTROLLED_REDUNDANCY, adjust, point_redundancy, propagate
from .testing import (
    DEFAULT_ALPHA,
    DEFAULT_ALPHA0,
    DEFAULT_BETA0,
    global_test,
    noncentrality,
    point_critical,
    tau_critical,
    w_critical,
)
from .units import factor as unit_factor
from .units import likely_mix_up


def fit(source: PointSet, target: PointSet, model: str = "similarity", method: str = "svd", *,
        match: str = "name", known=(), tolerance: float | None = None, seed: int = 0,
        ignore_case: bool = False, pairing: Pairing | None = None,
        fixed_scale: float | None = None, locked=(),
        use_weights: bool = True, convention: str = "position_vector",
        outlier_threshold: float | None = None, sigma0_apriori: float | None = None,
        alpha: float = DEFAULT_ALPHA, alpha0: float = DEFAULT_ALPHA0,
        beta0: float = DEFAULT_BETA0, robust: str | None = None,
        units: dict | None = None, every: tuple[PointSet, PointSet] | None = None,
        notes: Sequence[str] = ()) -> FitResult:
    """Estimate the transformation from ``source`` (measured) to ``target`` (reference).

    Parameters
    ----------
    source, target : PointSet
        Measured and reference points.
    model : {"rigid", "similarity", "affine", "translation", "helmert2d"}
    method : {"svd", "rodrigues", "iterative", "lsq"}
        Estimator. Whatever it is, the statistics come from the rigorous
        model linearised at its estimate.
    match : {"name", "distance", "free"}
        How common points are found (see :func:`engine.matching.find_pairs`).
    known : iterable of (str, str)
        Extra known pairs (measured name, reference name) for distance matching.
    tolerance : float, optional
        Matching tolerance in coordinate units.
    seed : int
        Seed of free matching.
    ignore_case : bool
        Compare names trimmed and case-insensitively.
    pairing : Pairing, optional
        Common points found beforehand; overrides ``match``.
    fixed_scale : float, optional
        Hold the similarity scale at this value.
    locked : iterable of str
        Parameters held at zero (``tx, ty, tz, rx, ry, rz``), e.g.
        ``("rx", "ry")`` for a rotation about Z only.
    use_weights : bool
        Use the points' weights (sigmas) when present.
    convention : {"position_vector", "coordinate_frame"}
        Sign convention of the reported Helmert angles.
    outlier_threshold : float, optional
        Flag points whose standardized residual exceeds this instead of by the
        point test (None: the test decides).
    sigma0_apriori : float, optional
        A-priori standard deviation of unit weight; default 1 when the points
        carry sigmas (weights), else unknown (Pope's tau-test, no global test).
    alpha : float
        Level of the global model test.
    alpha0, beta0 : float
        Level and power of data snooping (Baarda's B-method).
    robust : {None, "none", "huber", "danish"}
        Iteratively reweighted estimation (see :mod:`engine.robust`); the tests
        then run on the final, reweighted solution.
    units : dict, optional
        The tables' units, ``{"measured": "ft", "reference": "m", "results": "m"}``:
        the measured coordinates (and sigmas) are converted to the reference unit
        before matching and the fit, and the result keeps the units.
    every : (PointSet, PointSet), optional
        Every point of both tables, those left out of the fit included: the
        points in both and left out of ``source`` or ``target`` are the check
        points of the result.
    notes : sequence of str
        What the caller decided on the way (rows not read), kept with the result.

    Returns
    -------
    FitResult

    Raises
    ------
    InputError, GeometryError, MatchError
    """
    source, every, notes = converted(source, units, every, notes)
    with centring_reused():  # the point sets are centred once, wherever they are needed
        return _fit(source, target, model, method, match, known, tolerance, seed, ignore_case,
                    pairing, fixed_scale, locked, use_weights, convention, outlier_threshold,
                    sigma0_apriori, alpha, alpha0, beta0, robust,
                    job=(units or None, every, list(notes)))


def converted(source: PointSet, units: dict | None, every=None, notes: Sequence[str] = ()
              ) -> tuple[PointSet, tuple | None, list]:
    """``source`` (and the measured table of ``every``) in the reference unit of ``units``,
    and ``notes`` with the conversion noted first."""
    f = unit_factor(units.get("measured"), units.get("reference")) if units else 1.0
    if f == 1.0:
        return source, every, list(notes)
    note = (f"measured coordinates converted from {units['measured']} to "
            f"{units['reference']} (x {f:g}) before the fit")
    every = None if every is None else (every[0].scaled(f), every[1])
    return source.scaled(f), every, [note, *notes]


def _fit(source, target, model, method, match, known, tolerance, seed, ignore_case, pairing,
         fixed_scale, locked, use_weights, convention, outlier_threshold, sigma0_apriori,
         alpha, alpha0, beta0, robust, job=(None, None, ())) -> FitResult:
    """The body of :func:`fit`."""
    spec = checked_request(model, method, convention, fixed_scale=fixed_scale, locked=locked)
    check_fit_ranges(tolerance=tolerance, fixed_scale=fixed_scale,
                     outlier_threshold=outlier_threshold, sigma0_apriori=sigma0_apriori,
                     alpha=alpha, alpha0=alpha0, beta0=beta0)
    if pairing is None:
        pairing = find_pairs(source, target, match, spec=spec, known=known, tolerance=tolerance,
                             seed=seed, ignore_case=ignore_case)
    P = _taken(source.coords, pairing.source_index)
    Q = _taken(target.coords, pairing.target_index)
    w = _pair_weights(source, target, pairing) if use_weights else None
    errors = _error_model(source, target, pairing) if use_weights else None
    wp = point_weights(w)  # one weight per point, for the geometry checks

    warnings = check_geometry(P, wp, spec)
    _check_handedness(P, Q, wp, spec)
    warnings += _unit_warnings(P, Q, wp, spec)
    first = estimate(P, Q, w, spec, method)
    transform, iterations, history = first.transform, first.iterations, first.history
    notes = list(pairing.notes)
    if w is not None and w.ndim == 2 and errors is None:
        notes.append("per-axis sigmas: the estimate is refined by weighted least squares with a "
                     "weight per coordinate")
    if errors is None and w is not None and source.weights is not None:
        # relative weights of the measured points: the pair's variance 1/w_s scales with s^2,
        # which moves no estimate; reweighted at the fitted scale and rotation
        for _ in range(MAX_REWEIGHT):
            scale = _overall_scale(transform)
            w_new = _pair_weights(source, target, pairing, scale=scale,
                                  rotation=transform.matrix / scale)
            changed = not np.allclose(w_new, w, rtol=1e-12, atol=0.0)
            w = w_new
            if not changed:
                break
            again = estimate(P, Q, w, spec, method)
            transform, iterations, history = again.transform, again.iterations, again.history
    estimator = PairEstimator(P, Q, w, errors, spec, method)
    if errors is None:
        solution = Solution(transform, _parametrization(P, Q, w, spec, transform), w)
    else:
        solution = estimator.solve(start=transform)
        transform, w = solution.transform, solution.weights
        notes.append(GAUSS_HELMERT_NOTE if errors.source is not None else COVARIANCE_NOTE)

    warnings += _scale_unit_warning(transform, spec)
    if sigma0_apriori is None and w is not None and all(
            ps.from_sigmas for ps in (source, target) if ps.weights is not None):
        sigma0_apriori = 1.0  # weights from stated sigmas: sigma0 is unitless, 1 a priori
    lam = noncentrality(alpha0, beta0)
    robust_info, factor, test_sigma0 = None, None, sigma0_apriori
    if robust not in (None, "none"):
        solution, robust_info = reweighted(estimator.solve, solution, robust, sigma0_apriori,
                                           lam)
        transform = solution.transform
        iterations = robust_info["iterations"]
        factor = robust_info["weights"]
        test_sigma0 = robust_info["scale"]  # the tests take the robust scale as sigma0
    param = solution.param
    if spec.name == "affine":
        if not transform.has_paper_form:
            warnings.append(PAPER_FORM_MISSING)
        elif np.linalg.det(transform.matrix) < 0 and not any(
                w.startswith("weak geometry") for w in warnings):
            warnings.append("the affine matrix has a negative determinant: the two sets have "
                            "opposite handedness (one is mirrored)")
    adjustment = adjust(param, w, sigma0_apriori=test_sigma0, lambda0=lam, factor=factor)
    axes = spec.free_rotation_axes if spec.name in ("rigid", "similarity") else ()

    def values_of(T):
        return parameter_values(T, spec.name, convention, axes)

    values = values_of(transform)
    angle_rows = getattr(param, "angle_rows", None)
    std, value_names, value_cov, value_jacobian = propagate(
        values_of, param, adjustment.cov, ANGULAR, full=True, names=list(values),
        exact=angle_rows(convention) if angle_rows is not None else None)
    if spec.fixed_scale is not None:  # shown as a value, but not estimated
        std = {k: v for k, v in std.items() if k not in ("scale", "ds_ppm")}
    tests = snooping(adjustment, spec.dims, alpha0, beta0)

    residuals = _full_residuals(adjustment.residuals)
    ds = np.sqrt(np.einsum("ij,ij->i", residuals[:, :spec.dims], residuals[:, :spec.dims]))
    z = _largest_standardized(adjustment.standardized)
    rounds = Snooping.single(adjustment, tests)
    if outlier_threshold is None:
        if robust_info is None:
            rounds = _iterative_snooping(estimator, spec, solution, adjustment, tests,
                                         sigma0_apriori, alpha0, beta0)
            if rounds.note:
                warnings.append(rounds.note)
        outliers = rounds.flags
    else:
        outliers = _nan_as_zero(z) > outlier_threshold
    warnings += _uncontrolled(adjustment.redundancy, pairing, target, spec)
    if adjustment.dof == 0:
        warnings.append("no redundancy (as many equations as parameters): the fit is exact "
                        "and sigma0, standard deviations and outlier tests are undefined")

    check = CheckPoints.none() if job[1] is None else check_points(
        transform, *job[1], source, target, ignore_case=ignore_case, dims=spec.dims)
    return FitResult(
        model=spec.name, method=method, match=pairing.mode, spec=spec, transform=transform,
        source_names=_taken(source.names, pairing.source_index),
        target_names=_taken(target.names, pairing.target_index),
        how=pairing.how, residuals=residuals, ds=ds,
        rms=float(np.sqrt(np.mean(ds * ds))) if len(ds) else float("nan"),
        sum_sq=float(ds @ ds), sigma0=adjustment.sigma0, dof=adjustment.dof,
        values=values, std=std, standardized=z, outliers=outliers,
        outlier_threshold=outlier_threshold, unmatched_source=pairing.unmatched_source,
        unmatched_target=pairing.unmatched_target, convention=convention,
        iterations=iterations, history=history, warnings=[*pairing.warnings, *warnings],
        weighted=w is not None,
        notes=[*job[2], *notes, *check.notes()], source_coords=P, target_coords=Q,
        sigma0_apriori=sigma0_apriori, alpha=alpha, alpha0=alpha0, beta0=beta0,
        global_test=(global_test(adjustment.vtpv, adjustment.dof, sigma0_apriori, alpha)
                     if sigma0_apriori is not None else None),
        redundancy=adjustment.redundancy, w=adjustment.w, w_kind=tests["w_kind"],
        w_critical=tests["w_critical"], point_statistic=rounds.statistic,
        point_critical=tests["point_critical"], mdb=adjustment.mdb,
        point_test_critical=rounds.critical, snooping_round=rounds.round,
        snooping=rounds.summary(sigma0_apriori, alpha),
        covariance=(value_names, value_cov),
        centroid=centroid_parameters(param, adjustment.cov, transform),
        robust=robust_info, units=job[0],
        check=check,
        _standardized_components=adjustment.standardized, _parametrization=param,
        _qxx=adjustment.qxx, _weights=w, _value_jacobian=value_jacobian,
        _parameter_cov=adjustment.cov)


def checked_request(model: str, method: str, convention: str = "position_vector", *,
                    fixed_scale: float | None = None, locked=()) -> ModelSpec:
    """The model spec of a fit request, after checking that model, method and convention
    go together (before any matching work is done).

    Raises
    ------
    InputError
    """
    spec = ModelSpec.build(model, fixed_scale=fixed_scale, locked=locked)
    if method not in METHODS:
        raise InputError(f"unknown method {method!r}: choose one of {', '.join(METHODS)}")
    if method in ("rodrigues", "iterative"):
        check_supported(spec, method)
    if convention not in CONVENTIONS:
        raise InputError(f"unknown convention {convention!r}: choose one of "
                         f"{', '.join(CONVENTIONS)}")
    return spec


MAX_SNOOPING_ROUNDS = 20
# Above this many points data snooping flags in one pass. A round is an elimination now,
# not a refit, but it still tests every point (O(n)), and good points rejected by chance
# grow with n (about 0.55 % at the default levels), so one point at a time costs O(n^2):
# at 5,000 points 44 rounds take about 20 times the fit itself.
ONE_AT_A_TIME_MAX_POINTS = 2000

GAUSS_HELMERT_NOTE = ("the measured points carry sigmas: Gauss-Helmert estimate with errors "
                      "in both sets, a 3x3 weight matrix (S_t + s^2 R S_s R^T)^-1 per point")
COVARIANCE_NOTE = ("the reference points carry covariances: weighted least squares with a "
                   "3x3 weight matrix S_t^-1 per point")


@dataclass
class Solution:
    """An estimate on the pairs: the transform, its linearisation for the statistics and
    the points' own weights (None, (n,), (n, 3), or blocks (n, d, d))."""

    transform: object
    param: object
    weights: np.ndarray | None


class PairEstimator:
    """The one way the pairs (or a subset of them) are estimated: by ``method`` with the
    weights ``w``, or, with an error model (sigmas of the measured points, covariances),
    by the Gauss-Helmert model with full 3x3 covariances. ``factor`` (robust weight
    factors per point) divides the points' covariances."""

    def __init__(self, P, Q, w, errors: ErrorModel | None, spec: ModelSpec, method: str):
        self.P, self.Q, self.w, self.errors, self.spec, self.method = P, Q, w, errors, spec, method

    def solve(self, keep=None, factor=None, start=None) -> Solution:
        P, Q, w, spec = self.P, self.Q, self.w, self.spec
        if keep is not None:
            P, Q, w = P[keep], Q[keep], None if w is None else w[keep]
        scaled = _scaled(w, factor)
        if self.errors is None:
            T = estimate(P, Q, scaled, spec, self.method).transform
            return Solution(T, _parametrization(P, Q, w, spec, T), w)
        errors = self.errors if keep is None else self.errors.subset(keep)
        if factor is not None:
            errors = errors.scaled(1.0 / factor)
        centring = point_weights(scaled)
        if start is None:
            start = estimate(P, Q, scaled, spec, self.method).transform
        gh = solve_gauss_helmert(lambda T: _parametrization(P, Q, centring, spec, T), errors,
                                 start, spec.dims)
        own = gh.weights if factor is None else gh.weights / factor[:, None, None]
        return Solution(gh.transform, gh.param, own)


def _scaled(w, factor):
    """Weights ``w`` (any layout, or None: equal) times a factor per point."""
    if factor is None:
        return w
    if w is None:
        return np.asarray(factor, dtype=float)
    return w * factor.reshape((-1,) + (1,) * (np.ndim(w) - 1))


def _error_model(source: PointSet, target: PointSet, pairing: Pairing) -> ErrorModel | None:
    """The points' covariances when the Gauss-Helmert model is needed: the measured points
    carry sigmas, or a set has covariances (correlated coordinates); else None."""
    cs, ct = source.point_covariance, target.point_covariance
    if cs is not None and not source.from_sigmas and ct is None:
        return None  # relative weights of the measured points alone weigh the pairs
    if cs is None and (ct is None or target.covariance is None):
        return None
    return ErrorModel(None if cs is None else cs[pairing.source_index],
                      None if ct is None else ct[pairing.target_index])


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
    def single(cls, adjustment, tests) -> Snooping:
        """One round: the full adjustment's tests."""
        n = len(adjustment.residuals)
        stats = (adjustment.sigma0, adjustment.vtpv, adjustment.dof)
        return cls(np.asarray(tests["outlier"], dtype=bool).copy(),
                   np.asarray(adjustment.point_statistic, dtype=float).copy(),
                   np.full(n, tests["point_critical"]), np.ones(n, dtype=int), stats, stats)

    def summary(self, sigma0_apriori, alpha) -> dict:
        """The first and the final round's sigma0 and global test (for the JSON)."""
        def one(number, stats):
            sigma0, vtpv, dof = stats
            return {"round": number, "sigma0": sigma0, "dof": dof,
                    "global_test": (global_test(vtpv, dof, sigma0_apriori, alpha)
                                    if sigma0_apriori is not None else None)}
        return {"rounds": self.rounds, "first_round": one(1, self.first),
                "final_round": one(self.rounds, self.final)}


def _iterative_snooping(estimator: PairEstimator, spec, solution: Solution, adjustment, tests,
                        sigma0_apriori, alpha0, beta0) -> Snooping:
    """Baarda's data snooping of the fit (:func:`snooping_rounds`), each round's
    adjustment from :class:`SnoopingRounds`; a round whose points no longer determine
    the model ends it."""
    n = len(adjustment.residuals)
    if n > ONE_AT_A_TIME_MAX_POINTS:
        # one blunder hardly moves a fit of this many points: one pass flags them all
        return Snooping.single(adjustment, tests)
    lam = noncentrality(alpha0, beta0)
    adjustments = SnoopingRounds(estimator, spec, solution, adjustment, sigma0_apriori, lam)

    def without(k, keep):
        try:
            check_geometry(estimator.P[keep], point_weights(
                None if estimator.w is None else estimator.w[keep]), spec)
            return adjustments.without(k, keep)
        except GeometryError:
            return None

    out = snooping_rounds(adjustment, tests, spec.dims, alpha0, beta0, without)
    out.downdates, out.refits = adjustments.downdates, adjustments.refits
    return out


def snooping_rounds(adjustment, tests, dims: int, alpha0: float, beta0: float,
                    without) -> Snooping:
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
    (:func:`engine.downdate.eliminate`); when the eliminations have moved the estimate
    beyond its linearisation (:func:`engine.downdate.nonlinearity` above
    :data:`~engine.downdate.RELINEARISE_TOLERANCE`), or the point cannot be eliminated,
    the round is a refit on the points kept, which becomes the new linearisation."""

    def __init__(self, estimator: PairEstimator, spec: ModelSpec, solution: Solution,
                 adjustment, sigma0_apriori, lambda0: float, step: str | None = None):
        self.estimator = estimator
        self.sigma0_apriori, self.lambda0 = sigma0_apriori, lambda0
        step = SNOOPING_STEP if step is None else step
        self.curvature = _curvature(estimator, spec)
        self.state = (downdate.start(solution.param, solution.weights, adjustment,
                                     curvature=self.curvature, lambda0=lambda0)
                      if step == "downdate" and solution.param.n_params
                      and _least_squares(estimator) else None)
        self.downdates = self.refits = 0

    def without(self, k: int, keep: np.ndarray):
        """The adjustment of the points ``keep`` (the current ones without ``k``)."""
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
    :class:`engine.downdate.Curvature`): the weights move with it when the measured points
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


def snooping(adjustment, dims: int, alpha0: float, beta0: float) -> dict:
    """Critical values and verdicts of data snooping for an adjustment."""
    apriori = adjustment.sigma0_apriori is not None
    dof = adjustment.dof
    w_crit = w_critical(alpha0) if apriori else tau_critical(alpha0, dof)
    p_crit = point_critical(dims, dof, alpha0, beta0, apriori) if dof > 0 else float("nan")
    with np.errstate(invalid="ignore"):
        outlier = _nan_as_zero(adjustment.point_statistic) > p_crit
    return {"w_kind": "w" if apriori else "tau", "w_critical": w_crit,
            "point_critical": p_crit, "outlier": outlier}


def centroid_parameters(param, cov: np.ndarray, transform) -> dict:
    """Translation about the centroid of the measured points (Molodensky-Badekas):
    ``target = c + t_c + s R (source - c)``, with its standard deviations; ``param`` is
    linearised at ``transform``."""
    c = param.mu_p
    t_c = transform.apply(c) - c
    D = param.point_jacobian(c[None])[0]  # t_c = T(c) - c
    var = np.einsum("iu,uv,iv->i", D, cov, D) if param.n_params else np.zeros(3)
    std = np.sqrt(np.clip(var, 0.0, None)) if np.isfinite(var).all() else var
    names = ("tx", "ty", "tz")
    return {"centroid": c.tolist(), "values": dict(zip(names, t_c.tolist())),
            "std": dict(zip(names, std.tolist())),
            "note": "target = centroid + t + s R (source - centroid); the rotation and scale "
                    "are those of the transformation"}


def _nan_as_zero(a: np.ndarray) -> np.ndarray:
    """``a`` with NaN (an untestable point) as 0; infinities stay (unlike nan_to_num,
    which costs several times more on the small arrays of a fit)."""
    return np.where(np.isnan(a), 0.0, a)


def _largest_standardized(standardized: np.ndarray) -> np.ndarray:
    """Largest absolute standardized component per point; NaN where none is testable."""
    a = np.abs(standardized)
    z = a[:, 0]
    for k in range(1, a.shape[1]):
        z = np.fmax(z, a[:, k])  # fmax skips NaN; all NaN gives NaN
    return z


UNCONTROLLED_LISTED = 5


def _uncontrolled(redundancy, pairing, target, spec) -> list[str]:
    """Name the points whose redundancy is near 0: an error there goes into the parameters."""
    if redundancy is None or not len(redundancy):
        return []
    r = point_redundancy(redundancy)
    weak = np.flatnonzero(r < UNCONTROLLED_REDUNDANCY)
    if len(weak) == 0 or len(weak) == len(r) and len(r) * spec.dims <= spec.n_free:
        return []  # no redundancy at all is said elsewhere
    names = [target.names[pairing.target_index[k]] for k in weak[:UNCONTROLLED_LISTED]]
    more = f" and {len(weak) - UNCONTROLLED_LISTED} more" if len(weak) > UNCONTROLLED_LISTED else ""
    return [f"uncontrolled point{'s' if len(weak) > 1 else ''} {', '.join(names)}{more}: "
            f"redundancy below {UNCONTROLLED_REDUNDANCY:g}, so an error there goes into the "
            "parameters without showing in the residuals; add common points around them"]


def _parametrization(P, Q, w, spec: ModelSpec, transform):
    """The rigorous linearisation of ``spec`` at ``transform`` (for the statistics)."""
    if spec.name == "affine":
        return AffineParametrization(P, Q, w, transform)
    return SimilarityParametrization(P, Q, w, spec, transform)


def _taken(values, index: np.ndarray):
    """``values[index]`` (an array, or names as a tuple), without copying work when
    ``index`` is simply every position in order (the usual case of name matching)."""
    identity = len(index) == len(values) and (
        len(index) == 0 or (index[0] == 0 and index[-1] == len(index) - 1
                            and bool((index[1:] > index[:-1]).all())))  # n distinct, in order
    if isinstance(values, np.ndarray):
        if not identity:
            return values[index]
        view = values.view()
        view.flags.writeable = False  # the caller's own array: never written through
        return view
    if identity:
        return tuple(values)  # a tuple is returned as it is
    return tuple(map(values.__getitem__, index))


def _full_residuals(v: np.ndarray) -> np.ndarray:
    """Residuals (n, 3) from the adjustment's (computed in the centred frame, so exact
    far from the origin); a plane model's heights, which it does not fit, are NaN."""
    if v.shape[1] == 3:
        return v
    return np.column_stack([v, np.full(len(v), np.nan)])


def _check_handedness(P, Q, w, spec: ModelSpec) -> None:
    if spec.name == "helmert2d":
        dims = 2
    elif spec.name in ("rigid", "similarity") and len(spec.free_rotation_axes) == 3:
        dims = 3
    else:
        return
    # the arrays themselves in 3D, so the fit's centring is reused
    _, pc = centre(P if dims == P.shape[1] else P[:, :dims], w)
    _, qc = centre(Q if dims == Q.shape[1] else Q[:, :dims], w)
    if handedness(pc, qc, w)["mirror"]:
        raise GeometryError(
            "the two point sets have opposite handedness (one is a mirror image of the "
            "other), so no rotation can fit them: swap two axes (e.g. X and Y) of one set, "
            "or negate one axis, and run again")


def _unit_warnings(P, Q, w, spec: ModelSpec) -> list[str]:
    """Warn when a model without scale meets sets whose sizes differ (mm against m)."""
    if spec.estimates_scale or spec.name == "affine" or len(P) < 2:
        return []
    _, pc = centre(P, w)
    _, qc = centre(Q, w)
    spread_p, spread_q = np.sqrt(np.sum(pc ** 2)), np.sqrt(np.sum(qc ** 2))
    if spread_p == 0 or abs(spread_q / spread_p - 1.0) <= 0.05:
        return []
    ratio = spread_q / spread_p / spec.held_scale
    mix = likely_mix_up(ratio)
    guess = (f"they look like the measured set in {mix[0]} and the reference in {mix[1]}: give "
             "each table its unit" if mix else "are the units different (e.g. mm and m)? "
             "Give each table its unit")
    return [f"the reference set is {spread_q / spread_p:.4g} times the size of the measured set, "
            f"but the {spec.name} model keeps scale {spec.held_scale:g}: {guess}, or use "
            "the similarity model"]


def _scale_unit_warning(transform, spec: ModelSpec) -> list[str]:
    """Warn when an estimated scale is a ratio of units (0.001: measured in mm, reference in
    m): the scale then stands for a unit mix-up, not for the instrument or the datum."""
    if not spec.estimates_scale and spec.name != "affine":
        return []
    scale = _overall_scale(transform)
    mix = likely_mix_up(scale)
    if mix is None:
        return []
    return [f"the fitted scale {scale:.6g} is close to the ratio of {mix[0]} to {mix[1]}: if the "
            f"measured coordinates are in {mix[0]} and the reference in {mix[1]}, give each "
            "table its unit, so that a rigid fit is possible and the scale shows only what "
            "the instrument or datum adds"]


MAX_REWEIGHT = 5


def _overall_scale(transform) -> float:
    """The transform's scale (an affine's mean linear scale, ``|det A|^(1/3)``)."""
    scale = getattr(transform, "scale", None)
    if scale is None:
        scale = abs(float(np.linalg.det(transform.matrix))) ** (1.0 / 3.0)
    return float(scale)


def _pair_weights(source: PointSet, target: PointSet, pairing: Pairing, scale: float = 1.0,
                  rotation: np.ndarray | None = None):
    """Weights of the pairs: the misclosure ``target - s R source`` has the variance
    ``sigma_t^2 + s^2 sigma_s^2``, so ``w = 1 / (1/w_t + s^2 / w_s)``; per-axis source
    variances are carried through the rotation (the diagonal of ``R diag(σ²) Rᵀ``)."""
    ws = None if source.weights is None else source.weights[pairing.source_index]
    wt = None if target.weights is None else target.weights[pairing.target_index]
    if ws is None and wt is None:
        return None
    per_axis = (ws is not None and ws.ndim == 2) or (wt is not None and wt.ndim == 2)
    shape = (len(pairing.source_index), 3) if per_axis else (len(pairing.source_index),)
    var = np.zeros(shape)
    if ws is not None:
        vs = 1.0 / ws
        if vs.ndim == 2 and rotation is not None:
            vs = vs @ (rotation ** 2).T
        var = var + scale * scale * (vs[:, None] if per_axis and vs.ndim == 1 else vs)
    if wt is not None:
        vt = 1.0 / wt
        var = var + (vt[:, None] if per_axis and vt.ndim == 1 else vt)
    return 1.0 / var
