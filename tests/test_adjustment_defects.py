"""Regression tests of the adjustment against an independent 50-digit reference
(tests/reference_lsq.py): locked translations and huge spreads far from the origin."""
import numpy as np
import pytest

import engine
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
    from engine.rotations import matrix_to_helmert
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
