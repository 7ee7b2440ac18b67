"""Units are stated wherever they are known: a site job (degrees and metres measured,
the grid's metres reference) and a job with table units, in the JSON, the text, the
report's Summary and CF_FIT."""
from __future__ import annotations

import json

import openpyxl
import pytest
from test_bad_input_corpus import M_TEXT, R_TEXT, run_case

from coordfit.excel_addin.frontends import udf_core

from helpers import EXAMPLES

GNSS = (EXAMPLES / "site_gnss.csv").read_text()
GRID = (EXAMPLES / "site_grid.csv").read_text()
SITE = ["--model", "site", "--measured-crs", "EPSG:4937", "--projection", "EPSG:25832"]
JOBS = {
    "site": ({"g.csv": GNSS, "r.csv": GRID}, SITE, {"measured": "deg", "reference": "m",
                                                      "results": "m"}),
    "units-given": ({"g.csv": M_TEXT, "r.csv": R_TEXT},
                    ["--measured-units", "mm", "--reference-units", "mm"],
                    {"measured": "mm", "reference": "mm", "results": "mm"}),
}


@pytest.mark.parametrize("job", list(JOBS))
def test_every_units_value_is_filled_when_the_units_are_known(tmp_path, job):
    files, options, units = JOBS[job]
    code, out, err = run_case(tmp_path, files, ["fit", "{d}/g.csv", "{d}/r.csv", "--json",
                                                *options])
    assert code == 0, err
    d = json.loads(out)
    assert d["units"] == units
    assert all(v is not None for v in d["units"].values())
    text = run_case(tmp_path, files, ["fit", "{d}/g.csv", "{d}/r.csv", *options])[1]
    rows = {line.split()[0]: line.split() for line in text.splitlines() if line.split()}
    assert rows["tx"][-1] == rows["ty"][-1] == units["results"]
    if job == "site":
        assert rows["dh"][-1] == "m"
    code, _, err = run_case(tmp_path, files, ["report", "{d}/g.csv", "{d}/r.csv", "-o",
                                              "{d}/rep.xlsx", *options])
    assert code == 0, err
    ws = openpyxl.load_workbook(tmp_path / "rep.xlsx", read_only=True)["Summary"]
    cells = {r[0]: r[1:] for r in ws.iter_rows(values_only=True) if r and r[0]}
    assert cells["Units"][0] == units["results"]


def _cells(text, header):
    lines = text.strip().splitlines()
    return [header] + [[r.split(",")[0], *map(float, r.split(",")[1:4])] for r in lines[1:]]


def test_cf_fit_states_a_site_jobs_units():
    table = udf_core.fit_table(_cells(GNSS, ["Name", "Lat", "Lon", "h"]),
                               _cells(GRID, ["Name", "E", "N", "H"]),
                               settings=[["model", "site"], ["measured_crs", "EPSG:4937"]])
    rows = {r[0]: r for r in table}
    assert rows["measured_units"][1] == "deg" and rows["reference_units"][1] == "m"
    assert rows["tx"][3] == rows["dh"][3] == "m"
    # and CF_TRANSFORM_PARAMS applies the table, its units read as a calibration's
    pts = _cells(GNSS, ["Name", "Lat", "Lon", "h"])
    moved = udf_core.transform_with_params(pts, table)
    assert len(moved) == len(pts)


def test_the_us_survey_foot_is_1200_3937_metre_exactly():
    """The US survey foot (1200/3937 m) against the international foot (0.3048 m): two
    parts per million apart, 6 mm over 3 km, which a unit must not blur."""
    from fractions import Fraction

    from coordfit.engine.units import METRES, factor

    assert Fraction(METRES["usft"]).limit_denominator(10 ** 6) == Fraction(1200, 3937)
    assert METRES["usft"] == 1200.0 / 3937.0 and METRES["ft"] == 0.3048
    # 10,000 US survey feet are 3048.006096012192 m; international feet 3048 m
    assert 10_000 * factor("usft", "m") == pytest.approx(3048.006096012192, abs=1e-9)
    assert 10_000 * factor("ft", "m") == pytest.approx(3048.0, abs=1e-9)
    assert factor("usft", "ft") == pytest.approx(1.000002, abs=1e-9)
