"""fit_site, site_pairs and their helpers (coordfit.engine.site.fit) against references
written here: the refusals of points PROJ cannot carry, project or find in a geoid grid,
word for word with their rows and hints; the datum and area-of-use warnings; the
projected points' per-axis weights and covariances in a weighted least squares and an
errors-in-variables adjustment of the plane Helmert written with numpy and scipy; the
centre and area of a longitude-first site; the implausible-scale warning; the check
points of a calibration without heights; site_pairs called on its own."""
import struct
import warnings

import numpy as np
import pyproj
import pytest
from scipy.optimize import least_squares
from test_mutants_site import (
    HELD_BY_MATCHING,
    about_centre,
    horizontal_lsq,
    lat_lon_h,
    roundtrip,
    tables,
    vertical_lsq,
)

from coordfit.engine.errors import InputError, MatchError
from coordfit.engine.points import PointSet
from coordfit.engine.site import fit_site
from coordfit.engine.site.fit import site_pairs

UTM32 = pyproj.Transformer.from_crs("EPSG:4937", "EPSG:25832")
EARTH_R = 6371008.8


def haversine(lat, lon, lat0, lon0):
    """Great-circle distances (m) on the sphere of the mean earth radius."""
    p, p0 = np.radians(lat), np.radians(lat0)
    h = (np.sin((p - p0) / 2) ** 2
         + np.cos(p) * np.cos(p0) * np.sin(np.radians(np.asarray(lon) - lon0) / 2) ** 2)
    return 2 * EARTH_R * np.arcsin(np.sqrt(h))


def refused(*args, **kw):
    with pytest.raises(InputError) as info:
        fit_site(*args, **kw)
    return info.value


def gtx(path, lat0, lon0, rows, cols, step=0.5, value=47.5):
    """A GTX geoid grid of constant N, rows x cols nodes from (lat0, lon0)."""
    with open(path, "wb") as f:
        f.write(struct.pack(">4d2i", lat0, lon0, step, step, rows, cols))
        f.write(np.full(rows * cols, value, dtype=">f4").tobytes())
    return str(path)


def ntv2(path, south, north, west, east, inc=36.0):
    """An NTv2 grid of zero shifts over south..north, west..east (degrees, east
    positive; the file's longitudes are positive west, in arc-seconds)."""
    def rec(key, kind, value):
        k = key.ljust(8).encode()
        if kind == "i":
            return k + struct.pack("<i4x", value)
        if kind == "d":
            return k + struct.pack("<d", value)
        return k + value.ljust(8).encode()

    s, n, w, e = south * 3600, north * 3600, -west * 3600, -east * 3600
    nodes = (int(round((n - s) / inc)) + 1) * (int(round((w - e) / inc)) + 1)
    head = [rec("NUM_OREC", "i", 11), rec("NUM_SREC", "i", 11), rec("NUM_FILE", "i", 1),
            rec("GS_TYPE", "s", "SECONDS"), rec("VERSION", "s", "NTv2.0"),
            rec("SYSTEM_F", "s", "A"), rec("SYSTEM_T", "s", "B"),
            rec("MAJOR_F", "d", 6378388.0), rec("MINOR_F", "d", 6356911.946),
            rec("MAJOR_T", "d", 6378137.0), rec("MINOR_T", "d", 6356752.314),
            rec("SUB_NAME", "s", "SUB"), rec("PARENT", "s", "NONE"), rec("CREATED", "s", "x"),
            rec("UPDATED", "s", "x"), rec("S_LAT", "d", s), rec("N_LAT", "d", n),
            rec("E_LONG", "d", e), rec("W_LONG", "d", w), rec("LAT_INC", "d", inc),
            rec("LONG_INC", "d", inc), rec("GS_COUNT", "i", nodes)]
    with open(path, "wb") as f:
        f.write(b"".join(head) + np.zeros(4 * nodes, dtype="<f4").tobytes()
                + b"END     " + bytes(8))
    return str(path)


def site(lat, lon, h, rows=None, names=None, label="gnss"):
    """GNSS points and their grid (PROJ's truth pipeline), with the rows given."""
    gnss, grid = tables(lat, lon, h, names=names)
    gnss = PointSet(names=gnss.names, coords=gnss.coords, label=label,
                    rows=tuple(rows) if rows is not None else ())
    return gnss, grid


# ---------------------------------------------------------------------- geoid and datum
def test_a_geoid_grid_covering_no_point_is_refused(tmp_path):
    """N only over 40..41 N, 0..1 E: no point of the site has a geoid height."""
    path = gtx(tmp_path / "far.gtx", 40.0, 0.0, 3, 3)
    lat, lon, h = lat_lon_h(6)
    gnss, grid = site(lat, lon, h, rows=range(11, 17), names=list("ABCDEF"))
    err = refused(gnss, grid, crs="EPSG:4937", projection="EPSG:25832", geoid=path)
    assert str(err) == (f"gnss: setting geoid: the grid {path} gives no geoid height at any of "
                        f"the 6 points (latitude {lat[0]:g}, longitude {lon[0]:g} for A): it "
                        "does not cover the site, or the file is damaged; give a grid that "
                        "covers the site")
    assert err.hint == (("geoid", None),) and err.row is None


