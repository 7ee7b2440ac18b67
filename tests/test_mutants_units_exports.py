"""Unit names and factors, the unit mix-up hint, and the PROJ strings and matrices of the
exports, each against values stated here (the definitions of the units) or PROJ itself."""
import numpy as np
import pytest
from pyproj import Transformer

from coordfit.engine.errors import InputError
from coordfit.engine.exports import matrix_4x4, matrix_text, proj_string
from coordfit.engine.transform import Helmert2DTransform, SimilarityTransform, Transform
from coordfit.engine.units import factor, likely_mix_up, proj_unit, unit_name

# metres per unit by definition: the international foot is 0.3048 m exactly, the US
# survey foot 1200/3937 m
DEFINED = {"m": 1.0, "mm": 0.001, "um": 1e-6, "ft": 0.3048, "usft": 1200.0 / 3937.0}


# ---------------------------------------------------------------------------- units


@pytest.mark.parametrize("given, name", [
    ("m", "m"), (" M ", "m"), ("metre", "m"), ("Meter", "m"), ("MM", "mm"),
    ("µm", "um"), ("μm", "um"), ("Micron", "um"), ("UM", "um"), ("feet", "ft"),
    ("Foot", "ft"), ("FT", "ft"), ("us-ft", "usft"), ("US_FT", "usft"),
    ("survey_ft", "usft"), ("USFT", "usft")])
def test_unit_names_and_their_aliases_are_canonical(given, name):
    """Every alias, in any case and with blanks around it, names its canonical unit."""
    assert unit_name(given) == name


@pytest.mark.parametrize("blank", [None, "", "   ", "\t"])
def test_a_blank_unit_is_no_unit(blank):
    """None and blank text mean that no unit is given."""
    assert unit_name(blank) is None


@pytest.mark.parametrize("bad", ["yd", "km", " inch "])
def test_an_unknown_unit_is_refused_with_the_units_to_choose_from(bad):
    """An unknown unit is named, quoted as given, beside the list of known units."""
    with pytest.raises(InputError) as caught:
        unit_name(bad)
    assert str(caught.value) == f"unknown unit {bad!r}: choose one of m, mm, um, ft, usft"


@pytest.mark.parametrize("a", list(DEFINED))
@pytest.mark.parametrize("b", list(DEFINED))
def test_factor_is_the_ratio_of_the_defined_lengths(a, b):
    """A coordinate in ``a`` times the factor is in ``b``: metres per ``a`` over metres
    per ``b``, 1 exactly for the same unit."""
    expected = 1.0 if a == b else DEFINED[a] / DEFINED[b]
    assert factor(a, b) == pytest.approx(expected, rel=1e-15)
    assert factor(a.upper(), b) == pytest.approx(expected, rel=1e-15)


def test_factor_without_a_unit_is_one():
    """When either unit is not given the coordinates are taken as they are."""
    assert factor(None, "mm") == 1.0
    assert factor("mm", None) == 1.0
    assert factor(" ", "ft") == 1.0
    assert factor(None, None) == 1.0


def test_factor_of_the_feet_and_of_microns():
    """Published values: 1 US survey foot is 1.000002 international feet (to 1e-12),
    1 ft is 304.8 mm, 1 um is 0.001 mm."""
    assert factor("usft", "ft") == pytest.approx(1.0000020000040, rel=1e-12)
    assert factor("ft", "mm") == pytest.approx(304.8, rel=1e-15)
    assert factor("um", "mm") == pytest.approx(0.001, rel=1e-15)
    assert factor("m", "usft") == pytest.approx(3937.0 / 1200.0, rel=1e-15)


@pytest.mark.parametrize("unit, proj", [("m", "m"), ("MM", "mm"), ("foot", "ft"),
                                        ("usft", "us-ft"), ("um", "1e-06")])
def test_proj_unit_is_procs_name_or_metres_per_unit(unit, proj):
    """PROJ's unitconvert names, and for the micron (which PROJ does not name) its
    metres per unit."""
    assert proj_unit(unit) == proj


