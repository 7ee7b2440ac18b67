"""The CRSs of a 3D fit (coordfit.engine.site.frames): the settings' refusals word for
word with their hints, the PROJ steps into and out of geocentric coordinates (written out
here, and run against pyproj's own conversions and the textbook sphere), the tables taken
into the fit, and a stored pipeline's checks of the points given to it."""
import numpy as np
import pyproj
import pytest

from coordfit.engine.errors import InputError
from coordfit.engine.points import PointSet
from coordfit.engine.site.frames import FramePipeline, frame_crs, frame_of, table_in_fit

KINDS = ("a geographic CRS (latitude, longitude, ellipsoidal height: EPSG:4937, EPSG:4979) "
         "or a geocentric one (EPSG:4936, EPSG:4978)")
GRS80_CART = "+proj=cart +a=6378137.0 +rf=298.257222101"
TO_RAD = "+proj=unitconvert +xy_in=deg +xy_out=rad"
TO_DEG = "+proj=unitconvert +xy_in=rad +xy_out=deg"
SWAP = "+proj=axisswap +order=2,1"
# a geographic CRS PROJ reads, on an "ellipsoid" of inverse flattening 0.5 (b = -a), which
# PROJ's cart step refuses
ODD_WKT = ('GEOGCRS["odd",DATUM["odd",ELLIPSOID["odd",6378137,0.5,LENGTHUNIT["metre",1]]],'
           'PRIMEM["Greenwich",0,ANGLEUNIT["degree",0.0174532925199433]],CS[ellipsoidal,3],'
           'AXIS["latitude",north,ORDER[1],ANGLEUNIT["degree",0.0174532925199433]],'
           'AXIS["longitude",east,ORDER[2],ANGLEUNIT["degree",0.0174532925199433]],'
           'AXIS["ellipsoidal height",up,ORDER[3],LENGTHUNIT["metre",1]]]')


def run(steps, coords):
    """The steps as one PROJ pipeline, on (n, 3) coordinates."""
    tr = pyproj.Transformer.from_pipeline(" ".join(["+proj=pipeline",
                                                    *[f"+step {s}" for s in steps]]))
    return np.column_stack(tr.transform(*np.asarray(coords, dtype=float).T))


def refusal(call, *args):
    with pytest.raises(InputError) as info:
        call(*args)
    return info.value


# ---------------------------------------------------------------------- frame_crs
def test_an_unknown_crs_names_the_setting_what_to_give_and_suggests_etrs89():
    """The measured setting is named (frame_of passes it), KINDS follow, EPSG:4937 is
    the suggested value."""
    err = refusal(frame_of, "EPSG:999999")
    assert str(err) == ("setting measured_crs is 'EPSG:999999': PROJ does not know this CRS; "
                        "give " + KINDS)
    assert err.hint == (("measured_crs", "EPSG:4937"),)


def test_a_projected_crs_is_refused_pointing_to_the_site_model():
    err = refusal(frame_crs, "EPSG:25832", "reference_crs")
    assert str(err) == ("setting reference_crs is 'EPSG:25832' (ETRS89 / UTM zone 32N): a "
                        "projected CRS (a grid); a 3D model works on geographic or geocentric "
                        "coordinates: give " + KINDS + ", or use model = site to calibrate GNSS "
                        "points onto a grid")
    assert err.hint == (("model", "site"),)


def test_a_vertical_crs_is_neither_geographic_nor_geocentric():
    err = refusal(frame_crs, "EPSG:5703", "reference_crs")
    assert str(err) == ("setting reference_crs is 'EPSG:5703' (NAVD88 height): it is neither "
                        "geographic nor geocentric; give " + KINDS + ", or leave it blank for "
                        "plain coordinates")
    assert err.hint == (("reference_crs", None),)


def test_a_spherical_planetocentric_crs_with_an_ellipsoid_is_neither_either():
    """IAU_2015:19902 has an ellipsoid but spherical coordinates: refused as neither
    geographic nor geocentric (not for its units)."""
    crs = pyproj.CRS("IAU_2015:19902")
    assert crs.ellipsoid is not None and not (crs.is_geographic or crs.is_geocentric)
    err = refusal(frame_crs, "IAU_2015:19902", "measured_crs")
    assert str(err) == ("setting measured_crs is 'IAU_2015:19902' (Mercury (2015) / Ocentric): "
                        "it is neither geographic nor geocentric; give " + KINDS + ", or leave "
                        "it blank for plain coordinates")


