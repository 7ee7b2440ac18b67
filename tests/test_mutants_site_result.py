"""The site calibration's result object in process (coordfit.engine.site.result): the
blocks ``horizontal`` and ``vertical`` and every key of ``to_dict()`` against a least
squares written in the tests (the plane Helmert on PROJ's projected points, EPSG method
1046's offset and slopes), the texts of its notes and messages word for word, the
precision of transformed points, ``moved`` and ``measured_points``."""
import copy
import dataclasses
import json
from fractions import Fraction

import numpy as np
import pyproj
import pytest
from scipy import stats
from test_mutants_site import (
    TRUTH,
    horizontal_lsq,
    lat_lon_h,
    roundtrip,
    tables,
    vertical_lsq,
)
from test_mutants_site_pipeline import expected_precision as precision_reference

from coordfit.engine.errors import InputError
from coordfit.engine.points import PointSet
from coordfit.engine.site import fit_site
from coordfit.engine.site.result import SiteResult

UTM32 = pyproj.Transformer.from_crs("EPSG:4937", "EPSG:25832")
HORIZONTAL_NOTE = ("grid = s R(rotation) (E, N) + (tx, ty): E, N the projected measured "
                   "points; rotation counter-clockwise")
VERTICAL_NOTE = ("EPSG method 1046 (PROJ vertoffset): elevation = H + dh + slope_n rho0 "
                 "(lat - origin_lat) + slope_e nu0 (lon - origin_lon) cos(lat), H = h (or h - "
                 "N with a geoid)")
SITE_NOTE = ("site calibration: dX, dY, dZ are dE, dN (horizontal adjustment) and dV "
             "(vertical); the overall sigma0 and dof are the horizontal adjustment's")
S0 = 0.003  # the a-priori sigma0 of the calibration with global tests


def close(got, want, rel=1e-7, abs_=1e-9):
    assert got == pytest.approx(want, rel=rel, abs=abs_)


def plane_redundancy(lat, lon):
    """Redundancy numbers of the plane Helmert's observations (E, N per point)."""
    E, N = UTM32.transform(lat, lon)
    e, nn = E - E.mean(), N - N.mean()
    n = len(e)
    A = np.zeros((2 * n, 4))
    A[0::2] = np.column_stack([e, -nn, np.ones(n), np.zeros(n)])
    A[1::2] = np.column_stack([nn, e, np.zeros(n), np.ones(n)])
    hat = A @ np.linalg.solve(A.T @ A, A.T)
    return (1.0 - np.diag(hat)).reshape(n, 2)


def chi2_test(vtpv, dof, alpha=0.05):
    statistic = vtpv / S0 ** 2
    lower, upper = stats.chi2.ppf(alpha / 2, dof), stats.chi2.ppf(1 - alpha / 2, dof)
    return {"statistic": pytest.approx(statistic, rel=1e-7), "dof": dof, "alpha": alpha,
            "lower": pytest.approx(lower, rel=1e-9), "upper": pytest.approx(upper, rel=1e-9),
            "variance_ratio": pytest.approx(statistic / dof, rel=1e-7),
            "passed": bool(lower <= statistic <= upper),
            "test": "chi-square of vTPv / sigma0_apriori^2, two-sided"}


@pytest.fixture(scope="module")
def site():
    """12 common points, a GNSS point and a grid point alone, limits on scale and slope,
    an a-priori sigma0 (global tests of both adjustments)."""
    lat, lon, h = lat_lon_h()
    gnss, grid = tables(lat, lon, h)
    gnss_all = PointSet.from_array(np.vstack([gnss.coords, [[50.112, 8.683, 140.0]]]),
                                   names=[*gnss.names, "X1"], label="gnss")
    grid_all = PointSet.from_array(np.vstack([grid.coords, [[477500.0, 5552000.0, 100.0]]]),
                                   names=[*grid.names, "Y1"], label="grid")
    result = fit_site(gnss_all, grid_all, crs="EPSG:4937", projection="EPSG:25832",
                      max_scale_ppm=100.0, max_slope_ppm=5.0, sigma0_apriori=S0)
    return {"lat": lat, "lon": lon, "h": h, "gnss": gnss, "grid": grid, "result": result,
            "data": roundtrip(result), "H": horizontal_lsq(lat, lon, grid.coords[:, :2]),
            "V": vertical_lsq(lat, lon, h, grid.coords[:, 2])}


