"""``fit``: pair the points, check the geometry, estimate, and compute the statistics.

Data flows one way: point sets -> pairing -> solver -> statistics -> FitResult.

Examples
--------
>>> from coordfit.engine.points import PointSet
>>> import numpy as np
>>> src = PointSet.from_array([[0, 0, 0], [10, 0, 0], [0, 10, 0], [0, 0, 10]], names="abcd")
>>> dst = PointSet.from_array(src.coords + [100.0, 200.0, 300.0], names="abcd")
>>> r = fit(src, dst, model="rigid")
>>> np.round(r.transform.translation, 9).tolist(), round(r.rms, 12)
([100.0, 200.0, 300.0], 0.0)
"""
from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace

import numpy as np

from .checkpoints import CheckPoints, check_points
from .errors import GeometryError, InputError
from .fit_options import Matching, Observations, Tests, grouped
from .frames import GRS80, Frame, LocalFrame, looks_geocentric
from .geometry import centre, centring_reused, check_geometry
from .limits import check_fit_ranges
from .matching import Pairing, find_pairs
from .models import ModelSpec
from .pair_estimator import PairEstimator, Solution, _parametrization
from .parameters import parameter_values
from .points import PointSet, refuse_partial_use
from .result import ANGULAR, PAPER_FORM_MISSING, FitResult
from .robust import RobustInfo, reweighted
from .rotations import CONVENTIONS
from .solvers import METHODS
from .solvers.closed_form import handedness
from .solvers.estimate import estimate, point_weights
from .solvers.gauss_helmert import ErrorModel
from .solvers.normal import Linearisation
from .solvers.rodrigues import check_supported
from .statistical_tests import (
    Snooping,
    SnoopingTests,
    _iterative_snooping,
    _nan_as_zero,
    global_test,
    noncentrality,
    snooping,
)
from .stats import UNCONTROLLED_REDUNDANCY, Adjustment, adjust, point_redundancy, propagate
from .transform import Transform
from .units import factor as unit_factor
from .units import likely_mix_up


def fit(source: PointSet, target: PointSet, model: str = "similarity", method: str = "svd", *,
        matching: Matching | None = None, observations: Observations | None = None,
        tests: Tests | None = None, fixed_scale: float | None = None,
        locked: Iterable[str] = (), convention: str = "position_vector",
        every: tuple[PointSet, PointSet] | None = None, notes: Sequence[str] = (),
        frame: Frame | None = None, **options: object) -> FitResult:
    """Estimate the transformation from ``source`` (measured) to ``target`` (reference).

    Parameters
    ----------
    source, target : PointSet
        Measured and reference points.
    model : {"rigid", "similarity", "affine", "translation", "helmert2d"}
    method : {"svd", "rodrigues", "iterative", "lsq"}
        Estimator. Whatever it is, the statistics come from the rigorous
        model linearised at its estimate.
    matching : Matching, optional
        Which points pair up: ``match``, ``known``, ``tolerance``, ``seed``,
        ``ignore_case``, ``pairing`` (see :class:`coordfit.engine.fit_options.Matching`).
    observations : Observations, optional
        How the coordinates are taken: ``units``, ``use_weights``, ``robust`` (see
        :class:`coordfit.engine.fit_options.Observations`).
    tests : Tests, optional
        The statistical tests: ``alpha``, ``alpha0``, ``beta0``, ``sigma0_apriori``,
        ``outlier_threshold`` (see :class:`coordfit.engine.fit_options.Tests`).
    fixed_scale : float, optional
        Hold the similarity scale at this value.
    locked : iterable of str
        Parameters held at zero (``tx, ty, tz, rx, ry, rz``), e.g.
        ``("rx", "ry")`` for a rotation about Z only.
    convention : {"position_vector", "coordinate_frame"}
        Sign convention of the reported Helmert angles.
    every : (PointSet, PointSet), optional
        Every point of both tables, those left out of the fit included: the
        points in both and left out of ``source`` or ``target`` are the check
        points of the result.
    notes : sequence of str
        What the caller decided on the way (rows not read), kept with the result.
    frame : Frame, optional
        The tables' CRSs (:func:`coordfit.engine.site.frames.frame_of`), the points
        already in its geocentric coordinates: the result's PROJ pipeline goes from the
        measured CRS to the reference CRS. Whenever the reference is geocentric (its
        CRS, or without one every point 6,300-6,400 km from the origin, which a note
        says), the residuals are also given as dE, dN, dU in the local frame at the
        reference centroid.
    **options
        The fields of the three groups as keywords of their own (``match="free"``,
        ``units={...}``, ``alpha0=0.01``, ...), as the settings schema passes them; a
        group is given one way or the other.

    Returns
    -------
    FitResult

    Raises
    ------
    InputError, GeometryError, MatchError
    TypeError
        An unknown keyword, or a group's field given both ways.
    """
    groups = grouped(options, matching=matching, observations=observations, tests=tests)
    matching, observations, tests = groups["matching"], groups["observations"], groups["tests"]
    for ps in (source, target):
        refuse_partial_use(ps, model)
    source, every, notes = converted(source, observations.units, every, notes)
    with centring_reused():  # the point sets are centred once, wherever they are needed
        result = _fit(source, target, model, method, matching, observations, tests,
                      fixed_scale, locked, convention,
                      job=(observations.units or None, every, list(notes)))
    return framed(result, frame)


