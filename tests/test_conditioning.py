"""Point statistics with ill-conditioned point covariances, against a 50-digit reference.

A point's 3x3 covariance (``sigma_x, sigma_y, sigma_z`` with ``sigma_xy, sigma_xz,
sigma_yz``, or the misclosure covariance ``M = Σ_t + B Σ_s Bᵀ`` of errors in both sets)
may be positive definite and still ill-conditioned: a point known to a millimetre across a
line of sight and to a metre along it. The statistics that weigh such a point in its
strongly weighted directions (``P Q_vv P``, ``Q_vv⁻¹``) must not lose them to the
weakly weighted ones.

The reference is written here without coordfit code, in mpmath at 50 digits:

* the weighted least-squares optimum of the condition ``q - e_t = B (p - e_s) + t``,
  Gauss-Newton on the whitened misclosures ``L⁻¹ f`` (``L Lᵀ = M``, both differentiated
  numerically, so the derivative of ``M`` is in);
* the statistics at a linearisation (the fit's estimate, or that optimum): the weights
  ``P_k = M_k⁻¹``, the design ``A`` at the corrected source points ``p̂ = p - e_s``
  (``e_s = -Σ_s Bᵀ M⁻¹ f``), ``Q_vv,k = M_k - A_k (Aᵀ P A)⁻¹ A_kᵀ``, and from it the
  definitions of :mod:`coordfit.engine.stats`: the redundancy numbers ``diag(Q_vv,k P_k)``,
  Baarda's ``w_i = (P v)_i / (σ0 sqrt((P Q_vv P)_ii))`` (Pope's τ with the estimated σ0),
  the minimal detectable bias ``σ0 sqrt(λ0 / (P Q_vv P)_ii)`` and the point test
  ``v_kᵀ Q_vv,k⁻¹ v_k / (d σ0²)`` a priori, ``(Ω_k / d) / ((vᵀPv - Ω_k) / (dof - d))``
  a posteriori.

The residuals are compared with the optimum's; the statistics with the reference's at the
fit's own estimate (its transform and residuals), since far from the origin the estimate
is only known to the rounding of the coordinates (about 1e-9 m at 5,500 km), 1e-5 of a
0.1 mm sigma. ``Q_vv`` itself is not part of a result: it is checked
through the three statistics that take it (``diag(Q_vv P)``, ``diag(P Q_vv P)`` and
``Q_vv⁻¹``).
"""
from __future__ import annotations

from dataclasses import dataclass

import mpmath as mp
import numpy as np
import pytest
from scipy import stats as sps

from coordfit.engine.fit import fit
from coordfit.engine.points import PointSet
from coordfit.engine.rotations import rotvec_to_matrix
from coordfit.engine.transform import Helmert2DTransform, SimilarityTransform

from reference_lsq import _rot, numeric_jacobian

mp.mp.dps = 50

ALPHA0, BETA0 = 0.001, 0.80          # the fit's defaults
VALUES, STATISTICS = 1e-9, 1e-6      # the floors: values, and test statistics
EPS = np.finfo(float).eps
UTM = np.array([500_000.0, 5_500_000.0, 300.0])


def values_floor(kappa: float) -> float:
    """The floor of the values (redundancy numbers, minimal detectable biases) at a
    covariance condition ``kappa``: 1e-9, or what the covariance's float entries leave.

    A rounding of the entries moves the smallest eigenvalue by up to ``kappa eps / 2``
    relative, so nothing computed from them in double precision (the fit's weights
    ``M⁻¹`` first of all) knows the strongly weighted directions better; a minimal
    detectable bias goes with the root of it. At condition 1e8 that is 5.6e-9.

    Examples
    --------
    >>> values_floor(1e6), round(values_floor(1e8), 10)
    (1e-09, 5.6e-09)
    """
    return float(max(VALUES, kappa * EPS / 4))


def mpf(x) -> mp.mpf:
    return mp.mpf(repr(float(x)))


def mpmatrix(a) -> mp.matrix:
    return mp.matrix([[mpf(c) for c in row] for row in np.atleast_2d(a)])


def reference_lambda0() -> mp.mpf:
    """``λ0 = (z_{1-α0/2} + z_β0)²``, the bias the 1-D test detects with power β0."""
    return (mp.sqrt(2) * (mp.erfinv(1 - mpf(ALPHA0)) + mp.erfinv(2 * mpf(BETA0) - 1))) ** 2