def test_a_geoid_grid_missing_some_points_names_the_first(tmp_path):
    """Nodes up to 50.11 N: the third and fifth points lie north of the grid."""
    path = gtx(tmp_path / "south.gtx", 49.0, 8.0, 4, 3, step=0.37)
    lat = np.array([50.100, 50.102, 50.115, 50.104, 50.118, 50.101])
    lon = np.array([8.670, 8.690, 8.675, 8.684, 8.691, 8.679])
    h = np.full(6, 150.0)
    gnss, grid = site(lat, lon, h, rows=range(11, 17), names=list("ABCDEF"))
    err = refused(gnss, grid, crs="EPSG:4937", projection="EPSG:25832", geoid=path)
    assert str(err) == (f"gnss, row 13: point C at latitude 50.115, longitude 8.675: the geoid "
                        f"grid {path} does not cover it; give a grid that covers the site "
                        "(setting geoid)")
    assert err.hint == (("geoid", None),) and err.row == 13


@pytest.fixture(scope="module")
def shifted_crs(tmp_path_factory):
    """A measured CRS (latitude first) whose datum reaches WGS 84 by an NTv2 grid over
    50.0..50.2 N, 8.6..8.7 E."""
    path = ntv2(tmp_path_factory.mktemp("grids") / "shift.gsb", 50.0, 50.2, 8.6, 8.7)
    return f"+proj=longlat +ellps=intl +nadgrids={path} +axis=neu +type=crs"


def test_a_point_the_datum_change_cannot_carry_is_refused_naming_it(shifted_crs):
    """The second and fourth points lie east of the datum grid."""
    lat = np.array([50.100, 50.102, 50.115, 50.104, 50.118])
    lon = np.array([8.650, 8.720, 8.675, 8.730, 8.660])
    gnss, grid = site(lat, lon, np.full(5, 150.0), rows=range(21, 26), names=list("ABCDE"))
    err = refused(gnss, grid, crs=shifted_crs, projection="EPSG:32632")
    assert str(err) == ("gnss, row 22: point B at latitude 50.102, longitude 8.72: PROJ cannot "
                        "carry it to the projection's datum")
    assert err.hint == () and err.row == 22


def test_a_point_not_carried_names_its_latitude_in_a_longitude_first_crs(shifted_crs):
    lat = np.array([50.100, 50.102, 50.115, 50.104, 50.118])
    lon = np.array([8.650, 8.720, 8.675, 8.730, 8.660])
    gnss, grid = tables(lat, lon, np.full(5, 150.0), names=list("ABCDE"))
    lonlat = PointSet.from_array(gnss.coords[:, [1, 0, 2]], names=gnss.names, label="gnss")
    err = refused(lonlat, grid, crs=shifted_crs.replace(" +axis=neu", ""),
                  projection="EPSG:32632")
    assert str(err) == ("gnss, row 2: point B at latitude 50.102, longitude 8.72: PROJ cannot "
                        "carry it to the projection's datum")


def test_a_point_the_projection_cannot_map_is_refused_naming_it():
    """An orthographic projection centred on 0 N 90 E sees no point west of 0 E: the
    third and fifth points lie beyond its horizon."""
    lat = np.array([0.10, -0.05, 0.02, 0.08, -0.10])
    lon = np.array([0.10, 0.05, -0.02, 0.20, -0.10])
    gnss, grid = site(lat, lon, np.full(5, 30.0), rows=range(5, 10), names=list("ABCDE"))
    ortho = "+proj=ortho +lat_0=0 +lon_0=90 +datum=WGS84 +units=m +type=crs"
    err = refused(gnss, grid, crs="EPSG:4979", projection=ortho)
    name = pyproj.CRS(ortho).name
    assert str(err) == (f"gnss, row 7: point C: the projection {name} cannot map it (setting "
                        "projection)")
    assert err.hint == (("projection", "local"),) and err.row == 7


def test_the_datum_change_is_picked_for_the_sites_area():
    """ETRS89 to DHDN at Frankfurt: PROJ's most accurate operation over the site's
    bounds (west, south, east, north) is named in the warning."""
    lat, lon, h = lat_lon_h()
    gnss, grid = tables(lat, lon, h)
    result = fit_site(gnss, grid, crs="EPSG:4937", projection="EPSG:31467")
    with warnings.catch_warnings():  # the best one's grid is missing: said below
        warnings.simplefilter("ignore")
        group = pyproj.transformer.TransformerGroup(
            "EPSG:4937", "EPSG:4314", always_xy=True,
            area_of_interest=pyproj.transformer.AreaOfInterest(lon.min(), lat.min(),
                                                               lon.max(), lat.max()))
    # the operation and the better one whose grid is missing, as this PROJ names them
    # (with proj.db 9.5: 'Inverse of DHDN to ETRS89 (3)' and '... (11)')
    best = group.transformers[0].description
    missing = ("" if group.best_available else f" (a more accurate one, "
               f"'{group.unavailable_operations[0].name}', needs a grid PROJ does not have)")
    etrs89, dhdn = pyproj.CRS("EPSG:4937").datum.name, pyproj.CRS("EPSG:4314").datum.name
    assert result.warnings == [
        f"the measured CRS's datum ({etrs89}) differs from the projection's ({dhdn}): PROJ's "
        f"transformation '{best}' is used{missing}, and the calibration absorbs what is left "
        "of the shift"]