def framed(result: FitResult, frame: Frame | None) -> FitResult:
    """``result`` with its frame: the CRSs of ``frame``, and the local east-north-up frame
    at the reference centroid when the reference is geocentric (its CRS says so, or every
    reference point lies 6,300-6,400 km from the origin: GRS80 then).

    Examples
    --------
    >>> P = np.array([[4157222.5, 664789.3, 4774952.1], [4149043.3, 688836.4, 4778632.2],
    ...               [4172803.5, 690340.1, 4758129.8], [4177148.4, 642997.6, 4760764.8]])
    >>> r = fit(PointSet.from_array(P), PointSet.from_array(P + 0.01), model="translation")
    >>> r.local_frame.how, r.enu.shape
    ('recognised', (4, 3))
    """
    if result.model == "helmert2d" or result.target_coords is None or not result.n_common:
        return result if frame is None else replace(result, frame=frame)
    ellipsoid = None if frame is None else frame.reference_ellipsoid
    local = None
    if ellipsoid is not None:
        local = LocalFrame.at(result.target_coords, ellipsoid)
    elif looks_geocentric(result.target_coords):
        local = LocalFrame.at(result.target_coords, GRS80, how="recognised")
    if local is None:
        return result if frame is None else replace(result, frame=frame)
    return replace(result, frame=replace(frame or Frame(), local=local),
                   check=result.check.in_frame(local), notes=[*result.notes, local.note()])


def converted(source: PointSet, units: dict[str, str | None] | None,
              every: tuple[PointSet, PointSet] | None = None, notes: Sequence[str] = ()
              ) -> tuple[PointSet, tuple[PointSet, PointSet] | None, list[str]]:
    """``source`` (and the measured table of ``every``) in the reference unit of ``units``,
    and ``notes`` with the conversion noted first."""
    f = unit_factor(units.get("measured"), units.get("reference")) if units else 1.0
    if f == 1.0 or not units:
        return source, every, list(notes)
    note = (f"measured coordinates converted from {units['measured']} to "
            f"{units['reference']} (x {f:g}) before the fit")
    every = None if every is None else (every[0].scaled(f), every[1])
    return source.scaled(f), every, [note, *notes]


def _fit(source: PointSet, target: PointSet, model: str, method: str, matching: Matching,
         observations: Observations, tests: Tests, fixed_scale: float | None,
         locked: Iterable[str], convention: str, job: _Job = (None, None, ())) -> FitResult:
    """The body of :func:`fit`: matching, estimate, statistics, result."""
    spec = checked_request(model, method, convention, fixed_scale=fixed_scale, locked=locked)
    check_fit_ranges(tolerance=matching.tolerance, fixed_scale=fixed_scale,
                     outlier_threshold=tests.outlier_threshold,
                     sigma0_apriori=tests.sigma0_apriori, alpha=tests.alpha,
                     alpha0=tests.alpha0, beta0=tests.beta0)
    pairs = _matched(source, target, spec, matching, observations.use_weights)
    found = _estimated(pairs, source, target, spec, method, observations, tests)
    stats = _statistics(pairs, found, target, spec, convention, tests)
    return _result(pairs, found, stats, source, target, spec, method, matching, tests,
                   convention, job)


