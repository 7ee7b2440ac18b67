"""What the vertical adjustment of a site calibration can detect: each point's vertical
MDB (the smallest vertical blunder its test finds with the power beta0), against the
test's own dense least squares (``vertical_lsq``), in the JSON rows, the Residuals sheet,
CF_RESIDUALS, the Summary and the text; and the warning when a blunder that matters
would pass unseen."""
import numpy as np
import pytest
from click.testing import CliRunner
from test_mutants_site import lat_lon_h, tables, vertical_lsq

from coordfit.excel_addin.frontends import udf_core
from coordfit.excel_addin.frontends.cli import main
from coordfit.excel_addin.jobs import run_job
from coordfit.excel_addin.present.layout import report_layout
from coordfit.excel_addin.settings import validated

BASE = {"model": "site", "measured_crs": "EPSG:4937", "projection": "EPSG:25832"}


def job(n, seed=5, **settings):
    lat, lon, h = lat_lon_h(n=n, seed=seed)
    gnss, grid = tables(lat, lon, h, seed=seed)
    ref = vertical_lsq(lat, lon, h, grid.coords[:, 2])
    s = validated({**BASE, **settings})
    return gnss, grid, s, run_job(gnss, grid, s), ref


def cells(ps):
    return [["Name", "X", "Y", "Z"], *[[n, *map(float, c)] for n, c in zip(ps.names, ps.coords)]]


@pytest.mark.parametrize("n", [6, 12])
def test_the_vertical_mdb_of_every_point_in_every_front_end(n):
    gnss, grid, settings, result, ref = job(n)
    want = ref["mdb"]
    assert want.min() > 0.005  # 3 mm noise: the MDBs are centimetres
    rows = result.to_dict()["residuals"]
    np.testing.assert_allclose([r["vertical_mdb"] for r in rows], want, rtol=1e-6)
    sheets = {s.title: s for s in report_layout(result, gnss, settings=settings)}
    header, *body = sheets["Residuals"].rows
    at = header.index("V MDB")
    np.testing.assert_allclose([row[at] for row in body[:n]], want, rtol=1e-6)
    table = udf_core.residual_table(cells(gnss), cells(grid), "site",
                                    [[k, v] for k, v in BASE.items() if k != "model"])
    at = table[0].index("V MDB")
    np.testing.assert_allclose([row[at] for row in table[1:n + 1]], want, rtol=1e-6)
    k = int(np.argmax(want))
    summary = {row[0]: row[1:] for row in sheets["Summary"].rows if row}
    assert summary["Largest vertical MDB"][0] == pytest.approx(want[k], rel=1e-6)
    assert summary["Largest vertical MDB"][1] == (
        f"at P{k}: the smallest vertical blunder the test detects at every point")
    v = result.to_dict()["vertical"]
    assert (v["max_mdb"], v["max_mdb_point"]) == (pytest.approx(want[k], rel=1e-6), f"P{k}")


def test_a_tolerance_the_test_cannot_guard_is_warned_in_every_front_end(tmp_path):
    gnss, grid, _, _, ref = job(6)
    k = int(np.argmax(ref["mdb"]))
    below, above = 0.9 * ref["mdb"][k], 1.1 * ref["mdb"][k]
    warned = job(6, v_tolerance=below)[3]
    text = [w for w in warned.warnings if w.startswith("with 6 points the vertical test")]
    assert text == [f"with 6 points the vertical test cannot detect a blunder under "
                    f"{ref['mdb'][k]:.3f} m at P{k} (its minimal detectable bias), more than "
                    f"the vertical tolerance {below:g} m: a blunder of that size would pass "
                    "unseen; add points around it or measure it twice"]
    assert not [w for w in job(6, v_tolerance=above)[3].warnings
                if "vertical test cannot detect" in w]
    for name, ps in (("g.csv", gnss), ("r.csv", grid)):
        (tmp_path / name).write_text("Name,X,Y,Z\n" + "".join(
            f"{n},{x!r},{y!r},{z!r}\n" for n, (x, y, z) in zip(ps.names, ps.coords.tolist())))
    res = CliRunner().invoke(main, ["fit", str(tmp_path / "g.csv"), str(tmp_path / "r.csv"),
                                    "--model", "site", "--measured-crs", "EPSG:4937",
                                    "--projection", "EPSG:25832",
                                    "--v-tolerance", repr(float(below))])
    assert res.exit_code == 0, res.output
    assert "coordfit: warning: " + text[0] in res.stderr
    table = udf_core.fit_table(cells(gnss), cells(grid), "site", None,
                               [[k, v] for k, v in BASE.items() if k != "model"]
                               + [["v_tolerance", below]])
    assert any(text[0] in str(row) for row in table)


def test_without_a_tolerance_a_poorly_checked_point_is_warned():
    """Redundancy below 1/4 (an MDB over twice a fully checked point's): warned, naming the
    point of the smallest redundancy; a site whose points all have r >= 1/4 is not."""
    for n, seed in ((5, 0), (12, 5)):
        _, _, _, result, ref = job(n, seed)
        warned = [w for w in result.warnings if "vertical test cannot detect" in w]
        k = int(np.argmin(ref["redundancy"]))
        if ref["redundancy"][k] < 0.25:
            assert warned == [f"with {n} points the vertical test cannot detect a blunder "
                              f"under {ref['mdb'][k]:.3f} m at P{k} (its minimal detectable "
                              f"bias; its redundancy {ref['redundancy'][k]:.2f} is below "
                              "0.25): a blunder there would pass unseen; add points around "
                              "it, or set v_tolerance to judge it"]
        else:
            assert warned == []
    assert min(job(5, 0)[4]["redundancy"]) < 0.25 <= min(job(12)[4]["redundancy"])
