"""Robust fits with a known scale (stated sigmas, so sigma0 = 1, or ``sigma0_apriori``) and
gross errors: the estimate must be that of the clean points.

The references are written here: the transformation that generated the points, and the
least-squares fit of the clean points alone (``fit`` on the subset without the gross
errors). Least squares spread a gross error over every residual; against a known sigma0
every point may then lie beyond Danish's ``c``, and the reweighting has to start from an
estimate the gross error no longer pulls.
"""
from dataclasses import dataclass

import numpy as np
import pytest

from coordfit.engine.fit import fit
from coordfit.engine.points import PointSet
from coordfit.engine.robust import HUBER_K, MAX_ROUNDS, danish_weights
from coordfit.engine.transform import SimilarityTransform

UTM = np.array([500000.0, 5500000.0, 300.0])
WITHIN_STD = 4.0   # a clean fit's quantity lies within 4 of its std of the truth (p < 1e-4)
ROUNDS = 20        # well under the cap: Danish takes 2 to 4 rounds here, Huber 4 to 11
SCALES = ["sigmas", "sigma0_apriori"]

# Danish gives a gross error a factor below 1e-6 and a clean point within c the factor 1,
# so its estimate is the clean least squares but for the gross error's pull at that factor
# (1e-9 std here) and any clean point beyond c (0.7 % of them for d = 3; none here):
# 0.01 std is far above the one and far below a real difference.
DANISH_MATCH = 0.01


@dataclass
class Case:
    """Points on an 80 x 80 x 20 m site, the target from ``truth`` plus noise of ``sigma``
    (per point) and gross errors at the points ``bad``."""

    P: np.ndarray
    Q: np.ndarray
    sigma: np.ndarray
    truth: SimilarityTransform
    angles: tuple      # the truth's rx, ry, rz (arcsec, position vector convention)
    ppm: float
    bad: np.ndarray
    model: str

    @property
    def clean(self) -> np.ndarray:
        return ~np.isin(np.arange(len(self.P)), self.bad)


def make_case(n, model, blunder, site="local", seed=0, noise=(0.002, 0.005), bad=None,
              blunders=1):
    """``n`` points with ``blunders`` gross errors of ``blunder`` metres in random
    directions; the truth turns a local site by 5 arc-minutes, or a UTM-sized one by a
    few seconds (a grid refitted to itself)."""
    rng = np.random.default_rng(seed)
    P = rng.uniform(-40, 40, (n, 3)) * [1.0, 1.0, 0.25]
    ppm = 0.0 if model == "rigid" else 25.0
    if site == "local":
        angles = (40.0, -25.0, 300.0)
        truth = SimilarityTransform.from_helmert(12.0, -7.0, 3.0, *angles, ppm)
    else:
        P = P + UTM
        angles, ppm = (3.0, -2.0, 8.0), ppm / 5
        turn = SimilarityTransform.from_helmert(0.0, 0.0, 0.0, *angles, ppm)
        shift = UTM + [0.4, -0.3, 0.1] - turn(UTM[None])[0]
        truth = SimilarityTransform(turn.scale, turn.rotation, shift)
    sigma = rng.uniform(*noise, n)
    Q = truth(P) + rng.normal(size=(n, 3)) * sigma[:, None]
    bad = rng.choice(n, blunders, replace=False) if bad is None else np.atleast_1d(bad)
    for k in bad:
        direction = rng.normal(size=3)
        Q[k] += blunder * direction / np.linalg.norm(direction)
    return Case(P, Q, sigma, truth, angles, ppm, bad, model)


def noise_for(scale):
    """Sigmas of 2 to 5 mm when stated; one sigma0 (3 mm) when that is all that is known."""
    return (0.002, 0.005) if scale == "sigmas" else (0.003, 0.003)


def robust_fit(case, kind, scale, keep=None, both=False):
    """The fit of ``case`` (its points ``keep``) with the scale from stated ``"sigmas"``
    (sigma0 = 1; ``both``: in the measured points too, the Gauss-Helmert model) or from
    ``"sigma0_apriori"`` (no sigmas: sigma0 is the noise)."""
    keep = np.ones(len(case.P), bool) if keep is None else keep
    P, Q, sigma = case.P[keep], case.Q[keep], case.sigma[keep]
    if scale == "sigmas":
        source = PointSet.from_array(P, sigmas=sigma / 10 if both else None)
        return fit(source, PointSet.from_array(Q, sigmas=sigma), model=case.model,
                   robust=kind)
    return fit(PointSet.from_array(P), PointSet.from_array(Q), model=case.model, robust=kind,
               sigma0_apriori=float(np.mean(case.sigma)))