def test_proj_unit_of_no_unit_is_refused():
    with pytest.raises(InputError) as caught:
        proj_unit(None)
    assert str(caught.value) == "a blank unit has no PROJ name: give a unit such as m or ft"


@pytest.mark.parametrize("scale, pair", [
    (0.001, ("mm", "m")), (1000.0, ("m", "mm")), (1e-6, ("um", "m")), (1e6, ("m", "um")),
    (0.001 * 1.0049, ("mm", "m")), (0.001 * 0.9951, ("mm", "m")),
    (0.3048, ("ft", "m")), (1 / 0.3048, ("m", "ft")), (304.8, ("ft", "mm")),
    (1e-3, ("mm", "m")), (0.001, ("mm", "m"))])
def test_a_scale_near_a_unit_ratio_names_the_likely_mix_up(scale, pair):
    """A fitted scale within 0.5 % of the ratio of two units names them (measured,
    reference); the order searched finds the international foot before the survey foot."""
    assert likely_mix_up(scale) == pair


@pytest.mark.parametrize("scale", [0.0, -0.001, -1000.0, 1.0, 1.000002, 0.001 * 1.0051,
                                   0.001 * 0.9949, 2.0, float("nan")])
def test_a_scale_far_from_every_unit_ratio_names_no_mix_up(scale):
    """No hint for a scale near 1 (the feet's 2 ppm ratio is no mix-up), 0.5 % or more
    off every ratio, zero, negative or NaN."""
    assert likely_mix_up(scale) is None


# ---------------------------------------------------------------------------- exports

POINTS = np.array([[1234.5, -876.25, 45.125], [-300.0, 410.5, 12.0], [0.0, 0.0, 0.0],
                   [5000.0, 2500.0, -80.0]])


def proj_apply(pipeline, points):
    """The points moved by PROJ's own reading of ``pipeline``."""
    t = Transformer.from_pipeline(pipeline)
    x, y, z = t.transform(points[:, 0], points[:, 1], points[:, 2])
    return np.column_stack([x, y, z])


def test_similarity_proj_string_is_exact_text():
    """The seven Helmert parameters in PROJ's names, shortest round-trip numbers: 2 ppm
    is kept as the scale 1.000002, whose ppm float64 gives as 2.0000000000575113."""
    T = SimilarityTransform.from_helmert(10.5, -3.25, 0.125, 0.0, 0.0, 0.0, 2.0)
    assert repr((1.000002 - 1.0) * 1e6) == "2.0000000000575113"
    assert proj_string(T) == ("+proj=helmert +x=10.5 +y=-3.25 +z=0.125 +rx=0.0 +ry=0.0 "
                              "+rz=0.0 +s=2.0000000000575113 +exact "
                              "+convention=position_vector")


@pytest.mark.parametrize("convention", ["position_vector", "coordinate_frame"])
def test_similarity_proj_string_moves_points_as_the_transform(convention):
    """PROJ reading the string moves points as the transform does (to 1e-9 m)."""
    T = SimilarityTransform.from_helmert(102.5, -40.25, 8.0, 12.0, -7.5, 30.0, 15.0,
                                         convention=convention)
    text = proj_string(T, convention)
    assert text.endswith(f" +exact +convention={convention}")
    np.testing.assert_allclose(proj_apply(text, POINTS), T.apply(POINTS), rtol=0, atol=1e-9)


def test_helmert2d_proj_string_is_exact_text_and_moves_points_as_the_transform():
    """The plane Helmert: ``+x +y +s +theta`` with the scale factor itself and PROJ's
    clockwise theta; heights pass through."""
    T = Helmert2DTransform(1.0000125, 0.5, 250.0, -125.5)
    text = proj_string(T)
    assert text == ("+proj=helmert +x=250.0 +y=-125.5 +s=1.0000125 +theta="
                    + repr(-0.5 * 3600.0))
    np.testing.assert_allclose(proj_apply(text, POINTS), T.apply(POINTS), rtol=0, atol=1e-9)


