"""The adjustment statistics of :mod:`coordfit.engine.stats` against a dense Gauss-Markov
computation written out here: ``Qxx = (Jᵀ P J)⁻¹``, ``Qvv = P⁻¹ - J Qxx Jᵀ``, redundancy
``diag(Qvv P)``, Baarda's ``w_i = (P v)_i / (σ0 sqrt((P Qvv P)_ii))``, the point test
``v_kᵀ Qvv,k⁻¹ v_k``, the minimal detectable bias ``σ0 sqrt(λ0 / (P Qvv P)_ii)``.

The model is a made-up one, affine in each point's centred coordinates as every model of
the engine is (``J_k = G_0 + Σ_j p_kj G_j``), with random blocks ``G``, for every layout
of the weights (none, per point, per axis, a full matrix per point), 1, 2 and 3
observations per point, robust factors and an a-priori sigma0. The residuals are those
of the weighted least-squares estimate (``Jᵀ P v = 0``)."""
import warnings

import numpy as np
import pytest

from coordfit.engine.stats import (
    SCALE_DERIVATIVES,
    TESTABLE,
    UNCONTROLLED_REDUNDANCY,
    adjust,
    observation_weights,
    point_redundancy,
    propagate,
    statistics_of,
    value_jacobian,
    weight_blocks,
)

LAMBDA0 = 12.5  # not the default 17.07: the argument must be the one used


class Model:
    """A linear model with Jacobian blocks ``G`` (4, d, u) at the centred points ``pc``."""

    def __init__(self, pc, G, v):
        self.pc, self.G, self.v = pc, G, v

    @property
    def n_params(self):
        return self.G.shape[2]

    @property
    def jacobian_pc(self):
        return self.pc

    def residuals(self, theta, rows=slice(None)):
        # the statistics are those of the base estimate: theta = 0, one per parameter
        assert np.shape(theta) == (self.n_params,) and not np.any(theta)
        return self.v[rows]

    def base_blocks(self):
        return self.G

    def jacobian_at(self, theta, pc):
        return point_jacobians(pc, self.G)


def point_jacobians(pc, G):
    return np.stack([G[0] + sum(p[j] * G[j + 1] for j in range(3)) for p in pc])


def dense_weights(weights, n, d):
    """The block-diagonal weight matrix (n d, n d) of any layout."""
    P = np.zeros((n * d, n * d))
    for k in range(n):
        if weights is None:
            W = np.eye(d)
        else:
            w = np.asarray(weights, dtype=float)
            W = (w[k] * np.eye(d) if w.ndim == 1 else
                 np.diag(w[k, :d]) if w.ndim == 2 else w[k, :d, :d])
        P[k * d:(k + 1) * d, k * d:(k + 1) * d] = W
    return P


def own_blocks(weights, n, d):
    P = dense_weights(weights, n, d)
    return [P[k * d:(k + 1) * d, k * d:(k + 1) * d] for k in range(n)]


def case(n, d, u, layout, seed=0, factor=None):
    """Random points, blocks and weights; the residuals of the estimate with the weights
    times the factors."""
    rng = np.random.default_rng(seed)
    pc = rng.normal(0, 10, (n, 3))
    G = rng.normal(0, 1, (4, d, u)) * np.array([1.0, 0.1, 0.1, 0.1])[:, None, None]
    if layout is None:
        weights = None
    elif layout == "point":
        weights = rng.uniform(0.5, 4.0, n)
    elif layout == "axis":
        weights = rng.uniform(0.5, 4.0, (n, d))
    else:
        M = rng.normal(0, 1, (n, d, d))
        weights = M @ M.transpose(0, 2, 1) + 0.5 * np.eye(d)
    J = point_jacobians(pc, G).reshape(n * d, u)
    P = dense_weights(weights, n, d)
    Pf = P if factor is None else dense_weights(weight_blocks(weights, n, d)
                                                * np.asarray(factor)[:, None, None], n, d)
    ell = rng.normal(0, 1, n * d)
    v = ell - J @ np.linalg.solve(J.T @ Pf @ J, J.T @ Pf @ ell) if u else ell
    return Model(pc, G, v.reshape(n, d)), weights, J, Pf


