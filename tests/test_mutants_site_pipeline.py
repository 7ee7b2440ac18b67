"""A site calibration as a stored pipeline and its views (coordfit.engine.site.pipeline,
views, result, vertical): every refusal of an edited parameter file word for word, the
checks of the points given to a stored calibration, the pipeline run forward and back,
and the precision of transformed points against a numpy least squares of the test's own
(a plane Helmert on PROJ's projected points, EPSG 1046's offset and slopes with the radii
of curvature from the ellipsoid)."""
import copy
import hashlib
import json
import struct

import numpy as np
import pyproj
import pytest

from coordfit.engine.errors import InputError
from coordfit.engine.points import PointSet
from coordfit.engine.site import fit_site
from coordfit.engine.site import pipeline as site_pipeline
from coordfit.engine.site.crs import distances_m, measured_crs, projection_of
from coordfit.engine.site.pipeline import SiteTransform, StoredPipeline, _check_grid
from coordfit.engine.site.vertical import SlopeGeometry, VerticalParametrization
from coordfit.engine.site.views import check_views, pipeline_steps, step_values
from coordfit.engine.transform import Helmert2DTransform

GRS80_A, GRS80_RF = 6378137.0, 298.257222101
TRUTH = pyproj.Transformer.from_pipeline(
    "+proj=pipeline +step +proj=axisswap +order=2,1 +step +proj=unitconvert +xy_in=deg "
    "+xy_out=rad +step +proj=vertoffset +lat_0=50.11 +lon_0=8.68 +dh=-47.3 +slope_lat=2.5 "
    "+slope_lon=-1.75 +ellps=GRS80 +step +proj=utm +zone=32 +ellps=GRS80 "
    "+step +proj=helmert +x=-412345.678 +y=-5498765.432 +s=1.000023 +theta=-1260")
FIX = "use the parameters a coordfit fit wrote, unedited"
TO_RADIANS = "+proj=unitconvert +xy_in=deg +xy_out=rad"


def job(n=12, seed=3):
    """GNSS points over a 2 km site and their grid made by PROJ (UTM 32, a plane Helmert,
    an offset and slopes), with 3 mm of noise."""
    rng = np.random.default_rng(seed)
    lat = 50.11 + rng.uniform(-0.009, 0.009, n)
    lon = 8.68 + rng.uniform(-0.014, 0.014, n)
    h = 150.0 + rng.uniform(-25.0, 25.0, n)
    grid = np.column_stack(TRUTH.transform(lat, lon, h)) + rng.normal(0.0, 0.003, (n, 3))
    names = [f"P{k}" for k in range(n)]
    return (PointSet.from_array(np.column_stack([lat, lon, h]), names=names, label="gnss"),
            PointSet.from_array(grid, names=names, label="grid"))


@pytest.fixture(scope="module")
def plane():
    gnss, grid = job()
    result = fit_site(gnss, grid, crs="EPSG:4937", projection="EPSG:25832")
    return gnss, grid, result, json.loads(json.dumps(result.to_dict()))


@pytest.fixture(scope="module")
def shift():
    gnss, grid = job()
    result = fit_site(gnss, grid, crs="EPSG:4937", projection="EPSG:25832", vertical="shift")
    return json.loads(json.dumps(result.to_dict()))


@pytest.fixture(scope="module")
def flat():
    gnss, grid = job()
    result = fit_site(gnss, grid, crs="EPSG:4937", projection="EPSG:25832", vertical="none")
    return json.loads(json.dumps(result.to_dict()))


def pipe(what):
    return f"the parameter file's proj_string disagrees with its {what}: {FIX}"


def view(block, key):
    return (f"the parameter file's {block} block disagrees with its horizontal / vertical "
            f"blocks ({key}): the file was edited in one place; {FIX}")


def refusal(data, text=None):
    with pytest.raises(InputError) as info:
        check_views(data, data["proj_string"] if text is None else text)
    return str(info.value)


def edited(data):
    return copy.deepcopy(data)


# ---------------------------------------------------------------------- the pipeline's steps
def test_the_files_as_fitted_are_taken(plane, shift, flat):
    """Plane, shift (slopes 0 in its vertoffset step) and none: no view disagrees."""
    for data in (plane[3], shift, flat):
        assert StoredPipeline.from_dict(data).text == data["proj_string"]


