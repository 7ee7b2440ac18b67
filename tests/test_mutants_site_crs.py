"""The site calibration's CRS checks (coordfit.engine.site.crs): the geoid grid's refusals
(GTX files written here byte by byte), its SHA-256 against hashlib, the ranges that tell
latitude and longitude from grid points, and the swap of latitude and longitude with
their sigmas and covariances."""
import hashlib
import os
import struct
import threading
from types import SimpleNamespace

import numpy as np
import pyproj
import pytest

from coordfit.engine.errors import InputError
from coordfit.engine.points import PointSet
from coordfit.engine.site.crs import (
    DatumChange,
    Projection,
    _meets,
    _steps,
    check_geographic_range,
    check_grid_points,
    check_on_site,
    datum_change,
    distances_m,
    geoid_grid,
    geoid_step,
    grid_sha256,
    lat_lon_swapped,
    measured_crs,
    projection_of,
)

FIX = "give a geoid grid PROJ reads (GTX or GeoTIFF)"
PROJ_REFUSES = "PROJ cannot read it as a geoid grid; give a GTX or GeoTIFF grid file"


def gtx(path, rows, cols, values):
    """A GTX grid: the header (origin 49 N 7 E, 0.5 degree steps, rows, columns; big
    endian) and ``values`` 4-byte heights of 47.5 m."""
    with open(path, "wb") as f:
        f.write(struct.pack(">4d2i", 49.0, 7.0, 0.5, 0.5, rows, cols))
        f.write(np.full(values, 47.5, dtype=">f4").tobytes())
    return str(path)


def refusal(call, *args):
    with pytest.raises(InputError) as info:
        call(*args)
    return info.value


# ---------------------------------------------------------------------- geoid_grid
def test_a_whole_gtx_grid_is_taken(tmp_path):
    path = gtx(tmp_path / "g.gtx", 2, 3, 6)
    assert os.path.getsize(path) == 40 + 4 * 6
    assert geoid_grid(path) == path


@pytest.mark.parametrize("rows, cols, values", [(1, 2, 1), (2, 1, 1), (2, 3, 5)])
def test_a_gtx_grid_cut_short_is_refused_with_its_sizes(tmp_path, rows, cols, values):
    """Even a grid of one row or one column: the header's rows x columns, the bytes they
    need (40 + 4 each) and the bytes the file has."""
    path = gtx(tmp_path / "g.gtx", rows, cols, values)
    want, size = 40 + 4 * rows * cols, 40 + 4 * values
    err = refusal(geoid_grid, path)
    assert str(err) == (f"setting geoid is {path!r}: the GTX grid is damaged or cut short (its "
                        f"header gives {rows} x {cols} values ({want} bytes), the file has "
                        f"{size} bytes); give the whole grid file")
    assert err.hint == (("geoid", None),)


@pytest.mark.parametrize("rows, cols", [(-1, 3), (0, 3), (3, 0), (3, -1)])
def test_a_gtx_header_of_no_rows_or_columns_is_left_to_proj(tmp_path, rows, cols):
    """A header of zero or negative rows or columns (a signed count) holds no grid: PROJ's
    refusal says so, not the size check, however many values follow."""
    path = gtx(tmp_path / "g.gtx", rows, cols, 3)
    assert str(refusal(geoid_grid, path)) == f"setting geoid is {path!r}: {PROJ_REFUSES}"


def test_a_device_is_not_a_grid_file():
    err = refusal(geoid_grid, os.devnull)
    assert str(err) == (f"setting geoid is {os.devnull!r}: this is not a regular file (a device "
                        f"or pipe); {FIX}")
    assert err.hint == (("geoid", None),)


def test_a_path_with_a_double_quote_cannot_go_into_a_proj_string(tmp_path):
    path = gtx(tmp_path / 'my "best" grid.gtx', 2, 3, 6)
    err = refusal(geoid_grid, path)
    assert str(err) == (f"setting geoid is {path!r}: PROJ strings cannot hold a path with a "
                        "double quote; rename the file or its folder")
    assert err.hint == (("geoid", None),)


