"""Model options (locks, fixed scale, weights), the affine model, refusals and statistics."""
import numpy as np
import pytest
from scipy.optimize import least_squares

from coordfit import engine
from coordfit.engine.errors import GeometryError, InputError, MatchError
from coordfit.engine.rotations import axis_angle_to_matrix, rotvec_to_matrix
from coordfit.engine.transform import SimilarityTransform


def pair(src, dst, names=None):
    names = names or [f"p{i}" for i in range(len(src))]
    return engine.PointSet.from_array(src, names), engine.PointSet.from_array(dst, names)


@pytest.fixture
def cloud(rng):
    return rng.uniform(-100, 100, (15, 3))


def test_rotation_about_z_only(cloud, rng):
    truth = SimilarityTransform(1.0, axis_angle_to_matrix([0, 0, 1], 163.0), [10, 20, 3], "rigid")
    noisy = truth(cloud) + rng.normal(0, 0.002, cloud.shape)
    result = engine.fit(*pair(cloud, noisy), model="rigid", method="lsq", locked=("rx", "ry"))
    R = result.transform.rotation
    np.testing.assert_allclose(R[2], [0, 0, 1], atol=1e-15)  # exactly about Z
    assert result.values["kappa_deg"] == pytest.approx(163.0, abs=1e-3)
    assert set(result.std) == {"tx", "ty", "tz", "rz_arcsec", "kappa_deg"}
    assert result.dof == 45 - 4
    svd = engine.fit(*pair(cloud, noisy), model="rigid", method="svd", locked=("rx", "ry"))
    np.testing.assert_allclose(svd.transform.rotation, R, atol=1e-12)  # closed form = lsq


def test_locked_translation_needs_lsq(cloud):
    truth = SimilarityTransform(1.0, axis_angle_to_matrix([1, 2, 3], 20.0), [0, 0, 0], "rigid")
    result = engine.fit(*pair(cloud, truth(cloud) + [0.5, -0.3, 0.0]), model="rigid",
                        method="lsq", locked=("tz",))
    assert result.transform.translation[2] == 0.0
    np.testing.assert_allclose(result.transform.translation[:2], [0.5, -0.3], atol=1e-9)
    with pytest.raises(InputError, match="the closed-form svd solver cannot hold translations "
                                         "fixed: use the lsq solver"):
        engine.fit(*pair(cloud, truth(cloud)), model="rigid", method="svd", locked=("tz",))


def test_fixed_scale(cloud):
    truth = SimilarityTransform(1.001, axis_angle_to_matrix([1, 0, 1], 50.0), [1, 2, 3])
    for method in ("svd", "lsq"):
        result = engine.fit(*pair(cloud, truth(cloud)), model="similarity", method=method,
                            fixed_scale=1.0)
        assert result.transform.scale == 1.0
        assert "scale" not in result.std
        assert result.dof == 45 - 6


def test_weights_downweight_a_bad_point(cloud):
    truth = SimilarityTransform(1.0, axis_angle_to_matrix([0, 1, 0], 10.0), [5, 5, 5], "rigid")
    dst = truth(cloud)
    dst[0] += [0.5, 0, 0]  # a blunder
    names = [f"p{i}" for i in range(len(cloud))]
    weights = np.ones(len(cloud))
    weights[0] = 1e-12
    src = engine.PointSet.from_array(cloud, names, weights=weights)
    weighted = engine.fit(src, engine.PointSet.from_array(dst, names), model="rigid")
    unweighted = engine.fit(src, engine.PointSet.from_array(dst, names), model="rigid",
                            use_weights=False)
    np.testing.assert_allclose(weighted.transform.rotation, truth.rotation, atol=1e-9)
    assert np.abs(unweighted.transform.rotation - truth.rotation).max() > 1e-5
    assert weighted.residuals[0, 0] == pytest.approx(0.5, abs=1e-6)
    assert weighted.weighted and not unweighted.weighted