def test_a_step_after_the_plane_helmert_is_refused(plane):
    data = plane[3]
    text = data["proj_string"] + " +step +proj=axisswap +order=2,1"
    assert refusal(data, text) == pipe("steps (a step is missing, or one was added after the "
                                       "plane Helmert)")


def test_a_pipeline_without_its_conversion_to_radians_is_refused(plane):
    data = plane[3]
    text = data["proj_string"].replace(f" +step {TO_RADIANS}", "")
    assert refusal(data, text) == pipe("steps (a step is missing, or one was added after the "
                                       "plane Helmert)")


def test_an_axis_order_that_the_axis_swap_contradicts_is_refused(plane):
    data = edited(plane[3])
    data["measured_axis_order"] = "longitude, latitude, height"
    assert refusal(data) == pipe("measured_axis_order (longitude, latitude, height: the axis "
                                 "swap)")


def test_a_geoid_the_pipeline_does_not_apply_is_refused(plane):
    data = edited(plane[3])
    data["geoid"] = "/grids/geoid.gtx"
    assert refusal(data) == pipe("geoid")


def test_vertical_mode_none_beside_a_vertoffset_step_is_refused(plane):
    data = edited(plane[3])
    data["vertical"]["mode"] = "none"
    assert refusal(data) == pipe("vertical mode (none)")


def test_vertical_mode_shift_beside_slopes_is_refused(plane):
    data = edited(plane[3])
    data["vertical"]["mode"] = "shift"
    assert refusal(data) == pipe("vertical mode (shift: no slopes)")


def test_an_edited_projection_is_refused(plane):
    data = edited(plane[3])
    data["projection"] = data["projection"].replace("+zone=32", "+zone=33")
    assert refusal(data) == pipe("projection")


def test_an_edited_slope_origin_longitude_is_refused(plane):
    data = edited(plane[3])
    data["vertical"]["origin_lon"] += 0.001
    assert refusal(data) == pipe("horizontal / vertical blocks")


def test_a_horizontal_block_without_its_rotation_is_refused(plane):
    data = edited(plane[3])
    del data["horizontal"]["rotation_deg"]
    assert refusal(data) == pipe("horizontal / vertical blocks")


def test_a_slope_of_five_billionths_of_an_arc_second_beside_zero_disagrees(shift):
    """Twins agree within 1e-9, relative and absolute: 5e-9 beside the step's 0 does not."""
    data = edited(shift)
    data["vertical"]["slope_lat_arcsec"] = 5e-9
    assert refusal(data) == pipe("horizontal / vertical blocks")


def test_step_values_keep_an_equals_sign_inside_a_value_and_any_key():
    assert step_values("+proj=vgridshift +grids=/data/a=b.gtx +X=5 +multiplier=-1") == {
        "grids": "/data/a=b.gtx", "X": "5", "multiplier": "-1"}


# ---------------------------------------------------------------------- the other views
def test_a_file_without_its_parameters_is_refused(plane):
    data = edited(plane[3])
    del data["parameters"]
    assert refusal(data) == f"the parameter file lacks its parameters: {FIX}"


@pytest.mark.parametrize("block", ["parameters", "helmert2d"])
@pytest.mark.parametrize("key", ["tx", "ty", "scale", "angle_deg"])
def test_an_edited_twin_of_the_horizontal_block_is_refused(plane, block, key):
    data = edited(plane[3])
    data[block][key] = data[block][key] * (1 + 1e-6) + 1e-6
    assert refusal(data) == view(block, key)


@pytest.mark.parametrize("key", ["dh", "slope_lat_arcsec", "slope_lon_arcsec", "slope_n_ppm",
                                 "slope_e_ppm", "ds_ppm"])
def test_an_edited_parameter_of_the_vertical_or_horizontal_block_is_refused(plane, key):
    data = edited(plane[3])
    data["parameters"][key] += 1e-3
    assert refusal(data) == view("parameters", key)


@pytest.mark.parametrize("change", [1e-4, 10.0])
def test_ds_ppm_must_follow_the_scale(plane, change):
    """ds_ppm = (scale - 1) 1e6 within 1e-7 relative and 1e-6 absolute: the horizontal
    block and the parameters both off by 1e-4 ppm (or 10 ppm) are refused."""
    data = edited(plane[3])
    data["horizontal"]["ds_ppm"] += change
    data["parameters"]["ds_ppm"] += change
    assert refusal(data) == view("horizontal", "ds_ppm")