# ---------------------------------------------------------------------- grid_sha256
def test_the_grid_digest_is_the_sha256_of_the_whole_file(tmp_path):
    """A file larger than one 1 MiB block; the digest is computed within 10 s (a read loop
    that never meets the end of the file does not return)."""
    data = bytes(range(256)) * 5000 + b"tail"
    path = tmp_path / "g.gtx"
    path.write_bytes(data)
    got = []
    worker = threading.Thread(target=lambda: got.append(grid_sha256(str(path))), daemon=True)
    worker.start()
    worker.join(10.0)
    assert not worker.is_alive(), "grid_sha256 did not return"
    assert got == [hashlib.sha256(data).hexdigest()]


# ---------------------------------------------------------------------- check_grid_points
def off_site(ps):
    return True


LOOKS = ("the points look like latitude and longitude (every x and y lies within latitude "
         "and longitude's range), but the inverse of a site calibration takes grid easting, "
         "northing and elevation: give grid points (title the columns E, N, H if these are "
         "grid coordinates), or apply the calibration forward")


@pytest.mark.parametrize("xyz", [[50.0, 200.0, 1000.0], [90.0, 360.0, 0.0],
                                 [-90.0, -360.0, 5.0]])
def test_grid_points_within_degree_range_that_land_off_site_are_refused(xyz):
    """|x| <= 90 and |y| <= 360 (the bounds included), whatever the height."""
    ps = PointSet.from_array([xyz], label="g.csv")
    err = refusal(check_grid_points, ps, off_site)
    assert str(err) == "g.csv: " + LOOKS


@pytest.mark.parametrize("xyz", [[90.5, 10.0, 0.0], [10.0, 360.5, 0.0], [500.0, 100.0, 0.0]])
def test_grid_points_beyond_degree_range_are_taken(xyz):
    """Beyond 90 in x, or 360 in y, the points are no latitude and longitude."""
    check_grid_points(PointSet.from_array([xyz]), off_site)


# ---------------------------------------------------------------------- check_geographic_range
@pytest.mark.parametrize("lat_col, order, column", [(0, "latitude, longitude", "x"),
                                                    (1, "longitude, latitude", "y")])
def test_a_latitude_out_of_range_names_the_order_row_and_column(lat_col, order, column):
    coords = np.array([[50.0, 8.0, 1.0], [95.0, 8.0, 1.0]])[:, [lat_col, 1 - lat_col, 2]]
    ps = PointSet(names=("a", "b"), coords=coords, label="p.csv", rows=(3, 9))
    err = refusal(check_geographic_range, ps, lat_col, lat_col == 0)
    assert str(err) == (f"p.csv, row 9, column {column}: latitude 95 is outside -90..90, but "
                        f"the calibration takes {order}, height (degrees, metres): these are "
                        "not its GNSS points (grid points go through the inverse)")
    assert (err.row, err.column) == (9, column)


# ---------------------------------------------------------------------- lat_lon_swapped
def test_swapping_latitude_and_longitude_swaps_their_sigmas_and_covariances():
    """x and y change places in the coordinates, the per-axis weights and each 3x3
    covariance (P C P^T with the permutation P); names, label, rows, from_sigmas kept."""
    cov = np.array([[[4.0, 0.5, 0.1], [0.5, 9.0, 0.2], [0.1, 0.2, 16.0]],
                    [[1.0, -0.3, 0.0], [-0.3, 2.0, 0.4], [0.0, 0.4, 3.0]]]) * 1e-6
    ps = PointSet(names=("a", "b"), coords=[[50.0, 8.0, 1.0], [51.0, 9.0, 2.0]],
                  weights=1.0 / np.einsum("kii->ki", cov), label="p.csv", rows=(2, 5),
                  from_sigmas=True, covariance=cov)
    out = lat_lon_swapped(ps)
    P = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    assert out.coords.tolist() == [[8.0, 50.0, 1.0], [9.0, 51.0, 2.0]]
    np.testing.assert_array_equal(out.weights, 1.0 / (np.array([[9.0, 4.0, 16.0],
                                                                [2.0, 1.0, 3.0]]) * 1e-6))
    np.testing.assert_array_equal(out.covariance, P @ cov @ P.T)
    assert (out.names, out.label, out.rows, out.from_sigmas) == (("a", "b"), "p.csv", (2, 5),
                                                                 True)