# ---------------------------------------------------------------------- horizontal_block
def test_horizontal_block_values_and_statistics(site):
    """Each key of the block: the plane Helmert's values and standard deviations (angle
    as rotation_deg), sigma0, dof, its global test, RMS dH, the scale verdict and note."""
    H, block = site["H"], site["result"].horizontal_block()
    assert list(block) == ["tx", "ty", "rotation_deg", "scale", "ds_ppm", "std", "sigma0",
                           "dof", "points", "global_test", "rms_dH", "max_scale_ppm", "note"]
    for key, ref in (("tx", "tx"), ("ty", "ty"), ("rotation_deg", "angle_deg"),
                     ("scale", "scale"), ("ds_ppm", "ds_ppm")):
        close(block[key], H["values"][ref], rel=1e-9, abs_=1e-7)
    assert sorted(block["std"]) == ["ds_ppm", "rotation_deg", "scale", "tx", "ty"]
    for key, ref in (("tx", "tx"), ("ty", "ty"), ("rotation_deg", "angle_deg"),
                     ("scale", "scale"), ("ds_ppm", "ds_ppm")):
        close(block["std"][key], H["std"][ref], rel=1e-6, abs_=0)
    close(block["sigma0"], H["sigma0"], rel=1e-9)
    assert block["dof"] == 20 and block["points"] == 12
    vtpv = float(np.sum(H["residuals"] ** 2))
    assert block["global_test"] == chi2_test(vtpv, 20)
    close(block["rms_dH"], np.sqrt(np.mean(np.sum(H["residuals"] ** 2, axis=1))), rel=1e-6)
    assert block["max_scale_ppm"] == {"value": pytest.approx(H["values"]["ds_ppm"], rel=1e-9),
                                      "limit": 100.0, "passed": True}
    assert block["note"] == HORIZONTAL_NOTE


def test_horizontal_block_without_a_scale_limit():
    lat, lon, h = lat_lon_h()
    gnss, grid = tables(lat, lon, h)
    result = fit_site(gnss, grid, crs="EPSG:4937", projection="EPSG:25832")
    block = result.horizontal_block()
    assert block["max_scale_ppm"] is None and block["global_test"] is None


# ---------------------------------------------------------------------- vertical_block
def test_vertical_block_of_a_plane(site):
    """Each key of the block: EPSG 1046's values, their standard deviations and
    covariance (dh, slopes in ppm), the statistics, RMS dV, the slope verdict, the note."""
    V, block = site["V"], site["result"].vertical_block()
    assert list(block) == ["mode", "dh", "slope_lat_arcsec", "slope_lon_arcsec",
                           "slope_n_ppm", "slope_e_ppm", "origin_lat", "origin_lon", "std",
                           "sigma0", "dof", "points", "global_test", "covariance", "w_critical",
                           "point_critical", "rms_dV", "max_slope_ppm", "max_mdb", "max_mdb_point",
                           "note"]
    assert block["mode"] == "plane"
    mdb = V["mdb"] * S0 / V["sigma0"]  # scaled by the a-priori sigma0 this job gives
    k = int(np.argmax(mdb))
    close(block["max_mdb"], mdb[k], rel=1e-6)
    assert block["max_mdb_point"] == site["result"].source_names[k]
    for key, want in V["values"].items():
        close(block[key], want, rel=1e-8, abs_=1e-9)
    assert sorted(block["std"]) == sorted(V["std"])
    for key, want in V["std"].items():
        close(block["std"][key], want, rel=1e-7)
    assert (block["origin_lat"], block["origin_lon"]) == pytest.approx(V["origin"], rel=1e-14)
    close(block["sigma0"], V["sigma0"], rel=1e-8)
    assert block["dof"] == 9 and block["points"] == 12
    assert block["global_test"] == chi2_test(float(np.sum(V["residuals"] ** 2)), 9)
    assert block["covariance"]["names"] == ["dh", "slope_n_ppm", "slope_e_ppm"]
    assert list(block["covariance"]) == ["names", "matrix"]
    np.testing.assert_allclose(block["covariance"]["matrix"], V["cov_ppm"], rtol=1e-6,
                               atol=1e-12)
    # with sigma0 a priori: Baarda's w against the normal quantile, the point test chi-square
    close(block["w_critical"], stats.norm.ppf(1 - 0.0005), rel=1e-12)
    close(block["point_critical"], stats.chi2.isf(0.001, 1), rel=1e-9)
    close(block["rms_dV"], np.sqrt(np.mean(V["residuals"] ** 2)), rel=1e-7)
    slope = np.hypot(V["values"]["slope_n_ppm"], V["values"]["slope_e_ppm"])
    assert block["max_slope_ppm"] == {"value": pytest.approx(slope, rel=1e-7), "limit": 5.0,
                                      "passed": False}
    assert block["note"] == VERTICAL_NOTE


