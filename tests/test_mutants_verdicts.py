"""The verdict of a job (:mod:`coordfit.excel_addin.verdicts`), part by part: each part's
text, each reason's kind, sentence and points, and the notes, on jobs whose residuals the
tests know beforehand.

Most jobs here are translations: their least-squares residuals are the given errors less
their mean, so every dS, dH and dZ is known without the engine. The site calibrations
are built with pyproj (exact UTM coordinates, then known blunders, scale and tilt)."""
from __future__ import annotations

import dataclasses

import numpy as np
import pyproj
import pytest
from scipy import stats

from coordfit import engine
from coordfit.engine.points import PointSet
from coordfit.engine.site.fit import fit_site
from coordfit.excel_addin.jobs import run_job
from coordfit.excel_addin.settings import validated
from coordfit.excel_addin.verdicts import (
    STATISTICS_ONLY,
    JobVerdict,
    Reason,
    _beyond_hv,
    _beyond_tolerance,
    _test_text,
    hv_verdict,
    job_verdict,
    tolerance_verdict,
)

CORNERS = np.array([[0, 0, 0], [100, 0, 0], [0, 100, 0], [0, 0, 100], [100, 100, 0],
                    [100, 0, 100], [0, 100, 100], [100, 100, 100]], float)
# millimetre errors whose mean is zero: the translation's residuals are these errors
ERRORS = np.array([[0.004, -0.003, 0.002], [-0.002, 0.001, -0.006], [0.003, 0.002, 0.001],
                   [-0.001, -0.004, 0.003], [0.002, 0.003, -0.002], [-0.004, 0.001, 0.004],
                   [0.001, -0.002, -0.003], [-0.003, 0.002, 0.001]])
NAMES = [f"p{i}" for i in range(8)]
SHIFT = np.array([1000.0, 2000.0, 50.0])
# their dS:  p0 .00539 p1 .00640 p2 .00374 p3 .00510 p4 .00412 p5 .00574 p6 .00374 p7 .00374
#      dH:  p0 .00500 p1 .00224 p2 .00361 p3 .00412 p4 .00361 p5 .00412 p6 .00224 p7 .00361
#      dZ:  p0 .002  p1 -.006  p2 .001  p3 .003  p4 -.002  p5 .004  p6 -.003  p7 .001

# check points (fitted nowhere): their residuals are their own errors
CHECK_AT = np.array([[50, 50, 50], [50, 0, 50], [0, 50, 50]], float)
CHECK_ERRORS = np.array([[0.02, 0.0, 0.03], [0.0, 0.012, 0.0], [0.001, 0.0, 0.0]])
CHECK_NAMES = ["q0", "q1", "q2"]


def translation_job(**options):
    """The translation of CORNERS by SHIFT, with ERRORS on the reference."""
    a = engine.PointSet.from_array(CORNERS, NAMES)
    b = engine.PointSet.from_array(CORNERS + SHIFT + ERRORS, NAMES)
    return engine.fit(a, b, model="translation", **options)


@pytest.fixture(scope="module")
def plain():
    result = translation_job()
    # the premise of every expected value below
    np.testing.assert_allclose(result.residuals, ERRORS - ERRORS.mean(axis=0), atol=1e-12)
    assert not result.outliers.any()
    return result


@pytest.fixture(scope="module")
def checked():
    """The translation job with three check points q0, q1, q2."""
    a = engine.PointSet.from_array(CORNERS, NAMES)
    b = engine.PointSet.from_array(CORNERS + SHIFT + ERRORS, NAMES)
    every_a = engine.PointSet.from_array(np.vstack([CORNERS, CHECK_AT]), NAMES + CHECK_NAMES)
    every_b = engine.PointSet.from_array(
        np.vstack([CORNERS + SHIFT + ERRORS, CHECK_AT + SHIFT + CHECK_ERRORS]),
        NAMES + CHECK_NAMES)
    result = engine.fit(a, b, model="translation", every=(every_a, every_b))
    assert result.check.target_names == tuple(CHECK_NAMES)
    np.testing.assert_allclose(result.check.residuals, CHECK_ERRORS, atol=1e-12)
    return result


# --- the dS tolerance -----------------------------------------------------------------

def test_the_statistics_only_note_says_no_tolerance_or_limit_is_set():
    assert STATISTICS_ONLY == ("the verdict rests on the statistical tests alone: no "
                               "tolerance or limit is set")