@dataclass
class _Pairs:
    """The common points of a fit: their pairing, coordinates, weights (per pair, and one
    per point for the geometry checks), the points' error model, and the warnings of the
    geometry checks."""

    pairing: Pairing
    P: np.ndarray
    Q: np.ndarray
    w: np.ndarray | None
    errors: ErrorModel | None
    warnings: list[str]
    in_order: tuple[bool, bool] = (False, False)  # each index is every point of its set, in order


# what the caller of a fit adds to its result: the units, every point of both tables (for
# the check points) and the notes
_Job = tuple["dict[str, str | None] | None", "tuple[PointSet, PointSet] | None",
              "Sequence[str]"]


def _matched(source, target, spec: ModelSpec, matching: Matching, use_weights: bool) -> _Pairs:
    """The pairs of ``source`` and ``target``, checked for their geometry and units."""
    pairing = matching.pairing
    if pairing is None:
        pairing = find_pairs(source, target, matching.match, spec=spec, known=matching.known,
                             tolerance=matching.tolerance, seed=matching.seed,
                             ignore_case=matching.ignore_case)
    in_order = (_every_in_order(pairing.source_index, len(source)),
                _every_in_order(pairing.target_index, len(target)))
    P = _taken(source.coords, pairing.source_index, in_order[0])
    Q = _taken(target.coords, pairing.target_index, in_order[1])
    w = _pair_weights(source, target, pairing) if use_weights else None
    errors = _error_model(source, target, pairing) if use_weights else None
    wp = point_weights(w)  # one weight per point, for the geometry checks

    warnings = check_geometry(P, wp, spec)
    _check_handedness(P, Q, wp, spec)
    warnings += _unit_warnings(P, Q, wp, spec)
    return _Pairs(pairing, P, Q, w, errors, warnings, in_order)


@dataclass
class _Estimated:
    """The estimate on the pairs, from the method through the reweightings (relative
    weights of the measured points, Gauss-Helmert, robust): the transform, the solution
    the statistics linearise, the weights (``w``) and robust factors they use, and the
    a-priori sigma0 of the result and of the tests (the robust scale, when robust)."""

    transform: Transform
    iterations: int | None
    history: list
    estimator: PairEstimator
    solution: Solution
    w: np.ndarray | None
    notes: list
    warnings: list
    sigma0_apriori: float | None
    test_sigma0: float | None
    robust_info: RobustInfo | None
    factor: np.ndarray | None


def _estimated(pairs: _Pairs, source, target, spec: ModelSpec, method: str,
               observations: Observations, tests: Tests) -> _Estimated:
    """The estimate of ``pairs`` by ``method`` and the reweightings the weights ask for."""
    P, Q, w, errors, pairing = pairs.P, pairs.Q, pairs.w, pairs.errors, pairs.pairing
    first = estimate(P, Q, w, spec, method)
    transform, iterations, history = first.transform, first.iterations, first.history
    notes = list(pairing.notes)
    warnings = []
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

    warnings += scale_unit_warnings(transform, spec)
    sigma0_apriori = tests.sigma0_apriori
    if sigma0_apriori is None and w is not None and all(
            ps.from_sigmas for ps in (source, target) if ps.weights is not None):
        sigma0_apriori = 1.0  # weights from stated sigmas: sigma0 is unitless, 1 a priori
    lam = noncentrality(tests.alpha0, tests.beta0)
    robust_info, factor, test_sigma0 = None, None, sigma0_apriori
    robust = observations.robust
    if robust not in (None, "none"):
        solution, robust_info = reweighted(estimator.solve, solution, robust, sigma0_apriori,
                                           lam)
        # errors in both sets: the own weights move with the estimate, so take them there
        transform, w = solution.transform, solution.weights
        iterations = robust_info["iterations"]
        factor = robust_info["weights"]
        test_sigma0 = robust_info["scale"]  # the tests take the robust scale as sigma0
    if spec.name == "affine":
        if not transform.has_paper_form:
            warnings.append(PAPER_FORM_MISSING)
        elif np.linalg.det(transform.matrix) < 0 and not any(
                w.startswith("weak geometry") for w in [*pairs.warnings, *warnings]):
            warnings.append("the affine matrix has a negative determinant: the two sets have "
                            "opposite handedness (one is mirrored)")
    return _Estimated(transform, iterations, history, estimator, solution, w, notes, warnings,
                      sigma0_apriori, test_sigma0, robust_info, factor)