def test_a_crs_in_grads_is_refused_naming_its_units():
    """NTF (Paris), EPSG:4807, is 2D in grads; made 3D its axes are grad, grad, metre."""
    err = refusal(frame_crs, "EPSG:4807", "measured_crs")
    assert str(err) == ("setting measured_crs is 'EPSG:4807' (NTF (Paris)): its axes are in "
                        "grad, grad, metre, but coordfit converts degrees and metres only; "
                        "give " + KINDS)
    assert err.hint == (("measured_crs", None),)


def test_a_2d_geographic_crs_is_made_3d():
    crs = frame_crs("EPSG:4258", "measured_crs")
    assert [a.unit_name for a in crs.axis_info] == ["degree", "degree", "metre"]


# ---------------------------------------------------------------------- frame_of
def test_no_crs_at_all_is_a_frame_of_plain_coordinates():
    """frame_of() and frame_of(crs) alone: the blank settings convert nothing."""
    f = frame_of()
    assert (f.measured_steps, f.reference_steps, f.to_reference_steps) == ((), (), ())
    assert f.reference_ellipsoid is None and not f.converts
    g = frame_of("EPSG:4937")
    assert g.measured_steps == (SWAP, TO_RAD, GRS80_CART) and g.reference_steps == ()


def test_the_steps_out_to_a_geographic_reference_undo_the_steps_in():
    """Into geocentric: swap, radians, cart; out: inverse cart, degrees, swap, written
    out, and they agree with pyproj's ETRS89 geocentric -> geographic conversion."""
    f = frame_of("EPSG:4936", "EPSG:4937")
    assert f.measured_steps == ()
    assert f.to_reference_steps == (SWAP, TO_RAD, GRS80_CART)
    assert f.reference_steps == (f"+inv {GRS80_CART}", TO_DEG, SWAP)
    assert f.reference_ellipsoid == ("GRS 1980", 6378137.0, 298.257222101)
    xyz = np.array([[4067950.2935, 571713.1298, 4862865.6420],
                    [3980000.0, 700000.0, 4950000.0]])
    want = np.column_stack(pyproj.Transformer.from_crs("EPSG:4936", "EPSG:4937").transform(
        *xyz.T))
    np.testing.assert_allclose(run(f.reference_steps, xyz), want, rtol=0, atol=1e-9)


def test_a_sphere_goes_to_geocentric_by_its_radius():
    """EPSG:4047 lies on the GRS 1980 authalic sphere (R = 6371007 m): the cart step takes
    +R, and the result is the textbook R cos(lat) cos(lon), ... plus the height."""
    f = frame_of("EPSG:4047")
    assert f.measured_steps == (SWAP, TO_RAD, "+proj=cart +R=6371007.0")
    lat, lon, h = 50.0, 8.0, 100.0
    p, q, r = np.radians(lat), np.radians(lon), 6371007.0 + h
    want = [r * np.cos(p) * np.cos(q), r * np.cos(p) * np.sin(q), r * np.sin(p)]
    np.testing.assert_allclose(run(f.measured_steps, [[lat, lon, h]])[0], want, atol=1e-6)


@pytest.mark.parametrize("measured, reference", [(ODD_WKT, ""), ("", ODD_WKT),
                                                 (ODD_WKT, "EPSG:4936")])
def test_crss_whose_steps_proj_cannot_run_are_refused_naming_both_settings(measured,
                                                                           reference):
    """A CRS with a flattening PROJ's cart step refuses, on either side or alone."""
    err = refusal(frame_of, measured, reference)
    assert str(err) == (f"PROJ cannot convert between setting measured_crs = {measured!r} and "
                        f"setting reference_crs = {reference!r}; give {KINDS} for each")
    assert err.hint == (("measured_crs", "EPSG:4937"), ("reference_crs", "EPSG:4937"))


@pytest.mark.parametrize("reference, lat_first", [("", True), ("EPSG:4936", True),
                                                  ("EPSG:4937", True), ("OGC:CRS84h", False)])