def test_a_failed_ds_tolerance_names_every_point_above_it(plain):
    """The dS part, its reason (each point's dS) and the one-line verdict."""
    v = job_verdict(plain, {"tolerance": 0.005})
    assert v.parts == {"tolerance": "FAIL: 4 point(s) above tolerance 0.005, worst p1 (0.0064)"}
    assert v.reasons == (Reason("tolerance", "4 used point(s) dS above the tolerance 0.005: "
                                "p0 (dS 0.0054), p1 (dS 0.0064), p3 (dS 0.0051), p5 (dS 0.0057)",
                                ("p0", "p1", "p3", "p5")),)
    assert v.notes == ()
    assert v.failed == ("tolerance",)
    assert v.text == "FAIL (tolerance: p0, p1, p3, p5)"
    assert v.reason_text == "tolerance: p0, p1, p3, p5"


def test_a_passed_ds_tolerance_gives_its_largest_ds(plain):
    v = job_verdict(plain, {"tolerance": 0.0065})
    assert v.parts == {"tolerance": "PASS: max dS 0.0064 <= tolerance 0.0065"}
    assert (v.reasons, v.notes, v.overall, v.text) == ((), (), "PASS", "PASS")
    assert v.failed == ()


def test_a_ds_equal_to_the_tolerance_passes(plain):
    """The tolerance is an upper bound that a point may reach: at exactly the largest
    dS the part passes, and at exactly p5's dS only p1 (above it) fails."""
    largest, p5 = float(plain.ds[1]), float(plain.ds[5])
    assert largest == plain.ds.max() and p5 == np.sort(plain.ds)[-2]
    assert tolerance_verdict(plain, largest) == f"PASS: max dS 0.0064 <= tolerance {largest:g}"
    assert job_verdict(plain, {"tolerance": largest}).reasons == ()
    assert (tolerance_verdict(plain, p5)
            == f"FAIL: 1 point(s) above tolerance {p5:g}, worst p1 (0.0064)")
    (reason,) = job_verdict(plain, {"tolerance": p5}).reasons
    assert reason == Reason("tolerance", f"1 used point(s) dS above the tolerance {p5:g}: "
                            "p1 (dS 0.0064)", ("p1",))


def test_tolerance_verdict_without_a_tolerance_or_points():
    """Nothing to judge says so."""
    result = translation_job()
    assert tolerance_verdict(result, None) == "no tolerance set"
    empty = dataclasses.replace(result, ds=np.zeros(0), target_names=())
    assert tolerance_verdict(empty, 0.01) == "no points to judge"


def test_a_ds_that_is_nan_everywhere_fails_at_the_first_point():
    """Without a finite dS the part cannot pass; it names the first point."""
    result = dataclasses.replace(translation_job(), ds=np.full(8, np.nan))
    assert tolerance_verdict(result, 0.01) == ("FAIL: 0 point(s) above tolerance 0.01, "
                                               "worst p0 (nan)")


def test_beyond_tolerance_reads_nan_as_within_and_equal_as_within(plain):
    """The points strictly above the tolerance, a NaN dS counting as none."""
    names, values = _beyond_tolerance(plain, 0.5, np.array([np.nan, 0.7, 0.5, 0.2]),
                                      ["a", "b", "c", "d"])
    assert (names, values) == (["b"], ["dS 0.7000"])


# --- the H / V tolerance --------------------------------------------------------------

def test_a_failed_h_and_v_tolerance_names_each_points_dh_and_dz(plain):
    v = job_verdict(plain, {"h_tolerance": 0.004, "v_tolerance": 0.0035})
    assert v.parts == {"h_v_tolerance": "FAIL: 3 point(s) with dH > 0.004, 2 point(s) with "
                                        "|dZ| > 0.0035"}
    assert v.reasons == (Reason(
        "h_v_tolerance", "4 used point(s) above the H / V tolerance (dH 0.004 / |dZ| 0.0035): "
        "p0 (dH 0.0050), p1 (dZ 0.0060), p3 (dH 0.0041), p5 (dH 0.0041, dZ 0.0040)",
        ("p0", "p1", "p3", "p5")),)
    assert v.text == "FAIL (h_v_tolerance: p0, p1, p3, p5)"
    assert v.failed == ("h_v_tolerance",)


