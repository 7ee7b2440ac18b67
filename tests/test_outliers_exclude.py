"""``outliers = exclude``: the reported fit is the final round of data snooping, without
the flagged points, which become check points under it. Compared here with the same job
whose flagged points are simply not given to the fit."""
from __future__ import annotations

import json

import numpy as np
import pytest
from parity_corpus import measured_of, names, site
from test_bad_input_corpus import run_case

from coordfit import engine
from coordfit.engine.transform import SimilarityTransform
from coordfit.excel_addin.jobs import run_job
from coordfit.excel_addin.settings import validated
from coordfit.excel_addin.verdicts import job_verdict

T = SimilarityTransform.from_helmert(3.0, -2.0, 0.4, 0, 0, 120.0, 0.0)


def _blunder_job(n=9, seed=141, at=(3,), size=0.05, origin=None):
    ref, rng = site(n, seed) if origin is None else site(n, seed, origin=origin)
    local = measured_of(T, ref, rng, 0.002)
    for k in at:
        local[k] += [0.0, size * 0.8, size * 0.6]
    pts = names(n)
    return (engine.PointSet.from_array(local, pts, label="m"),
            engine.PointSet.from_array(ref, pts, label="r"))


def _without(ps, drop):
    keep = [k for k, name in enumerate(ps.names) if name not in drop]
    return ps.subset(keep)


@pytest.mark.parametrize("model, at", [("rigid", (3,)), ("similarity", (3,)),
                                       ("rigid", (1, 6))])
def test_exclude_is_the_fit_without_the_flagged_points(model, at):
    m, r = _blunder_job(at=at)
    settings = validated({"model": model, "outliers": "exclude"})
    flagged = run_job(m, r, validated({"model": model}))
    assert flagged.outliers.sum() == len(at)
    got = run_job(m, r, settings, measured_all=m, reference_all=r)
    drop = {m.names[k] for k in at}
    assert set(got.excluded) == drop
    plain = run_job(_without(m, drop), _without(r, drop), validated({"model": model}))
    np.testing.assert_allclose(got.transform.rotation, plain.transform.rotation, rtol=0,
                               atol=1e-12)
    np.testing.assert_allclose(got.transform.translation, plain.transform.translation,
                               rtol=0, atol=1e-12 * np.abs(plain.transform.translation).max())
    assert got.sigma0 == pytest.approx(plain.sigma0, rel=1e-12)
    assert got.n_common == len(m) - len(at) and got.dof == plain.dof
    # the flagged points are check points, with their residuals under that fit
    checks = dict(zip(got.check.target_names, got.check.residuals))
    for k in at:
        name = m.names[k]
        want = r.coords[k] - plain.transform.apply(m.coords[k][None])[0]
        np.testing.assert_allclose(checks[name], want, rtol=0, atol=1e-9)
    for name in drop:
        assert (f"point {name} was flagged by the tests and left out of the fit (outliers = "
                "exclude): it is reported as a check point") in got.warnings
    verdict = job_verdict(got, settings)
    assert verdict.overall == "PASS" and not verdict.reasons
    assert any("left out of the fit as outliers (outliers = exclude)" in n
               for n in verdict.notes)
    assert job_verdict(flagged, validated({"model": model})).overall == "FAIL"


def test_exclude_at_utm_with_distance_matching_keeps_the_excluded_pair():
    """Names that differ: the excluded pair (a known pair) is a check point by its pair,
    not by its name."""
    m, r = _blunder_job(origin=np.array([512_000.0, 5_402_000.0, 310.0]))
    m = engine.PointSet.from_array(m.coords, [f"q{k}" for k in range(len(m))], label="m")
    got = run_job(m, r, validated({"model": "rigid", "matching": "distance",
                                   "known": "q0=P1, q1=P2, q3=P4", "outliers": "exclude"}),
                  measured_all=m, reference_all=r)
    assert got.excluded == ("P4",)
    assert got.check.source_names == ("q3",) and got.check.target_names == ("P4",)
    assert got.check.ds[0] == pytest.approx(0.05, abs=0.01)


def test_nothing_flagged_leaves_the_fit_as_it_is():
    ref, rng = site(8, 161)
    m = engine.PointSet.from_array(measured_of(T, ref, rng, 0.002), names(8))
    r = engine.PointSet.from_array(ref, names(8))
    a = run_job(m, r, validated({"model": "rigid", "outliers": "exclude"}))
    b = run_job(m, r, validated({"model": "rigid"}))
    assert a.excluded == () and a.rms == b.rms


def _files(m, r):
    def text(ps):
        return "Name,X,Y,Z\n" + "".join(f"{n},{x!r},{y!r},{z!r}\n"
                                        for n, (x, y, z) in zip(ps.names, ps.coords.tolist()))
    return {"m.csv": text(m), "r.csv": text(r)}


def test_the_command_line_reports_the_excluded_points(tmp_path):
    files = _files(*_blunder_job())
    code, out, err = run_case(tmp_path, files, ["fit", "{d}/m.csv", "{d}/r.csv", "--model",
                                                "rigid", "--outliers", "exclude", "--json"])
    assert code == 0, err
    d = json.loads(out)
    assert d["excluded"] == ["P4"] and d["n_common"] == 8
    assert [c["target"] for c in d["check_points"]] == ["P4"]
    assert d["verdict"]["result"] == "PASS"
    assert "coordfit: warning: point P4 was flagged by the tests and left out" in err
    code, out, err = run_case(tmp_path, files, ["fit", "{d}/m.csv", "{d}/r.csv", "--model",
                                                "rigid", "--json"])
    assert json.loads(out)["verdict"]["reasons"][0]["kind"] == "outlier"


def test_an_unknown_outliers_mode_is_refused(tmp_path):
    code, _, err = run_case(tmp_path, _files(*_blunder_job()),
                            ["fit", "{d}/m.csv", "{d}/r.csv", "--outliers", "drop"])
    assert code == 2
    assert "'drop' is not one of 'flag', 'exclude'" in err or "drop" in err and "flag" in err