def test_a_ds_ppm_that_is_no_number_is_refused(plane):
    data = edited(plane[3])
    data["horizontal"]["ds_ppm"] = "abc"
    del data["parameters"]["ds_ppm"]
    assert refusal(data) == view("horizontal", "ds_ppm")


@pytest.mark.parametrize("name", ["slope_n_ppm", "slope_e_ppm"])
def test_slopes_in_ppm_must_follow_the_arc_seconds(plane, name):
    data = edited(plane[3])
    data["vertical"][name] += 1e-3
    data["parameters"][name] += 1e-3
    assert refusal(data) == view("vertical", name)


def test_a_slope_in_ppm_within_a_millionth_of_zero_is_taken(shift):
    """Beside slopes of 0 arc-seconds, 5e-7 ppm lies within the 1e-6 absolute tolerance;
    0.5 ppm does not."""
    data = edited(shift)
    data["vertical"]["slope_n_ppm"] = data["parameters"]["slope_n_ppm"] = 5e-7
    check_views(data, data["proj_string"])
    data["vertical"]["slope_n_ppm"] = data["parameters"]["slope_n_ppm"] = 0.5
    assert refusal(data) == view("vertical", "slope_n_ppm")


def test_a_slope_in_ppm_without_its_arc_seconds_is_refused(flat):
    """A vertical block of mode none given a slope in ppm but no arc-seconds."""
    data = edited(flat)
    assert "slope_n_ppm" not in data["parameters"]
    data["vertical"]["slope_n_ppm"] = 0.0
    assert refusal(data) == view("vertical", "slope_n_ppm")


def test_the_proj_theta_must_follow_the_rotation(plane):
    """proj_theta_arcsec = -3600 rotation_deg."""
    data = edited(plane[3])
    assert data["helmert2d"]["proj_theta_arcsec"] == pytest.approx(
        -3600.0 * data["horizontal"]["rotation_deg"], rel=1e-12)
    data["helmert2d"]["proj_theta_arcsec"] += 1e-3
    assert refusal(data) == view("helmert2d", "proj_theta_arcsec")


def test_a_grid_in_millimetres_is_no_site_calibrations_unit(plane):
    data = edited(plane[3])
    data["units"]["reference"] = "mm"
    assert refusal(data) == (
        "the parameter file's units ({'measured': 'deg', 'reference': 'mm', 'results': 'm'}) "
        "are not a site calibration's: latitude and longitude in degrees, heights in metres, "
        f"the grid in its own unit; {FIX}")


# ---------------------------------------------------------------------- StoredPipeline
def refused(call, *args, **kwargs):
    with pytest.raises(InputError) as info:
        call(*args, **kwargs)
    return info.value


def test_a_proj_string_that_is_no_pipeline_is_refused():
    assert str(refused(StoredPipeline, "+proj=helmert +x=1")) == (
        "the parameter file's proj_string is not a PROJ pipeline: use the parameters as "
        "coordfit wrote them, unedited")


def test_a_pipeline_proj_cannot_run_without_grids_asks_for_the_file_unedited():
    assert str(refused(StoredPipeline, "+proj=pipeline +step +proj=nosuchthing")) == (
        "PROJ cannot run the parameter file's proj_string: use the parameters as coordfit "
        "wrote them, unedited")


def test_a_pipeline_whose_grids_are_gone_names_them():
    text = ("+proj=pipeline +step +proj=vgridshift +grids=/nonexistent/a.gtx +multiplier=-1 "
            "+step +proj=vgridshift +grids=/nonexistent/b.gtx +multiplier=-1")
    assert str(refused(StoredPipeline, text)) == (
        "PROJ cannot run the parameter file's proj_string: is the geoid grid it names "
        "(/nonexistent/a.gtx, /nonexistent/b.gtx) still there?")


def test_a_calibration_area_without_its_radius_is_refused(plane):
    data = edited(plane[3])
    del data["calibration_area"]["radius_m"]
    assert str(refused(StoredPipeline.from_dict, data)) == (
        "the parameter file's calibration_area is not the latitude, longitude and radius_m a "
        "coordfit fit wrote: use the parameters unedited")