def test_swapping_keeps_one_weight_per_point():
    ps = PointSet(names=("a", "b"), coords=[[50.0, 8.0, 1.0], [51.0, 9.0, 2.0]],
                  weights=[4.0, 9.0])
    out = lat_lon_swapped(ps)
    assert out.weights.tolist() == [4.0, 9.0] and out.covariance is None
    assert out.coords.tolist() == [[8.0, 50.0, 1.0], [9.0, 51.0, 2.0]]


# ---------------------------------------------------------------------- projection_of
def test_a_local_projection_at_minus_zero_writes_plain_zeros():
    """A centre of -0.0 (latitude and longitude) is written 0.0 in the PROJ step."""
    p = projection_of("local", measured_crs("EPSG:4937"), centre=(-0.0, -0.0))
    assert p.steps == ("+proj=tmerc +lat_0=0.0 +lon_0=0.0 +k=1 +x_0=0 +y_0=0 +a=6378137.0 "
                       "+rf=298.257222101",)


# ---------------------------------------------------------------------- check_on_site
def haversine_km(lat, lon, lat0, lon0, r=6371008.8):
    p, p0, dl = np.radians(lat), np.radians(lat0), np.radians(lon - lon0)
    h = np.sin((p - p0) / 2) ** 2 + np.cos(p) * np.cos(p0) * np.sin(dl / 2) ** 2
    return 2 * r * np.arcsin(np.sqrt(h)) / 1000.0


def test_a_point_far_from_the_calibrations_site_is_named_with_its_distance():
    """50 km at least (a site of radius 1 km): the first far point, its row and its
    distance in km."""
    ps = PointSet(names=("a", "b"), coords=[[50.11, 8.68, 0.0], [55.0, 8.68, 0.0]],
                  label="p.csv", rows=(3, 8))
    km = haversine_km(55.0, 8.68, 50.11, 8.68)
    assert round(km) == 544
    err = refusal(check_on_site, ps, 0, (50.11, 8.68, 1000.0))
    assert str(err) == ("p.csv, row 8: point b lies 544 km from the calibration's site (centre "
                        "50.11000, 8.68000, radius 1,000 m): latitude and longitude look "
                        "swapped, or the point is not on this site")
    assert err.row == 8


def test_a_point_twenty_radii_out_is_still_on_the_site():
    """Beyond 50 km the bound is 20 radii, inclusive: a point at exactly 20 radii (the
    radius set from the module's own distance), and one 99 km out on a site of 10 km."""
    ps = PointSet.from_array([[52.0, 8.68, 0.0]])
    d = float(distances_m([52.0], [8.68], 50.11, 8.68)[0])
    assert d > 50_000.0 and 20.0 * (d / 20.0) == d
    check_on_site(ps, 0, (50.11, 8.68, d / 20.0))
    check_on_site(PointSet.from_array([[51.0, 8.68, 0.0]]), 0, (50.11, 8.68, 10_000.0))


def test_the_area_of_use_as_the_warnings_give_it():
    assert Projection("EPSG:3994", (), None, "NZ", area=(155.0, -60.0, -169.99, -25.5)
                      ).area_text() == "longitude 155 to -169.99, latitude -60 to -25.5"
    assert Projection("local", (), None, "local").area_text() == (
        "longitude -180 to 180, latitude -90 to 90")


