"""A geoid grid by its name: ``geoid = egm96_15.gtx`` is found through PROJ's own search
path (the user's PROJ directory, pyproj's data directory, PROJ_DATA); the pipeline, the
JSON and the report hold the name and the grid's SHA-256, never a path of this machine; a
grid of that name with other contents is refused where the calibration is applied."""
import hashlib
import json
import os

import numpy as np
import pytest
from test_bad_input_corpus import run_case
from test_site_calibration import write_gtx

from coordfit.engine.errors import InputError
from coordfit.engine.pointfile import read_points
from coordfit.engine.site import fit_site
from coordfit.engine.site.crs import proj_search_path
from coordfit.engine.site.pipeline import StoredPipeline

from helpers import EXAMPLES

GNSS, GRID = EXAMPLES / "site_gnss.csv", EXAMPLES / "site_grid.csv"


@pytest.fixture
def proj_data(tmp_path, monkeypatch, proj_search):
    """A folder named by PROJ_DATA alone (as a user sets it), holding a geoid grid; the
    grid is found there by coordfit, not put into pyproj's path by the test."""
    folder = tmp_path / "proj-data"
    folder.mkdir()
    write_gtx(folder / "site_geoid.gtx")
    monkeypatch.setenv("PROJ_DATA", str(folder))
    return folder


def _fit(geoid, **kw):
    return fit_site(read_points(GNSS), read_points(GRID), crs="EPSG:4937",
                    projection="EPSG:25832", geoid=geoid, **kw)


def test_a_name_is_found_in_proj_data_and_the_pipeline_holds_the_name(proj_data):
    r = _fit("site_geoid.gtx")
    data = json.loads(json.dumps(r.to_dict()))
    assert data["geoid"] == "site_geoid.gtx"
    assert "+step +proj=vgridshift +grids=site_geoid.gtx +multiplier=-1" in data["proj_string"]
    assert data["geoid_sha256"] == hashlib.sha256(
        (proj_data / "site_geoid.gtx").read_bytes()).hexdigest()
    assert str(proj_data) not in json.dumps(data)
    assert not any("outside PROJ's search path" in n for n in data["notes"])  # it is in it
    # the same as the grid by its path, and the stored pipeline runs (PROJ finds it)
    by_path = _fit(str(proj_data / "site_geoid.gtx"))
    assert by_path.values == r.values
    stored = StoredPipeline.from_dict(data)
    np.testing.assert_allclose(stored.apply(read_points(GNSS).coords),
                               r.moved(read_points(GNSS).coords), rtol=0, atol=1e-9)


def test_a_name_is_found_in_the_users_proj_directory(tmp_path, monkeypatch, proj_search):
    """PROJ's user directory comes first (pyproj.datadir.get_user_data_dir)."""
    import pyproj

    user = tmp_path / "user-proj"
    user.mkdir()
    write_gtx(user / "user_geoid.gtx")
    monkeypatch.setattr(pyproj.datadir, "get_user_data_dir", lambda *a, **k: str(user))
    assert proj_search_path()[0] == str(user)
    r = _fit("user_geoid.gtx")
    assert r.to_dict()["geoid"] == "user_geoid.gtx"


def test_a_name_found_nowhere_is_refused_listing_where_it_was_looked_for(tmp_path,
                                                                          monkeypatch):
    monkeypatch.setenv("PROJ_DATA", str(tmp_path))
    monkeypatch.chdir(tmp_path)
    with pytest.raises(InputError) as info:
        _fit("egm96_15.gtx")
    places = "; ".join(proj_search_path())
    assert str(tmp_path) in places
    assert str(info.value) == (
        f"setting geoid is 'egm96_15.gtx': no such file here, nor in PROJ's search path "
        f"({places}); give the grid's path, or put the grid into one of those folders")
    assert info.value.hint == (("geoid", None),)


def test_a_changed_grid_of_the_same_name_is_refused_naming_the_file(proj_data):
    data = json.loads(json.dumps(_fit("site_geoid.gtx").to_dict()))
    before = data["geoid_sha256"]
    write_gtx(proj_data / "site_geoid.gtx", rows=7)  # the same surface, another file
    now = hashlib.sha256((proj_data / "site_geoid.gtx").read_bytes()).hexdigest()
    with pytest.raises(InputError) as info:
        StoredPipeline.from_dict(data)
    assert str(info.value) == (
        f"the geoid grid site_geoid.gtx ({proj_data / 'site_geoid.gtx'}) is not the one the "
        f"calibration was fitted with: its SHA-256 is {now[:12]}..., the parameters record "
        f"{before[:12]}...; use the grid the calibration was fitted with, or fit it again")