def quantities(result, centre):
    """The well-determined quantities of a fit (also far from the origin): the
    translation at ``centre``, the angles and the scale."""
    t = result.transform(centre[None])[0] - centre
    q = {"tx": t[0], "ty": t[1], "tz": t[2]}
    q.update({k: result.values[k] for k in ("rx_arcsec", "ry_arcsec", "rz_arcsec")})
    if result.model == "similarity":
        q["ds_ppm"] = result.values["ds_ppm"]
    return q


def truth_quantities(case, centre):
    """The same quantities of the transformation that made the points."""
    t = case.truth(centre[None])[0] - centre
    q = {"tx": t[0], "ty": t[1], "tz": t[2]}
    q.update(zip(("rx_arcsec", "ry_arcsec", "rz_arcsec"), case.angles))
    if case.model == "similarity":
        q["ds_ppm"] = case.ppm
    return q


def clean_std(case, clean, scale):
    """Standard deviations of the clean fit's quantities at the sigma that made the noise
    (the fit reports them with sigma0 a posteriori): the translation's at the centroid."""
    std = dict(clean.std)
    std.update(clean.to_dict()["centroid_parameters"]["std"])
    apriori = 1.0 if scale == "sigmas" else float(np.mean(case.sigma))
    return {k: v * apriori / clean.sigma0 for k, v in std.items()}


def check_is_the_clean_fit(case, kind, scale, match, both=False):
    """The oracle: the robust fit converges well under the cap, gives each gross error a
    small weight and flags it, flags no clean point, lies within WITHIN_STD of the truth
    and within ``match`` std of the clean points' least squares."""
    clean = robust_fit(case, None, scale, keep=case.clean, both=both)
    assert not clean.outliers.any()  # the case: gross errors among clean points
    result = robust_fit(case, kind, scale, both=both)
    info = result.robust
    assert info["iterations"] < ROUNDS < MAX_ROUNDS
    weights = info["weights"]
    assert weights[case.bad].max() < (1e-6 if kind == "danish" else 0.2)
    assert result.outliers[case.bad].all()
    assert not result.outliers[case.clean].any()

    centre = np.asarray(clean.to_dict()["centroid_parameters"]["centroid"])
    got, ref = quantities(result, centre), quantities(clean, centre)
    want = truth_quantities(case, centre)
    std = clean_std(case, clean, scale)
    for k in got:
        assert abs(got[k] - want[k]) < WITHIN_STD * std[k], (k, got[k], want[k], std[k])
        assert abs(got[k] - ref[k]) < match * std[k], (k, got[k], ref[k], std[k])
    return result


# ---------------------------------------------------------------------- as reported
def reported_case():
    """8 points, 2 mm noise, a 0.5 m gross error at point 3, a rigid fit."""
    return make_case(8, "rigid", 0.5, seed=8, noise=(0.002, 0.002), bad=2)


@pytest.mark.parametrize("scale", SCALES)
def test_danish_with_a_known_scale_gives_a_half_metre_blunder_no_weight(scale):
    """Least squares spread the blunder over every residual, every point lay beyond c at
    the first round and every factor fell to the same floor: the rounds alternated
    between all factors at the floor and all at 1 up to the cap, flagging every point."""
    result = robust_fit(reported_case(), "danish", scale)
    assert result.robust["iterations"] < ROUNDS
    assert result.outliers.tolist() == [k == 2 for k in range(8)]
    assert result.robust["weights"][2] < 1e-6
    np.testing.assert_array_equal(np.delete(result.robust["weights"], 2), 1.0)


@pytest.mark.parametrize("scale", SCALES)
def test_danish_as_reported_is_the_clean_fit(scale):
    check_is_the_clean_fit(reported_case(), "danish", scale, DANISH_MATCH)


# ------------------------------------------------------------ Danish: other cases
GEOMETRIES = [(6, "rigid", "local"), (8, "similarity", "utm"), (12, "rigid", "utm"),
              (20, "similarity", "local")]


@pytest.mark.parametrize("blunder", [0.1, 0.5, 5.0])
@pytest.mark.parametrize("n, model, site", GEOMETRIES)
@pytest.mark.parametrize("scale", SCALES)
def test_danish_with_a_known_scale_is_the_clean_fit(scale, n, model, site, blunder):
    case = make_case(n, model, blunder, site, seed=n, noise=noise_for(scale))
    check_is_the_clean_fit(case, "danish", scale, DANISH_MATCH)


@pytest.mark.parametrize("n, model, site", [(8, "rigid", "local"), (12, "similarity", "utm")])
def test_danish_with_sigmas_in_both_sets_is_the_clean_fit(n, model, site):
    """The Gauss-Helmert model (sigmas of the measured points too) takes the same start."""
    case = make_case(n, model, 5.0, site, seed=n + 1)
    check_is_the_clean_fit(case, "danish", "sigmas", DANISH_MATCH, both=True)


