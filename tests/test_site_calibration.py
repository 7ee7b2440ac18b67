"""GNSS site calibration (model ``site``): synthetic jobs made with PROJ itself are
recovered, and the JSON's PROJ pipeline reproduces coordfit's own transformed points in
pyproj and ``cct``, forward and back."""
from __future__ import annotations

import json
import shutil
import struct
import subprocess

import numpy as np
import pyproj
import pytest
from click.testing import CliRunner

from coordfit.engine.errors import InputError
from coordfit.engine.points import PointSet
from coordfit.engine.site import fit_site
from coordfit.excel_addin.frontends.cli import main

from helpers import EXAMPLES

ARCSEC = np.pi / 180 / 3600

# the truth of the synthetic site
SCALE_PPM = 23.0
ANGLE_DEG = 0.35
TX, TY = -412345.678, -5498765.432
DH = -47.321
SLOPE_LAT, SLOPE_LON = 2.5, -1.75      # arc-seconds, as PROJ's vertoffset takes them
SIGMA_H, SIGMA_V = 0.004, 0.006        # noise of the grid, metres


def _gnss(n=9, seed=3):
    """Latitude, longitude, ellipsoidal height of ``n`` points over a 2 km site."""
    rng = np.random.default_rng(seed)
    lat = 50.11 + rng.uniform(-0.009, 0.009, n)
    lon = 8.68 + rng.uniform(-0.014, 0.014, n)
    h = 150.0 + rng.uniform(-25.0, 25.0, n)
    return lat, lon, h


def _truth_pipeline(projection_steps, *, slopes=(SLOPE_LAT, SLOPE_LON), origin=(50.11, 8.68),
                    geoid=None):
    """PROJ's own pipeline of the truth: measured lat, lon, h to the grid."""
    theta = -ANGLE_DEG * 3600.0  # PROJ's 2D theta turns clockwise
    steps = ["+proj=axisswap +order=2,1", "+proj=unitconvert +xy_in=deg +xy_out=rad"]
    if geoid:
        steps.append(f"+proj=vgridshift +grids={geoid} +multiplier=-1")
    steps.append(f"+proj=vertoffset +lat_0={origin[0]} +lon_0={origin[1]} +dh={DH} "
                 f"+slope_lat={slopes[0]} +slope_lon={slopes[1]} +ellps=GRS80")
    steps.append(projection_steps)
    steps.append(f"+proj=helmert +x={TX} +y={TY} +s={1 + SCALE_PPM * 1e-6} +theta={theta}")
    return pyproj.Transformer.from_pipeline(" ".join(["+proj=pipeline",
                                                      *[f"+step {s}" for s in steps]]))


UTM32 = "+proj=utm +zone=32 +ellps=GRS80"


def _local(lat, lon):
    lat0, lon0 = float(np.mean(lat)), float(np.mean(lon))
    return f"+proj=tmerc +lat_0={lat0!r} +lon_0={lon0!r} +k=1 +ellps=GRS80"


def _job(projection_steps, *, slopes=(SLOPE_LAT, SLOPE_LON), geoid=None, seed=3, n=9,
         sigma_h=SIGMA_H, sigma_v=SIGMA_V):
    lat, lon, h = _gnss(n, seed)
    truth = _truth_pipeline(projection_steps, slopes=slopes, geoid=geoid)
    x, y, z = truth.transform(lat, lon, h)
    rng = np.random.default_rng(seed + 100)
    x = x + rng.normal(0, sigma_h, n)
    y = y + rng.normal(0, sigma_h, n)
    z = z + rng.normal(0, sigma_v, n)
    names = [f"P{k}" for k in range(n)]
    gnss = PointSet.from_array(np.column_stack([lat, lon, h]), names=names, label="gnss")
    grid = PointSet.from_array(np.column_stack([x, y, z]), names=names, label="grid")
    return gnss, grid, truth


def _within(value, truth, std, k=4.0):
    assert std > 0
    assert abs(value - truth) <= k * std, (value, truth, std)


# A job whose noise lets the checks against the truth tell right from wrong: 40 points
# and 2 mm of noise put the slopes' standard deviations near 0.1" (the default job's
# 9 points and 6 mm leave them near 0.8", so that a slope of 0 would pass at 4 sigma).
PRECISE = {"n": 40, "sigma_h": 0.002, "sigma_v": 0.002}

# GRS80, the ellipsoid of ETRS89 (EPSG:4937) and of the grid's projection
GRS80_A, GRS80_RF = 6378137.0, 298.257222101
ARCSEC_PER_RAD = 180.0 / np.pi * 3600.0


def _radii(lat0):
    """Meridian (rho) and prime-vertical (nu) radii of curvature of GRS80 at ``lat0``."""
    f = 1.0 / GRS80_RF
    e2 = f * (2.0 - f)
    w = 1.0 - e2 * np.sin(np.radians(lat0)) ** 2
    return GRS80_A * (1.0 - e2) / w ** 1.5, GRS80_A / np.sqrt(w)


def _projected_en(lat, lon, projection_steps):
    """Easting and northing of latitude, longitude (degrees) by PROJ."""
    t = pyproj.Transformer.from_pipeline(
        "+proj=pipeline +step +proj=axisswap +order=2,1 +step +proj=unitconvert +xy_in=deg "
        f"+xy_out=rad +step {projection_steps}")
    e, n = t.transform(lat, lon)
    return np.asarray(e), np.asarray(n)


def _heights_above_geoid(lat, lon, h, geoid):
    """``h - N`` with N interpolated by PROJ in the grid ``geoid``."""
    t = pyproj.Transformer.from_pipeline(
        "+proj=pipeline +step +proj=axisswap +order=2,1 +step +proj=unitconvert +xy_in=deg "
        f"+xy_out=rad +step +proj=vgridshift +grids={geoid} +multiplier=-1")
    return np.asarray(t.transform(lat, lon, h)[2])


def _plane_lsq(E, N, X, Y):
    """The plane Helmert ``X = a E - b N + tx, Y = b E + a N + ty`` (a = s cos angle,
    b = s sin angle, the angle counter-clockwise) by linear least squares with numpy,
    about the centroids of both sets (their 1e6 m would cost digits otherwise): values,
    standard deviations (a-posteriori sigma0), sigma0 = sqrt(vTv / (2n - 4))."""
    n = len(E)
    src, dst, centres = _centred(E, N, X, Y)
    A = _plane_design(src)
    x = np.linalg.lstsq(A.reshape(2 * n, 4), dst.ravel(), rcond=None)[0]
    v = dst.ravel() - A.reshape(2 * n, 4) @ x
    dof = 2 * n - 4
    sigma0 = float(np.sqrt(v @ v / dof))
    return _plane_reported(x, np.einsum("kia,kib->ab", A, A), sigma0, dof, centres)


def _plane_gauss_helmert(E, N, X, Y, S):
    """The plane Helmert with errors in the measured E, N only (covariance ``S``, one
    2x2 per point) by the textbook Gauss-Helmert iteration: the condition
    ``M (x + e) + t - X = 0`` linearised at the adjusted points ``x + e``, with
    ``W = (M S M')^-1``; sigma0 = sqrt(e' S^-1 e / (2n - 4))."""
    n = len(E)
    src, dst, centres = _centred(E, N, X, Y)
    p = np.array([1.0, 0.0, 0.0, 0.0])
    e = np.zeros((n, 2))
    for _ in range(20):
        a, b, tx, ty = p
        M = np.array([[a, -b], [b, a]])
        A = _plane_design(src + e)
        w = src @ M.T + [tx, ty] - dst  # the misclosure f(x + e) - M e
        W = np.linalg.inv(M @ S @ M.T)
        dp = -np.linalg.solve(np.einsum("kia,kij,kjb->ab", A, W, A),
                              np.einsum("kia,kij,kj->a", A, W, w))
        e = -np.einsum("kij,lj,klm,km->ki", S, M, W, np.einsum("kia,a->ki", A, dp) + w)
        p = p + dp
        if np.abs(dp[:2]).max() < 1e-15:
            break
    else:
        raise AssertionError("the Gauss-Helmert iteration did not converge")
    a, b = p[:2]
    M = np.array([[a, -b], [b, a]])
    A = _plane_design(src + e)
    W = np.linalg.inv(M @ S @ M.T)
    dof = 2 * n - 4
    sigma0 = float(np.sqrt(np.einsum("ki,kij,kj->", e, np.linalg.inv(S), e) / dof))
    return _plane_reported(p, np.einsum("kia,kij,kjb->ab", A, W, A), sigma0, dof, centres)