def test_the_horizontal_tolerance_alone(plain):
    """One point above dH fails; the reason's bound names dH alone."""
    v = job_verdict(plain, {"h_tolerance": 0.0045})
    assert v.parts == {"h_v_tolerance": "FAIL: 1 point(s) with dH > 0.0045"}
    assert v.reasons == (Reason("h_v_tolerance", "1 used point(s) above the H / V tolerance "
                                "(dH 0.0045): p0 (dH 0.0050)", ("p0",)),)


def test_the_vertical_tolerance_alone(plain):
    """One point above |dZ| fails; the reason's bound names |dZ| alone."""
    v = job_verdict(plain, {"v_tolerance": 0.005})
    assert v.parts == {"h_v_tolerance": "FAIL: 1 point(s) with |dZ| > 0.005"}
    assert v.reasons == (Reason("h_v_tolerance", "1 used point(s) above the H / V tolerance "
                                "(|dZ| 0.005): p1 (dZ 0.0060)", ("p1",)),)


def test_a_failed_horizontal_part_is_not_undone_by_a_passed_vertical_one(plain):
    v = job_verdict(plain, {"h_tolerance": 0.004, "v_tolerance": 0.01})
    assert v.parts == {"h_v_tolerance": "FAIL: 3 point(s) with dH > 0.004, 0 point(s) with "
                                        "|dZ| > 0.01"}
    assert [r.points for r in v.reasons] == [("p0", "p3", "p5")]


def test_h_and_v_both_passed(plain):
    v = job_verdict(plain, {"h_tolerance": 0.0051, "v_tolerance": 0.0061})
    assert v.parts == {"h_v_tolerance": "PASS: 0 point(s) with dH > 0.0051, 0 point(s) with "
                                        "|dZ| > 0.0061"}
    assert (v.reasons, v.overall, v.notes) == ((), "PASS", ())


def test_dh_and_dz_equal_to_their_tolerances_pass(plain):
    """p0's dH and p1's |dZ| are the largest: as tolerances, both parts pass."""
    h_tol, v_tol = float(plain.dh[0]), float(abs(plain.dv[1]))
    assert h_tol == plain.dh.max() and v_tol == np.abs(plain.dv).max()
    v = job_verdict(plain, {"h_tolerance": h_tol, "v_tolerance": v_tol})
    assert v.parts == {"h_v_tolerance": f"PASS: 0 point(s) with dH > {h_tol:g}, 0 point(s) "
                                        f"with |dZ| > {v_tol:g}"}
    assert v.reasons == ()


def test_hv_verdict_without_tolerances():
    assert (hv_verdict(translation_job(), None, None)
            == "no horizontal or vertical tolerance set")


def test_beyond_hv_reads_a_nan_height_as_within():
    """NaN dZ (a plane fit) is no vertical residual; equal values are within."""
    result = translation_job()
    names, values = _beyond_hv(result, 0.5, 0.5, dh=np.array([0.5, 0.6, 0.1]),
                               dz=np.array([np.nan, -0.7, 0.5]), names=["a", "b", "c"])
    assert (names, values) == (["b"], ["dH 0.6000, dZ 0.7000"])


def test_a_plane_fit_has_no_vertical_residual_to_fail():
    """helmert2d leaves dZ NaN: a vertical tolerance finds no point above it."""
    a = engine.PointSet.from_array(CORNERS, NAMES)
    b = engine.PointSet.from_array(CORNERS + ERRORS, NAMES)
    result = engine.fit(a, b, model="helmert2d")
    assert np.isnan(result.dv).all()
    v = job_verdict(result, {"v_tolerance": 0.001})
    assert v.parts == {"h_v_tolerance": "PASS: 0 point(s) with |dZ| > 0.001"}
    assert v.reasons == ()