# ---------------------------------------------------------------------- area of use
AREA_25832 = "longitude 6 to 12.01, latitude 36.53 to 84.01"


@pytest.mark.parametrize("west, shown", [
    (11.945, "5 of the 12 points (P7, P8, P9, P10, P11)"),
    (11.955, "6 of the 12 points (P6, P7, P8, P9, P10 and 1 more)"),
    (11.985, "9 of the 12 points (P3, P4, P5, P6, P7 and 4 more)")])
def test_points_beyond_the_projections_area_of_use_are_warned_of(west, shown):
    """UTM 32N's area of use ends at 12.01 E (pyproj's bounds); five names at most."""
    lat, _, h = lat_lon_h()
    lon = west + 0.01 * np.arange(12)
    gnss, grid = tables(lat, lon, h)
    area = pyproj.CRS("EPSG:25832").area_of_use.bounds
    assert area == (6.0, 36.53, 12.01, 84.01)
    result = fit_site(gnss, grid, crs="EPSG:4937", projection="EPSG:25832")
    assert result.warnings == [
        f"{shown} lie outside the area of use of the projection ETRS89 / UTM zone 32N "
        f"({AREA_25832}): its scale and convergence there are far from what the grid "
        "expects; choose the projection of the site's grid, or local"]


# ---------------------------------------------------------------------- weights of the plane
def weighted_helmert(E, N, grid_xy, wE, wN):
    """The plane Helmert by least squares with a weight per coordinate; the weights are
    those of the projected points' variances carried through the fitted scale and
    rotation, 1 / (s^2 (c^2 vE + s'^2 vN)) and 1 / (s^2 (s'^2 vE + c^2 vN)), iterated to
    convergence."""
    n = len(E)
    A = np.zeros((2 * n, 4))
    A[0::2] = np.column_stack([E - E.mean(), -(N - N.mean()), np.ones(n), np.zeros(n)])
    A[1::2] = np.column_stack([N - N.mean(), E - E.mean(), np.zeros(n), np.ones(n)])
    obs = grid_xy.reshape(-1)
    vE, vN = 1.0 / wE, 1.0 / wN
    scale, c2, s2 = 1.0, 1.0, 0.0
    for _ in range(20):
        P = np.empty(2 * n)
        P[0::2] = 1.0 / (scale ** 2 * (c2 * vE + s2 * vN))
        P[1::2] = 1.0 / (scale ** 2 * (s2 * vE + c2 * vN))
        p = np.linalg.solve(A.T @ (A * P[:, None]), A.T @ (P * obs))
        scale = np.hypot(p[0], p[1])
        c2, s2 = (p[0] / scale) ** 2, (p[1] / scale) ** 2
    a, b, tc, uc = p
    v = obs - A @ p
    return {"tx": tc - a * E.mean() + b * N.mean(), "ty": uc - b * E.mean() - a * N.mean(),
            "scale": scale, "angle_deg": float(np.degrees(np.arctan2(b, a))),
            "sigma0": float(np.sqrt(np.sum(P * v * v) / (2 * n - 4)))}


W_LAT = np.array([1.0, 40.0, 3.0, 90.0, 2.0, 15.0, 60.0, 1.5, 8.0, 25.0, 4.0, 70.0])
W_LON = np.array([50.0, 2.0, 80.0, 1.0, 30.0, 3.0, 1.2, 45.0, 6.0, 2.5, 20.0, 1.0])


@pytest.mark.parametrize("order", ["lat, lon", "lon, lat"])
def test_per_axis_weights_of_the_gnss_points_weigh_easting_and_northing(order):
    """Relative weights of latitude and longitude (the CRS's axis order) become those of
    northing and easting in the plane Helmert."""
    lat, lon, h = lat_lon_h()
    gnss, grid = tables(lat, lon, h, noise=0.01)
    weights = np.column_stack([W_LAT, W_LON, np.ones(12)])
    coords = gnss.coords
    crs, projection = "EPSG:4937", "EPSG:25832"
    if order == "lon, lat":
        weights, coords = weights[:, [1, 0, 2]], coords[:, [1, 0, 2]]
        crs, projection = "OGC:CRS84h", "EPSG:32632"
    gnss = PointSet.from_array(coords, names=gnss.names, weights=weights, label="gnss")
    values = fit_site(gnss, grid, crs=crs, projection=projection).plane.values
    E, N = pyproj.Transformer.from_crs("EPSG:4979" if order == "lon, lat" else "EPSG:4937",
                                       projection).transform(lat, lon)
    want = weighted_helmert(E, N, grid.coords[:, :2], W_LON, W_LAT)
    for key in ("tx", "ty", "scale", "angle_deg"):
        assert values[key] == pytest.approx(want[key], rel=1e-10, abs=1e-7), key
    unweighted = horizontal_lsq(lat, lon, grid.coords[:, :2])["values"]
    assert abs(unweighted["tx"] - want["tx"]) > 1e-3  # the weights do move the estimate


