"""A site calibration written as a Trimble .dc/.cal file (``coordfit export``): the
independent reader of ``trimble_reference`` (its own parser and geodesy, pyproj for the
projection) reproduces coordfit's own grid points from the written file, at every control
point and over a 5 km grid about the site, to 0.1 mm; the file goes back through
``coordfit apply``; what the format cannot hold is refused."""
import json

import numpy as np
import pytest
from click.testing import CliRunner
from test_site_calibration import write_gtx
from trimble_reference import grid, parse

from coordfit.engine.errors import InputError
from coordfit.engine.pointfile import read_points
from coordfit.engine.points import PointSet
from coordfit.engine.site import fit_site, trimble_export
from coordfit.engine.site.pipeline import StoredPipeline
from coordfit.engine.site.trimble_export import calibration_text
from coordfit.excel_addin.frontends.cli import main

from helpers import EXAMPLES

GNSS, GRID = EXAMPLES / "site_gnss.csv", EXAMPLES / "site_grid.csv"


def site_json(projection="EPSG:25832", vertical="plane", **options):
    result = fit_site(read_points(GNSS), read_points(GRID), crs="EPSG:4937",
                      projection=projection, vertical=vertical, **options)
    return json.loads(json.dumps(result.to_dict()))  # as the file holds it


def five_km_grid(data, h=120.0, count=11):
    """Latitude, longitude, height of an 11 x 11 grid 5 km wide about the site's centre."""
    lat0, lon0 = data["calibration_area"]["lat"], data["calibration_area"]["lon"]
    steps = np.linspace(-2500.0, 2500.0, count) / 111_200.0
    dlat, dlon = np.meshgrid(steps, steps / np.cos(np.radians(lat0)))
    return np.column_stack([lat0 + dlat.ravel(), lon0 + dlon.ravel(),
                            np.full(dlat.size, h)])


def control_points(data):
    return np.array([[p["lat"], p["lon"], p["h"]] for p in data["calibration_points"]])


def coordfit_grid(data, lat_lon_h):
    return StoredPipeline.from_dict(data).apply(lat_lon_h)


def independent_grid(text, lat_lon_h, geoid=None):
    dc = parse(text)
    return np.array([grid(dc, *p, geoid=geoid) for p in lat_lon_h])


@pytest.mark.parametrize("projection", ["EPSG:25832", "local"])
@pytest.mark.parametrize("vertical", ["plane", "shift"])
def test_an_independent_reader_of_the_written_file_gives_coordfits_grid(projection, vertical):
    data = site_json(projection, vertical)
    text = calibration_text(data)
    for points in (control_points(data), five_km_grid(data)):
        np.testing.assert_allclose(independent_grid(text, points),
                                   coordfit_grid(data, points), rtol=0, atol=1e-4)


def test_with_a_geoid_the_file_names_it_and_its_elevations_are_h_minus_n(tmp_path,
                                                                         proj_search):
    geoid = write_gtx(tmp_path / "geoid.gtx", lat0=50.0, lon0=8.5, rows=8, cols=8)
    proj_search(tmp_path)
    data = site_json(geoid=geoid)
    text = calibration_text(data)
    record = next(line for line in text.splitlines() if line.startswith("81"))
    assert record[4] == "2" and record[4 + 81:] == "geoid.gtx"

    def undulation(lat, lon):  # write_gtx's linear geoid
        return 47.5 + 0.8 * (lat - 50.0) + 0.3 * (lon - 8.5)

    points = control_points(data)
    np.testing.assert_allclose(independent_grid(text, points, undulation),
                               coordfit_grid(data, points), rtol=0, atol=1e-4)


