"""engine.fit returns a complete result: units, check points and notes go into the call,
and the application layer's run_job changes nothing on it afterwards."""
import ast
import inspect

import numpy as np
import pytest

from coordfit import engine
from coordfit.excel_addin import jobs
from coordfit.excel_addin.settings import validated

FT = 0.3048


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
    # P7 was fitted without: its residual is a few mm, as the noise of the other points
    assert r.check.ds[0] < 0.02
    # moved() takes feet, as the table gives them
    np.testing.assert_allclose(r.moved(measured.coords[:1]), [reference.coords[0]], atol=0.02)
    assert r.rms < 0.01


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
    assert r.values["scale"] == pytest.approx(FT, rel=1e-4)  # feet against metres
    assert any("0.3048" in w or "ft" in w for w in r.warnings)