def test_vertical_block_of_a_shift():
    """A shift: dh the mean difference, slopes 0, one name in the covariance."""
    lat, lon, h = lat_lon_h()
    gnss, grid = tables(lat, lon, h)
    result = fit_site(gnss, grid, crs="EPSG:4937", projection="EPSG:25832", vertical="shift")
    block = result.vertical_block()
    V = vertical_lsq(lat, lon, h, grid.coords[:, 2], mode="shift")
    assert block["mode"] == "shift"
    close(block["dh"], float(np.mean(grid.coords[:, 2] - h)), rel=1e-12)
    assert block["covariance"] == {"names": ["dh"],
                                   "matrix": [[pytest.approx(V["C"][0, 0], rel=1e-9)]]}
    assert block["max_slope_ppm"] is None
    close(block["rms_dV"], np.sqrt(np.mean(V["residuals"] ** 2)), rel=1e-9)


def test_vertical_block_of_none():
    lat, lon, h = lat_lon_h()
    gnss, grid = tables(lat, lon, h)
    result = fit_site(gnss, grid, crs="EPSG:4937", projection="EPSG:25832", vertical="none")
    assert result.vertical_block() == {"mode": "none", "note": "heights pass through unadjusted"}


def test_vertical_block_without_residuals_has_no_rms(site):
    """A vertical adjustment without points (as a caller may build one) has no RMS dV."""
    result = site["result"]
    empty = dataclasses.replace(result.vertical_fit, residuals=np.zeros(0))
    block = dataclasses.replace(result, vertical_fit=empty).vertical_block()
    assert block["rms_dV"] is None


# ---------------------------------------------------------------------- to_dict
SITE_KEYS = {
    "model", "method", "match", "n_common", "conventions", "scale", "rotation_matrix",
    "translation", "rodrigues", "euler_opk_deg", "quaternion", "axis_angle", "helmert",
    "helmert2d", "parameters", "rms", "sum_sq", "sigma0", "dof", "std", "weighted",
    "outlier_threshold", "sigma0_apriori", "global_test", "data_snooping", "covariance",
    "correlation", "centroid_parameters", "robust", "rms_axes", "residuals", "units",
    "proj_string", "matrix_4x4", "inverse", "check_points", "excluded", "check_rms",
    "unmatched_source", "unmatched_target", "iterations", "warnings", "notes",
    "measured_crs", "measured_axis_order", "horizontal", "vertical", "projection",
    "calibration_points",
    "projection_name", "geoid", "geoid_sha256", "calibration_area", "matrix_4x4_note"}


