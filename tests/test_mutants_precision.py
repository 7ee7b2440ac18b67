"""Precision of transformed points: ``D Σθ Dᵀ + A Σx Aᵀ``, the standard deviations and the
horizontal error ellipse, against dense matrices and eigen decompositions written here."""
import numpy as np
import pytest

from coordfit import engine
from coordfit.engine.precision import (
    ellipse,
    own_covariance,
    precision_rows,
    transformed_covariance,
)
from coordfit.engine.transform import Transform

A = np.array([[1.2, -0.3, 0.1], [0.4, 0.9, -0.2], [0.05, 0.3, 1.1]])


def reference_ellipse(C2):
    """Semi-axes from the eigenvalues of the 2x2 block, the azimuth of the major axis
    from +Y clockwise (towards +X), in [0, 180)."""
    lam, U = np.linalg.eigh(C2)
    ex, ey = U[:, 1]
    return (np.sqrt(max(lam[1], 0.0)), np.sqrt(max(lam[0], 0.0)),
            np.degrees(np.arctan2(ex, ey)) % 180.0)


@pytest.mark.parametrize("C2", [
    [[4.0, 0.0], [0.0, 1.0]],      # major axis along X: azimuth 90
    [[1.0, 0.0], [0.0, 4.0]],      # along Y: azimuth 0
    [[1.0, -0.0], [-0.0, 4.0]],    # along Y from the other side (arctan2 gives -pi): 0
    [[3.0, 1.0], [1.0, 2.0]],      # north-east quadrant
    [[3.0, -1.0], [-1.0, 2.0]],    # north-west
    [[2.0, 1.5], [1.5, 5.0]],
    [[2.0, -1.5], [-1.5, 5.0]],
    [[1e-6, 3e-7], [3e-7, 4e-6]],
])
def test_the_ellipse_is_the_eigen_decomposition_of_the_horizontal_block(C2):
    """Semi-axes a >= b and the azimuth of a, clockwise from north, in [0, 180)."""
    C = np.zeros((1, 3, 3))
    C[0, :2, :2] = C2
    C[0, 2, 2] = 7.0  # the height plays no part
    a, b, az = ellipse(C)
    ra, rb, raz = reference_ellipse(np.array(C2))
    assert a[0] == pytest.approx(ra, rel=1e-12)
    assert b[0] == pytest.approx(rb, rel=1e-10)
    assert az[0] == pytest.approx(raz, abs=1e-9)
    assert 0.0 <= az[0] < 180.0


def test_a_circle_and_a_degenerate_ellipse():
    """Equal variances without correlation: a = b; a rank-one block: b = 0, never NaN
    (its smaller eigenvalue is rounded below zero), and the azimuth of the line."""
    C = np.zeros((2, 3, 3))
    C[0, :2, :2] = [[2.25, 0.0], [0.0, 2.25]]
    s = np.array([0.3, 0.7]) * 1.1
    C[1, :2, :2] = np.outer(s, s)
    a, b, az = ellipse(C)
    assert a[0] == b[0] == 1.5
    assert a[1] == pytest.approx(np.hypot(*s), rel=1e-12)
    assert b[1] == pytest.approx(0.0, abs=1e-8) and not np.isnan(b[1])
    assert az[1] == pytest.approx(np.degrees(np.arctan2(0.3, 0.7)), abs=1e-9)


def test_rounding_below_zero_gives_axes_of_zero_not_nan():
    """A block that is zero up to rounding of the wrong sign."""
    C = np.zeros((1, 3, 3))
    C[0, :2, :2] = [[-1e-30, 0.0], [0.0, -1e-30]]
    a, b, _ = ellipse(C)
    assert a[0] == 0.0 and b[0] == 0.0


def test_own_covariance_of_each_layout_is_a_sigma_a_transposed():
    """Isotropic (n,), per axis (n, 3) and full (n, 3, 3) variances, each against the
    dense product A Σx Aᵀ."""
    iso = np.array([0.25, 4.0])
    per_axis = np.array([[1.0, 4.0, 9.0], [0.5, 0.25, 2.0]])
    rng = np.random.default_rng(3)
    M = rng.normal(size=(2, 3, 3))
    full = M @ M.transpose(0, 2, 1)
    for var, dense in ((iso, [s * np.eye(3) for s in iso]),
                       (per_axis, [np.diag(d) for d in per_axis]),
                       (full, list(full))):
        got = own_covariance(A, var)
        assert got.shape == (2, 3, 3)
        for k in range(2):
            np.testing.assert_allclose(got[k], A @ dense[k] @ A.T, rtol=1e-13, atol=1e-15)


class Stub:
    """A linearisation with a fixed point Jacobian (two parameters)."""

    def __init__(self, D, n_params=2):
        self.D, self.n_params = D, n_params

    def point_jacobian(self, X):
        assert X.dtype == float
        return self.D[: len(X)]


