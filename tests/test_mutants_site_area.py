"""Where a site calibration's points may lie (coordfit.engine.site.crs, pipeline, result,
frames): one site's extent, the projection's area of use with its edges included, a
stored calibration given points in the measured CRS's axis order (columns titled lat,
lon swapped for a longitude-first CRS) and far points refused, each distance from a
haversine of the test's own and each transform against PROJ."""
import copy
import json
from types import SimpleNamespace

import numpy as np
import pyproj
import pytest
from test_mutants_site_pipeline import LOOKS, job

from coordfit.engine.errors import InputError
from coordfit.engine.points import PointSet
from coordfit.engine.site import fit_site
from coordfit.engine.site.crs import (
    Projection,
    _meets,
    _steps,
    check_one_site,
    lon_span,
    measured_crs,
)
from coordfit.engine.site.frames import table_in_fit
from coordfit.engine.site.pipeline import StoredPipeline, pipeline_grids

R_EARTH = 6371008.8  # the mean earth radius (IUGG), as the module's great circles take it


def haversine_m(lat, lon, lat0, lon0):
    p, p0, dl = np.radians(lat), np.radians(lat0), np.radians(np.subtract(lon, lon0))
    h = np.sin((p - p0) / 2) ** 2 + np.cos(p) * np.cos(p0) * np.sin(dl / 2) ** 2
    return 2 * R_EARTH * np.arcsin(np.sqrt(h))


def refusal(call, *args, **kwargs):
    with pytest.raises(InputError) as info:
        call(*args, **kwargs)
    return info.value


# ---------------------------------------------------------------------- check_one_site
def one_site(name, km, lat0, lon0):
    return (f"point {name} lies {km:,.0f} km from the other points' centre ({lat0:.5f}, "
            f"{lon0:.5f}), farther than a site calibration spans: check its latitude and "
            "longitude (longitudes above 180 are read as 0..360)")


@pytest.mark.parametrize("crs, order", [("EPSG:4937", [0, 1, 2]), ("OGC:CRS84h", [1, 0, 2])])
def test_a_point_far_from_the_others_is_refused_naming_it(crs, order):
    """The far point (second of four, 575 km from the mean of all) is named with its row
    and its distance from the plain mean of the other three, in either axis order."""
    lat = np.array([50.10, 57.00, 50.12, 50.11])
    lon = np.array([8.67, 8.70, 8.69, 8.68])
    coords = np.column_stack([lat, lon, np.zeros(4)])[:, order]
    ps = PointSet(names=("a", "b", "c", "d"), coords=coords, label="gnss.csv",
                  rows=(2, 3, 4, 5))
    lat0, lon0 = lat[[0, 2, 3]].mean(), lon[[0, 2, 3]].mean()
    km = haversine_m(57.0, 8.70, lat0, lon0) / 1000.0
    assert round(km) == 766
    err = refusal(check_one_site, ps, measured_crs(crs))
    assert str(err) == "gnss.csv, row 3: " + one_site("b", km, lat0, lon0)
    assert err.row == 3


def test_two_points_too_far_apart_are_refused():
    """Two points: the one farther from their mean is named, measured from the other.
    (50, 8) lies 605 km, (58, 20) 580 km from (54, 14): a degree of longitude is longer
    in the south."""
    lat, lon = np.array([50.0, 58.0]), np.array([8.0, 20.0])
    d = haversine_m(lat, lon, 54.0, 14.0)
    assert d[0] > 500_000.0 and d[0] - d[1] > 20_000.0
    ps = PointSet(names=("a", "b"), coords=np.column_stack([lat, lon, [0.0, 0.0]]),
                  label="gnss.csv", rows=(7, 8))
    km = haversine_m(50.0, 8.0, 58.0, 20.0) / 1000.0
    err = refusal(check_one_site, ps, measured_crs("EPSG:4937"))
    assert str(err) == "gnss.csv, row 7: " + one_site("a", km, 58.0, 20.0)


def test_a_site_spanning_just_under_500_km_is_taken():
    """The far point 499 km from the mean of both (a single point alone is never far)."""
    lat = np.array([50.0, 50.0 + 2 * 499_000.0 / R_EARTH * 180.0 / np.pi])
    assert abs(haversine_m(lat[1], 8.0, lat.mean(), 8.0) - 499_000.0) < 1.0
    ps = PointSet.from_array(np.column_stack([lat, [8.0, 8.0], [0.0, 0.0]]))
    check_one_site(ps, measured_crs("EPSG:4937"))
    check_one_site(PointSet.from_array([[50.0, 8.0, 0.0]]), measured_crs("EPSG:4937"))