def test_the_records_hold_the_calibration():
    data = site_json()
    dc = parse(calibration_text(data))
    kind, lat0, lon0, _, fn, fe, _, k = dc["projection"]
    assert (kind, lat0, lon0, fn, fe, k) == ("3", 0.0, 9.0, 0.0, 500000.0, 0.9996)  # UTM 32
    assert dc["ellipsoid"] == [6378137.0, 298.257222101]  # GRS 80
    assert dc["datum"] == ("3", 6378137.0, 298.257222101, 0, 0, 0, 0, 0, 0, 0)
    *_, rotation, scale = dc["horizontal"]
    h = data["horizontal"]
    assert rotation == pytest.approx(-h["rotation_deg"], abs=1e-13)  # clockwise
    assert scale == pytest.approx(h["scale"], abs=1e-14)
    names = [p["name"] for p in data["calibration_points"]]
    assert list(dc["points"]) == names == [f"GCP{k}" for k in range(1, 9)]
    first = data["calibration_points"][0]
    assert dc["points"]["GCP1"] == {"66": [first["lat"], first["lon"], first["h"]],
                                    "69": [first["n"], first["e"], first["elevation"]]}
    assert all(line.endswith("Y") for line in calibration_text(data).splitlines()
               if line.startswith("69"))


def test_the_check_points_are_written_with_use_n(tmp_path):
    from coordfit.engine.site.trimble import read_dc

    measured, reference = read_points(GNSS), read_points(GRID)
    used = [k for k, name in enumerate(measured.names) if name != "GCP8"]
    result = fit_site(measured.subset(used), reference, crs="EPSG:4937",
                      projection="EPSG:25832", every=(measured, reference))
    points = {p.name: p for p in read_dc(calibration_text(result.to_dict())).points}
    assert points["GCP8"].use == "N" and points["GCP1"].use == "Y"
    assert points["GCP8"].grid == tuple(reference.coords[7][[1, 0, 2]])


def test_written_read_and_applied_forward_and_back(tmp_path):
    data = site_json()
    (tmp_path / "site.json").write_text(json.dumps(data))
    runner = CliRunner()
    res = runner.invoke(main, ["export", str(tmp_path / "site.json"), "--out",
                               str(tmp_path / "site.cal")])
    assert res.exit_code == 0 and res.stdout == f"wrote {tmp_path / 'site.cal'}\n", res.output

    def apply(params, points, *extra):
        out = runner.invoke(main, ["apply", str(points), "--params", str(params), "--json",
                                   *extra])
        assert out.exit_code == 0, out.output
        return np.array([[r["x"], r["y"], r["z"]] for r in json.loads(out.stdout)["applied"]])

    by_file = apply(tmp_path / "site.cal", GNSS)
    np.testing.assert_allclose(by_file, apply(tmp_path / "site.json", GNSS), rtol=0, atol=1e-4)
    names = [p["name"] for p in data["calibration_points"]]
    (tmp_path / "g.csv").write_text("Name,E,N,Elev\n" + "".join(
        f"{n},{e!r},{nn!r},{z!r}\n" for n, (e, nn, z) in zip(names, by_file.tolist())))
    back = apply(tmp_path / "site.cal", tmp_path / "g.csv", "--inverse")
    given = control_points(data)
    np.testing.assert_allclose(back[:, :2], given[:, :2], rtol=0, atol=1e-9)
    np.testing.assert_allclose(back[:, 2], given[:, 2], rtol=0, atol=1e-4)


def test_a_projection_outside_the_transverse_mercator_family_is_refused():
    data = site_json("EPSG:3035")
    with pytest.raises(InputError) as caught:
        calibration_text(data, "site.json")
    assert str(caught.value) == (
        "site.json: the calibration's projection is a Lambert Azimuthal Equal Area, which a "
        ".dc/.cal file written by coordfit cannot hold: it writes the transverse Mercator and "
        "the double stereographic; fit the calibration with such a projection (an EPSG "
        "projected CRS of that method, or local)")