def dense(model, weights, J, Pf, sigma0_apriori=None, factor=None, lambda0=LAMBDA0):
    """Every statistic of :class:`Adjustment`, densely. With factors each point is tested
    at its own weight, the others at their factored weights: the estimate with that
    weight matrix gives the point's residual and its block of Qvv."""
    v = model.v
    n, d = v.shape
    u = J.shape[1]
    vf = v.reshape(-1)
    dof = n * d - u
    vtpv = vf @ Pf @ vf
    sigma0 = np.sqrt(vtpv / dof) if dof > 0 else np.nan
    scale = sigma0 if sigma0_apriori is None else sigma0_apriori
    Qxx = np.linalg.inv(J.T @ Pf @ J) if u else np.zeros((0, 0))
    own = own_blocks(weights, n, d)
    out = {k: np.full((n, d), np.nan) for k in ("r", "std", "w", "mdb")}
    quad = np.full(n, np.nan)
    for k in range(n):
        rows = slice(k * d, (k + 1) * d)
        Pk = Pf.copy()
        Pk[rows, rows] = own[k]
        if factor is None or not u:
            vk = vf
            Q = np.linalg.inv(Pk) - (J @ Qxx @ J.T if u else 0)
        else:
            Nk = J.T @ Pk @ J
            vk = vf - J @ np.linalg.solve(Nk, J.T @ Pk @ vf)
            Q = np.linalg.inv(Pk) - J @ np.linalg.solve(Nk, J.T)
        W, Qk, x = own[k], Q[rows, rows], vk[rows]
        pqp = np.diag(W @ Qk @ W)
        out["r"][k] = np.diag(Qk @ W)
        out["std"][k] = (W @ x) / (sigma0 * np.sqrt(pqp))
        out["w"][k] = (W @ x) / (scale * np.sqrt(pqp))
        out["mdb"][k] = scale * np.sqrt(lambda0 / pqp)
        quad[k] = x @ np.linalg.solve(Qk, x)
    if sigma0_apriori is not None:
        point = quad / (d * sigma0_apriori ** 2)
    elif dof > d:
        point = (quad / d) / ((vtpv - quad) / (dof - d))
    else:
        point = np.full(n, np.nan)
    return {"dof": dof, "vtpv": vtpv, "sigma0": sigma0, "Qxx": Qxx, "v": v,
            "cov": Qxx * sigma0 ** 2 if dof > 0 else Qxx * np.nan, "point": point, **out}


def compare(adj, ref, rtol=1e-8):
    assert adj.dof == ref["dof"]
    assert adj.vtpv == pytest.approx(ref["vtpv"], rel=1e-10)
    np.testing.assert_allclose(adj.sigma0, ref["sigma0"], rtol=1e-10)
    np.testing.assert_allclose(adj.cov, ref["cov"], rtol=1e-7, atol=1e-12)
    np.testing.assert_allclose(adj.redundancy, ref["r"], rtol=rtol, atol=1e-10)
    np.testing.assert_allclose(adj.standardized, ref["std"], rtol=rtol, atol=1e-10)
    np.testing.assert_allclose(adj.w, ref["w"], rtol=rtol, atol=1e-10)
    np.testing.assert_allclose(adj.mdb, ref["mdb"], rtol=rtol)
    np.testing.assert_allclose(adj.point_statistic, ref["point"], rtol=rtol, atol=1e-12)
    np.testing.assert_allclose(adj.residuals, ref["v"], rtol=0, atol=0)


LAYOUTS = [None, "point", "axis", "block"]


@pytest.mark.parametrize("layout", LAYOUTS)
@pytest.mark.parametrize("d, u", [(1, 2), (2, 3), (3, 5), (3, 1)])
@pytest.mark.parametrize("sigma0_apriori", [None, 0.5])
def test_adjust_is_the_dense_gauss_markov_computation(layout, d, u, sigma0_apriori):
    """Every statistic, each layout of the weights, 1 to 3 observations per point."""
    model, weights, J, Pf = case(9, d, u, layout, seed=d * 10 + u)
    adj = adjust(model, weights, sigma0_apriori=sigma0_apriori, lambda0=LAMBDA0)
    ref = dense(model, weights, J, Pf, sigma0_apriori)
    compare(adj, ref)
    np.testing.assert_allclose(adj.qxx, ref["Qxx"], rtol=1e-8, atol=1e-14)
    assert adj.sigma0_apriori == sigma0_apriori
    # the redundancy numbers sum to the degrees of freedom
    assert adj.redundancy.sum() == pytest.approx(ref["dof"], rel=1e-9)


