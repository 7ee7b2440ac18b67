"""Regression tests of the adjustment against an independent 50-digit reference
(tests/reference_lsq.py): locked translations and huge spreads far from the origin; errors
in both sets against an errors-in-variables reference (tests/gauss_helmert_reference.py)."""
import numpy as np
import pytest
from gauss_helmert_reference import errors_in_variables_similarity, sigma_blocks, umeyama

from coordfit import engine

from reference_lsq import helmert_reference

ARCSEC = np.pi / 180 / 3600


def ecef_case(n=6, spread=50_000.0, centre=(4_027_894.0, 307_045.0, 4_919_474.0), seed=3,
              noise=0.01):
    rng = np.random.default_rng(seed)
    P = np.asarray(centre) + rng.uniform(-spread, spread, (n, 3))
    truth = engine.SimilarityTransform.from_helmert(-84.0, -96.0, -116.0, 1.2, -0.4, 2.5, 7.0)
    Q = truth(P) + rng.normal(0, noise, (n, 3))
    return P, Q, truth


def reference(P, Q, free, start):
    values, std, sigma0 = helmert_reference(P, Q, start, free)
    return ({k: float(v) for k, v in values.items()}, {k: float(v) for k, v in std.items()},
            float(sigma0))


def start_of(T):
    from coordfit.engine.rotations import matrix_to_helmert
    rx, ry, rz = matrix_to_helmert(T.rotation, "position_vector")
    return {"tx": T.translation[0], "ty": T.translation[1], "tz": T.translation[2],
            "rx": rx * ARCSEC, "ry": ry * ARCSEC, "rz": rz * ARCSEC, "s": T.scale}


def test_locked_translation_at_ecef_is_the_least_squares_minimum():
    P, Q, truth = ecef_case()
    result = engine.fit(engine.PointSet.from_array(P), engine.PointSet.from_array(Q),
                        model="similarity", method="lsq", locked=("tz",))
    start = start_of(truth)
    start["tz"] = 0.0
    values, std, sigma0 = reference(P, Q, ["tx", "ty", "rx", "ry", "rz", "s"], start)
    t = result.transform.translation
    assert t[2] == 0.0
    assert t[0] == pytest.approx(values["tx"], abs=1e-6)
    assert t[1] == pytest.approx(values["ty"], abs=1e-6)
    assert result.transform.scale == pytest.approx(values["s"], abs=1e-13)
    assert result.sigma0 == pytest.approx(sigma0, rel=1e-9)
    assert result.std["tx"] == pytest.approx(std["tx"], rel=1e-6)
    assert result.std["ty"] == pytest.approx(std["ty"], rel=1e-6)
    assert result.std["ds_ppm"] == pytest.approx(std["s"] * 1e6, rel=1e-6)


def test_huge_spread_keeps_the_translation_precision():
    # a 100 km network in millimetres, far from the origin
    P, Q, truth = ecef_case(n=8, spread=5e7, centre=(4e9, 3e8, 4.9e9), noise=5.0)
    result = engine.fit(engine.PointSet.from_array(P), engine.PointSet.from_array(Q),
                        model="similarity", method="lsq")
    values, std, sigma0 = reference(P, Q, ["tx", "ty", "tz", "rx", "ry", "rz", "s"],
                                    start_of(truth))
    for i, k in enumerate(("tx", "ty", "tz")):
        assert result.transform.translation[i] == pytest.approx(values[k], abs=1e-3)
        assert result.std[k] == pytest.approx(std[k], rel=1e-6)
    assert result.std["ds_ppm"] == pytest.approx(std["s"] * 1e6, rel=1e-6)


@pytest.mark.parametrize("phi_deg", [90.0, 90.0 - 1e-9, -90.0 + 3e-8, 89.99999, 45.0])
def test_angles_rebuild_the_matrix_at_gimbal_lock(phi_deg):
    from coordfit.engine.rotations import (
        helmert_to_matrix,
        matrix_to_helmert,
        matrix_to_opk_deg,
        opk_deg_to_matrix,
    )
    R = opk_deg_to_matrix(12.5, phi_deg, -33.0)
    assert np.abs(opk_deg_to_matrix(*matrix_to_opk_deg(R)) - R).max() < 2e-16 * 8
    for convention in ("position_vector", "coordinate_frame"):
        back = helmert_to_matrix(*matrix_to_helmert(R, convention), convention)
        assert np.abs(back - R).max() < 2e-16 * 8


