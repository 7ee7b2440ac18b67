"""Trimble .ggf geoid grids: a grid written here from the layout (its own writer) is read
back, interpolated biquadratically (exact for a quadratic surface), agrees with the same
grid written as GTX and read by PROJ at the nodes (and between them for a bilinear
surface), serves a .dc file's geoid model, and a damaged file is refused."""
import struct

import numpy as np
import pyproj
import pytest
from test_bad_input_corpus import run_case
from test_trimble_dc import GEOID_FILE, METRE_POINTS, reference, run

from coordfit.engine.errors import InputError
from coordfit.engine.site.ggf import read_ggf

LAT0, LON0, STEP, ROWS, COLS = 50.0, 8.5, 0.05, 7, 9  # covers the test points


def quadratic(lat, lon):
    """A surface the biquadratic interpolation reproduces exactly (and bilinear not)."""
    return 47.5 + 0.8 * (lat - 50) + 0.3 * (lon - 8.5) - 2.0 * (lat - 50.1) ** 2 \
        + 1.5 * (lon - 8.7) ** 2 + 0.7 * (lat - 50) * (lon - 8.5)


def bilinear(lat, lon):
    return 47.5 + 0.8 * (lat - 50) + 0.3 * (lon - 8.5) + 0.4 * (lat - 50) * (lon - 8.5)


def nodes(surface):
    """(lats from the north, lons from the west, values) of the grid's nodes."""
    lats = LAT0 + STEP * np.arange(ROWS)[::-1]
    lons = LON0 + STEP * np.arange(COLS)
    return lats, lons, surface(lats[:, None], lons[None, :])


def ggf_bytes(surface, *, null=-88.8888, holes=(), magic=b"TNL GRID FILE", dlat=STEP,
              rows=ROWS, cut=0):
    lats, lons, values = nodes(surface)
    values = values.astype("<f4")
    for r, c in holes:
        values[r, c] = null
    head = bytearray(0x92)
    struct.pack_into("<h", head, 0, 1)
    head[2:2 + len(magic)] = magic
    head[0x10:0x10 + 9] = b"TEST GRID"
    struct.pack_into("<6d", head, 0x30, LAT0, LAT0 + STEP * (ROWS - 1), LON0,
                     LON0 + STEP * (COLS - 1), dlat, STEP)
    struct.pack_into("<2i", head, 0x60, rows, COLS)
    struct.pack_into("<d", head, 0x78, null)
    data = bytes(head) + values.tobytes()
    return data[:len(data) - cut]


def gtx_bytes(surface):
    lats, lons, values = nodes(surface)
    head = struct.pack(">4d2i", LAT0, LON0, STEP, STEP, ROWS, COLS)
    return head + values[::-1].astype(">f4").tobytes()  # GTX rows from the south


@pytest.fixture
def grids(tmp_path):
    def write(surface):
        (tmp_path / "g.ggf").write_bytes(ggf_bytes(surface))
        (tmp_path / "g.gtx").write_bytes(gtx_bytes(surface))
        return read_ggf(tmp_path / "g.ggf"), pyproj.Transformer.from_pipeline(
            "+proj=pipeline +step +proj=unitconvert +xy_in=deg +xy_out=rad "
            f"+step +proj=vgridshift +grids={tmp_path / 'g.gtx'} +multiplier=1")
    return write


def test_the_nodes_read_as_written_and_as_proj_reads_the_gtx(grids):
    ggf, gtx = grids(quadratic)
    lats, lons, values = nodes(quadratic)
    assert (ggf.name, ggf.values.shape) == ("TEST GRID", (ROWS, COLS))
    lat, lon = np.meshgrid(lats, lons, indexing="ij")
    got = ggf.undulation(lat.ravel(), lon.ravel())
    np.testing.assert_allclose(got, values.astype(np.float32).ravel(), rtol=0, atol=1e-12)
    proj = gtx.transform(lon.ravel(), lat.ravel(), np.zeros(lat.size))[2]
    np.testing.assert_allclose(got, proj, rtol=0, atol=1e-6)


def test_between_the_nodes_biquadratic(grids):
    """A quadratic surface between the nodes (and at the edges) to float32's precision;
    PROJ's bilinear GTX misses it there by the curvature, and agrees on a bilinear
    surface."""
    rng = np.random.default_rng(4)
    lat = LAT0 + rng.uniform(0, STEP * (ROWS - 1), 200)
    lon = LON0 + rng.uniform(0, STEP * (COLS - 1), 200)
    ggf, gtx = grids(quadratic)
    np.testing.assert_allclose(ggf.undulation(lat, lon), quadratic(lat, lon), rtol=0, atol=2e-5)
    assert np.abs(gtx.transform(lon, lat, np.zeros(200))[2] - quadratic(lat, lon)).max() > 1e-4
    ggf, gtx = grids(bilinear)
    np.testing.assert_allclose(ggf.undulation(lat, lon), gtx.transform(lon, lat,
                                                                       np.zeros(200))[2],
                               rtol=0, atol=2e-5)


