"""The site calibration's fit and its JSON (coordfit.engine.site.fit, result, vertical)
against a least squares written here: the plane Helmert on PROJ's projected points, and
EPSG method 1046's offset and slopes with the meridian and prime-vertical radii of
curvature from the ellipsoid, its statistics (redundancy, w, MDB, Pope's tau and the
point test from scipy's quantiles), the weights of both tables, the geometry and unit
checks, and every block of the JSON."""
import hashlib
import json
import struct

import numpy as np
import pyproj
import pytest
from scipy import stats

from coordfit.engine.errors import GeometryError, InputError, MatchError
from coordfit.engine.matching import Pairing
from coordfit.engine.points import PointSet
from coordfit.engine.site import fit_site
from coordfit.engine.site.vertical import (
    SlopeGeometry,
    VerticalParametrization,
    height_unit_mix_up,
    plane_geometry,
    reported,
    solve,
)

GRS80_A, GRS80_RF = 6378137.0, 298.257222101
ARCSEC_PER_RAD = 180.0 / np.pi * 3600.0
TRUTH = pyproj.Transformer.from_pipeline(
    "+proj=pipeline +step +proj=axisswap +order=2,1 +step +proj=unitconvert +xy_in=deg "
    "+xy_out=rad +step +proj=vertoffset +lat_0=50.11 +lon_0=8.68 +dh=-47.3 +slope_lat=2.5 "
    "+slope_lon=-1.75 +ellps=GRS80 +step +proj=utm +zone=32 +ellps=GRS80 "
    "+step +proj=helmert +x=-412345.678 +y=-5498765.432 +s=1.000023 +theta=-1260")
UTM32 = pyproj.Transformer.from_crs("EPSG:4937", "EPSG:25832")
VERTICAL_NOTE = ("EPSG method 1046 (PROJ vertoffset): elevation = H + dh + slope_n rho0 "
                 "(lat - origin_lat) + slope_e nu0 (lon - origin_lon) cos(lat), H = h (or h - "
                 "N with a geoid)")


def lat_lon_h(n=12, seed=3):
    rng = np.random.default_rng(seed)
    return (50.11 + rng.uniform(-0.009, 0.009, n), 8.68 + rng.uniform(-0.014, 0.014, n),
            150.0 + rng.uniform(-25.0, 25.0, n))


def tables(lat, lon, h, z_shift=None, noise=0.003, seed=3, names=None, level=False, **kw):
    """GNSS points and their grid by PROJ's truth pipeline plus noise; ``z_shift`` adds
    to the elevations; ``level``: elevations h - 47.3 without slopes."""
    rng = np.random.default_rng(seed + 100)
    grid = np.column_stack(TRUTH.transform(lat, lon, h)) + rng.normal(0.0, noise,
                                                                      (len(lat), 3))
    if level:
        grid[:, 2] = h - 47.3 + rng.normal(0.0, noise, len(lat))
    if z_shift is not None:
        grid[:, 2] += z_shift
    names = names or [f"P{k}" for k in range(len(lat))]
    gnss = PointSet.from_array(np.column_stack([lat, lon, h]), names=names, label="gnss",
                               **kw.get("gnss", {}))
    return gnss, PointSet.from_array(grid, names=names, label="grid", **kw.get("grid", {}))


def roundtrip(result):
    return json.loads(json.dumps(result.to_dict()))


# ---------------------------------------------------------------------- the references
def radii(lat0, a=GRS80_A, rf=GRS80_RF):
    """Meridian and prime-vertical radii of curvature at lat0."""
    f = 1.0 / rf
    e2 = f * (2.0 - f)
    w = 1.0 - e2 * np.sin(np.radians(lat0)) ** 2
    return a * (1.0 - e2) / w ** 1.5, a / np.sqrt(w)


def horizontal_lsq(lat, lon, grid_xy):
    """The plane Helmert x = a E - b N + tx, y = b E + a N + ty on PROJ's UTM 32 points
    (centred for the conditioning), its values and standard deviations."""
    E, N = UTM32.transform(lat, lon)
    E0, N0 = E.mean(), N.mean()
    x0, y0 = grid_xy.mean(axis=0)
    e, nn = E - E0, N - N0
    n = len(e)
    A = np.zeros((2 * n, 4))
    A[0::2] = np.column_stack([e, -nn, np.ones(n), np.zeros(n)])
    A[1::2] = np.column_stack([nn, e, np.zeros(n), np.ones(n)])
    obs = (grid_xy - [x0, y0]).reshape(-1)
    p, *_ = np.linalg.lstsq(A, obs, rcond=None)
    v = obs - A @ p
    dof = 2 * n - 4
    s0 = np.sqrt(v @ v / dof)
    C = s0 ** 2 * np.linalg.inv(A.T @ A)
    a, b, tc, uc = p
    s = np.hypot(a, b)
    grads = {"tx": [-E0, N0, 1, 0], "ty": [-N0, -E0, 0, 1], "scale": [a / s, b / s, 0, 0],
             "angle_deg": np.degrees([-b / s ** 2, a / s ** 2, 0, 0])}
    grads["ds_ppm"] = np.array(grads["scale"]) * 1e6
    values = {"tx": tc + x0 - a * E0 + b * N0, "ty": uc + y0 - b * E0 - a * N0,
              "scale": s, "angle_deg": float(np.degrees(np.arctan2(b, a))),
              "ds_ppm": (s - 1.0) * 1e6}
    std = {k: float(np.sqrt(np.array(g) @ C @ np.array(g))) for k, g in grads.items()}
    return {"values": values, "std": std, "sigma0": s0, "dof": dof,
            "residuals": grid_xy - (np.column_stack([obs[0::2] - v[0::2], obs[1::2] - v[1::2]])
                                    + [x0, y0]),
            "predict": lambda la, lo: np.column_stack(UTM32.transform(la, lo)) @ np.array(
                [[a, b], [-b, a]]) + [values["tx"], values["ty"]]}