def test_helmert_angles_near_gimbal_lock_reproduce_points_in_proj():
    import pyproj  # a dependency of coordfit: imported, never skipped

    from coordfit.engine.rotations import opk_deg_to_matrix
    R = opk_deg_to_matrix(0.0, 90.0 - 1e-8, 0.0)
    T = engine.SimilarityTransform(1.0 + 2e-6, R, [100.0, -50.0, 25.0])
    h = {k: float(v) for k, v in T.helmert("position_vector").items() if k != "convention"}
    pipe = (f"+proj=helmert +exact +convention=position_vector +x={h['tx']!r} +y={h['ty']!r} "
            f"+z={h['tz']!r} +rx={h['rx_arcsec']!r} +ry={h['ry_arcsec']!r} "
            f"+rz={h['rz_arcsec']!r} +s={h['ds_ppm']!r}")
    tr = pyproj.Transformer.from_pipeline(pipe)
    p = np.array([4_027_894.0, 307_045.0, 4_919_474.0])
    x, y, z = tr.transform(*p)
    assert np.abs(np.array([x, y, z]) - T(p)).max() < 1e-6  # metres at ECEF


def test_opk_range_excludes_minus_180():
    from coordfit.engine.rotations import matrix_to_opk_deg
    R = np.diag([1.0, -1.0, -1.0])  # 180 degrees about X
    assert matrix_to_opk_deg(R)[0] == 180.0


def test_sigmas_of_both_sets_combine_with_the_scale():
    # measured in mm (sigma 1 mm), reference in m (sigma 1 mm = 0.001 m): s = 0.001
    n = 12
    rng = np.random.default_rng(8)
    P = rng.uniform(0, 50_000, (n, 3))                  # mm
    truth = engine.SimilarityTransform(0.001, np.eye(3), [100.0, 200.0, 50.0])
    Q = truth(P + rng.normal(0, 1.0, P.shape)) + rng.normal(0, 0.001, P.shape)
    src = engine.PointSet.from_array(P, weights=np.full(n, 1.0))          # sigma 1 mm
    dst = engine.PointSet.from_array(Q, names=src.names, weights=np.full(n, 1e6))  # 1 mm
    result = engine.fit(src, dst, model="similarity")
    # 6n observed coordinates (both sets), 3n adjusted points + 7 parameters unknown
    dof = 6 * n - (3 * n + 7)
    assert result.dof == dof == 29
    # the misclosures of an independent errors-in-variables solve, not the fit's own
    ref = errors_in_variables_similarity(P, Q, sigma_blocks(np.full(n, 1.0), n),
                                         sigma_blocks(np.full(n, 0.001), n), umeyama(P, Q))
    assert ref.dof == dof
    f = Q - ref(P)
    var = 0.001 ** 2 + ref.scale ** 2 * 1.0 ** 2
    expected = np.sqrt(np.sum(f ** 2) / var / dof)
    assert ref.sigma0 == pytest.approx(expected, rel=1e-9)  # the corrections eliminated
    assert result.sigma0 == pytest.approx(expected, rel=1e-9)
    np.testing.assert_allclose(result.residuals, f, rtol=0, atol=1e-9)
    assert 0.5 < result.sigma0 < 1.6  # the noise matches the stated sigmas


def test_helmert2d_gives_only_2d_helmert_parameters_that_proj_reproduces():
    import pyproj  # a dependency of coordfit: imported, never skipped
    rng = np.random.default_rng(4)
    P = np.column_stack([rng.uniform(5e5, 5.1e5, 6), rng.uniform(4e6, 4.01e6, 6),
                         rng.uniform(100, 400, 6)])
    truth = engine.Helmert2DTransform(1.0 + 35e-6, 0.01, 1000.0, -2000.0)
    Q = truth(P) + rng.normal(0, 0.002, P.shape) * [1, 1, 0]
    d = engine.fit(engine.PointSet.from_array(P), engine.PointSet.from_array(Q),
                   model="helmert2d").to_dict()
    h = d["helmert"]
    assert set(h) == {"tx", "ty", "theta_arcsec", "scale", "ds_ppm", "convention"}
    tr = pyproj.Transformer.from_pipeline(
        f"+proj=helmert +x={h['tx']!r} +y={h['ty']!r} +theta={h['theta_arcsec']!r} "
        f"+s={h['scale']!r}")
    T = engine.transform_from_dict(d)
    for p in P:
        x, y, z = tr.transform(*p)
        np.testing.assert_allclose([x, y, z], T(p), rtol=1e-12, atol=1e-6)
        assert z == p[2]  # heights pass through


def test_near_coplanar_affine_warns_of_weak_geometry_not_a_mirror():
    rng = np.random.default_rng(5)
    P = np.column_stack([rng.uniform(0, 100, 8), rng.uniform(0, 100, 8), rng.normal(0, 1e-3, 8)])
    Q = P + [10, 20, 30] + rng.normal(0, 0.01, P.shape)
    result = engine.fit(engine.PointSet.from_array(P), engine.PointSet.from_array(Q),
                        model="affine")
    assert any(w.startswith("weak geometry: the points are nearly coplanar")
               for w in result.warnings)
    assert not any("mirrored" in w for w in result.warnings)