# ---------------------------------------------------------------------- datum_change
def test_a_site_outside_the_projections_datum_gets_no_datum_change():
    """A site (here lat and lon swapped: the Arabian Sea) outside ETRS89's area of use:
    no transformation applies, and the warning says why, without PROJ's search over every
    pivot (seconds) for the ballpark offset it would find."""
    crs = measured_crs("OGC:CRS84h")
    # the datums' names as this PROJ database spells them
    wgs84, etrs89 = crs.datum.name, pyproj.CRS("EPSG:4258").datum.name
    change = datum_change(crs, projection_of("EPSG:25832", crs, centre=(8.7, 50.1)),
                          (49.9, 8.5, 50.3, 8.8))
    assert change == DatumChange((), (
        f"the measured CRS's datum ({wgs84}) differs from the projection's ({etrs89}), but "
        "the points lie outside the area of use of ETRS89: PROJ knows no transformation "
        "there, none is applied, and the calibration absorbs the shift"))
    inside = datum_change(crs, projection_of("EPSG:25832", crs, centre=(50.1, 8.7)),
                          (8.5, 49.9, 8.8, 50.3))
    assert inside.warning.startswith(f"the measured CRS's datum ({wgs84}) differs from the "
                                     f"projection's ({etrs89}): PROJ's transformation '")
    assert inside.warning.endswith("' is used, and the calibration absorbs what is left of "
                                   "the shift")


@pytest.mark.parametrize("bounds, meets", [
    ((175.0, -40.0, 176.0, -39.0), True),      # west of the antimeridian
    ((-175.0, -40.0, -174.0, -39.0), True),    # east of it, within -171.2
    ((179.5, -40.0, -179.5, -39.0), True),     # a site across it
    ((0.0, -40.0, 1.0, -39.0), False),
    ((-171.0, -40.0, -170.0, -39.0), False),   # just east of the area
    ((175.0, -25.0, 176.0, -24.0), False),     # north of it
    ((175.0, -60.0, 176.0, -56.0), False),     # south of it
    ((175.0, -30.0, 176.0, -25.88), True),     # touching its north edge
])
def test_a_site_meets_an_area_across_the_antimeridian(bounds, meets):
    """An area of use across the antimeridian, as PROJ gives New Zealand's (NZGD2000):
    west 160.6, south -55.95, east -171.2, north -25.88."""
    area = SimpleNamespace(west=160.6, south=-55.95, east=-171.2, north=-25.88)
    assert _meets(area, bounds) is meets
    assert _meets(None, bounds) is True


# ---------------------------------------------------------------------- more refusals
def test_a_geoid_that_is_no_file_or_a_folder_is_refused_naming_the_setting(tmp_path):
    missing = str(tmp_path / "nowhere.gtx")
    err = refusal(geoid_grid, missing)
    assert str(err) == f"setting geoid is {missing!r}: no such file; {FIX}"
    assert err.hint == (("geoid", None),)
    err = refusal(geoid_grid, str(tmp_path))
    assert str(err) == (f"setting geoid is {str(tmp_path)!r}: this is a folder, not a grid "
                        f"file; {FIX}")
    assert err.hint == (("geoid", None),)


def test_a_file_proj_cannot_read_as_a_grid_names_the_setting(tmp_path):
    path = tmp_path / "notes.tif"
    path.write_text("not a grid", encoding="utf-8")
    err = refusal(geoid_grid, str(path))
    assert str(err) == f"setting geoid is {str(path)!r}: {PROJ_REFUSES}"
    assert err.hint == (("geoid", None),)


@pytest.mark.parametrize("path, grids", [
    ("/data/grids/g.gtx", "/data/grids/g.gtx"),
    ("/data/my grids/g.gtx", '"/data/my grids/g.gtx"'),
    ("/data/tab\tgrids/g.gtx", '"/data/tab\tgrids/g.gtx"'),
])
def test_a_geoid_path_with_white_space_is_quoted_in_the_step(path, grids):
    assert geoid_step(path) == f"+proj=vgridshift +grids={grids} +multiplier=-1"


def test_a_small_grid_file_and_one_ending_as_no_block_does_are_digested_whole(tmp_path):
    """Files of 0, 4 (b"XXXX") and 5 bytes: the digest hashlib gives for their bytes."""
    for data in (b"", b"XXXX", b"XXXXY"):
        path = tmp_path / f"g{len(data)}.gtx"
        path.write_bytes(data)
        assert grid_sha256(str(path)) == hashlib.sha256(data).hexdigest()


