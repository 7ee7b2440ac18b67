"""One verdict per job: the command line, the report's Summary, the batch summary (xlsx
and csv) and CF_FIT all show :func:`coordfit.excel_addin.verdicts.job_verdict` of the one result,
so a job failing any tolerance or limit fails everywhere."""
import csv
import json
import os
from pathlib import Path

os.environ.setdefault("XLWINGS_ON_SERVER", "true")
os.environ.setdefault("XLWINGS_LICENSE_KEY", "noncommercial")

import numpy as np  # noqa: E402
import openpyxl  # noqa: E402
import pytest  # noqa: E402
from click.testing import CliRunner  # noqa: E402
from test_udfs import call  # noqa: E402

from coordfit import engine  # noqa: E402
from coordfit.excel_addin.frontends.cli import main  # noqa: E402
from coordfit.excel_addin.verdicts import job_verdict  # noqa: E402

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
GNSS, GRID = EXAMPLES / "site_gnss.csv", EXAMPLES / "site_grid.csv"
SITE_OPTIONS = ["--model", "site", "--measured-crs", "EPSG:4937", "--projection", "EPSG:25832",
                "--tolerance", "0.02", "--max-scale-ppm", "30", "--max-slope-ppm", "5",
                "--v-tolerance", "0.005"]
SITE_SETTINGS = [["model", "site"], ["measured_crs", "EPSG:4937"],
                 ["projection", "EPSG:25832"], ["tolerance", 0.02], ["max_scale_ppm", 30],
                 ["max_slope_ppm", 5], ["v_tolerance", 0.005]]
# the example's dS passes 0.02 m (max 0.0119 at GCP1), its scale (35.6 ppm), its slope
# (12.3 ppm) and two |dZ| (GCP1 0.0116, GCP4 0.0060) do not pass their limits
SITE_FAILED = ("h_v_tolerance", "scale_limit", "slope_limit")


def csv_range(path: Path) -> list:
    """A point file's rows as an Excel range gives them (numbers as numbers)."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    return [rows[0]] + [[r[0], *map(float, r[1:])] for r in rows[1:]]


def summary_cells(path: Path) -> dict:
    """Column A -> column B of a report's Summary sheet."""
    ws = openpyxl.load_workbook(path, read_only=True)["Summary"]
    return {row[0]: row[1] for row in ws.iter_rows(values_only=True, max_col=2) if row}


def test_site_job_fails_on_the_command_line_with_the_parts_that_fail(tmp_path):
    out = CliRunner().invoke(main, ["fit", str(GNSS), str(GRID), *SITE_OPTIONS, "--json"])
    assert out.exit_code == 0, out.output
    tolerances = json.loads(out.stdout)["tolerances"]
    assert tolerances["tolerance"] == "PASS: max dS 0.0119 <= tolerance 0.02"
    assert tolerances["h_v_tolerance"] == "FAIL: 2 point(s) with |dV| > 0.005"
    assert tolerances["scale_limit"] == "FAIL: 35.61 > 30"
    assert tolerances["slope_limit"] == "FAIL: 12.28 > 5"
    assert tolerances["verdict"] == "FAIL (h_v_tolerance: GCP1, GCP4; scale_limit; slope_limit)"
    verdict = json.loads(out.stdout)["verdict"]
    assert verdict["result"] == "FAIL"
    assert [(r["kind"], r["points"]) for r in verdict["reasons"]] == [
        ("h_v_tolerance", ["GCP1", "GCP4"]), ("scale_limit", []), ("slope_limit", [])]
    assert verdict["reasons"][0]["detail"] == (
        "2 used point(s) above the H / V tolerance (|dV| 0.005): GCP1 (dV 0.0116), "
        "GCP4 (dV 0.0060)")
    text = CliRunner().invoke(main, ["fit", str(GNSS), str(GRID), *SITE_OPTIONS]).stdout
    lines = text.splitlines()
    assert "verdict: FAIL (h_v_tolerance: GCP1, GCP4; scale_limit; slope_limit)" in lines
    assert "  scale_limit: scale limit: 35.61 > 30" in lines