@pytest.mark.parametrize("layout", LAYOUTS)
@pytest.mark.parametrize("d, u", [(1, 2), (2, 3), (3, 5)])
@pytest.mark.parametrize("sigma0_apriori", [None, 1.0])
def test_robust_factors_test_each_point_at_its_own_weight(layout, d, u, sigma0_apriori):
    """With factors the estimate, vTPv, sigma0 and the covariance are those of the
    factored weights, and each point is tested at its own weight among the others at
    theirs."""
    factor = np.array([1.0, 0.3, 1.0, 1e-3, 0.8, 1.0, 0.05, 1.0, 0.6, 1.0])
    model, weights, J, Pf = case(10, d, u, layout, seed=7 + d, factor=factor)
    adj = adjust(model, weights, sigma0_apriori=sigma0_apriori, lambda0=LAMBDA0,
                 factor=factor)
    ref = dense(model, weights, J, Pf, sigma0_apriori, factor=factor)
    compare(adj, ref, rtol=1e-7)


def test_factors_of_one_are_the_adjustment_without_factors():
    model, weights, J, Pf = case(8, 3, 4, "axis", seed=3)
    plain = adjust(model, weights, lambda0=LAMBDA0)
    ones = adjust(model, weights, lambda0=LAMBDA0, factor=np.ones(8))
    for key in ("redundancy", "standardized", "w", "mdb", "point_statistic"):
        np.testing.assert_allclose(getattr(ones, key), getattr(plain, key), rtol=1e-9)
    compare(ones, dense(model, weights, J, Pf, factor=np.ones(8)))


@pytest.mark.parametrize("layout", LAYOUTS)
@pytest.mark.parametrize("d", [1, 2, 3])
def test_without_parameters_the_residuals_are_the_observations(layout, d):
    """u = 0: Qvv = P⁻¹, every redundancy 1, the covariance empty."""
    model, weights, J, Pf = case(5, d, 0, layout, seed=d)
    adj = adjust(model, weights, sigma0_apriori=2.0, lambda0=LAMBDA0)
    ref = dense(model, weights, J, Pf, 2.0)
    compare(adj, ref)
    np.testing.assert_allclose(adj.redundancy, 1.0, rtol=1e-12)
    assert adj.cov.shape == (0, 0) and adj.qxx.shape == (0, 0)


def test_the_default_lambda0_is_17_07():
    model, weights, J, Pf = case(7, 3, 4, "point", seed=5)
    adj = adjust(model, weights)
    ref = dense(model, weights, J, Pf, lambda0=17.07)
    np.testing.assert_allclose(adj.mdb, ref["mdb"], rtol=1e-8)