def test_a_geocentric_reference_judges_du_in_the_local_frame():
    """With geocentric (ECEF) tables the vertical residual is dU along the ellipsoid
    normal at the reference centroid (pyproj gives its latitude and longitude), and dH
    the rest of the residual."""
    origin = np.array([4157222.5, 664789.3, 4774952.1])
    a = engine.PointSet.from_array(CORNERS * 10 + origin, NAMES)
    b = engine.PointSet.from_array(CORNERS * 10 + origin + [0.5, 0.2, -0.1] + ERRORS, NAMES)
    result = engine.fit(a, b, model="translation")
    lon, lat, _ = pyproj.Transformer.from_crs("EPSG:4978", "EPSG:4979", always_xy=True
                                              ).transform(*b.coords.mean(axis=0))
    lam, phi = np.radians(lon), np.radians(lat)
    up = np.array([np.cos(phi) * np.cos(lam), np.cos(phi) * np.sin(lam), np.sin(phi)])
    du = ERRORS @ up
    dh = np.sqrt(np.sum(ERRORS ** 2, axis=1) - du ** 2)
    np.testing.assert_allclose(result.dv, du, atol=1e-9)
    assert [f"{x:.4f}" for x in du[[1]]] == ["-0.0057"]
    assert [f"{x:.4f}" for x in dh[[3, 4, 5]]] == ["0.0050", "0.0041", "0.0057"]
    v = job_verdict(result, {"h_tolerance": 0.004, "v_tolerance": 0.004})
    assert v.parts == {"h_v_tolerance": "FAIL: 3 point(s) with dH > 0.004, 1 point(s) with "
                                        "|dU| > 0.004"}
    assert v.reasons == (Reason(
        "h_v_tolerance", "4 used point(s) above the H / V tolerance (dH 0.004 / |dU| 0.004): "
        "p1 (dU 0.0057), p3 (dH 0.0050), p4 (dH 0.0041), p5 (dH 0.0057)",
        ("p1", "p3", "p4", "p5")),)


# --- check points ---------------------------------------------------------------------

def test_check_points_count_in_every_part_only_when_asked(checked):
    """check_in_verdict: q0's 3.6 cm dS and 3 cm dZ, q1's 1.2 cm dH fail; without it the
    used points (all below) pass."""
    settings = {"tolerance": 0.015, "h_tolerance": 0.01, "v_tolerance": 0.01}
    alone = job_verdict(checked, settings)
    assert alone.parts == {
        "tolerance": "PASS: max dS 0.0064 <= tolerance 0.015",
        "h_v_tolerance": "PASS: 0 point(s) with dH > 0.01, 0 point(s) with |dZ| > 0.01"}
    assert alone.reasons == ()
    both = job_verdict(checked, {**settings, "check_in_verdict": True})
    assert both.parts == {
        "tolerance": "FAIL: 1 point(s) above tolerance 0.015, worst q0 (0.0361) "
                     "(check points included)",
        "h_v_tolerance": "FAIL: 2 point(s) with dH > 0.01, 1 point(s) with |dZ| > 0.01 "
                         "(check points included)"}
    assert both.reasons == (Reason(
        "check_point", "2 check point(s) beyond a tolerance: q0 (dS 0.0361, dH 0.0200, "
        "dZ 0.0300), q1 (dH 0.0120)", ("q0", "q1")),)
    assert both.text == "FAIL (check_point: q0, q1)"


def test_check_points_after_the_used_points_reasons(checked):
    """The used points' reason comes first, the check points' after it."""
    v = job_verdict(checked, {"tolerance": 0.005, "check_in_verdict": True})
    assert [(r.kind, r.points) for r in v.reasons] == [
        ("tolerance", ("p0", "p1", "p3", "p5")), ("check_point", ("q0", "q1"))]
    assert v.reasons[1].detail == ("2 check point(s) beyond a tolerance: q0 (dS 0.0361), "
                                   "q1 (dS 0.0120)")
    assert v.parts == {"tolerance": "FAIL: 6 point(s) above tolerance 0.005, worst q0 "
                                    "(0.0361) (check points included)"}


@pytest.mark.parametrize("settings, detail", [
    ({"v_tolerance": 0.01}, "1 check point(s) beyond a tolerance: q0 (dZ 0.0300)"),
    ({"h_tolerance": 0.015}, "1 check point(s) beyond a tolerance: q0 (dH 0.0200)"),
])
def test_check_points_under_one_of_h_and_v(checked, settings, detail):
    v = job_verdict(checked, {**settings, "check_in_verdict": True})
    assert v.reasons == (Reason("check_point", detail, ("q0",)),)


def test_check_points_within_every_tolerance_add_no_reason(checked):
    v = job_verdict(checked, {"tolerance": 0.05, "h_tolerance": 0.05, "v_tolerance": 0.05,
                              "check_in_verdict": True})
    assert v.reasons == () and v.overall == "PASS"
    assert v.parts["tolerance"] == ("PASS: max dS 0.0361 <= tolerance 0.05 "
                                    "(check points included)")