def vertical_lsq(lat, lon, h, z, mode="plane", w=None, alpha0=0.001, beta0=0.8):
    """EPSG 1046 by weighted least squares, with the per-point statistics of the test's
    own: redundancy, w (a posteriori), MDB, the point test."""
    n = len(lat)
    w = np.ones(n) if w is None else np.asarray(w, dtype=float)
    lat0, lon0 = np.average(lat, weights=w), np.average(lon, weights=w)
    rho, nu = radii(lat0)

    def design(la, lo):
        full = np.column_stack([np.ones(len(la)), rho * np.radians(la - lat0),
                                nu * np.radians(lo - lon0) * np.cos(np.radians(la))])
        return full if mode == "plane" else full[:, :1]

    A = design(lat, lon)
    y = z - h
    Nm = A.T @ (A * w[:, None])
    theta = np.linalg.solve(Nm, A.T @ (w * y))
    v = y - A @ theta
    p = A.shape[1]
    dof = n - p
    s0 = np.sqrt(np.sum(w * v * v) / dof)
    Ninv = np.linalg.inv(Nm)
    C = s0 ** 2 * Ninv
    qvv = 1.0 / w - np.einsum("ij,jk,ik->i", A, Ninv, A)
    red = w * qvv
    full = np.zeros(3)
    full[:p] = theta
    Cf = np.zeros((3, 3))
    Cf[:p, :p] = C
    lam0 = (stats.norm.ppf(1 - alpha0 / 2) + stats.norm.ppf(beta0)) ** 2
    t = stats.t.ppf(1 - alpha0 / 2, dof - 1)
    omega_k = v * v / qvv
    omega = np.sum(w * v * v)
    rest = np.where(dof > 1, (omega - omega_k) / max(dof - 1, 1), np.nan)
    return {
        "theta": theta, "origin": (lat0, lon0), "residuals": v, "dof": dof, "sigma0": s0,
        "C": C, "design": design,
        "values": {"dh": full[0], "slope_lat_arcsec": full[1] * ARCSEC_PER_RAD,
                   "slope_lon_arcsec": full[2] * ARCSEC_PER_RAD, "slope_n_ppm": full[1] * 1e6,
                   "slope_e_ppm": full[2] * 1e6},
        "std": {"dh": np.sqrt(Cf[0, 0]), "slope_lat_arcsec": np.sqrt(Cf[1, 1]) * ARCSEC_PER_RAD,
                "slope_lon_arcsec": np.sqrt(Cf[2, 2]) * ARCSEC_PER_RAD,
                "slope_n_ppm": np.sqrt(Cf[1, 1]) * 1e6, "slope_e_ppm": np.sqrt(Cf[2, 2]) * 1e6},
        "cov_ppm": (np.diag([1.0, 1e6, 1e6]) @ Cf @ np.diag([1.0, 1e6, 1e6]))[:p, :p],
        "redundancy": red, "w": v / (s0 * np.sqrt(qvv)),
        "mdb": s0 * np.sqrt(lam0 / (w * red)),
        "point_statistic": omega_k / rest,
        "point_critical": stats.f.ppf(1 - alpha0, 1, dof - 1),
        "tau_critical": np.sqrt(dof) * t / np.sqrt(dof - 1 + t * t),
    }


# ---------------------------------------------------------------------- a plane calibration
@pytest.fixture(scope="module")
def plane():
    """12 common points, a GNSS point and a grid point alone, limits on scale and slope."""
    lat, lon, h = lat_lon_h()
    gnss, grid = tables(lat, lon, h)
    gnss_all = PointSet.from_array(np.vstack([gnss.coords, [[50.112, 8.683, 140.0]]]),
                                   names=[*gnss.names, "X1"], label="gnss")
    grid_all = PointSet.from_array(np.vstack([grid.coords, [[477500.0, 5552000.0, 100.0]]]),
                                   names=[*grid.names, "Y1"], label="grid")
    result = fit_site(gnss_all, grid_all, crs="EPSG:4937", projection="EPSG:25832",
                      max_scale_ppm=100.0, max_slope_ppm=5.0)
    return {"lat": lat, "lon": lon, "h": h, "gnss": gnss, "grid": grid, "result": result,
            "data": roundtrip(result), "H": horizontal_lsq(lat, lon, grid.coords[:, :2]),
            "V": vertical_lsq(lat, lon, h, grid.coords[:, 2])}


def close(got, want, rel=1e-7, abs_=1e-9):
    assert got == pytest.approx(want, rel=rel, abs=abs_)


def test_the_horizontal_block_is_the_plane_helmert_of_the_projected_points(plane):
    H, block = plane["H"], plane["data"]["horizontal"]
    assert set(block) == {"tx", "ty", "rotation_deg", "scale", "ds_ppm", "std", "sigma0", "dof",
                          "points", "global_test", "rms_dH", "max_scale_ppm", "note"}
    for key, ref in (("tx", "tx"), ("ty", "ty"), ("rotation_deg", "angle_deg"),
                     ("scale", "scale"), ("ds_ppm", "ds_ppm")):
        close(block[key], H["values"][ref], rel=1e-9, abs_=1e-7)
        close(block["std"][key], H["std"][ref], rel=1e-6, abs_=0)
    assert set(block["std"]) == {"tx", "ty", "rotation_deg", "scale", "ds_ppm"}
    close(block["sigma0"], H["sigma0"], rel=1e-9)
    assert block["dof"] == 2 * 12 - 4 and block["global_test"] is None
    assert block["points"] == 12
    close(block["rms_dH"], np.sqrt(np.mean(np.sum(H["residuals"] ** 2, axis=1))), rel=1e-6)
    assert block["max_scale_ppm"] == {"value": pytest.approx(H["values"]["ds_ppm"], rel=1e-9),
                                      "limit": 100.0, "passed": True}
    assert block["note"] == ("grid = s R(rotation) (E, N) + (tx, ty): E, N the projected "
                             "measured points; rotation counter-clockwise")


def test_the_vertical_block_is_epsg_1046_by_least_squares(plane):
    V, block = plane["V"], plane["data"]["vertical"]
    assert set(block) == {"mode", "dh", "slope_lat_arcsec", "slope_lon_arcsec", "slope_n_ppm",
                          "slope_e_ppm", "origin_lat", "origin_lon", "std", "sigma0", "dof",
                          "points", "global_test", "covariance", "w_critical", "point_critical",
                          "rms_dV", "max_slope_ppm", "max_mdb", "max_mdb_point", "note"}
    assert block["mode"] == "plane"
    for key, want in V["values"].items():
        close(block[key], want, rel=1e-8, abs_=1e-9)
        close(block["std"][key], V["std"][key], rel=1e-7)
    assert set(block["std"]) == set(V["values"])
    assert (block["origin_lat"], block["origin_lon"]) == pytest.approx(V["origin"], rel=1e-14)
    close(block["sigma0"], V["sigma0"], rel=1e-8)
    assert block["dof"] == 12 - 3 and block["global_test"] is None
    assert block["points"] == 12
    assert block["covariance"]["names"] == ["dh", "slope_n_ppm", "slope_e_ppm"]
    np.testing.assert_allclose(block["covariance"]["matrix"], V["cov_ppm"], rtol=1e-6,
                               atol=1e-12)
    close(block["w_critical"], V["tau_critical"], rel=1e-9)
    close(block["point_critical"], V["point_critical"], rel=1e-9)
    close(block["rms_dV"], np.sqrt(np.mean(V["residuals"] ** 2)), rel=1e-7)
    slope = np.hypot(V["values"]["slope_n_ppm"], V["values"]["slope_e_ppm"])
    assert block["max_slope_ppm"] == {"value": pytest.approx(slope, rel=1e-7), "limit": 5.0,
                                      "passed": False}
    assert block["note"] == VERTICAL_NOTE