# ---------------------------------------------------------------- the reference
@dataclass
class Reference:
    """50-digit statistics of a linearisation, as floats per point and coordinate."""

    residuals: np.ndarray
    redundancy: np.ndarray
    w: np.ndarray
    mdb: np.ndarray
    point_statistic: np.ndarray
    sigma0: float
    dof: int


def _angles(R: np.ndarray) -> tuple[float, float, float]:
    """``(rx, ry, rz)`` of ``R = Rx(rx) Ry(ry) Rz(rz)`` (a start for the optimum)."""
    return (float(np.arctan2(-R[1, 2], R[2, 2])), float(np.arcsin(np.clip(R[0, 2], -1, 1))),
            float(np.arctan2(-R[0, 1], R[0, 0])))


def _covariances(cov, n, d):
    return [None] * n if cov is None else [mpmatrix(c)[:d, :d] if d < 3 else mpmatrix(c)
                                          for c in cov]


def _misclosure_covariance(B, Ss, St, d):
    """``M = Σ_t + B Σ_s Bᵀ`` (d x d)."""
    M = mp.zeros(d, d) if St is None else St
    return M if Ss is None else M + B * Ss * B.T


def reference_optimum(model: str, start, P, Q, cov_source, cov_target, locked=(),
                      iterations: int = 40):
    """The least-squares optimum of ``Σ fᵀ M⁻¹ f`` from the transform ``start``: its
    matrix ``B`` (d x 3, mpmath) and its misclosures ``f = q - B p - t`` (n, d, mpmath)."""
    matrix, t0 = np.asarray(start.matrix, dtype=float), np.asarray(start.translation)
    if model == "helmert2d":
        d, free = 2, ["a", "b", "tx", "ty"]
        x = {"a": mpf(matrix[0, 0]), "b": mpf(matrix[1, 0]), "tx": mpf(t0[0]),
             "ty": mpf(t0[1])}
    else:
        d = 3
        scale = float(np.cbrt(np.linalg.det(matrix)))
        x = dict(zip(("rx", "ry", "rz"), map(mpf, _angles(matrix / scale))))
        x.update(tx=mpf(t0[0]), ty=mpf(t0[1]), tz=mpf(t0[2]), s=mpf(scale))
        for k in locked:
            x[k] = mp.mpf(0)
        free = [k for k in ("tx", "ty", "tz", "rx", "ry", "rz", "s")
                if k not in locked and not (k == "s" and model == "rigid")]

    def transform(vals):
        if model == "helmert2d":
            return (mp.matrix([[vals["a"], -vals["b"], 0], [vals["b"], vals["a"], 0]]),
                    mp.matrix([vals["tx"], vals["ty"]]))
        return (vals["s"] * _rot(vals["rx"], vals["ry"], vals["rz"]),
                mp.matrix([vals["tx"], vals["ty"], vals["tz"]]))

    n = len(P)
    Pm, Qm = [mpmatrix(p).T for p in P], [mpmatrix(q[:d]).T for q in Q]
    Ss, St = _covariances(cov_source, n, 3), _covariances(cov_target, n, d)
    fixed = None if cov_source is not None else [mp.cholesky(M) for M in St]

    def misclosures(vals):
        B, t = transform(vals)
        return B, [Qm[k] - B * Pm[k] - t for k in range(n)]

    def whitened(vals):
        B, f = misclosures(vals)
        r = []
        for k in range(n):
            L = fixed[k] if fixed else mp.cholesky(_misclosure_covariance(B, Ss[k], St[k], d))
            r.extend(mp.lu_solve(L, f[k]))
        return r

    for _ in range(iterations):
        J, r = numeric_jacobian(whitened, x, free)
        step = mp.lu_solve(J.T * J, J.T * r)
        for i, k in enumerate(free):
            x[k] -= step[i]
        # the forward differences (h = 1e-25) leave steps of about 1e-29
        if max(abs(s) / max(1, abs(x[k])) for s, k in zip(step, free)) < mp.mpf("1e-24"):
            break
    return misclosures(x)