def gtx(path, height):
    """A GTX geoid grid over 49..51 N, 7..10 E, half a degree apart, of one height."""
    with open(path, "wb") as f:
        f.write(struct.pack(">4d2i", 49.0, 7.0, 0.5, 0.5, 5, 7))
        f.write(np.full(35, height, dtype=">f4").tobytes())
    return str(path)


def test_a_geoid_grid_changed_since_the_fit_is_refused_naming_the_table(tmp_path,
                                                                         proj_search):
    """The SHA-256 recorded with the fit against the file's now (12 hex digits each), the
    grid found by its name in PROJ's search path."""
    path = gtx(tmp_path / "geoid.gtx", 47.5)
    proj_search(tmp_path)
    before = hashlib.sha256(open(path, "rb").read()).hexdigest()
    gnss, grid = job()
    data = json.loads(json.dumps(fit_site(gnss, grid, crs="EPSG:4937",
                                          projection="EPSG:25832", geoid=path).to_dict()))
    assert data["geoid_sha256"] == before
    gtx(path, 48.0)
    now = hashlib.sha256(open(path, "rb").read()).hexdigest()
    err = refused(StoredPipeline.from_dict, data, table="CF_FIT")
    assert err.source == "CF_FIT"
    assert err.reason == (f"the geoid grid geoid.gtx ({path}) is not the one the calibration "
                          "was fitted "
                          f"with: its SHA-256 is {now[:12]}..., the parameters record "
                          f"{before[:12]}...; use the grid the calibration was fitted with, or "
                          "fit it again")


def test_a_missing_grid_is_passed_over_for_the_next_one(tmp_path):
    path = gtx(tmp_path / "geoid.gtx", 47.5)
    text = ("+proj=pipeline +step +proj=vgridshift +grids=/nonexistent/a.gtx +multiplier=-1 "
            f"+step +proj=vgridshift +grids={path} +multiplier=-1")
    err = refused(_check_grid, text, "0" * 64, None)
    assert err.source is None and "the parameters record 000000000000..." in str(err)


def test_a_grid_that_is_no_regular_file_is_never_read_for_its_digest():
    """A device (it could be endless) is left to PROJ."""
    _check_grid("+proj=pipeline +step +proj=vgridshift +grids=/dev/null +multiplier=-1",
                "0" * 64, None)


def test_a_grid_that_cannot_be_read_is_left_to_proj(tmp_path, monkeypatch):
    path = gtx(tmp_path / "geoid.gtx", 47.5)

    def unreadable(_):
        raise PermissionError(13, "Permission denied", path)

    monkeypatch.setattr(site_pipeline, "grid_sha256", unreadable)
    _check_grid(f"+proj=pipeline +step +proj=vgridshift +grids={path} +multiplier=-1",
                "0" * 64, None)


LAT_FIRST_95 = ("p.csv, row 2, column x: latitude 95 is outside -90..90, but the calibration "
                "takes latitude, longitude, height (degrees, metres): these are not its GNSS "
                "points (grid points go through the inverse)")


def test_a_stored_calibration_checks_latitude_forward(plane):
    """Forward is the default; the file's measured_axis_order puts latitude in x."""
    T = StoredPipeline.from_dict(plane[3])
    ps = PointSet.from_array([[50.11, 8.68, 1.0], [95.0, 8.0, 1.0]], label="p.csv")
    assert str(refused(T.given_points, ps)) == LAT_FIRST_95


def test_a_pipeline_read_without_its_file_takes_latitude_first(plane):
    T = StoredPipeline(plane[3]["proj_string"])
    ps = PointSet.from_array([[50.11, 8.68, 1.0], [95.0, 8.0, 1.0]], label="p.csv")
    assert str(refused(T.given_points, ps)) == LAT_FIRST_95


def test_grid_points_given_to_a_pipeline_without_an_area_are_taken():
    T = StoredPipeline("+proj=pipeline +step +proj=helmert +x=1 +y=2 +s=1 +theta=0")
    ps = PointSet.from_array([[10.0, 20.0, 5.0]])
    assert T.given_points(ps, inverse=True) is ps


# a lon, lat calibration onto a grid a hundredth of the projected metres: grid points
# of a few kilometres fall within degree range
SMALL_GRID = ("+proj=pipeline +step +proj=unitconvert +xy_in=deg +xy_out=rad +step +proj=tmerc "
              "+lat_0=50.11 +lon_0=8.68 +k=1 +x_0=0 +y_0=0 +ellps=GRS80 +step +proj=helmert "
              "+x=0 +y=0 +s=0.01 +theta=0")