def test_to_dict_keys_and_site_values(site):
    """The JSON's keys; model, values and standard deviations of both adjustments, RMS and
    the sum of squares of dE, dN, dV, the CRS, projection, notes and units."""
    data, H, V = site["data"], site["H"], site["V"]
    assert set(data) == SITE_KEYS
    assert data["model"] == "site"
    assert sorted(data["parameters"]) == sorted(["tx", "ty", "angle_deg", "scale", "ds_ppm",
                                                 *V["values"]])
    assert sorted(data["std"]) == sorted(data["parameters"])
    for key in ("tx", "ty", "angle_deg", "scale", "ds_ppm"):
        close(data["parameters"][key], H["values"][key], rel=1e-9, abs_=1e-7)
        close(data["std"][key], H["std"][key], rel=1e-6)
    for key in V["values"]:
        close(data["parameters"][key], V["values"][key], rel=1e-8, abs_=1e-9)
        close(data["std"][key], V["std"][key], rel=1e-7)
    d3 = np.column_stack([H["residuals"], V["residuals"]])
    close(data["sum_sq"], float(np.sum(d3 ** 2)), rel=1e-6)
    close(data["rms"], float(np.sqrt(np.mean(np.sum(d3 ** 2, axis=1)))), rel=1e-6)
    assert sorted(data["rms_axes"]) == ["h", "x", "y", "z"]
    close(data["rms_axes"]["h"], float(np.sqrt(np.mean(np.sum(d3[:, :2] ** 2, axis=1)))),
          rel=1e-6)
    for axis, col in (("x", 0), ("y", 1), ("z", 2)):
        close(data["rms_axes"][axis], float(np.sqrt(np.mean(d3[:, col] ** 2))), rel=1e-6)
    rows = data["residuals"]
    assert [r["source"] for r in rows] == [f"P{k}" for k in range(12)]
    np.testing.assert_allclose([[r["dx"], r["dy"], r["dz"]] for r in rows], d3, rtol=0,
                               atol=1e-7)
    assert data["measured_crs"] == "ETRS89"
    assert data["measured_axis_order"] == "latitude, longitude, height"
    assert data["projection"] == ("+proj=pipeline +step +proj=unitconvert +xy_in=deg "
                                  "+xy_out=rad +step +proj=utm +zone=32 +ellps=GRS80")
    assert data["projection_name"] == "ETRS89 / UTM zone 32N"
    assert data["geoid"] is None and data["geoid_sha256"] is None
    assert data["matrix_4x4_note"] == ("matrix_4x4 and inverse act on the projected points "
                                       "(E, N); proj_string goes from the measured points as "
                                       "given")
    assert data["units"] == {"measured": "deg", "reference": "m", "results": "m"}
    assert data["warnings"] == []
    assert data["notes"] == [SITE_NOTE]
    assert data["excluded"] == []
    assert data["unmatched_source"] == ["X1"] and data["unmatched_target"] == ["Y1"]
    assert data["check_points"] == [] and data["check_rms"] is None


def test_to_dict_blocks_are_those_of_the_result(site):
    """The JSON's horizontal and vertical are the two blocks; helmert2d says that it acts
    on the projected points."""
    data, H = site["data"], site["H"]
    assert data["horizontal"]["note"] == HORIZONTAL_NOTE
    close(data["horizontal"]["tx"], H["values"]["tx"], rel=1e-9, abs_=1e-7)
    assert data["vertical"]["note"] == VERTICAL_NOTE
    close(data["vertical"]["dh"], site["V"]["values"]["dh"], rel=1e-8)
    h2 = data["helmert2d"]
    assert h2["note"] == ("angle counter-clockwise; acts on the projected measured points "
                          "(see projection)")
    close(h2["angle_deg"], H["values"]["angle_deg"], rel=1e-9)


def test_to_dict_calibration_area(site):
    """The common points' centre and the haversine distance of the farthest."""
    area = site["data"]["calibration_area"]
    assert list(area) == ["lat", "lon", "radius_m"]
    lat, lon = site["lat"], site["lon"]
    lat0, lon0 = lat.mean(), lon.mean()
    assert (area["lat"], area["lon"]) == pytest.approx((lat0, lon0), rel=1e-14)
    p, p0 = np.radians(lat), np.radians(lat0)
    hav = (np.sin((p - p0) / 2) ** 2 + np.cos(p) * np.cos(p0)
           * np.sin(np.radians(lon - lon0) / 2) ** 2)
    close(area["radius_m"], float(np.max(2 * 6371008.8 * np.arcsin(np.sqrt(hav)))), rel=1e-9)


