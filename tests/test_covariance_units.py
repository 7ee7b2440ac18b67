"""Covariance columns titled with a unit squared are read and converted; a covariance
titled in a plain length unit, or in units that disagree, is refused; a blank per-axis
sigma is named by its own column. Each file case runs the command line (inputs hashed)."""
from __future__ import annotations

import json

import numpy as np
import pytest
from test_bad_input_corpus import M_TEXT, R_TEXT, run_case

from coordfit import engine
from coordfit.excel_addin.frontends import udf_core

# sigmas (mm) and strong correlations per point, so the covariances move the fit
SIGMAS_MM = [(2.0, 3.0, 4.0), (3.0, 2.0, 2.5), (2.5, 4.0, 3.0), (4.0, 2.0, 2.0),
             (2.0, 2.0, 5.0), (3.5, 3.0, 2.0), (2.0, 4.5, 3.0), (3.0, 3.0, 3.0)]
RHO = [(0.6, -0.3, 0.2), (-0.6, 0.4, 0.2), (0.7, 0.1, -0.3), (0.3, -0.6, 0.4),
       (-0.5, 0.4, 0.3), (0.6, 0.2, -0.4), (-0.4, -0.3, 0.5), (0.5, 0.4, 0.5)]


def _covariances_mm2():
    out = []
    for (sx, sy, sz), (rxy, rxz, ryz) in zip(SIGMAS_MM, RHO):
        out.append((rxy * sx * sy, rxz * sx * sz, ryz * sy * sz))
    return out


def measured(sigma_title, cov_titles, *, in_m=False, blank=None):
    """The example's measured table (coordinates in mm) with sigmas and covariances;
    ``in_m`` gives the sigmas in m and the covariances in m^2."""
    lines = M_TEXT.strip().splitlines()
    head = ("Name,X [mm],Y [mm],Z [mm],"
            + ",".join(f"sigma_{a}{sigma_title}" for a in "xyz") + ","
            + ",".join(f"sigma_{p}{t}" for p, t in zip(("xy", "xz", "yz"), cov_titles)))
    f, f2 = (1e-3, 1e-6) if in_m else (1.0, 1.0)
    body = []
    for k, (line, s, c) in enumerate(zip(lines[1:], SIGMAS_MM, _covariances_mm2())):
        sig = [repr(v * f) for v in s]
        if blank is not None and k == 3:
            for axis in blank:
                sig["xyz".index(axis)] = ""
        body.append(",".join([line, *sig, *(repr(v * f2) for v in c)]))
    return "\n".join([head, *body]) + "\n"


def reference():
    lines = R_TEXT.strip().splitlines()
    return "\n".join(["Name,X [mm],Y [mm],Z [mm]", *lines[1:]]) + "\n"


FIT = ["fit", "{d}/m.csv", "{d}/r.csv", "--json", "--model", "rigid"]


def _fit(tmp_path, text):
    code, out, err = run_case(tmp_path, {"m.csv": text, "r.csv": reference()}, FIT)
    assert code == 0, err
    return json.loads(out)


def _reference_fit():
    """The same job through the engine with the 3x3 covariances built here, in mm^2."""
    lines = [line.split(",") for line in M_TEXT.strip().splitlines()[1:]]
    coords = np.array([[float(v) for v in r[1:4]] for r in lines])
    cov = np.zeros((8, 3, 3))
    for k, ((sx, sy, sz), (cxy, cxz, cyz)) in enumerate(zip(SIGMAS_MM, _covariances_mm2())):
        cov[k] = [[sx * sx, cxy, cxz], [cxy, sy * sy, cyz], [cxz, cyz, sz * sz]]
    ps = engine.PointSet.from_array(coords, names=[r[0] for r in lines], covariances=cov)
    rl = [line.split(",") for line in R_TEXT.strip().splitlines()[1:]]
    ref = engine.PointSet.from_array(np.array([[float(v) for v in r[1:4]] for r in rl]),
                                     names=[r[0] for r in rl])
    return engine.fit(ps, ref, model="rigid")