LOOKS = ("g.csv: the points look like latitude and longitude (every x and y lies within "
         "latitude and longitude's range), but the inverse of a site calibration takes grid "
         "easting, northing and elevation: give grid points (title the columns E, N, H if "
         "these are grid coordinates), or apply the calibration forward")


def small_grid(radius, lat_first=False):
    T = StoredPipeline(SMALL_GRID)
    T.lat_first, T.area = lat_first, (50.11, 8.68, radius)
    return T


def haversine(lat, lon, lat0, lon0, r=6371008.8):
    p, p0, dl = np.radians(lat), np.radians(lat0), np.radians(lon - lon0)
    h = np.sin((p - p0) / 2) ** 2 + np.cos(p) * np.cos(p0) * np.sin(dl / 2) ** 2
    return 2 * r * np.arcsin(np.sqrt(h))


def back_distance(x, y):
    """Metres from the area's centre of grid point x, y taken back by PROJ (the test's
    own inverse: x, y times 100 through the transverse Mercator)."""
    tm = pyproj.Transformer.from_pipeline(
        "+proj=pipeline +step +proj=unitconvert +xy_in=deg +xy_out=rad +step +proj=tmerc "
        "+lat_0=50.11 +lon_0=8.68 +k=1 +x_0=0 +y_0=0 +ellps=GRS80")
    lon, lat = tm.transform(100.0 * x, 100.0 * y, direction="INVERSE")
    return float(haversine(lat, lon, 50.11, 8.68))


def test_grid_points_that_land_on_a_longitude_first_site_are_taken():
    ps = PointSet.from_array([[3.0, 4.0, 100.0]], label="g.csv")
    assert back_distance(3.0, 4.0) < 600.0
    assert small_grid(300.0).given_points(ps, inverse=True) is ps


def test_a_kilometre_is_the_least_distance_off_site():
    """A site of radius 100 m: a point 1000.5 m out lands off it, 999.5 m out on it."""
    k = back_distance(10.0, 0.0) / 10.0  # metres per grid unit along x
    for metres, off in ((1000.5, True), (999.5, False)):
        x = metres / k
        assert abs(back_distance(x, 0.0) - metres) < 0.01
        ps = PointSet.from_array([[x, 0.0, 0.0]], label="g.csv")
        if off:
            assert str(refused(small_grid(100.0).given_points, ps, inverse=True)) == LOOKS
        else:
            assert small_grid(100.0).given_points(ps, inverse=True) is ps


def test_twice_the_radius_is_on_the_site():
    """Beyond a kilometre the bound is twice the radius, inclusive: a point exactly twice
    the radius out (the radius set from the module's own distance) is on the site; 3 km
    out is on a site of radius 5 km."""
    ps = PointSet.from_array([[15.0, 0.0, 0.0]], label="g.csv")
    T = small_grid(1.0)
    back = T.inverse().apply(ps.coords)
    d = float(distances_m(back[:, 1], back[:, 0], 50.11, 8.68)[0])
    assert d > 1000.0
    assert small_grid(d / 2.0).given_points(ps, inverse=True) is ps
    far = PointSet.from_array([[30.0, 0.0, 0.0]])
    assert 2900.0 < back_distance(30.0, 0.0) < 3100.0
    assert small_grid(5000.0).given_points(far, inverse=True) is far


def test_apply_refuses_complex_coordinates(plane):
    """Not cut silently to their real part."""
    T = StoredPipeline(plane[3]["proj_string"])
    with pytest.raises(TypeError):
        T.apply([[50.11 + 1j, 8.68, 150.0]])
    with pytest.raises(TypeError):
        plane[2].transform.inverse_apply([[477000.0 + 1j, 5550000.0, 100.0]])


def test_points_proj_cannot_take_back_come_out_infinite(plane):
    """A grid point far beyond the projection's domain gives inf, not an exception."""
    far = [[1e30, 1e30, 0.0]]
    assert np.isinf(plane[2].transform.inverse_apply(far)).all()
    assert np.isinf(StoredPipeline(plane[3]["proj_string"], inverse=True).apply(far)).all()