def _centred(E, N, X, Y):
    centres = (E.mean(), N.mean(), X.mean(), Y.mean())
    return (np.column_stack([E - centres[0], N - centres[1]]),
            np.column_stack([X - centres[2], Y - centres[3]]), centres)


def _plane_design(src):
    """d(X, Y) / d(a, b, tx, ty) per point, (n, 2, 4)."""
    n = len(src)
    A = np.zeros((n, 2, 4))
    A[:, 0] = np.column_stack([src[:, 0], -src[:, 1], np.ones(n), np.zeros(n)])
    A[:, 1] = np.column_stack([src[:, 1], src[:, 0], np.zeros(n), np.ones(n)])
    return A


def _plane_reported(x, normal, sigma0, dof, centres):
    """Values and standard deviations of (a, b, tx, ty) about the centroids ``centres``,
    with the normal matrix ``normal``: tx, ty about the grid's origin, scale, angle."""
    Em, Nm, Xm, Ym = centres
    T = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0], [-Em, Nm, 1.0, 0], [-Nm, -Em, 0, 1.0]])
    a, b, tx, ty = T @ x + [0.0, 0.0, Xm, Ym]
    C = sigma0 ** 2 * T @ np.linalg.inv(normal) @ T.T
    s = np.hypot(a, b)
    rows = {"tx": [0, 0, 1.0, 0], "ty": [0, 0, 0, 1.0],
            "ds_ppm": [1e6 * a / s, 1e6 * b / s, 0, 0],
            "angle_deg": np.degrees([-b / s ** 2, a / s ** 2, 0, 0])}
    values = {"tx": tx, "ty": ty, "ds_ppm": (s - 1.0) * 1e6,
              "angle_deg": float(np.degrees(np.arctan2(b, a)))}
    std = {k: float(np.sqrt(np.asarray(j) @ C @ np.asarray(j))) for k, j in rows.items()}
    return {"values": values, "std": std, "sigma0": sigma0, "dof": dof}


def _vertical_lsq(lat, lon, H, z, mode, weights=None):
    """EPSG method 1046 by weighted linear least squares with numpy:
    ``z - H = dh + I_phi rho0 (phi - phi0) + I_lam nu0 (lam - lam0) cos(phi)``, the origin
    at the (weighted) mean latitude and longitude; values, standard deviations (the
    a-posteriori sigma0), sigma0 = sqrt(vTPv / (n - u)) with u = 3 (plane) or 1 (shift)."""
    n = len(lat)
    w = np.ones(n) if weights is None else np.asarray(weights, dtype=float)
    lat0, lon0 = np.average(lat, weights=w), np.average(lon, weights=w)
    rho, nu = _radii(lat0)
    north = rho * np.radians(lat - lat0)
    east = nu * np.radians(lon - lon0) * np.cos(np.radians(lat))
    A = np.column_stack([np.ones(n), north, east]) if mode == "plane" else np.ones((n, 1))
    y = z - H
    sw = np.sqrt(w)
    x = np.linalg.lstsq(A * sw[:, None], y * sw, rcond=None)[0]
    v = y - A @ x
    dof = n - A.shape[1]
    sigma0 = float(np.sqrt(v @ (w * v) / dof))
    sd = sigma0 * np.sqrt(np.diag(np.linalg.inv(A.T @ (w[:, None] * A))))
    values, std = {"dh": float(x[0])}, {"dh": float(sd[0])}
    if mode == "plane":
        values.update(slope_lat_arcsec=x[1] * ARCSEC_PER_RAD,
                      slope_lon_arcsec=x[2] * ARCSEC_PER_RAD)
        std.update(slope_lat_arcsec=sd[1] * ARCSEC_PER_RAD,
                   slope_lon_arcsec=sd[2] * ARCSEC_PER_RAD)
    return {"values": values, "std": std, "sigma0": sigma0, "dof": dof, "origin": (lat0, lon0)}


# How closely coordfit's adjustments must equal the numpy least squares above, on the
# same coordinates to the bit: both solve the same linear problems, so only rounding
# separates them (seen: below 3e-12 relative in sigma0 and the standard deviations,
# 3e-10 m in tx, ty at 5.5e6 m, 5e-10 ppm in the scale, 1e-13 m and arc-seconds in the
# vertical). Swapped radii of curvature move the slopes by 0.3 % (1e-2 arc-seconds),
# swapped standard deviations the slopes' by some %, both far beyond these.
TIGHT = {"tx": 1e-6, "ty": 1e-6, "ds_ppm": 1e-7, "angle_deg": 1e-10, "dh": 1e-9,
         "slope_lat_arcsec": 1e-9, "slope_lon_arcsec": 1e-9}


def _same_adjustment(fit, ref, loose=1.0):
    """A coordfit adjustment (plane or vertical) is the independent least squares: its
    values (to ``TIGHT`` times ``loose``), standard deviations and sigma0 (to 1e-9
    relative times ``loose``), and dof."""
    for k, want in ref["values"].items():
        assert abs(fit.values[k] - want) <= TIGHT[k] * loose, (k, fit.values[k], want)
        assert fit.std[k] == pytest.approx(ref["std"][k], rel=1e-9 * loose), k
    assert fit.sigma0 == pytest.approx(ref["sigma0"], rel=1e-9 * loose)
    assert fit.dof == ref["dof"]
    if "origin" in ref:  # the slopes' origin: the (weighted) centre of the points
        assert (fit.values["origin_lat"], fit.values["origin_lon"]) == \
            pytest.approx(ref["origin"], abs=1e-12)


def _truth_dh_at(truth_origin_slopes, origin_lat, origin_lon):
    """The truth's offset at coordfit's origin (the same plane, moved to its origin)."""
    t = pyproj.Transformer.from_pipeline(
        "+proj=pipeline +step +proj=axisswap +order=2,1 +step +proj=unitconvert +xy_in=deg "
        f"+xy_out=rad +step +proj=vertoffset +lat_0=50.11 +lon_0=8.68 +dh={DH} "
        f"+slope_lat={truth_origin_slopes[0]} +slope_lon={truth_origin_slopes[1]} +ellps=GRS80 "
        "+step +proj=unitconvert +xy_in=rad +xy_out=deg +step +proj=axisswap +order=2,1")
    return t.transform(origin_lat, origin_lon, 0.0)[2]


def _check_recovered(r, slopes, mode):
    """The truth within 4 standard deviations, on a job where that discriminates: a
    slope of 0, the slopes swapped or no scale would lie beyond 8 of them."""
    h = r.plane
    assert abs(SCALE_PPM) > 8 * h.std["ds_ppm"] and abs(ANGLE_DEG) > 8 * h.std["angle_deg"]
    _within(h.values["ds_ppm"], SCALE_PPM, h.std["ds_ppm"])
    _within(h.values["angle_deg"], ANGLE_DEG, h.std["angle_deg"])
    v = r.vertical_fit
    dh = _truth_dh_at(slopes, v.values["origin_lat"], v.values["origin_lon"])
    _within(v.values["dh"], dh, v.std["dh"])
    if mode == "plane":
        for k, truth in (("slope_lat_arcsec", slopes[0]), ("slope_lon_arcsec", slopes[1])):
            assert abs(truth) > 8 * v.std[k], (k, truth, v.std[k])
        assert abs(slopes[0] - slopes[1]) > 8 * max(v.std["slope_lat_arcsec"],
                                                    v.std["slope_lon_arcsec"])
        _within(v.values["slope_lat_arcsec"], slopes[0], v.std["slope_lat_arcsec"])
        _within(v.values["slope_lon_arcsec"], slopes[1], v.std["slope_lon_arcsec"])