def test_check_in_verdict_without_check_points_changes_nothing(plain):
    v = job_verdict(plain, {"tolerance": 0.005, "v_tolerance": 0.005,
                            "check_in_verdict": True})
    assert v.parts == {"tolerance": "FAIL: 4 point(s) above tolerance 0.005, worst p1 (0.0064)",
                       "h_v_tolerance": "FAIL: 1 point(s) with |dZ| > 0.005"}
    assert [r.kind for r in v.reasons] == ["tolerance", "h_v_tolerance"]


def test_the_part_functions_leave_check_points_out_by_default(checked):
    """tolerance_verdict and hv_verdict judge the used points unless told otherwise."""
    assert tolerance_verdict(checked, 0.015) == "PASS: max dS 0.0064 <= tolerance 0.015"
    assert tolerance_verdict(checked, 0.015, check=False) == (
        "PASS: max dS 0.0064 <= tolerance 0.015")
    assert hv_verdict(checked, 0.01, 0.01) == ("PASS: 0 point(s) with dH > 0.01, 0 point(s) "
                                               "with |dZ| > 0.01")
    assert hv_verdict(checked, 0.01, 0.01, check=False) == (
        "PASS: 0 point(s) with dH > 0.01, 0 point(s) with |dZ| > 0.01")
    assert tolerance_verdict(checked, 0.015, check=True) == (
        "FAIL: 1 point(s) above tolerance 0.015, worst q0 (0.0361) (check points included)")


# --- the statistical tests ------------------------------------------------------------

def test_a_flagged_point_beside_a_failed_tolerance_keeps_both_reasons():
    """The outlier reason stays first, whatever tolerance fails after it."""
    errors = ERRORS.copy()
    errors[2] += [0.0, 0.0, 0.05]
    a = engine.PointSet.from_array(CORNERS, NAMES)
    b = engine.PointSet.from_array(CORNERS + errors, NAMES)
    result = engine.fit(a, b, model="translation")
    assert result.outliers.tolist() == [False, False, True] + [False] * 5
    v = job_verdict(result, {"tolerance": 0.04, "v_tolerance": 0.03})
    assert [(r.kind, r.points) for r in v.reasons] == [
        ("outlier", ("p2",)), ("tolerance", ("p2",)), ("h_v_tolerance", ("p2",))]
    stat, crit = result.point_statistic[2], result.point_test_critical[2]
    assert stat > crit
    assert v.reasons[0].detail == (f"1 used point(s) flagged by data snooping: p2 (point test "
                                   f"{stat:.4g} > {crit:.4g})")


def test_a_threshold_names_itself_in_the_outlier_reason():
    """outlier_threshold flags p1 (standardized residual above 1.5) and says by what: the
    point's largest standardized residual against the threshold, not a point test that
    it passes."""
    result = translation_job(outlier_threshold=1.5)
    assert result.outliers.tolist() == [False, True] + [False] * 6
    (reason,) = job_verdict(result, {}).reasons
    assert (reason.kind, reason.points) == ("outlier", ("p1",))
    z = float(result.standardized[1])
    assert z > 1.5
    assert result.point_statistic[1] < result.point_test_critical[1]  # passes the point test
    assert reason.detail == ("1 used point(s) flagged by the threshold 1.5 on the "
                             f"standardized residuals: p1 (largest standardized residual "
                             f"{z:.4g} > 1.5)")


def test_a_rejected_global_test_is_a_reason_with_its_numbers():
    """An a-priori sigma0 of 1 m for millimetre residuals: vTPv / sigma0^2 (the sum of
    squared errors), far below the chi-square bounds of dof 3 * 8 - 3."""
    result = translation_job(sigma0_apriori=1.0)
    vtpv = float(np.sum((ERRORS - ERRORS.mean(axis=0)) ** 2))
    dof = 3 * 8 - 3
    lower, upper = stats.chi2.ppf([0.025, 0.975], dof)
    assert f"{vtpv:.4g}" == "0.000188"
    v = job_verdict(result, {})
    assert v.reasons == (Reason("global_test", (
        f"the global test rejects the fit: vTPv / sigma0^2 = 0.000188 outside {lower:.4g} .. "
        f"{upper:.4g} (dof 21, alpha 0.05): the residuals do not agree with the stated "
        "sigmas")),)
    assert v.text == "FAIL (global_test)"
    assert v.notes == (STATISTICS_ONLY,)