def test_the_transforms_inverse_takes_the_grid_back_to_the_gnss_points(plane):
    gnss, _, result, _ = plane
    T = result.transform
    back = T.inverse()
    assert back.inverted and back.text == T.proj_string()
    on_grid = T.apply(gnss.coords)
    np.testing.assert_allclose(back.apply(on_grid), gnss.coords, rtol=0, atol=1e-8)


# ---------------------------------------------------------------------- SiteResult
def test_a_site_calibration_has_no_4x4_matrix(plane):
    assert str(refused(plane[2].matrix_4x4)) == (
        "a site calibration is no 4x4 matrix (the map projection is not linear): use its PROJ "
        "pipeline (proj_string)")


def test_measured_points_far_from_the_site_are_refused(plane):
    _, _, result, data = plane
    area = data["calibration_area"]
    ps = PointSet.from_array([[50.11, 8.68, 150.0], [50.61, 8.68, 150.0]], names=["a", "b"],
                             label="p.csv")
    km = haversine(50.61, 8.68, area["lat"], area["lon"]) / 1000.0
    assert str(refused(result.measured_points, ps)) == (
        f"p.csv, row 2: point b lies {km:,.0f} km from the calibration's site (centre "
        f"{area['lat']:.5f}, {area['lon']:.5f}, radius {area['radius_m']:,.0f} m): latitude "
        "and longitude look swapped, or the point is not on this site")


def radii(lat0):
    """Meridian and prime-vertical radii of curvature of GRS80 at lat0."""
    f = 1.0 / GRS80_RF
    e2 = f * (2.0 - f)
    w = 1.0 - e2 * np.sin(np.radians(lat0)) ** 2
    return GRS80_A * (1.0 - e2) / w ** 1.5, GRS80_A / np.sqrt(w)


def expected_precision(gnss, grid, at, own):
    """sx, sy (the plane Helmert on PROJ's UTM 32 points) and sz (EPSG 1046's offset and
    slopes) at ``at`` by a numpy least squares of the test's own, with the points' own
    variances ``own`` (lat, lon, h per point)."""
    utm = pyproj.Transformer.from_crs("EPSG:4937", "EPSG:25832")
    lat, lon, h = gnss.coords.T
    E, N = utm.transform(lat, lon)
    E0, N0 = E.mean(), N.mean()  # reduced to their centroid: a well-conditioned design
    E, N = E - E0, N - N0
    n = len(E)
    A = np.zeros((2 * n, 4))
    A[0::2] = np.column_stack([E, -N, np.ones(n), np.zeros(n)])
    A[1::2] = np.column_stack([N, E, np.zeros(n), np.ones(n)])
    obs = (grid.coords[:, :2] - grid.coords[:, :2].mean(axis=0)).reshape(-1)
    p, *_ = np.linalg.lstsq(A, obs, rcond=None)
    v = obs - A @ p
    C = v @ v / (2 * n - 4) * np.linalg.inv(A.T @ A)
    a, b = p[0], p[1]
    M = np.array([[a, -b], [b, a]])
    e, nn = utm.transform(at[:, 0], at[:, 1])
    e, nn = e - E0, nn - N0
    lat0, lon0 = lat.mean(), lon.mean()
    rho, nu = radii(lat0)

    def design(la, lo):
        return np.column_stack([np.ones(len(la)), rho * np.radians(la - lat0),
                                nu * np.radians(lo - lon0) * np.cos(np.radians(la))])

    B = design(lat, lon)
    z = grid.coords[:, 2] - h
    q, *_ = np.linalg.lstsq(B, z, rcond=None)
    r = z - B @ q
    Cv = r @ r / (n - 3) * np.linalg.inv(B.T @ B)
    out = []
    for k in range(len(at)):
        J = np.array([[e[k], -nn[k], 1.0, 0.0], [nn[k], e[k], 0.0, 1.0]])
        own_en = np.diag([own[k, 1], own[k, 0]])  # lon ~ easting, lat ~ northing
        Ch = J @ C @ J.T + M @ own_en @ M.T
        d = design(at[k:k + 1, 0], at[k:k + 1, 1])[0]
        out.append((np.sqrt(Ch[0, 0]), np.sqrt(Ch[1, 1]), np.sqrt(d @ Cv @ d + own[k, 2])))
    return np.array(out)