def test_transformed_covariance_is_d_cov_d_plus_the_own_part():
    rng = np.random.default_rng(5)
    D = rng.normal(size=(2, 3, 2))
    cov = np.array([[2.0, 0.3], [0.3, 0.5]])
    T = Transform(A, [1.0, 2.0, 3.0])
    X = [[1, 2, 3], [4, 5, 6]]
    without = transformed_covariance(Stub(D), cov, T, X)
    for k in range(2):
        np.testing.assert_allclose(without[k], D[k] @ cov @ D[k].T, rtol=1e-13)
    var = np.array([[1.0, 2.0, 3.0], [0.1, 0.2, 0.3]])
    with_own = transformed_covariance(Stub(D), cov, T, X, var)
    for k in range(2):
        np.testing.assert_allclose(with_own[k], D[k] @ cov @ D[k].T + A @ np.diag(var[k]) @ A.T,
                                   rtol=1e-13)


def test_transformed_covariance_without_parameters_is_the_own_part_alone():
    T = Transform(A, [0.0, 0.0, 0.0])
    X = np.zeros((3, 3))
    np.testing.assert_array_equal(transformed_covariance(Stub(None, 0), np.zeros((0, 0)), T, X),
                                  np.zeros((3, 3, 3)))
    got = transformed_covariance(Stub(None, 0), np.zeros((0, 0)), T, X, np.array([1.0, 2, 3]))
    for k, s in enumerate([1.0, 2.0, 3.0]):
        np.testing.assert_allclose(got[k], s * A @ A.T, rtol=1e-13)


def test_precision_rows_are_the_roots_of_the_diagonal_and_the_ellipse():
    C = np.array([[[4.0, 1.0, 0.5], [1.0, 9.0, 0.0], [0.5, 0.0, 16.0]],
                  [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1e-20]]])
    rows = precision_rows(C)
    assert [sorted(r) for r in rows] == [sorted(["sx", "sy", "sz", "ellipse_a", "ellipse_b",
                                                 "ellipse_azimuth_deg"])] * 2
    assert (rows[0]["sx"], rows[0]["sy"], rows[0]["sz"]) == (2.0, 3.0, 4.0)
    assert rows[1]["sz"] == 0.0  # rounding below zero is no NaN
    a, b, az = reference_ellipse(C[0, :2, :2])
    assert rows[0]["ellipse_a"] == pytest.approx(a, rel=1e-12)
    assert rows[0]["ellipse_b"] == pytest.approx(b, rel=1e-12)
    assert rows[0]["ellipse_azimuth_deg"] == pytest.approx(az, abs=1e-9)
    assert all(isinstance(v, float) for v in rows[0].values())


def test_precision_rows_in_a_local_frame_take_the_east_north_block():
    """With the rotation into east, north, up the ellipse is that of R C Rᵀ, while sx,
    sy, sz stay those of the given axes."""
    lat, lon = np.radians(47.0), np.radians(8.5)
    sp, cp, sl, cl = np.sin(lat), np.cos(lat), np.sin(lon), np.cos(lon)
    R = np.array([[-sl, cl, 0.0], [-sp * cl, -sp * sl, cp], [cp * cl, cp * sl, sp]])
    rng = np.random.default_rng(8)
    M = rng.normal(size=(3, 3))
    C = (M @ M.T)[None]
    row = precision_rows(C, R)[0]
    local = R @ C[0] @ R.T
    a, b, az = reference_ellipse(local[:2, :2])
    assert row["ellipse_a"] == pytest.approx(a, rel=1e-12)
    assert row["ellipse_b"] == pytest.approx(b, rel=1e-10)
    assert row["ellipse_azimuth_deg"] == pytest.approx(az, abs=1e-9)
    np.testing.assert_allclose([row["sx"], row["sy"], row["sz"]], np.sqrt(np.diag(C[0])),
                               rtol=1e-14)


def test_a_translation_fits_precision_is_sigma0_over_root_n_plus_the_points_own():
    """For the translation model each translation has variance s0² / n (no correlation),
    and a new point with its own variance s² adds s² on each axis (A = I)."""
    rng = np.random.default_rng(12)
    n = 9
    P = rng.uniform(-50, 50, (n, 3))
    Q = P + [10.0, -20.0, 5.0] + rng.normal(0, 0.01, (n, 3))
    result = engine.fit(engine.PointSet.from_array(P), engine.PointSet.from_array(Q),
                        model="translation")
    v = Q - P - (Q - P).mean(axis=0)
    s0 = np.sqrt(np.sum(v * v) / (3 * n - 3))
    rows = result.transformed_precision(np.array([[1e3, -2e3, 3.0], [0.0, 0.0, 0.0]]),
                                        np.array([0.0004, 0.0]))
    for row, own in zip(rows, (0.0004, 0.0)):
        s = np.sqrt(s0 * s0 / n + own)
        for key in ("sx", "sy", "sz", "ellipse_a", "ellipse_b"):
            assert row[key] == pytest.approx(s, rel=1e-9), key


def test_own_covariance_takes_variances_of_any_numeric_array():
    """Variances given as an object array (cells of a sheet, say) are numbers all the
    same: the covariance is float64 and equals that of the float variances."""
    iso = np.array([0.25, 4.0], dtype=object)
    got = own_covariance(A, iso)
    assert got.dtype == np.float64
    np.testing.assert_allclose(got, [0.25 * A @ A.T, 4.0 * A @ A.T], rtol=1e-13)
    per_axis = np.array([[1, 4, 9]], dtype=object)
    got = own_covariance(A, per_axis)
    assert got.dtype == np.float64
    np.testing.assert_allclose(got[0], A @ np.diag([1.0, 4.0, 9.0]) @ A.T, rtol=1e-13)