def test_a_dc_file_with_a_ggf_geoid_applies_h_minus_n_and_goes_back(tmp_path):
    (tmp_path / "geoid.ggf").write_bytes(ggf_bytes(quadratic))
    _, got = run(tmp_path, GEOID_FILE, METRE_POINTS, "--geoid", str(tmp_path / "geoid.ggf"))
    np.testing.assert_allclose(got, reference(GEOID_FILE, METRE_POINTS, geoid=quadratic),
                               rtol=0, atol=2e-5)
    rows = [(name, *xyz) for (name, *_), xyz in zip(METRE_POINTS, got.tolist())]
    _, back = run(tmp_path, GEOID_FILE, rows, "--inverse", "--geoid",
                  str(tmp_path / "geoid.ggf"), titles="Name,E,N,Elev")
    given = np.array([p[1:] for p in METRE_POINTS])
    np.testing.assert_allclose(back[:, :2], given[:, :2], rtol=0, atol=1e-9)
    np.testing.assert_allclose(back[:, 2], given[:, 2], rtol=0, atol=1e-4)


APPLY = ["apply", "{d}/p.csv", "--params", "{d}/site.dc", "--geoid", "{d}/g.ggf"]
POINTS = "Name,Lat,Lon,h\nA,50.118,8.674,156.41\n"


@pytest.mark.parametrize("grid, points, message", [
    (ggf_bytes(quadratic, magic=b"NOT A GRID"), POINTS,
     "g.ggf: not a Trimble geoid grid (.ggf): its header does not read 'TNL GRID FILE'; give "
     "a .ggf, GTX or GeoTIFF grid"),
    (ggf_bytes(quadratic, dlat=0.0), POINTS,
     "g.ggf: the geoid grid's header is damaged: its spacing is 0.0 by 0.05 degrees; give the "
     ".ggf file as its publisher distributes it"),
    (ggf_bytes(quadratic, rows=2), POINTS,
     "g.ggf: the geoid grid's header is damaged: it has 2 rows and 9 columns (at least 3 of "
     "each); give the .ggf file as its publisher distributes it"),
    (ggf_bytes(quadratic, dlat=0.04), POINTS,
     "g.ggf: the geoid grid's header is damaged: its latitudes 50.0 to 50.3 are not 7 nodes "
     "0.04 apart; give the .ggf file as its publisher distributes it"),
    (ggf_bytes(quadratic, cut=8), POINTS,
     "g.ggf: the geoid grid holds 390 bytes, but its header's 7 rows and 9 columns need 398: "
     "the file is damaged or cut short; give it whole"),
    (ggf_bytes(quadratic), "Name,Lat,Lon,h\nA,50.118,8.674,156.41\nB,50.5,8.674,150\n",
     "g.ggf: point 2 (latitude 50.500000, longitude 8.674000) lies outside the geoid grid "
     "(latitude 50 to 50.3, longitude 8.5 to 8.9): give the grid that covers the site"),
    (ggf_bytes(quadratic, holes=[(3, 3)]), POINTS,
     "g.ggf: point 1 (latitude 50.118000, longitude 8.674000) lies next to nodes the geoid "
     "grid has no value for: give the grid that covers the site"),
    (b"TNL", POINTS,
     "g.ggf: not a Trimble geoid grid (.ggf): its header does not read 'TNL GRID FILE'; give "
     "a .ggf, GTX or GeoTIFF grid"),
], ids=["magic", "spacing", "rows", "extent", "cut-short", "outside", "null-nodes", "tiny"])
def test_a_damaged_ggf_or_a_point_outside_it_is_refused(tmp_path, grid, points, message):
    code, out, err = run_case(tmp_path, {"site.dc": GEOID_FILE, "p.csv": points, "g.ggf": grid},
                              APPLY)
    assert (code, err) == (2, "coordfit: error: " + message + "\n")


def test_an_unreadable_ggf_is_refused(tmp_path):
    (tmp_path / "g.ggf").mkdir()
    with pytest.raises(InputError) as caught:
        read_ggf(tmp_path / "g.ggf")
    assert str(caught.value) == "g.ggf: cannot read the geoid grid: Is a directory"