@pytest.mark.parametrize("layout", [None, "point", "axis"])
def test_a_snooping_round_takes_only_the_tests(layout):
    """``tests_only``: the redundancy numbers and the point tests, without the
    standardized residuals, w and the minimal detectable biases."""
    model, weights, J, Pf = case(9, 3, 5, layout, seed=11)
    ref = dense(model, weights, J, Pf, None)
    Qxx = np.linalg.inv(J.T @ Pf @ J)
    adj = statistics_of(model.v, model.pc, model.G, Qxx, weights, weights, 5,
                        tests_only=True)
    assert adj.standardized is None and adj.w is None and adj.mdb is None
    np.testing.assert_allclose(adj.redundancy, ref["r"], rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(adj.point_statistic, ref["point"], rtol=1e-8)
    assert adj.dof == ref["dof"] and adj.sigma0 == pytest.approx(ref["sigma0"], rel=1e-10)


def test_block_weights_give_every_statistic_even_in_a_snooping_round():
    model, weights, J, Pf = case(9, 3, 5, "block", seed=12)
    ref = dense(model, weights, J, Pf, None)
    Qxx = np.linalg.inv(J.T @ Pf @ J)
    adj = statistics_of(model.v, model.pc, model.G, Qxx, weights, weights, 5,
                        tests_only=True, lambda0=LAMBDA0)
    compare(adj, ref)


@pytest.mark.parametrize("d", [2, 3])
def test_without_more_redundancy_than_one_point_the_point_test_is_nan(d):
    """Estimated sigma0 and dof <= d: the F test has no denominator."""
    u = 3 * d - d  # n = 3 points: dof = d
    model, weights, J, Pf = case(3, d, u, "point", seed=2)
    adj = adjust(model, weights)
    assert adj.dof == d
    assert np.isnan(adj.point_statistic).all()
    # one degree of freedom more: a number
    model, weights, J, Pf = case(3, d, u - 1, "point", seed=2)
    adj = adjust(model, weights)
    ref = dense(model, weights, J, Pf, None)
    assert adj.dof == d + 1
    np.testing.assert_allclose(adj.point_statistic, ref["point"], rtol=1e-8)


def test_without_redundancy_sigma0_and_the_covariance_are_nan():
    model, weights, J, Pf = case(2, 3, 6, "point", seed=4)
    adj = adjust(model, weights, sigma0_apriori=1.0)
    assert adj.dof == 0 and np.isnan(adj.sigma0)
    assert adj.cov.shape == (6, 6) and np.isnan(adj.cov).all()


def determined_case(layout, d=3):
    """Point 0 alone moves the x coordinate's last parameter: its x residual has no
    redundancy (untestable), the other coordinates keep theirs."""
    rng = np.random.default_rng(21)
    n, u = 7, 4
    pc = rng.normal(0, 10, (n, 3))
    pc[1:, 0] = 0.0  # only point 0 has a first coordinate
    G = rng.normal(0, 1, (4, d, u)) * np.array([1.0, 0.1, 0.1, 0.1])[:, None, None]
    G[:, :, -1] = 0.0
    G[1, 0, -1] = 1.0  # J_k[x, last] = p_k0
    return pc, G, rng


@pytest.mark.parametrize("layout", [None, "point", "axis", "block"])
def test_a_coordinate_that_alone_determines_a_parameter_is_untestable(layout):
    """Its redundancy is 0 and its w, standardized residual and MDB are NaN, as is its
    point test; every other coordinate is the dense computation's."""
    pc, G, rng = determined_case(layout)
    n, d, u = len(pc), 3, G.shape[2]
    if layout is None:
        weights = None
    elif layout == "point":
        weights = rng.uniform(0.5, 2.0, n)
    elif layout == "axis":
        weights = rng.uniform(0.5, 2.0, (n, 3))
    else:
        weights = np.stack([np.diag(rng.uniform(0.5, 2.0, 3)) for _ in range(n)])
    J = point_jacobians(pc, G).reshape(n * d, u)
    P = dense_weights(weights, n, d)
    ell = rng.normal(0, 1, n * d)
    v = ell - J @ np.linalg.solve(J.T @ P @ J, J.T @ P @ ell)
    model = Model(pc, G, v.reshape(n, d))
    adj = adjust(model, weights, sigma0_apriori=1.0, lambda0=LAMBDA0)
    with np.errstate(invalid="ignore", divide="ignore"):
        ref = dense(model, weights, J, P, 1.0)
    assert adj.redundancy[0, 0] == pytest.approx(0.0, abs=1e-12)
    for key in ("standardized", "w", "mdb"):
        assert np.isnan(getattr(adj, key)[0, 0]), key
    assert np.isnan(adj.point_statistic[0])
    np.testing.assert_allclose(adj.w[0, 1:], ref["w"][0, 1:], rtol=1e-8)
    np.testing.assert_allclose(adj.mdb[0, 1:], ref["mdb"][0, 1:], rtol=1e-8)
    np.testing.assert_allclose(adj.redundancy[0, 1:], ref["r"][0, 1:], rtol=1e-8)
    for key, name in (("standardized", "std"), ("w", "w"), ("mdb", "mdb"),
                      ("redundancy", "r")):
        np.testing.assert_allclose(getattr(adj, key)[1:], ref[name][1:], rtol=1e-8,
                                   atol=1e-12, err_msg=key)
    np.testing.assert_allclose(adj.point_statistic[1:], ref["point"][1:], rtol=1e-8)


def test_the_thresholds():
    assert TESTABLE == 1e-10 and UNCONTROLLED_REDUNDANCY == 0.1


def test_point_redundancy_sums_the_coordinates_with_nan_as_zero():
    r = np.array([[0.2, 0.3, np.nan], [np.nan, np.nan, np.nan], [1.0, 0.5, 0.25]])
    np.testing.assert_allclose(point_redundancy(r), [0.5, 0.0, 1.75], rtol=1e-15)


def test_observation_weights_of_each_layout():
    assert observation_weights(None, 4, 2).tolist() == [[1.0, 1.0]]
    assert observation_weights(np.array([1.0, 4.0]), 2, 3).tolist() == [[1.0] * 3, [4.0] * 3]
    per_axis = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]])
    assert observation_weights(per_axis, 2, 2).tolist() == [[1.0, 2.0], [4.0, 5.0]]
    blocks = np.array([[[1.0, 9.0, 9.0], [9.0, 2.0, 9.0], [9.0, 9.0, 3.0]]])
    assert observation_weights(blocks, 1, 3).tolist() == [[1.0, 2.0, 3.0]]
    assert observation_weights(blocks, 1, 2).tolist() == [[1.0, 2.0]]
    assert observation_weights([[1, 2, 3]], 1, 3).dtype == float


