"""Sites wherever they are on the globe: across the antimeridian, on the prime meridian
with longitudes written 0..360, at the equator and near the poles. Each job is made with
PROJ from a known truth (a transverse Mercator at the site, a plane Helmert and a height
offset) and must come back with scale 1, the truth's residuals and a pipeline that
PROJ runs to the grid."""
from __future__ import annotations

import json

import numpy as np
import pyproj
import pytest
from test_bad_input_corpus import run_case

from coordfit.engine.errors import InputError
from coordfit.engine.points import PointSet
from coordfit.engine.site import fit_site
from coordfit.engine.site.crs import lon_span, site_centre

# the truth: grid = 1.0000 * Rot(0.2 deg) * tmerc(site) + (1000, 2000); H = h - 30
ANGLE = np.radians(0.2)
SHIFT = np.array([1000.0, 2000.0])
DH = -30.0


def _site(lat0, lon0, *, n=8, spread=0.006, seed=1, written=None):
    """Noise-free GNSS and grid tables of ``n`` points around (lat0, lon0);
    ``written`` turns the longitudes as the table gives them (e.g. ``0..360``)."""
    rng = np.random.default_rng(seed)
    lat = lat0 + rng.uniform(-spread, spread, n)
    lon = lon0 + rng.uniform(-spread, spread, n)
    lon_table = (lon % 360.0) if written == "0..360" else (lon + 180.0) % 360.0 - 180.0
    h = 50.0 + rng.uniform(-5, 5, n)
    # the truth's projection is centred on the points themselves (lon unwrapped)
    centre = f"+lat_0={float(np.mean(lat))!r} +lon_0={float(np.mean(lon))!r}"
    tm = pyproj.Transformer.from_pipeline(f"+proj=tmerc {centre} +k=1 +ellps=GRS80")
    e, nn = tm.transform(lon, lat)
    c, s = np.cos(ANGLE), np.sin(ANGLE)
    x = c * e - s * nn + SHIFT[0]
    y = s * e + c * nn + SHIFT[1]
    names = [f"P{k}" for k in range(n)]
    gnss = PointSet.from_array(np.column_stack([lat, lon_table, h]), names=names, label="gnss")
    grid = PointSet.from_array(np.column_stack([x, y, h + DH]), names=names, label="grid")
    return gnss, grid


PLACES = [
    ("antimeridian-south", -17.0, 179.995, None),
    ("antimeridian-equator", 0.1, 180.0, None),
    ("antimeridian-0..360", 0.1, 180.0, "0..360"),
    ("prime-meridian-0..360", 51.5, 0.0, "0..360"),
    ("prime-meridian", 51.5, 0.0, None),
    ("near-north-pole", 89.9, -170.0, None),
    ("near-south-pole-antimeridian", -89.9, 180.0, None),
]


@pytest.mark.parametrize("place, lat0, lon0, written", PLACES, ids=[p[0] for p in PLACES])
def test_a_site_anywhere_is_recovered_with_scale_one(place, lat0, lon0, written):
    gnss, grid = _site(lat0, lon0, written=written)
    r = fit_site(gnss, grid, crs="EPSG:4937", projection="local", vertical="shift")
    d = r.to_dict()
    # the same projection up to the choice of its centre: scale 1 and the truth's angle
    assert abs(d["horizontal"]["ds_ppm"]) < 0.2
    assert d["horizontal"]["rotation_deg"] == pytest.approx(0.2, abs=1e-7)
    assert d["rms"] < 1e-3
    assert d["vertical"]["dh"] == pytest.approx(DH, abs=1e-9)
    # the local projection is centred on the site, in -180..180
    lon_0 = float(d["projection"].split("+lon_0=")[1].split()[0])
    assert abs(((lon_0 - lon0) + 180.0) % 360.0 - 180.0) < 0.01
    assert -180.0 < lon_0 <= 180.0
    # PROJ runs the pipeline from the table as given to the grid
    tr = pyproj.Transformer.from_pipeline(d["proj_string"])
    x, y, z = tr.transform(*gnss.coords.T)
    assert np.abs(np.column_stack([x, y, z]) - grid.coords).max() < 1e-3


def test_a_site_across_the_antimeridian_fits_like_the_same_site_moved_off_it():
    """The same shape of site at longitude 180 and at longitude 10: the same scale and
    residuals, which a centre at the plain mean of the longitudes (about 0) breaks."""
    here = fit_site(*_site(-17.0, 180.0), crs="EPSG:4937", projection="local",
                    vertical="plane").to_dict()
    there = fit_site(*_site(-17.0, 10.0), crs="EPSG:4937", projection="local",
                     vertical="plane").to_dict()
    assert here["horizontal"]["ds_ppm"] == pytest.approx(there["horizontal"]["ds_ppm"],
                                                         abs=1e-5)
    assert here["rms"] == pytest.approx(there["rms"], abs=1e-6)
    assert here["vertical"]["origin_lon"] == pytest.approx(180.0, abs=0.01)