def test_one_weight_per_gnss_point_weighs_both_coordinates():
    lat, lon, h = lat_lon_h()
    gnss, grid = tables(lat, lon, h, noise=0.01)
    gnss = PointSet.from_array(gnss.coords, names=gnss.names, weights=W_LAT, label="gnss")
    values = fit_site(gnss, grid, crs="EPSG:4937", projection="EPSG:25832").plane.values
    E, N = UTM32.transform(lat, lon)
    want = weighted_helmert(E, N, grid.coords[:, :2], W_LAT, W_LAT)
    for key in ("tx", "ty", "scale", "angle_deg"):
        assert values[key] == pytest.approx(want[key], rel=1e-10, abs=1e-7), key


def errors_in_variables_helmert(EN, S_s, xy, S_t):
    """The plane Helmert with errors in both sets: the unknowns are a, b, tx, ty and the
    adjusted projected points; scipy minimises the whitened corrections of both sets
    (covariances S_s of easting, northing, S_t of the grid, 2x2 per point)."""
    n = len(EN)
    c = EN.mean(axis=0)
    Ls = np.linalg.inv(np.linalg.cholesky(S_s))
    Lt = np.linalg.inv(np.linalg.cholesky(S_t))

    def residuals(u):
        a, b, tx, ty = u[:4]
        p = u[4:].reshape(n, 2)
        M = np.array([[a, -b], [b, a]])
        rs = np.einsum("kij,kj->ki", Ls, EN - c - p)
        rt = np.einsum("kij,kj->ki", Lt, xy - ((p @ M.T) + [tx, ty]))
        return np.concatenate([rs.ravel(), rt.ravel()])

    A = np.column_stack([EN[:, 0] - c[0], -(EN[:, 1] - c[1]), np.ones(n), np.zeros(n)])
    B = np.column_stack([EN[:, 1] - c[1], EN[:, 0] - c[0], np.zeros(n), np.ones(n)])
    start = np.linalg.lstsq(np.vstack([A, B]), np.concatenate([xy[:, 0], xy[:, 1]]),
                            rcond=None)[0]
    sol = least_squares(residuals, np.concatenate([start, (EN - c).ravel()]), xtol=1e-15,
                        ftol=1e-15, gtol=1e-15, method="lm")
    a, b, tx, ty = sol.x[:4]
    return {"tx": tx - a * c[0] + b * c[1], "ty": ty - b * c[0] - a * c[1],
            "scale": float(np.hypot(a, b)), "angle_deg": float(np.degrees(np.arctan2(b, a))),
            "sigma0": float(np.sqrt(np.sum(sol.fun ** 2) / (2 * n - 4)))}


@pytest.mark.parametrize("order, size", [("lat, lon", 1.0), ("lon, lat", 1.0),
                                         ("lat, lon", 0.03)])
def test_correlated_gnss_covariances_enter_the_errors_in_variables_fit(order, size):
    """Covariances of latitude, longitude, height (metres, correlated; the CRS's axis
    order; also sub-millimetre ones) and grid sigmas: easting and northing carry the
    longitude's and latitude's block, the height's correlations are left out."""
    lat, lon, h = lat_lon_h()
    gnss, grid = tables(lat, lon, h, noise=0.01)
    rng = np.random.default_rng(21)
    cov = np.zeros((12, 3, 3))
    for k in range(12):
        L = np.diag(rng.uniform(0.002, 0.02, 3))
        L[1, 0], L[2, 0], L[2, 1] = rng.uniform(-0.015, 0.015, 3)
        cov[k] = (size * L) @ (size * L).T
    sig_t = np.column_stack([np.full(12, 0.004), np.full(12, 0.006), np.full(12, 0.01)])
    coords, given, crs, projection = gnss.coords, cov, "EPSG:4937", "EPSG:25832"
    if order == "lon, lat":
        swap = [1, 0, 2]
        coords, given = coords[:, swap], cov[:, swap][:, :, swap]
        crs, projection = "OGC:CRS84h", "EPSG:32632"
    gnss = PointSet.from_array(coords, names=gnss.names, covariances=given, label="gnss")
    grid = PointSet.from_array(grid.coords, names=grid.names, sigmas=sig_t, label="grid")
    result = fit_site(gnss, grid, crs=crs, projection=projection)
    E, N = pyproj.Transformer.from_crs("EPSG:4979" if order == "lon, lat" else "EPSG:4937",
                                       projection).transform(lat, lon)
    S_s = cov[:, [1, 0]][:, :, [1, 0]]  # longitude (east), latitude (north)
    S_t = np.einsum("ki,ij->kij", sig_t[:, :2] ** 2, np.eye(2))
    want = errors_in_variables_helmert(np.column_stack([E, N]), S_s, grid.coords[:, :2], S_t)
    values = result.plane.values
    for key in ("tx", "ty", "scale", "angle_deg"):
        assert values[key] == pytest.approx(want[key], rel=1e-9, abs=1e-6), key
    assert result.plane.sigma0 == pytest.approx(want["sigma0"], rel=1e-6)
    # sigmas stated in both tables: sigma0 a priori is 1, so the global test is made
    g = roundtrip(result)["horizontal"]["global_test"]
    assert g["dof"] == 20
    assert g["statistic"] == pytest.approx(want["sigma0"] ** 2 * 20, rel=1e-6)