# ---------------------------------------------------------------------- Projection.outside
# areas of use whose bounds are binary fractions, so that the edges survive the wrap of
# longitudes into -180..180 to the last bit
EUROPE = Projection("EPSG:25832", (), None, "UTM 32N", area=(6.0, 38.75, 12.0, 84.25))
ACROSS = Projection("EPSG:2193", (), None, "NZTM", area=(160.5, -56.0, -171.25, -25.875))
MERIDIAN = Projection("X", (), None, "a meridian", area=(10.0, 0.0, 10.0, 5.0))


@pytest.mark.parametrize("projection, lon, lat, outside", [
    (EUROPE, 6.0, 50.0, False), (EUROPE, 12.0, 50.0, False),        # the edges are in it
    (EUROPE, 9.0, 38.75, False), (EUROPE, 9.0, 84.25, False),
    (EUROPE, 5.999, 50.0, True), (EUROPE, 12.001, 50.0, True),
    (EUROPE, 9.0, 38.749, True), (EUROPE, 9.0, 84.251, True),
    (EUROPE, 369.0, 50.0, False),                                    # longitudes 0..360
    (ACROSS, 160.5, -40.0, False), (ACROSS, -171.25, -40.0, False),
    (ACROSS, 180.0, -40.0, False), (ACROSS, 175.0, -56.0, False), (ACROSS, 175.0, -25.875, False),
    (ACROSS, 160.4, -40.0, True), (ACROSS, -171.2, -40.0, True), (ACROSS, 0.0, -40.0, True),
    (ACROSS, 175.0, -25.87, True),
    (MERIDIAN, 10.0, 1.0, False), (MERIDIAN, 20.0, 1.0, True),     # west equal to east
])
def test_the_area_of_use_holds_its_edges(projection, lon, lat, outside):
    got = projection.outside([lon], [lat])
    assert got.dtype == np.bool_ and got.tolist() == [outside]


def test_a_local_projection_has_no_point_outside():
    got = Projection("local", (), None, "local").outside([8.0, 200.0], [50.0, 95.0])
    assert got.dtype == np.bool_ and (~got).tolist() == [True, True]


def test_the_longitude_span_of_a_site():
    """West and east from the site's centre, across the antimeridian too."""
    assert lon_span([10.0, 12.0, 11.0]) == (10.0, 12.0)
    assert lon_span([179.5, -179.75, 179.75]) == (179.5, -179.75)
    assert lon_span([8.0]) == (8.0, 8.0)


# ---------------------------------------------------------------------- _meets
NEW_ZEALAND = SimpleNamespace(west=160.6, south=-55.95, east=-171.2, north=-25.88)


@pytest.mark.parametrize("bounds, meets", [
    ((175.0, -25.88, 176.0, -20.0), True),     # north of it, touching
    ((175.0, -60.0, 176.0, -55.95), True),     # south of it, touching
    ((175.0, -25.0, 176.0, -20.0), False),     # north of it
    ((150.0, -40.0, 160.6, -39.0), True),      # west of it, touching
    ((-171.2, -40.0, -170.0, -39.0), True),    # east of it, touching
    ((20.0, -40.0, 20.0, -39.0), False),       # a site on one meridian, west of it
    ((170.0, -40.0, 170.0, -39.0), True),      # a site on one meridian, in it
])
def test_a_site_touching_an_area_across_the_antimeridian_meets_it(bounds, meets):
    """Edges count as meeting, as PROJ's area of interest takes them; the area as PROJ
    gives New Zealand's (NZGD2000)."""
    assert _meets(NEW_ZEALAND, bounds) is meets


# ---------------------------------------------------------------------- _steps
def test_a_pipeline_without_steps_has_none():
    assert _steps("proj=pipeline ellps=GRS80") == []


def test_a_parameter_is_keyed_by_its_name_even_if_its_value_holds_an_equals_sign():
    """A step's own ``+title=a=b`` keeps the pipeline's global ``+title`` out."""
    assert _steps("proj=pipeline title=x step proj=cart title=a=b") == [
        "+proj=cart +title=a=b"]


# ---------------------------------------------------------------------- pipeline_grids
def test_the_grids_of_a_pipeline_quoted_or_not():
    text = ('+proj=pipeline +step +proj=vgridshift +grids=egm96_15.gtx +multiplier=1 '
            '+step +proj=vgridshift +grids="/my grids/g.gtx" +multiplier=-1')
    assert pipeline_grids(text) == ["egm96_15.gtx", "/my grids/g.gtx"]


