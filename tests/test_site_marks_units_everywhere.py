"""Use marks and grid units where a site calibration's result goes: the verdict and the
suspect point of a point flagged in the vertical adjustment only, the tables written back
(template, import) keeping H and V, the JSON's n_common, the warnings' units of a grid in
feet, a .dc's grid unit against the job's, a .ggf named without a folder, the report's
settings without the geoid's folder, and a range the fit cache cannot key."""
import json

import numpy as np
import pytest
from test_bad_input_corpus import run_case
from test_ggf import ggf_bytes, quadratic
from test_site_feet import USFT, _florida
from test_trimble_dc import GEOID_FILE, METRE_POINTS, run

from coordfit.engine.points import PointSet
from coordfit.engine.site import fit_site
from coordfit.excel_addin.frontends import udf_core
from coordfit.excel_addin.verdicts import job_verdict

MARKS = ("Y", "H", "Y", "V", "Y", "Y", "H", "Y", "V")


def _noisy(blunder=0.0):
    """The US-feet job with 0.01 ft of noise, marked MARKS, its last point (V, vertical
    only) ``blunder`` ft high."""
    gnss, grid = _florida()
    rng = np.random.default_rng(4)
    coords = grid.coords + rng.normal(0.0, 0.01, grid.coords.shape)
    coords[8, 2] += blunder
    return gnss, PointSet(names=grid.names, coords=coords, uses=MARKS)


def test_a_point_flagged_in_the_vertical_adjustment_only_is_the_verdicts_and_the_suspect():
    gnss, grid = _noisy(blunder=0.5)
    r = fit_site(gnss, grid, crs="EPSG:6319", projection="EPSG:2236", units=USFT)
    assert r.vertical_fit.outliers[8] and r.outliers.tolist() == [False] * 8 + [True]
    assert not r.horizontal_outliers.any() and len(r.horizontal_outliers) == 9
    assert r.suspect == "FL9"
    reasons = job_verdict(r, {}).reasons
    assert [x.points for x in reasons if x.kind == "outlier"] == [("FL9",)]
    detail = next(x.detail for x in reasons if x.kind == "outlier")
    v = r.vertical_fit
    assert detail == (f"1 used point(s) flagged by data snooping: FL9 (vertical point test "
                      f"{v.point_statistic[8]:.4g} > {v.point_test_critical[8]:.4g})")
    data = json.loads(json.dumps(r.to_dict()))
    assert data["n_common"] == 9 and len(data["residuals"]) == 9
    assert data["data_snooping"]["suspect"] == "FL9"


def test_the_warnings_of_a_grid_in_feet_say_its_unit():
    gnss, grid = _noisy()
    r = fit_site(gnss, grid, crs="EPSG:6319", projection="EPSG:2236", units=USFT,
                 v_tolerance=1e-6)
    warning = next(w for w in r.warnings if w.startswith("with 7 points the vertical test"))
    k = int(np.nanargmax(r.vertical_fit.mdb))
    assert f"under {r.vertical_fit.mdb[k]:.3f} usft at {grid.names[k]}" in warning
    assert "the vertical tolerance 1e-06 usft" in warning


def test_point_files_made_tables_keep_their_h_and_v_marks(tmp_path):
    from coordfit.excel_addin.files.pointio import point_file_rows

    lines = ["Name,E,N,Elev,Use", "a,1,2,3,Y", "b,4,5,6,H", "c,7,8,9,V", "d,1,1,1,N"]
    (tmp_path / "g.csv").write_text("\n".join(lines) + "\n")
    rows = point_file_rows(tmp_path / "g.csv")
    assert [r[4] for r in rows[1:]] == ["Y", "H", "V", "N"]


def test_import_keeps_the_h_and_v_marks_of_the_workbook(tmp_path):
    from openpyxl import load_workbook

    from coordfit.excel_addin.files.safe_write import save_workbook
    from coordfit.excel_addin.files.template import build_template

    rows = [["Name", "X", "Y", "Z", "Use"], ["a", 1.0, 2.0, 3.0, "Y"],
            ["b", 4.0, 5.0, 6.0, "H"], ["c", 7.0, 8.0, 9.0, "V"], ["d", 1.0, 1.0, 1.0, "N"]]
    save_workbook(build_template(measured=rows, reference=rows), tmp_path / "job.xlsx")
    moved = "Name,X,Y,Z\n" + "".join(f"{r[0]},{r[1] + 1},{r[2]},{r[3]}\n" for r in rows[1:])
    code, _, err = run_case(tmp_path, {"m.csv": moved},
                            ["import", "{d}/job.xlsx", "--measured", "{d}/m.csv"],
                            inputs=["m.csv", "job.xlsx"])
    assert code == 0, err
    assert ("kept the Use marks of 3 point(s) from the workbook: b (H), c (V), d (N)"
            in err), err
    ws = load_workbook(tmp_path / "job_imported.xlsx")["Measured"]
    assert [ws.cell(row=k, column=5).value for k in range(2, 6)] == ["Y", "H", "V", "N"]


