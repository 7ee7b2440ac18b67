"""The centre of a site (coordfit.engine.site.crs.site_centre) against a weighted circular
mean of the test's own, where the hat blocks' coefficients lie in the stacked matrix
(coordfit.engine.stats), a writer's temporary checked without a signal
(coordfit.excel_addin.files.safe_write), and an edited site parameter file's views
(coordfit.engine.site.views)."""
import copy
import json
import subprocess
import sys
from decimal import Decimal

import numpy as np
import pyproj
import pytest

from coordfit.engine import stats
from coordfit.engine.errors import InputError
from coordfit.engine.points import PointSet
from coordfit.engine.site import fit_site
from coordfit.engine.site.crs import site_centre
from coordfit.engine.site.views import check_views
from coordfit.excel_addin.files.safe_write import TEMP_SUFFIX, remove_stale_temporaries


def own_centre(lat, lon, w):
    """Weighted mean latitude; longitudes unwrapped to within half a turn of their
    weighted circular mean (the argument of sum w e^(i lon)), then their weighted mean,
    brought into -180..180."""
    lat, lon, w = (np.array(x, dtype=np.float64) for x in (lat, lon, w))
    ref = np.degrees(np.angle(np.sum(w * np.exp(1j * np.radians(lon)))))
    unwrapped = lon - 360.0 * np.round((lon - ref) / 360.0)
    lon0 = float(np.sum(w * unwrapped) / np.sum(w))
    return float(np.sum(w * lat) / np.sum(w)), (lon0 + 180.0) % 360.0 - 180.0


# ---------------------------------------------------------------------- site_centre
def test_a_weighted_centre_unwraps_about_the_weighted_circular_mean():
    """Longitudes 0, 90, -130 weighted 1, 1, 6: their weighted circular mean is near
    -128, so 90 is taken as -270 and the centre is (0 - 270 - 6 * 130) / 8 = -131.25;
    unweighted (or with either sum unweighted) another longitude would move."""
    lat, lon, w = [49.0, 51.0, 50.0], [0.0, 90.0, -130.0], [1.0, 1.0, 6.0]
    want = own_centre(lat, lon, w)
    assert want == pytest.approx((50.0, -131.25), abs=1e-12)
    assert site_centre(lat, lon, w) == pytest.approx(want, abs=1e-12)


def test_an_unweighted_centre_at_ninety_east_is_the_plain_mean():
    """A site across longitude 90: no longitude lies half a turn from the circular mean
    (about 90.2), so the centre is the plain mean of the latitudes and longitudes."""
    lat, lon = [30.0, 30.2, 30.4], [89.0, 90.0, 91.5]
    assert site_centre(lat, lon) == pytest.approx((30.2, 90.5 / 3 + 60.0), abs=1e-12)


def test_single_precision_coordinates_are_averaged_in_double_precision():
    """float32 latitudes and longitudes are widened to float64 before averaging: the
    centre is the float64 mean of their values, not a float32 mean (which is off by
    some 1e-6 degrees)."""
    lat = np.array([50.1, 50.2, 50.35], dtype=np.float32)
    lon = np.array([8.1, 8.25, 8.3], dtype=np.float32)
    want_lat = float(np.mean(lat.astype(np.float64)))
    want_lon = float(np.mean(lon.astype(np.float64)))
    assert abs(float(np.mean(lat)) - want_lat) > 1e-7  # the float32 mean is another number
    assert abs(float(np.mean(lon)) - want_lon) > 1e-7
    got_lat, got_lon = site_centre(lat, lon)
    assert got_lat == pytest.approx(want_lat, abs=1e-12)
    assert got_lon == pytest.approx(want_lon, abs=1e-12)


def test_weights_given_as_decimals_are_taken_as_numbers():
    """Weights of any real type (decimal.Decimal here) weigh as their floats do."""
    lat, lon = [50.0, 50.4], [8.0, 8.4]
    got = site_centre(lat, lon, [Decimal("1"), Decimal("3")])
    assert got == pytest.approx((50.3, 8.3), abs=1e-12)


# ---------------------------------------------------------------------- stats
UPPER = {1: [(0, 0)], 2: [(0, 0), (0, 1), (1, 1)],
         3: [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)]}
