"""Rotation views against the papers' closed forms and the Helmert conventions."""
import numpy as np
import pytest

from coordfit.engine import rotations as rot
from coordfit.engine.transform import SimilarityTransform

from helpers import published


def test_rodrigues_matches_paper_eq4():
    a, b, c = 0.3, -0.2, 0.5
    k = 1 + a * a + b * b + c * c
    eq4 = np.array([[1 + a * a - b * b - c * c, 2 * (a * b - c), 2 * (a * c + b)],
                    [2 * (a * b + c), 1 - a * a + b * b - c * c, 2 * (b * c - a)],
                    [2 * (a * c - b), 2 * (b * c + a), 1 - a * a - b * b + c * c]]) / k
    R = rot.rodrigues_to_matrix([a, b, c])
    np.testing.assert_allclose(R, eq4, atol=1e-15)
    np.testing.assert_allclose(rot.matrix_to_rodrigues(R), [a, b, c], atol=1e-14)
    # (a, b, c) = tan(angle/2) * axis
    axis, angle = rot.matrix_to_axis_angle(R)
    np.testing.assert_allclose(np.tan(np.radians(angle) / 2) * axis, [a, b, c], atol=1e-14)


def test_rodrigues_is_infinite_at_180_degrees():
    R = rot.axis_angle_to_matrix([1, 2, 3], 180)
    assert np.all(np.isinf(rot.matrix_to_rodrigues(R)))


def test_opk_matches_second_paper_closed_form():
    om, ph, ka = np.radians([12.0, -33.0, 251.0])
    K1, K2, K3, K4, K5, K6 = np.sin(om), np.sin(ph), np.sin(ka), np.cos(om), np.cos(ph), np.cos(ka)
    MT = np.array([[K5 * K6, -K3 * K5, K2],
                   [K3 * K4 + K1 * K2 * K6, K4 * K6 - K1 * K2 * K3, -K1 * K5],
                   [K1 * K3 - K2 * K4 * K6, K1 * K6 + K2 * K3 * K4, K4 * K5]])
    R = rot.opk_deg_to_matrix(12.0, -33.0, 251.0)
    np.testing.assert_allclose(R, MT, atol=1e-15)
    # M = M_kappa M_phi M_omega with the paper's passive axis matrices
    c, s = np.cos, np.sin
    Mo = np.array([[1, 0, 0], [0, c(om), s(om)], [0, -s(om), c(om)]])
    Mp = np.array([[c(ph), 0, -s(ph)], [0, 1, 0], [s(ph), 0, c(ph)]])
    Mk = np.array([[c(ka), s(ka), 0], [-s(ka), c(ka), 0], [0, 0, 1]])
    np.testing.assert_allclose(R, (Mk @ Mp @ Mo).T, atol=1e-15)
    np.testing.assert_allclose(rot.matrix_to_opk_deg(R), [12.0, -33.0, 251.0 - 360.0], atol=1e-12)


def test_helmert_conventions_are_exact_and_distinct():
    R_pv = rot.helmert_to_matrix(0.48488, 0.02436, 0.41321, "position_vector")
    x = np.radians(np.array([0.48488, 0.02436, 0.41321]) / 3600)
    def Rx(a):
        return np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])

    def Ry(a):
        return np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])

    def Rz(a):
        return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    np.testing.assert_allclose(R_pv, Rx(x[0]) @ Ry(x[1]) @ Rz(x[2]), atol=1e-16)
    R_cf = rot.helmert_to_matrix(*-np.array([0.48488, 0.02436, 0.41321]) * 1.0, "coordinate_frame")
    np.testing.assert_allclose(R_cf, Rz(x[2]) @ Ry(x[1]) @ Rx(x[0]), atol=1e-16)
    # same numbers with flipped signs are not the same rotation at second order
    assert np.abs(R_cf - R_pv).max() > 1e-12
    for conv, R in (("position_vector", R_pv), ("coordinate_frame", R_cf)):
        back = rot.matrix_to_helmert(R, conv)
        expected = [0.48488, 0.02436, 0.41321] if conv == "position_vector" else \
            [-0.48488, -0.02436, -0.41321]
        np.testing.assert_allclose(back, expected, atol=1e-9)


def test_forward_helmert_cases_from_published_sources():
    cases = {c["name"]: c for c in published("forward_helmert_convention_tests")["cases"]}
    epsg = cases["IOGP GN7-2 / EPSG 9606 Position Vector example (WGS72->WGS84)"]
    p = epsg["params"]
    T = SimilarityTransform.from_helmert(p["tX"], p["tY"], p["tZ"], p["rX"], p["rY"],
                                         p["rZ_arcsec"], p["dS_ppm"], "position_vector")
    np.testing.assert_allclose(T(epsg["input_xyz"]), epsg["output_computed_here"], atol=1e-3)
    T_cf = SimilarityTransform.from_helmert(p["tX"], p["tY"], p["tZ"], 0, 0,
                                            epsg["cf_equivalent"]["rZ_arcsec"], p["dS_ppm"],
                                            "coordinate_frame")
    np.testing.assert_allclose(T_cf(epsg["input_xyz"]), epsg["output_computed_here"], atol=1e-3)
    kms = cases["PROJ gie: ED50->ETRS89 KMStrans2 (coordinate_frame, +exact)"]
    T = SimilarityTransform.from_helmert(-81.0703, -89.3603, -115.7526, -0.48488, -0.02436,
                                         -0.41321, -0.540645, "coordinate_frame")
    np.testing.assert_allclose(T(kms["input"]), kms["expect"], atol=1e-6)  # PROJ: 1 um


def quaternion_to_matrix(q) -> np.ndarray:
    """Rotation matrix from a quaternion ``(w, x, y, z)`` (normalised here), by scipy."""
    from scipy.spatial.transform import Rotation

    w, x, y, z = q
    return Rotation.from_quat([x, y, z, w]).as_matrix()


def test_quaternion_has_nonnegative_w():
    R = rot.axis_angle_to_matrix([0, 0, 1], 270)
    q = rot.matrix_to_quaternion(R)
    assert q[0] >= 0
    np.testing.assert_allclose(quaternion_to_matrix(q), R, atol=1e-15)


def test_unknown_convention():
    with pytest.raises(ValueError, match="convention must be one of"):
        rot.matrix_to_helmert(np.eye(3), "pv")


def test_rotvec_to_matrix_is_scipys_rotation_from_tiny_to_large_angles():
    from scipy.spatial.transform import Rotation

    from coordfit.engine.rotations import rotvec_to_matrix
    rng = np.random.default_rng(11)
    for scale in (0.0, 1e-12, 1e-9, 1e-5, 1e-4, 0.1, 1.0, 3.1):
        for _ in range(50):
            v = rng.normal(size=3) * scale
            R = rotvec_to_matrix(v)
            assert np.abs(R - Rotation.from_rotvec(v).as_matrix()).max() < 2e-15
            assert np.abs(R @ R.T - np.eye(3)).max() < 2e-15