def without_area(result):
    T = copy.copy(result.transform)
    T.area = None
    return dataclasses.replace(result, transform=T)


def test_a_calibration_without_an_area(site):
    """A transform without its area (as a pipeline read back has none): no area in the
    JSON, and measured points anywhere are taken."""
    bare = without_area(site["result"])
    assert roundtrip(bare)["calibration_area"] is None
    far = PointSet.from_array([[50.11, 8.68, 150.0], [50.61, 8.68, 150.0]], names=["a", "b"])
    np.testing.assert_array_equal(bare.measured_points(far).coords, far.coords)
    with pytest.raises(InputError) as info:  # with its area, the far point is refused
        site["result"].measured_points(far)
    # 0.5 degrees of latitude north of the site's centre: some 56 km
    assert str(info.value).startswith("row 2: point b lies 56 km from the calibration's site")
    assert str(info.value).endswith("latitude and longitude look swapped, or the point is "
                                    "not on this site")


def test_to_dict_check_points_and_units():
    """Points of both tables kept out of the fit: their residuals from the two
    adjustments of the others and their RMS; units given are written as given."""
    lat, lon, h = lat_lon_h()
    gnss, grid = tables(lat, lon, h)
    used = list(range(10))
    units = {"measured": "deg", "reference": "m", "results": "mm"}
    result = fit_site(gnss.subset(used), grid.subset(used), crs="EPSG:4937",
                      projection="EPSG:25832", every=(gnss, grid), units=dict(units))
    data = json.loads(json.dumps(result.to_dict()))
    H = horizontal_lsq(lat[:10], lon[:10], grid.coords[:10, :2])
    V = vertical_lsq(lat[:10], lon[:10], h[:10], grid.coords[:10, 2])
    want = np.column_stack([grid.coords[10:, :2] - H["predict"](lat[10:], lon[10:]),
                            grid.coords[10:, 2] - (h[10:] + V["design"](lat[10:], lon[10:])
                                                   @ V["theta"])])
    rows = data["check_points"]
    assert [r["source"] for r in rows] == ["P10", "P11"]
    assert [r["source"] for r in data["residuals"]] == [f"P{k}" for k in range(10)]
    np.testing.assert_allclose([[r["dx"], r["dy"], r["dz"]] for r in rows], want, rtol=0,
                               atol=1e-6)
    assert data["check_rms"] == pytest.approx(
        float(np.sqrt(np.mean(np.sum(want ** 2, axis=1)))), rel=1e-5)
    assert data["units"] == units
    assert data["unmatched_source"] == [] and data["unmatched_target"] == []


def test_a_point_only_the_vertical_adjustment_rejects_is_the_suspect():
    """A 20 cm blunder in one elevation: the horizontal adjustment flags nothing, the site
    calibration's data snooping names that point."""
    lat, lon, h = lat_lon_h()
    gnss, grid = tables(lat, lon, h)
    coords = grid.coords.copy()
    coords[5, 2] += 0.2
    grid = PointSet.from_array(coords, names=grid.names, label="grid")
    result = fit_site(gnss, grid, crs="EPSG:4937", projection="EPSG:25832")
    data = roundtrip(result)
    assert data["data_snooping"]["suspect"] == "P5"
    assert [r["vertical_verdict"] for r in data["residuals"]] == [
        "outlier" if k == 5 else "ok" for k in range(12)]
    assert not result.plane.outliers.any()


def test_warnings_and_notes_are_the_results():
    """A scale of 1.5 % off: the implausible-scale warning; the caller's notes first."""
    lat, lon, h = lat_lon_h()
    gnss, grid = tables(lat, lon, h)
    coords = grid.coords.copy()
    centre = coords[:, :2].mean(axis=0)
    coords[:, :2] = centre + (coords[:, :2] - centre) * 1.015
    grid = PointSet.from_array(coords, names=grid.names, label="grid")
    result = fit_site(gnss, grid, crs="EPSG:4937", projection="EPSG:25832",
                      notes=["rows 4 and 9 not read"])
    data = roundtrip(result)
    H = horizontal_lsq(lat, lon, coords[:, :2])
    ds = H["values"]["ds_ppm"]
    assert data["warnings"] == [
        f"the horizontal scale deviates from 1 by {ds:,.0f} ppm: a site calibration's is "
        "rarely beyond 1,000 ppm; check the projection (setting projection), the grid's "
        "unit and the points"]
    assert data["notes"] == ["rows 4 and 9 not read", SITE_NOTE]


