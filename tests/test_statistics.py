"""The tests a geodesist expects: redundancy, global test, data snooping, reliability,
checked against a textbook computation written out here with dense matrices."""
import numpy as np
import pytest
from scipy import stats as sps

from coordfit import engine
from coordfit.engine.quantiles import noncentrality, point_level, tau_critical, w_critical
from coordfit.engine.rotations import helmert_to_matrix

from helpers import DATA


def small_case(seed=11, n=6, sigma=0.002):
    rng = np.random.default_rng(seed)
    P = rng.uniform(-40, 40, (n, 3)) + [1000.0, 2000.0, 300.0]
    truth = engine.SimilarityTransform.from_helmert(12.0, -7.0, 3.0, 40.0, -25.0, 90.0, 15.0)
    sig = rng.uniform(0.5, 2.0, n) * sigma
    Q = truth(P) + rng.normal(0, 1, (n, 3)) * sig[:, None]
    return P, Q, sig


def textbook(P, Q, w, x0, sigma0_apriori):
    """Gauss-Markov statistics at the weighted least-squares optimum of (tx, ty, tz, rx,
    ry, rz [arcsec], ds [ppm]), found here by Gauss-Newton from ``x0`` (the optimum is
    the test's own: ``x`` in the result).

    The iterations run about the centroid ``c`` of ``P`` (translation ``s R c + t - c``
    of the points less ``c``): about the origin, 2 km away, the normal equations are so
    ill-conditioned that the iterates wander by 1e-6 ppm. The residuals, and so every
    statistic, are the same either way."""
    c = P.mean(axis=0)
    Pc, Qc = P - c, Q - c

    def model(x):
        R = helmert_to_matrix(*x[3:6])
        return ((1 + x[6] * 1e-6) * Pc @ R.T + x[:3]).ravel()

    def shifted(x, sign):  # the translation about the centroid (+1) or the origin (-1)
        x = np.array(x, dtype=float)
        moved = (1 + x[6] * 1e-6) * helmert_to_matrix(*x[3:6]) @ c - c
        x[:3] += sign * moved
        return x

    steps = np.array([1e-3, 1e-3, 1e-3, 1.0, 1.0, 1.0, 1.0])

    def jacobian(x):
        return np.column_stack([(model(x + e) - model(x - e)) / (2 * e.sum())
                                for e in np.diag(steps)])
    root = np.sqrt(np.repeat(w, 3))
    x0 = shifted(x0, +1)
    for _ in range(20):
        dx = np.linalg.lstsq(root[:, None] * jacobian(x0), root * (Qc.ravel() - model(x0)),
                             rcond=None)[0]
        x0 = x0 + dx
        if np.max(np.abs(dx) / steps) < 1e-12:
            break
    v = Qc.ravel() - model(x0)
    J = jacobian(x0)
    Pm = np.diag(np.repeat(w, 3))
    Qxx = np.linalg.inv(J.T @ Pm @ J)
    Qvv = np.linalg.inv(Pm) - J @ Qxx @ J.T
    dof = v.size - 7
    vtpv = v @ Pm @ v
    r = np.diag(Qvv @ Pm)
    wtest = v / (sigma0_apriori * np.sqrt(np.diag(Qvv)))
    point = np.array([v[3 * k:3 * k + 3] @ np.linalg.inv(Qvv[3 * k:3 * k + 3, 3 * k:3 * k + 3])
                      @ v[3 * k:3 * k + 3] for k in range(len(P))]) / (3 * sigma0_apriori ** 2)
    return {"dof": dof, "vtpv": vtpv, "r": r, "w": wtest, "point": point, "J": J, "v": v,
            "x": shifted(x0, -1)}