def test_a_passed_global_test_is_no_reason():
    """sigma0 of 3 mm for these residuals: 0.000188 / 9e-6 = 20.9, inside the bounds."""
    result = translation_job(sigma0_apriori=0.003)
    assert result.global_test["passed"]
    assert job_verdict(result, {}).reasons == ()


def test_a_global_test_beside_a_failed_tolerance_keeps_both_reasons():
    result = translation_job(sigma0_apriori=1.0)
    v = job_verdict(result, {"tolerance": 0.006, "h_tolerance": 0.0045})
    assert [(r.kind, r.points) for r in v.reasons] == [
        ("global_test", ()), ("tolerance", ("p1",)), ("h_v_tolerance", ("p0",))]


def test_test_text_shows_a_statistic_only_when_there_is_one():
    """The point test's statistic and critical value, or nothing without them."""
    stat, crit = np.array([1.0, 12.345678, np.nan]), np.array([3.0, 7.5, 7.5])
    assert _test_text(stat, crit, 1, "point test") == " (point test 12.35 > 7.5)"
    assert _test_text(stat, crit, 2, "point test") == ""
    assert _test_text(None, crit, 1, "point test") == ""
    assert _test_text(stat, None, 1, "point test") == ""


# --- notes, outliers = exclude, and the verdict's own forms ---------------------------

def test_points_left_out_by_outliers_exclude_are_noted_not_failed():
    """Two blunders (p2 8 cm up, p6 7 cm east) are left out and become check points."""
    errors = ERRORS.copy()
    errors[2] += [0.0, 0.0, 0.08]
    errors[6] += [0.07, 0.0, 0.0]
    a = engine.PointSet.from_array(CORNERS, NAMES)
    b = engine.PointSet.from_array(CORNERS + errors, NAMES)
    result = run_job(a, b, validated({"model": "translation", "outliers": "exclude"}),
                     measured_all=a, reference_all=b)
    assert result.excluded == ("p2", "p6")
    v = job_verdict(result, {})
    assert v.reasons == ()
    assert v.notes == (STATISTICS_ONLY, "left out of the fit as outliers (outliers = exclude), "
                                        "now check points: p2, p6")
    assert v.to_dict() == {"result": "PASS", "reasons": [], "notes": list(v.notes)}
    assert v.text == f"PASS ({STATISTICS_ONLY})"


def test_the_verdict_as_lines_and_json(plain):
    v = job_verdict(plain, {"tolerance": 0.006})
    assert v.lines() == {"tolerance": "FAIL: 1 point(s) above tolerance 0.006, worst p1 "
                                      "(0.0064)",
                         "verdict": "FAIL (tolerance: p1)"}
    assert v.to_dict() == {"result": "FAIL", "reasons": [
        {"kind": "tolerance", "detail": "1 used point(s) dS above the tolerance 0.006: "
                                        "p1 (dS 0.0064)", "points": ["p1"]}], "notes": []}


def test_nothing_set_says_so_in_every_form(plain):
    v = job_verdict(plain, {})
    assert v.to_dict() == {"result": "PASS", "reasons": [], "notes": [STATISTICS_ONLY]}
    assert v.lines() == {"verdict": f"PASS ({STATISTICS_ONLY})"}


def test_a_reason_names_at_most_five_points():
    r = Reason("tolerance", "x", tuple(f"n{i}" for i in range(7)))
    assert r.short == "tolerance: n0, n1, n2, n3, n4 and 2 more"
    assert Reason("tolerance", "x", ("a", "b")).short == "tolerance: a, b"
    assert Reason("scale_limit", "x").short == "scale_limit"
    v = JobVerdict({}, (r, Reason("scale_limit", "y")))
    assert v.text == "FAIL (tolerance: n0, n1, n2, n3, n4 and 2 more; scale_limit)"


# --- site calibrations ----------------------------------------------------------------

UTM = pyproj.Transformer.from_crs("EPSG:4937", "EPSG:25832")
GRS80_A, GRS80_F = 6378137.0, 1 / 298.257222101


