"""The residual table is declared once (engine.residual_columns.COLUMNS): a column added
there reaches the JSON rows, the text table, the Residuals sheet and CF_RESIDUALS."""
import json
import os

os.environ.setdefault("XLWINGS_ON_SERVER", "true")
os.environ.setdefault("XLWINGS_LICENSE_KEY", "noncommercial")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from coordfit import engine  # noqa: E402
from coordfit.engine import residual_columns  # noqa: E402
from coordfit.engine.residual_columns import COLUMNS, EVERYWHERE, ResidualColumn  # noqa: E402
from coordfit.excel_addin.frontends import udf_core  # noqa: E402
from coordfit.excel_addin.present.layout import report_layout  # noqa: E402
from coordfit.excel_addin.present.textreport import summary_lines  # noqa: E402
from coordfit.excel_addin.settings import validated  # noqa: E402

from helpers import EXAMPLES  # noqa: E402

MEASURED = engine.read_points(EXAMPLES / "seed1_measured.csv")
REFERENCE = engine.read_points(EXAMPLES / "seed1_reference.csv")


def rows_of(ps):
    return [["Name", "X", "Y", "Z"]] + [[n, *map(float, c)] for n, c in zip(ps.names, ps.coords)]


def test_a_column_added_once_reaches_json_text_sheet_and_function(monkeypatch):
    # the distance of each residual from the plane of dX and dY: |dZ|, a made-up statistic
    added = ResidualColumn("abs_dz", "|dZ|", "|dZ| new", "length", "0.000", EVERYWHERE,
                           lambda r, s: np.abs(r.residuals[:, 2]).tolist(),
                           lambda c, s: np.abs(c.residuals[:, 2]).tolist())
    monkeypatch.setattr(residual_columns, "COLUMNS", COLUMNS + (added,))
    udf_core._cached_fit.cache_clear()
    result = engine.fit(MEASURED, REFERENCE, model="rigid")
    expected = np.abs(result.residuals[:, 2])

    rows = json.loads(json.dumps(result.to_dict()))["residuals"]
    assert [r["abs_dz"] for r in rows] == pytest.approx(expected.tolist(), rel=1e-15)

    text = summary_lines(result)
    header = next(line for line in text if line.startswith("measured"))
    assert header.split()[-2:] == ["|dZ|", "new"]
    m3 = next(line for line in text if line.startswith("m3 "))
    assert m3.split()[-1] == f"{expected[2]:.3f}"

    sheet = next(s for s in report_layout(result, MEASURED, settings={"units": "mm"})
                 if s.title == "Residuals")
    col = sheet.rows[0].index("|dZ|")
    assert [r[col] for r in sheet.rows[1:9]] == pytest.approx(expected.tolist(), rel=1e-15)
    assert sheet.formats[col + 1] == "0.000"

    table = udf_core.residual_table(rows_of(MEASURED), rows_of(REFERENCE), "rigid")
    assert table[0][-1] == "|dZ| new"
    assert [r[-1] for r in table[1:]] == pytest.approx(expected.tolist(), rel=1e-15)
    udf_core._cached_fit.cache_clear()


def test_the_same_column_has_the_same_name_and_values_everywhere():
    """Std. residual, redundancy and the verdict: one value per point in every table."""
    result = engine.fit(MEASURED, REFERENCE, model="rigid")
    sheet = next(s for s in report_layout(result, MEASURED, settings={})
                 if s.title == "Residuals")
    assert sheet.rows[0] == ["Measured", "Reference", "Found by", "dX", "dY", "dZ", "dS",
                             "Std. residual", "Outlier", "Tolerance", "dH", "Redundancy",
                             "Point test", "Critical", "Round", "Verdict"]
    data = result.to_dict()["residuals"]
    fn = udf_core.residual_table(rows_of(MEASURED), rows_of(REFERENCE), "rigid")
    for k in range(result.n_common):
        assert sheet.rows[k + 1][7] == data[k]["standardized"] == pytest.approx(
            float(result.standardized[k]))
        assert sheet.rows[k + 1][11] == data[k]["point_redundancy"] == fn[k + 1][8] == (
            pytest.approx(float(result.point_redundancy[k])))
        assert sheet.rows[k + 1][15] == data[k]["verdict"] == fn[k + 1][12]
        assert sheet.rows[k + 1][14] == data[k]["snooping_round"] == fn[k + 1][11] == 1
    assert [r["verdict"] for r in data].count("ok") == 8


def test_check_points_have_rows_in_every_table():
    names = list(MEASURED.names)
    used = MEASURED.subset([i for i, n in enumerate(names) if n != "m3"])
    from coordfit.excel_addin.jobs import run_job

    result = run_job(used, REFERENCE, validated({"model": "rigid"}), measured_all=MEASURED,
                     reference_all=REFERENCE)
    data = result.to_dict()
    assert [r["target"] for r in data["check_points"]] == ["m3"]
    assert data["check_points"][0]["verdict"] == "check"
    assert "m3" not in data["unmatched_target"] and "m3" not in data["unmatched_source"]
    text = summary_lines(result)
    start = next(i for i, line in enumerate(text) if line.startswith("check points"))
    assert text[start] == (f"check points (not in the fit): 1, RMS dS "
                           f"{result.check.rms:.4f}")
    assert text[start + 2].split()[:3] == ["m3", "m3", "check"]
    assert not any(line.startswith("unmatched") for line in text)