def _design(model: str, B, p, locked):
    """The rows ``d(B p + t) / dθ`` (d x u) at the point ``p`` for the model's free
    parameters, taken as increments at ``B``: the translations not locked, a small
    rotation ``ω × (B p)`` and a scale ``B p`` (helmert2d: ``a``, ``b``, ``tx``, ``ty``
    of ``[a -b; b a]``)."""
    if model == "helmert2d":
        return mp.matrix([[p[0], -p[1], 1, 0], [p[1], p[0], 0, 1]])
    y = B * p
    cols = [[1 if i == a else 0 for i in range(3)]
            for a, k in enumerate(("tx", "ty", "tz")) if k not in locked]
    cols += [[0, -y[2], y[1]], [y[2], 0, -y[0]], [-y[1], y[0], 0]]  # e_a × (B p)
    if model == "similarity":
        cols.append([y[0], y[1], y[2]])
    return mp.matrix(cols).T


def reference_statistics(model: str, B, f, P, cov_source, cov_target, sigma0_apriori,
                         locked=(), weights=None) -> Reference:
    """The statistics of the linearisation at the matrix ``B`` (d x 3) with the
    misclosures ``f`` (n of d, mpmath) (see the module's docstring). ``weights`` (n of
    d x d, mpmath) replace ``M⁻¹`` (to take the weights a fit took)."""
    n, d = len(P), B.rows
    Pm = [mpmatrix(p).T for p in P]
    Ss, St = _covariances(cov_source, n, 3), _covariances(cov_target, n, d)
    M = [_misclosure_covariance(B, Ss[k], St[k], d) for k in range(n)]
    W = [Mk ** -1 for Mk in M] if weights is None else weights
    if weights is not None:
        M = [Wk ** -1 for Wk in W]
    corrected = [Pm[k] if Ss[k] is None else Pm[k] + Ss[k] * B.T * W[k] * f[k]
                 for k in range(n)]                                   # p - e_s
    A = [_design(model, B, p, locked) for p in corrected]
    u = A[0].cols
    N = mp.zeros(u, u)
    for k in range(n):
        N += A[k].T * W[k] * A[k]
    Qxx = N ** -1
    vtpv = sum((f[k].T * W[k] * f[k])[0] for k in range(n))
    dof = n * d - u
    sigma0 = mp.sqrt(vtpv / dof)
    scale0 = sigma0 if sigma0_apriori is None else mpf(sigma0_apriori)
    lambda0 = reference_lambda0()
    out = {key: np.empty((n, d)) for key in ("residuals", "redundancy", "w", "mdb")}
    point = np.empty(n)
    for k in range(n):
        Qvv = M[k] - A[k] * Qxx * A[k].T
        pqp, wv, r = W[k] * Qvv * W[k], W[k] * f[k], Qvv * W[k]
        quad = (f[k].T * mp.lu_solve(Qvv, f[k]))[0]
        for i in range(d):
            out["residuals"][k, i] = float(f[k][i])
            out["redundancy"][k, i] = float(r[i, i])
            out["w"][k, i] = float(wv[i] / (scale0 * mp.sqrt(pqp[i, i])))
            out["mdb"][k, i] = float(scale0 * mp.sqrt(lambda0 / pqp[i, i]))
        point[k] = float(quad / (d * scale0 ** 2) if sigma0_apriori is not None
                         else (quad / d) / ((vtpv - quad) / (dof - d)))
    return Reference(out["residuals"], out["redundancy"], out["w"], out["mdb"], point,
                     float(sigma0), dof)


def at_estimate(result, model, P, cov_source, cov_target, sigma0_apriori, locked=(),
                weights=None) -> Reference:
    """The reference statistics at the fit's own estimate: its matrix and residuals."""
    d = 2 if model == "helmert2d" else 3
    B = mpmatrix(np.asarray(result.transform.matrix)[:d])
    f = [mpmatrix(v[:d]).T for v in result.residuals]
    return reference_statistics(model, B, f, P, cov_source, cov_target, sigma0_apriori,
                                locked, weights)