def test_lsq_agrees_with_scipy_least_squares(cloud, rng):
    truth = SimilarityTransform(0.9, axis_angle_to_matrix([1, -1, 2], 77.0), [3, 4, 5])
    dst = truth(cloud) + rng.normal(0, 0.01, cloud.shape)
    w = rng.uniform(0.5, 2.0, len(cloud))
    names = [f"p{i}" for i in range(len(cloud))]
    result = engine.fit(engine.PointSet.from_array(cloud, names, weights=w),
                        engine.PointSet.from_array(dst, names), method="lsq")

    def residual(x):
        R = rotvec_to_matrix(x[3:6])
        return (np.sqrt(w)[:, None] * (dst - (x[6] * cloud @ R.T + x[:3]))).ravel()

    ref = least_squares(residual, np.r_[0, 0, 0, 0, 0, 0, 1.0], xtol=1e-15, ftol=1e-15,
                        gtol=1e-15, method="lm")
    np.testing.assert_allclose(result.transform.rotation, rotvec_to_matrix(ref.x[3:6]), atol=1e-9)
    assert result.transform.scale == pytest.approx(ref.x[6], rel=1e-10)
    # covariance: scipy's J at the optimum gives the same translation std
    J = ref.jac
    cov = np.linalg.inv(J.T @ J) * (ref.fun @ ref.fun) / (45 - 7)
    np.testing.assert_allclose([result.std["tx"], result.std["ty"], result.std["tz"]],
                               np.sqrt(np.diag(cov)[:3]), rtol=1e-4)
    assert result.std["scale"] == pytest.approx(np.sqrt(cov[6, 6]), rel=1e-4)


def test_outlier_is_flagged_not_removed(cloud, rng):
    truth = SimilarityTransform(1.0, np.eye(3), [1, 1, 1], "rigid")
    dst = truth(cloud) + rng.normal(0, 0.001, cloud.shape)
    dst[4] += [0.02, 0.0, 0.0]
    result = engine.fit(*pair(cloud, dst), model="rigid")
    assert result.outliers.tolist() == [i == 4 for i in range(15)]
    assert result.n_common == 15
    assert result.standardized[4] > 3.0
    assert result.max_ds[1] == "p4"


def test_affine_recovers_known_matrix_with_statistics(rng):
    pts = rng.uniform(-10, 10, (10, 3))
    A = np.array([[1.02, 0.01, -0.03], [0.02, 0.97, 0.05], [-0.01, 0.04, 1.1]])
    t = np.array([100.0, -50.0, 20.0])
    dst = pts @ A.T + t + rng.normal(0, 0.001, pts.shape)
    result = engine.fit(*pair(pts, dst), model="affine")
    np.testing.assert_allclose(result.transform.matrix, A, atol=5e-4)
    np.testing.assert_allclose(result.transform.translation, t, atol=5e-3)
    assert result.dof == 30 - 12
    assert len(result.std) == 15 and all(v > 0 for v in result.std.values())
    d = result.to_dict()
    assert d["rotation_matrix"] is None and len(d["matrix"]) == 3
    C, xc = d["paper_form"]["C"], d["paper_form"]["xc"]
    np.testing.assert_allclose((pts - xc) @ np.reshape(C, (3, 3)).T,
                               result.transform(pts), atol=1e-9)
    exact = engine.fit(*pair(pts[:4], dst[:4]), model="affine")
    assert exact.dof == 0 and np.isnan(exact.sigma0)
    assert any("no redundancy" in w for w in exact.warnings)


