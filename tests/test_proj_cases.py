"""Helmert cases built from PROJ's test suite (test/gie): recover the stated parameters.

Each case holds point pairs generated with PROJ from stated parameters. Small-angle
cases use PROJ's non-orthogonal matrix; the exact angles extracted from the
best orthogonal rotation agree with the stated ones to ~1e-9 arcsec, except for
La Canoa (5 arcsec rotations), where the comparison is with the case's own
verification.umeyama_fit block (the optimum of the orthogonal model).
"""
import numpy as np
import pytest

from coordfit import engine
from coordfit.engine.units import proj_unit

from helpers import load_json

CASES = load_json("proj_helmert_cases.json")
CASES_3D = [c for c in CASES if c["dimension"] == 3]
CASES_2D = [c for c in CASES if c["dimension"] == 2]


def test_case_count():
    assert len(CASES) == 24 and len(CASES_2D) == 2


@pytest.mark.parametrize("method", ["svd", "lsq", "iterative"])
@pytest.mark.parametrize("case", CASES_3D, ids=[c["id"] for c in CASES_3D])
def test_helmert7_recovered(case, method):
    convention = case["convention"]
    if convention not in ("position_vector", "coordinate_frame"):
        convention = "position_vector"  # translation-only cases: no rotation to sign
    src = engine.PointSet.from_array(case["points_src"])
    dst = engine.PointSet.from_array(case["points_dst"])
    result = engine.fit(src, dst, model="similarity", method=method, convention=convention)
    h = result.transform.helmert(convention)
    expected = case["verification"]["umeyama_fit"] if case["kind"] == "molobadekas" \
        else case["params"]
    for axis in "xyz":
        assert h[f"t{axis}"] == pytest.approx(expected[axis], abs=1e-4), axis        # 0.1 mm
        assert h[f"r{axis}_arcsec"] == pytest.approx(expected[f"r{axis}"], abs=1e-5)
    assert h["ds_ppm"] == pytest.approx(expected["s"], abs=1e-5)
    assert h["convention"] == convention


def test_lacanoa_pivot_form_equals_origin_form():
    case = next(c for c in CASES_3D if c["kind"] == "molobadekas" and c["id"].endswith("local"))
    result = engine.fit(engine.PointSet.from_array(case["points_src"]),
                        engine.PointSet.from_array(case["points_dst"]),
                        convention="coordinate_frame")
    eq = case["equivalent_origin_params"]
    t = result.transform.translation
    # translation about the origin T + P - (1+s) M P, to the mm the small-angle matrix allows
    np.testing.assert_allclose(t, [eq["x"], eq["y"], eq["z"]], atol=5e-3)


@pytest.mark.parametrize("method", ["svd", "lsq"])
@pytest.mark.parametrize("case", CASES_2D, ids=[c["id"] for c in CASES_2D])
def test_helmert2d_recovered(case, method):
    def pad(a):
        return np.column_stack([np.asarray(a), np.zeros(len(a))])
    result = engine.fit(engine.PointSet.from_array(pad(case["points_src"])),
                        engine.PointSet.from_array(pad(case["points_dst"])),
                        model="helmert2d", method=method)
    p = case["params"]
    T = result.transform
    assert T.translation[0] == pytest.approx(p["x"], abs=1e-4)
    assert T.translation[1] == pytest.approx(p["y"], abs=1e-4)
    # PROJ's theta turns clockwise: theta = -angle
    assert -T.angle_deg * 3600 == pytest.approx(p["theta"], abs=1e-5)
    assert T.scale == pytest.approx(p["s"], rel=1e-11)
    assert result.to_dict()["helmert2d"]["proj_theta_arcsec"] == pytest.approx(p["theta"],
                                                                                 abs=1e-5)
    assert result.dof == 2 * 12 - 4


def test_a_proj_unit_is_its_name_or_its_factor_and_a_blank_one_is_refused():
    # PROJ's unitconvert names: us-ft for the US survey foot, metres per unit for a unit
    # PROJ has no name for; a blank unit (no unit given) has none, and says so
    assert proj_unit("survey_ft") == "us-ft"
    assert proj_unit("µm") == "1e-06"
    with pytest.raises(engine.InputError, match="^a blank unit has no PROJ name: give a unit "
                                                "such as m or ft$"):
        proj_unit("  ")
