"""Regression tests of what a new user met on the 12-point site job (measured in US survey
feet, reference in metres, two check points, a 5 cm blunder at CP07): stored parameters
without units, near-miss names, check points, CF_TRANSFORM's spill, and Lite's wheel."""
import json
import os

os.environ.setdefault("XLWINGS_ON_SERVER", "true")
os.environ.setdefault("XLWINGS_LICENSE_KEY", "noncommercial")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from click.testing import CliRunner  # noqa: E402
from parity_corpus import US_FT, site_job, write_job  # noqa: E402
from test_parity import workbook_ranges  # noqa: E402
from test_udfs import call, raised  # noqa: E402

from coordfit import engine  # noqa: E402
from coordfit.excel_addin.files.pointio import write_points_csv  # noqa: E402
from coordfit.excel_addin.files.workbook_io import read_input  # noqa: E402
from coordfit.excel_addin.frontends.cli import main  # noqa: E402
from coordfit.excel_addin.jobs import run_job  # noqa: E402


@pytest.fixture
def site(tmp_path):
    path = write_job(site_job(), tmp_path / "site.xlsx")
    book = read_input(path)
    result = run_job(book.measured, book.reference, book.settings,
                     measured_all=book.measured_all, reference_all=book.reference_all)
    return path, book, result, workbook_ranges(path)


def test_stored_parameters_carry_their_units_both_ways(site):
    """The 2.4 km case: a CF_FIT table of a feet/metres job applied to points in feet."""
    _, book, result, r = site
    m, ref, s = r["Measured[#All]"], r["Reference[#All]"], r["cf_settings"]
    table = call("cf_fit", m, ref, "", "", s)
    rows = {row[0]: row for row in table}
    assert rows["measured_units"][1] == "usft" and rows["reference_units"][1] == "m"
    assert rows["tx"][3] == rows["ty"][3] == rows["tz"][3] == "m"  # no blank unit
    feet = book.measured_all
    moved = call("cf_transform_params", m, table, False)
    got = np.array([row[1:] for row in moved[1:]], dtype=float)
    np.testing.assert_allclose(got, result.moved(feet.coords), rtol=0, atol=1e-8)
    np.testing.assert_allclose(got[:, :2], book.reference_all.coords[:, :2], atol=0.1)
    # without the conversion the points land about 2.4 km away: what the table used to do
    raw = result.transform.apply(feet.coords)
    assert np.linalg.norm(raw - got, axis=1).min() > 2000.0
    back = call("cf_transform_params", moved, table, True)
    np.testing.assert_allclose(np.array([row[1:] for row in back[1:]], dtype=float),
                               feet.coords, rtol=0, atol=1e-7)  # feet again
    # a table without its units rows cannot say what its points are in
    no_units = [row for row in table if not row[0].endswith("_units")]
    assert raised("cf_transform_params", m, no_units, False) == (
        "coordfit error: params_table range: the parameter table does not state its units "
        "(rows measured_units and reference_units), so the unit of the points it transforms "
        "cannot be known: select the whole table CF_FIT returns (its spill range, e.g. A20#)")


def test_apply_converts_with_the_files_units_both_ways(site, tmp_path):
    path, book, result, _ = site
    r = CliRunner().invoke(main, ["fit", str(path), str(path), "--json"])
    assert r.exit_code == 0, r.stderr
    params = tmp_path / "fit.json"
    params.write_text(r.stdout)
    assert json.loads(r.stdout)["units"] == {"measured": "usft", "reference": "m",
                                             "results": "m"}
    feet = book.measured_all
    write_points_csv(tmp_path / "feet.csv", feet.names, feet.coords, decimals=9, force=False)
    r = CliRunner().invoke(main, ["apply", str(tmp_path / "feet.csv"), "--params", str(params),
                                  "--json"])
    applied = json.loads(r.stdout)["applied"]
    got = np.array([[p["x"], p["y"], p["z"]] for p in applied])
    np.testing.assert_allclose(got, result.moved(feet.coords), rtol=0, atol=1e-6)
    write_points_csv(tmp_path / "metres.csv", feet.names, got, decimals=9, force=False)
    r = CliRunner().invoke(main, ["apply", str(tmp_path / "metres.csv"), "--params",
                                  str(params), "--inverse", "--json"])
    back = np.array([[p["x"], p["y"], p["z"]] for p in json.loads(r.stdout)["applied"]])
    np.testing.assert_allclose(back, feet.coords, rtol=0, atol=1e-5)
    assert np.abs(back - got / US_FT).max() > 1.0  # the inverse is not a unit conversion