def test_grid_titled_points_are_taken_whatever_their_range():
    """Columns titled as a grid (E, N) are grid points even within degree range and off
    the site."""
    ps = PointSet(names=("a",), coords=[[50.0, 8.0, 100.0]], label="g.csv", grid_titled=True)
    assert check_grid_points(ps, off_site) is None


def test_points_titled_lat_lon_are_refused_as_the_titles_say():
    ps = PointSet(names=("a",), coords=[[500.0, 8000.0, 100.0]], label="g.csv",
                  lat_lon_titled=True)
    err = refusal(check_grid_points, ps, off_site)
    assert str(err) == (
        "g.csv: the points look like latitude and longitude (its columns are titled latitude "
        "and longitude), but the inverse of a site calibration takes grid easting, northing "
        "and elevation: give grid points (title the columns E, N, H if these are grid "
        "coordinates), or apply the calibration forward")


@pytest.mark.parametrize("coords, what, column", [
    ([90.0000001, 8.0, 1.0], "latitude 90.0000001 is outside -90..90", "x"),
    ([-90.00000004, 8.0, 1.0], "latitude -90.00000004 is outside -90..90", "x"),
    ([95.5, 8.0, 1.0], "latitude 95.5 is outside -90..90", "x"),
    ([50.0, 360.0000002, 1.0], "longitude 360.0000002 is outside -180..360", "y"),
    ([50.0, -180.0000003, 1.0], "longitude -180.0000003 is outside -180..360", "y"),
])
def test_a_value_just_beyond_its_bound_is_written_beyond_it(coords, what, column):
    """Written short (95.5), but never rounded onto the bound it lies beyond (%g writes
    90.0000001 as 90)."""
    ps = PointSet(names=("a",), coords=[coords], label="p.csv", rows=(4,))
    err = refusal(check_geographic_range, ps, 0, True)
    assert str(err) == (f"p.csv, row 4, column {column}: {what}, but the calibration takes "
                        "latitude, longitude, height (degrees, metres): these are not its "
                        "GNSS points (grid points go through the inverse)")


# ---------------------------------------------------------------------- _steps
def pipeline_of(steps):
    return "+proj=pipeline " + " ".join("+step " + s for s in steps)


@pytest.mark.parametrize("definition, want", [
    ("proj=pipeline step proj=axisswap order=2,1 step proj=utm zone=32 ellps=GRS80",
     ["+proj=axisswap +order=2,1", "+proj=utm +zone=32 +ellps=GRS80"]),
    ("+proj=pipeline +step +inv +proj=utm +zone=32 +ellps=GRS80 +step +proj=cart",
     ["+inv +proj=utm +zone=32 +ellps=GRS80", "+proj=cart"]),
    ("proj=utm zone=32 ellps=GRS80", ["+proj=utm +zone=32 +ellps=GRS80"]),
    ("+proj=noop", ["+proj=noop"]),
    ("", []),
])
def test_a_definitions_steps_in_plus_form(definition, want):
    assert _steps(definition) == want


def test_a_pipelines_global_parameters_go_into_its_steps():
    """PROJ applies a pipeline's parameters before its first step to every step that does
    not set them: the steps rebuilt move points as PROJ's own pipeline does (an ellipsoid
    other than PROJ's default GRS80, which moves the point by metres)."""
    definition = ("proj=pipeline ellps=intl step proj=cart step proj=helmert x=10 y=-4 z=2 "
                  "step inv proj=cart ellps=bessel")
    steps = _steps(definition)
    assert steps == ["+proj=cart +ellps=intl", "+proj=helmert +x=10 +y=-4 +z=2 +ellps=intl",
                     "+inv +proj=cart +ellps=bessel"]
    whole = pyproj.Transformer.from_pipeline(definition)
    rebuilt = pyproj.Transformer.from_pipeline(pipeline_of(steps))
    default = pyproj.Transformer.from_pipeline(definition.replace("ellps=intl ", ""))
    point = (8.68, 50.11, 150.0)
    np.testing.assert_allclose(rebuilt.transform(*point), whole.transform(*point), rtol=0,
                               atol=1e-9)
    assert abs(default.transform(*point)[2] - whole.transform(*point)[2]) > 1.0