# ---------------------------------------------------------------------- combine
def test_a_plane_without_w_and_mdb_stacks_none(site):
    """The per-coordinate arrays are the plane's two columns beside the vertical one;
    where the plane has none (w, MDB), the site has none."""
    result = site["result"]
    bare = dataclasses.replace(result.plane, w=None, mdb=None)
    combined = SiteResult.combine(bare, result.vertical_fit, result.transform)
    assert combined.w is None and combined.mdb is None
    want = np.column_stack([plane_redundancy(site["lat"], site["lon"]),
                            site["V"]["redundancy"]])
    np.testing.assert_allclose(combined.redundancy, want, rtol=1e-9, atol=1e-12)


# ---------------------------------------------------------------------- matrix_4x4, moved
def test_a_site_calibration_has_no_4x4_matrix(site):
    with pytest.raises(InputError) as info:
        site["result"].matrix_4x4()
    assert str(info.value) == ("a site calibration is no 4x4 matrix (the map projection is "
                               "not linear): use its PROJ pipeline (proj_string)")


SWAPPED_95 = ("latitude 95 is outside -90..90, but setting measured_crs = ETRS89 holds "
              "latitude, longitude, height (degrees, metres): latitude and longitude look "
              "swapped: give them in this order, or title the columns lat, lon, h")


def test_moved_names_a_point_by_its_position(site):
    result = site["result"]
    coords = [[50.11, 8.68, 150.0], [95.0, 8.0, 150.0]]
    with pytest.raises(InputError) as info:
        result.moved(coords)
    assert str(info.value) == "point 2, column x: " + SWAPPED_95
    with pytest.raises(InputError) as info:
        result.moved(coords, label="p.csv")
    assert str(info.value) == "p.csv, point 2, column x: " + SWAPPED_95


def test_moved_takes_coordinates_written_as_text(site):
    """Numbers as text, and a flat list of one point, land where TRUTH's numbers do."""
    lat, lon, h = 50.115, 8.69, 160.0
    H, V = site["H"], site["V"]
    want = np.column_stack([H["predict"](np.array([lat]), np.array([lon])),
                            [h + (V["design"](np.array([lat]), np.array([lon]))
                                  @ V["theta"])[0]]])
    result = site["result"]
    np.testing.assert_allclose(result.moved([["50.115", "8.69", "160.0"]]), want, rtol=0,
                               atol=1e-6)
    np.testing.assert_allclose(result.moved([lat, lon, h]), want, rtol=0, atol=1e-6)
    # and the grid's truth within its 3 mm noise
    np.testing.assert_allclose(result.moved([lat, lon, h]),
                               np.column_stack(TRUTH.transform(lat, lon, h)), atol=0.01)


# ---------------------------------------------------------------------- transformed_precision
AT = np.array([[50.115, 8.69, 160.0], [50.105, 8.672, 140.0], [50.118, 8.664, 151.0]])


def expected_precision(site, at, own=None):
    """sx, sy of the plane Helmert and sz of EPSG 1046 at ``at`` (lat, lon, h), with the
    points' own variances ``own`` (lat, lon, h per point) or none: the least squares of
    test_mutants_site_pipeline, on this site's points."""
    gnss = PointSet.from_array(np.column_stack([site["lat"], site["lon"], site["h"]]))
    own = np.zeros((len(at), 3)) if own is None else np.asarray(own, dtype=float)
    return precision_reference(gnss, site["grid"], at, own)


def sxyz(rows):
    return np.array([[row["sx"], row["sy"], row["sz"]] for row in rows])