def test_a_calibration_files_grid_unit_must_be_the_jobs(tmp_path):
    from coordfit.engine.site.trimble_export import calibration_text

    gnss, grid = _florida()
    r = fit_site(gnss, grid, crs="EPSG:6319", projection="EPSG:2236", units=USFT)
    text = calibration_text(json.loads(json.dumps(r.to_dict())))
    args = ["fit", "{d}/fl.dc", "--model", "site", "--measured-crs", "EPSG:6319",
            "--projection", "local"]
    code, _, err = run_case(tmp_path, {"fl.dc": text}, args)
    assert code == 2
    assert err == ("coordfit: error: fl.dc: the file's grid is in usft (its header's distance "
                   "unit), but the job's grid unit is m: set reference_units = usft "
                   "(--reference-units usft)\n")
    code, out, err = run_case(tmp_path, {}, args + ["--reference-units", "usft", "--json"],
                              inputs=["fl.dc"])
    assert code == 0, err
    assert json.loads(out)["horizontal"]["scale"] == pytest.approx(1.0, abs=1e-3)


def test_a_ggf_named_without_a_folder_is_found_for_a_dc(tmp_path, proj_search):
    (tmp_path / "grids").mkdir()
    (tmp_path / "grids" / "geoid.ggf").write_bytes(ggf_bytes(quadratic))
    _, by_path = run(tmp_path, GEOID_FILE, METRE_POINTS, "--geoid",
                     str(tmp_path / "grids" / "geoid.ggf"))
    proj_search(tmp_path / "grids")
    _, by_name = run(tmp_path, GEOID_FILE, METRE_POINTS, "--geoid", "geoid.ggf")
    np.testing.assert_array_equal(by_name, by_path)


def test_the_reports_settings_name_the_geoid_without_its_folder(tmp_path):
    from openpyxl import load_workbook
    from test_site_calibration import write_gtx

    from helpers import EXAMPLES

    (tmp_path / "grids").mkdir()
    write_gtx(tmp_path / "grids" / "g.gtx")
    files = {"gnss.csv": (EXAMPLES / "site_gnss.csv").read_text(),
             "grid.csv": (EXAMPLES / "site_grid.csv").read_text()}
    code, _, err = run_case(tmp_path, files, [
        "report", "{d}/gnss.csv", "{d}/grid.csv", "--model", "site", "--measured-crs",
        "EPSG:4937", "--projection", "EPSG:25832", "--geoid", "{d}/grids/g.gtx", "--output",
        "{d}/r.xlsx"])
    assert code == 0, err
    cells = [c for row in load_workbook(tmp_path / "r.xlsx")["Summary"].iter_rows(
        values_only=True) for c in row if isinstance(c, str)]
    assert not [c for c in cells if str(tmp_path) in c]
    rows = {r[0]: r[1] for r in load_workbook(tmp_path / "r.xlsx")["Summary"].iter_rows(
        values_only=True) if r[0]}
    assert rows["geoid"] == "g.gtx" and rows["Geoid"] == "g.gtx"


class Unpicklable:
    """A cell value pickle refuses (as some objects of a COM or Office.js bridge)."""

    def __reduce__(self):
        raise TypeError("cannot pickle")

    def __repr__(self):
        return "Unpicklable()"


def test_a_range_the_cache_cannot_key_is_fitted_every_time(monkeypatch):
    M = [["Name", "X", "Y", "Z", "Note"]] + [[f"p{k}", float(k), float(k * k % 7),
                                              float(k % 3), None] for k in range(1, 9)]
    R = [r[:4] for r in M]
    R = [R[0]] + [[r[0], r[1] + 1.0, r[2], r[3]] for r in R[1:]]
    count = {"fits": 0}
    real = udf_core._fit_of

    def counted(*args):
        count["fits"] += 1
        return real(*args)

    monkeypatch.setattr(udf_core, "_fit_of", counted)
    udf_core._cached_fit.cache_clear()
    assert udf_core.range_digest([[Unpicklable()]]) is None
    odd = [list(r) for r in M]
    odd[3][4] = Unpicklable()  # a cell of a column the reader passes over
    assert udf_core.rms(odd, R) == udf_core.rms(odd, R) == udf_core.rms(M, R)
    udf_core.rms(M, R)
    assert count["fits"] == 3  # the odd range fitted each time, not kept; the plain one kept
    udf_core._cached_fit.cache_clear()