def test_the_reference_axis_order(reference, lat_first):
    """Latitude first unless the reference is a longitude-first geographic CRS."""
    assert frame_of("EPSG:4937", reference).reference_lat_first is lat_first


# ---------------------------------------------------------------------- table_in_fit
def test_a_table_with_an_unknown_crs_names_its_setting():
    ps = PointSet.from_array([[50.0, 8.0, 1.0]])
    err = refusal(table_in_fit, ps, "EPSG:999999", "reference_crs", ())
    assert str(err) == ("setting reference_crs is 'EPSG:999999': PROJ does not know this CRS; "
                        "give " + KINDS)


def test_a_bad_latitude_in_the_reference_table_hints_at_the_reference_setting():
    ps = PointSet.from_array([[50.0, 8.0, 1.0], [95.0, 8.0, 1.0]], label="r.csv")
    err = refusal(table_in_fit, ps, "EPSG:4937", "reference_crs", (SWAP, TO_RAD, GRS80_CART))
    assert (err.source, err.row, err.column) == ("r.csv", 2, "x")
    assert err.hint == (("reference_crs", None),)


def test_a_bad_latitude_in_the_reference_table_names_the_reference_setting():
    ps = PointSet.from_array([[50.0, 8.0, 1.0], [95.0, 8.0, 1.0]], label="r.csv")
    err = refusal(table_in_fit, ps, "EPSG:4937", "reference_crs", (SWAP, TO_RAD, GRS80_CART))
    assert str(err) == ("r.csv, row 2, column x: latitude 95 is outside -90..90, but setting "
                        "reference_crs = ETRS89 holds latitude, longitude, height (degrees, "
                        "metres): latitude and longitude look swapped: give them in this "
                        "order, or title the columns lat, lon, h")
    assert err.hint == (("reference_crs", None),)
    ps = PointSet.from_array([[50.0, 8.0, 1.0], [95.0, 200.0, 1.0]], label="r.csv")
    err = refusal(table_in_fit, ps, "EPSG:4937", "reference_crs", (SWAP, TO_RAD, GRS80_CART))
    assert str(err).endswith("these are not geographic coordinates in degrees; give latitude, "
                             "longitude and ellipsoidal height, or leave reference_crs blank "
                             "for plain coordinates")


def test_latitude_and_longitude_titles_with_a_geocentric_crs_are_refused():
    ps = PointSet(names=("a",), coords=[[50.0, 8.0, 1.0]], label="r.csv", lat_lon_titled=True)
    err = refusal(table_in_fit, ps, "EPSG:4936", "reference_crs", ())
    assert str(err) == ("r.csv: the columns are titled latitude and longitude, but setting "
                        "reference_crs = 'EPSG:4936' is geocentric (X, Y, Z in metres): give the "
                        "table's geographic CRS, or its geocentric coordinates")
    assert err.hint == (("reference_crs", None),)


def test_per_axis_sigmas_do_not_carry_over_to_geocentric_axes():
    """Sigmas per axis (no covariances) are refused, with the table named."""
    ps = PointSet.from_array([[50.0, 8.0, 1.0]], sigmas=[[0.01, 0.02, 0.03]], label="m.csv")
    assert ps.covariance is None and ps.weights.ndim == 2
    err = refusal(table_in_fit, ps, "EPSG:4937", "measured_crs", (SWAP, TO_RAD, GRS80_CART))
    assert str(err) == ("m.csv: the points of setting measured_crs = 'EPSG:4937' carry per-axis "
                        "sigmas or covariances, which do not carry over to geocentric axes: "
                        "give one sigma per point (metres), or none")
    assert err.source == "m.csv"


def test_a_table_with_one_sigma_per_point_is_taken_to_geocentric_whole():
    """Coordinates as pyproj converts ETRS89 to geocentric; names, weights, label, rows
    and from_sigmas kept."""
    lat_lon_h = [[50.0, 8.0, 100.0], [50.1, 8.2, 250.0]]
    ps = PointSet(names=("a", "b"), coords=lat_lon_h, weights=[1e4, 2.5e3], label="m.csv",
                  rows=(4, 7), from_sigmas=True)
    out = table_in_fit(ps, "EPSG:4937", "measured_crs", (SWAP, TO_RAD, GRS80_CART))
    want = np.column_stack(pyproj.Transformer.from_crs("EPSG:4937", "EPSG:4936").transform(
        *np.array(lat_lon_h).T))
    np.testing.assert_allclose(out.coords, want, rtol=0, atol=1e-6)
    assert out.names == ("a", "b") and out.weights.tolist() == [1e4, 2.5e3]
    assert (out.label, out.rows, out.from_sigmas) == ("m.csv", (4, 7), True)