# ---------------------------------------------------------------- the cases
@dataclass(frozen=True)
class Case:
    """A fit with ill-conditioned point covariances: ``n`` points of a 100 m site (local,
    or at UTM magnitudes), covariances of condition ``kappa`` (eigen-sigmas ``s, 1.5 s,
    s sqrt(kappa)``, turned at random) in the reference set or in both, stated (sigma0 = 1
    a priori), stated with another ``sigma0_apriori``, or relative (sigma0 estimated).

    With errors in both sets the misclosure covariance has two weakly weighted
    directions, so a point holds the parameters in one direction only: with fewer points
    than about ten (for seven parameters) those directions keep a redundancy of 1e-6 or
    less, and their statistics have a condition of their own that no computation in
    double precision gets below 1e-9."""

    model: str
    n: int
    seed: int
    kappa: float
    where: str = "local"
    sets: str = "target"
    locked: tuple = ()
    sigma0: float | str = 1.0  # "relative": covariances up to a factor
    blunder: int | None = None

    def covariances(self, rng, scale=1.0):
        root = np.sqrt(self.kappa)
        small = min(0.001, 1.0 / root)  # at most a metre along the line of sight
        if self.model == "helmert2d":  # the plane's 2x2 block carries the condition
            sig, turns = np.array([small, small * root, 0.002]), [
                _turn_about_z(a) for a in rng.uniform(0, np.pi, self.n)]
        else:
            sig = np.array([small, 1.5 * small, small * root])
            turns = [rotvec_to_matrix(rng.normal(0, 1.0, 3)) for _ in range(self.n)]
        C = np.array([R @ np.diag((scale * sig) ** 2) @ R.T for R in turns])
        return 0.5 * (C + C.transpose(0, 2, 1))

    def data(self):
        """``(P, Q, cov_source, cov_target, sources, targets, fit options)``."""
        rng = np.random.default_rng(self.seed)
        n = self.n
        P0 = rng.uniform(-50, 50, (n, 3)) + (UTM if self.where == "utm" else 0.0)
        if self.model == "helmert2d":
            truth = Helmert2DTransform(1.00002, 30.0, 5.0, -3.0)
        else:
            truth = SimilarityTransform.from_helmert(
                10.0, -5.0, 0.0 if "tz" in self.locked else 2.0, 3.0, -2.0, 40.0,
                0.0 if self.model == "rigid" else 12.0)
        ct = self.covariances(rng)
        cs = self.covariances(rng, 0.7) if self.sets == "both" else None
        P = P0 if cs is None else P0 + _draw(rng, cs)
        Q = truth(P0) + _draw(rng, ct)
        if self.blunder is not None:  # 30 sigma along the point's best-known direction
            lam, U = np.linalg.eigh(ct[self.blunder])
            Q[self.blunder] += 30 * np.sqrt(lam[0]) * U[:, 0]
        source, target = _point_set(P, cs, self.sigma0), _point_set(Q, ct, self.sigma0)
        options = {"model": self.model}
        if self.locked:
            options.update(locked=self.locked, method="lsq")
        if isinstance(self.sigma0, float) and self.sigma0 != 1.0:
            options["sigma0_apriori"] = self.sigma0
        return P, Q, cs, ct, source, target, options

    @property
    def apriori(self) -> float | None:
        return None if self.sigma0 == "relative" else float(self.sigma0)


def _turn_about_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _draw(rng, cov) -> np.ndarray:
    return np.einsum("kij,kj->ki", np.linalg.cholesky(cov), rng.normal(size=(len(cov), 3)))


def _point_set(X, cov, sigma0) -> PointSet:
    names = tuple(f"P{k + 1}" for k in range(len(X)))
    if cov is None:
        return PointSet.from_array(X, names=names)
    if sigma0 == "relative":  # weights and covariances up to a common factor
        return PointSet(names=names, coords=X, weights=1.0 / np.einsum("kii->ki", cov),
                        covariance=cov, from_sigmas=False)
    return PointSet.from_array(X, names=names, covariances=cov)