def lowered_cp07(job):
    """The site job with the measured CP07 typed as cp07."""
    for row in job.measured[1:]:
        if row[0] == "CP07":
            row[0] = "cp07"
    return job


def test_a_near_miss_name_is_never_silent(tmp_path):
    path = write_job(lowered_cp07(site_job()), tmp_path / "site.xlsx")
    book = read_input(path)
    quiet = run_job(book.measured, book.reference, book.settings,
                    measured_all=book.measured_all, reference_all=book.reference_all)
    assert quiet.n_common == 9 and not quiet.outliers.any()  # the blunder left out
    assert quiet.warnings == [
        "measured / reference names that differ only in case, spaces, Unicode form or "
        "invisible characters are not paired: 'cp07' / 'CP07'; set ignore_case to TRUE to "
        "pair them, or correct the names"]
    r = workbook_ranges(path)
    table = call("cf_fit", r["Measured[#All]"], r["Reference[#All]"], "", "", r["cf_settings"])
    assert ["warning", quiet.warnings[0], "", ""] in table
    cli = CliRunner().invoke(main, ["fit", str(path), str(path)])
    assert f"coordfit: warning: {quiet.warnings[0]}\n" in cli.stderr
    # with ignore_case the point is paired, and the 5 cm blunder is found
    book.settings["ignore_case"] = True
    paired = run_job(book.measured, book.reference, book.settings,
                     measured_all=book.measured_all, reference_all=book.reference_all)
    assert paired.n_common == 10 and paired.warnings == []
    assert paired.suspect == "CP07" and paired.max_ds[1] == "CP07"


@pytest.mark.parametrize("measured, reference, expected", [
    (["P\u200b1", "P2"], ["P1", "p2 "], "'P\\u200b1' / 'P1', 'P2' / 'p2 '"),
    (["Pe\u0301", "Q"], ["p\u00e9", "R"], repr("Pe\u0301") + " / " + repr("p\u00e9")),  # NFD/NFC
])
def test_near_misses_by_invisible_characters_and_unicode_form(measured, reference, expected):
    a = engine.PointSet.from_array(np.eye(3)[:len(measured)], names=measured)
    b = engine.PointSet.from_array(np.eye(3)[:len(reference)], names=reference)
    with pytest.raises(engine.MatchError) as err:
        engine.find_pairs(a, b, "name")
    assert f"are not paired: {expected}; set ignore_case to TRUE" in str(err.value)
    assert err.value.hint == (("ignore_case", True),)
    assert len(engine.find_pairs(a, b, "name", ignore_case=True)) == len(expected.split(", "))


def test_no_common_names_error_names_the_near_misses():
    a = engine.PointSet.from_array(np.eye(3) * 10, names=["p1", "P07", "x"])
    b = engine.PointSet.from_array(np.eye(3) * 10, names=["P1", "P7", "y"])
    with pytest.raises(engine.MatchError) as err:
        engine.fit(a, b, model="translation")
    assert str(err.value) == (
        "no point name appears in both the source and the target; measured / reference names "
        "that differ only in case, spaces, Unicode form or invisible characters are not "
        "paired: 'p1' / 'P1'; set ignore_case to TRUE to pair them, or correct the names; "
        "measured / reference names that differ only by leading zeros are not paired: "
        "'P07' / 'P7'; correct the names (ignore_case does not pair them)")
    from coordfit.excel_addin.jobs import describe

    assert describe(err.value, "cli").endswith("(--ignore-case)")
    assert describe(err.value, "workbook").endswith("(Settings: ignore_case = TRUE)")


def test_check_points_in_cf_residuals_text_and_json(site):
    path, _, result, r = site
    rows = call("cf_residuals", r["Measured[#All]"], r["Reference[#All]"], "", r["cf_settings"])
    check = [row for row in rows if row[-1] == "check"]
    assert [row[:2] for row in check] == [["P4", "P4"], ["P10", "P10"]]
    np.testing.assert_allclose([row[5] for row in check], result.check.ds, rtol=1e-15)
    cli = CliRunner().invoke(main, ["fit", str(path), str(path), "--json"])
    data = json.loads(cli.stdout)
    assert [c["target"] for c in data["check_points"]] == ["P4", "P10"]
    assert data["unmatched_target"] == [] and data["unmatched_source"] == []
    assert data["check_rms"] == pytest.approx(result.check.rms, rel=1e-15)
    text = CliRunner().invoke(main, ["fit", str(path), str(path)]).stdout
    assert f"check points (not in the fit): 2, RMS dS {result.check.rms:.4f}" in text
    assert "unmatched reference points" not in text