@dataclass
class _Statistics:
    """The statistics of an estimate: the adjustment, the reported values with their
    standard deviations and covariance, the residuals, the tests and the verdicts of data
    snooping, and the warnings they give."""

    adjustment: Adjustment
    values: dict
    std: dict
    value_names: list
    value_cov: np.ndarray
    value_jacobian: np.ndarray
    tests: SnoopingTests
    residuals: np.ndarray
    ds: np.ndarray
    z: np.ndarray
    rounds: Snooping
    outliers: np.ndarray
    warnings: list


def _statistics(pairs: _Pairs, found: _Estimated, target, spec: ModelSpec, convention: str,
                tests: Tests) -> _Statistics:
    """The adjustment of ``found``, its values' propagation and the tests."""
    param, transform = found.solution.param, found.transform
    lam = noncentrality(tests.alpha0, tests.beta0)
    adjustment = adjust(param, found.w, sigma0_apriori=found.test_sigma0, lambda0=lam,
                        factor=found.factor)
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
    verdicts = snooping(adjustment, spec.dims, tests.alpha0, tests.beta0)

    residuals = _full_residuals(adjustment.residuals)
    ds = np.sqrt(np.einsum("ij,ij->i", residuals[:, :spec.dims], residuals[:, :spec.dims]))
    z = _largest_standardized(adjustment.standardized)  # type: ignore[arg-type]  # a full adjustment's
    warnings = []
    if tests.outlier_threshold is None and found.robust_info is None:
        rounds = _iterative_snooping(found.estimator, spec, found.solution, adjustment,
                                     verdicts, found.sigma0_apriori, tests.alpha0, tests.beta0)
        if rounds.note:
            warnings.append(rounds.note)
    else:
        rounds = Snooping.single(adjustment, verdicts)
    if tests.outlier_threshold is None:
        outliers = rounds.flags
    else:
        outliers = _nan_as_zero(z) > tests.outlier_threshold
    warnings += _uncontrolled(adjustment.redundancy, pairs.pairing, target, spec)
    if adjustment.dof == 0:
        warnings.append("no redundancy (as many equations as parameters): the fit is exact "
                        "and sigma0, standard deviations and outlier tests are undefined")
    return _Statistics(adjustment, values, std, value_names, value_cov, value_jacobian,
                       verdicts, residuals, ds, z, rounds, outliers, warnings)