def test_a_plane_that_misses_coordfits_elevations_is_refused(monkeypatch):
    """The written plane meets coordfit's elevations on this site to a few micrometres:
    with a tolerance below that, the same calibration is refused, saying by how much."""
    data = site_json()
    text = calibration_text(data)
    points = five_km_grid(data)
    worst = np.abs(independent_grid(text, points) - coordfit_grid(data, points))[:, 2].max()
    assert 1e-8 < worst < 1e-5
    monkeypatch.setattr(trimble_export, "PLANE_TOLERANCE", 1e-9)
    with pytest.raises(InputError, match=r"no inclined plane on the grid gives the calibration's "
                       r"elevations to 0\.1 mm over the site \(it misses them by up to 0\.00"):
        calibration_text(data)


def test_only_a_site_calibration_is_written():
    with pytest.raises(InputError) as caught:
        calibration_text({"model": "similarity"}, "p.json")
    assert str(caught.value) == ("p.json: a Trimble coordinate-system file holds a site "
                                 "calibration, but this parameter file is of model "
                                 "'similarity': fit the job with model site")


def test_the_json_holds_the_calibration_points_as_given():
    """calibration_points: each fitted point's latitude, longitude, height and grid point
    as the tables give them, in a longitude-first CRS too."""
    gnss, grid_points = read_points(GNSS), read_points(GRID)
    for crs, order in (("EPSG:4937", [0, 1, 2]), ("OGC:CRS84h", [1, 0, 2])):
        measured = PointSet.from_array(gnss.coords[:, order], names=gnss.names)  # untitled
        data = fit_site(measured, grid_points, crs=crs, projection="local").to_dict()
        rows = data["calibration_points"]
        assert [r["name"] for r in rows] == list(gnss.names)
        np.testing.assert_array_equal([[r["lat"], r["lon"], r["h"]] for r in rows], gnss.coords)
        np.testing.assert_array_equal([[r["e"], r["n"], r["elevation"]] for r in rows],
                                      grid_points.coords)
        assert {r["use"] for r in rows} == {"Y"}


def test_a_field_calibration_file_refits_as_the_same_job_as_two_point_files(tmp_path):
    """``coordfit fit FILE.dc``: the file's calibration points are the two tables; a point
    the file marks N is a check point, as a Use column of N makes it."""
    data = site_json()
    text = calibration_text(data).replace("Y\n", "N\n", 1)  # GCP1 kept out of the fit
    (tmp_path / "site.dc").write_text(text, encoding="latin-1")
    options = ["--model", "site", "--measured-crs", "EPSG:4937", "--projection", "EPSG:25832",
               "--json"]
    runner = CliRunner()
    by_file = runner.invoke(main, ["fit", str(tmp_path / "site.dc"), *options])
    assert by_file.exit_code == 0, by_file.output
    gnss = GNSS.read_text().splitlines()
    grid_rows = GRID.read_text().splitlines()
    (tmp_path / "g.csv").write_text("\n".join([gnss[0] + ",Use", gnss[1] + ",N",
                                               *[r + ",Y" for r in gnss[2:]]]) + "\n")
    (tmp_path / "r.csv").write_text("\n".join(grid_rows) + "\n")
    by_tables = runner.invoke(main, ["fit", str(tmp_path / "g.csv"), str(tmp_path / "r.csv"),
                                     *options])
    assert by_tables.exit_code == 0, by_tables.output
    a, b = json.loads(by_file.stdout), json.loads(by_tables.stdout)
    assert a["n_common"] == b["n_common"] == 7
    assert [r["source"] for r in a["check_points"]] == ["GCP1"]
    for key in ("parameters", "std"):
        assert a[key] == pytest.approx(b[key], rel=1e-12, abs=1e-12)
    assert a["proj_string"] == b["proj_string"]