# ---------------------------------------------------------------------- a stored calibration
@pytest.fixture(scope="module")
def calibrations():
    """The same job fitted with a latitude-first and a longitude-first measured CRS (WGS 84
    both, projected to UTM 32N), each as its transform and its JSON read back."""
    gnss, grid = job()
    lon_first = PointSet.from_array(gnss.coords[:, [1, 0, 2]], names=gnss.names, label="gnss")
    out = {}
    for key, ps, crs in (("lat", gnss, "EPSG:4979"), ("lon", lon_first, "OGC:CRS84h")):
        result = fit_site(ps, grid, crs=crs, projection="EPSG:32632")
        out[key] = (result, json.loads(json.dumps(result.to_dict())))
    return gnss, out


def test_the_parameter_file_keeps_the_measured_axis_order(calibrations):
    _, fits = calibrations
    assert StoredPipeline.from_dict(fits["lat"][1]).lat_first is True
    assert StoredPipeline.from_dict(fits["lon"][1]).lat_first is False


def titled(coords, names=None, label="p.csv"):
    coords = np.asarray(coords, dtype=float)
    return PointSet(names=tuple(names or (f"Q{k}" for k in range(len(coords)))),
                    coords=coords, label=label, rows=tuple(range(2, 2 + len(coords))),
                    lat_lon_titled=True)


def test_columns_titled_lat_lon_go_into_a_longitude_first_calibration(calibrations):
    """Latitude in x by its title: the longitude-first calibration gets longitude,
    latitude, and lands where the fit put the points; a latitude-first one takes them
    as they are."""
    gnss, fits = calibrations
    result, data = fits["lon"]
    T = StoredPipeline.from_dict(data)
    given = T.given_points(titled(gnss.coords))
    np.testing.assert_array_equal(given.coords, gnss.coords[:, [1, 0, 2]])
    np.testing.assert_allclose(T.apply(given.coords),
                               result.transform.apply(gnss.coords[:, [1, 0, 2]]),
                               rtol=0, atol=1e-9)
    on_site = result.measured_points(titled(gnss.coords))
    np.testing.assert_array_equal(on_site.coords, gnss.coords[:, [1, 0, 2]])
    ps = titled(gnss.coords)
    assert StoredPipeline.from_dict(fits["lat"][1]).given_points(ps) is ps
    assert fits["lat"][0].measured_points(ps) is ps


def far_message(data, km):
    area = data["calibration_area"]
    return (f"p.csv, row 3: point Q1 lies {km:,.0f} km from the calibration's site (centre "
            f"{area['lat']:.5f}, {area['lon']:.5f}, radius {area['radius_m']:,.0f} m): latitude "
            "and longitude look swapped, or the point is not on this site")


@pytest.mark.parametrize("key", ["lat", "lon"])
def test_a_far_point_is_refused_in_either_axis_order(calibrations, key):
    """The second point 0.5 degrees north of the site, given in the CRS's own order,
    to the stored calibration and to the fit's result."""
    _, fits = calibrations
    result, data = fits[key]
    area = data["calibration_area"]
    km = haversine_m(50.61, 8.68, area["lat"], area["lon"]) / 1000.0
    coords = np.array([[50.11, 8.68, 150.0], [50.61, 8.68, 150.0]])
    if key == "lon":
        coords = coords[:, [1, 0, 2]]
    ps = PointSet(names=("Q0", "Q1"), coords=coords, label="p.csv", rows=(2, 3))
    assert str(refusal(StoredPipeline.from_dict(data).given_points, ps)) == far_message(data,
                                                                                       km)
    assert str(refusal(result.measured_points, ps)) == far_message(data, km)


def test_a_calibration_without_its_area_takes_far_points(calibrations):
    """A parameter file without calibration_area (as older versions wrote) checks no
    distance: a point 5 degrees off is transformed as PROJ runs the pipeline."""
    _, fits = calibrations
    data = dict(fits["lat"][1])
    del data["calibration_area"]
    T = StoredPipeline.from_dict(data)
    ps = PointSet.from_array([[55.11, 8.68, 150.0]])
    assert T.given_points(ps) is ps
    want = pyproj.Transformer.from_pipeline(data["proj_string"]).transform(55.11, 8.68, 150.0)
    np.testing.assert_allclose(T.apply(ps.coords)[0], want, rtol=0, atol=1e-9)