def _check_independent(r, gnss, grid, projection_steps, mode, heights=None, plane_loose=1.0):
    """Both adjustments of ``r`` are the numpy least squares of the test's own models, on
    the points projected by PROJ (``heights``: the heights the vertical one works on)."""
    lat, lon, h = gnss.coords.T
    E, N = _projected_en(lat, lon, projection_steps)
    _same_adjustment(r.plane, _plane_lsq(E, N, grid.coords[:, 0], grid.coords[:, 1]),
                     plane_loose)
    ref = _vertical_lsq(lat, lon, h if heights is None else heights, grid.coords[:, 2], mode)
    _same_adjustment(r.vertical_fit, ref)


@pytest.mark.parametrize("projection", ["EPSG:25832", "local"])
@pytest.mark.parametrize("mode", ["plane", "shift"])
def test_a_synthetic_site_made_with_proj_is_recovered(projection, mode):
    slopes = (SLOPE_LAT, SLOPE_LON) if mode == "plane" else (0.0, 0.0)
    lat, lon, _ = _gnss(PRECISE["n"])
    steps = UTM32 if projection != "local" else _local(lat, lon)
    gnss, grid, _ = _job(steps, slopes=slopes, **PRECISE)
    r = fit_site(gnss, grid, crs="EPSG:4937", projection=projection, vertical=mode)
    n = len(gnss)
    assert r.model == "site"
    assert r.plane.dof == 2 * n - 4
    assert r.vertical_fit.dof == n - (3 if mode == "plane" else 1)
    _check_recovered(r, slopes, mode)
    # the translation is recovered too (the projections are the truth's own)
    _within(r.plane.values["tx"], TX, r.plane.std["tx"])
    _within(r.plane.values["ty"], TY, r.plane.std["ty"])
    # values, standard deviations and sigma0 = sqrt(vTPv / dof) of both adjustments are
    # those of the independent least squares, the dof counted there from n
    _check_independent(r, gnss, grid, steps, mode)
    # and sigma0 estimates the noise (dof 76 and 37 or 39: within about 3 sigma of it)
    assert 0.75 * PRECISE["sigma_h"] < r.plane.sigma0 < 1.25 * PRECISE["sigma_h"]
    assert 0.6 * PRECISE["sigma_v"] < r.vertical_fit.sigma0 < 1.4 * PRECISE["sigma_v"]
    # the statistics of both adjustments: redundancy numbers sum to the dof
    assert np.isclose(np.nansum(r.plane.redundancy), 2 * n - 4)
    assert np.isclose(np.nansum(r.vertical_fit.redundancy), r.vertical_fit.dof)
    assert r.redundancy.shape == (n, 3) and r.mdb.shape == (n, 3)


def _pipeline_points(text, coords, direction="FORWARD"):
    t = pyproj.Transformer.from_pipeline(text)
    x, y, z = t.transform(coords[:, 0], coords[:, 1], coords[:, 2], direction=direction)
    return np.column_stack([x, y, z])


# PROJ's pipeline against coordfit's own points: the same computation up to rounding
# (seen: 2e-9 m in easting and northing, an ulp or two of a northing of 5.5e6 m; 3e-14 m
# in heights of 100 m), so easting and northing to 1e-8 m and heights to 1e-10 m. A
# tenth of a millimetre would let small errors pass: the radii of curvature swapped
# (meridian for prime vertical) move the heights by slope x (nu - rho) / rho x arm,
# 12 ppm x 0.27 % x 1 km, some 3e-5 m on these sites.
XY_TOL, Z_TOL = 1e-8, 1e-10


def _close(got, want):
    """Easting and northing within XY_TOL, heights within Z_TOL."""
    d = np.abs(np.asarray(got, dtype=float) - np.asarray(want, dtype=float))
    assert d[:, :2].max() < XY_TOL and d[:, 2].max() < Z_TOL, d.max(axis=0)


def _swapped_radii_effect(r, gnss):
    """How far the heights of coordfit's slopes would move with rho0 and nu0 swapped."""
    v = r.vertical_fit.values
    lat, lon = gnss.coords[:, 0], gnss.coords[:, 1]
    rho, nu = _radii(v["origin_lat"])
    north = np.radians(lat - v["origin_lat"])
    east = np.radians(lon - v["origin_lon"]) * np.cos(np.radians(lat))
    s_n, s_e = v["slope_lat_arcsec"] / ARCSEC_PER_RAD, v["slope_lon_arcsec"] / ARCSEC_PER_RAD
    return np.abs((s_n * north - s_e * east) * (nu - rho)).max()


def _check_pipeline(r, gnss, grid):
    text = r.to_dict()["proj_string"]
    via_proj = _pipeline_points(text, gnss.coords)
    # the tolerance of the heights tells right from swapped radii of curvature
    assert _swapped_radii_effect(r, gnss) > 1e4 * Z_TOL
    # coordfit's own transformed points: the grid minus the adjustments' residuals
    own = grid.coords - r.residuals
    _close(via_proj, own)
    _close(via_proj, r.moved(gnss.coords))
    back = _pipeline_points(text, via_proj, "INVERSE")
    assert np.abs(back[:, :2] - gnss.coords[:, :2]).max() < 1e-9
    assert np.abs(back[:, 2] - gnss.coords[:, 2]).max() < Z_TOL
    back_own = r.transform.inverse_apply(grid.coords)
    again = _pipeline_points(text, back_own)
    _close(again, grid.coords)
    return text, own


@pytest.mark.parametrize("projection", ["EPSG:25832", "local"])
def test_the_proj_string_gives_coordfits_points_and_back(projection):
    lat, lon, _ = _gnss(PRECISE["n"])
    gnss, grid, _ = _job(UTM32 if projection != "local" else _local(lat, lon), **PRECISE)
    r = fit_site(gnss, grid, crs="EPSG:4937", projection=projection, vertical="plane")
    text, _ = _check_pipeline(r, gnss, grid)
    assert "+proj=vertoffset" in text and "+proj=helmert" in text
    assert "vgridshift" not in text


def write_gtx(path, lat0=50.0, lon0=8.5, dlat=0.05, dlon=0.05, rows=6, cols=8):
    """A small GTX geoid grid: a 40-byte big-endian header (lat0, lon0, dlat, dlon as
    float64, rows, cols as int32), then float32 rows from the south; N grows by 0.8 m
    per degree north and 0.3 m per degree east from 47.5 m, so bilinear interpolation
    is exact."""
    lat = lat0 + dlat * np.arange(rows)[:, None]
    lon = lon0 + dlon * np.arange(cols)[None, :]
    N = 47.5 + 0.8 * (lat - lat0) + 0.3 * (lon - lon0)
    with open(path, "wb") as f:
        f.write(struct.pack(">4d2i", lat0, lon0, dlat, dlon, rows, cols))
        f.write(N.astype(">f4").tobytes())
    return str(path)