# ---------------------------------------------------------------------- centre and area
def test_a_longitude_first_sites_local_projection_and_area():
    """OGC:CRS84h holds longitude first: the local transverse Mercator sits at the mean
    latitude and longitude of the common points (not of a GNSS point alone), on WGS 84;
    the area is their centre and the farthest one's great-circle distance."""
    lat, lon, h = lat_lon_h()
    gnss, grid = tables(lat, lon, h)
    coords = np.vstack([gnss.coords[:, [1, 0, 2]], [[8.75, 50.2, 140.0]]])
    lonlat = PointSet.from_array(coords, names=[*gnss.names, "X1"], label="gnss")
    data = roundtrip(fit_site(lonlat, grid, crs="OGC:CRS84h"))
    lat0, lon0 = float(np.mean(lat)), float(np.mean(lon))
    assert data["projection"] == (
        "+proj=pipeline +step +proj=unitconvert +xy_in=deg +xy_out=rad +step +proj=tmerc "
        f"+lat_0={lat0!r} +lon_0={lon0!r} +k=1 +x_0=0 +y_0=0 +a=6378137.0 +rf=298.257223563")
    area = data["calibration_area"]
    assert (area["lat"], area["lon"]) == pytest.approx((lat0, lon0), rel=1e-14)
    assert area["radius_m"] == pytest.approx(float(haversine(lat, lon, lat0, lon0).max()),
                                             rel=1e-9)


# ---------------------------------------------------------------------- scale warning
def test_a_grid_in_us_survey_feet_gets_the_site_warning_alone():
    """Easting and northing in US survey feet (scale 3937/1200): the site's warning
    with the scale deviation in ppm, without the plain fit's advice on units."""
    lat, lon, h = lat_lon_h()
    gnss, grid = tables(lat, lon, h)
    feet = grid.coords.copy()
    feet[:, :2] *= 3937.0 / 1200.0
    grid = PointSet.from_array(feet, names=grid.names, label="grid")
    result = fit_site(gnss, grid, crs="EPSG:4937", projection="EPSG:25832")
    ds = horizontal_lsq(lat, lon, feet[:, :2])["values"]["ds_ppm"]
    assert round(ds) == 2280907
    assert result.warnings == [
        "the horizontal scale deviates from 1 by 2,280,907 ppm: a site calibration's is "
        "rarely beyond 1,000 ppm; check the projection (setting projection), the grid's unit "
        "and the points"]


def test_a_scale_within_a_thousand_ppm_gets_no_warning():
    """A grid 900 ppm larger than the truth: no scale warning."""
    lat, lon, h = lat_lon_h()
    gnss, grid = tables(lat, lon, h)
    big = grid.coords.copy()
    big[:, :2] = big[:, :2].mean(axis=0) + (big[:, :2] - big[:, :2].mean(axis=0)) * 1.000877
    grid = PointSet.from_array(big, names=grid.names, label="grid")
    result = fit_site(gnss, grid, crs="EPSG:4937", projection="EPSG:25832")
    ds = horizontal_lsq(lat, lon, big[:, :2])["values"]["ds_ppm"]
    assert 899.0 < ds < 901.0
    assert result.warnings == []


# ---------------------------------------------------------------------- robust note
@pytest.mark.parametrize("robust, note", [
    ("huber", True), ("danish", True), ("none", False), (None, False)])
def test_a_robust_horizontal_adjustment_is_noted(robust, note):
    lat, lon, h = lat_lon_h()
    gnss, grid = tables(lat, lon, h)
    result = fit_site(gnss, grid, crs="EPSG:4937", projection="EPSG:25832", robust=robust)
    said = [n for n in result.notes if n.startswith("robust estimation")]
    assert said == ([f"robust estimation ({robust}) is the horizontal adjustment's; the "
                     "vertical one is least squares with data snooping"] if note else [])


# ---------------------------------------------------------------------- check points
def test_check_points_of_a_calibration_without_heights_are_horizontal():
    """vertical = none: the check points' dZ is unknown and their RMS is that of dE, dN."""
    lat, lon, h = lat_lon_h()
    gnss, grid = tables(lat, lon, h)
    used = list(range(10))
    result = fit_site(gnss.subset(used), grid.subset(used), crs="EPSG:4937",
                      projection="EPSG:25832", vertical="none", every=(gnss, grid))
    data = roundtrip(result)
    H = horizontal_lsq(lat[:10], lon[:10], grid.coords[:10, :2])
    d = grid.coords[10:, :2] - H["predict"](lat[10:], lon[10:])
    rows = data["check_points"]
    assert [r["source"] for r in rows] == ["P10", "P11"]
    assert [r["dz"] for r in rows] == [None, None]
    np.testing.assert_allclose([[r["dx"], r["dy"]] for r in rows], d, rtol=0, atol=1e-6)
    assert data["check_rms"] == pytest.approx(float(np.sqrt(np.mean(np.sum(d ** 2, axis=1)))),
                                              rel=1e-5)


def test_check_points_pair_names_in_any_case_when_asked():
    lat, lon, h = lat_lon_h()
    gnss, grid = tables(lat, lon, h)
    lower = PointSet.from_array(grid.coords, names=[n.lower() for n in grid.names])
    used = list(range(10))
    result = fit_site(gnss.subset(used), lower.subset(used), crs="EPSG:4937",
                      projection="EPSG:25832", every=(gnss, lower), ignore_case=True)
    rows = roundtrip(result)["check_points"]
    assert [(r["source"], r["target"]) for r in rows] == [("P10", "p10"), ("P11", "p11")]