def _result(pairs: _Pairs, found: _Estimated, stats: _Statistics, source, target,
            spec: ModelSpec, method: str, matching: Matching, tests: Tests, convention: str,
            job: _Job) -> FitResult:
    """The :class:`FitResult` of a fit, its check points included."""
    pairing, transform, adjustment = pairs.pairing, found.transform, stats.adjustment
    sigma0_apriori, rounds, ds = found.sigma0_apriori, stats.rounds, stats.ds
    check = CheckPoints.none() if job[1] is None else check_points(
        transform, *job[1], source, target, ignore_case=matching.ignore_case, dims=spec.dims)
    return FitResult(
        model=spec.name, method=method, match=pairing.mode, spec=spec, transform=transform,
        source_names=_taken(source.names, pairing.source_index, pairs.in_order[0]),
        target_names=_taken(target.names, pairing.target_index, pairs.in_order[1]),
        how=pairing.how, residuals=stats.residuals, ds=ds,
        rms=float(np.sqrt(np.add.reduce(ds * ds) / len(ds))) if len(ds) else float("nan"),
        sum_sq=float(ds @ ds), sigma0=adjustment.sigma0, dof=adjustment.dof,
        values=stats.values, std=stats.std, standardized=stats.z, outliers=stats.outliers,
        outlier_threshold=tests.outlier_threshold, unmatched_source=pairing.unmatched_source,
        unmatched_target=pairing.unmatched_target, convention=convention,
        iterations=found.iterations, history=found.history,
        warnings=[*pairing.warnings, *pairs.warnings, *found.warnings, *stats.warnings],
        weighted=found.w is not None,
        notes=[*job[2], *found.notes, *check.notes()], target_coords=pairs.Q,
        sigma0_apriori=sigma0_apriori, alpha=tests.alpha, alpha0=tests.alpha0,
        beta0=tests.beta0,
        global_test=(global_test(adjustment.vtpv, adjustment.dof, sigma0_apriori, tests.alpha)
                     if sigma0_apriori is not None else None),
        redundancy=adjustment.redundancy, w=adjustment.w, w_kind=stats.tests["w_kind"],
        w_critical=stats.tests["w_critical"], point_statistic=rounds.statistic,
        point_critical=stats.tests["point_critical"], mdb=adjustment.mdb,
        point_test_critical=rounds.critical, snooping_round=rounds.round,
        snooping=rounds.summary(sigma0_apriori, tests.alpha),
        covariance=(stats.value_names, stats.value_cov),
        centroid=centroid_parameters(found.solution.param, adjustment.cov, transform),
        robust=found.robust_info, units=job[0],
        check=check,
        _standardized_components=adjustment.standardized,
        _parametrization=found.solution.param,
        _qxx=adjustment.qxx, _weights=found.w, _value_jacobian=stats.value_jacobian,
        _parameter_cov=adjustment.cov)


def checked_request(model: str, method: str, convention: str = "position_vector", *,
                    fixed_scale: float | None = None, locked: Iterable[str] = ()) -> ModelSpec:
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


GAUSS_HELMERT_NOTE = ("the measured points carry sigmas: Gauss-Helmert estimate with errors "
                      "in both sets, a 3x3 weight matrix (S_t + s^2 R S_s R^T)^-1 per point")
COVARIANCE_NOTE = ("the reference points carry covariances: weighted least squares with a "
                   "3x3 weight matrix S_t^-1 per point")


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


def centroid_parameters(param: Linearisation, cov: np.ndarray, transform: Transform
                        ) -> dict[str, object]:
    """Translation about the centroid of the measured points (Molodensky-Badekas):
    ``target = c + t_c + s R (source - c)``, with its standard deviations; ``param`` is
    linearised at ``transform``."""
    c = param.mu_p
    t_c = transform.apply(c) - c
    D = param.point_jacobian(c[None])[0]  # t_c = T(c) - c
    var = np.einsum("iu,uv,iv->i", D, cov, D) if param.n_params else np.zeros(3)
    std = np.sqrt(np.maximum(var, 0.0)) if np.isfinite(var).all() else var  # np.clip at 0
    names = ("tx", "ty", "tz")
    return {"centroid": c.tolist(), "values": dict(zip(names, t_c.tolist())),
            "std": dict(zip(names, std.tolist())),
            "note": "target = centroid + t + s R (source - centroid); the rotation and scale "
                    "are those of the transformation"}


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


def _every_in_order(index: np.ndarray, n: int) -> bool:
    """Whether ``index`` is simply every position of ``n`` in order (the usual case of name
    matching)."""
    return len(index) == n and (
        n == 0 or (index[0] == 0 and index[-1] == n - 1
                   and bool((index[1:] > index[:-1]).all())))  # n distinct, in order


def _taken(values, index: np.ndarray, identity: bool | None = None):
    """``values[index]`` (an array, or names as a tuple), without copying work when
    ``index`` is simply every position in order (``identity``, when the caller knows)."""
    if identity is None:
        identity = _every_in_order(index, len(values))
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


def scale_unit_warnings(transform: Transform, spec: ModelSpec) -> list[str]:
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