@pytest.mark.parametrize("projection", ["EPSG:25832", "local"])
def test_with_a_geoid_grid_the_pipeline_holds_and_the_site_is_recovered(tmp_path, projection,
                                                                         proj_search):
    grid_file = write_gtx(tmp_path / "geoid.gtx")
    proj_search(tmp_path)  # the pipeline names the grid: PROJ finds it in its search path
    lat, lon, h = _gnss(PRECISE["n"])
    steps = UTM32 if projection != "local" else _local(lat, lon)
    gnss, grid, _ = _job(steps, geoid=grid_file, **PRECISE)
    r = fit_site(gnss, grid, crs="EPSG:4937", projection=projection, vertical="plane",
                 geoid=grid_file)
    _check_recovered(r, (SLOPE_LAT, SLOPE_LON), "plane")
    # the vertical adjustment works on h - N, N interpolated by PROJ in the grid. The
    # geoid step takes coordfit's latitudes and longitudes through radians and back, an
    # ulp (1e-9 m at a northing of 5.5e6 m) off the ones projected here: against residuals
    # of 2 mm that moves the plane's sigma0 by some 1e-8 relative (seen: 4e-9), hence
    # 100 times the tolerances there; the heights stay to the bit.
    _check_independent(r, gnss, grid, steps, "plane", plane_loose=100.0,
                       heights=_heights_above_geoid(lat, lon, h, grid_file))
    text, _ = _check_pipeline(r, gnss, grid)
    assert "+proj=vgridshift +grids=geoid.gtx +multiplier=-1" in text
    d = r.to_dict()
    assert d["geoid"] == "geoid.gtx"
    # the geoid is really used: without it, the offset takes up N at the origin
    lat0, lon0 = d["vertical"]["origin_lat"], d["vertical"]["origin_lon"]
    n_origin = 47.5 + 0.8 * (lat0 - 50.0) + 0.3 * (lon0 - 8.5)
    plain = fit_site(gnss, grid, crs="EPSG:4937", projection=projection, vertical="plane")
    assert abs(plain.vertical_fit.values["dh"] - (d["vertical"]["dh"] - n_origin)) < 0.001


@pytest.mark.skipif(shutil.which("cct") is None, reason="PROJ's cct is not installed")
def test_cct_gives_the_same_points(tmp_path, proj_search):
    """cct finds the grid the pipeline names in PROJ_DATA, as a user points it there."""
    grid_file = write_gtx(tmp_path / "geoid.gtx")
    proj_search(tmp_path)
    gnss, grid, _ = _job(UTM32, geoid=grid_file)
    r = fit_site(gnss, grid, crs="EPSG:4937", projection="EPSG:25832", geoid=grid_file)
    text = r.to_dict()["proj_string"]
    lines = "\n".join(" ".join(repr(float(v)) for v in row) for row in gnss.coords)
    # 12 decimals, so that cct's rounding stays below the tolerances
    out = subprocess.run(["cct", "-d", "12", *text.split()], input=lines + "\n",
                         capture_output=True, text=True, check=True).stdout
    got = np.array([[float(v) for v in line.split()[:3]] for line in out.strip().splitlines()])
    _close(got, r.moved(gnss.coords))


def test_the_json_carries_both_adjustments():
    gnss, grid, _ = _job(UTM32)
    r = fit_site(gnss, grid, crs="EPSG:4937", projection="EPSG:25832", vertical="plane",
                 max_scale_ppm=10.0, max_slope_ppm=100.0)
    d = r.to_dict()
    h, v = d["horizontal"], d["vertical"]
    for key in ("tx", "ty", "rotation_deg", "scale", "ds_ppm", "std", "sigma0", "dof"):
        assert key in h
    for key in ("mode", "dh", "slope_lat_arcsec", "slope_lon_arcsec", "slope_n_ppm",
                "slope_e_ppm", "origin_lat", "origin_lon", "std", "sigma0", "dof"):
        assert key in v
    assert h["dof"] == 2 * len(gnss) - 4 and v["dof"] == len(gnss) - 3
    assert v["covariance"]["names"] == ["dh", "slope_n_ppm", "slope_e_ppm"]
    assert np.sqrt(v["covariance"]["matrix"][1][1]) == pytest.approx(v["std"]["slope_n_ppm"])
    assert np.isclose(h["ds_ppm"], (h["scale"] - 1) * 1e6)
    assert np.isclose(v["slope_n_ppm"], v["slope_lat_arcsec"] * ARCSEC * 1e6)
    assert d["projection"].endswith("+step +proj=utm +zone=32 +ellps=GRS80")
    assert d["geoid"] is None
    row = d["residuals"][0]
    for key in ("dx", "dy", "dz", "dH", "redundancy", "point_test", "vertical_point_test"):
        assert key in row
    assert np.isclose(row["dH"], np.hypot(row["dx"], row["dy"]))
    # the scale is 23 ppm: over a 10 ppm limit, and the slope (about 15 ppm) under 100
    assert h["max_scale_ppm"] == {"value": pytest.approx(h["ds_ppm"]), "limit": 10.0,
                                  "passed": False}
    assert v["max_slope_ppm"]["passed"] is True
    # the plane model's keys stay
    for key in ("helmert2d", "matrix_4x4", "inverse", "data_snooping", "covariance"):
        assert key in d


def test_a_blunder_in_height_is_found_by_the_vertical_snooping():
    gnss, grid, _ = _job(UTM32, n=12)
    coords = grid.coords.copy()
    coords[4, 2] += 0.08
    grid = PointSet.from_array(coords, names=grid.names)
    r = fit_site(gnss, grid, crs="EPSG:4937", projection="EPSG:25832", vertical="plane")
    assert r.vertical_fit.outliers.tolist() == [k == 4 for k in range(12)]
    assert not r.plane.outliers.any()
    assert r.outliers[4]


def test_wgs84_against_an_etrs89_grid_is_warned_with_both_datums():
    gnss, grid, _ = _job(UTM32)
    r = fit_site(gnss, grid, crs="EPSG:4979", projection="EPSG:25832", vertical="plane")
    warning = next(w for w in r.warnings if "datum" in w)
    assert "World Geodetic System 1984" in warning
    assert "European Terrestrial Reference System 1989" in warning
    assert "ETRS89 to WGS 84" in warning


def test_swapped_latitude_and_longitude_are_refused():
    gnss, grid, _ = _job(UTM32)
    swapped = PointSet.from_array(gnss.coords[:, [1, 0, 2]], names=gnss.names, label="gnss")
    with pytest.raises(InputError, match="latitude and longitude look swapped") as info:
        fit_site(swapped, grid, crs="EPSG:4937", projection="EPSG:25832")
    assert "measured_crs" in str(info.value)


def test_grid_coordinates_given_as_geographic_are_refused():
    gnss, grid, _ = _job(UTM32)
    with pytest.raises(InputError, match=r"grid, row 1, column x: latitude -?\d+.* is outside "
                                         r"-90\.\.90, but setting measured_crs = ETRS89"):
        fit_site(grid, grid, crs="EPSG:4937", projection="EPSG:25832")


def test_a_plane_needs_four_points():
    gnss, grid, _ = _job(UTM32, n=3)
    with pytest.raises(InputError, match="setting vertical is plane, but there are 3 common "
                                         "points"):
        fit_site(gnss, grid, crs="EPSG:4937", projection="EPSG:25832", vertical="plane")
    r = fit_site(gnss, grid, crs="EPSG:4937", projection="EPSG:25832", vertical="shift")
    assert r.vertical_fit.dof == 2


# --- the command line, the settings, apply and inverse ---------------------------------
GNSS, GRID = EXAMPLES / "site_gnss.csv", EXAMPLES / "site_grid.csv"
SITE = ["--model", "site", "--measured-crs", "EPSG:4937", "--projection", "EPSG:25832"]


def cli(*args):
    r = CliRunner().invoke(main, [str(a) for a in args])
    assert "Traceback" not in r.stderr
    return r.exit_code, r.stdout, r.stderr


def _example():
    from coordfit.engine.pointfile import read_points

    return read_points(GNSS), read_points(GRID)


def test_the_example_job_was_made_with_proj_and_is_recovered():
    """examples/site_gnss.csv, site_grid.csv (examples/make_site_example.py): 35 ppm,
    0.05 degrees, -47.9 m and slopes 3 and -2 arc-seconds about 50.11, 8.68."""
    gnss, grid = _example()
    assert gnss.names == grid.names and len(gnss) == 8
    r = fit_site(gnss, grid, crs="EPSG:4937", projection="EPSG:25832", vertical="plane")
    _within(r.plane.values["ds_ppm"], 35.0, r.plane.std["ds_ppm"])
    _within(r.plane.values["angle_deg"], 0.05, r.plane.std["angle_deg"])
    v = r.vertical_fit
    _within(v.values["slope_lat_arcsec"], 3.0, v.std["slope_lat_arcsec"])
    _within(v.values["slope_lon_arcsec"], -2.0, v.std["slope_lon_arcsec"])
    # 8 points leave the slopes' deviations near 0.6" and 0.8": against the truth alone a
    # slope of 0 east would pass, so both adjustments are also the test's own
    _check_independent(r, gnss, grid, UTM32, "plane")