AT = np.array([[50.115, 8.69, 160.0], [50.105, 8.672, 140.0], [50.118, 8.664, 151.0]])


def test_precision_with_per_axis_variances_in_latitude_longitude_order(plane):
    """Variances given as (lat, lon, h) of a latitude-first CRS: the longitude's goes with
    the easting, the latitude's with the northing, the height's into sz."""
    gnss, grid, result, _ = plane
    own = np.array([[4e-6, 1e-6, 9e-6], [1e-6, 2.5e-5, 1e-6], [0.0, 0.0, 0.0]])
    want = expected_precision(gnss, grid, AT, own)
    rows = result.transformed_precision(AT, own)
    got = np.array([[row["sx"], row["sy"], row["sz"]] for row in rows])
    np.testing.assert_allclose(got, want, rtol=1e-6)


def test_precision_with_one_variance_per_point(plane):
    gnss, grid, result, _ = plane
    own = np.array([4e-6, 1e-6, 0.0])
    want = expected_precision(gnss, grid, AT, np.repeat(own[:, None], 3, axis=1))
    rows = result.transformed_precision(AT, own)
    got = np.array([[row["sx"], row["sy"], row["sz"]] for row in rows])
    np.testing.assert_allclose(got, want, rtol=1e-6)


def test_a_variance_below_zero_gives_sz_zero_not_nan(plane):
    """What the variances add up to is clipped at 0 before its square root."""
    rows = plane[2].transformed_precision(AT[:1], np.array([[0.0, 0.0, -1.0]]))
    assert rows[0]["sz"] == 0.0


def test_a_one_point_shift_has_no_precision_of_its_heights():
    """One point, scale fixed and rotation locked: no redundancy, sz unknown (nan)."""
    gnss, grid = job(n=1)
    result = fit_site(gnss, grid, crs="EPSG:4937", projection="EPSG:25832", vertical="shift",
                      fixed_scale=1.0, locked=("rz",))
    assert result.vertical_fit.dof == 0
    rows = result.transformed_precision(AT[:2], np.array([1e-6, 1e-6]))
    assert [np.isnan(row["sz"]) for row in rows] == [True, True]


# ---------------------------------------------------------------------- the vertical model
def test_the_vertical_models_jacobian_and_parameters():
    """d residual / d theta = -[1, u, v] of the rows asked for; theta0 + theta."""
    u, v = np.array([1.0, -2.0, 3.0]), np.array([4.0, 5.0, -6.0])
    param = VerticalParametrization((u, v), [0.1, 0.2, 0.3], "plane", [0.5, 1e-6, -2e-6])
    J = param.jacobian(np.array([0.1, 0.0, 0.0]), [0, 2])
    np.testing.assert_array_equal(J, -np.array([[[1.0, 1.0, 4.0]], [[1.0, 3.0, -6.0]]]))
    np.testing.assert_array_equal(param.transform(np.array([0.25, 1e-6, 1e-6])),
                                  [0.75, 2e-6, -1e-6])


SWAPPED_95 = ("latitude 95 is outside -90..90, but setting measured_crs = ETRS89 holds "
              "latitude, longitude, height (degrees, metres): latitude and longitude look "
              "swapped: give them in this order, or title the columns lat, lon, h")


def test_moved_points_out_of_range_are_named_by_their_position(plane):
    """Coordinates given without rows: the point's position, after the label if any."""
    result = plane[2]
    coords = [[50.11, 8.68, 150.0], [95.0, 8.0, 150.0]]
    assert str(refused(result.moved, coords)) == "point 2, column x: " + SWAPPED_95
    assert str(refused(result.moved, coords, label="p.csv")) == \
        "p.csv, point 2, column x: " + SWAPPED_95


def test_moved_refuses_complex_coordinates(plane):
    with pytest.raises(TypeError):
        plane[2].moved([[50.11 + 1j, 8.68, 150.0]])


def test_a_rotation_written_as_text_is_refused_as_an_edited_file(plane):
    data = edited(plane[3])
    data["horizontal"]["rotation_deg"] = str(data["horizontal"]["rotation_deg"])
    with pytest.raises(InputError) as info:
        check_views(data, data["proj_string"])
    assert str(info.value) == ("the parameter file's proj_string disagrees with its "
                               "horizontal / vertical blocks: use the parameters a coordfit "
                               "fit wrote, unedited")