def test_w_tests_global_test_and_redundancy_match_the_textbook():
    P, Q, sig = small_case()
    src = engine.PointSet.from_array(P)
    dst = engine.PointSet.from_array(Q, names=src.names, sigmas=sig)
    result = engine.fit(src, dst, model="similarity")
    h = result.transform.helmert("position_vector")
    x0 = np.array([h["tx"], h["ty"], h["tz"], h["rx_arcsec"], h["ry_arcsec"], h["rz_arcsec"],
                   h["ds_ppm"]])
    ref = textbook(P, Q, 1 / sig ** 2, np.zeros(7), 1.0)
    np.testing.assert_allclose(ref["x"], x0, rtol=0, atol=1e-7)  # the same optimum
    assert result.sigma0_apriori == 1.0
    assert result.dof == ref["dof"] == 11
    np.testing.assert_allclose(result.redundancy.ravel(), ref["r"], atol=1e-6)
    np.testing.assert_allclose(result.w.ravel(), ref["w"], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(result.point_statistic, ref["point"], rtol=1e-5)
    g = result.global_test
    assert g["statistic"] == pytest.approx(ref["vtpv"], rel=1e-9)
    assert g["lower"] == pytest.approx(sps.chi2.ppf(0.025, 11))
    assert g["upper"] == pytest.approx(sps.chi2.ppf(0.975, 11))
    assert g["passed"] == bool(g["lower"] <= ref["vtpv"] <= g["upper"])
    assert result.w_kind == "w" and result.w_critical == pytest.approx(3.2905, abs=1e-4)


@pytest.mark.parametrize("model, locked", [("rigid", ()), ("similarity", ()), ("affine", ()),
                                           ("translation", ()), ("helmert2d", ()),
                                           ("similarity", ("rx", "ry")), ("rigid", ("tz",))])
def test_redundancy_numbers_sum_to_the_degrees_of_freedom(model, locked):
    P, Q, sig = small_case(n=7)
    method = "lsq" if "tz" in locked else "svd"
    result = engine.fit(engine.PointSet.from_array(P, sigmas=sig),
                        engine.PointSet.from_array(Q, sigmas=sig), model=model,
                        locked=locked, method=method)
    assert np.nansum(result.redundancy) == pytest.approx(result.dof, abs=1e-8)
    assert ((result.redundancy >= 0) & (result.redundancy <= 1)).all()


def test_one_metre_blunder_among_five_points_is_flagged():
    rng = np.random.default_rng(2)
    P = rng.uniform(0, 200, (5, 3))
    truth = engine.SimilarityTransform.from_helmert(100.0, 50.0, 10.0, 5.0, -3.0, 200.0, 8.0)
    Q = truth(P) + rng.normal(0, 0.001, (5, 3))
    Q[3] += [1.0, 0.0, 0.0]
    names = ["a", "b", "c", "d", "e"]
    result = engine.fit(engine.PointSet.from_array(P, names, sigmas=np.full(5, 0.001)),
                        engine.PointSet.from_array(Q, names, sigmas=np.full(5, 0.001)))
    assert result.outliers.tolist() == [False, False, False, True, False]
    assert result.suspect == "d"
    assert not result.global_test["passed"]


def test_without_sigmas_pope_tau_test():
    """Without stated sigmas, Pope's tau of each coordinate and its critical value are
    those of the dense textbook computation: tau_i = v_i / (s0 sqrt(Qvv_ii)) with the
    a-posteriori s0 = sqrt(vTPv / r), Qvv = Qll - A (A'PA)^-1 A', and the critical value
    from tau's own distribution with r = 3n - 7 degrees of freedom."""
    P, Q, _ = small_case(n=8)
    Q[2] += [0.0, 0.05, 0.0]
    result = engine.fit(engine.PointSet.from_array(P), engine.PointSet.from_array(Q))
    assert result.sigma0_apriori is None and result.global_test is None
    assert result.w_kind == "tau"
    h = result.transform.helmert("position_vector")
    x0 = np.array([h["tx"], h["ty"], h["tz"], h["rx_arcsec"], h["ry_arcsec"], h["rz_arcsec"],
                   h["ds_ppm"]])
    ones = np.ones(len(P))
    r = 3 * len(P) - 7  # counted here: 24 coordinates, 7 unknowns
    # the engine's estimate is the test's own least-squares optimum
    np.testing.assert_allclose(textbook(P, Q, ones, np.zeros(7), 1.0)["x"], x0, rtol=0,
                               atol=1e-7)
    s0 = np.sqrt(textbook(P, Q, ones, x0, 1.0)["vtpv"] / r)
    tau = textbook(P, Q, ones, x0, s0)["w"]  # v_i / (s0 sqrt(Qvv_ii))
    assert result.dof == r == 17
    assert result.sigma0 == pytest.approx(s0, rel=1e-9)
    np.testing.assert_allclose(result.w.ravel(), tau, rtol=1e-5, atol=1e-6)
    # the blunder of 5 cm in y of the third point has the largest tau by far
    assert int(np.argmax(np.abs(tau))) == 3 * 2 + 1
    # The critical value at the per-coordinate level alpha0 = 0.001, two-sided (no
    # Bonferroni division by the number of coordinates). With t Student's quantile of
    # r - 1 degrees of freedom, tau = sqrt(r) t / sqrt(r - 1 + t^2) (Pope 1976) ...
    alpha0 = 0.001
    t = sps.t.ppf(1 - alpha0 / 2, r - 1)
    from_t = np.sqrt(r) * t / np.sqrt(r - 1 + t * t)
    # ... and, without the t distribution, tau^2 / r ~ Beta(1/2, (r - 1) / 2)
    from_beta = np.sqrt(r * sps.beta.ppf(1 - alpha0, 0.5, (r - 1) / 2))
    assert from_t == pytest.approx(from_beta, rel=1e-9)
    assert result.w_critical == pytest.approx(from_t, rel=1e-9)
    assert result.w_critical == pytest.approx(from_beta, rel=1e-9)
    # the neighbouring degrees of freedom give values the check tells apart
    for wrong in (r - 1, r + 1):
        tw = sps.t.ppf(1 - alpha0 / 2, wrong - 1)
        assert abs(np.sqrt(wrong) * tw / np.sqrt(wrong - 1 + tw * tw) - from_t) > 1e-3
    assert result.suspect == "P3"


def test_critical_values_are_those_of_their_distributions():
    c = tau_critical(0.001, 9)
    t = c * np.sqrt(8) / np.sqrt(9 - c * c)  # tau -> Student t with dof - 1
    assert 2 * sps.t.sf(t, 8) == pytest.approx(0.001, rel=1e-9)
    assert w_critical(0.001) == pytest.approx(sps.norm.isf(0.0005))
    lam = noncentrality(0.001, 0.80)
    crit = sps.chi2.isf(point_level(3, 0.001, 0.80), 3)
    assert sps.ncx2.sf(crit, 3, lam) == pytest.approx(0.80, abs=1e-9)  # same power as 1-D


def test_stuttgart_centroid_parameters():
    import json
    ds = next(d for d in json.load(open(DATA / "published_datasets.json"))["datasets"]
              if d["id"] == "stuttgart_7pt_local_to_wgs84")
    names = [p["name"] for p in ds["points"]]
    src = engine.PointSet.from_array([p["src"] for p in ds["points"]], names=names)
    dst = engine.PointSet.from_array([p["dst"] for p in ds["points"]], names=names)
    result = engine.fit(src, dst, method="lsq")
    mb = result.centroid
    for k in ("tx", "ty", "tz"):
        assert mb["std"][k] == pytest.approx(0.029, abs=0.0005)  # about the centroid
        assert result.std[k] > 9.0                                # about the geocentre
    moved = result.transform.apply(np.asarray(mb["centroid"]))
    np.testing.assert_allclose(moved, np.asarray(mb["centroid"]) + [mb["values"][k] for k in
                                                                    ("tx", "ty", "tz")])
    names, cov = result.covariance
    corr = result.correlation()
    assert np.allclose(np.diag(corr), 1.0)
    assert np.sqrt(cov[names.index("tx"), names.index("tx")]) == pytest.approx(result.std["tx"])


def test_precision_of_transformed_points_matches_a_monte_carlo():
    rng = np.random.default_rng(21)
    P = rng.uniform(0, 100, (6, 3))
    truth = engine.SimilarityTransform.from_helmert(5.0, -3.0, 2.0, 30.0, -20.0, 60.0, 10.0)
    sigma = 0.005
    new = np.array([[150.0, 120.0, 10.0], [50.0, 50.0, 50.0]])
    runs = []
    for _ in range(1500):
        Q = truth(P) + rng.normal(0, sigma, P.shape)
        r = engine.fit(engine.PointSet.from_array(P), engine.PointSet.from_array(Q))
        runs.append(r.transform(new))
    spread = np.std(np.array(runs), axis=0)
    Q = truth(P) + rng.normal(0, sigma, P.shape)
    result = engine.fit(engine.PointSet.from_array(P), engine.PointSet.from_array(Q),
                        sigma0_apriori=None)
    rows = result.transformed_precision(new)
    # the a-posteriori sigma0 of one fit scatters; compare the shape at the true sigma
    factor = sigma / result.sigma0
    for k in range(2):
        got = np.array([rows[k]["sx"], rows[k]["sy"], rows[k]["sz"]]) * factor
        np.testing.assert_allclose(got, spread[k], rtol=0.08)
        assert rows[k]["ellipse_a"] >= rows[k]["ellipse_b"] > 0
    # the far point is less precise than the one inside the network
    assert rows[0]["sx"] > rows[1]["sx"]


def test_applied_points_carry_their_precision_in_fit_and_apply(tmp_path):
    import json

    from click.testing import CliRunner

    from coordfit.excel_addin.frontends.cli import main

    from helpers import EXAMPLES

    m, r = str(EXAMPLES / "seed1_measured.csv"), str(EXAMPLES / "seed1_reference.csv")
    new = tmp_path / "new.csv"
    new.write_text("n1,1000,-2000,-1150\nn2,5000,-5000,-1000\n")
    out = CliRunner().invoke(main, ["fit", m, r, "--model", "rigid", "--json", "--apply",
                                    str(new)]).stdout
    data = json.loads(out)
    fitted = data["applied"]
    assert set(fitted[0]) >= {"sx", "sy", "sz", "ellipse_a", "ellipse_b", "ellipse_azimuth_deg"}
    assert fitted[1]["sx"] > fitted[0]["sx"]  # n2 lies far outside the network
    params = tmp_path / "fit.json"
    params.write_text(out)
    stored = json.loads(CliRunner().invoke(main, ["apply", str(new), "--params", str(params),
                                                  "--json"]).stdout)["applied"]
    for a, b in zip(fitted, stored):
        for k in ("x", "y", "z"):
            assert a[k] == pytest.approx(b[k], abs=1e-9)
        for k in ("sx", "sy", "sz", "ellipse_a", "ellipse_b"):
            assert b[k] == pytest.approx(a[k], rel=1e-4)


@pytest.mark.parametrize("kind", ["huber", "danish"])
def test_robust_estimation_resists_gross_errors(kind):
    rng = np.random.default_rng(6)
    P = rng.uniform(0, 100, (12, 3))
    truth = engine.SimilarityTransform.from_helmert(10.0, 20.0, 5.0, 50.0, -30.0, 80.0, 20.0)
    Q = truth(P) + rng.normal(0, 0.002, P.shape)
    Q[3] += [0.5, 0.0, 0.0]
    Q[8] += [0.0, -0.4, 0.3]
    src, dst = engine.PointSet.from_array(P), engine.PointSet.from_array(Q)
    plain = engine.fit(src, dst)
    robust = engine.fit(src, dst, robust=kind)
    inside = np.array([[50.0, 50.0, 50.0]])
    err_plain = np.abs(plain.transform(inside) - truth(inside)).max()
    err_robust = np.abs(robust.transform(inside) - truth(inside)).max()
    assert err_robust < 0.01 < err_plain if kind == "danish" else err_robust < err_plain / 2
    weights = robust.robust["weights"]
    assert weights[3] < 0.2 and weights[8] < 0.2
    assert np.delete(weights, [3, 8]).min() > 0.5
    assert robust.outliers[3] and robust.outliers[8]  # the tests run on the final solution
    row = robust.to_dict()["residuals"][3]
    assert row["robust_weight"] == pytest.approx(weights[3])


def fit_and_refit_with_mdb(P, Q, sig, k):
    """The fit, and the fit with point ``k`` biased by its largest minimal detectable bias
    (in that coordinate): (result, names, predicted effect, biased result)."""
    src = engine.PointSet.from_array(P)
    result = engine.fit(src, engine.PointSet.from_array(Q, names=src.names, sigmas=sig))
    names, effect = result.mdb_effect()
    axis = int(np.argmax(result.mdb[k]))
    biased = Q.copy()
    biased[k, axis] += result.mdb[k, axis]
    moved = engine.fit(src, engine.PointSet.from_array(biased, names=src.names, sigmas=sig))
    return result, names, effect, moved


def test_mdb_effect_on_the_parameters_is_what_the_bias_does_to_the_fit():
    P, Q, sig = small_case(n=7)
    k = 2
    result, names, effect, moved = fit_and_refit_with_mdb(P, Q, sig, k)
    for name in ("tx", "ty", "tz", "ds_ppm", "rz_arcsec"):
        shift = abs(moved.values[name] - result.values[name])
        assert effect[k, names.index(name)] == pytest.approx(shift, rel=1e-3, abs=1e-9)
    row = result.to_dict()["residuals"][k]
    assert set(row["mdb_effect"]) == set(names)


def test_cli_statistics_options_and_verdicts():
    import json

    from click.testing import CliRunner

    from coordfit.excel_addin.frontends.cli import main

    from helpers import EXAMPLES

    m, r = str(EXAMPLES / "seed1_measured.csv"), str(EXAMPLES / "seed1_reference.csv")
    res = CliRunner().invoke(main, ["fit", m, r, "--model", "rigid", "--sigma0", "0.05",
                                    "--h-tolerance", "0.1", "--v-tolerance", "0.05", "--json"])
    d = json.loads(res.stdout)
    assert d["sigma0_apriori"] == 0.05
    assert d["global_test"]["statistic"] == pytest.approx(d["sum_sq"] / 0.05 ** 2)
    assert d["tolerances"]["h_v_tolerance"] == (
        "FAIL: 2 point(s) with dH > 0.1, 0 point(s) with |dZ| > 0.05")
    res = CliRunner().invoke(main, ["fit", m, r, "--alpha0", "2"])
    assert res.exit_code == 2
    assert res.stderr == ("coordfit: error: --alpha0 2: it must be a probability between 0 and "
                          "1, e.g. 0.05\n")


def test_weighted_sigma0_is_labelled_unitless():
    from coordfit.excel_addin.frontends import udf_core
    from coordfit.excel_addin.present.layout import report_layout

    P, Q, sig = small_case()
    src = engine.PointSet.from_array(P)
    dst = engine.PointSet.from_array(Q, names=src.names, sigmas=sig)
    result = engine.fit(src, dst)
    summary = report_layout(result, src, settings={"units": "m"})[0]
    row = next(r for r in summary.rows if r and r[0] == "sigma0")
    assert row[3] == "unitless (weighted)"
    table = [["Name", "X", "Y", "Z", "Use", "Sigma"]] + [
        [n, *c, "Y", s] for n, c, s in zip(src.names, Q.tolist(), sig)]
    measured = [["Name", "X", "Y", "Z"]] + [[n, *c] for n, c in zip(src.names, P.tolist())]
    rows = {r[0]: r for r in udf_core.fit_table(measured, table)}
    assert rows["sigma0"][1] == pytest.approx(result.sigma0) and rows["sigma0"][3] == "unitless"


@pytest.mark.parametrize("model", ["similarity", "rigid", "affine"])
def test_per_axis_sigmas_give_the_weighted_least_squares_optimum(model):
    from scipy.optimize import least_squares

    from coordfit.engine.rotations import rotvec_to_matrix

    rng = np.random.default_rng(31)
    n = 8
    P = rng.uniform(-30, 30, (n, 3))
    truth = engine.SimilarityTransform.from_helmert(1.0, 2.0, 3.0, 100.0, -50.0, 200.0,
                                                    30.0 if model != "rigid" else 0.0)
    sig = rng.uniform(0.001, 0.01, (n, 3))
    Q = truth(P) + rng.normal(0, 1, (n, 3)) * sig
    result = engine.fit(engine.PointSet.from_array(P),
                        engine.PointSet.from_array(Q, sigmas=sig), model=model)
    if model == "affine":
        def residual(x):
            return ((Q - (P @ x[:9].reshape(3, 3).T + x[9:])) / sig).ravel()
        x0 = np.r_[np.eye(3).ravel(), 0, 0, 0]
    else:
        def residual(x):
            s = x[6] if model == "similarity" else 1.0
            return ((Q - (s * P @ rotvec_to_matrix(x[3:6]).T + x[:3])) / sig).ravel()
        x0 = np.r_[0, 0, 0, 0, 0, 0, 1.0]
    ref = least_squares(residual, x0, method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15)
    if model == "affine":
        np.testing.assert_allclose(result.transform.matrix, ref.x[:9].reshape(3, 3), atol=1e-10)
    else:
        np.testing.assert_allclose(result.transform.rotation, rotvec_to_matrix(ref.x[3:6]),
                                   atol=1e-10)
    vtpv = float(ref.fun @ ref.fun)
    assert result.global_test["statistic"] == pytest.approx(vtpv, rel=1e-8)
    assert np.nansum(result.redundancy) == pytest.approx(result.dof, abs=1e-8)
    # per-axis precision of a transformed point includes its own per-axis sigmas
    rows = result.transformed_precision(np.zeros((1, 3)), np.array([[1e-4, 0.0, 0.0]]))
    assert rows[0]["sx"] > rows[0]["sy"] or model == "affine"


def test_uncontrolled_point_is_named_and_centroid_rows_are_on_the_summary():
    from coordfit.excel_addin.present.layout import report_layout

    rng = np.random.default_rng(9)
    P = np.vstack([rng.uniform(0, 10, (5, 3)), [[500.0, 500.0, 500.0]]])  # one far point
    Q = P + [1.0, 2.0, 3.0] + rng.normal(0, 0.001, P.shape)
    src, dst = engine.PointSet.from_array(P), engine.PointSet.from_array(Q)
    result = engine.fit(src, dst, model="affine")
    r = np.nansum(result.redundancy, axis=1)
    assert r[5] < 0.1 and r[:5].min() > 0.1
    assert any(w.startswith("uncontrolled point P6: redundancy below 0.1") for w in result.warnings)
    summary = report_layout(result, src, settings={"units": "m"})[0]
    rows = {row[0]: row for row in summary.rows if row}
    mb = result.centroid
    assert rows["Translation X about centroid"][1:3] == [pytest.approx(mb["values"]["tx"]),
                                                         pytest.approx(mb["std"]["tx"])]


def test_mdb_effect_with_per_axis_sigmas_is_what_the_bias_does():
    P, Q, _ = small_case(n=7)
    sig = np.random.default_rng(3).uniform(0.001, 0.004, (7, 3))
    k = 4
    result, names, effect, moved = fit_and_refit_with_mdb(P, Q, sig, k)
    shift = abs(moved.values["tx"] - result.values["tx"])
    assert effect[k, names.index("tx")] == pytest.approx(shift, rel=1e-3, abs=1e-9)
    assert "mdb_effect" in result.to_dict()["residuals"][k]


@pytest.mark.parametrize("model, locked, weights", [
    ("similarity", (), None), ("similarity", ("tz",), "point"), ("rigid", ("tx", "ty"), "axis"),
    ("helmert2d", (), "point"), ("affine", (), "axis")])
def test_moment_normal_matrix_is_the_dense_sum_at_utm_size(model, locked, weights):
    """N from the 4x4 moments of the centred points equals sum J_k^T P_k J_k formed point
    by point, for locked translations (their lever arm is in J's constant part) and for
    weights per point or per axis, with coordinates of UTM size."""
    from coordfit.engine.models import ModelSpec
    from coordfit.engine.pair_estimator import _parametrization
    from coordfit.engine.solvers.estimate import estimate
    from coordfit.engine.solvers.normal import dense_normal_equations, moment_normal_matrix
    rng = np.random.default_rng(5)
    P = rng.uniform(-300, 300, (40, 3)) + [4.5e5, 5.4e6, 250.0]
    Q = P @ helmert_to_matrix(3.0, -2.0, 40.0).T * 1.00001 + [60.0, -30.0, 5.0]
    Q = Q + rng.normal(0, 0.003, Q.shape)
    w = {None: None, "point": rng.uniform(0.5, 2.0, 40),
         "axis": rng.uniform(0.5, 2.0, (40, 3))}[weights]
    spec = ModelSpec.build(model, locked=locked)
    transform = estimate(P, Q, w, spec, "lsq" if model != "affine" else "svd").transform
    param = _parametrization(P, Q, w, spec, transform)
    theta = np.zeros(param.n_params)
    dense, _, _ = dense_normal_equations(param, theta, w)
    moments = moment_normal_matrix(param, theta, w)
    scale = np.sqrt(np.outer(np.diag(dense), np.diag(dense)))
    assert np.max(np.abs(moments - dense) / scale) < 1e-12


@pytest.mark.parametrize("model, locked, convention, angles", [
    ("similarity", (), "position_vector", (20.0, -35.0, 140.0)),
    ("similarity", (), "coordinate_frame", (20.0, -35.0, 140.0)),
    ("rigid", ("rx", "ry"), "coordinate_frame", (0.0, 0.0, -100.0)),
    ("rigid", ("tz",), "position_vector", (3.0, 88.0, 10.0)),   # near gimbal lock
    ("helmert2d", (), "position_vector", (0.0, 0.0, 33.0)),
])
def test_exact_angle_derivatives_equal_central_differences(model, locked, convention, angles):
    # the exact rows that replace numerical differentiation agree with it, at UTM size
    from coordfit.engine.pair_estimator import _parametrization
    from coordfit.engine.parameters import parameter_values
    from coordfit.engine.result import ANGULAR
    from coordfit.engine.rotations import opk_deg_to_matrix
    from coordfit.engine.stats import value_jacobian

    rng = np.random.default_rng(4)
    P = rng.uniform(-300, 300, (6, 3)) + [4.5e5, 5.2e6, 200.0]
    R = opk_deg_to_matrix(*angles)
    Q = 1.00003 * P @ R.T + [-40.0, 75.0, 3.0] + rng.normal(0, 0.002, (6, 3))
    src, dst = engine.PointSet.from_array(P), engine.PointSet.from_array(Q)
    r = engine.fit(src, dst, model=model, method="lsq", locked=locked, convention=convention)
    param = _parametrization(P, Q, None, r.spec, r.transform)
    axes = r.spec.free_rotation_axes if model != "helmert2d" else ()

    def values_of(T):
        return parameter_values(T, model, convention, axes)

    names = list(values_of(r.transform))
    exact = value_jacobian(values_of, param, names, ANGULAR, param.angle_rows(convention))
    numeric = value_jacobian(values_of, param, names, ANGULAR)
    assert exact.shape == (len(names), param.n_params)
    scale = np.abs(numeric).max(axis=1, keepdims=True) + 1e-12
    assert np.abs(exact - numeric).max() / scale.max() < 1e-6
    assert (np.abs(exact - numeric) / scale).max() < 1e-5
    # and the fit reports the standard deviations of the exact rows
    cov = r._parameter_cov
    for i, k in enumerate(names):
        if k in r.std:
            assert r.std[k] == pytest.approx(np.sqrt(exact[i] @ cov @ exact[i]), rel=1e-12)


@pytest.mark.parametrize("s0", [0.05, 0.002, 2.0])
def test_an_a_priori_sigma0_scales_the_tests_and_the_mdb_as_the_textbook(s0):
    """With ``sigma0_apriori`` other than 1 (relative weights of 1): Baarda's w, the
    point test v_k' Qvv_k^-1 v_k / (3 sigma0^2) and the MDB sigma0 sqrt(lambda0 / (p r))
    of the dense textbook computation, lambda0 from the normal quantiles."""
    P, Q, _ = small_case()
    src = engine.PointSet.from_array(P)
    dst = engine.PointSet.from_array(Q, names=src.names)
    result = engine.fit(src, dst, model="similarity", sigma0_apriori=s0)
    h = result.transform.helmert("position_vector")
    x0 = np.array([h["tx"], h["ty"], h["tz"], h["rx_arcsec"], h["ry_arcsec"], h["rz_arcsec"],
                   h["ds_ppm"]])
    ref = textbook(P, Q, np.ones(len(P)), x0, s0)
    assert result.sigma0_apriori == s0 and result.w_kind == "w"
    np.testing.assert_allclose(result.w.ravel(), ref["w"], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(result.point_statistic, ref["point"], rtol=1e-5)
    lambda0 = (sps.norm.ppf(1 - 0.001 / 2) + sps.norm.ppf(0.80)) ** 2
    mdb = s0 * np.sqrt(lambda0 / ref["r"])
    np.testing.assert_allclose(result.mdb.ravel(), mdb, rtol=1e-5)
    assert result.global_test["statistic"] == pytest.approx(ref["vtpv"] / s0 ** 2, rel=1e-9)


@pytest.mark.parametrize("s0", [0.05, 2.0])
def test_the_mdb_beside_an_untestable_point_scales_with_the_a_priori_sigma0(s0):
    """A point given with a sigma of 1e-8 m among points of 2 mm is fitted exactly: its
    redundancy is below 1e-10, so it is untestable (NaN). The other points' w and MDB
    sigma0 sqrt(lambda0 / (p r)) are those of the dense textbook, with the a-priori
    sigma0."""
    P, Q, sig = small_case(n=7)
    sig[0] = 1e-8
    src = engine.PointSet.from_array(P)
    dst = engine.PointSet.from_array(Q, names=src.names, sigmas=sig)
    result = engine.fit(src, dst, model="similarity", sigma0_apriori=s0)
    h = result.transform.helmert("position_vector")
    x0 = np.array([h["tx"], h["ty"], h["tz"], h["rx_arcsec"], h["ry_arcsec"], h["rz_arcsec"],
                   h["ds_ppm"]])
    with np.errstate(invalid="ignore"):  # the heavy point's dense Qvv is rounding
        ref = textbook(P, Q, 1 / sig ** 2, x0, s0)
    # the redundancy from a QR of the whitened design: the dense Qvv of the textbook would
    # lose the heavy point's weight of 1e16 to rounding
    p = np.repeat(1 / sig ** 2, 3)
    basis, _ = np.linalg.qr(np.sqrt(p)[:, None] * ref["J"])
    r = 1.0 - (basis ** 2).sum(axis=1)
    assert np.all(r[:3] < 1e-10) and np.all(r[3:] > 0.05)
    assert np.isnan(result.mdb[0]).all() and np.isnan(result.w[0]).all()
    lambda0 = (sps.norm.ppf(1 - 0.001 / 2) + sps.norm.ppf(0.80)) ** 2
    mdb = s0 * np.sqrt(lambda0 / (p[3:] * r[3:]))
    np.testing.assert_allclose(result.mdb.ravel()[3:], mdb, rtol=1e-5)
    w = ref["v"][3:] / (s0 * np.sqrt(r[3:] / p[3:]))
    np.testing.assert_allclose(result.w.ravel()[3:], w, rtol=1e-5, atol=1e-6)