def test_cli_json_is_the_engines_and_its_pipeline_runs(tmp_path):
    code, out, err = cli("fit", GNSS, GRID, *SITE, "--json")
    assert code == 0, err
    data = json.loads(out)
    gnss, grid = _example()
    r = fit_site(gnss, grid, crs="EPSG:4937", projection="EPSG:25832")
    assert data["model"] == "site"
    assert data["horizontal"]["tx"] == r.plane.values["tx"]
    assert data["vertical"]["dh"] == r.vertical_fit.values["dh"]
    assert data["proj_string"] == r.proj_string()
    assert data["projection"] == ("+proj=pipeline +step +proj=unitconvert +xy_in=deg "
                                  "+xy_out=rad +step +proj=utm +zone=32 +ellps=GRS80")
    moved = _pipeline_points(data["proj_string"], gnss.coords)
    own = grid.coords - np.array([[row["dx"], row["dy"], row["dz"]] for row in data["residuals"]])
    _close(moved, own)


def _csv_points(text):
    lines = text.strip().splitlines()[1:]
    return np.array([[float(v) for v in line.split(",")[1:4]] for line in lines])


def test_apply_and_inverse_go_through_the_pipeline(tmp_path):
    params = tmp_path / "site.json"
    code, out, err = cli("fit", GNSS, GRID, *SITE, "--json")
    params.write_text(out)
    data = json.loads(out)
    gnss, grid = _example()
    code, out, err = cli("apply", GNSS, "--params", params, "--decimals", "9")
    assert code == 0, err
    on_grid = _csv_points(out)
    assert np.abs(on_grid - _pipeline_points(data["proj_string"], gnss.coords)).max() < 1e-8
    # the grid back to latitude, longitude, height
    grid_file = tmp_path / "grid.csv"
    grid_file.write_text("Name,E,N,H\n" + "".join(
        f"{n},{x!r},{y!r},{z!r}\n" for n, (x, y, z) in zip(gnss.names, on_grid.tolist())))
    code, out, err = cli("apply", grid_file, "--params", params, "--inverse", "--decimals", "12")
    assert code == 0, err
    back = _csv_points(out)
    assert np.abs(back[:, :2] - gnss.coords[:, :2]).max() < 1e-9
    # the grid went through 9 decimals (5e-10 m) on the way: heights back to 1e-8 m
    assert np.abs(back[:, 2] - gnss.coords[:, 2]).max() < 1e-8
    # fit --apply gives the same points
    code, out, err = cli("fit", GNSS, GRID, *SITE, "--apply", GNSS, "--json")
    applied = np.array([[p["x"], p["y"], p["z"]] for p in json.loads(out)["applied"]])
    assert np.abs(applied - on_grid).max() < 1e-8
    assert all(p["sx"] > 0 and p["sz"] > 0 for p in json.loads(out)["applied"])


def test_a_parameter_file_edited_in_one_place_is_refused(tmp_path):
    code, out, err = cli("fit", GNSS, GRID, *SITE, "--json")
    data = json.loads(out)
    data["vertical"]["dh"] += 0.5
    params = tmp_path / "site.json"
    params.write_text(json.dumps(data))
    code, out, err = cli("apply", GNSS, "--params", params)
    assert code == 2
    assert "proj_string disagrees with its horizontal / vertical blocks" in err


def test_settings_reach_the_cli_and_go_together():
    code, _, err = cli("fit", GNSS, GRID, "--model", "site")
    assert code == 2
    assert err == ("coordfit: error: the site model calibrates geographic GNSS points onto a "
                   "grid: give the measured table's CRS (setting measured_crs), e.g. EPSG:4937 "
                   "(--measured-crs EPSG:4937)\n")
    code, _, err = cli("fit", GNSS, GRID, "--measured-crs", "EPSG:4937")
    assert code == 2 and "the reference points are not geocentric" in err and "--model site" in err
    code, out, err = cli("fit", GNSS, GRID, *SITE, "--vertical", "shift", "--json",
                         "--max-scale-ppm", "30", "--max-slope-ppm", "5")
    data = json.loads(out)
    assert data["vertical"]["mode"] == "shift" and data["vertical"]["dof"] == 7
    assert data["horizontal"]["max_scale_ppm"]["passed"] is False  # 35 ppm > 30
    # a shift has no slope: its limit is judged, and passes, at 0
    assert data["vertical"]["max_slope_ppm"] == {"value": 0.0, "limit": 5.0, "passed": True}
    code, out, err = cli("fit", GNSS, GRID, *SITE, "--vertical", "none", "--json")
    data = json.loads(out)
    assert data["vertical"] == {"mode": "none", "note": "heights pass through unadjusted"}
    assert all(row["dz"] is None for row in data["residuals"])


def test_the_template_has_the_site_settings_with_drop_downs():
    from coordfit.excel_addin.files.template import build_template

    wb = build_template()
    for name in ("measured_crs", "projection", "vertical", "geoid", "max_scale_ppm",
                 "max_slope_ppm"):
        assert f"cf_{name}" in wb.defined_names
    sheet, coord = next(iter(wb.defined_names["cf_vertical"].destinations))
    lists = {str(v.sqref): v.formula1 for v in wb[sheet].data_validations.dataValidation}
    assert lists[coord.replace("$", "")] == '"plane,shift,none"'


# --- the Excel functions and the report -------------------------------------------------
SETTINGS_RANGE = [["Setting", "Value"], ["model", "site"], ["measured_crs", "EPSG:4937"],
                  ["projection", "EPSG:25832"], ["vertical", "plane"]]


def _ranges():
    gnss, grid = _example()
    measured = [["Name", "Lat", "Lon", "h"]] + [[n, *map(float, c)] for n, c in
                                                 zip(gnss.names, gnss.coords)]
    reference = [["Name", "E", "N", "H"]] + [[n, *map(float, c)] for n, c in
                                              zip(grid.names, grid.coords)]
    return measured, reference


def test_cf_fit_and_cf_rms_with_the_site_settings_equal_the_cli():
    from coordfit.excel_addin.frontends import udf_core

    code, out, _ = cli("fit", GNSS, GRID, *SITE, "--vertical", "plane", "--json")
    data = json.loads(out)
    measured, reference = _ranges()
    table = udf_core.fit_table(measured, reference, settings=SETTINGS_RANGE)
    rows = {r[0]: r for r in table[1:]}
    for key, value in data["parameters"].items():
        assert rows[key][1] == value, key
        assert rows[key][2] == (data["std"].get(key) if data["std"].get(key) is not None
                                else ""), key
    assert rows["model"][1] == "site"
    assert rows["rms"][1] == data["rms"]
    assert rows["vertical_sigma0"][1] == data["vertical"]["sigma0"]
    assert rows["vertical_dof"][1] == data["vertical"]["dof"] == 5
    assert rows["proj_string"][1] == data["proj_string"]
    assert udf_core.rms(measured, reference, settings=SETTINGS_RANGE) == data["rms"]
    # CF_TRANSFORM and CF_TRANSFORM_PARAMS: the same pipeline, forward and back
    moved = udf_core.transform_points(measured[1:], measured, reference,
                                      settings=SETTINGS_RANGE)
    gnss, _ = _example()
    want = _pipeline_points(data["proj_string"], gnss.coords)
    assert moved[0][:4] == ["Name", "X", "Y", "Z"]
    assert [r[0] for r in moved[1:]] == list(gnss.names)
    assert np.abs(np.array([r[1:4] for r in moved[1:]], dtype=float) - want).max() < 1e-9
    again = udf_core.transform_with_params(measured[1:], table)
    assert np.abs(np.array([r[1:4] for r in again[1:]], dtype=float) - want).max() < 1e-9
    back = udf_core.transform_with_params([[n, *xyz] for n, xyz in zip(gnss.names,
                                                                        want.tolist())],
                                          table, True)
    assert np.abs(np.array([r[1:3] for r in back[1:]], dtype=float)
                  - gnss.coords[:, :2]).max() < 1e-9