@pytest.mark.parametrize("scale", SCALES)
@pytest.mark.parametrize("n, model, site", [(10, "similarity", "local"), (20, "rigid", "utm")])
def test_danish_with_two_gross_errors_is_the_clean_fit(scale, n, model, site):
    """Two gross errors: the start takes out one a round, then the weights take over."""
    case = make_case(n, model, 5.0, site, seed=n, noise=noise_for(scale), blunders=2)
    check_is_the_clean_fit(case, "danish", scale, DANISH_MATCH)


@pytest.mark.parametrize("scale", SCALES)
@pytest.mark.parametrize("n, model, site", GEOMETRIES)
def test_danish_with_good_data_is_least_squares(scale, n, model, site):
    """No gross error: nothing is taken out; with every point within c the estimate is
    the least-squares one after one round, and otherwise each factor is Danish's weight
    of its point's e."""
    case = make_case(n, model, 0.0, site, seed=n, noise=noise_for(scale))
    plain = robust_fit(case, None, scale)
    result = robust_fit(case, "danish", scale)
    weights = result.robust["weights"]
    assert (weights > 0.01).all()
    if (weights == 1.0).all():
        assert result.robust["iterations"] == 1
        np.testing.assert_allclose(result.transform(case.P), plain.transform(case.P),
                                   rtol=0, atol=1e-9)
    # the point statistic is Omega_k / (d sigma0^2) = e^2 (a flagged point's is its
    # snooping round's)
    kept = ~result.outliers
    e = np.sqrt(result.point_statistic[kept])
    np.testing.assert_allclose(weights[kept], danish_weights(e), atol=1e-5)


# ------------------------------------------------------------------------- Huber
# Huber keeps k / e of a gross error: the point still pulls the estimate, as a point off
# by about k sigma per dimension (its e held at k), which moves a quantity by at most
# k sqrt(d) sqrt(h / (1 - h)) of its std, k sqrt(d) for a leverage h up to 1/2; it also
# weighs the clean points beyond k (8 %) by k / e (measured here: up to 1.5 std). With 6
# to 8 points a gross error of 0.1 m or more can pull Huber's estimate past that bound,
# so these cases take 10 points and more.
HUBER_MATCH = HUBER_K * np.sqrt(3.0)
HUBER_GEOMETRIES = [(10, "rigid", "local"), (10, "similarity", "utm"), (12, "rigid", "utm"),
                    (20, "similarity", "local")]


@pytest.mark.parametrize("blunder", [0.1, 0.5, 5.0])
@pytest.mark.parametrize("n, model, site", HUBER_GEOMETRIES)
@pytest.mark.parametrize("scale", SCALES)
def test_huber_with_a_known_scale_is_near_the_clean_fit(scale, n, model, site, blunder):
    case = make_case(n, model, blunder, site, seed=n, noise=noise_for(scale))
    check_is_the_clean_fit(case, "huber", scale, HUBER_MATCH)


@pytest.mark.xfail(strict=True, reason="Huber keeps k / e of the gross error: on 8 points of "
                   "a flat site it pulls the similarity 6 std off and 3 clean points are "
                   "flagged after 44 rounds")
def test_huber_on_eight_points_with_a_known_scale_is_near_the_clean_fit():
    case = make_case(8, "similarity", 5.0, "utm", seed=8, noise=noise_for("sigmas"))
    check_is_the_clean_fit(case, "huber", "sigmas", HUBER_MATCH)


@pytest.mark.parametrize("model, blunder", [("rigid", 0.5), ("similarity", 5.0)])
def test_danish_is_the_50_digit_least_squares_of_the_clean_points(model, blunder):
    """Against an independent reference: the robust estimate moves the points as the
    mpmath least squares of the clean points alone (the gross error's factor of 1e-12
    moves them by about 1e-9 of a standard deviation)."""
    import mpmath as mp

    from reference_lsq import _rot, helmert_reference

    case = make_case(8, model, blunder, seed=3)
    result = robust_fit(case, "danish", "sigmas")
    P, Q, sigma = case.P[case.clean], case.Q[case.clean], case.sigma[case.clean]
    free = ["tx", "ty", "tz", "rx", "ry", "rz"] + (["s"] if model == "similarity" else [])
    start = {"tx": 0.0, "ty": 0.0, "tz": 0.0, "rx": 0.0, "ry": 0.0, "rz": 0.0, "s": 1.0}
    values, _, _ = helmert_reference(P, Q, start, free, weights=1.0 / sigma ** 2)
    R = _rot(values["rx"], values["ry"], values["rz"])
    want = np.array([[float(values["s"] * (R * mp.matrix([mp.mpf(repr(float(c))) for c in p]))[i]
                            + values[t]) for i, t in enumerate(("tx", "ty", "tz"))] for p in P])
    np.testing.assert_allclose(result.transform(P), want, rtol=0, atol=1e-8)
