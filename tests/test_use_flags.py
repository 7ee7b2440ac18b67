"""Use = N at its edges: every point a check point, the shared names all kept out in
one table or the other, and a check point that exists in one table only. Each runs the
command line on files (inputs hashed, no traceback) and the Excel functions on the same
cells, which must say the same."""
from __future__ import annotations

import json

import pytest
from test_bad_input_corpus import M_TEXT, R_TEXT, run_case

from coordfit.excel_addin.frontends import udf_core

from helpers import EXAMPLES

GNSS = (EXAMPLES / "site_gnss.csv").read_text()
GRID = (EXAMPLES / "site_grid.csv").read_text()


def with_use(text, flags, extra=()):
    """``text`` (a CSV with a header) with a Use column: ``flags`` per row (a string, or
    one letter for all), then the ``extra`` rows (each with its flag)."""
    lines = text.strip().splitlines()
    flags = flags * (len(lines) - 1) if len(flags) == 1 else flags
    body = [f"{line},{f}" for line, f in zip(lines[1:], flags)]
    return "\n".join([lines[0] + ",Use", *body, *extra]) + "\n"


def cells(text):
    rows = [line.split(",") for line in text.strip().splitlines()]
    return [rows[0]] + [[r[0], *map(float, r[1:4]), *r[4:]] for r in rows[1:]]


def function_error(measured, reference, settings=None):
    with pytest.raises(udf_core.ExcelFunctionError) as err:
        udf_core.fit_table(cells(measured), cells(reference), settings=settings)
    return str(err.value)


ALL_N = ("every point (8) is marked Use = N, a check point, so none is left to fit the "
         "transformation: mark the points to fit Use = Y")


@pytest.mark.parametrize("which", ["m.csv", "r.csv"])
def test_every_point_marked_n_says_so(tmp_path, which):
    files = {"m.csv": M_TEXT, "r.csv": R_TEXT}
    files[which] = with_use(files[which], "N")
    code, _, err = run_case(tmp_path, files, ["fit", "{d}/m.csv", "{d}/r.csv"])
    assert code == 2
    assert f"coordfit: error: {which}: {ALL_N}" in err
    assert "no point name appears in both" not in err
    label = "measured range" if which == "m.csv" else "reference range"
    assert function_error(files["m.csv"], files["r.csv"]) == f"coordfit error: {label}: {ALL_N}"


def test_shared_names_each_kept_out_in_one_table_say_so(tmp_path):
    files = {"m.csv": with_use(M_TEXT, "YYYYNNNN"), "r.csv": with_use(R_TEXT, "NNNNYYYY")}
    code, _, err = run_case(tmp_path, files, ["fit", "{d}/m.csv", "{d}/r.csv"])
    assert code == 2
    assert ("the points whose names appear in both tables (m1, m2, m3, m4, m5 and 3 more) are "
            "each marked Use = N in one of them, so no common point is left to fit the "
            "transformation: mark the points to fit Use = Y in both tables") in err


def test_a_site_job_with_every_point_marked_n_says_so(tmp_path):
    files = {"gnss.csv": with_use(GNSS, "N"), "grid.csv": GRID}
    code, _, err = run_case(tmp_path, files, ["fit", "{d}/gnss.csv", "{d}/grid.csv", "--model",
                                              "site", "--measured-crs", "EPSG:4937"])
    assert code == 2, err
    assert f"coordfit: error: gnss.csv: {ALL_N}" in err
    assert "internal error" not in err
    settings = [["model", "site"], ["measured_crs", "EPSG:4937"]]
    assert (function_error(files["gnss.csv"], GRID, settings)
            == f"coordfit error: measured range: {ALL_N}")


EXTRA_M = "X99,100.0,200.0,300.0,N"


@pytest.mark.parametrize("side", ["measured", "reference"])
def test_a_check_point_in_one_table_only_is_listed_as_unmatched(tmp_path, side):
    files = {"m.csv": with_use(M_TEXT, "Y", [EXTRA_M] if side == "measured" else []),
             "r.csv": with_use(R_TEXT, "Y", [EXTRA_M] if side == "reference" else [])}
    code, out, err = run_case(tmp_path, files, ["fit", "{d}/m.csv", "{d}/r.csv", "--json"])
    assert code == 0, err
    d = json.loads(out)
    other = "target" if side == "measured" else "source"
    mine = "source" if side == "measured" else "target"
    assert d[f"unmatched_{mine}"] == ["X99"] and d[f"unmatched_{other}"] == []
    assert d["n_common"] == 8 and d["check_points"] == []
    code, text, _ = run_case(tmp_path, files, ["fit", "{d}/m.csv", "{d}/r.csv"])
    assert f"unmatched {side} points: X99" in text
    rows = udf_core.residual_table(cells(files["m.csv"]), cells(files["r.csv"]))
    assert not any("X99" in map(str, row) for row in rows)  # neither fitted nor checked


def test_a_check_point_beside_an_unmatched_used_point_lists_both(tmp_path):
    files = {"m.csv": with_use(M_TEXT, "Y", [EXTRA_M, "Y77,1.0,2.0,3.0,Y"]),
             "r.csv": with_use(R_TEXT, "YYYYYYYN")}
    code, out, err = run_case(tmp_path, files, ["fit", "{d}/m.csv", "{d}/r.csv", "--json"])
    assert code == 0, err
    d = json.loads(out)
    assert sorted(d["unmatched_source"]) == ["X99", "Y77"]
    assert [c["target"] for c in d["check_points"]] == ["m8"]


def test_a_site_check_point_in_one_table_only_is_listed_as_unmatched(tmp_path):
    extra = "GCP99,50.11,8.67,150.0,N"
    files = {"gnss.csv": with_use(GNSS, "Y", [extra]), "grid.csv": GRID}
    code, out, err = run_case(tmp_path, files, ["fit", "{d}/gnss.csv", "{d}/grid.csv", "--model",
                                                "site", "--measured-crs", "EPSG:4937", "--json"])
    assert code == 0, err
    assert json.loads(out)["unmatched_source"] == ["GCP99"]


def test_a_site_job_whose_grid_is_all_check_points_says_so(tmp_path):
    files = {"gnss.csv": GNSS, "grid.csv": with_use(GRID, "N")}
    code, _, err = run_case(tmp_path, files, ["fit", "{d}/gnss.csv", "{d}/grid.csv", "--model",
                                              "site", "--measured-crs", "EPSG:4937"])
    assert code == 2 and f"coordfit: error: grid.csv: {ALL_N}" in err


def test_the_site_engine_refuses_a_table_without_points():
    from coordfit.engine.errors import InputError
    from coordfit.engine.points import PointSet
    from coordfit.engine.site import fit_site

    g = PointSet.from_rows([["Name", "Lat", "Lon", "h"], ["a", 50.0, 8.0, 1.0],
                            ["b", 50.01, 8.0, 1.0], ["c", 50.0, 8.01, 1.0]], label="g")
    with pytest.raises(InputError) as info:
        fit_site(g.subset([]), g, crs="EPSG:4937")
    assert str(info.value) == ("g: the table has no point to fit: give points, or mark the "
                               "points to fit Use = Y")
