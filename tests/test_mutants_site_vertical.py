"""The vertical adjustment of a site calibration (coordfit.engine.site.vertical and the
vertical part of coordfit.engine.site.fit) against references written here: EPSG method
1046's lever arms from the radii of curvature, a weighted least squares of its offset and
slopes, the statistics' edge cases (no redundancy, weights that make the points a line),
the plan geometry's bounds and the foot/metre check."""
import warnings

import numpy as np
import pytest
from test_mutants_site import GRS80_A, GRS80_RF, lat_lon_h, radii, tables, vertical_lsq

from coordfit.engine.errors import GeometryError
from coordfit.engine.site import fit_site
from coordfit.engine.site.vertical import (
    SlopeGeometry,
    VerticalParametrization,
    height_unit_mix_up,
    plane_geometry,
    reported,
    solve,
)

UTM = {"crs": "EPSG:4937", "projection": "EPSG:25832"}


# ---------------------------------------------------------------------- SlopeGeometry
def test_single_precision_coordinates_give_double_precision_arms():
    """Latitudes and longitudes given as float32 are taken at their value in double
    precision: rho0 (lat - lat0) and nu0 (lon - lon0) cos(lat) to 1e-10 (the longitude
    difference is wrapped into -180..180, which costs a few units of 1e-12)."""
    lat32 = np.array([50.0123, 49.9871, 50.0054], dtype=np.float32)
    lon32 = np.array([8.0217, 7.9733, 8.0049], dtype=np.float32)
    g = SlopeGeometry(50.0037, 8.0011, GRS80_A, GRS80_RF)
    u, v = g.arms(lat32, lon32)
    lat, lon = lat32.astype(float), lon32.astype(float)
    rho, nu = radii(50.0037)
    assert u.dtype == np.float64 and v.dtype == np.float64
    np.testing.assert_allclose(u, rho * np.radians(lat - 50.0037), rtol=1e-10)
    np.testing.assert_allclose(v, nu * np.radians(lon - 8.0011) * np.cos(np.radians(lat)),
                               rtol=1e-10)


# ---------------------------------------------------------------------- VerticalParametrization
def test_the_vertical_model_reads_numbers_given_as_text():
    """Misclosures and the estimate given as numeric text are parsed as numbers:
    residuals misclosure - A (theta0 + theta), and the estimate theta0 + theta."""
    u, v = np.array([1.0, -2.0, 3.0]), np.array([4.0, 5.0, -6.0])
    param = VerticalParametrization((u, v), ["0.1", "0.2", "0.3"], "plane",
                                    ["0.5", "0.001", "-0.002"])
    theta = np.array([0.25, 1e-3, 1e-3])
    A = np.column_stack([np.ones(3), u, v])
    want = np.array([0.1, 0.2, 0.3]) - A @ (np.array([0.5, 1e-3, -2e-3]) + theta)
    np.testing.assert_allclose(param.residuals(theta)[:, 0], want, rtol=1e-12)
    np.testing.assert_allclose(param.transform(theta), [0.75, 2e-3, -1e-3], rtol=1e-12)


def test_the_vertical_models_jacobians():
    """d(residual)/d(theta) = -[1, u, v] per point (-[1] for a shift), from the points'
    arms, at any points given (also as text), and d(elevation)/d(theta) at points X
    (n, 3, n_params) with rows for the elevation only."""
    u, v = np.array([120.0, -340.0, 55.0]), np.array([-80.0, 260.0, 410.0])
    param = VerticalParametrization((u, v), np.zeros(3), "plane", np.zeros(3))
    A = np.column_stack([np.ones(3), u, v])
    theta = np.array([0.3, 2e-5, -1e-5])
    np.testing.assert_array_equal(param.jacobian(theta), -A[:, None, :])
    np.testing.assert_array_equal(param.jacobian(theta, [0, 2]), -A[[0, 2], None, :])
    np.testing.assert_array_equal(param.jacobian_at(theta, [["7", "-9", "0"]]),
                                  [[[-1.0, -7.0, 9.0]]])
    X = np.array([[100.0, 200.0, 0.0], [-50.0, 10.0, 0.0]])
    want = np.zeros((2, 3, 3))
    want[:, 0, :] = np.column_stack([np.ones(2), X[:, :2]])
    np.testing.assert_allclose(param.point_jacobian(X), want, rtol=0, atol=1e-12)
    np.testing.assert_allclose(param.translation_jacobian(), [[1, 0, 0], [0, 0, 0], [0, 0, 0]],
                               rtol=0, atol=1e-12)
    shift = VerticalParametrization((u, v), np.zeros(3), "shift", np.zeros(1))
    np.testing.assert_array_equal(shift.jacobian(np.zeros(1)), -np.ones((3, 1, 1)))