def test_vertical_none_leaves_the_heights_as_they_are():
    """Mode none applies no offset, whatever values it was given, as its pipeline (no
    vertoffset step) does in pyproj."""
    crs = measured_crs("EPSG:4937")
    T = SiteTransform(crs, projection_of("local", crs, centre=(50.0, 8.0)), (), None,
                      Helmert2DTransform(1.0, 0.0, 1000.0, 2000.0), "none", (0.5,),
                      SlopeGeometry(50.0, 8.0, GRS80_A, GRS80_RF))
    points = np.array([[50.0, 8.0, 100.0], [50.01, 8.02, 250.0]])
    got = T.apply(points)
    assert got[:, 2].tolist() == [100.0, 250.0]
    assert "vertoffset" not in T.proj_string()
    want = np.column_stack(pyproj.Transformer.from_pipeline(T.proj_string()).transform(
        *points.T))
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)


def test_the_helmert2d_note_says_it_acts_on_the_projected_points(plane):
    assert plane[3]["helmert2d"]["note"] == ("angle counter-clockwise; acts on the projected "
                                             "measured points (see projection)")


def site_transform(crs_text, vertical, values, *, geoid=None, datum=(), angle=0.0):
    crs = measured_crs(crs_text)
    return SiteTransform(crs, projection_of("local", crs, centre=(50.0, 8.0)), datum, geoid,
                         Helmert2DTransform(1.0, angle, 1000.0, 2000.0), vertical, values,
                         SlopeGeometry(50.0, 8.0, GRS80_A, GRS80_RF))


TMERC = ("+proj=tmerc +lat_0=50.0 +lon_0=8.0 +k=1 +x_0=0 +y_0=0 +a=6378137.0 "
         "+rf=298.257222101")


def test_the_pipeline_of_a_site_calibration_step_by_step(tmp_path):
    """Axis swap, the datum change, radians, the geoid, the vertical offset and slopes
    (in arc-seconds), the projection, the plane Helmert; -0 written 0."""
    path = gtx(tmp_path / "geoid.gtx", 47.5)
    datum = ("+proj=push +v_3", "+proj=cart +ellps=GRS80", "+proj=pop +v_3")
    T = site_transform("EPSG:4937", "plane", (-0.0, 1e-5, -2e-5), geoid=path, datum=datum)
    steps = pipeline_steps(T.proj_string())
    assert T.proj_string().startswith("+proj=pipeline +step ")
    assert steps[:5] == ["+proj=axisswap +order=2,1", *datum, TO_RADIANS]
    # the grid by its name in the pipeline; by its path where this process runs it
    assert steps[5] == "+proj=vgridshift +grids=geoid.gtx +multiplier=-1"
    assert pipeline_steps(T.proj_string(grid_path=True))[5] == (
        f"+proj=vgridshift +grids={path} +multiplier=-1")
    offset = step_values(steps[6])
    assert steps[6].split()[0] == "+proj=vertoffset"
    assert set(offset) == {"lat_0", "lon_0", "dh", "slope_lat", "slope_lon", "a", "rf"}
    assert (offset["lat_0"], offset["lon_0"], offset["dh"]) == ("50.0", "8.0", "0.0")
    assert float(offset["slope_lat"]) == pytest.approx(1e-5 * 180 / np.pi * 3600, rel=1e-15)
    assert float(offset["slope_lon"]) == pytest.approx(-2e-5 * 180 / np.pi * 3600, rel=1e-15)
    assert (offset["a"], offset["rf"]) == ("6378137.0", "298.257222101")
    assert steps[7:] == [TMERC, "+proj=helmert +x=1000.0 +y=2000.0 +s=1.0 +theta=0.0"]
    assert len(steps) == 9


def test_a_longitude_first_pipeline_without_vertical_steps():
    """No axis swap for a longitude-first CRS, no vertoffset for mode none; the plane
    Helmert's theta is -3600 times the angle."""
    T = site_transform("OGC:CRS84h", "none", (), angle=0.25)
    wgs84 = TMERC.replace("298.257222101", "298.257223563")
    assert T.proj_string() == ("+proj=pipeline +step " + TO_RADIANS + " +step " + wgs84
                               + " +step +proj=helmert +x=1000.0 +y=2000.0 +s=1.0 "
                               "+theta=-900.0")