def test_affine_proj_string_lists_the_matrix_row_by_row():
    """The affine model: offsets, then s11 .. s33 row by row (row index first)."""
    A = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0], [7.0, 8.0, -0.0]])
    T = Transform(A, [0.5, -1.5, 2.25])
    assert proj_string(T) == ("+proj=affine +xoff=0.5 +yoff=-1.5 +zoff=2.25 +s11=1.0 "
                              "+s12=2.0 +s13=3.0 +s21=4.0 +s22=5.0 +s23=6.0 +s31=7.0 "
                              "+s32=8.0 +s33=0.0")


def test_affine_proj_string_moves_points_as_the_transform():
    A = np.array([[1.0001, 0.002, -0.0005], [-0.0015, 0.9998, 0.0003],
                  [0.0007, -0.0002, 1.0004]])
    T = Transform(A, [12.5, -7.0, 3.0])
    np.testing.assert_allclose(proj_apply(proj_string(T), POINTS), T.apply(POINTS),
                               rtol=0, atol=1e-9)


def test_proj_string_in_one_unit_is_the_step_alone():
    """The same unit (or either not given) needs no conversion step."""
    T = SimilarityTransform.from_helmert(1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 0.0)
    step = proj_string(T)
    assert not step.startswith("+proj=pipeline")
    assert proj_string(T, measured_unit="mm", reference_unit="MM") == step
    assert proj_string(T, measured_unit="mm") == step
    assert proj_string(T, reference_unit="ft") == step


def test_proj_string_between_units_converts_first():
    """A measured table in mm and a reference in US survey feet: a unitconvert step in
    PROJ's names, then the transform's step, and PROJ moves the points as the
    transform does once the measured coordinates are in the reference unit."""
    T = SimilarityTransform.from_helmert(100.0, 200.0, 5.0, 1.0, -2.0, 3.0, 4.0)
    text = proj_string(T, measured_unit="mm", reference_unit="usft")
    assert text == ("+proj=pipeline +step +proj=unitconvert +xy_in=mm +z_in=mm "
                    "+xy_out=us-ft +z_out=us-ft +step " + proj_string(T))
    in_mm = POINTS * 1000.0
    moved = T.apply(in_mm * 0.001 * 3937.0 / 1200.0)
    np.testing.assert_allclose(proj_apply(text, in_mm), moved, rtol=0, atol=1e-8)


def test_proj_string_between_units_gives_microns_as_a_factor():
    T = SimilarityTransform.from_helmert(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert proj_string(T, measured_unit="um", reference_unit="m").startswith(
        "+proj=pipeline +step +proj=unitconvert +xy_in=1e-06 +z_in=1e-06 +xy_out=m "
        "+z_out=m +step +proj=helmert ")


def test_matrix_text_is_exact_numbers_without_negative_zero():
    assert matrix_text([[1.0, -0.0, 0.1], [-2.5, 1e-20, 3]]) == "1.0 0.0 0.1\n-2.5 1e-20 3.0"
    assert matrix_text([]) == ""


def test_matrix_4x4_is_the_homogeneous_matrix_with_the_unit_factor():
    """``[x' 1] = M [x 1]`` with the measured coordinates' unit factor in the linear part
    only (the translation is in the reference unit)."""
    A = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0], [7.0, 8.0, 9.0]])
    T = Transform(A, [10.0, 20.0, 30.0])
    assert matrix_4x4(T) == [[1.0, 2.0, 3.0, 10.0], [4.0, 5.0, 6.0, 20.0],
                             [7.0, 8.0, 9.0, 30.0], [0.0, 0.0, 0.0, 1.0]]
    assert matrix_4x4(T, 0.5) == [[0.5, 1.0, 1.5, 10.0], [2.0, 2.5, 3.0, 20.0],
                                  [3.5, 4.0, 4.5, 30.0], [0.0, 0.0, 0.0, 1.0]]