# ---------------------------------------------------------------------- solve, reported
def test_solve_reads_weights_given_as_text():
    """Weights given as numeric text weigh as their numbers: the weighted least squares."""
    rng = np.random.default_rng(6)
    u, v = rng.uniform(-500, 500, 7), rng.uniform(-500, 500, 7)
    y = 0.2 + 1e-5 * u + 3e-5 * v + rng.normal(0, 0.01, 7)
    w = np.array([0.5, 2.0, 1.25, 4.0, 0.75, 3.0, 1.5])
    A = np.column_stack([np.ones(7), u, v])
    want = np.linalg.solve(A.T @ (A * w[:, None]), A.T @ (w * y))
    np.testing.assert_allclose(solve((u, v), y, [str(x) for x in w], "plane"), want,
                               rtol=1e-9)


def test_a_shifts_covariance_leaves_the_slopes_rows_at_zero():
    """dh alone estimated: the covariance of (dh, slope_n_ppm, slope_e_ppm) holds dh's
    variance and zeros elsewhere."""
    values, std, C = reported(np.array([-47.3]), np.array([[4e-6]]), "shift")
    np.testing.assert_array_equal(C, [[4e-6, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    assert std == {"dh": pytest.approx(2e-3, rel=1e-12)}
    assert values["dh"] == -47.3


# ---------------------------------------------------------------------- plane_geometry
def test_the_plan_geometry_is_taken_about_the_points_own_centre():
    """A 600 m square far from the arms' origin (as the points left in a snooping round
    are) spans a plane: no warning, no refusal."""
    u = 3000.0 + np.array([-300.0, 300.0, 300.0, -300.0, 0.0])
    v = 8000.0 + np.array([-300.0, -300.0, 300.0, 300.0, 0.0])
    assert plane_geometry((u, v), None) is None
    assert plane_geometry((u, v), np.array([1.0, 2.0, 3.0, 4.0, 5.0])) is None


def test_the_plan_geometry_reads_weights_given_as_text():
    """Five points on a line and one 300 m off it weighing a millionth: on one line,
    with the weights given as numbers or as text."""
    u = np.array([-1000.0, -500.0, 0.0, 500.0, 1000.0, 0.0])
    v = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 300.0])
    for weights in (np.array([1, 1, 1, 1, 1, 1e-6]), ["1", "1", "1", "1", "1", "1e-6"]):
        with pytest.raises(GeometryError):
            plane_geometry((u, v), weights)


def cross(along, across):
    """Eight points: two at +-along and two at +-across on each axis (the centred arms'
    singular values are 2 along and 2 across), and those singular values by numpy."""
    u = np.array([along, along, -along, -along, 0.0, 0.0, 0.0, 0.0])
    v = np.array([0.0, 0.0, 0.0, 0.0, across, across, -across, -across])
    return (u, v), np.linalg.svd(np.column_stack([u, v]), compute_uv=False)


@pytest.mark.parametrize("across, refused", [(1.0 - 1e-9, True), (1.0 + 1e-9, False)])
def test_a_spread_across_of_a_thousandth_is_the_line_bound(across, refused):
    """Singular values 2,000 and 2 across (1e-9 either side of a ratio of 0.001): a
    thousandth or less is one line, more is a weak plane. (At exactly 0.001 the verdict
    would rest on the last bit of LAPACK's SVD, which differs between builds, so the bound
    is tested beside it.)"""
    arms, s = cross(1000.0, across)
    np.testing.assert_allclose(s, [2000.0, 2.0 * across], rtol=1e-12)
    if not refused:  # taken, with the weak-geometry warning (below a hundredth)
        assert plane_geometry(arms, None) == (
            "weak geometry: the common points lie nearly on one line in plan (2 m across it, "
            "2,000 m along it), so the inclined plane's slope across that line is poorly "
            "determined; add points off the line, or use vertical = shift")
        return
    with pytest.raises(GeometryError) as info:
        plane_geometry(arms, None)
    assert str(info.value) == ("setting vertical is plane, but the 8 common points lie on or "
                               "near one line in plan (2 m across it, 2,000 m along it), so the "
                               "inclined plane's slope across that line is not determined; add "
                               "points off the line, or use vertical = shift")


@pytest.mark.parametrize("across, weak", [(1.0 - 1e-9, True), (1.0 + 1e-9, False)])
def test_a_spread_across_of_a_hundredth_is_the_weak_bound(across, weak):
    """Singular values 200 and 2 across, 1e-9 either side of a ratio of 0.01: below it
    the plane is weak (a warning), above it not."""
    arms, s = cross(100.0, across)
    np.testing.assert_allclose(s, [200.0, 2.0 * across], rtol=1e-12)
    assert (plane_geometry(arms, None) is not None) is weak


def test_points_all_in_one_place_are_refused():
    u, v = np.full(4, 250.0), np.full(4, -120.0)
    with pytest.raises(GeometryError) as info:
        plane_geometry((u, v), None)
    assert "(0 m across it, 0 m along it)" in str(info.value)


# ---------------------------------------------------------------------- height_unit_mix_up
def mix_up_arms(n, seed):
    rng = np.random.default_rng(seed)
    return (rng.uniform(-800, 800, n), rng.uniform(-800, 800, n)), rng


def test_the_unit_mix_up_reads_heights_given_as_text():
    """Heights and elevations as numeric text: the warning names the factor of their
    numbers (3.28084, metres to feet)."""
    arms, rng = mix_up_arms(10, 12)
    h = np.round(150.0 + rng.uniform(-25, 25, 10), 3)
    z = np.round(h / 0.3048 + 5.0, 4)
    got = height_unit_mix_up(arms, [f"{x:.3f}" for x in h], [f"{x:.4f}" for x in z], "plane")
    assert got is not None and got.startswith(
        "the grid's elevations follow the heights times 3.28084 (metres to feet) with RMS dV ")


@pytest.mark.parametrize("mode", ["shift", "plane"])
def test_level_heights_never_suggest_a_unit_mix_up(mode):
    """Heights all alike, elevations all 0.3048 times them: a factor cannot be told from
    the offset, so no warning."""
    arms, _ = mix_up_arms(7, 3)
    assert height_unit_mix_up(arms, np.full(7, 492.0), np.full(7, 492.0 * 0.3048),
                              mode) is None


def test_elevations_independent_of_the_heights_warn_of_nothing():
    """Elevations all 0: the factor is 0, near no unit ratio; no warning, and no numpy
    warning on the way."""
    arms, rng = mix_up_arms(8, 1)
    h = 150.0 + rng.uniform(-20, 20, 8)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert height_unit_mix_up(arms, h, np.zeros(8), "plane") is None


def mix_up_with_ratio(ratio):
    """Elevations 1/0.3048 times the heights plus 5 m plus a disturbance orthogonal to
    the heights and the plane's design, sized so that the plain fit's RMS is ``ratio``
    times the scaled one's."""
    arms, rng = mix_up_arms(12, 21)
    h = 150.0 + rng.uniform(-25, 25, 12)
    A = np.column_stack([np.ones(12), *arms])
    B = np.column_stack([h, A])
    Q = np.linalg.qr(B, mode="complete")[0]
    n = Q[:, 4:] @ rng.normal(size=8)  # orthogonal to h, 1, u, v
    e_h = h - A @ np.linalg.lstsq(A, h, rcond=None)[0]
    k = 1.0 / 0.3048
    rms = lambda x: np.sqrt(np.mean(x * x))  # noqa: E731
    s = (k - 1.0) * rms(e_h) / (rms(n) * np.sqrt(ratio ** 2 - 1.0))
    z = k * h + 5.0 + s * n
    return arms, h, z, s * rms(n)


def test_the_unit_mix_up_needs_ten_times_smaller_residuals():
    """Residuals 10.5 times smaller with the factor: warned of, with both RMS; 9.5 times
    smaller: not."""
    arms, h, z, rms_scaled = mix_up_with_ratio(10.5)
    got = height_unit_mix_up(arms, h, z, "plane")
    assert got == (f"the grid's elevations follow the heights times {1 / 0.3048:.6g} (metres "
                   f"to feet) with RMS dV {rms_scaled:.3g}, against {10.5 * rms_scaled:.3g} "
                   "without that factor: give the heights and the elevations in one unit")
    arms, h, z, _ = mix_up_with_ratio(9.5)
    assert height_unit_mix_up(arms, h, z, "plane") is None


# ---------------------------------------------------------------------- the fit's edge cases
def test_one_point_shift_has_no_covariance():
    """One common point (scale fixed, rotation locked): dh = z - h, no redundancy, so no
    covariance and no standard deviation."""
    lat, lon, h = lat_lon_h(1, seed=3)
    gnss, grid = tables(lat, lon, h)
    result = fit_site(gnss, grid, vertical="shift", sigma0_apriori=0.003, fixed_scale=1.0,
                      locked=("rz",), **UTM)
    v = result.vertical_fit
    assert v.dof == 0 and v.parameter_cov is None and v.global_test is None
    assert v.values["dh"] == pytest.approx(grid.coords[0, 2] - h[0], rel=1e-12)
    assert np.isnan(v.std["dh"]) and v.covariance.shape == (3, 3)
    assert np.isnan(v.covariance).all()


def test_the_heights_precision_at_new_points():
    """sz at points not fitted: sqrt(a C a^T) with a = [1, rho0 dlat, nu0 dlon cos(lat)]
    about the slopes' origin and C the least squares' covariance."""
    lat, lon, h = lat_lon_h()
    gnss, grid = tables(lat, lon, h)
    result = fit_site(gnss, grid, **UTM)
    V = vertical_lsq(lat, lon, h, grid.coords[:, 2])
    new_lat, new_lon = np.array([50.105, 50.118, 50.111]), np.array([8.672, 8.691, 8.68])
    rows = result.transformed_precision(np.column_stack([new_lat, new_lon, np.full(3, 140.0)]))
    a = V["design"](new_lat, new_lon)
    want = np.sqrt(np.einsum("ki,ij,kj->k", a, V["C"], a))
    np.testing.assert_allclose([r["sz"] for r in rows], want, rtol=1e-6)


def test_each_point_keeps_its_snooping_round():
    lat, lon, h = lat_lon_h(5, seed=7)
    gnss, grid = tables(lat, lon, h, noise=1e-4, seed=7, level=True,
                        z_shift=np.array([10.0, 0.1, 0.0, 0.0, 0.0]))
    v = fit_site(gnss, grid, vertical="shift", **UTM).vertical_fit
    assert v.snooping_round.tolist() == [1, 2, 3, 3, 3]


def line_and_light_points(with_outlier):
    """Eight points on a meridian over 2 km (sigma 1 mm), two 500 m west of it with sigma
    0.447 m (weight 5e-6 of the others), and, with ``with_outlier``, one 500 m east of it
    (sigma 1 mm) with its elevation 10 m off."""
    lat = np.r_[50.10 + np.linspace(0, 0.018, 8), 50.104, 50.114]
    lon = np.r_[np.full(8, 8.68), 8.673, 8.673]
    sig = np.r_[np.full(8, 0.001), 0.447, 0.447]
    if with_outlier:
        lat, lon, sig = np.r_[lat, 50.109], np.r_[lon, 8.687], np.r_[sig, 0.001]
    h = 150.0 + np.arange(float(len(lat)))
    z = np.zeros(len(lat))
    if with_outlier:
        z[-1] = 10.0
    return tables(lat, lon, h, noise=1e-4, seed=2, level=True, z_shift=z,
                  gnss={"sigmas": sig})


def test_weights_that_put_the_points_on_a_line_refuse_the_plane():
    """Weighted, the two points off the meridian count for 5e-6 of the others: the
    points lie on one line, although unweighted they would not."""
    gnss, grid = line_and_light_points(False)
    with pytest.raises(GeometryError) as info:
        fit_site(gnss, grid, **UTM)
    assert str(info.value).startswith("setting vertical is plane, but the 10 common points "
                                      "lie on or near one line in plan")


def test_snooping_stops_where_the_weights_leave_the_rest_on_one_line():
    """The heavy point east of the meridian, 10 m off, is flagged in round 1; without it
    the rest weigh as one line, so snooping ends there and every point keeps round 1."""
    gnss, grid = line_and_light_points(True)
    v = fit_site(gnss, grid, **UTM).vertical_fit
    assert v.outliers.tolist() == [False] * 10 + [True]
    assert v.snooping_round.tolist() == [1] * 11