def site_points(n, seed):
    """n GNSS points within about 1 km near 50 N, 8 E, and their exact UTM 32N grid."""
    rng = np.random.default_rng(seed)
    lat, lon = 50 + rng.uniform(0, 0.01, n), 8 + rng.uniform(0, 0.015, n)
    h = 150 + rng.uniform(-5, 5, n)
    e, north, _ = UTM.transform(lat, lon, np.zeros(n))
    names = [f"G{k}" for k in range(n)]
    gnss = PointSet.from_array(np.column_stack([lat, lon, h]), names=names)
    return gnss, np.column_stack([e, north, h - 48.0]), rng


def calibrated(gnss, grid, **options):
    reference = PointSet.from_array(grid, names=list(gnss.names))
    return fit_site(gnss, reference, crs="EPSG:4937", projection="EPSG:25832", **options)


@pytest.fixture(scope="module")
def blundered_site():
    """16 points, 1 mm noise; G2 15 cm too high, G5 5 cm too far east, G8 off in both."""
    gnss, grid, rng = site_points(16, 7)
    grid = grid + rng.normal(0, 0.001, grid.shape)
    grid[2, 2] += 0.15
    grid[5, 0] += 0.05
    grid[8] += [0.04, 0.03, 0.05]
    result = calibrated(gnss, grid)
    assert np.flatnonzero(result.plane.outliers).tolist() == [5, 8]
    assert np.flatnonzero(result.vertical_fit.outliers).tolist() == [2, 8]
    return result


def test_each_flagged_site_point_shows_the_test_that_flagged_it(blundered_site):
    """G2 (heights only) shows the vertical adjustment's point test, G5 and G8 the
    horizontal one's (G8 is flagged by both)."""
    r = blundered_site
    hs, hc = r.plane.point_statistic, r.plane.point_test_critical
    vs, vc = r.vertical_fit.point_statistic, r.vertical_fit.point_test_critical
    assert f"{vs[8]:.4g}" != f"{hs[8]:.4g}"  # G8's two tests read differently
    (reason,) = job_verdict(r, {}).reasons
    assert reason == Reason("outlier", (
        f"3 used point(s) flagged by data snooping: G2 (vertical point test {vs[2]:.4g} > "
        f"{vc[2]:.4g}), G5 (point test {hs[5]:.4g} > {hc[5]:.4g}), G8 (point test "
        f"{hs[8]:.4g} > {hc[8]:.4g})"), ("G2", "G5", "G8"))


def test_a_site_calibration_names_its_vertical_residual_dv(blundered_site):
    """dV for a site calibration (not dZ), in the part and in the reason."""
    v = job_verdict(blundered_site, {"v_tolerance": 0.1})
    dv = blundered_site.dv[2]
    assert 0.1 < abs(dv) < 0.16
    assert v.parts == {"h_v_tolerance": "FAIL: 1 point(s) with |dV| > 0.1"}
    assert v.reasons[1] == Reason("h_v_tolerance", "1 used point(s) above the H / V tolerance "
                                  f"(|dV| 0.1): G2 (dV {abs(dv):.4f})", ("G2",))


@pytest.fixture(scope="module")
def limited_site():
    """12 points on a grid scaled by 40 ppm and tilted 10 ppm to the north (EPSG 1046's
    slope: metres per metre of meridian arc, rho0 of GRS80 at the mean latitude)."""
    gnss, grid, rng = site_points(12, 7)
    lat = gnss.coords[:, 0]
    centre = grid[:, :2].mean(axis=0)
    grid[:, :2] = centre + (grid[:, :2] - centre) * (1 + 40e-6)
    e2 = GRS80_F * (2 - GRS80_F)
    phi0 = np.radians(lat.mean())
    rho0 = GRS80_A * (1 - e2) / (1 - e2 * np.sin(phi0) ** 2) ** 1.5
    grid[:, 2] += 10e-6 * rho0 * np.radians(lat - lat.mean())
    return gnss, grid + rng.normal(0, 1e-9, grid.shape)


def test_a_failed_scale_limit_is_a_reason_and_a_passed_slope_limit_a_part(limited_site):
    v = job_verdict(calibrated(*limited_site, max_scale_ppm=30, max_slope_ppm=20), {})
    assert v.parts == {"scale_limit": "FAIL: 40 > 30", "slope_limit": "PASS: 10 <= 20"}
    assert v.reasons == (Reason("scale_limit", "scale limit: 40 > 30"),)
    assert v.failed == ("scale_limit",) and v.notes == ()
    assert v.text == "FAIL (scale_limit)"