CASES = {
    # a blunder along a point's strongly weighted direction, which the point test must see
    "rigid, local, 1e6, reference set, a blunder": Case("rigid", 10, 2, 1e6, blunder=3),
    "rigid, local, 1e8, reference set": Case("rigid", 6, 2, 1e8),
    "similarity, local, 1e6, both sets": Case("similarity", 10, 5, 1e6, sets="both"),
    "similarity, local, 1e8, both sets, relative": Case("similarity", 15, 6, 1e8,
                                                        sets="both", sigma0="relative"),
    "helmert2d, local, 1e6, reference set": Case("helmert2d", 8, 7, 1e6),
    # far from the origin, with a locked tz: the rotation columns carry the distance
    "similarity, UTM, locked tz, 1e6, reference set": Case(
        "similarity", 12, 3, 1e6, where="utm", locked=("tz",)),
    "similarity, UTM, locked tz, 1e8, reference set": Case(
        "similarity", 12, 3, 1e8, where="utm", locked=("tz",)),
    "rigid, UTM, 1e6, both sets, sigma0 2": Case(
        "rigid", 16, 4, 1e6, where="utm", sets="both", sigma0=2.0),
    "helmert2d, UTM, 1e8, both sets, sigma0 2": Case(
        "helmert2d", 20, 8, 1e8, where="utm", sets="both", sigma0=2.0),
    "rigid, UTM, 1e6, reference set, relative": Case(
        "rigid", 20, 9, 1e6, where="utm", sigma0="relative"),
}


def run(case: Case):
    """The fit of ``case``, its data, the optimum's misclosures and the reference
    statistics at the fit's estimate."""
    P, Q, cs, ct, source, target, options = case.data()
    result = fit(source, target, **options)
    _, optimum = reference_optimum(case.model, result.transform, P, Q, cs, ct, case.locked)
    reference = at_estimate(result, case.model, P, cs, ct, case.apriori, case.locked)
    return result, (P, Q, cs, ct), optimum, reference


def errors(result, optimum, reference) -> dict[str, float]:
    """The largest relative error of each family: the residuals against the optimum's,
    relative to their largest; the redundancy numbers absolute (each a fraction of one
    observation); the minimal detectable biases relative; w and the point test relative to
    ``max(|T|, 1)`` (both are about 1 under the null hypothesis); the point statistics of
    the first round of data snooping (the others are those of the later rounds)."""
    d = reference.residuals.shape[1]
    v = np.array([[float(c) for c in f] for f in optimum])
    first = result.snooping_round == 1
    T, T_ref = result.point_statistic[first], reference.point_statistic[first]
    return {
        "residuals": float(np.max(np.abs(result.residuals[:, :d] - v)) / np.max(np.abs(v))),
        "redundancy": float(np.max(np.abs(result.redundancy - reference.redundancy))),
        "mdb": float(np.max(np.abs(result.mdb / reference.mdb - 1))),
        "w": float(np.max(np.abs(result.w - reference.w) / np.maximum(np.abs(reference.w), 1))),
        "point test": float(np.max(np.abs(T - T_ref) / np.maximum(T_ref, 1))),
    }


def floors(case: Case) -> dict[str, float]:
    values = values_floor(case.kappa)
    return {"residuals": VALUES, "redundancy": values, "mdb": values, "w": STATISTICS,
            "point test": STATISTICS}


# ---------------------------------------------------------------- the tests
@pytest.mark.parametrize("name", list(CASES))
def test_point_statistics_of_ill_conditioned_covariances_are_the_50_digit_ones(name):
    """Every family of every case at its floor: 1e-9 for the values (residuals,
    redundancy numbers, minimal detectable biases; see :func:`values_floor` at 1e8), 1e-6
    for the test statistics (w and the point test), all of them finite."""
    case = CASES[name]
    result, _, optimum, reference = run(case)
    for family in ("redundancy", "w", "mdb"):
        assert np.isfinite(getattr(result, family)).all(), family
    assert np.isfinite(result.point_statistic).all()
    assert result.sigma0 == pytest.approx(reference.sigma0, rel=values_floor(case.kappa))
    assert result.dof == reference.dof
    found, floor = errors(result, optimum, reference), floors(case)
    failed = {k: f"{e:.1e} > {floor[k]:.0e}" for k, e in found.items() if not e <= floor[k]}
    assert not failed, failed


def point_critical(d: int, dof: int, apriori: bool) -> float:
    """The B-method's critical value of the d-dimensional point test: its level gives it
    the power of the 1-D test at the same bias; F(d, inf) a priori, F(d, dof - d)."""
    level = sps.chi2.sf(sps.ncx2.ppf(1 - BETA0, d, float(reference_lambda0())), d)
    return float(sps.chi2.isf(level, d) / d if apriori else sps.f.isf(level, d, dof - d))