def test_the_inverse_of_a_site_transform_takes_grid_points_back(calibrations):
    """Several grid points at once back to latitude, longitude, height, as PROJ runs the
    pipeline backwards."""
    gnss, fits = calibrations
    T = fits["lat"][0].transform
    on_grid = T.apply(gnss.coords)
    back = pyproj.Transformer.from_pipeline(T.proj_string()).transform(
        *on_grid.T, direction="INVERSE")
    np.testing.assert_allclose(T.inverse_apply(on_grid), np.column_stack(back), rtol=0,
                               atol=1e-12)
    np.testing.assert_allclose(T.inverse_apply(on_grid), gnss.coords, rtol=0, atol=1e-8)


# ---------------------------------------------------------------------- an edited origin
@pytest.mark.parametrize("key", ["origin_lat", "origin_lon"])
def test_an_edited_slope_origin_is_refused(calibrations, key):
    data = copy.deepcopy(calibrations[1]["lat"][1])
    data["vertical"][key] += 0.001
    assert str(refusal(StoredPipeline.from_dict, data)) == (
        "the parameter file's proj_string disagrees with its horizontal / vertical blocks: "
        "use the parameters a coordfit fit wrote, unedited")


def test_an_edited_parameter_table_read_back_is_refused_in_the_tables_words(calibrations):
    data = copy.deepcopy(calibrations[1]["lat"][1])
    data["horizontal"]["tx"] += 1.0
    err = refusal(StoredPipeline.from_dict, data, table="Params!A1:C20")
    assert str(err) == (
        "Params!A1:C20: the parameter table's proj_string disagrees with its tx, ty, scale, "
        "angle_deg, dh and slope rows: use the table a coordfit fit returned, unedited")


# ---------------------------------------------------------------------- grid points back
LAT_FIRST_GRID = ("+proj=pipeline +step +proj=axisswap +order=2,1 +step +proj=unitconvert "
                  "+xy_in=deg +xy_out=rad +step +proj=tmerc +lat_0=50.11 +lon_0=8.68 +k=1 "
                  "+x_0=0 +y_0=0 +ellps=GRS80 +step +proj=helmert +x=0 +y=0 +s=0.01 +theta=0")
TM = pyproj.Transformer.from_pipeline(
    "+proj=pipeline +step +proj=unitconvert +xy_in=deg +xy_out=rad +step +proj=tmerc "
    "+lat_0=50.11 +lon_0=8.68 +k=1 +x_0=0 +y_0=0 +ellps=GRS80")


def back_m(x):
    """Metres from the site's centre of grid point (x, 0) taken back by PROJ (the grid
    is the transverse Mercator divided by 100)."""
    lon, lat = TM.transform(100.0 * x, 0.0, direction="INVERSE")
    return float(haversine_m(lat, lon, 50.11, 8.68))


@pytest.mark.parametrize("metres, radius, off", [
    (1000.5, 100.0, True), (999.5, 100.0, False),      # a kilometre at least
    (2500.0, 1000.0, True), (1900.0, 1000.0, False),   # beyond it, twice the radius
])
def test_grid_points_taken_back_to_a_latitude_first_site(metres, radius, off):
    """The inverse of a latitude-first calibration measures its points' distance with
    the latitude in x."""
    x = metres / (back_m(10.0) / 10.0)
    assert abs(back_m(x) - metres) < 0.05
    T = StoredPipeline(LAT_FIRST_GRID)
    T.lat_first, T.area = True, (50.11, 8.68, radius)
    ps = PointSet.from_array([[x, 0.0, 0.0]], label="g.csv")
    if off:
        assert str(refusal(T.given_points, ps, inverse=True)) == LOOKS
    else:
        assert T.given_points(ps, inverse=True) is ps


# ---------------------------------------------------------------------- table_in_fit
def test_a_table_titled_lat_lon_in_a_longitude_first_frame_is_put_in_its_order():
    """x the latitude by its title: checked and converted as longitude, latitude (a
    latitude of 50 in y would be refused otherwise: 8 is no longitude out of range, but
    the converted point would be PROJ's CRS84h -> geocentric of (50, 8))."""
    ps = PointSet(names=("a",), coords=[[50.0, 8.0, 100.0]], label="m.csv",
                  lat_lon_titled=True)
    steps = ("+proj=unitconvert +xy_in=deg +xy_out=rad",
             "+proj=cart +ellps=WGS84")
    got = table_in_fit(ps, "OGC:CRS84h", "measured_crs", steps)
    want = pyproj.Transformer.from_crs("OGC:CRS84h", "EPSG:4978").transform(8.0, 50.0, 100.0)
    np.testing.assert_allclose(got.coords[0], want, rtol=0, atol=1e-6)