@pytest.mark.parametrize("model, pts, message", [
    ("rigid", [[0, 0, 0], [1, 1, 1]],
     "the rigid model needs at least 3 common points, found 2: add common points or choose a "
     "model with fewer parameters"),
    ("similarity", [[0, 0, 0], [1, 1, 1], [2, 2, 2], [3.5, 3.5, 3.5]],
     "the common points are collinear, so the rotation about their line is undetermined: "
     "add a common point off the line"),
    ("affine", [[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [2, 3, 0]],
     "the 12-parameter affine transform is underdetermined: the points are coplanar, rank 9 of "
     "12, so infinitely many solutions fit; use at least 4 points that are not coplanar, or the "
     "similarity model"),
])
def test_geometry_refusals(model, pts, message):
    pts = np.asarray(pts, dtype=float)
    with pytest.raises(GeometryError) as err:
        engine.fit(*pair(pts, pts + 1.0), model=model)
    assert str(err.value) == message
    assert err.value.exit_code == 3


def test_mirror_image_refused(cloud):
    mirrored = cloud * [1, 1, -1] + 5.0
    for model in ("rigid", "similarity"):
        with pytest.raises(GeometryError) as err:
            engine.fit(*pair(cloud, mirrored), model=model)
        assert str(err.value) == (
            "the two point sets have opposite handedness (one is a mirror image of the other), "
            "so no rotation can fit them: swap two axes (e.g. X and Y) of one set, or negate one "
            "axis, and run again")
    swapped = mirrored[:, [1, 0, 2]]  # swapping two axes restores the handedness
    assert engine.fit(*pair(cloud, swapped), model="rigid").rms < 1e-9


def test_coplanar_sets_are_not_mistaken_for_mirrors(rng):
    flat = np.column_stack([rng.uniform(-50, 50, (8, 2)), np.zeros(8)])
    truth = SimilarityTransform(1.0, axis_angle_to_matrix([1, 0, 0], 180.0), [0, 0, 10], "rigid")
    result = engine.fit(*pair(flat, truth(flat) + rng.normal(0, 1e-3, (8, 3))), model="rigid")
    np.testing.assert_allclose(result.transform.rotation, truth.rotation, atol=1e-4)


def test_bad_options():
    a, b = pair(np.eye(3), np.eye(3))
    with pytest.raises(InputError, match="unknown model 'conformal': choose one of rigid, "
                                         "similarity, affine, translation, helmert2d"):
        engine.fit(a, b, model="conformal")
    with pytest.raises(InputError, match="lock two rotation axes"):
        engine.fit(a, b, model="rigid", locked=("rz",))
    with pytest.raises(InputError, match="the rodrigues solver applies to the rigid and "
                                         "similarity models; use svd or lsq for translation"):
        engine.fit(a, b, model="translation", method="rodrigues")
    with pytest.raises(InputError, match="the rigid model has scale 1"):
        engine.fit(a, b, model="rigid", fixed_scale=1.1)


def test_no_common_names():
    a = engine.PointSet.from_array(np.eye(3), ["a", "b", "c"], label="m.csv")
    b = engine.PointSet.from_array(np.eye(3), ["x", "y", "z"], label="r.csv")
    with pytest.raises(MatchError) as err:
        engine.fit(a, b)
    assert str(err.value) == ("no point name appears in both m.csv and r.csv: give common "
                              "points the same names, or use free matching")
    assert err.value.hint == (("matching", "free"),)
    assert err.value.exit_code == 4


def test_unmatched_points_are_listed(table1):
    src, dst = table1
    extra = engine.PointSet.from_array(np.vstack([src.coords, [[0, 0, 0]]]),
                                       list(src.names) + ["x9"])
    result = engine.fit(extra, dst.subset(range(7)), model="rigid")
    assert result.unmatched_source == ["m8", "x9"]
    assert result.unmatched_target == []
    assert result.n_common == 7


def test_translation_model(cloud):
    result = engine.fit(*pair(cloud, cloud + [1.0, 2.0, 3.0]), model="translation")
    np.testing.assert_allclose(result.transform.translation, [1, 2, 3], atol=1e-12)
    np.testing.assert_array_equal(result.transform.rotation, np.eye(3))
    assert result.dof == 45 - 3


def test_json_contract_keys(table1):
    d = engine.fit(*table1, model="rigid").to_dict()
    for key in ("model", "method", "match", "n_common", "scale", "rotation_matrix", "translation",
                "rodrigues", "euler_opk_deg", "quaternion", "helmert", "rms", "sum_sq", "sigma0",
                "std", "residuals", "unmatched_source", "unmatched_target"):
        assert key in d
    assert set(d["helmert"]) == {"tx", "ty", "tz", "rx_arcsec", "ry_arcsec", "rz_arcsec", "ds_ppm",
                                 "convention"}
    assert set(d["residuals"][0]) >= {"source", "target", "dx", "dy", "dz", "ds", "outlier"}
    assert d["residuals"][2]["ds"] == pytest.approx(0.1471, abs=1e-4)


@pytest.mark.parametrize("locked", [(), ("rx", "ry"), ("tz",)])
def test_closed_form_normal_equations_equal_dense_ones(cloud, rng, locked):
    from coordfit.engine.models import ModelSpec
    from coordfit.engine.solvers.gauss_newton import SimilarityParametrization
    from coordfit.engine.solvers.normal import dense_normal_equations

    spec = ModelSpec.build("similarity", locked=locked)
    base = SimilarityTransform(1.1, axis_angle_to_matrix([1, 2, 3], 40.0), [1, 2, 3])
    dst = base(cloud) + rng.normal(0, 0.5, cloud.shape)
    w = rng.uniform(0.5, 2, len(cloud))
    param = SimilarityParametrization(cloud, dst, w, spec, base)
    theta = rng.normal(0, 1e-3, param.n_params)
    N, g, cost = param.normal_equations(theta, w)
    N_dense, g_dense, cost_dense = dense_normal_equations(param, theta, w)
    np.testing.assert_allclose(N, N_dense, rtol=1e-10, atol=1e-8)
    np.testing.assert_allclose(g, g_dense, rtol=1e-10, atol=1e-8)
    assert cost == pytest.approx(cost_dense, rel=1e-12)
    v = param.residuals(theta)
    assert cost == pytest.approx(float(np.sum(w[:, None] * v * v)), rel=1e-12)


@pytest.mark.parametrize("model, locked", [("similarity", ()), ("rigid", ("rx", "ry")),
                                           ("rigid", ("tz",)), ("helmert2d", ())])
def test_gauss_newton_converges_from_a_distant_start(cloud, rng, model, locked):
    from coordfit.engine.models import ModelSpec
    from coordfit.engine.solvers import solve_closed_form, solve_lsq
    from coordfit.engine.transform import Helmert2DTransform

    axis = [0, 0, 1] if locked == ("rx", "ry") or model == "helmert2d" else [1, -2, 0.5]
    truth = SimilarityTransform(1.0, axis_angle_to_matrix(axis, 60.0), [3, -2, 0.0], "rigid")
    dst = truth(cloud) + rng.normal(0, 0.01, cloud.shape)
    spec = ModelSpec.build(model, locked=locked)
    if model == "helmert2d":
        start = Helmert2DTransform(0.95, 45.0, 0.0, 0.0)
    else:
        start = SimilarityTransform(1.0, axis_angle_to_matrix(axis, 40.0), [0, 0, 0], model)
    T, iterations = solve_lsq(cloud, dst, None, spec, start=start)
    assert iterations > 2
    if "tz" in locked:  # no closed form: compare with scipy
        from scipy.optimize import least_squares

        def residual(x):
            R = rotvec_to_matrix(x[3:6])
            return (dst - (cloud @ R.T + [x[0], x[1], 0.0])).ravel()

        x = least_squares(residual, np.zeros(6), xtol=1e-14, ftol=1e-14, method="lm").x
        np.testing.assert_allclose(T.rotation, rotvec_to_matrix(x[3:6]), atol=1e-9)
        np.testing.assert_allclose(T.translation, [x[0], x[1], 0.0], atol=1e-8)
    else:
        optimum = solve_closed_form(cloud, dst, None, spec)
        np.testing.assert_allclose(T.matrix, optimum.matrix, atol=1e-10)
        np.testing.assert_allclose(T.translation, optimum.translation, atol=1e-8)


def test_unit_mismatch_warning(table1):
    src, dst = table1
    in_metres = engine.PointSet.from_array(dst.coords / 1000.0, dst.names)
    result = engine.fit(src, in_metres, model="rigid")
    assert result.warnings == [
        "the reference set is 0.001 times the size of the measured set, but the rigid model "
        "keeps scale 1: they look like the measured set in mm and the reference in m: give "
        "each table its unit, or use the similarity model"]
    assert engine.fit(src, dst, model="rigid").warnings == []
    assert engine.fit(src, dst, model="similarity").warnings == []
    similarity = engine.fit(src, in_metres, model="similarity")
    assert similarity.warnings == [
        "the fitted scale 0.00100004 is close to the ratio of mm to m: if the measured "
        "coordinates are in mm and the reference in m, give each table its unit, so that a "
        "rigid fit is possible and the scale shows only what the instrument or datum adds"]
    in_feet = engine.PointSet.from_array(dst.coords / 304.8, dst.names)
    assert "ratio of mm to ft" in engine.fit(src, in_feet, model="similarity").warnings[0]