def test_weight_blocks_of_each_layout():
    assert weight_blocks(None, 2, 2).tolist() == [np.eye(2).tolist()] * 2
    assert weight_blocks(np.array([2.0, 3.0]), 2, 2).tolist() == [[[2.0, 0.0], [0.0, 2.0]],
                                                                  [[3.0, 0.0], [0.0, 3.0]]]
    assert weight_blocks(np.array([[1.0, 2.0, 4.0]]), 1, 3)[0].tolist() == np.diag(
        [1.0, 2.0, 4.0]).tolist()
    full = np.arange(9, dtype=float).reshape(1, 3, 3)
    assert weight_blocks(full, 1, 2).tolist() == [[[0.0, 1.0], [3.0, 4.0]]]
    assert weight_blocks(full.astype(int), 1, 3).dtype == float


# ---------------------------------------------------------------- propagation of values

class Param:
    """A parametrization whose transform is its parameter vector itself."""

    def __init__(self, u, **extra):
        self.n_params = u
        for k, v in extra.items():
            setattr(self, k, v)

    def transform(self, theta):
        return np.array(theta, dtype=float)


def cubes(theta):
    """``1e14 θ_j³``: a central difference with step h gives ``1e14 h²``, which pins h."""
    return {f"c{j}": 1e14 * t ** 3 for j, t in enumerate(theta)}


def test_central_differences_take_steps_of_1e_7_without_names():
    D = value_jacobian(cubes, Param(3), ["c0", "c1", "c2"], {})
    np.testing.assert_allclose(D, np.diag([1.0, 1.0, 1.0]), rtol=1e-6)


def test_translations_take_steps_of_1e_7_of_the_extent_and_never_below_1e_7():
    """A name beginning with t is a translation: its step is 1e-7 of the points' extent
    (at least of 1); the others 1e-7."""
    names = ["tx", "rx", "ty"]
    D = value_jacobian(cubes, Param(3, internal_names=names, extent=50.0), ["c0", "c1", "c2"],
                       {})
    np.testing.assert_allclose(D, np.diag([2500.0, 1.0, 2500.0]), rtol=1e-6)
    D = value_jacobian(cubes, Param(3, internal_names=names, extent=0.25), ["c0", "c1", "c2"],
                       {})
    np.testing.assert_allclose(D, np.eye(3), rtol=1e-6)


def linear(theta):
    a, b, c = theta
    return {"p": 2.0 * a - 3.0 * c, "q": 0.5 * b, "scale": 1.0 + 4.0 * c,
            "ds_ppm": 4e6 * c, "tx": a + b}


def test_central_differences_of_a_linear_map_are_its_matrix():
    D = value_jacobian(linear, Param(3), ["p", "q", "scale", "ds_ppm", "tx"], {})
    np.testing.assert_allclose(D, [[2.0, 0.0, -3.0], [0.0, 0.5, 0.0], [0.0, 0.0, 4.0],
                                   [0.0, 0.0, 4e6], [1.0, 1.0, 0.0]], rtol=1e-7, atol=1e-6)


