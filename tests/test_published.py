"""Published worked examples (tests/data/published_datasets.json)."""
import numpy as np
import pytest

from coordfit import engine

from helpers import point_sets, published


def residual_table(result):
    return {t: v for t, v in zip(result.target_names, result.residuals)}


def test_stuttgart_unweighted_similarity():
    ds = published("stuttgart_7pt_local_to_wgs84")
    ref = ds["computed_here"]
    result = engine.fit(*point_sets(ds), model="similarity", method="lsq")
    T = result.transform
    np.testing.assert_allclose(T.translation, ref["t"], atol=1e-4)
    assert T.scale == pytest.approx(ref["scale"], abs=1e-10)
    np.testing.assert_allclose(T.rotation, ref["R"], atol=1e-11)
    pv = T.helmert("position_vector")
    np.testing.assert_allclose([pv["rx_arcsec"], pv["ry_arcsec"], pv["rz_arcsec"]],
                               ref["rotation_pv_small_angle_arcsec"], atol=5e-4)
    assert result.sigma0 == pytest.approx(ref["sigma0"], rel=1e-6)
    assert result.rms == pytest.approx(ref["rms_3d"], rel=1e-6)
    assert result.dof == ref["dof"]
    resid = residual_table(result)
    for row in ref["residuals_dst_minus_fit"]:
        np.testing.assert_allclose(resid[row["name"]], [row["dX"], row["dY"], row["dZ"]],
                                   atol=6e-5)
    sd = ref["param_sd_from_GN"]
    np.testing.assert_allclose([result.std["tx"], result.std["ty"], result.std["tz"]],
                               sd["t_m"], atol=0.006)
    np.testing.assert_allclose([result.std[k] for k in ("rx_arcsec", "ry_arcsec", "rz_arcsec")],
                               sd["rot_arcsec"], atol=0.006)
    assert result.std["ds_ppm"] == pytest.approx(sd["scale_ppm"], abs=0.006)


def test_ghilani_wolf_large_kappa():
    ds = published("ghilani_wolf_3d_conformal_4pt")
    ref = ds["computed_here"]
    for method in ("svd", "lsq", "iterative", "rodrigues"):
        result = engine.fit(*point_sets(ds), model="similarity", method=method)
        opk = result.transform.opk_deg()
        expected = ref["omega_phi_kappa"]
        tol = 1e-6 if method != "rodrigues" else 1e-2
        assert opk[0] == pytest.approx(expected["omega_deg"], abs=tol)
        assert opk[1] == pytest.approx(expected["phi_deg"], abs=tol)
        assert opk[2] % 360 == pytest.approx(expected["kappa_deg"], abs=tol)
        if method != "rodrigues":
            assert result.transform.scale == pytest.approx(ref["scale"], rel=1e-9)
            np.testing.assert_allclose(result.transform.translation, ref["t"], atol=1e-5)
            assert result.sigma0 == pytest.approx(ref["sigma0"], rel=1e-6)
            resid = residual_table(result)
            for row in ref["residuals_dst_minus_fit"]:
                np.testing.assert_allclose(resid[row["name"]], [row["dX"], row["dY"], row["dZ"]],
                                           atol=6e-5)


def test_dewitt_3dconf_sample_and_unknown_points():
    ds = published("dewitt_3dconf_sample_6pt")
    ref = ds["computed_here"]
    result = engine.fit(*point_sets(ds), model="similarity")
    assert result.transform.scale == pytest.approx(ref["scale"], rel=1e-10)
    assert result.sigma0 == pytest.approx(ref["sigma0"], rel=1e-6)
    assert result.dof == ref["dof"]
    unknown = np.array([p["src"] for p in ds["unknown_points_src"]])
    np.testing.assert_allclose(result.transform(unknown), ref["unknown_points_transformed"],
                               atol=6e-4)


def test_zeng_large_rotation_noise_free_recovers_truth():
    ds = published("zeng2018_simulated_large_rotation_9pt")
    truth = ds["computed_here"]["true_parameters_recovered"]
    for method in ("svd", "lsq", "iterative", "rodrigues"):
        result = engine.fit(*point_sets(ds), model="similarity", method=method)
        np.testing.assert_allclose(result.transform.rotation, truth["R"], atol=1e-6)
        assert result.transform.scale == pytest.approx(truth["scale"], abs=1e-6)
        np.testing.assert_allclose(result.transform.translation, truth["t"], atol=1e-4)
        assert result.rms == pytest.approx(truth["fit_rms_3d_m"], abs=1e-6)


def test_zeng_noisy_fit():
    ds = published("zeng2018_simulated_large_rotation_9pt")
    names = [p["name"] for p in ds["points"]]
    src = engine.PointSet.from_array(
        [np.add(p["src"], p["noise_src"]) for p in ds["points"]], names)
    dst = engine.PointSet.from_array(
        [np.add(p["dst"], p["noise_dst"]) for p in ds["points"]], names)
    ref = ds["computed_here"]["noisy_fit"]
    result = engine.fit(src, dst, model="similarity", method="lsq")
    assert result.transform.scale == pytest.approx(ref["scale"], abs=1e-9)
    np.testing.assert_allclose(result.transform.translation, ref["t"], atol=1e-5)
    assert result.sigma0 == pytest.approx(ref["sigma0"], rel=1e-6)


def test_geofindkey_local_grid_2d_and_3d():
    ds = published("geofindkey_4pt_local_grid")
    src, dst = point_sets(ds)
    two_d = ds["computed_here"]["two_d"]
    result = engine.fit(src, dst, model="helmert2d")
    T = result.transform
    assert T.translation[0] == pytest.approx(two_d["tx"], abs=1e-5)
    assert T.translation[1] == pytest.approx(two_d["ty"], abs=1e-5)
    assert T.scale == pytest.approx(two_d["scale"], abs=1e-12)
    # the tool's own published output, printed to 1e-10 degrees
    published_2d = ds["published"]["geofindkey_2d"]
    assert T.angle_deg == pytest.approx(published_2d["rotation_deg"], abs=1e-10)
    assert T.scale * np.cos(np.radians(T.angle_deg)) == pytest.approx(published_2d["a"], abs=1e-12)
    assert T.scale * np.sin(np.radians(T.angle_deg)) == pytest.approx(published_2d["b"], abs=1e-11)
    # computed_here residuals are predicted - observed: ours are observed - predicted
    predicted_minus_observed = np.array(two_d["residuals_pred_minus_obs_xy"])
    np.testing.assert_allclose(result.residuals[:, :2], -predicted_minus_observed,
                               atol=6e-5)
    assert np.isnan(result.residuals[:, 2]).all()
    three_d = ds["computed_here"]["three_d_similarity"]
    result = engine.fit(src, dst, model="similarity")
    assert result.transform.scale == pytest.approx(three_d["scale"], abs=1e-12)
    assert result.sigma0 == pytest.approx(three_d["sigma0"], rel=1e-6)