def test_check_points_titled_lat_lon_go_into_a_longitude_first_order():
    """The whole table titled lat, lon (latitude in x) with a longitude-first CRS: its
    check points are taken in the CRS's order."""
    lat, lon, h = lat_lon_h()
    gnss, grid = tables(lat, lon, h)
    used = list(range(10))
    lonlat = PointSet.from_array(gnss.coords[:10][:, [1, 0, 2]], names=gnss.names[:10])
    titled = PointSet(names=gnss.names, coords=gnss.coords, lat_lon_titled=True)
    result = fit_site(lonlat, grid.subset(used), crs="OGC:CRS84h", projection="EPSG:32632",
                      every=(titled, grid))
    rows = roundtrip(result)["check_points"]
    H = horizontal_lsq(lat[:10], lon[:10], grid.coords[:10, :2])
    V = vertical_lsq(lat[:10], lon[:10], h[:10], grid.coords[:10, 2])
    want_z = grid.coords[10:, 2] - (h[10:] + V["design"](lat[10:], lon[10:]) @ V["theta"])
    np.testing.assert_allclose([[r["dx"], r["dy"], r["dz"]] for r in rows],
                               np.column_stack([grid.coords[10:, :2]
                                                - H["predict"](lat[10:], lon[10:]), want_z]),
                               rtol=0, atol=1e-6)


# ---------------------------------------------------------------------- the slopes' origin
def test_the_pipeline_inclines_about_the_weighted_centre():
    """With weights on the heights the vertical offset's origin is their weighted centre:
    the PROJ string gives h + dh + slopes about it."""
    lat, lon, h = lat_lon_h()
    sig = np.array([0.004, 0.01, 0.006, 0.02, 0.005, 0.008, 0.012, 0.004, 0.03, 0.006,
                    0.009, 0.005])
    gnss, grid = tables(lat, lon, h, gnss={"sigmas": sig})
    data = roundtrip(fit_site(gnss, grid, crs="EPSG:4937", projection="EPSG:25832"))
    V = vertical_lsq(lat, lon, h, grid.coords[:, 2], w=1.0 / sig ** 2)
    out = pyproj.Transformer.from_pipeline(data["proj_string"]).transform(lat, lon, h)
    np.testing.assert_allclose(out[2], h + V["design"](lat, lon) @ V["theta"], rtol=0,
                               atol=1e-8)
    step = [s for s in data["proj_string"].split(" +step ") if "vertoffset" in s][0]
    lat0, lon0 = (float(x) for x in V["origin"])
    assert f"+lat_0={lat0!r} +lon_0={lon0!r} " in step


# ---------------------------------------------------------------------- site_pairs alone
def test_site_pairs_pairs_by_name_on_a_local_projection_by_default():
    lat, lon, h = lat_lon_h()
    gnss, grid = tables(lat, lon, h)
    order = [3, 0, 11, 5, 1, 2, 4, 6, 7, 8, 9, 10]
    shuffled = grid.subset(order)
    pairs = site_pairs(gnss, shuffled, crs="EPSG:4937")
    assert sorted(zip(pairs.source_index.tolist(), pairs.target_index.tolist())) == sorted(
        (k, order.index(k)) for k in range(12))


def test_site_pairs_pairs_names_in_any_case_only_when_asked():
    lat, lon, h = lat_lon_h()
    gnss, grid = tables(lat, lon, h)
    lower = PointSet.from_array(grid.coords, names=[n.lower() for n in grid.names])
    with pytest.raises(MatchError):
        site_pairs(gnss, lower, crs="EPSG:4937", projection="EPSG:25832")
    pairs = site_pairs(gnss, lower, crs="EPSG:4937", projection="EPSG:25832",
                       ignore_case=True)
    assert pairs.source_index.tolist() == pairs.target_index.tolist() == list(range(12))


@pytest.mark.parametrize("empty", ["gnss", "grid"])
def test_site_pairs_refuses_an_empty_table(empty):
    lat, lon, h = lat_lon_h()
    gnss, grid = tables(lat, lon, h)
    none = PointSet.from_array(np.zeros((0, 3)), names=[], label=empty)
    with pytest.raises(InputError) as info:
        site_pairs(*((none, grid) if empty == "gnss" else (gnss, none)), crs="EPSG:4937")
    assert str(info.value) == (f"{empty}: the table has no point to fit: give points, or mark "
                               "the points to fit Use = Y")


def test_site_pairs_takes_columns_titled_lat_lon_into_the_crs_order():
    """x the latitude by its title, with a longitude-first CRS: free matching on the
    projected points pairs them all."""
    lat, lon, h = lat_lon_h()
    gnss, grid = tables(lat, lon, h)
    titled = PointSet(names=gnss.names, coords=gnss.coords, lat_lon_titled=True)
    other = PointSet.from_array(grid.coords, names=[f"G{k}" for k in range(12)])
    pairs = site_pairs(titled, other, crs="OGC:CRS84h", projection="EPSG:32632", match="free")
    assert pairs.source_index.tolist() == pairs.target_index.tolist() == list(range(12))


