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

import numpy as np

from .checkpoints import CheckPoints, check_points
from .errors import GeometryError, InputError
from .geometry import centre, centring_reused, check_geometry
from .limits import check_fit_ranges
from .matching import Pairing, find_pairs
from .models import ModelSpec
from .pair_estimator import PairEstimator, Solution, _parametrization
from .parameters import parameter_values
from .points import PointSet
from .result import ANGULAR, PAPER_FORM_MISSING, FitResult
from .robust import reweighted
from .rotations import CONVENTIONS
from .solvers import METHODS
from .solvers.closed_form import handedness
from .solvers.estimate import estimate, point_weights
from .solvers.gauss_helmert import ErrorModel
from .solvers.rodrigues import check_supported
from .statistical_tests import (
    DEFAULT_ALPHA,
    DEFAULT_ALPHA0,
    DEFAULT_BETA0,
    Snooping,
    _iterative_snooping,
    _nan_as_zero,
    global_test,
    noncentrality,
    snooping,
)
from .stats import UNCONTROLLED_REDUNDANCY, adjust, point_redundancy, propagate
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
        notes=[*job[2], *notes, *check.notes()], target_coords=Q,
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