PAIRS = [(0, 0), (0, 1), (0, 2), (0, 3), (1, 1), (1, 2), (1, 3), (2, 2), (2, 3), (3, 3)]


@pytest.mark.parametrize("dims", [1, 2, 3])
def test_the_coefficient_index_points_into_the_blocks_of_the_stacked_matrix(dims):
    """For upper entry (i, j) and pair (f, g): the flat position of K_fg[i, j] and of
    K_gf[i, j] in the (4 d) x (4 d) matrix (its d x d block (f, g), read off a matrix of
    positions by slicing), and whether f != g; each (entries, pairs)."""
    size = 4 * dims
    where = np.arange(size * size).reshape(size, size)

    def block(f, g):
        return where[f * dims:(f + 1) * dims, g * dims:(g + 1) * dims]

    same = np.array([[block(f, g)[i, j] for f, g in PAIRS] for i, j in UPPER[dims]])
    swapped = np.array([[block(g, f)[i, j] for f, g in PAIRS] for i, j in UPPER[dims]])
    apart = np.array([[f != g for f, g in PAIRS] for _ in UPPER[dims]])
    got = stats._coefficient_index(dims)
    assert len(got) == 3
    for part, want in zip(got, (same, swapped, apart)):
        assert np.shape(part) == want.shape
        np.testing.assert_array_equal(part, want)


# ---------------------------------------------------------------------- safe_write
@pytest.mark.skipif(sys.platform == "win32", reason="process ids are probed on POSIX only")
def test_checking_a_writer_that_handles_hangups_sends_it_nothing(tmp_path):
    """A live writer whose temporary is looked at is only probed (signal 0): one that
    would exit on SIGHUP (or another signal it handles) keeps running and its temporary
    stays. The writer sets its own handlers, so the check holds where hangups are ignored
    (a run started with nohup, whose children inherit that)."""
    code = ("import signal, sys, time\n"
            "for s in (signal.SIGHUP, signal.SIGINT, signal.SIGTERM, signal.SIGUSR1):\n"
            "    signal.signal(s, lambda *a: sys.exit(7))\n"
            "print('ready', flush=True)\n"
            "time.sleep(60)\n")
    child = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout.readline() == "ready\n"
        live = tmp_path / f".r.txt.{child.pid}.abcd{TEMP_SUFFIX}"
        live.write_bytes(b"x")
        assert remove_stale_temporaries(tmp_path / "r.txt") == []
        with pytest.raises(subprocess.TimeoutExpired):
            child.wait(timeout=2.0)  # a signalled writer exits at once (code 7)
        assert live.exists()
    finally:
        child.kill()
        child.wait()
        child.stdout.close()
    assert remove_stale_temporaries(tmp_path / "r.txt") == [live]  # its writer is gone
    assert not live.exists()


# ---------------------------------------------------------------------- views of a site file
@pytest.fixture(scope="module")
def locked():
    return locked_rotation_file()


def locked_rotation_file():
    """A site calibration fitted with its rotation locked (rotation_deg 0), over GNSS
    points whose grid PROJ made (UTM 32 and a plane Helmert without rotation)."""
    rng = np.random.default_rng(11)
    truth = pyproj.Transformer.from_pipeline(
        "+proj=pipeline +step +proj=axisswap +order=2,1 +step +proj=unitconvert +xy_in=deg "
        "+xy_out=rad +step +proj=utm +zone=32 +ellps=GRS80 +step +proj=helmert "
        "+x=-412345.678 +y=-5498765.432 +s=1.000023 +theta=0")
    lat = 50.11 + rng.uniform(-0.009, 0.009, 8)
    lon = 8.68 + rng.uniform(-0.014, 0.014, 8)
    h = 150.0 + rng.uniform(-25.0, 25.0, 8)
    grid = np.column_stack(truth.transform(lat, lon, h)) + rng.normal(0.0, 0.003, (8, 3))
    names = [f"P{k}" for k in range(8)]
    gnss = PointSet.from_array(np.column_stack([lat, lon, h]), names=names, label="gnss")
    result = fit_site(gnss, PointSet.from_array(grid, names=names, label="grid"),
                      crs="EPSG:4937", projection="EPSG:25832", locked=("rz",))
    return json.loads(json.dumps(result.to_dict()))