@pytest.mark.parametrize("change, option, message", HELD_BY_MATCHING)
def test_site_pairs_keeps_the_fixed_scale_and_the_locked_rotation(change, option, message):
    lat, lon, h = lat_lon_h()
    gnss, grid = tables(lat, lon, h)
    other = PointSet.from_array(about_centre(grid.coords, **change),
                                names=[f"G{k}" for k in range(12)])
    with pytest.raises(MatchError) as info:
        site_pairs(gnss, other, crs="EPSG:4937", projection="EPSG:25832", match="free",
                   **option)
    assert str(info.value).startswith(message)
    # without the option the same grids pair
    pairs = site_pairs(gnss, other, crs="EPSG:4937", projection="EPSG:25832", match="free")
    assert pairs.source_index.tolist() == pairs.target_index.tolist() == list(range(12))


def test_site_pairs_takes_the_known_pairs_and_the_tolerance():
    lat, lon, h = lat_lon_h()
    gnss, grid = tables(lat, lon, h)
    renamed = PointSet.from_array(grid.coords, names=[f"A{k}" for k in range(12)])
    pairs = site_pairs(gnss, renamed, crs="EPSG:4937", projection="EPSG:25832",
                       match="distance", known=[(f"P{k}", f"A{k}") for k in range(4)])
    assert pairs.source_index.tolist() == pairs.target_index.tolist() == list(range(12))
    with pytest.raises(MatchError):
        site_pairs(gnss, renamed, crs="EPSG:4937", projection="EPSG:25832", match="free",
                   tolerance=1e-6)


@pytest.mark.parametrize("scale_lat_lon, w_h", [(1e9, 1e-12), (1e-3, 1e6)])
def test_the_heights_weights_do_not_enter_the_plane_fit(scale_lat_lon, w_h):
    """Latitude and longitude weighted in one scale, the heights' weight in another
    (belonging to the vertical adjustment): the plane Helmert is the weighted least
    squares of easting and northing alone."""
    lat, lon, h = lat_lon_h()
    gnss, grid = tables(lat, lon, h, noise=0.01)
    weights = np.column_stack([W_LAT * scale_lat_lon, W_LON * scale_lat_lon, np.full(12, w_h)])
    gnss = PointSet.from_array(gnss.coords, names=gnss.names, weights=weights, label="gnss")
    values = fit_site(gnss, grid, crs="EPSG:4937", projection="EPSG:25832").plane.values
    E, N = UTM32.transform(lat, lon)
    want = weighted_helmert(E, N, grid.coords[:, :2], W_LON, W_LAT)
    for key in ("tx", "ty", "scale", "angle_deg"):
        assert values[key] == pytest.approx(want[key], rel=1e-10, abs=1e-7), key


def test_equal_weights_of_latitude_and_longitude_raise_no_floating_point_warning():
    lat, lon, h = lat_lon_h()
    gnss, grid = tables(lat, lon, h, noise=0.01)
    weights = np.column_stack([W_LAT, W_LAT, np.ones(12)])
    gnss = PointSet.from_array(gnss.coords, names=gnss.names, weights=weights, label="gnss")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        values = fit_site(gnss, grid, crs="EPSG:4937", projection="EPSG:25832").plane.values
    E, N = UTM32.transform(lat, lon)
    want = weighted_helmert(E, N, grid.coords[:, :2], W_LAT, W_LAT)
    assert values["tx"] == pytest.approx(want["tx"], rel=1e-10)


def test_relative_weights_of_any_magnitude_give_the_same_plane():
    lat, lon, h = lat_lon_h()
    gnss, grid = tables(lat, lon, h, noise=0.01)
    gnss = PointSet.from_array(gnss.coords, names=gnss.names, weights=np.full(12, 1e-8))
    values = fit_site(gnss, grid, crs="EPSG:4937", projection="EPSG:25832").plane.values
    want = horizontal_lsq(lat, lon, grid.coords[:, :2])["values"]
    assert values["tx"] == pytest.approx(want["tx"], rel=1e-10)


def unit_ratio(P, Q, pw):
    """The spread of Q over that of P about their centroids weighted by pw."""
    pc = P - np.average(P, axis=0, weights=pw)
    qc = Q - np.average(Q, axis=0, weights=pw)
    return float(np.sqrt(np.sum(qc ** 2)) / np.sqrt(np.sum(pc ** 2)))


@pytest.mark.parametrize("side", [-1.0, 1.0])
def test_the_unit_warning_weighs_the_centroid_by_the_horizontal_weights(side):
    """A fixed scale of 1 and a grid about 5 % larger, on a site of 1,500 m relief: the
    sizes are compared about the centroid weighted by each point's mean variance of
    easting and northing (the height's weight left out); just below 5 % no warning, just
    above the warning."""
    lat, lon, _ = lat_lon_h()
    h = 150.0 + 1500.0 * (lat - lat.min()) / np.ptp(lat)
    E, N = UTM32.transform(lat, lon)
    P = np.column_stack([E, N, h])
    w_lat, w_lon = W_LAT ** 2, W_LON ** 2
    pw = 2.0 / (1.0 / w_lat + 1.0 / w_lon)

    def grid_of(s):
        Q = P.copy()
        Q[:, :2] = P[:, :2].mean(axis=0) + s * (P[:, :2] - P[:, :2].mean(axis=0))
        Q[:, 2] -= 47.3
        return Q

    lo, hi = 1.0, 1.2  # bisect the grid's scale onto a ratio of 1.05 -+ 4e-5
    for _ in range(80):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if unit_ratio(P, grid_of(mid), pw) < 1.05 + side * 4e-5 else (lo, mid)
    Q = grid_of(lo)
    ratio = unit_ratio(P, Q, pw)
    assert ratio == pytest.approx(1.05 + side * 4e-5, abs=1e-12)
    names = [f"P{k}" for k in range(12)]
    gnss = PointSet.from_array(np.column_stack([lat, lon, h]), names=names, label="gnss",
                               weights=np.column_stack([w_lat, w_lon, np.ones(12)]))
    result = fit_site(gnss, PointSet.from_array(Q, names=names, label="grid"),
                      crs="EPSG:4937", projection="EPSG:25832", fixed_scale=1.0)
    said = [w for w in result.warnings if w.startswith("the reference set is")]
    assert said == ([] if side < 0 else [
        f"the reference set is {ratio:.4g} times the size of the measured set, but the "
        "helmert2d model keeps scale 1: are the units different (e.g. mm and m)? Give each "
        "table its unit, or use the similarity model"])