def errors_in_both_sets_case():
    """9 points 100 m across, sigmas of 2-6 mm in both sets, 900 ppm of scale."""
    rng = np.random.default_rng(17)
    n = 9
    P0 = rng.uniform(-50, 50, (n, 3))
    truth = engine.SimilarityTransform.from_helmert(4.0, -2.0, 1.0, 300.0, -200.0, 500.0, 900.0)
    sig_s = rng.uniform(0.002, 0.006, n)
    sig_t = rng.uniform(0.002, 0.006, n)
    P = P0 + rng.normal(0, 1, P0.shape) * sig_s[:, None]
    Q = truth(P0) + rng.normal(0, 1, P0.shape) * sig_t[:, None]
    result = engine.fit(engine.PointSet.from_array(P, sigmas=sig_s),
                        engine.PointSet.from_array(Q, sigmas=sig_t), model="similarity")
    ref = errors_in_variables_similarity(P, Q, sigma_blocks(sig_s, n), sigma_blocks(sig_t, n),
                                         umeyama(P, Q))
    return P, Q, sig_s, sig_t, truth, result, ref


def test_gauss_helmert_is_the_errors_in_variables_optimum():
    """Against tests/gauss_helmert_reference.py (no coordfit code, no scipy.odr): the
    adjusted source points are unknowns too and the squares of both sets' corrections
    are minimised, so this check runs whether or not scipy.odr exists."""
    P, Q, sig_s, sig_t, _, result, ref = errors_in_both_sets_case()
    n = len(P)
    assert ref.result.success
    dof = 6 * n - (3 * n + 7)  # both sets observed; adjusted points and 7 parameters unknown
    assert ref.n_observations == 54 and ref.n_unknowns == 34 and ref.dof == dof == 20
    assert result.dof == dof
    np.testing.assert_allclose(result.transform.rotation, ref.rotation, rtol=0, atol=1e-12)
    assert result.transform.scale == pytest.approx(ref.scale, rel=1e-12)
    np.testing.assert_allclose(result.transform.translation, ref.translation, rtol=0,
                               atol=1e-10)
    assert result.sigma0 == pytest.approx(ref.sigma0, rel=1e-9)
    assert result.sigma0 == pytest.approx(np.sqrt(ref.vtpv / dof), rel=1e-9)
    std = np.sqrt(np.diag(ref.cov_ts))
    for i, k in enumerate(("tx", "ty", "tz", "scale")):
        assert result.std[k] == pytest.approx(std[i], rel=1e-9), k
    np.testing.assert_allclose(result.residuals, Q - ref(P), rtol=0, atol=1e-10)

    def criterion(T):  # what both minimise, the corrections of both sets eliminated
        f_ = Q - T(P)
        return np.sum(np.sum(f_ ** 2, axis=1) / (sig_t ** 2 + T.scale ** 2 * sig_s ** 2))

    assert criterion(result.transform) == pytest.approx(ref.vtpv, rel=1e-9)
    # the plain weighted fit with combined weights is measurably different: not a tautology
    plain = engine.fit(engine.PointSet.from_array(P),
                       engine.PointSet.from_array(Q, weights=1 / (sig_t ** 2 + sig_s ** 2)),
                       model="similarity")
    assert abs(plain.transform.scale - ref.scale) > 1e-9


def test_gauss_helmert_agrees_with_scipy_odr():
    """A second opinion where scipy.odr still exists (deprecated in scipy 1.17): the
    fit and the errors-in-variables reference both agree with ODRPACK."""
    import warnings

    from coordfit.engine.rotations import rotvec_to_matrix
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # scipy >= 1.17 deprecates odr
        odr = pytest.importorskip("scipy.odr")

    P, Q, sig_s, sig_t, truth, result, ref = errors_in_both_sets_case()

    def f(beta, x):
        R = rotvec_to_matrix(beta[3:6])
        return beta[6] * R @ x + beta[:3, None]

    data = odr.RealData(P.T, Q.T, sx=np.repeat(sig_s[None], 3, 0), sy=np.repeat(sig_t[None], 3, 0))
    rv = engine.rotations.matrix_to_axis_angle(truth.rotation)
    beta0 = np.r_[truth.translation, rv[0] * np.radians(rv[1]), truth.scale]
    solver = odr.ODR(data, odr.Model(f), beta0=beta0, maxit=2000, sstol=1e-15, partol=1e-15)
    solver.set_job(deriv=1)  # central differences
    out = solver.run()
    R_odr = rotvec_to_matrix(out.beta[3:6])
    np.testing.assert_allclose(result.transform.rotation, R_odr, atol=1e-8)
    assert result.transform.scale == pytest.approx(out.beta[6], rel=1e-9)
    np.testing.assert_allclose(result.transform.translation, out.beta[:3], atol=1e-6)
    # the reference against ODRPACK: parameters, the minimum and both sets' corrections
    np.testing.assert_allclose(ref.rotation, R_odr, rtol=0, atol=1e-10)
    assert ref.scale == pytest.approx(out.beta[6], rel=1e-12)
    np.testing.assert_allclose(ref.translation, out.beta[:3], rtol=0, atol=1e-9)
    assert ref.vtpv == pytest.approx(out.sum_square, rel=1e-9)
    np.testing.assert_allclose(ref.v_source, out.delta.T, rtol=0, atol=1e-9)
    np.testing.assert_allclose(ref.v_target, out.eps.T, rtol=0, atol=1e-9)

    def criterion(T):  # what both minimise, the corrections of both sets eliminated
        f_ = Q - T(P)
        return np.sum(np.sum(f_ ** 2, axis=1) / (sig_t ** 2 + T.scale ** 2 * sig_s ** 2))

    T_odr = engine.SimilarityTransform(out.beta[6], R_odr, out.beta[:3])
    assert criterion(T_odr) == pytest.approx(out.sum_square, rel=1e-9)
    assert criterion(result.transform) <= criterion(T_odr) * (1 + 1e-12)