def test_angles_across_the_cut_are_differenced_within_a_turn():
    """An angle of 179.999 degrees moving at 1e5 degrees per unit crosses +-180 within
    the step: its difference is wrapped into (-180, 180]; arc-seconds by 1296000."""
    def values(theta):
        deg = (179.999 + 1e5 * theta[0] + 180.0) % 360.0 - 180.0
        sec = (648000.0 - 0.5 + 1e7 * theta[1] + 648000.0) % 1296000.0 - 648000.0
        return {"deg": deg, "sec": sec, "plain": deg}
    D = value_jacobian(values, Param(2), ["deg", "sec", "plain"],
                       {"deg": 360.0, "sec": 1296000.0})
    assert D[0, 0] == pytest.approx(1e5, rel=1e-6)
    assert D[1, 1] == pytest.approx(1e7, rel=1e-6)
    assert abs(D[2, 0]) > 1e8  # without a turn nothing is wrapped


def test_exact_rows_translation_rows_and_the_scale_column_are_taken_as_known():
    """Rows given exactly, the translation's rows of the parametrization and the scale's
    (1 per scale for "scale", 1e6 for "ds_ppm") are not differenced; the translation and
    scale columns are not differenced for the other values either."""
    calls = []

    def values(theta):
        calls.append(np.array(theta))
        a, b, c, d = theta
        return {"tx": 0.0, "ty": 0.0, "tz": 0.0, "scale": 0.0, "ds_ppm": 0.0,
                "e": 0.0, "f": 7.0 * b + 5.0 * a + 11.0 * d}

    rows = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0], [0, 0, 1.0, 0]])
    param = Param(4, translation_jacobian=lambda: rows, scale_column=2,
                  translation_columns=(0,))
    names = ["tx", "ty", "tz", "scale", "ds_ppm", "e", "f"]
    D = value_jacobian(values, param, names, {}, exact={"e": np.array([9.0, 8.0, 7.0, 6.0])})
    assert SCALE_DERIVATIVES == {"scale": 1.0, "ds_ppm": 1e6}
    np.testing.assert_allclose(D[:3], rows)
    np.testing.assert_allclose(D[3], [0.0, 0.0, 1.0, 0.0])
    np.testing.assert_allclose(D[4], [0.0, 0.0, 1e6, 0.0])
    np.testing.assert_allclose(D[5], [9.0, 8.0, 7.0, 6.0])
    # columns 0 (translation) and 2 (scale) are skipped: f's 5 a is not seen
    np.testing.assert_allclose(D[6], [0.0, 7.0, 0.0, 11.0], rtol=1e-7)
    assert len(calls) == 4  # two columns, each differenced both ways


def test_a_held_scale_moves_no_value():
    """``scale_column`` None: the scale's rows are zero, and every column is
    differenced."""
    param = Param(2, scale_column=None)
    D = value_jacobian(lambda t: {"scale": 5.0 * t[0], "g": 3.0 * t[0] + t[1]}, param,
                       ["scale", "g"], {})
    np.testing.assert_allclose(D, [[0.0, 0.0], [3.0, 1.0]], rtol=1e-7)


def test_only_known_rows_need_no_evaluation():
    def values(theta):
        raise AssertionError("no value is differenced")
    D = value_jacobian(values, Param(2), ["k"], {}, exact={"k": np.array([1.0, 2.0])})
    assert D.tolist() == [[1.0, 2.0]]


def test_propagate_is_the_square_root_of_the_diagonal_of_d_cov_dt():
    cov = np.array([[4.0, 1.0, 0.0], [1.0, 9.0, -2.0], [0.0, -2.0, 1.0]])
    D = np.array([[2.0, 0.0, -3.0], [0.0, 0.5, 0.0], [1.0, 1.0, 0.0]])
    std, names, C, Dj = propagate(linear, Param(3), cov, {}, full=True,
                                  names=["p", "q", "tx"])
    assert names == ["p", "q", "tx"]
    np.testing.assert_allclose(Dj, D, rtol=1e-7, atol=1e-7)
    np.testing.assert_allclose(C, D @ cov @ D.T, rtol=1e-6)
    assert list(std) == ["p", "q", "tx"]
    np.testing.assert_allclose([std[k] for k in names], np.sqrt(np.diag(D @ cov @ D.T)),
                               rtol=1e-7)
    # without names they are the values' own, in their order
    plain = propagate(linear, Param(3), cov, {})
    assert list(plain) == ["p", "q", "scale", "ds_ppm", "tx"]
    assert plain["q"] == pytest.approx(0.5 * 3.0, rel=1e-7)


