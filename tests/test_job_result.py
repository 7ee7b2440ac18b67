"""engine.fit returns a complete result: units, check points and notes go into the call,
and the application layer's run_job changes nothing on it afterwards."""
import ast
import inspect

import numpy as np
import pytest

from coordfit import engine
from coordfit.excel_addin import jobs
from coordfit.excel_addin.settings import validated

FT = 0.3048  # the international foot, exactly; the US survey foot is 1200/3937 m
US_FT = 1200.0 / 3937.0


def umeyama(P, Q, with_scale=False):
    """Least-squares Q ~ s R P + t by numpy's SVD (Umeyama 1991), written here
    independently of the engine: (s, R, t)."""
    pm, qm = P.mean(axis=0), Q.mean(axis=0)
    pc, qc = P - pm, Q - qm
    U, S, Vt = np.linalg.svd(pc.T @ qc)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])  # no reflection
    R = Vt.T @ D @ U.T
    s = float(np.sum(S * np.diag(D)) / np.sum(pc ** 2)) if with_scale else 1.0
    return s, R, qm - s * R @ pm


def site(n=8, seed=3):
    """Reference points in metres, and the same points measured in feet in a local frame."""
    rng = np.random.default_rng(seed)
    ref = rng.uniform(-200.0, 200.0, (n, 3)) + [500_000.0, 4_000_000.0, 100.0]
    T = engine.SimilarityTransform.from_helmert(12.0, -8.0, 3.0, 20.0, -15.0, 3600.0, 0.0)
    local = T.inverse().apply(ref) / FT + rng.normal(0.0, 0.002, (n, 3))
    names = [f"P{k}" for k in range(n)]
    return (engine.PointSet.from_array(local, names=names),
            engine.PointSet.from_array(ref, names=names))


def test_units_check_points_and_notes_are_in_the_engine_result():
    measured, reference = site()
    used = measured.subset(range(7))  # P7 is a check point
    units = {"measured": "ft", "reference": "m", "results": "m"}
    r = engine.fit(used, reference, model="rigid", units=units, every=(measured, reference),
                   notes=("row 12 not read: a Total row",))
    assert r.units == units
    assert r.notes[0] == "measured coordinates converted from ft to m (x 0.3048) before the fit"
    assert r.notes[1] == "row 12 not read: a Total row"
    assert r.check.target_names == ("P7",)
    # the check point's residual is that of the fitted transform applied to P7 in metres
    expected = reference.coords[7] - r.transform.apply(measured.coords[7] * FT)
    np.testing.assert_allclose(r.check.residuals[0], expected, rtol=0, atol=1e-9)
    # the same rigid fit solved here on P0..P6 converted with exactly 0.3048 m per foot.
    # The points lie 200 m from their centroid, where the 2 ppm between the foot and the
    # US survey foot is 0.4 mm: the usft reading moves P0 by 0.3 mm, P7's dS by 0.2 mm and
    # the RMS by 0.05 mm, while 5e-9 m is rounding at these 4e6 m coordinates (ulp 1e-9 m)
    def solved(foot):
        _, R, t = umeyama(measured.coords[:7] * foot, reference.coords[:7])
        moved = (measured.coords * foot) @ R.T + t
        ds = np.linalg.norm(reference.coords - moved, axis=1)
        return moved, ds, float(np.sqrt(np.sum(ds[:7] ** 2) / 7))
    moved, ds, rms = solved(FT)
    wrong_moved, wrong_ds, wrong_rms = solved(US_FT)
    assert np.abs(wrong_moved[0] - moved[0]).max() > 2e-4  # what 5e-9 m tells apart
    assert abs(wrong_ds[7] - ds[7]) > 1e-4 and abs(wrong_rms - rms) > 4e-5
    # P7 was fitted without: its residual is about 1 mm, as the noise of the other points
    assert r.check.ds[0] == pytest.approx(ds[7], abs=5e-9)
    assert ds[7] == pytest.approx(0.0010829, abs=1e-7)
    # moved() takes feet, as the table gives them
    np.testing.assert_allclose(r.moved(measured.coords[:1]), moved[:1], rtol=0, atol=5e-9)
    np.testing.assert_allclose(r.moved(measured.coords[:1]), [reference.coords[0]], atol=0.002)
    assert r.rms == pytest.approx(rms, abs=5e-9)
    assert rms == pytest.approx(0.00075128, abs=1e-8)


def test_run_job_is_the_engine_call_and_patches_nothing():
    measured, reference = site()
    used = measured.subset(range(7))
    settings = validated({"model": "rigid", "measured_units": "ft", "reference_units": "m",
                          "units": "m"})
    via_job = jobs.run_job(used, reference, settings, measured_all=measured,
                           reference_all=reference)
    direct = engine.fit(used, reference, model="rigid",
                        units={"measured": "ft", "reference": "m", "results": "m"},
                        every=(measured, reference))
    assert via_job.to_dict() == direct.to_dict()
    # no attribute of the result is assigned in the application layer's job
    tree = ast.parse(inspect.getsource(jobs))
    assigned = [node for node in ast.walk(tree) if isinstance(node, (ast.Assign, ast.AugAssign))
                for target in getattr(node, "targets", [getattr(node, "target", None)])
                if isinstance(target, ast.Attribute)]
    assert assigned == []
    calls = [node.func.attr for node in ast.walk(tree) if isinstance(node, ast.Call)
             and isinstance(node.func, ast.Attribute) and isinstance(node.func.value, ast.Attribute)
             and node.func.value.attr in ("notes", "warnings")]
    assert calls == []


def test_a_fit_without_units_keeps_its_coordinates():
    measured, reference = site()
    r = engine.fit(measured, reference, model="similarity")
    assert r.units is None
    assert not any(n.startswith("measured coordinates converted") for n in r.notes)
    # feet against metres: the Umeyama scale solved here; 0.3048 to the noise (1e-7 here,
    # rel=1e-6), which the US survey foot's ratio 0.3048006 (2.1e-6 away) is not
    s, _, _ = umeyama(measured.coords, reference.coords, with_scale=True)
    assert r.values["scale"] == pytest.approx(s, rel=1e-12)
    assert r.values["scale"] == pytest.approx(FT, rel=1e-6)
    assert r.values["scale"] != pytest.approx(US_FT, rel=1e-6)
    assert r.warnings == [
        "the fitted scale 0.3048 is close to the ratio of ft to m: if the measured coordinates "
        "are in ft and the reference in m, give each table its unit, so that a rigid fit is "
        "possible and the scale shows only what the instrument or datum adds"]