def test_site_job_fails_in_the_batch_summary_and_the_report(tmp_path):
    out = CliRunner().invoke(main, ["batch", "-o", str(tmp_path / "out"), f"{GNSS},{GRID}",
                                    *SITE_OPTIONS, "--jobs", "1"])
    assert out.exit_code == 0, out.output
    assert (f"  {GNSS},{GRID}: FAIL (h_v_tolerance: GCP1, GCP4; scale_limit; slope_limit)"
            in out.stdout.splitlines())
    with open(tmp_path / "out" / "summary.csv", newline="") as f:
        (row,) = list(csv.DictReader(f))
    assert row["verdict"] == "FAIL"
    ws = openpyxl.load_workbook(tmp_path / "out" / "summary.xlsx", read_only=True)["Summary"]
    header, first = list(ws.iter_rows(values_only=True, max_row=2))
    assert first[header.index("verdict")] == "FAIL"
    cells = summary_cells(Path(row["report"]))
    assert cells["Result"] == "PASS: max dS 0.0119 <= tolerance 0.02"  # the dS part alone
    assert cells["H / V result"] == "FAIL: 2 point(s) with |dV| > 0.005"
    assert cells["Verdict"] == "FAIL"
    assert cells["Reason: h_v_tolerance"].startswith("2 used point(s) above the H / V tolerance")
    assert row["reason"] == "h_v_tolerance: GCP1, GCP4; scale_limit; slope_limit"


def test_site_job_fails_in_cf_fit():
    table = call("cf_fit", csv_range(GNSS), csv_range(GRID), "", "", SITE_SETTINGS)
    rows = {row[0]: row[1] for row in table}
    assert rows["verdict"] == "FAIL"
    assert rows["tolerance"] == "PASS: max dS 0.0119 <= tolerance 0.02"
    assert rows["h_v_tolerance"] == "FAIL: 2 point(s) with |dV| > 0.005"
    assert (rows["scale_limit"], rows["slope_limit"]) == ("FAIL: 35.61 > 30", "FAIL: 12.28 > 5")


# a rigid job whose dS passes 5 cm and whose height at c (2 cm off) fails 1 cm
CUBE = [[0, 0, 0], [100, 0, 0], [0, 100, 0], [0, 0, 100], [100, 100, 0], [100, 0, 100]]
MEASURED = [["Name", "X", "Y", "Z"]] + [[f"p{i}", *xyz] for i, xyz in enumerate(CUBE)]
REFERENCE = [["Name", "X", "Y", "Z"]] + [
    [f"p{i}", x + 500000.0, y + 5400000.0, z + 100.0 + (0.02 if i == 2 else 0.0)]
    for i, (x, y, z) in enumerate(CUBE)]


def test_rigid_job_failing_its_vertical_tolerance_fails_everywhere(tmp_path):
    m, r = tmp_path / "m.csv", tmp_path / "r.csv"
    for path, rows in ((m, MEASURED), (r, REFERENCE)):
        path.write_text("\n".join(",".join(map(str, row)) for row in rows) + "\n")
    options = ["--model", "rigid", "--tolerance", "0.05", "--v-tolerance", "0.01"]
    out = CliRunner().invoke(main, ["fit", str(m), str(r), *options, "--json"])
    data = json.loads(out.stdout)
    # the fit spreads c's 2 cm: dZ 0.0115 there, below 0.005 elsewhere; max dS 0.0117
    dz = [row["dz"] for row in data["residuals"]]
    assert dz[2] == pytest.approx(0.01146, abs=1e-5) and max(np.abs(dz[:2] + dz[3:])) < 0.005
    # p2's 2 cm also stand out in data snooping: an outlier beside the tolerance
    assert data["tolerances"] == {"tolerance": "PASS: max dS 0.0117 <= tolerance 0.05",
                                  "h_v_tolerance": "FAIL: 1 point(s) with |dZ| > 0.01",
                                  "verdict": "FAIL (outlier: p2; h_v_tolerance: p2)"}
    batch = CliRunner().invoke(main, ["batch", "-o", str(tmp_path / "out"), f"{m},{r}",
                                      *options, "--jobs", "1"])
    with open(tmp_path / "out" / "summary.csv", newline="") as f:
        (row,) = list(csv.DictReader(f))
    assert batch.exit_code == 0 and row["verdict"] == "FAIL"
    assert summary_cells(Path(row["report"]))["Verdict"] == "FAIL"
    assert row["reason"] == "outlier: p2; h_v_tolerance: p2"
    table = call("cf_fit", MEASURED, REFERENCE, "rigid", "",
                 [["tolerance", 0.05], ["v_tolerance", 0.01]])
    assert {row[0]: row[1] for row in table}["verdict"] == "FAIL"