def test_a_stored_calibration_whose_grid_is_not_in_the_search_path_is_refused(
        tmp_path, monkeypatch, proj_data):
    data = json.loads(json.dumps(_fit("site_geoid.gtx").to_dict()))
    monkeypatch.setenv("PROJ_DATA", str(tmp_path / "elsewhere"))
    import pyproj

    pyproj.datadir.set_data_dir(pyproj.datadir.get_data_dir().split(os.pathsep)[0])
    with pytest.raises(InputError) as info:
        StoredPipeline.from_dict(data)
    assert str(info.value) == (
        f"the parameter file's geoid grid site_geoid.gtx is not in PROJ's search path "
        f"({'; '.join(proj_search_path())}): put it into one of those folders, or set "
        "PROJ_DATA to the folder that holds it")


def test_a_grid_by_a_path_outside_the_search_path_is_stored_by_name_with_a_note(tmp_path):
    grid = write_gtx(tmp_path / "mine.gtx")
    data = _fit(grid).to_dict()
    assert data["geoid"] == "mine.gtx" and "+grids=mine.gtx " in data["proj_string"]
    assert str(tmp_path) not in json.dumps(data)
    assert ("the geoid grid mine.gtx was given by a path outside PROJ's search path: the "
            "pipeline and the parameters name it by its file name alone (no path of this "
            "machine); where the calibration is applied (coordfit apply, cct, QGIS), put the "
            "grid into PROJ's search path or set PROJ_DATA to its folder") in data["notes"]


def test_the_command_line_and_the_report_hold_the_name_and_checksum(tmp_path, proj_data):
    from openpyxl import load_workbook

    files = {"gnss.csv": GNSS.read_text(), "grid.csv": GRID.read_text()}
    args = ["{d}/gnss.csv", "{d}/grid.csv", "--model", "site", "--measured-crs", "EPSG:4937",
            "--projection", "EPSG:25832", "--geoid", "site_geoid.gtx"]
    code, out, err = run_case(tmp_path, files, ["fit", *args, "--json"])
    assert code == 0, err
    data = json.loads(out)
    code, _, err = run_case(tmp_path, files, ["report", *args, "--output", "{d}/r.xlsx"])
    assert code == 0, err
    rows = {r[0]: r[1] for r in load_workbook(tmp_path / "r.xlsx")["Summary"].iter_rows(
        values_only=True) if r[0]}
    assert rows["Geoid"] == "site_geoid.gtx"
    assert rows["Geoid SHA-256"] == data["geoid_sha256"]


def test_a_geoid_name_proj_cannot_find_is_refused_by_the_command_line(tmp_path, monkeypatch):
    """The bad-input case: exit 2, the search path named, the inputs untouched."""
    monkeypatch.setenv("PROJ_DATA", str(tmp_path))
    files = {"gnss.csv": GNSS.read_text(), "grid.csv": GRID.read_text()}
    code, _, err = run_case(tmp_path, files, [
        "fit", "{d}/gnss.csv", "{d}/grid.csv", "--model", "site", "--measured-crs",
        "EPSG:4937", "--geoid", "nowhere_geoid.gtx"])
    assert code == 2
    assert err.startswith("coordfit: error: setting geoid is 'nowhere_geoid.gtx': no such "
                          "file here, nor in PROJ's search path (")
    assert f"{tmp_path}" in err and "give the grid's path, or put the grid into one of those "\
        "folders (--geoid GEOID)" in err


def test_a_calibration_files_geoid_is_found_by_name_too(tmp_path, proj_data):
    """coordfit apply FILE.dc --geoid NAME: the grid of that name in PROJ's search path,
    the same points as the grid by its path."""
    from coordfit.engine.site.trimble import DcTransform, read_dc
    from coordfit.engine.site.trimble_export import calibration_text

    data = json.loads(json.dumps(_fit("site_geoid.gtx").to_dict()))
    dc = read_dc(calibration_text(data))
    points = read_points(GNSS).coords
    by_name = DcTransform(dc, "site_geoid.gtx").apply(points)
    by_path = DcTransform(dc, str(proj_data / "site_geoid.gtx")).apply(points)
    np.testing.assert_array_equal(by_name, by_path)
    np.testing.assert_allclose(by_name, StoredPipeline.from_dict(data).apply(points), rtol=0,
                               atol=1e-4)
    with pytest.raises(InputError, match="setting geoid is 'other.gtx': no such file here, "
                                         "nor in PROJ's search path"):
        DcTransform(dc, "other.gtx")