def test_precision_without_variances_of_the_points(site):
    rows = site["result"].transformed_precision(AT)
    np.testing.assert_allclose(sxyz(rows), expected_precision(site, AT), rtol=1e-6)


OWN = np.array([[4e-6, 1e-6, 9e-6], [1e-6, 2.5e-5, 1e-6], [0.0, 0.0, 4e-6]])


def test_precision_with_variances_in_latitude_longitude_order(site):
    rows = site["result"].transformed_precision(AT, OWN)
    np.testing.assert_allclose(sxyz(rows), expected_precision(site, AT, OWN), rtol=1e-6)


def test_precision_with_exact_fractions_as_variances(site):
    """Variances given as fractions are taken as their values."""
    own = [[Fraction(4, 10 ** 6), Fraction(1, 10 ** 6), Fraction(9, 10 ** 6)],
           [Fraction(1, 10 ** 6), Fraction(25, 10 ** 6), Fraction(1, 10 ** 6)],
           [Fraction(0), Fraction(0), Fraction(4, 10 ** 6)]]
    rows = site["result"].transformed_precision(AT, own)
    np.testing.assert_allclose(sxyz(rows), expected_precision(site, AT, OWN), rtol=1e-6)


def test_precision_with_one_variance_per_point(site):
    own = np.array([4e-6, 1e-6, 0.0])
    rows = site["result"].transformed_precision(AT, own)
    np.testing.assert_allclose(sxyz(rows),
                               expected_precision(site, AT, np.repeat(own[:, None], 3, 1)),
                               rtol=1e-6)


def test_a_negative_sum_of_variances_gives_sz_zero(site):
    rows = site["result"].transformed_precision(AT[:2], np.array([[0.0, 0.0, -1.0]] * 2))
    assert [row["sz"] for row in rows] == [0.0, 0.0]


def test_precision_in_a_longitude_first_crs():
    """Variances of a longitude-first CRS are in its order (lon, lat, h): not swapped."""
    lat, lon, h = lat_lon_h()
    gnss, grid = tables(lat, lon, h)
    lonlat = PointSet.from_array(gnss.coords[:, [1, 0, 2]], names=gnss.names)
    result = fit_site(lonlat, grid, crs="OGC:CRS84h", projection="EPSG:32632")
    own_lonlat = OWN[:, [1, 0, 2]]
    rows = result.transformed_precision(AT[:, [1, 0, 2]], own_lonlat)
    want = expected_precision({"lat": lat, "lon": lon, "h": h, "grid": grid}, AT, OWN)
    np.testing.assert_allclose(sxyz(rows), want, rtol=1e-5)


def test_precision_without_a_vertical_adjustment():
    """Heights pass through: sz is the point's own height variance's root, 0 without."""
    lat, lon, h = lat_lon_h()
    gnss, grid = tables(lat, lon, h)
    result = fit_site(gnss, grid, crs="EPSG:4937", projection="EPSG:25832", vertical="none")
    site = {"lat": lat, "lon": lon, "h": h, "grid": grid}
    rows = result.transformed_precision(AT)
    assert [row["sz"] for row in rows] == [0.0, 0.0, 0.0]
    np.testing.assert_allclose([[row["sx"], row["sy"]] for row in rows],
                               expected_precision(site, AT)[:, :2], rtol=1e-6)
    rows = result.transformed_precision(AT, OWN)
    np.testing.assert_allclose([row["sz"] for row in rows], np.sqrt(OWN[:, 2]), rtol=1e-12)
    np.testing.assert_allclose([[row["sx"], row["sy"]] for row in rows],
                               expected_precision(site, AT, OWN)[:, :2], rtol=1e-6)


def test_without_the_vertical_covariance_sz_is_unknown(site):
    """No covariance of the vertical parameters: sz is nan, with or without variances."""
    result = site["result"]
    blind = dataclasses.replace(result, vertical_fit=dataclasses.replace(
        result.vertical_fit, parameter_cov=None))
    for own in (None, OWN):
        rows = blind.transformed_precision(AT, own)
        assert [np.isnan(row["sz"]) for row in rows] == [True, True, True]