# ---------------------------------------------------------------------- FramePipeline
STEP = "+proj=helmert +x=1 +y=2 +z=3"


def stored(measured, reference="EPSG:4936", step=STEP):
    f = frame_of(measured, reference)
    return FramePipeline.from_frame_dict({"proj_string": f.pipeline(step),
                                          "frame": f.to_dict()}, step)


def test_a_pipeline_without_the_parameters_step_is_refused():
    f = frame_of("EPSG:4937", "EPSG:4936")
    err = refusal(FramePipeline.from_frame_dict, {"proj_string": f.pipeline(STEP)},
                  "+proj=helmert +x=1 +y=2 +z=4")
    assert str(err) == ("the parameter file's proj_string disagrees with its parameters: use "
                        "the parameters as coordfit wrote them, unedited")


def test_a_latitude_first_frame_checks_latitude_in_x():
    """Forward (the default) a latitude of 95 in x is refused, naming the axis order."""
    T = stored("EPSG:4937")
    ps = PointSet.from_array([[50.0, 8.0, 1.0], [95.0, 8.0, 1.0]], label="p.csv")
    err = refusal(T.given_points, ps)
    assert str(err) == ("p.csv, row 2, column x: latitude 95 is outside -90..90, but the "
                        "calibration takes latitude, longitude, height (degrees, metres): these "
                        "are not its GNSS points (grid points go through the inverse)")
    assert T.given_points(ps, inverse=True) is ps


def test_a_longitude_first_frame_checks_latitude_in_y():
    T = stored("OGC:CRS84h")
    ps = PointSet.from_array([[8.0, 50.0, 1.0], [8.0, 95.0, 1.0]], label="p.csv")
    err = refusal(T.given_points, ps)
    assert str(err) == ("p.csv, row 2, column y: latitude 95 is outside -90..90, but the "
                        "calibration takes longitude, latitude, height (degrees, metres): these "
                        "are not its GNSS points (grid points go through the inverse)")


def test_a_longitude_first_frame_swaps_columns_titled_lat_lon():
    """Titled lat, lon (x the latitude) the points go in as longitude, latitude, and the
    pipeline lands where pyproj's CRS84h -> geocentric conversion and the shift put them."""
    T = stored("OGC:CRS84h")
    ps = PointSet(names=("a",), coords=[[50.0, 8.0, 100.0]], lat_lon_titled=True)
    given = T.given_points(ps)
    assert given.coords.tolist() == [[8.0, 50.0, 100.0]]
    want = np.array(pyproj.Transformer.from_crs("OGC:CRS84h", "EPSG:4978").transform(
        8.0, 50.0, 100.0)) + [1.0, 2.0, 3.0]
    np.testing.assert_allclose(T.apply(given.coords)[0], want, rtol=0, atol=1e-6)


def test_a_latitude_first_frame_keeps_columns_titled_lat_lon():
    T = stored("EPSG:4937")
    ps = PointSet(names=("a",), coords=[[50.0, 8.0, 100.0]], lat_lon_titled=True)
    assert T.given_points(ps).coords.tolist() == [[50.0, 8.0, 100.0]]


def test_a_geocentric_frame_takes_its_points_unchecked():
    """A geocentric measured CRS (no measured_axis_order), or no frame block at all:
    X, Y, Z far beyond any degree range are given as they are."""
    ps = PointSet.from_array([[4067950.0, 571713.0, 4862865.0]])
    assert stored("EPSG:4936", "EPSG:4937").given_points(ps) is ps
    text = frame_of("EPSG:4936", "EPSG:4937").pipeline(STEP)
    assert FramePipeline.from_frame_dict({"proj_string": text}, STEP).given_points(ps) is ps
