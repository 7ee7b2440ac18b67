"""Transform value types: apply, inverse, compose, and the stored-parameter form."""
import numpy as np
import pytest

from coordfit import engine
from coordfit.engine.errors import InputError
from coordfit.engine.rotations import axis_angle_to_matrix
from coordfit.engine.transform import Helmert2DTransform, SimilarityTransform, Transform


@pytest.fixture
def points(rng):
    return rng.uniform(-1000, 1000, (20, 3))


def test_similarity_inverse_and_compose(points):
    A = SimilarityTransform(1.5, axis_angle_to_matrix([1, -2, 0.5], 123), [10, -20, 30])
    B = SimilarityTransform(0.8, axis_angle_to_matrix([0, 1, 1], 180), [-1, 2, 3])
    np.testing.assert_allclose(A.inverse()(A(points)), points, atol=1e-9)
    AB = A.compose(B)
    assert isinstance(AB, SimilarityTransform)
    np.testing.assert_allclose(AB(points), A(B(points)), atol=1e-9)
    assert AB.scale == pytest.approx(1.2)


def test_affine_inverse_and_paper_form(points):
    T = Transform([[1.1, 0.2, -0.1], [0.05, 0.9, 0.3], [0.0, -0.2, 1.2]], [5, 6, 7])
    np.testing.assert_allclose(T.inverse()(T(points)), points, atol=1e-9)
    C, xc = T.paper_form()
    np.testing.assert_allclose((points - xc) @ C.T, T(points), atol=1e-9)


def test_helmert2d_passes_heights_and_inverts(points):
    T = Helmert2DTransform(1.0002, -1.5635, 82135.4, 47128.1)
    out = T(points)
    np.testing.assert_array_equal(out[:, 2], points[:, 2])
    np.testing.assert_allclose(T.inverse()(out), points, atol=1e-8)
    U = Helmert2DTransform(0.9, 30.0, 1.0, 2.0)
    np.testing.assert_allclose(T.compose(U)(points), T(U(points)), atol=1e-8)


def test_transform_from_fit_json_round_trip(table1):
    result = engine.fit(*table1, model="rigid")
    T = engine.transform_from_dict(result.to_dict())
    np.testing.assert_allclose(T(table1[0].coords), result.transform(table1[0].coords), atol=1e-9)
    with pytest.raises(InputError,
                       match="the parameter file lacks a valid 'rotation_matrix' entry"):
        engine.transform_from_dict({"model": "rigid", "scale": 1.0, "translation": [0, 0, 0]})