def test_gauss_helmert_reduces_to_the_weighted_fit_without_source_errors():
    P, Q, _ = ecef_case(n=8, spread=1000.0)
    sig = np.full(8, 0.01)
    both = engine.fit(engine.PointSet.from_array(P, sigmas=sig * 1e-9),
                      engine.PointSet.from_array(Q, sigmas=sig))
    target_only = engine.fit(engine.PointSet.from_array(P),
                             engine.PointSet.from_array(Q, sigmas=sig))
    np.testing.assert_allclose(both.transform.matrix, target_only.transform.matrix, atol=1e-12)
    np.testing.assert_allclose(both.transform.translation, target_only.transform.translation,
                               atol=1e-6)


@pytest.mark.parametrize("thickness", [1.0, 0.05, 1e-3, 1e-6, 1e-9, 0.0])
def test_spread_singular_values_match_the_svd_from_thick_to_flat(thickness):
    """The geometry checks take the spread from the 3x3 scatter matrix when it is well
    conditioned and from the SVD of the coordinates near the limits: either way the
    values are those of the SVD, at ECEF size."""
    from coordfit.engine.geometry import centre, spread_singular_values
    rng = np.random.default_rng(2)
    local = rng.uniform(-1, 1, (500, 3)) * [800.0, 300.0, 300.0 * thickness]
    _, centred = centre(local + [4.2e6, 1.1e6, 4.7e6])
    expected = np.linalg.svd(centred, compute_uv=False)
    got = spread_singular_values(centred)
    assert np.allclose(got, expected, rtol=1e-9, atol=1e-9 * expected[0])


def test_a_fit_at_its_accuracy_limit_stops_when_the_steps_stop_shrinking(monkeypatch):
    """Six points 0.3 m across, 170 km from the origin, with the translation's z locked
    and 1.6 cm of misfit: the steps level off far above the rounding of the coordinates.
    The iteration ends there (it ran to its cap of 50 before) at the 50-digit optimum."""
    from coordfit.engine.models import ModelSpec
    from coordfit.engine.rotations import opk_deg_to_matrix
    from coordfit.engine.solvers import gauss_newton
    from coordfit.engine.solvers.estimate import estimate

    rng = np.random.default_rng(0)
    P = rng.uniform(-0.16, 0.16, (6, 3)) + 1.7e5
    Q = (1.00001 * P @ opk_deg_to_matrix(10, -20, 25).T + [300.0, -200.0, 50.0]
         + rng.normal(0, 0.016, (6, 3)))
    spec = ModelSpec.build("similarity", locked=("tz",))
    found = estimate(P, Q, None, spec, "lsq")
    assert found.iterations <= 15
    monkeypatch.setattr(gauss_newton, "STALLED_STEPS", 10 ** 9)
    assert estimate(P, Q, None, spec, "lsq").iterations == 50
    start = start_of(found.transform)
    values, _, _ = reference(P, Q, ["tx", "ty", "rx", "ry", "rz", "s"], start)
    T = found.transform
    assert T.translation[2] == 0.0
    assert T.scale == pytest.approx(values["s"], rel=1e-10)
    # the points, not the translation: a rotation's rounding moves it by the lever 170 km
    best = engine.SimilarityTransform.from_helmert(
        values["tx"], values["ty"], 0.0, values["rx"] / ARCSEC, values["ry"] / ARCSEC,
        values["rz"] / ARCSEC, (values["s"] - 1) * 1e6)
    assert np.abs(T(P) - best(P)).max() < 1e-9