def test_the_report_has_both_blocks_the_site_columns_and_the_dv_chart():
    from coordfit.excel_addin.jobs import run_job
    from coordfit.excel_addin.present.layout import report_layout
    from coordfit.excel_addin.settings import validated

    gnss, grid = _example()
    settings = validated({"model": "site", "measured_crs": "EPSG:4937",
                          "projection": "EPSG:25832", "v_tolerance": 0.01, "units": "m"})
    result = run_job(gnss, grid, settings)
    sheets = {s.title: s for s in report_layout(result, gnss, settings=settings)}
    summary = [row[0] for row in sheets["Summary"].rows if row]
    for title in ("Horizontal adjustment", "Vertical adjustment", "sigma0 (horizontal)",
                  "sigma0 (vertical)", "Max scale deviation", "Max slope", "PROJ string"):
        assert title in summary
    # one translation: the blocks' (tx, ty of the plane fit, dh), no R / t of another
    assert "Rotation matrix R" not in summary and "Translation t" not in summary
    values = {row[0]: row[1] for row in sheets["Summary"].rows if len(row) > 1}
    assert values["Translation E"] == result.plane.values["tx"]
    assert values["Translation N"] == result.plane.values["ty"]
    assert values["Offset dh"] == result.vertical_fit.values["dh"]
    plain = run_job(grid, grid, validated({"model": "rigid"}))
    rows = report_layout(plain, grid, settings=validated({"model": "rigid"}))[0].rows
    t = [row[1:4] for row in rows if row[:1] == ["Translation t"]]
    assert len(t) == 1 and np.abs(t[0]).max() < 1e-9
    assert ["Rotation matrix R"] in rows
    header = sheets["Residuals"].rows[0]
    assert header[3:7] == ["dE", "dN", "dV", "dS"] and header[10] == "dH"
    assert header[16:23] == ["V std. residual", "V redundancy", "V point test", "V critical",
                             "V MDB", "V round", "V verdict"]
    first = sheets["Residuals"].rows[1]
    assert first[17] == pytest.approx(result.vertical_fit.redundancy[0])
    charts = {c.title.split(" (")[0]: c for c in sheets["Charts"].charts}
    plan = charts["Plan-view residuals"]
    assert (plan.x_title, plan.y_title) == ("E (m)", "N (m)")
    dv = next(c for c in sheets["Charts"].charts if c.title.startswith("Vertical residual dV"))
    lines = [s for s in dv.series if s.role == "tolerance"]
    assert [s.name for s in lines] == ["V tolerance", "-V tolerance"]
    col = lines[0].values[0]
    assert sheets["Charts"].rows[1][col - 1] == 0.01 and sheets["Charts"].rows[1][col] == -0.01


def test_the_site_headings_are_the_same_on_the_sheet_in_the_text_and_cf_residuals():
    """A site job's residuals are on the grid's axes: every table of them says dE, dN,
    dV, from the residual table's own titles (no front end renames them)."""
    from coordfit.excel_addin.frontends import udf_core
    from coordfit.excel_addin.jobs import run_job
    from coordfit.excel_addin.present.layout import report_layout
    from coordfit.excel_addin.present.textreport import residual_text
    from coordfit.excel_addin.settings import validated

    gnss, grid = _example()
    settings = validated({"model": "site", "measured_crs": "EPSG:4937",
                          "projection": "EPSG:25832", "vertical": "plane"})
    result = run_job(gnss, grid, settings)
    sheet = next(s for s in report_layout(result, gnss, settings=settings)
                 if s.title == "Residuals").rows[0]
    text = residual_text(result)[0].split()
    function = udf_core.residual_table(*_ranges(), settings=SETTINGS_RANGE)[0]
    for heads in (sheet, text, function):
        assert [h for h in heads if h in ("dX", "dY", "dZ", "dE", "dN", "dV")] == [
            "dE", "dN", "dV"], heads
    assert function[2:6] == ["dE", "dN", "dV", "dS"]
    plain = run_job(grid, grid, validated({"model": "rigid"}))
    heads = residual_text(plain)[0].split()
    assert [h for h in heads if h.startswith("d")][:3] == ["dX", "dY", "dZ"]


HAVE_OFFICE = all(shutil.which(t) for t in ("soffice", "pdftotext", "pdftoppm"))


@pytest.mark.slow
@pytest.mark.skipif(not HAVE_OFFICE, reason="LibreOffice (soffice) and poppler-utils needed")
def test_a_site_report_renders(tmp_path):
    out = tmp_path / "site.xlsx"
    code, _, err = cli("report", GNSS, GRID, *SITE, "--v-tolerance", "0.01", "--h-tolerance",
                       "0.015", "--max-scale-ppm", "50", "--max-slope-ppm", "20", "--units", "m",
                       "-o", out, "--pdf")
    assert code == 0, err
    pdf = tmp_path / "site.pdf"
    text = subprocess.run(["pdftotext", "-layout", str(pdf), "-"], capture_output=True,
                          text=True, check=True).stdout
    for words in ("Horizontal adjustment", "Vertical adjustment", "offset and slopes (EPSG 1046",
                  "PASS: 35.61 <= 50", "Plan-view residuals", "Vertical residual dV per point",
                  "V point test", "dE", "dN", "dV", "projection ETRS89 / UTM zone 32N"):
        assert words in text, words
    subprocess.run(["pdftoppm", "-png", "-r", "40", str(pdf), str(tmp_path / "page")],
                   check=True)
    assert len(list(tmp_path.glob("page-*.png"))) == text.count("\f")


# --- weights and check points -----------------------------------------------------------
def _with_sigmas(ps, sigmas):
    return PointSet.from_array(ps.coords, names=ps.names, label=ps.label, sigmas=sigmas)


def test_horizontal_sigmas_weight_the_horizontal_adjustment_and_vertical_ones_the_vertical():
    gnss, grid, _ = _job(UTM32, n=10)
    rng = np.random.default_rng(5)
    sig = np.column_stack([rng.uniform(0.003, 0.006, 10), rng.uniform(0.003, 0.006, 10),
                           rng.uniform(0.004, 0.012, 10)])  # sigma of lat, lon (m), height
    base = fit_site(_with_sigmas(gnss, sig), grid, crs="EPSG:4937", projection="EPSG:25832")
    other_v = sig.copy()
    other_v[:, 2] = rng.uniform(0.004, 0.012, 10)
    r_v = fit_site(_with_sigmas(gnss, other_v), grid, crs="EPSG:4937", projection="EPSG:25832")
    other_h = sig.copy()
    other_h[:, :2] = rng.uniform(0.003, 0.006, (10, 2))
    r_h = fit_site(_with_sigmas(gnss, other_h), grid, crs="EPSG:4937", projection="EPSG:25832")
    assert r_v.plane.values == base.plane.values            # vertical sigmas: horizontal kept
    assert r_h.vertical_fit.values == base.vertical_fit.values  # and the other way round
    # each fit is the test's own adjustment: the vertical one the weighted least squares
    # by the height's sigma (its origin the weighted centre), the horizontal one the
    # Gauss-Helmert model of errors in the measured northing and easting (the sigmas of
    # latitude and longitude) turned and scaled onto the grid
    lat, lon, h = gnss.coords.T
    E, N = _projected_en(lat, lon, UTM32)
    X, Y, z = grid.coords.T

    def vertical(s):
        return _vertical_lsq(lat, lon, h, z, "plane", 1.0 / s[:, 2] ** 2)

    def plane(s):  # errors in the measured points: easting by longitude's sigma
        return _plane_gauss_helmert(E, N, X, Y, np.array([np.diag([s_lon ** 2, s_lat ** 2])
                                                          for s_lat, s_lon in s[:, :2]]))

    for r, s in ((base, sig), (r_v, other_v), (r_h, other_h)):
        _same_adjustment(r.plane, plane(s))
        _same_adjustment(r.vertical_fit, vertical(s))
    # and the other sigmas move what they weigh far beyond those tolerances
    moved_dh = vertical(other_v)["values"]["dh"] - vertical(sig)["values"]["dh"]
    moved_tx = plane(other_h)["values"]["tx"] - plane(sig)["values"]["tx"]
    assert abs(moved_dh) > 1e3 * TIGHT["dh"] and abs(moved_tx) > 1e3 * TIGHT["tx"]
    # stated sigmas: sigma0 is 1 a priori and both adjustments get their global test
    assert base.plane.global_test is not None and base.vertical_fit.global_test is not None
    # the vertical estimate is the weighted least squares of PROJ's own vertoffset
    from scipy.optimize import least_squares

    v = base.vertical_fit.values
    lat, lon, h = gnss.coords.T

    def misfit(p):
        t = pyproj.Transformer.from_pipeline(
            "+proj=pipeline +step +proj=axisswap +order=2,1 +step +proj=unitconvert +xy_in=deg "
            f"+xy_out=rad +step +proj=vertoffset +lat_0={v['origin_lat']} "
            f"+lon_0={v['origin_lon']} +dh={p[0]} +slope_lat={p[1]} +slope_lon={p[2]} "
            "+ellps=GRS80")
        return (grid.coords[:, 2] - t.transform(lat, lon, h)[2]) / sig[:, 2]

    # the model is linear: a large difference step is exact, and beats the rounding of z
    ref = least_squares(misfit, [0.0, 0.0, 0.0], diff_step=1e-3, xtol=1e-14,
                        ftol=1e-14, gtol=1e-14).x
    assert abs(v["dh"] - ref[0]) < 1e-6
    assert abs(v["slope_lat_arcsec"] - ref[1]) < 1e-6
    assert abs(v["slope_lon_arcsec"] - ref[2]) < 1e-6