def test_check_points_count_in_the_vertical_verdict_when_asked():
    """check_in_verdict judges the check points in every part, H / V included: the check
    point's 3 cm height error fails 1 cm only when it is asked for."""
    a = engine.PointSet.from_array(np.array(CUBE, float), [f"p{i}" for i in range(6)])
    b = engine.PointSet.from_array(a.coords + 10.0, a.names)
    q = engine.PointSet.from_array(np.vstack([a.coords, [[50, 50, 50]]]), [*a.names, "q"])
    r = engine.PointSet.from_array(np.vstack([b.coords, [[60, 60, 60.03]]]), [*b.names, "q"])
    result = engine.fit(a, b, model="rigid", every=(q, r))
    assert len(result.check) == 1
    settings = {"tolerance": 0.05, "v_tolerance": 0.01}
    assert job_verdict(result, settings).overall == "PASS"
    both = job_verdict(result, {**settings, "check_in_verdict": True})
    assert both.parts["h_v_tolerance"] == ("FAIL: 1 point(s) with |dZ| > 0.01 "
                                           "(check points included)")
    assert both.overall == "FAIL" and both.failed == ("h_v_tolerance",)


def test_nothing_set_passes_on_the_statistical_tests_alone():
    a = engine.PointSet.from_array(np.array(CUBE, float), [f"p{i}" for i in range(6)])
    verdict = job_verdict(engine.fit(a, a, model="rigid"), {})
    assert (verdict.parts, verdict.overall, verdict.reasons) == ({}, "PASS", ())
    assert verdict.text == ("PASS (the verdict rests on the statistical tests alone: no "
                            "tolerance or limit is set)")


# millimetre scatter that no test rejects
SCATTER = [[0.002, -0.001, 0.001], [-0.001, 0.002, 0.0], [0.0, -0.002, 0.002],
           [0.001, 0.0, -0.002], [-0.002, 0.001, 0.0], [0.0, 0.0, -0.001]]


@pytest.mark.parametrize("tol, word", [(0.001, "FAIL"), (1.0, "PASS")])
def test_the_ds_tolerance_decides_when_no_test_rejects(tol, word):
    a = engine.PointSet.from_array(np.array(CUBE, float), [f"p{i}" for i in range(6)])
    b = engine.PointSet.from_array(a.coords + np.array(SCATTER), a.names)
    result = engine.fit(a, b, model="rigid")
    assert not result.outliers.any()
    verdict = job_verdict(result, {"tolerance": tol})
    assert verdict.overall == word and list(verdict.parts) == ["tolerance"]
    assert [r.kind for r in verdict.reasons] == (["tolerance"] if word == "FAIL" else [])


def test_a_flagged_point_fails_the_verdict_whatever_the_tolerance():
    a = engine.PointSet.from_array(np.array(CUBE, float), [f"p{i}" for i in range(6)])
    blunder = np.array([[0, 0, 0.05]] + [[0, 0, 0]] * 5)
    b = engine.PointSet.from_array(a.coords + np.array(SCATTER) + blunder, a.names)
    result = engine.fit(a, b, model="rigid")
    assert result.outliers.tolist() == [True] + [False] * 5
    verdict = job_verdict(result, {"tolerance": 1.0})
    assert verdict.parts == {"tolerance": f"PASS: max dS {result.ds.max():.4f} <= tolerance 1"}
    (reason,) = verdict.reasons
    k = 0
    assert (reason.kind, reason.points) == ("outlier", ("p0",))
    assert reason.detail == (
        f"1 used point(s) flagged by data snooping: p0 (point test "
        f"{result.point_statistic[k]:.4g} > {result.point_test_critical[k]:.4g})")
    assert result.point_statistic[k] > result.point_test_critical[k]
    assert verdict.text == "FAIL (outlier: p0)"