def test_each_points_vertical_statistics(plane):
    """dV, the redundancy, w, the MDB and the point test of each point's elevation."""
    V, rows = plane["V"], plane["data"]["residuals"]
    assert [r["source"] for r in rows] == [f"P{k}" for k in range(12)]
    np.testing.assert_allclose([r["dz"] for r in rows], V["residuals"], rtol=0, atol=1e-9)
    np.testing.assert_allclose([r["vertical_redundancy"] for r in rows], V["redundancy"],
                               rtol=1e-9)
    np.testing.assert_allclose([r["redundancy"][2] for r in rows], V["redundancy"], rtol=1e-9)
    np.testing.assert_allclose([r["w"][2] for r in rows], V["w"], rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose([r["vertical_standardized"] for r in rows], np.abs(V["w"]),
                               rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose([r["mdb"][2] for r in rows], V["mdb"], rtol=1e-7)
    np.testing.assert_allclose([r["vertical_point_test"]["statistic"] for r in rows],
                               V["point_statistic"], rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose([r["vertical_point_test"]["critical"] for r in rows],
                               V["point_critical"], rtol=1e-9)
    assert [r["vertical_snooping_round"] for r in rows] == [1] * 12


def test_the_json_of_a_site_calibration(plane):
    """The site's own keys: values, residuals, the CRS and axis order, the projection, the
    area of the common points, the points alone, the units, notes and warnings."""
    data, H, V = plane["data"], plane["H"], plane["V"]
    assert data["model"] == "site"
    assert set(data["parameters"]) == {"tx", "ty", "angle_deg", "scale", "ds_ppm", "dh",
                                       "slope_n_ppm", "slope_e_ppm", "slope_lat_arcsec",
                                       "slope_lon_arcsec"}
    assert set(data["std"]) == set(data["parameters"])
    for key in ("tx", "ty", "angle_deg", "scale", "ds_ppm"):
        close(data["parameters"][key], H["values"][key], rel=1e-9, abs_=1e-7)
        close(data["std"][key], H["std"][key], rel=1e-6)
    for key in V["values"]:
        close(data["parameters"][key], V["values"][key], rel=1e-8, abs_=1e-9)
        close(data["std"][key], V["std"][key], rel=1e-7)
    d3 = np.column_stack([H["residuals"], V["residuals"]])
    close(data["sum_sq"], float(np.sum(d3 ** 2)), rel=1e-6)
    close(data["rms"], float(np.sqrt(np.mean(np.sum(d3 ** 2, axis=1)))), rel=1e-6)
    for axis, col in (("x", 0), ("y", 1), ("z", 2)):
        close(data["rms_axes"][axis], float(np.sqrt(np.mean(d3[:, col] ** 2))), rel=1e-6)
    close(data["rms_axes"]["h"], float(np.sqrt(np.mean(np.sum(d3[:, :2] ** 2, axis=1)))),
          rel=1e-6)
    np.testing.assert_allclose([[r["dx"], r["dy"]] for r in data["residuals"]], H["residuals"],
                               rtol=0, atol=1e-7)
    assert data["measured_crs"] == "ETRS89"
    assert data["measured_axis_order"] == "latitude, longitude, height"
    assert data["projection"] == ("+proj=pipeline +step +proj=unitconvert +xy_in=deg "
                                  "+xy_out=rad +step +proj=utm +zone=32 +ellps=GRS80")
    assert data["projection_name"] == "ETRS89 / UTM zone 32N"
    assert data["geoid"] is None and data["geoid_sha256"] is None
    area = data["calibration_area"]
    lat0, lon0 = plane["lat"].mean(), plane["lon"].mean()
    assert (area["lat"], area["lon"]) == pytest.approx((lat0, lon0), rel=1e-14)
    p, p0 = np.radians(plane["lat"]), np.radians(lat0)
    hav = (np.sin((p - p0) / 2) ** 2 + np.cos(p) * np.cos(p0)
           * np.sin(np.radians(plane["lon"] - lon0) / 2) ** 2)
    close(area["radius_m"], float(np.max(2 * 6371008.8 * np.arcsin(np.sqrt(hav)))), rel=1e-9)
    assert data["matrix_4x4_note"] == ("matrix_4x4 and inverse act on the projected points "
                                       "(E, N); proj_string goes from the measured points as "
                                       "given")
    assert data["check_points"] == [] and data["check_rms"] is None
    assert data["excluded"] == []
    assert data["unmatched_source"] == ["X1"] and data["unmatched_target"] == ["Y1"]
    assert data["units"] == {"measured": "deg", "reference": "m", "results": "m"}
    assert data["warnings"] == []
    assert data["notes"] == ["site calibration: dX, dY, dZ are dE, dN (horizontal "
                             "adjustment) and dV (vertical); the overall sigma0 and dof are "
                             "the horizontal adjustment's"]
    assert data["data_snooping"]["suspect"] is None


def test_the_proj_string_reproduces_the_adjustments(plane):
    """pyproj runs the JSON's pipeline onto the grid the two least squares predict."""
    H, V = plane["H"], plane["V"]
    lat, lon, h = plane["lat"], plane["lon"], plane["h"]
    out = np.column_stack(pyproj.Transformer.from_pipeline(plane["data"]["proj_string"])
                          .transform(lat, lon, h))
    np.testing.assert_allclose(out[:, :2], H["predict"](lat, lon), rtol=0, atol=1e-6)
    np.testing.assert_allclose(out[:, 2], h + V["design"](lat, lon) @ V["theta"], rtol=0,
                               atol=1e-8)


def test_check_points_and_units_given(plane):
    """Points of both tables kept out of the fit are check points: their residuals from
    the two adjustments of the others; the units given are kept."""
    lat, lon, h = plane["lat"], plane["lon"], plane["h"]
    gnss, grid = plane["gnss"], plane["grid"]
    used = list(range(10))
    units = {"measured": "deg", "reference": "m", "results": "m"}
    result = fit_site(gnss.subset(used), grid.subset(used), crs="EPSG:4937",
                      projection="EPSG:25832", every=(gnss, grid), units=dict(units))
    data = roundtrip(result)
    H = horizontal_lsq(lat[:10], lon[:10], grid.coords[:10, :2])
    V = vertical_lsq(lat[:10], lon[:10], h[:10], grid.coords[:10, 2])
    want_xy = grid.coords[10:, :2] - H["predict"](lat[10:], lon[10:])
    want_z = grid.coords[10:, 2] - (h[10:] + V["design"](lat[10:], lon[10:]) @ V["theta"])
    rows = data["check_points"]
    assert [r["source"] for r in rows] == ["P10", "P11"]
    np.testing.assert_allclose([[r["dx"], r["dy"], r["dz"]] for r in rows],
                               np.column_stack([want_xy, want_z]), rtol=0, atol=1e-6)
    d = np.column_stack([want_xy, want_z])
    close(data["check_rms"], float(np.sqrt(np.mean(np.sum(d ** 2, axis=1)))), rel=1e-5)
    assert data["units"] == units


def test_a_longitude_first_crs_writes_its_axis_order():
    lat, lon, h = lat_lon_h()
    gnss, grid = tables(lat, lon, h)
    gnss = PointSet.from_array(gnss.coords[:, [1, 0, 2]], names=gnss.names)
    data = roundtrip(fit_site(gnss, grid, crs="OGC:CRS84h", projection="EPSG:32632"))
    assert data["measured_axis_order"] == "longitude, latitude, height"
    assert data["measured_crs"] == "WGS 84 longitude-latitude-height"


# ---------------------------------------------------------------------- shift, none, limits
def test_a_shift_is_the_mean_height_difference():
    lat, lon, h = lat_lon_h()
    gnss, grid = tables(lat, lon, h)
    result = fit_site(gnss, grid, crs="EPSG:4937", projection="EPSG:25832", vertical="shift",
                      max_slope_ppm=1.0)
    block = roundtrip(result)["vertical"]
    V = vertical_lsq(lat, lon, h, grid.coords[:, 2], mode="shift")
    close(block["dh"], float(np.mean(grid.coords[:, 2] - h)), rel=1e-12)
    assert [block[k] for k in ("slope_lat_arcsec", "slope_lon_arcsec", "slope_n_ppm",
                               "slope_e_ppm")] == [0.0, 0.0, 0.0, 0.0]
    assert block["std"] == {"dh": pytest.approx(V["std"]["dh"], rel=1e-9)}
    assert block["dof"] == 11
    assert block["covariance"] == {"names": ["dh"],
                                   "matrix": [[pytest.approx(V["C"][0, 0], rel=1e-9)]]}
    close(block["w_critical"], V["tau_critical"], rel=1e-9)
    assert block["max_slope_ppm"] == {"value": 0.0, "limit": 1.0, "passed": True}


def test_vertical_none_passes_the_heights_through():
    lat, lon, h = lat_lon_h()
    gnss, grid = tables(lat, lon, h)
    result = fit_site(gnss, grid, crs="EPSG:4937", projection="EPSG:25832", vertical="none")
    data = roundtrip(result)
    assert data["vertical"] == {"mode": "none", "note": "heights pass through unadjusted"}
    assert "dh" not in data["parameters"]
    np.testing.assert_array_equal(result.transform.apply(gnss.coords)[:, 2], h)


def test_four_points_make_a_plane_with_one_redundancy():
    """Four points suffice for a plane (dof 1): finite standard deviations, and with an
    a-priori sigma0 a global test."""
    lat, lon, h = lat_lon_h(4, seed=11)
    gnss, grid = tables(lat, lon, h, seed=11)
    result = fit_site(gnss, grid, crs="EPSG:4937", projection="EPSG:25832",
                      sigma0_apriori=0.003)
    block = roundtrip(result)["vertical"]
    V = vertical_lsq(lat, lon, h, grid.coords[:, 2])
    assert block["dof"] == 1
    close(block["std"]["slope_n_ppm"], V["std"]["slope_n_ppm"], rel=1e-6)
    assert block["global_test"]["dof"] == 1


def test_three_points_make_a_shift_but_no_plane():
    lat, lon, h = lat_lon_h(3, seed=5)
    gnss, grid = tables(lat, lon, h, seed=5)
    fit_site(gnss, grid, crs="EPSG:4937", projection="EPSG:25832", vertical="shift")
    with pytest.raises(InputError) as info:
        fit_site(gnss, grid, crs="EPSG:4937", projection="EPSG:25832")
    assert str(info.value) == ("setting vertical is plane, but there are 3 common points: an "
                               "inclined plane needs at least 4 (3 to determine it, 1 to check "
                               "it); add points or use vertical = shift")
    assert info.value.hint == (("vertical", "shift"),)


def test_an_unknown_vertical_mode_is_refused():
    lat, lon, h = lat_lon_h()
    gnss, grid = tables(lat, lon, h)
    with pytest.raises(InputError) as info:
        fit_site(gnss, grid, crs="EPSG:4937", vertical="tilt")
    assert str(info.value) == "setting vertical is 'tilt': choose one of plane, shift, none"
    assert info.value.hint == (("vertical", "plane"),)


def test_the_default_projection_is_local():
    """A transverse Mercator on the measured ellipsoid at the common points' centre."""
    lat, lon, h = lat_lon_h()
    gnss, grid = tables(lat, lon, h)
    data = roundtrip(fit_site(gnss, grid, crs="EPSG:4937"))
    assert data["projection"] == (
        "+proj=pipeline +step +proj=unitconvert +xy_in=deg +xy_out=rad +step +proj=tmerc "
        f"+lat_0={float(lat.mean())!r} +lon_0={float(lon.mean())!r} +k=1 +x_0=0 +y_0=0 "
        "+a=6378137.0 "
        "+rf=298.257222101")


# ---------------------------------------------------------------------- options and weights
def test_the_levels_and_the_a_priori_sigma0_serve_the_vertical_adjustment():
    """alpha0, beta0 and alpha given, with sigma0 a priori: Baarda's w and the point test
    from the normal and chi-square quantiles, the MDB from lambda0, the global test."""
    lat, lon, h = lat_lon_h()
    gnss, grid = tables(lat, lon, h)
    s0 = 0.003
    result = fit_site(gnss, grid, crs="EPSG:4937", projection="EPSG:25832", alpha0=0.01,
                      beta0=0.9, alpha=0.1, sigma0_apriori=s0)
    data = roundtrip(result)
    block, rows = data["vertical"], data["residuals"]
    V = vertical_lsq(lat, lon, h, grid.coords[:, 2], alpha0=0.01, beta0=0.9)
    close(block["w_critical"], stats.norm.ppf(1 - 0.005), rel=1e-12)
    close(block["point_critical"], stats.chi2.isf(0.01, 1), rel=1e-9)
    lam0 = (stats.norm.ppf(0.995) + stats.norm.ppf(0.9)) ** 2
    np.testing.assert_allclose([r["mdb"][2] for r in rows],
                               s0 * np.sqrt(lam0 / V["redundancy"]), rtol=1e-7)
    np.testing.assert_allclose([r["w"][2] for r in rows],
                               V["residuals"] / (s0 * np.sqrt(V["redundancy"])), rtol=1e-6)
    g = block["global_test"]
    statistic = float(np.sum(V["residuals"] ** 2)) / s0 ** 2
    assert g["statistic"] == pytest.approx(statistic, rel=1e-7) and g["dof"] == 9
    assert g["alpha"] == 0.1
    close(g["lower"], stats.chi2.ppf(0.05, 9), rel=1e-9)
    close(g["upper"], stats.chi2.ppf(0.95, 9), rel=1e-9)


def test_the_default_levels_of_the_vertical_adjustment():
    """alpha0 0.001 and beta0 0.80 when not given: lambda0 of the MDB."""
    lat, lon, h = lat_lon_h()
    gnss, grid = tables(lat, lon, h)
    rows = roundtrip(fit_site(gnss, grid, crs="EPSG:4937", projection="EPSG:25832",
                              alpha0=0.001))["residuals"]
    V = vertical_lsq(lat, lon, h, grid.coords[:, 2])
    np.testing.assert_allclose([r["mdb"][2] for r in rows], V["mdb"], rtol=1e-7)


SIGMA_M = np.array([0.004, 0.01, 0.006, 0.02, 0.005, 0.008, 0.012, 0.004, 0.03, 0.006,
                    0.009, 0.005])
SIGMA_RZ = np.array([0.002, 0.004, 0.01, 0.003, 0.02, 0.002, 0.005, 0.008, 0.003, 0.004,
                     0.006, 0.015])


def weighted_job(gnss_sigmas=SIGMA_M, grid_sigmas="per-axis", **fit_options):
    lat, lon, h = lat_lon_h()
    kw = {}
    if gnss_sigmas is not None:
        kw["gnss"] = {"sigmas": gnss_sigmas}
    if isinstance(grid_sigmas, str):
        kw["grid"] = {"sigmas": np.column_stack([np.full(12, 0.003), np.full(12, 0.003),
                                                 SIGMA_RZ])}
    elif grid_sigmas is not None:
        kw["grid"] = {"sigmas": grid_sigmas}
    gnss, grid = tables(lat, lon, h, **kw)
    result = fit_site(gnss, grid, crs="EPSG:4937", projection="EPSG:25832", **fit_options)
    return lat, lon, h, grid, roundtrip(result)


def check_vertical(data, V):
    block = data["vertical"]
    for key, want in V["values"].items():
        close(block[key], want, rel=1e-7, abs_=1e-9)
        close(block["std"][key], V["std"][key], rel=1e-6)
    assert (block["origin_lat"], block["origin_lon"]) == pytest.approx(V["origin"], rel=1e-13)
    close(block["sigma0"], V["sigma0"], rel=1e-7)


def test_both_tables_sigmas_weigh_the_heights():
    """w = 1 / (sigma_gnss^2 + sigma_z^2): the weighted centre is the slopes' origin."""
    lat, lon, h, grid, data = weighted_job()
    w = 1.0 / (SIGMA_M ** 2 + SIGMA_RZ ** 2)
    check_vertical(data, vertical_lsq(lat, lon, h, grid.coords[:, 2], w=w))


def test_one_sigma_per_grid_point_weighs_its_height():
    lat, lon, h, grid, data = weighted_job(grid_sigmas=SIGMA_RZ)
    w = 1.0 / (SIGMA_M ** 2 + SIGMA_RZ ** 2)
    check_vertical(data, vertical_lsq(lat, lon, h, grid.coords[:, 2], w=w))


def test_the_grids_sigmas_alone_weigh_the_heights():
    lat, lon, h, grid, data = weighted_job(gnss_sigmas=None, grid_sigmas=SIGMA_RZ)
    check_vertical(data, vertical_lsq(lat, lon, h, grid.coords[:, 2], w=1.0 / SIGMA_RZ ** 2))


def test_use_weights_false_leaves_the_heights_unweighted():
    lat, lon, h, grid, data = weighted_job(use_weights=False)
    check_vertical(data, vertical_lsq(lat, lon, h, grid.coords[:, 2]))


def test_an_outlier_threshold_flags_the_heights_beyond_it():
    """Flags where |w| > threshold (the test's own w), strictly."""
    lat, lon, h = lat_lon_h()
    gnss, grid = tables(lat, lon, h)
    V = vertical_lsq(lat, lon, h, grid.coords[:, 2])
    order = np.sort(np.abs(V["w"]))
    threshold = float((order[-3] + order[-4]) / 2)
    result = fit_site(gnss, grid, crs="EPSG:4937", projection="EPSG:25832",
                      outlier_threshold=threshold)
    np.testing.assert_array_equal(result.vertical_fit.outliers, np.abs(V["w"]) > threshold)
    assert result.vertical_fit.outliers.sum() == 3
    # a threshold equal to a point's own statistic does not flag it
    exact = float(result.vertical_fit.standardized[int(np.argmax(np.abs(V["w"])))])
    again = fit_site(gnss, grid, crs="EPSG:4937", projection="EPSG:25832",
                     outlier_threshold=exact)
    assert again.vertical_fit.outliers.sum() == 0


def test_an_untestable_height_is_never_flagged_by_a_threshold():
    """Four points on one line and one off it: the off-line point alone carries the
    slope across, its redundancy is 0 and its w unknown; a threshold below 1 leaves it."""
    lat = np.array([50.100, 50.105, 50.110, 50.115, 50.108])
    lon = np.array([8.680, 8.680, 8.680, 8.680, 8.690])
    h = np.array([150.0, 160.0, 140.0, 155.0, 150.0])
    gnss, grid = tables(lat, lon, h)
    result = fit_site(gnss, grid, crs="EPSG:4937", projection="EPSG:25832",
                      outlier_threshold=0.5)
    v = result.vertical_fit
    assert v.redundancy[4] == pytest.approx(0.0, abs=1e-9) and np.isnan(v.standardized[4])
    assert not v.outliers[4]


# ---------------------------------------------------------------------- data snooping
def test_snooping_goes_on_while_three_heights_remain():
    """A shift of five points, two of them 10 m and 0.1 m off: round 1 flags the first,
    round 2 the second, round 3 tests the three left (dof 2) and rejects none."""
    lat, lon, h = lat_lon_h(5, seed=7)
    gnss, grid = tables(lat, lon, h, noise=1e-4, seed=7, level=True,
                        z_shift=np.array([10.0, 0.1, 0.0, 0.0, 0.0]))
    result = fit_site(gnss, grid, crs="EPSG:4937", projection="EPSG:25832", vertical="shift")
    v = result.vertical_fit
    assert v.outliers.tolist() == [True, True, False, False, False]
    assert v.snooping_round.tolist() == [1, 2, 3, 3, 3]
    # round 3's point test: F(1, dof - 1) of the three left, dof 2
    np.testing.assert_allclose(v.point_test_critical[2:], stats.f.ppf(0.999, 1, 1), rtol=1e-9)


def test_snooping_stops_where_the_rest_would_lie_on_one_line():
    """Eight heights nearly on one line (1.5 m across 2 km) and one 500 m off it, 100 m
    too high: flagged in round 1, but the eight left cannot carry a plane, so snooping
    ends with round 1."""
    lat = 50.10 + np.linspace(0.0, 0.018, 8)
    lon = 8.68 + np.array([0.0, 1.0, -1.0, 0.5, -0.5, 1.0, -1.0, 0.0]) * 1e-5
    lat, lon = np.append(lat, 50.109), np.append(lon, 8.687)
    h = 150.0 + np.arange(9.0)
    gnss, grid = tables(lat, lon, h, noise=1e-3, seed=2, level=True,
                        z_shift=np.r_[np.zeros(8), 100.0])
    result = fit_site(gnss, grid, crs="EPSG:4937", projection="EPSG:25832")
    v = result.vertical_fit
    assert v.outliers.tolist() == [False] * 8 + [True]
    assert v.snooping_round.tolist() == [1] * 9


# ---------------------------------------------------------------------- geometry and units
def test_nearly_collinear_points_give_the_weak_plane_warning():
    """Spread across 0.008 of the spread along: kept, with the warning naming the
    extents."""
    lat = 50.10 + np.linspace(0.0, 0.018, 6)
    lon = 8.68 + np.array([0.0, 1.0, -1.0, 1.0, -1.0, 0.0]) * 1e-4
    h = 150.0 + np.arange(6.0)
    gnss, grid = tables(lat, lon, h, noise=1e-3)
    result = fit_site(gnss, grid, crs="EPSG:4937", projection="EPSG:25832")
    weak = [w for w in result.warnings if w.startswith("weak geometry")]
    assert len(weak) == 1 and None not in result.warnings
    u, v = SlopeGeometry.about(lat, lon, GRS80_A, GRS80_RF).arms(lat, lon)
    pc = np.column_stack([u, v]) - np.column_stack([u, v]).mean(axis=0)
    d = np.linalg.svd(pc, full_matrices=False)[2]
    along, across = np.ptp(pc @ d.T, axis=0)
    assert weak[0] == (f"weak geometry: the common points lie nearly on one line in plan "
                       f"({across:.3g} m across it, {along:,.0f} m along it), so the inclined "
                       "plane's slope across that line is poorly determined; add points off "
                       "the line, or use vertical = shift")


def test_elevations_in_feet_beside_heights_in_metres_are_warned_of():
    lat, lon, h = lat_lon_h()
    gnss, grid = tables(lat, lon, h)
    feet = PointSet.from_array(np.column_stack([grid.coords[:, :2], h / 0.3048 + 12.0]),
                               names=grid.names)
    result = fit_site(gnss, feet, crs="EPSG:4937", projection="EPSG:25832")
    mix = [w for w in result.warnings if w.startswith("the grid's elevations follow")]
    assert len(mix) == 1 and mix[0].startswith(
        "the grid's elevations follow the heights times 3.28084 (metres to feet) with RMS dV ")


# ---------------------------------------------------------------------- matching and names
def test_names_differing_in_case_pair_only_when_asked():
    lat, lon, h = lat_lon_h()
    gnss, grid = tables(lat, lon, h)
    lower = PointSet.from_array(grid.coords, names=[n.lower() for n in grid.names])
    with pytest.raises((InputError, MatchError, GeometryError)):
        fit_site(gnss, lower, crs="EPSG:4937", projection="EPSG:25832")
    result = fit_site(gnss, lower, crs="EPSG:4937", projection="EPSG:25832", ignore_case=True)
    assert result.n_common == 12


def test_free_matching_pairs_points_of_other_names():
    """Grid points named otherwise (and shuffled) are paired by their layout."""
    lat, lon, h = lat_lon_h()
    gnss, grid = tables(lat, lon, h)
    order = np.random.default_rng(1).permutation(12)
    other = PointSet.from_array(grid.coords[order], names=[f"G{k}" for k in order])
    result = fit_site(gnss, other, crs="EPSG:4937", projection="EPSG:25832", match="free")
    data = roundtrip(result)
    assert sorted((r["source"], r["target"]) for r in data["residuals"]) == sorted(
        (f"P{k}", f"G{k}") for k in range(12))


def test_free_matching_takes_the_tolerance_given():
    lat, lon, h = lat_lon_h()
    gnss, grid = tables(lat, lon, h)
    other = PointSet.from_array(grid.coords, names=[f"G{k}" for k in range(12)])
    with pytest.raises(MatchError):
        fit_site(gnss, other, crs="EPSG:4937", projection="EPSG:25832", match="free",
                 tolerance=1e-6)


def test_the_callers_notes_are_kept():
    lat, lon, h = lat_lon_h()
    gnss, grid = tables(lat, lon, h)
    result = fit_site(gnss, grid, crs="EPSG:4937", projection="EPSG:25832",
                      notes=["rows 4 and 9 not read"])
    assert "rows 4 and 9 not read" in result.notes


def test_a_mirrored_grid_is_refused_as_latitude_and_longitude_swapped():
    lat, lon, h = lat_lon_h()
    gnss, grid = tables(lat, lon, h)
    mirrored = PointSet.from_array(grid.coords[:, [1, 0, 2]], names=grid.names)
    with pytest.raises(InputError) as info:
        fit_site(gnss, mirrored, crs="EPSG:4937", projection="EPSG:25832")
    assert str(info.value) == (
        "gnss: the projected measured points are a mirror image of the grid: latitude and "
        "longitude look swapped; setting measured_crs = ETRS89 holds latitude, longitude, "
        "height, in this column order or by the headers lat, lon, h (or the grid's x and y "
        "are swapped: x = easting, y = northing)")
    assert info.value.hint == (("measured_crs", None),)


def test_a_mirrored_grid_names_a_longitude_first_order():
    lat, lon, h = lat_lon_h()
    gnss, grid = tables(lat, lon, h)
    lonlat = PointSet.from_array(gnss.coords[:, [1, 0, 2]], names=gnss.names, label="gnss")
    mirrored = PointSet.from_array(grid.coords[:, [1, 0, 2]], names=grid.names)
    with pytest.raises(InputError) as info:
        fit_site(lonlat, mirrored, crs="OGC:CRS84h", projection="EPSG:32632")
    assert "holds longitude, latitude, height, in this column order" in str(info.value)


# ---------------------------------------------------------------------- vertical.py
def test_the_slopes_lever_arms():
    """rho0 (lat - lat0) north and nu0 (lon - lon0) cos(lat) east, radians."""
    g = SlopeGeometry(50.0, 8.0, GRS80_A, GRS80_RF)
    lat, lon = np.array([50.01, 49.98]), np.array([8.02, 7.97])
    rho, nu = radii(50.0)
    u, v = g.arms(lat, lon)
    np.testing.assert_allclose(u, rho * np.radians(lat - 50.0), rtol=1e-12)
    np.testing.assert_allclose(v, nu * np.radians(lon - 8.0) * np.cos(np.radians(lat)),
                               rtol=1e-12)


def test_the_weighted_centre_is_the_slopes_origin():
    lat, lon = np.array([50.0, 50.02, 50.01]), np.array([8.0, 8.0, 8.03])
    w = np.array([1.0, 3.0, 6.0])
    g = SlopeGeometry.about(lat, lon, GRS80_A, GRS80_RF, w)
    assert (g.lat0, g.lon0) == pytest.approx((np.average(lat, weights=w),
                                              np.average(lon, weights=w)), rel=1e-14)


def test_the_vertical_models_residuals_and_design():
    """misclosure - A (theta0 + theta); a shift's design is the column of ones."""
    u, v = np.array([1.0, -2.0, 3.0]), np.array([4.0, 5.0, -6.0])
    param = VerticalParametrization((u, v), [0.1, 0.2, 0.3], "plane", [0.5, 1e-3, -2e-3])
    theta = np.array([0.25, 1e-3, 1e-3])
    A = np.column_stack([np.ones(3), u, v])
    np.testing.assert_allclose(param.residuals(theta)[:, 0],
                               [0.1, 0.2, 0.3] - A @ ([0.5, 1e-3, -2e-3] + theta), rtol=1e-12)
    shift = VerticalParametrization((u, v), [0.1, 0.2, 0.3], "shift", [0.5])
    np.testing.assert_array_equal(shift.design(shift.pc), np.ones((3, 1)))


def test_solve_is_the_weighted_least_squares():
    rng = np.random.default_rng(4)
    u, v = rng.uniform(-500, 500, 8), rng.uniform(-500, 500, 8)
    y = 0.3 + 2e-5 * u - 1e-5 * v + rng.normal(0, 0.01, 8)
    w = rng.uniform(0.5, 4.0, 8)
    A = np.column_stack([np.ones(8), u, v])
    want = np.linalg.solve(A.T @ (A * w[:, None]), A.T @ (w * y))
    np.testing.assert_allclose(solve((u, v), y, w, "plane"), want, rtol=1e-9)
    np.testing.assert_allclose(solve((u, v), y, w, "shift"), [np.average(y, weights=w)],
                               rtol=1e-12)


def test_reported_values_standard_deviations_and_covariance():
    """Slopes in arc-seconds (206264.8" a radian) and ppm, their standard deviations, the
    covariance of (dh, slope_n_ppm, slope_e_ppm)."""
    theta = np.array([-47.3, 1.2e-5, -8.5e-6])
    cov = np.array([[4e-6, 1e-12, -2e-12], [1e-12, 9e-14, 1e-15], [-2e-12, 1e-15, 1.6e-13]])
    values, std, C = reported(theta, cov, "plane")
    assert values == pytest.approx({"dh": -47.3, "slope_lat_arcsec": 1.2e-5 * ARCSEC_PER_RAD,
                                    "slope_lon_arcsec": -8.5e-6 * ARCSEC_PER_RAD,
                                    "slope_n_ppm": 12.0, "slope_e_ppm": -8.5}, rel=1e-12)
    assert std == pytest.approx({"dh": 2e-3, "slope_lat_arcsec": 3e-7 * ARCSEC_PER_RAD,
                                 "slope_lon_arcsec": 4e-7 * ARCSEC_PER_RAD,
                                 "slope_n_ppm": 0.3, "slope_e_ppm": 0.4}, rel=1e-9)
    S = np.diag([1.0, 1e6, 1e6])
    np.testing.assert_allclose(C, S @ cov @ S, rtol=1e-12)


def test_reported_shift_and_unknown_covariance():
    values, std, C = reported(np.array([2.5]), np.array([[0.0]]), "shift")
    assert values == {"dh": 2.5, "slope_lat_arcsec": 0.0, "slope_lon_arcsec": 0.0,
                      "slope_n_ppm": 0.0, "slope_e_ppm": 0.0}
    assert std == {"dh": 0.0}
    values, std, C = reported(np.array([2.5]), None, "shift")
    assert np.isnan(std["dh"]) and np.isnan(C).all() and C.shape == (3, 3)
    # a variance that rounding made negative is unknown, not 0
    _, std, _ = reported(np.array([2.5, 0.0, 0.0]), np.diag([-1e-20, 0.25e-12, 1e-12]),
                         "plane")
    assert np.isnan(std["dh"]) and std["slope_n_ppm"] == pytest.approx(0.5, rel=1e-12)
    assert reported(np.zeros(0), None, "none")[1] == {}


def arms_of(u, v):
    return np.asarray(u, dtype=float), np.asarray(v, dtype=float)


def test_points_exactly_on_one_meridian_are_refused():
    u, v = arms_of([-500.0, -100.0, 200.0, 600.0], [0.0, 0.0, 0.0, 0.0])
    with pytest.raises(GeometryError) as info:
        plane_geometry((u, v), None)
    assert str(info.value) == ("setting vertical is plane, but the 4 common points lie on or "
                               "near one line in plan (0 m across it, 1,100 m along it), so the "
                               "inclined plane's slope across that line is not determined; add "
                               "points off the line, or use vertical = shift")
    assert info.value.hint == (("vertical", "shift"),)


def test_the_refusal_writes_a_tiny_spread_across_to_four_decimals():
    """Points placed symmetrically about the line, so that its direction is the u axis."""
    for across, shown in ((4e-5, "0"), (0.55, "0.55")):
        u, v = arms_of([-600.0, -200.0, 200.0, 600.0], [0.0, across, across, 0.0])
        with pytest.raises(GeometryError) as info:
            plane_geometry((u, v), None)
        assert f"({shown} m across it, 1,200 m along it)" in str(info.value)


def test_weights_decide_whether_points_span_a_plane():
    """Five points on a line and one 300 m off it: unweighted a plane; with the off-line
    point weighing a millionth of the others, on one line."""
    u, v = arms_of([-1000.0, -500.0, 0.0, 500.0, 1000.0, 0.0], [0, 0, 0, 0, 0, 300.0])
    assert plane_geometry((u, v), None) is None
    with pytest.raises(GeometryError):
        plane_geometry((u, v), np.array([1.0, 1.0, 1.0, 1.0, 1.0, 1e-6]))


def test_plane_geometry_bounds():
    """Singular values across / along of 0.00053: refused (below 0.001); 0.0053: weak
    (below 0.01); 0.11: fine."""
    base = np.array([-1000.0, -500.0, 0.0, 500.0, 1000.0])
    for across, outcome in ((0.5, "refused"), (5.0, "weak"), (100.0, None)):
        u, v = arms_of(base, [0.0, across, -across, across, 0.0])
        if outcome == "refused":
            with pytest.raises(GeometryError):
                plane_geometry((u, v), None)
        else:
            got = plane_geometry((u, v), None)
            assert (got is not None and got.startswith("weak geometry")) == (outcome == "weak")


def mix_up_job(n=12, factor=1.0 / 0.3048, spread=50.0, mode="plane"):
    rng = np.random.default_rng(9)
    u, v = rng.uniform(-800, 800, n), rng.uniform(-800, 800, n)
    h = 150.0 + rng.uniform(-spread / 2, spread / 2, n)
    return (u, v), h, factor * h + 5.0 + rng.normal(0, 1e-4, n), mode


def test_the_unit_mix_up_warning_names_the_factor_and_both_rms():
    arms, h, z, mode = mix_up_job()
    got = height_unit_mix_up(arms, h, z, mode)
    A = np.column_stack([np.ones(12), *arms])
    plain = (z - h) - A @ np.linalg.lstsq(A, z - h, rcond=None)[0]
    B = np.column_stack([h, A])
    th = np.linalg.lstsq(B, z, rcond=None)[0]
    scaled = z - B @ th
    rp, rs = np.sqrt(np.mean(plain ** 2)), np.sqrt(np.mean(scaled ** 2))
    assert got == (f"the grid's elevations follow the heights times {th[0]:.6g} (metres to "
                   f"feet) with RMS dV {rs:.3g}, against {rp:.3g} without that factor: give "
                   "the heights and the elevations in one unit")


@pytest.mark.parametrize("factor, what", [(0.3048, "feet to metres"),
                                          (3937.0 / 1200.0, "metres to US survey feet"),
                                          (3.29, "metres to feet")])
def test_the_unit_mix_up_names_the_nearest_unit_ratio(factor, what):
    """The ratio nearest k (in log); k within 1 % of it (3.29 is 0.28 % off 3.28084)."""
    got = height_unit_mix_up(*mix_up_job(factor=factor))
    assert got is not None and f"({what})" in got


@pytest.mark.parametrize("factor", [2.0, 1.0])
def test_no_mix_up_warning_without_a_unit_ratio(factor):
    assert height_unit_mix_up(*mix_up_job(factor=factor)) is None


def test_the_unit_mix_up_needs_two_points_more_than_parameters_and_some_relief():
    """Plane: 5 points are enough, 4 are not; heights within half a metre are enough,
    heights all alike are not."""
    assert height_unit_mix_up(*mix_up_job(n=5)) is not None
    assert height_unit_mix_up(*mix_up_job(n=4)) is None
    assert height_unit_mix_up(*mix_up_job(spread=0.5)) is not None
    arms, h, z, mode = mix_up_job()
    assert height_unit_mix_up(arms, np.full(12, 150.0), z, mode) is None


@pytest.mark.parametrize("empty", ["gnss", "grid"])
def test_an_empty_table_is_refused_even_with_the_pairs_given(empty):
    lat, lon, h = lat_lon_h()
    gnss, grid = tables(lat, lon, h)
    none = PointSet.from_array(np.zeros((0, 3)), names=[], label=empty)
    tables_ = (none, grid) if empty == "gnss" else (gnss, none)
    pairs = Pairing(np.zeros(0, dtype=int), np.zeros(0, dtype=int), [])
    with pytest.raises(InputError) as info:
        fit_site(*tables_, crs="EPSG:4937", projection="EPSG:25832", pairing=pairs)
    assert str(info.value) == (f"{empty}: the table has no point to fit: give points, or mark "
                               "the points to fit Use = Y")


@pytest.mark.parametrize("crs, projection", [("EPSG:4937", "EPSG:25832"),
                                             ("OGC:CRS84h", "EPSG:32632")])
def test_columns_titled_lat_lon_go_into_the_crs_axis_order(crs, projection):
    """x the latitude, y the longitude by their titles, whichever order the CRS holds."""
    lat, lon, h = lat_lon_h()
    gnss, grid = tables(lat, lon, h)
    titled = PointSet(names=gnss.names, coords=gnss.coords, lat_lon_titled=True)
    result = fit_site(titled, grid, crs=crs, projection=projection)
    H = horizontal_lsq(lat, lon, grid.coords[:, :2])
    close(result.plane.values["ds_ppm"], H["values"]["ds_ppm"], rel=1e-6)


def test_distance_matching_starts_from_the_known_pairs():
    """Grid points under other names, four given as known pairs: distance matching pairs
    the rest."""
    lat, lon, h = lat_lon_h()
    gnss, grid = tables(lat, lon, h)
    renamed = PointSet.from_array(grid.coords, names=[f"A{k}" for k in range(12)])
    result = fit_site(gnss, renamed, crs="EPSG:4937", projection="EPSG:25832",
                      match="distance", known=[(f"P{k}", f"A{k}") for k in range(4)])
    assert sorted((r["source"], r["target"]) for r in roundtrip(result)["residuals"]) == \
        sorted((f"P{k}", f"A{k}") for k in range(12))


def about_centre(coords, scale=1.0, degrees=0.0):
    c = coords.copy()
    m = c[:, :2].mean(axis=0)
    a = np.radians(degrees)
    R = scale * np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    c[:, :2] = m + (c[:, :2] - m) @ R.T
    return c


# a grid changed, the option that forbids the change, and the start of the refusal
HELD_BY_MATCHING = [
    ({"scale": 1.5}, {"fixed_scale": 1.0}, "free matching found no 4 measured points whose "
                                           "distances agree with 4 reference points"),
    ({"degrees": 30.0}, {"locked": ("rz",)}, "free matching found measured points whose "
                                             "distances agree with reference points, but no "
                                             "helmert2d transformation holds them together")]


@pytest.mark.parametrize("change, option, message", HELD_BY_MATCHING)
def test_free_matching_keeps_the_fixed_scale_and_the_locked_rotation(change, option, message):
    """A grid 1.5 times larger (30 degrees turned) has no consensus when the scale is
    held at 1 (the rotation locked): matching itself holds them, not the fit after it."""
    lat, lon, h = lat_lon_h()
    gnss, grid = tables(lat, lon, h)
    other = PointSet.from_array(about_centre(grid.coords, **change),
                                names=[f"G{k}" for k in range(12)])
    with pytest.raises(MatchError) as info:
        fit_site(gnss, other, crs="EPSG:4937", projection="EPSG:25832", match="free",
                 **option)
    assert str(info.value).startswith(message)


def test_a_geoid_reduces_the_heights_before_the_vertical_adjustment(tmp_path):
    """A grid of N = 47.5 m: the offset is that of h - N, and the grid's SHA-256 is kept."""
    path = tmp_path / "geoid.gtx"
    with open(path, "wb") as f:
        f.write(struct.pack(">4d2i", 49.0, 7.0, 0.5, 0.5, 5, 7))
        f.write(np.full(35, 47.5, dtype=">f4").tobytes())
    lat, lon, h = lat_lon_h()
    gnss, grid = tables(lat, lon, h)
    data = roundtrip(fit_site(gnss, grid, crs="EPSG:4937", projection="EPSG:25832",
                              geoid=str(path)))
    V = vertical_lsq(lat, lon, h - 47.5, grid.coords[:, 2])
    close(data["vertical"]["dh"], V["values"]["dh"], rel=1e-9)
    close(data["vertical"]["slope_n_ppm"], V["values"]["slope_n_ppm"], rel=1e-7)
    assert data["geoid"] == "geoid.gtx"  # by its name: no path of this machine
    assert data["geoid_sha256"] == hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.mark.parametrize("value, limit, passed", [(2.0, 2.0, True), (-2.0, 2.0, True),
                                                  (2.0000001, 2.0, False), (-3.5, 2.0, False),
                                                  (0.0, 0.0, True)])
def test_a_limit_is_passed_up_to_and_at_its_value(value, limit, passed):
    from coordfit.engine.site.result import _limit

    assert _limit(value, limit) == {"value": value, "limit": limit, "passed": passed}
    assert _limit(value, None) is None


def horizontal_standardized(lat, lon, grid_xy):
    """Each point's larger |standardized residual| of E and N in the plane Helmert of
    horizontal_lsq: |v| / (sigma0 sqrt(q_vv)), Q_vv = I - A (A^T A)^-1 A^T."""
    E, N = UTM32.transform(lat, lon)
    e, nn = E - E.mean(), N - N.mean()
    n = len(e)
    A = np.zeros((2 * n, 4))
    A[0::2] = np.column_stack([e, -nn, np.ones(n), np.zeros(n)])
    A[1::2] = np.column_stack([nn, e, np.zeros(n), np.ones(n)])
    obs = (grid_xy - grid_xy.mean(axis=0)).reshape(-1)
    v = obs - A @ np.linalg.lstsq(A, obs, rcond=None)[0]
    s0 = np.sqrt(v @ v / (2 * n - 4))
    qvv = 1.0 - np.einsum("ij,jk,ik->i", A, np.linalg.inv(A.T @ A), A)
    return (np.abs(v) / (s0 * np.sqrt(qvv))).reshape(n, 2).max(axis=1)


def test_a_site_points_ds_standardized_residual_and_notes_join_both_adjustments():
    """dS is the length of (dE, dN, dV), the RMS that of the dS; a point's standardized
    residual the largest of its horizontal and vertical ones; the notes the site's and
    the check points' (kept out of the fit here); no centroid rows in the report (the
    plane's Molodensky-Badekas centroid is no site parameter)."""
    from coordfit.excel_addin.present.layout import centroid_rows

    lat, lon, h = lat_lon_h(n=14, seed=8)
    gnss, grid = tables(lat, lon, h, noise=0.004, seed=8)
    used = list(range(12))
    result = fit_site(gnss.subset(used), grid.subset(used), crs="EPSG:4937",
                      projection="EPSG:25832", every=(gnss, grid))
    H = horizontal_lsq(lat[:12], lon[:12], grid.coords[:12, :2])
    V = vertical_lsq(lat[:12], lon[:12], h[:12], grid.coords[:12, 2])
    d = np.column_stack([H["residuals"], V["residuals"]])
    np.testing.assert_allclose(result.ds, np.linalg.norm(d, axis=1), rtol=1e-6, atol=1e-9)
    close(result.rms, float(np.sqrt(np.mean(np.sum(d ** 2, axis=1)))), rel=1e-6)
    want = np.maximum(horizontal_standardized(lat[:12], lon[:12], grid.coords[:12, :2]),
                      np.abs(V["w"]))
    np.testing.assert_allclose(result.standardized, want, rtol=1e-6)
    assert (np.abs(V["w"]) > horizontal_standardized(
        lat[:12], lon[:12], grid.coords[:12, :2])).any()  # the vertical decides somewhere
    check = np.column_stack([
        grid.coords[12:, :2] - H["predict"](lat[12:], lon[12:]),
        grid.coords[12:, 2] - (h[12:] + V["design"](lat[12:], lon[12:]) @ V["theta"])])
    check_rms = float(np.sqrt(np.mean(np.sum(check ** 2, axis=1))))
    assert result.notes == [
        "site calibration: dX, dY, dZ are dE, dN (horizontal adjustment) and dV (vertical); "
        "the overall sigma0 and dof are the horizontal adjustment's",
        "2 check point(s) left out of the fit (Use = N), in both tables: P12, P13; RMS dS "
        f"{check_rms:.6g}"]
    assert result.centroid is None and centroid_rows(result, "m") == []