def test_check_points_get_residuals_through_the_pipeline():
    from coordfit.excel_addin.jobs import run_job
    from coordfit.excel_addin.settings import validated
    from coordfit.excel_addin.tables import read_table

    gnss, grid, _ = _job(UTM32, n=9)
    rows = [["Name", "Lat", "Lon", "h", "Use"]] + [
        [n, *map(float, c), "N" if n == "P4" else "Y"] for n, c in zip(gnss.names, gnss.coords)]
    used, every = read_table(rows, source="gnss")
    assert len(used) == 8 and len(every) == 9
    settings = validated({"model": "site", "measured_crs": "EPSG:4937",
                          "projection": "EPSG:25832"})
    r = run_job(used, grid, settings, measured_all=every, reference_all=grid)
    assert r.check.source_names == ("P4",) and r.n_common == 8
    via_proj = _pipeline_points(r.proj_string(), gnss.coords[[4]])
    assert np.allclose(r.check.residuals[0], grid.coords[4] - via_proj[0], atol=1e-9)
    assert r.to_dict()["check_points"][0]["dz"] == pytest.approx(r.check.residuals[0, 2])


def test_a_datum_change_is_part_of_the_pipeline():
    """ETRS89 GNSS points on a DHDN Gauss-Krueger grid (EPSG:31467): PROJ's transformation
    (a 7-parameter Helmert through cartesian coordinates) is a step of the pipeline; the
    vertical adjustment works on the heights it gives, on the Bessel ellipsoid."""
    gnss, grid, _ = _job(UTM32)
    r = fit_site(gnss, grid, crs="EPSG:4937", projection="EPSG:31467", vertical="plane")
    assert "Inverse of DHDN to ETRS89" in r.warnings[-1]
    text = r.proj_string()
    assert "+inv +proj=helmert +x=597.1" in text and "+a=6377397.155 +rf=299.1528128" in text
    forward = _pipeline_points(text, gnss.coords)
    _close(forward, grid.coords - r.residuals)
    _close(forward, r.moved(gnss.coords))
    # PROJ inverts the datum's (non-exact) Helmert approximately: below a millimetre
    back = _pipeline_points(text, forward, "INVERSE")
    assert np.abs(back[:, :2] - gnss.coords[:, :2]).max() < 1e-8
    assert np.abs(back[:, 2] - gnss.coords[:, 2]).max() < 1e-3


def test_lat_lon_headers_in_either_order_and_no_matrix(tmp_path):
    gnss, grid = _example()
    swapped = tmp_path / "gnss.csv"
    swapped.write_text("Point,Longitude,Latitude,Height\n" + "".join(
        f"{n},{lon!r},{lat!r},{h!r}\n" for n, (lat, lon, h) in zip(gnss.names,
                                                                   gnss.coords.tolist())))
    code, out, err = cli("fit", swapped, GRID, *SITE, "--json")
    code0, out0, _ = cli("fit", GNSS, GRID, *SITE, "--json")
    assert code == 0 and json.loads(out)["proj_string"] == json.loads(out0)["proj_string"]
    code, out, err = cli("fit", GNSS, GRID, *SITE, "--format", "matrix")
    assert code == 2 and "a site calibration is no 4x4 matrix" in err
    code, out, err = cli("fit", GNSS, GRID, *SITE, "--format", "proj")
    assert code == 0 and out == json.loads(out0)["proj_string"] + "\n"


def test_the_live_script_gives_the_site_report_of_the_cli(tmp_path):
    from openpyxl import load_workbook
    from test_live import FakeBook

    from coordfit.excel_addin.frontends import live

    job = tmp_path / "job.xlsx"
    code, _, err = cli("template", job, "--measured", GNSS, "--reference", GRID, *SITE,
                       "--v-tolerance", "0.01")
    assert code == 0, err
    book = FakeBook(load_workbook(job))
    live.run(book)
    assert not book.app.alerts
    summary = book.sheets["cf_Summary"]
    titles = {summary.cells.get((r, 1)) for r in range(1, 200)}
    assert {"Horizontal adjustment", "Vertical adjustment", "PROJ string"} <= titles
    residuals = book.sheets["cf_Residuals"]
    header = {residuals.cells.get((1, c)): c for c in range(1, 30)}
    code, out, _ = cli("fit", job, job, "--json")
    data = json.loads(out)
    assert data["model"] == "site" and data["vertical"]["mode"] == "plane"
    for k, row in enumerate(data["residuals"]):
        assert residuals.cells[(k + 2, header["dV"])] == pytest.approx(row["dz"], rel=1e-15)
        assert residuals.cells[(k + 2, header["V point test"])] == pytest.approx(
            row["vertical_point_test"]["statistic"], rel=1e-15)


def test_lat_lon_titles_go_into_a_longitude_first_crs_axis_order(tmp_path):
    """OGC:CRS84h holds longitude first: a table titled Lat, Lon or Lon, Lat is put into
    that order (headerless columns stay as given), and gives EPSG:4979's answer."""
    gnss, _ = _example()
    lon_lat = tmp_path / "lon_lat.csv"
    rows = "".join(f"{n},{lon!r},{lat!r},{h!r}\n"
                   for n, (lat, lon, h) in zip(gnss.names, gnss.coords.tolist()))
    lon_lat.write_text("Point,Longitude,Latitude,Height\n" + rows)
    bare = tmp_path / "bare.csv"
    bare.write_text(rows)
    wgs84 = ["--model", "site", "--projection", "EPSG:25832", "--json", "--measured-crs"]
    code, out, err = cli("fit", GNSS, GRID, *wgs84, "EPSG:4979")
    assert code == 0, err
    want = json.loads(out)
    for table in (GNSS, lon_lat, bare):
        code, out, err = cli("fit", table, GRID, *wgs84, "OGC:CRS84h")
        assert code == 0, (table, err)
        got = json.loads(out)
        for key in ("tx", "ty", "rotation_deg", "ds_ppm"):
            assert got["horizontal"][key] == pytest.approx(want["horizontal"][key], abs=1e-9)
        for key in ("dh", "slope_n_ppm", "slope_e_ppm"):
            assert got["vertical"][key] == pytest.approx(want["vertical"][key], abs=1e-9)
        assert np.array([[r["dx"], r["dy"], r["dz"]] for r in got["residuals"]]) == \
            pytest.approx(np.array([[r["dx"], r["dy"], r["dz"]] for r in want["residuals"]]),
                          abs=1e-9)
        assert got["proj_string"].startswith("+proj=pipeline +step +proj=unitconvert")
    from coordfit.engine.pointfile import read_points

    assert read_points(lon_lat).lat_lon_titled and not read_points(bare).lat_lon_titled