def reference_snooping(case: Case, start, P, Q, cs, ct):
    """Data snooping on the 50-digit optimum of each round: the point with the largest
    rejected test is flagged and the points left are fitted again. Returns the flags and
    each point's statistic, critical value and round, as the fit reports them."""
    n = len(P)
    flags, statistic = np.zeros(n, dtype=bool), np.full(n, np.nan)
    critical, rounds = np.full(n, np.nan), np.zeros(n, dtype=int)
    for number in range(1, n):
        keep = np.flatnonzero(~flags)
        sub = (None if cs is None else cs[keep], ct[keep])
        B, f = reference_optimum(case.model, start, P[keep], Q[keep], *sub, case.locked)
        ref = reference_statistics(case.model, B, f, P[keep], *sub, case.apriori, case.locked)
        c = point_critical(ref.residuals.shape[1], ref.dof, case.apriori is not None)
        statistic[keep], critical[keep], rounds[keep] = ref.point_statistic, c, number
        if not (ref.point_statistic > c).any():
            break
        flags[keep[np.argmax(ref.point_statistic)]] = True
    return flags, statistic, critical, rounds


SNOOPING = {
    # what went wrong before these were computed in whitened coordinates:
    # every point test was NaN, and nothing was flagged
    "rigid, local, 1e6, reference set": CASES["rigid, local, 1e6, reference set, a blunder"],
    # the statistics of the second round were 5 % off
    "similarity, local, 1e8, both sets": Case("similarity", 12, 12, 1e8, sets="both",
                                              blunder=5),
    # two good points were flagged, and not the blunder
    "similarity, UTM, locked tz, 1e6, reference set": Case(
        "similarity", 12, 3, 1e6, where="utm", locked=("tz",), blunder=7),
    # nothing was flagged
    "rigid, local, 1e8, reference set, relative": Case("rigid", 14, 15, 1e8,
                                                       sigma0="relative", blunder=2),
    "helmert2d, local, 1e6, reference set, sigma0 2": Case("helmert2d", 8, 13, 1e6,
                                                           sigma0=2.0, blunder=1),
}


@pytest.mark.parametrize("name", list(SNOOPING))
def test_a_blunder_along_a_strongly_weighted_direction_is_flagged(name):
    """A 30-sigma blunder along the best-known direction of a point whose covariance is
    ill-conditioned: data snooping flags what snooping on the 50-digit refits flags,
    round by round, with the same statistics and critical values."""
    case = SNOOPING[name]
    P, Q, cs, ct, source, target, options = case.data()
    result = fit(source, target, **options)
    flags, statistic, critical, rounds = reference_snooping(case, result.transform, P, Q,
                                                            cs, ct)
    k = case.blunder
    assert flags[k] and rounds[k] == 1
    assert result.outliers.tolist() == flags.tolist()
    assert result.snooping_round.tolist() == rounds.tolist()
    error = np.abs(result.point_statistic - statistic) / np.maximum(statistic, 1)
    assert error.max() <= STATISTICS, error
    np.testing.assert_allclose(result.point_test_critical, critical, rtol=1e-9)


def test_the_point_test_of_the_blunder_is_the_references():
    """The reproduction: the blunder's point test is the reference's 176 against 4.21
    (it was NaN, as every point's), its w test rejects, and the critical value is the
    B-method's."""
    case = CASES["rigid, local, 1e6, reference set, a blunder"]
    result, _, _, reference = run(case)
    k = case.blunder
    assert reference.point_statistic[k] == pytest.approx(176.18, abs=0.01)
    assert result.point_statistic[k] == pytest.approx(reference.point_statistic[k],
                                                      rel=STATISTICS)
    assert result.point_critical == pytest.approx(point_critical(3, reference.dof, True),
                                                  rel=1e-9)
    assert result.point_critical == pytest.approx(4.21, abs=0.01)
    assert np.abs(result.w[k]).max() > 3.29 and result.outliers[k]


@pytest.mark.parametrize("name", ["rigid, local, 1e8, reference set",
                                  "similarity, UTM, locked tz, 1e8, reference set",
                                  "similarity, local, 1e8, both sets, relative",
                                  "helmert2d, UTM, 1e8, both sets, sigma0 2"])