def test_the_report_writes_the_same_file_as_export(tmp_path):
    runner = CliRunner()
    options = ["--model", "site", "--measured-crs", "EPSG:4937", "--projection", "EPSG:25832"]
    fitted = runner.invoke(main, ["fit", str(GNSS), str(GRID), *options, "--json"])
    assert fitted.exit_code == 0, fitted.output
    (tmp_path / "site.json").write_text(fitted.stdout)
    exported = runner.invoke(main, ["export", str(tmp_path / "site.json"), "--out",
                                    str(tmp_path / "a.dc")])
    assert exported.exit_code == 0, exported.output
    report = runner.invoke(main, ["report", str(GNSS), str(GRID), *options, "-o",
                                  str(tmp_path / "r.xlsx"), "--calibration-out",
                                  str(tmp_path / "b.dc")])
    assert report.exit_code == 0, report.output
    assert report.stdout.endswith(f"wrote {tmp_path / 'r.xlsx'} and {tmp_path / 'b.dc'}\n")
    assert (tmp_path / "a.dc").read_bytes() == (tmp_path / "b.dc").read_bytes()
    refused = runner.invoke(main, ["report", str(GNSS), str(GRID), *options, "-o",
                                   str(tmp_path / "r2.xlsx"), "--calibration-out",
                                   str(tmp_path / "b.txt")])
    assert refused.exit_code == 2 and not (tmp_path / "r2.xlsx").exists()
    assert ("--calibration-out " + str(tmp_path / "b.txt") + ": coordfit exports a site "
            "calibration as a Trimble .dc or .cal file; name the file so") in refused.stderr


def test_a_horizontal_scale_held_at_one_goes_into_the_json_the_pipeline_and_the_file():
    """Trimble's "Fix H. scale to 1.0": fixed_scale = 1 gives dof 2n - 3 (8 points: 13),
    scale 1 in the horizontal block, +s=1 in the plane Helmert step and k = 1 in record 50,
    and the file still gives coordfit's grid."""
    data = site_json(fixed_scale=1.0)
    h = data["horizontal"]
    assert (h["scale"], h["dof"], data["dof"]) == (1.0, 13, 13)
    helmert = data["proj_string"].rsplit("+step ", 1)[1]
    assert helmert.startswith("+proj=helmert") and " +s=1.0 " in helmert + " "
    text = calibration_text(data)
    assert parse(text)["horizontal"][5] == 1.0
    points = five_km_grid(data)
    np.testing.assert_allclose(independent_grid(text, points), coordfit_grid(data, points),
                               rtol=0, atol=1e-4)


def test_a_report_of_a_calibration_file_alone_is_the_report_of_its_two_tables(tmp_path):
    from openpyxl import load_workbook

    (tmp_path / "site.dc").write_text(calibration_text(site_json()), encoding="latin-1")
    options = ["--model", "site", "--measured-crs", "EPSG:4937", "--projection", "EPSG:25832"]
    runner = CliRunner()
    for args, name in (([str(tmp_path / "site.dc")], "a.xlsx"), ([str(GNSS), str(GRID)],
                                                                  "b.xlsx")):
        res = runner.invoke(main, ["report", *args, *options, "-o", str(tmp_path / name)])
        assert res.exit_code == 0, res.output

    def summary(name):
        rows = load_workbook(tmp_path / name)["Summary"].iter_rows(values_only=True)
        return {r[0]: r[1:4] for r in rows if r and isinstance(r[0], str)
                and isinstance(r[1], float)}
    a, b = summary("a.xlsx"), summary("b.xlsx")
    assert {"Translation E", "Offset dh", "sigma0 (vertical)"} <= a.keys() and a == b


def test_a_batch_takes_a_calibration_file_as_one_job(tmp_path):
    import csv

    data = site_json()
    (tmp_path / "site.cal").write_text(calibration_text(data), encoding="latin-1")
    res = CliRunner().invoke(main, ["batch", str(tmp_path / "site.cal"), "-o",
                                    str(tmp_path / "out"), "--model", "site", "--measured-crs",
                                    "EPSG:4937", "--projection", "EPSG:25832"])
    assert res.exit_code == 0, res.output
    with open(tmp_path / "out" / "summary.csv", newline="") as f:
        (row,) = list(csv.DictReader(f))
    assert (row["status"], row["n_common"]) == ("ok", "8")
    assert float(row["rms"]) == pytest.approx(data["rms"], rel=1e-9)