# ---------------------------------------------------------------------- matching's messages
def test_names_equal_but_for_case_name_the_gnss_table_and_its_rows():
    """Matching runs on the projected points, which keep the table's label and rows."""
    lat, lon, h = lat_lon_h()
    names = [f"P{k}" for k in range(12)]
    names[5] = "p2"
    gnss, grid = site(lat, lon, h, rows=range(21, 33), names=names)
    with pytest.raises(InputError) as info:
        fit_site(gnss, grid, crs="EPSG:4937", projection="EPSG:25832", ignore_case=True)
    assert str(info.value) == ("gnss, row 26, column Name: point names 'P2' (row 23) and 'p2' "
                               "(row 26) are the same when case and spaces are ignored: rename "
                               "one, or match names exactly")


def test_no_common_name_names_both_tables():
    lat, lon, h = lat_lon_h()
    gnss, grid = tables(lat, lon, h)
    other = PointSet.from_array(grid.coords, names=[f"G{k}" for k in range(12)], label="grid")
    with pytest.raises(MatchError) as info:
        fit_site(gnss, other, crs="EPSG:4937", projection="EPSG:25832")
    assert str(info.value) == ("no point name appears in both gnss and grid: give common "
                               "points the same names, or use free matching")


def test_free_matching_runs_on_the_projection_given():
    """Held at scale 1, distances on UTM 32N agree with the grid's within 5 cm (the truth's
    scale is 1.000023 over 2 km); a local transverse Mercator's differ by over 0.5 m,
    so only the projection given pairs the points."""
    lat, lon, h = lat_lon_h()
    gnss, grid = tables(lat, lon, h)
    other = PointSet.from_array(grid.coords, names=[f"G{k}" for k in range(12)])
    result = fit_site(gnss, other, crs="EPSG:4937", projection="EPSG:25832", match="free",
                      fixed_scale=1.0, tolerance=0.05)
    assert [(r["source"], r["target"]) for r in roundtrip(result)["residuals"]] == [
        (f"P{k}", f"G{k}") for k in range(12)]
    local = pyproj.Transformer.from_pipeline(
        f"+proj=pipeline +step +proj=unitconvert +xy_in=deg +xy_out=rad +step +proj=tmerc "
        f"+lat_0={lat.mean()} +lon_0={lon.mean()} +k=1 +ellps=GRS80")

    def distances(x, y):
        return np.hypot(np.subtract.outer(x, x), np.subtract.outer(y, y))

    d_grid = distances(*grid.coords[:, :2].T)
    assert np.abs(d_grid - distances(*UTM32.transform(lat, lon))).max() < 0.06
    assert np.abs(d_grid - distances(*local.transform(lon, lat))).max() > 0.5


def test_a_calibration_without_heights_has_no_vertical_step():
    """vertical = none: the PROJ string is the axis swap, the projection and the plane
    Helmert; pyproj running it gives the least squares' grid and the heights unchanged."""
    lat, lon, h = lat_lon_h()
    gnss, grid = tables(lat, lon, h)
    data = roundtrip(fit_site(gnss, grid, crs="EPSG:4937", projection="EPSG:25832",
                              vertical="none"))
    steps = data["proj_string"].split(" +step ")
    assert steps[:4] == ["+proj=pipeline", "+proj=axisswap +order=2,1",
                         "+proj=unitconvert +xy_in=deg +xy_out=rad",
                         "+proj=utm +zone=32 +ellps=GRS80"]
    assert len(steps) == 5 and steps[4].startswith("+proj=helmert ")
    out = pyproj.Transformer.from_pipeline(data["proj_string"]).transform(lat, lon, h)
    H = horizontal_lsq(lat, lon, grid.coords[:, :2])
    np.testing.assert_allclose(np.column_stack(out[:2]), H["predict"](lat, lon), rtol=0,
                               atol=1e-6)
    np.testing.assert_array_equal(out[2], h)


def test_the_units_given_are_kept():
    lat, lon, h = lat_lon_h()
    gnss, grid = tables(lat, lon, h)
    units = {"measured": "deg", "reference": "ft", "results": "ft"}
    result = fit_site(gnss, grid, crs="EPSG:4937", projection="EPSG:25832", units=dict(units))
    assert roundtrip(result)["units"] == units