def test_statistics_are_those_of_the_weights_the_fit_took(name):
    """At condition 1e8 what is left of the values' error comes from the weights
    themselves (the inverse of the covariances, rounded): with the weights the fit took
    (``M = W⁻¹`` exactly) the values agree to 1e-10 and the test statistics to 1e-8 (the
    point test whitens by a factor of ``W``, which keeps the weakly weighted direction to
    ``kappa eps``)."""
    case = CASES[name]
    P, Q, cs, ct, source, target, options = case.data()
    result = fit(source, target, **options)
    W = [mpmatrix(0.5 * (w + w.T)) for w in np.asarray(result._weights)]
    reference = at_estimate(result, case.model, P, cs, ct, case.apriori, case.locked, W)
    np.testing.assert_allclose(result.redundancy, reference.redundancy, rtol=0, atol=1e-10)
    np.testing.assert_allclose(result.mdb, reference.mdb, rtol=1e-10)
    np.testing.assert_allclose(result.w, reference.w, rtol=0, atol=1e-8)
    first = result.snooping_round == 1
    np.testing.assert_allclose(result.point_statistic[first],
                               reference.point_statistic[first], rtol=1e-8)


@pytest.mark.parametrize("weights", ["covariances", "sigmas", "none"])
def test_a_point_that_alone_determines_a_direction_stays_untestable(weights):
    """An affine fit of seven coplanar points and one above them: that one alone fixes
    how heights map, so its block of ``Q_vv`` is zero (to rounding) and it is not
    tested, whatever its weights (ill-conditioned covariances, their sigmas, none); the
    others are."""
    rng = np.random.default_rng(11)
    P = np.vstack([np.c_[rng.uniform(-50, 50, (4, 2)), np.zeros(4)], [[3.0, -4.0, 40.0]],
                   np.c_[rng.uniform(-50, 50, (3, 2)), np.zeros(3)]])
    Q = P @ np.array([[1.001, 0.002, 0.0], [-0.002, 0.999, 0.001], [0.0, 0.003, 1.0]]).T
    cov = Case("rigid", len(P), 3, 1e6).covariances(rng)
    Q = Q + 1.0 + _draw(rng, cov)
    given = {"covariances": {"covariances": cov},
             "sigmas": {"sigmas": np.sqrt(np.einsum("kii->ki", cov))}, "none": {}}[weights]
    result = fit(PointSet.from_array(P), PointSet.from_array(Q, **given), model="affine")
    k = 4
    assert np.isnan(result.point_statistic[k])
    assert np.isnan(result.w[k]).all() and np.isnan(result.mdb[k]).all()
    assert np.abs(result.redundancy[k]).max() < 1e-9
    others = np.arange(len(P)) != k
    assert np.isfinite(result.point_statistic[others]).all()
    assert np.isfinite(result.w[others]).all()
    assert not result.outliers[k]


def test_diagonal_covariances_give_the_statistics_of_per_axis_sigmas():
    """Covariances with no correlation take the block weights' way through the
    statistics, per-axis sigmas the diagonal weights' way: the two agree to rounding,
    with a condition of 1e6 between the axes."""
    rng = np.random.default_rng(21)
    n = 9
    P = rng.uniform(-50, 50, (n, 3))
    truth = SimilarityTransform.from_helmert(10.0, -5.0, 2.0, 3.0, -2.0, 40.0, 12.0)
    sig = np.tile([0.001, 0.002, 1.0], (n, 1)) * rng.uniform(0.8, 1.2, (n, 3))
    Q = truth(P) + rng.normal(size=(n, 3)) * sig
    cov = np.zeros((n, 3, 3))
    cov[:, [0, 1, 2], [0, 1, 2]] = sig ** 2
    blocks = fit(PointSet.from_array(P), PointSet.from_array(Q, covariances=cov))
    axes = fit(PointSet.from_array(P), PointSet.from_array(Q, sigmas=sig))
    assert np.ndim(blocks._weights) == 3 and np.ndim(axes._weights) == 2
    np.testing.assert_allclose(blocks.residuals, axes.residuals, rtol=0, atol=1e-12)
    for family in ("redundancy", "w", "mdb", "point_statistic"):
        # rounding (2.2e-16) times the condition (1e6) of the family's largest value
        scale = np.abs(getattr(axes, family)).max()
        np.testing.assert_allclose(getattr(blocks, family), getattr(axes, family),
                                   rtol=1e-9, atol=2.2e-10 * scale, err_msg=family)