def test_propagate_of_unknown_or_rounded_variances():
    """A covariance of NaN gives NaN; a variance rounded below zero gives 0."""
    std = propagate(linear, Param(3), np.full((3, 3), np.nan), {}, names=["p"])
    assert np.isnan(std["p"])
    cov = np.diag([1.0, -1e-30, 1.0])
    assert propagate(linear, Param(3), cov, {}, names=["q"]) == {"q": 0.0}


def test_propagate_without_parameters_is_zero():
    std = propagate(lambda t: {"a": 1.0, "b": 2.0}, Param(0), np.zeros((0, 0)), {})
    assert std == {"a": 0.0, "b": 0.0}
    std, names, C, D = propagate(lambda t: {"a": 1.0, "b": 2.0}, Param(0), np.zeros((0, 0)),
                                 {}, full=True)
    assert std == {"a": 0.0, "b": 0.0} and names == ["a", "b"]
    assert C.tolist() == [[0.0, 0.0], [0.0, 0.0]] and D.shape == (2, 0)


@pytest.mark.parametrize("layout", LAYOUTS)
def test_a_parameter_that_moves_nothing_is_left_out(layout):
    """A zero column of the Jacobian (a parameter no observation sees): the point
    statistics are those of the model without it (its direction is cut), the degrees of
    freedom still count it."""
    model, weights, J, Pf = case(8, 3, 4, layout, seed=31)
    G = np.concatenate([model.G, np.zeros((4, 3, 1))], axis=2)
    adj = adjust(Model(model.pc, G, model.v), weights, sigma0_apriori=1.0, lambda0=LAMBDA0)
    ref = dense(model, weights, J, Pf, 1.0)
    assert adj.dof == ref["dof"] - 1
    np.testing.assert_allclose(adj.redundancy, ref["r"], rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(adj.w, ref["w"], rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(adj.mdb, ref["mdb"], rtol=1e-8)
    np.testing.assert_allclose(adj.point_statistic, ref["point"], rtol=1e-8)


@pytest.mark.parametrize("f0", [1.0, 0.4])
def test_robust_factors_keep_the_tests_of_a_partly_determined_point(f0):
    """Point 0 alone determines a parameter through its x (``f K`` has the eigenvalue 1,
    ``G = I - f K`` is singular, whatever its factor): its x is untestable, its y and z
    and every other point keep the dense computation's statistics."""
    pc, G, rng = determined_case("block")
    n, d, u = len(pc), 3, G.shape[2]
    weights = np.stack([np.diag(rng.uniform(0.5, 2.0, 3)) for _ in range(n)])
    factor = np.array([f0, 0.3, 1.0, 0.5, 1.0, 0.8, 1.0])
    J = point_jacobians(pc, G).reshape(n * d, u)
    Pf = dense_weights(weight_blocks(weights, n, d) * factor[:, None, None], n, d)
    ell = rng.normal(0, 1, n * d)
    v = ell - J @ np.linalg.solve(J.T @ Pf @ J, J.T @ Pf @ ell)
    model = Model(pc, G, v.reshape(n, d))
    adj = adjust(model, weights, sigma0_apriori=1.0, lambda0=LAMBDA0, factor=factor)
    with np.errstate(invalid="ignore", divide="ignore"):
        ref = dense(model, weights, J, Pf, 1.0, factor=factor)
    assert abs(adj.redundancy[0, 0]) < 1e-9
    assert np.isnan([adj.w[0, 0], adj.standardized[0, 0], adj.mdb[0, 0],
                     adj.point_statistic[0]]).all()
    keep = np.ones((n, d), dtype=bool)
    keep[0, 0] = False
    for got, want in ((adj.redundancy, ref["r"]), (adj.w, ref["w"]),
                      (adj.standardized, ref["std"]), (adj.mdb, ref["mdb"])):
        np.testing.assert_allclose(got[keep], want[keep], rtol=1e-7, atol=1e-10)
    np.testing.assert_allclose(adj.point_statistic[1:], ref["point"][1:], rtol=1e-7)


def test_one_degree_of_freedom_gives_sigma0_and_the_covariance():
    """dof = 1: sigma0 = sqrt(vTPv), the covariance sigma0² Qxx."""
    model, weights, J, Pf = case(2, 3, 5, "point", seed=6)
    adj = adjust(model, weights, sigma0_apriori=1.0, lambda0=LAMBDA0)
    ref = dense(model, weights, J, Pf, 1.0)
    assert adj.dof == 1
    assert adj.sigma0 == pytest.approx(np.sqrt(ref["vtpv"]), rel=1e-10)
    np.testing.assert_allclose(adj.cov, ref["Qxx"] * ref["vtpv"], rtol=1e-7)


@pytest.mark.parametrize("layout", [None, "point", "axis"])
def test_more_points_than_a_chunk_take_each_points_own_weights(layout):
    """40,000 points (the statistics go in chunks of 32,768) of a translation, where
    everything is known in closed form: per axis ``Qvv_i = 1 / w_i - 1 / Σ w``, the
    redundancy ``1 - w_i / Σ w``."""
    n = 40_000
    rng = np.random.default_rng(8)
    pc = rng.normal(0, 10, (n, 3))
    G = np.zeros((4, 3, 3))
    G[0] = np.eye(3)
    w = {None: None, "point": rng.uniform(0.5, 4.0, n),
         "axis": rng.uniform(0.5, 4.0, (n, 3))}[layout]
    W = (np.ones((n, 3)) if w is None else np.broadcast_to(w[:, None], (n, 3))
         if layout == "point" else w)
    ell = rng.normal(0, 1, (n, 3))
    v = ell - (W * ell).sum(axis=0) / W.sum(axis=0)
    adj = adjust(Model(pc, G, v), w, sigma0_apriori=1.0, lambda0=LAMBDA0)
    qvv = 1.0 / W - 1.0 / W.sum(axis=0)
    np.testing.assert_allclose(adj.redundancy, W * qvv, rtol=1e-9)
    np.testing.assert_allclose(adj.w, v / np.sqrt(qvv), rtol=1e-9)
    np.testing.assert_allclose(adj.mdb, np.sqrt(LAMBDA0 / (W * W * qvv)), rtol=1e-9)
    np.testing.assert_allclose(adj.point_statistic, (v * v / qvv).sum(axis=1) / 3, rtol=1e-9)


def test_robust_factors_of_any_numeric_array():
    """Factors given as an object array of Python floats are numbers all the same."""
    factor = np.array([1.0, 0.3, 1.0, 1e-3, 0.8, 1.0, 0.05, 1.0, 0.6, 1.0])
    model, weights, J, Pf = case(10, 3, 5, "point", seed=9, factor=factor)
    adj = adjust(model, weights, sigma0_apriori=1.0, lambda0=LAMBDA0,
                 factor=factor.astype(object))
    compare(adj, dense(model, weights, J, Pf, 1.0, factor=factor), rtol=1e-7)


def test_a_point_holding_all_of_vtpv_gives_an_infinite_f_statistic_quietly():
    """Estimated sigma0 and every residual at one point: its statistic (quad / d) /
    ((vTPv - quad) / (dof - d)) has a zero denominator (infinite), the others are 0; with
    no residual at all every statistic is 0 / 0 (NaN); no warning is raised."""
    v = np.zeros((4, 3))
    v[0] = [1.0, 2.0, 2.0]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        adj = adjust(Model(np.zeros((4, 3)), np.zeros((4, 3, 0)), v), None)
        exact = adjust(Model(np.zeros((4, 3)), np.zeros((4, 3, 0)), np.zeros((4, 3))), None)
    assert adj.dof == 12 and adj.vtpv == 9.0
    assert adj.point_statistic.tolist() == [np.inf, 0.0, 0.0, 0.0]
    assert np.isnan(exact.point_statistic).all()
