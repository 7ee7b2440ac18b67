"""Property tests: any rotation (180 degrees included) recovered by every solver,
inverse after apply is the identity, and large coordinates lose no precision."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from coordfit import engine
from coordfit.engine.rotations import axis_angle_to_matrix
from coordfit.engine.transform import SimilarityTransform

SOLVERS = ("svd", "rodrigues", "iterative", "lsq")

unit = st.floats(-1.0, 1.0, allow_nan=False)
axes = st.tuples(unit, unit, unit).filter(lambda v: np.linalg.norm(v) > 0.1)
angles = st.one_of(st.just(180.0), st.just(0.0), st.just(179.99), st.floats(0.0, 180.0))


@st.composite
def transforms(draw, with_scale=True):
    R = axis_angle_to_matrix(draw(axes), draw(angles))
    s = draw(st.floats(0.5, 2.0)) if with_scale else 1.0
    t = [draw(st.floats(-1e4, 1e4)) for _ in range(3)]
    return SimilarityTransform(s, R, t, kind="similarity" if with_scale else "rigid")


@st.composite
def clouds(draw):
    n = draw(st.integers(4, 25))
    seed = draw(st.integers(0, 2 ** 32 - 1))
    pts = np.random.default_rng(seed).uniform(-50, 50, (n, 3))
    return pts


def sets(src_coords, truth):
    names = [f"p{i}" for i in range(len(src_coords))]
    return (engine.PointSet.from_array(src_coords, names),
            engine.PointSet.from_array(truth(src_coords), names))


@settings(max_examples=60, deadline=None)
@given(truth=transforms(with_scale=False), pts=clouds(), method=st.sampled_from(SOLVERS))
def test_rigid_recovered_by_every_solver(truth, pts, method):
    result = engine.fit(*sets(pts, truth), model="rigid", method=method)
    np.testing.assert_allclose(result.transform.rotation, truth.rotation, atol=1e-9)
    np.testing.assert_allclose(result.transform.translation, truth.translation, atol=1e-7)
    assert result.rms < 1e-8


@settings(max_examples=60, deadline=None)
@given(truth=transforms(with_scale=True), pts=clouds(), method=st.sampled_from(SOLVERS))
def test_similarity_recovered_by_every_solver(truth, pts, method):
    result = engine.fit(*sets(pts, truth), model="similarity", method=method)
    np.testing.assert_allclose(result.transform.rotation, truth.rotation, atol=1e-9)
    assert result.transform.scale == pytest.approx(truth.scale, rel=1e-10)
    np.testing.assert_allclose(result.transform.translation, truth.translation, atol=1e-7)


@pytest.mark.parametrize("method", SOLVERS)
@pytest.mark.parametrize("axis", [[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1], [-0.3, 0.9, 0.2]])
def test_exactly_180_degrees_with_noise(method, axis, rng):
    truth = SimilarityTransform(1.0, axis_angle_to_matrix(axis, 180.0), [5, -7, 11], "rigid")
    pts = rng.uniform(-100, 100, (12, 3))
    noisy = truth(pts) + rng.normal(0, 0.001, pts.shape)
    names = [str(i) for i in range(12)]
    result = engine.fit(engine.PointSet.from_array(pts, names),
                        engine.PointSet.from_array(noisy, names), model="rigid", method=method)
    optimum = engine.fit(engine.PointSet.from_array(pts, names),
                         engine.PointSet.from_array(noisy, names), model="rigid", method="svd")
    np.testing.assert_allclose(result.transform.rotation, truth.rotation, atol=1e-4)
    # the Rodrigues solve is not the least-squares optimum, but close to it
    assert result.rms == pytest.approx(optimum.rms, rel=1e-9 if method != "rodrigues" else 0.05)


@settings(max_examples=50, deadline=None)
@given(truth=transforms(), pts=clouds())
def test_inverse_after_apply_is_identity(truth, pts):
    np.testing.assert_allclose(truth.inverse()(truth(pts)), pts, atol=1e-9)
    affine = engine.Transform(truth.matrix + np.diag([0.1, -0.05, 0.2]), truth.translation)
    np.testing.assert_allclose(affine.inverse()(affine(pts)), pts, atol=1e-8)


@pytest.mark.parametrize("offset", [[5e5, 4.5e6, 100.0],             # UTM easting/northing
                                    [3.6e6, 0.86e6, 5.2e6],          # ECEF
                                    [-6.0e6, -1.0e5, 1.0e5]])
@pytest.mark.parametrize("method", SOLVERS)
def test_large_coordinates_lose_no_precision(offset, method, rng):
    """The same 1 mm-noise problem near the origin and at survey-size coordinates
    gives the same rotation, scale and residuals (to 1e-7 m)."""
    R = axis_angle_to_matrix([0.2, -0.1, 1.0], 37.0)
    local = rng.uniform(-500, 500, (15, 3))
    truth = SimilarityTransform(1.0 + 3e-6, R, [120.0, -80.0, 15.0])
    target_local = truth(local) + rng.normal(0, 0.001, local.shape)
    names = [f"s{i}" for i in range(15)]
    near = engine.fit(engine.PointSet.from_array(local, names),
                      engine.PointSet.from_array(target_local, names), method=method)
    o = np.asarray(offset)
    far = engine.fit(engine.PointSet.from_array(local + o, names),
                     engine.PointSet.from_array(target_local + o, names), method=method)
    np.testing.assert_allclose(far.transform.rotation, near.transform.rotation, atol=1e-12)
    assert far.transform.scale == pytest.approx(near.transform.scale, abs=1e-12)
    np.testing.assert_allclose(far.residuals, near.residuals, atol=1e-7)
    assert far.rms == pytest.approx(near.rms, rel=1e-5)
    # translation at the far origin follows exactly from the shift
    expected_t = near.transform.translation + o - near.transform.matrix @ o
    np.testing.assert_allclose(far.transform.translation, expected_t, atol=1e-6)
    assert near.rms < 0.003