def test_titled_points_applied_and_transformed_in_a_longitude_first_crs(tmp_path):
    """The points applied (--apply, the report's Transformed sheet) follow the titles too."""
    from coordfit.excel_addin.jobs import run_job
    from coordfit.excel_addin.present.layout import report_layout
    from coordfit.excel_addin.settings import validated

    base = ["--model", "site", "--projection", "EPSG:25832", "--json", "--apply", GNSS,
            "--measured-crs"]
    code, out, err = cli("fit", GNSS, GRID, *base, "EPSG:4979")
    want = np.array([[p["x"], p["y"], p["z"]] for p in json.loads(out)["applied"]])
    code, out, err = cli("fit", GNSS, GRID, *base, "OGC:CRS84h")
    assert code == 0, err
    got = np.array([[p["x"], p["y"], p["z"]] for p in json.loads(out)["applied"]])
    assert np.abs(got - want).max() < 1e-9
    assert np.abs(want[:, :2] - _example()[1].coords[:, :2]).max() < 0.02
    gnss, grid = _example()
    s = validated({"model": "site", "measured_crs": "OGC:CRS84h", "projection": "EPSG:25832"})
    r = run_job(gnss, grid, s, measured_all=gnss, reference_all=grid)
    transformed = {x.title: x for x in report_layout(r, gnss, settings=s)}["Transformed"]
    assert np.abs(np.array([row[1:4] for row in transformed.rows[1:9]]) - want).max() < 1e-9
    # and coordfit apply with the parameter file
    code, out, err = cli("fit", GNSS, GRID, *base[:-3], "--measured-crs", "OGC:CRS84h")
    params = tmp_path / "site.json"
    params.write_text(out)
    assert json.loads(out)["measured_axis_order"] == "longitude, latitude, height"
    code, out, err = cli("apply", GNSS, "--params", params, "--decimals", "9")
    assert code == 0, err
    assert np.abs(_csv_points(out) - want).max() < 1e-8


def _vertical_blunders(seed, n, blunders):
    gnss, grid, _ = _job(UTM32, n=n, seed=seed)
    coords = grid.coords.copy()
    for k, size in blunders.items():
        coords[k, 2] += size
    return gnss, PointSet.from_array(coords, names=grid.names, label="grid")


def _agree(v):
    """Every point's vertical verdict agrees with its own point test (the test of the
    round that decided it)."""
    stat = np.nan_to_num(v.point_statistic, nan=0.0)
    assert ((stat > v.point_test_critical) == v.outliers).all(), (
        v.point_statistic, v.point_test_critical, v.outliers)


def test_the_vertical_snooping_keeps_each_points_deciding_round():
    """0.6 m and 0.045 m blunders in height: the first is rejected in round 1, the second
    (hidden by the first in round 1) in round 2; each row shows the test of its round."""
    gnss, grid = _vertical_blunders(3, 20, {3: 0.6, 11: 0.045})
    r = fit_site(gnss, grid, crs="EPSG:4937", projection="EPSG:25832", vertical="plane")
    v = r.vertical_fit
    assert np.flatnonzero(v.outliers).tolist() == [3, 11]
    assert v.snooping_round.tolist() == [3 if k not in (3, 11) else 1 if k == 3 else 2
                                         for k in range(20)]
    _agree(v)
    # round 1 is the full adjustment: its critical value is the JSON's point_critical
    assert v.point_test_critical[3] == v.point_critical
    assert v.point_test_critical[11] != v.point_critical
    # every front end's table shows the vertical test of the deciding round
    from coordfit.engine import residual_columns

    rows = r.to_dict()["residuals"]
    assert [row["vertical_verdict"] for row in rows] == [
        "outlier" if k in (3, 11) else "ok" for k in range(20)]
    assert [row["vertical_snooping_round"] for row in rows] == v.snooping_round.tolist()
    assert [row["vertical_point_test"]["critical"] for row in rows] == \
        v.point_test_critical.tolist()
    assert all(row["vertical_point_test"]["outlier"] == (
        row["vertical_point_test"]["statistic"] > row["vertical_point_test"]["critical"])
        for row in rows)
    for front_end in ("text", "sheet", "function"):
        columns, cells = residual_columns.table(r, front_end)
        at = {c.title: i for i, c in enumerate(columns)}
        assert [row[at["V critical"]] for row in cells] == v.point_test_critical.tolist()
        assert [row[at["V round"]] for row in cells] == v.snooping_round.tolist()
        assert [row[at["V verdict"]] for row in cells][11] == "outlier"
        assert cells[11][at["V point test"]] > cells[11][at["V critical"]]


def test_vertical_verdicts_agree_with_their_tests_over_random_sites():
    for trial in range(50):
        rng = np.random.default_rng(trial)
        n = int(rng.integers(8, 25))
        picked = rng.choice(n, size=int(rng.integers(0, 4)), replace=False)
        gnss, grid = _vertical_blunders(trial, n, {int(k): float(rng.choice([-1, 1]) *
                                                                 rng.uniform(0.02, 0.8))
                                                   for k in picked})
        r = fit_site(gnss, grid, crs="EPSG:4937", projection="EPSG:25832", vertical="plane")
        _agree(r.vertical_fit)
        assert r.vertical_fit.snooping_round[r.vertical_fit.outliers].min(initial=1) >= 1


def test_plain_jobs_have_no_vertical_columns():
    from coordfit.engine import fit, residual_columns

    a = PointSet.from_array([[0, 0, 0], [10, 0, 0], [0, 10, 0], [0, 0, 10], [5, 5, 5]],
                            names="abcde")
    r = fit(a, a, model="rigid")
    for front_end in ("text", "sheet", "function"):
        columns, _ = residual_columns.table(r, front_end)
        assert not [c.title for c in columns if c.title.startswith("V ")]
    assert not [k for k in r.to_dict()["residuals"][0] if k.startswith("vertical")]


def test_the_inverse_writes_degrees_to_nine_decimals_unless_told(tmp_path):
    """6 decimals of a degree are about 0.1 m: the inverse of a site calibration writes
    9 (0.1 mm), the forward 6 as before; --decimals is kept when given."""
    params = tmp_path / "site.json"
    code, out, err = cli("fit", GNSS, GRID, *SITE, "--json")
    params.write_text(out)
    gnss, _ = _example()
    on_grid = _pipeline_points(json.loads(out)["proj_string"], gnss.coords)
    grid_file = tmp_path / "grid.csv"
    grid_file.write_text("Name,E,N,H\n" + "".join(
        f"{n},{x!r},{y!r},{z!r}\n" for n, (x, y, z) in zip(gnss.names, on_grid.tolist())))

    def decimals(text):
        return [len(v.partition(".")[2]) for v in text.splitlines()[1].split(",")[1:4]]

    code, out, err = cli("apply", grid_file, "--params", params, "--inverse")
    assert code == 0, err
    assert decimals(out) == [9, 9, 9]
    assert np.abs(_csv_points(out)[:, :2] - gnss.coords[:, :2]).max() < 1e-9
    code, out, err = cli("apply", grid_file, "--params", params, "--inverse", "--decimals", "4")
    assert code == 0 and decimals(out) == [4, 4, 4]
    code, out, err = cli("apply", GNSS, "--params", params)
    assert code == 0 and decimals(out) == [6, 6, 6]
    assert np.abs(_csv_points(out) - on_grid).max() <= 5e-7