@pytest.mark.parametrize("lat, lon, centre", [
    ([-17.0, -17.0], [179.99, -179.99], (-17.0, 180.0)),
    ([0.0, 0.0, 0.0], [359.99, 0.01, 0.0], (0.0, 0.0)),
    ([10.0, 20.0], [-179.0, 179.0], (15.0, 180.0)),
    ([45.0, 45.0], [8.0, 8.2], (45.0, 8.1)),
])
def test_the_site_centre_is_the_mean_about_the_circular_mean(lat, lon, centre):
    got = site_centre(lat, lon)
    assert got[0] == pytest.approx(centre[0], abs=1e-12)
    assert abs(((got[1] - centre[1]) + 180.0) % 360.0 - 180.0) < 1e-9


def test_an_ordinary_site_keeps_its_plain_mean_to_the_bit():
    lat = np.array([50.101, 50.117, 50.109])
    lon = np.array([8.671, 8.693, 8.688])
    assert site_centre(lat, lon) == (float(np.mean(lat)), float(np.mean(lon)))


def test_the_area_of_a_site_across_the_antimeridian_runs_west_to_east():
    assert lon_span([179.98, -179.97, 179.99]) == pytest.approx((179.98, -179.97))
    assert lon_span([359.99, 0.02]) == pytest.approx((-0.01, 0.02))


@pytest.mark.parametrize("value, message", [
    ("-90.0000001", "latitude -90.0000001 is outside -90..90, but setting measured_crs = "
     "ETRS89 holds latitude, longitude, height (degrees, metres): it lies beyond the pole: "
     "correct this point's latitude"),
    ("90.0004", "latitude 90.0004 is outside -90..90, but setting measured_crs = ETRS89 "
     "holds latitude, longitude, height (degrees, metres): it lies beyond the pole"),
    ("-95.5", "latitude -95.5 is outside -90..90, but setting measured_crs = ETRS89 holds "
     "latitude, longitude, height (degrees, metres): these are not geographic coordinates in "
     "degrees"),
])
def test_a_latitude_beyond_the_pole_is_not_called_swapped(tmp_path, value, message):
    gnss, grid = _site(-17.0, 179.995)
    rows = ["Name,Lat,Lon,h"] + [f"{n},{float(a)!r},{float(b)!r},{float(c)!r}" for n, (a, b, c)
                                 in zip(gnss.names, gnss.coords)]
    rows[3] = ",".join([rows[3].split(",")[0], value, *rows[3].split(",")[2:]])
    grid_rows = ["Name,E,N,H"] + [f"{n},{float(a)!r},{float(b)!r},{float(c)!r}" for n, (a, b, c)
                                  in zip(grid.names, grid.coords)]
    files = {"gnss.csv": "\n".join(rows) + "\n", "grid.csv": "\n".join(grid_rows) + "\n"}
    code, _, err = run_case(tmp_path, files, ["fit", "{d}/gnss.csv", "{d}/grid.csv",
                                              "--model", "site", "--measured-crs", "EPSG:4937"])
    assert code == 2
    assert "gnss.csv, row 4, column x: " + message in err
    assert "swapped" not in err


def test_a_longitude_beyond_360_is_refused():
    gnss, grid = _site(10.0, 20.0)
    coords = gnss.coords.copy()
    coords[2, 1] = 361.5
    bad = PointSet.from_array(coords, names=gnss.names, label="gnss")
    with pytest.raises(InputError, match="longitude 361.5 is outside -180..360"):
        fit_site(bad, grid, crs="EPSG:4937")


def test_the_cli_fits_a_site_across_the_antimeridian_from_files(tmp_path):
    gnss, grid = _site(-17.0, 179.995, written="0..360")

    def table(ps, header):
        return header + "\n" + "".join(f"{n},{float(a)!r},{float(b)!r},{float(c)!r}\n"
                                       for n, (a, b, c) in zip(ps.names, ps.coords))

    files = {"gnss.csv": table(gnss, "Name,Lat,Lon,h"), "grid.csv": table(grid, "Name,E,N,H")}
    code, out, err = run_case(tmp_path, files, ["fit", "{d}/gnss.csv", "{d}/grid.csv",
                                                "--model", "site", "--measured-crs",
                                                "EPSG:4937", "--json"])
    assert code == 0, err
    d = json.loads(out)
    assert abs(d["horizontal"]["ds_ppm"]) < 0.2 and d["rms"] < 1e-3