def test_a_zero_rotation_written_as_text_is_refused_as_an_edited_file(locked):
    """As any rotation written as text: the pipeline disagrees with the blocks."""
    data = copy.deepcopy(locked)
    assert data["horizontal"]["rotation_deg"] == 0.0
    check_views(data, data["proj_string"])  # as fitted, taken
    data["horizontal"]["rotation_deg"] = "0"
    with pytest.raises(InputError) as info:
        check_views(data, data["proj_string"])
    assert str(info.value) == ("the parameter file's proj_string disagrees with its "
                               "horizontal / vertical blocks: use the parameters a coordfit "
                               "fit wrote, unedited")


@pytest.mark.parametrize("key, text", [("helmert2d", "edited"), ("parameters", "tx"),
                                       ("parameters", "edited")])
def test_a_block_written_as_text_is_a_block_the_file_lacks(locked, key, text):
    """The parameters and helmert2d blocks are objects: text in their place is refused as
    a list there is."""
    data = copy.deepcopy(locked)
    data[key] = text
    with pytest.raises(InputError) as info:
        check_views(data, data["proj_string"])
    assert str(info.value) == (f"the parameter file lacks its {key}: use the parameters a "
                               "coordfit fit wrote, unedited")


# ---------------------------------------------------------------------- more refusals
def test_gnss_points_titled_as_a_grid_are_refused_naming_the_table():
    from coordfit.engine.site.crs import check_geographic_points

    why = ("the points' columns are titled as grid easting and northing, but a site "
           "calibration transforms latitude, longitude and height to the grid: give the GNSS "
           "points, or apply the inverse for grid points")
    ps = PointSet(names=("a",), coords=[[1000.0, 2000.0, 5.0]], label="g.csv", grid_titled=True)
    with pytest.raises(InputError) as info:
        check_geographic_points(ps)
    assert str(info.value) == f"g.csv: {why}" and info.value.source == "g.csv"
    unlabelled = PointSet(names=("a",), coords=[[1000.0, 2000.0, 5.0]], grid_titled=True)
    with pytest.raises(InputError) as info:
        check_geographic_points(unlabelled)
    assert str(info.value) == why and info.value.source is None
    assert check_geographic_points(PointSet(names=("a",), coords=[[50.0, 8.0, 5.0]])) is None


def test_an_edited_parameter_table_is_refused_in_the_tables_words(locked):
    """A CF_FIT range (``table``) whose tx row disagrees with its proj_string."""
    data = copy.deepcopy(locked)
    data["horizontal"]["tx"] += 1.0
    with pytest.raises(InputError) as info:
        check_views(data, data["proj_string"], table="Params!A1:C20")
    assert str(info.value) == (
        "Params!A1:C20: the parameter table's proj_string disagrees with its tx, ty, scale, "
        "angle_deg, dh and slope rows: use the table a coordfit fit returned, unedited")
    assert info.value.source == "Params!A1:C20"


@pytest.mark.parametrize("units", [{"measured": "m", "reference": "m", "results": "m"},
                                   {"measured": "deg", "reference": "km", "results": "m"},
                                   "deg"])
def test_a_parameter_file_with_other_units_is_refused(locked, units):
    data = copy.deepcopy(locked)
    data["units"] = units
    with pytest.raises(InputError) as info:
        check_views(data, data["proj_string"])
    assert str(info.value) == (
        f"the parameter file's units ({units!r}) are not a site calibration's: latitude and "
        "longitude in degrees, heights in metres, the grid in its own unit; use the "
        "parameters a coordfit fit wrote, unedited")


def test_a_frames_settings_are_kept_and_named_in_its_refusals():
    from coordfit.engine.site.frames import frame_of

    frame = frame_of("EPSG:4937", "EPSG:4936")
    assert (frame.measured_crs, frame.reference_crs) == ("EPSG:4937", "EPSG:4936")
    with pytest.raises(InputError) as info:
        frame_of("", "EPSG:999999")
    assert str(info.value) == (
        "setting reference_crs is 'EPSG:999999': PROJ does not know this CRS; give a "
        "geographic CRS (latitude, longitude, ellipsoidal height: EPSG:4937, EPSG:4979) or a "
        "geocentric one (EPSG:4936, EPSG:4978)")
    assert info.value.hint == (("reference_crs", "EPSG:4937"),)