def test_cf_transform_spill_feeds_cf_transform_params(site):
    _, book, result, r = site
    m, ref, s = r["Measured[#All]"], r["Reference[#All]"], r["cf_settings"]
    spill = call("cf_transform", m, m, ref, "", s, True)
    assert spill[0] == ["Name", "X", "Y", "Z", "sX", "sY", "sZ", "Ellipse a", "Ellipse b",
                        "Azimuth a (deg)"]
    table = call("cf_fit", m, ref, "", "", s)
    back = call("cf_transform_params", spill, table, True)
    assert [row[0] for row in back[1:]] == list(book.measured_all.names)
    np.testing.assert_allclose(np.array([row[1:] for row in back[1:]], dtype=float),
                               book.measured_all.coords, rtol=0, atol=1e-7)


@pytest.mark.parametrize("wheel, message", [
    ("https://example.org/numpy-2.0.0-cp311-cp311-manylinux_2_17_x86_64.whl",
     "is the wheel of 'numpy', not of coordfit"),
    ("https://example.org/coordfit-9.9.9-py3-none-any.whl",
     "'coordfit-9.9.9-py3-none-any.whl' is coordfit 9.9.9, but this is coordfit"),
    ("dist/coordfit-{v}-py3-none-any.whl", "is not a URL: xlwings Lite installs wheels from "
                                          "the web (micropip), not from this computer's files"),
    ("https://example.org/coordfit-{v}-cp311-cp311-win_amd64.whl",
     "is built for cp311-win_amd64: xlwings Lite runs pure-Python wheels only"),
    ("https://example.org/coordfit.whl", "'coordfit.whl' is not a wheel's file name"),
])
def test_lite_refuses_a_wheel_that_is_not_this_versions_coordfit(wheel, message, tmp_path):
    wheel = wheel.format(v=engine.__version__)
    r = CliRunner().invoke(main, ["lite", "--outdir", str(tmp_path / "out"), "--wheel", wheel])
    assert r.exit_code == 2 and message in r.stderr, r.stderr
    assert not (tmp_path / "out").exists()
    ok = f"https://example.org/dist/coordfit-{engine.__version__}-py3-none-any.whl"
    assert CliRunner().invoke(main, ["lite", "--wheel", ok]).exit_code == 0


def test_readme_worked_example_is_the_reports(tmp_path):
    """README's Excel example: each value it states, from the functions typed as shown,
    equals the report's (and is printed to the decimals shown)."""
    import re

    from coordfit.excel_addin.files.safe_write import save_workbook
    from coordfit.excel_addin.files.template import build_template
    from coordfit.excel_addin.reports import make_report

    from helpers import ROOT

    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    block = readme.split("give exactly the report's numbers")[1].split("```text\n")[1]
    stated = [line.split() for line in block.split("```")[0].splitlines()]
    save_workbook(build_template(example=True), tmp_path / "example.xlsx")
    _, result, _ = make_report(tmp_path / "example.xlsx", tmp_path / "report.xlsx")
    r = workbook_ranges(tmp_path / "example.xlsx")
    m, ref, s = r["Measured[#All]"], r["Reference[#All]"], r["cf_settings"]
    fit = {row[0]: row for row in call("cf_fit", m, ref, "", "", s)}
    residuals = {row[1]: row for row in call("cf_residuals", m, ref, "", s)}
    moved = call("cf_transform", [["Name", "X", "Y", "Z"], ["n1", 1000, -2000, -1150]], m, ref,
                 "", s)
    got = {("CF_FIT", k): (fit[k][1], result.values.get(k, getattr(result, k, None)))
           for k in ("tx", "kappa_deg", "rms", "n_common", "dof")}
    got[("CF_RESIDUALS", "m3", "dS")] = (residuals["m3"][5], result.ds[2])
    got[("CF_RESIDUALS", "m3", "verdict")] = (residuals["m3"][12], "ok")
    got[("CF_RMS",)] = (call("cf_rms", m, ref, "", s)[0][0], result.rms)
    got[("CF_TRANSFORM", "n1", "X")] = (moved[1][1], result.moved([[1000, -2000, -1150]])[0, 0])
    assert len(stated) == len(got) == 9
    for words in stated:
        key = next(k for k in got if list(k) == words[:len(k)])
        value, report = got[key]
        text = words[len(key)]
        if isinstance(report, str):
            assert value == report == text
        else:
            assert value == pytest.approx(report, rel=1e-12)
            decimals = len(text.partition(".")[2])
            assert f"{value:.{decimals}f}" == text, (key, value, text)
    assert re.search(r"=CF_FIT\(Measured\[#All\], Reference\[#All\], , , cf_settings\)", readme)