def test_a_failed_slope_limit_is_a_reason_and_a_passed_scale_limit_a_part(limited_site):
    v = job_verdict(calibrated(*limited_site, max_scale_ppm=50, max_slope_ppm=5), {})
    assert v.parts == {"scale_limit": "PASS: 40 <= 50", "slope_limit": "FAIL: 10 > 5"}
    assert v.reasons == (Reason("slope_limit", "slope limit: 10 > 5"),)
    assert v.failed == ("slope_limit",)


def test_a_site_without_limits_rests_on_the_tests(limited_site):
    v = job_verdict(calibrated(*limited_site), {})
    assert (v.parts, v.reasons, v.notes) == ({}, (), (STATISTICS_ONLY,))


@pytest.fixture(scope="module")
def noisy_site():
    gnss, grid, rng = site_points(12, 7)
    return gnss, grid, rng.normal(0, 0.002, (12, 2)), rng.normal(0, 0.002, 12)


def _chi2_bounds(dof):
    lower, upper = stats.chi2.ppf([0.025, 0.975], dof)
    return f"{lower:.4g} .. {upper:.4g} (dof {dof}, alpha 0.05)"


def test_a_site_rejected_by_its_vertical_global_test_only(noisy_site):
    """sigma0 2 mm, 2 mm horizontal noise, 2 um vertical: the vertical adjustment's test
    (dof 12 - 3) rejects, the horizontal one's (dof 2 * 12 - 4) passes."""
    gnss, grid, noise_h, noise_v = noisy_site
    grid = grid.copy()
    grid[:, :2] += noise_h
    grid[:, 2] += noise_v * 0.001
    r = calibrated(gnss, grid, sigma0_apriori=0.002)
    assert r.global_test["passed"] and r.global_test["dof"] == 20
    (reason,) = job_verdict(r, {}).reasons
    g = r.vertical_fit.global_test
    assert reason == Reason("global_test", (
        f"the vertical global test rejects the fit: vTPv / sigma0^2 = {g['statistic']:.4g} "
        f"outside {_chi2_bounds(9)}: the residuals do not agree with the stated sigmas"))
    assert g["statistic"] < 1e-3


def test_a_site_rejected_by_its_horizontal_global_test_only(noisy_site):
    gnss, grid, noise_h, noise_v = noisy_site
    grid = grid.copy()
    grid[:, :2] += noise_h * 0.001
    grid[:, 2] += noise_v
    r = calibrated(gnss, grid, sigma0_apriori=0.002)
    assert r.vertical_fit.global_test["passed"]
    (reason,) = job_verdict(r, {}).reasons
    g = r.global_test
    assert reason == Reason("global_test", (
        f"the horizontal global test rejects the fit: vTPv / sigma0^2 = {g['statistic']:.4g} "
        f"outside {_chi2_bounds(20)}: the residuals do not agree with the stated sigmas"))


def test_vertical_none_cannot_judge_a_vertical_tolerance(noisy_site):
    """vertical = none adjusts no heights: a v_tolerance fails with the reason why, an
    h_tolerance alone is judged as usual."""
    gnss, grid, noise_h, _ = noisy_site
    grid = grid.copy()
    grid[:, :2] += noise_h
    r = calibrated(gnss, grid, vertical="none")
    v = job_verdict(r, {"v_tolerance": 0.01})
    assert v.parts == {"h_v_tolerance": "FAIL: the vertical tolerance cannot be judged: "
                                        "vertical = none adjusts no heights"}
    assert v.reasons == (Reason("h_v_tolerance", (
        "the vertical tolerance cannot be judged: vertical = none adjusts no heights, so no "
        "point has a dV; set vertical = shift or plane, or leave v_tolerance blank")),)
    h_only = job_verdict(r, {"h_tolerance": 0.05})
    assert h_only.parts == {"h_v_tolerance": "PASS: 0 point(s) with dH > 0.05"}
    assert h_only.reasons == ()


def test_a_site_with_heights_adjusted_judges_its_vertical_tolerance(noisy_site):
    gnss, grid, noise_h, noise_v = noisy_site
    grid = grid.copy()
    grid[:, :2] += noise_h
    grid[:, 2] += noise_v
    v = job_verdict(calibrated(gnss, grid, vertical="shift"), {"v_tolerance": 0.05})
    assert v.parts == {"h_v_tolerance": "PASS: 0 point(s) with |dV| > 0.05"}
    assert v.reasons == ()