@pytest.mark.parametrize("cov_title", [" [mm2]", " [mm^2]", " [mm²]", ""])
def test_covariances_in_mm2_are_read(tmp_path, cov_title):
    got = _fit(tmp_path, measured(" [mm]", [cov_title] * 3))
    want = _reference_fit()
    assert got["rms"] == pytest.approx(want.rms, rel=1e-12)
    np.testing.assert_allclose(got["translation"], want.transform.translation, rtol=0, atol=1e-9)
    assert got["sigma0"] == pytest.approx(want.sigma0, rel=1e-10)
    assert not any("is not one coordfit reads" in n for n in got["notes"])


def test_covariances_in_m2_beside_sigmas_in_m_are_converted_to_the_coordinates_mm(tmp_path):
    got = _fit(tmp_path, measured(" [m]", [" [m2]"] * 3, in_m=True))
    want = _reference_fit()
    assert got["rms"] == pytest.approx(want.rms, rel=1e-12)
    assert got["sigma0"] == pytest.approx(want.sigma0, rel=1e-10)


def test_the_covariances_change_the_fit(tmp_path):
    """The reproduction: dropping the covariances moves the fit (so reading them matters)."""
    full = _fit(tmp_path, measured(" [mm]", [" [mm2]"] * 3))
    without = _fit(tmp_path, "\n".join(
        ",".join(line.split(",")[:7]) for line in
        measured(" [mm]", [""] * 3).strip().splitlines()) + "\n")
    assert abs(full["sigma0"] - without["sigma0"]) > 1e-3


def test_cf_rms_reads_the_titled_covariances_as_the_cli_does(tmp_path):
    text = measured(" [mm]", [" [mm2]"] * 3)
    rows = [line.split(",") for line in text.strip().splitlines()]
    cells = [rows[0]] + [[r[0], *map(float, r[1:])] for r in rows[1:]]
    ref_rows = [line.split(",") for line in reference().strip().splitlines()]
    ref_cells = [ref_rows[0]] + [[r[0], *map(float, r[1:])] for r in ref_rows[1:]]
    assert udf_core.rms(cells, ref_cells, "rigid") == pytest.approx(_reference_fit().rms, rel=1e-12)


@pytest.mark.parametrize("titles, message", [
    ([" [m]", "", ""], "m.csv, row 1: the column 'sigma_xy [m]' gives a covariance in m, but "
     "a covariance is in units squared: title it sigma_xy [m2] (or without a unit: the sigmas' "
     "unit squared)"),
    ([" [mm]", " [mm]", " [mm]"], "the column 'sigma_xy [mm]' gives a covariance in mm"),
    ([" [mm2]", " [m2]", " [mm2]"], "m.csv, row 1: the covariance columns are titled in "
     "different units: give them in one"),
])
def test_covariance_titles_that_cannot_be_read_are_refused(tmp_path, titles, message):
    code, _, err = run_case(tmp_path, {"m.csv": measured(" [mm]", titles), "r.csv": reference()},
                            FIT)
    assert code == 2
    assert message in err


def test_a_covariance_unit_without_the_coordinates_unit_is_refused(tmp_path):
    text = measured("", [" [mm2]", "", ""]).replace("X [mm],Y [mm],Z [mm]", "X,Y,Z")
    code, _, err = run_case(tmp_path, {"m.csv": text, "r.csv": R_TEXT}, FIT)
    assert code == 2
    assert ("the column 'sigma_xy [mm2]' gives the covariances' unit, but not the coordinates': "
            "title them in it too (X [mm], ...)") in err


@pytest.mark.parametrize("blank, column", [("y", "sigma_y"), ("z", "sigma_z"),
                                           ("xy", "sigma_x")])
def test_a_blank_sigma_beside_covariances_names_its_column(tmp_path, blank, column):
    code, _, err = run_case(tmp_path, {"m.csv": measured(" [mm]", [""] * 3, blank=blank),
                                       "r.csv": reference()}, FIT)
    assert code == 2
    assert (f"m.csv, row 5, column {column}: the {column} is blank, but the other sigmas of the "
            "point are given: give all three of sigma_x, sigma_y, sigma_z, or none") in err
