"""The bad-input corpus of Trimble coordinate-system files (.dc, .cal): each case runs
``coordfit apply`` in process under the main corpus's time limit and checks the exit code,
the whole message (file, row, record and what to do), that nothing on stderr is a
traceback, and that every input file is byte for byte what it was
(tests/test_bad_input_corpus.py's ``run_case``)."""
import json

import pytest
from test_bad_input_corpus import edited, run_case
from test_bad_input_corpus_site import _site_json
from test_trimble_dc import FEET_FILE, GEOID_FILE, METRE_FILE

GNSS = "Name,Lat,Lon,h\nA,50.118,8.674,156.41\nB,50.103,8.668,152.19\n"
APPLY = ["apply", "{d}/p.csv", "--params", "{d}/site.dc"]
RECORD_49 = next(line for line in METRE_FILE.splitlines() if line.startswith("49"))
RECORD_50 = next(line for line in METRE_FILE.splitlines() if line.startswith("50"))


def files(dc_text, points=GNSS, **more):
    return {"p.csv": points, "site.dc": dc_text, **more}


def replaced(old, new, text=METRE_FILE):
    assert old in text
    return text.replace(old, new)


def _with_points(text):
    """``text`` with two calibration points near Frankfurt (records 66)."""
    return text + "".join(f"66NM{name:16s}{lat:16.9f}{lon:16.9f}{150.0:16.4f}\n"
                          for name, lat, lon in (("P1", 50.1, 8.65), ("P2", 50.12, 8.7)))



# (id, files, arguments, exit code, the message after "coordfit: error: ")
CASES = [
    ("truncated", files(METRE_FILE[:METRE_FILE.index(RECORD_49) + 60]), APPLY, 2,
     "site.dc, row 5: record 49 (datum) has 3 of its 9 numeric fields (16 characters each): "
     "the file is cut short or damaged; export it again from the field software"),
    ("too-few-fields", files(replaced(RECORD_50, RECORD_50[:4 + 4 * 16])), APPLY, 2,
     "site.dc, row 6: record 50 (horizontal adjustment) has 4 of its 6 numeric fields "
     "(16 characters each): the file is cut short or damaged; export it again from the field "
     "software"),
    ("field-not-a-number", files(replaced("12.3450000000000", "12.34500000000x0")), APPLY, 2,
     "site.dc, row 6: record 50 (horizontal adjustment) field 3 is '12.34500000000x0', not a "
     "number: the file is damaged; export it again from the field software"),
    ("unknown-projection-type", files(replaced("64NM3", "64NM7")), APPLY, 2,
     "site.dc, row 3: record 64 (projection) has the projection type '7', which coordfit does "
     "not know: it reads '3' (transverse Mercator), ';' (double stereographic)"),
    ("datum-type-not-2-or-3", files(replaced("49NM2", "49NM5")), APPLY, 2,
     "site.dc, row 5: record 49 (datum) has the datum type '5', which coordfit does not know: "
     "it reads '3' (three-parameter), '2' (seven-parameter)"),
    ("vertical-type-unknown", files(replaced("81NM1", "81NM4")), APPLY, 2,
     "site.dc, row 7: record 81 (vertical adjustment) has the vertical adjustment type '4', "
     "which coordfit does not know: it reads '1' (inclined plane), '2' (geoid model)"),
    ("geoid-without-name", files(GEOID_FILE.replace("GEOID TEST 2026", "")), APPLY, 2,
     "site.dc, row 7: record 81 (vertical adjustment) is a geoid model without the geoid's "
     "name (from column 82): export the file again from the field software"),
    ("geoid-not-given", files(GEOID_FILE), APPLY, 2,
     "site.dc: the file's vertical adjustment is the geoid model 'GEOID TEST 2026': give its "
     "grid (a .ggf, GTX or GeoTIFF file) as the geoid (--geoid GEOID)"),
    ("record-twice", files(METRE_FILE + RECORD_50 + "\n"), APPLY, 2,
     "site.dc, row 8: record 50 (horizontal adjustment) appears twice: a file holds one of "
     "it; give the file as the field software wrote it"),
    ("unknown-unit-flag", files(replaced("010000", "050000")), APPLY, 2,
     "site.dc, row 1: record 00 (header) gives the distance unit '5' (2nd of its last 6 flag "
     "digits), which coordfit does not know: it reads 1 (metre), 2 (international foot) and "
     "3 (US survey foot)"),
    ("no-header", files(METRE_FILE.split("\n", 1)[1]), APPLY, 2,
     "site.dc, row 1: not a Trimble coordinate-system file: its first record is not the 00 "
     "header; give a .dc or .cal file as the field software writes it"),
    ("no-projection", files("\n".join(line for line in METRE_FILE.splitlines()
                                       if not line.startswith("64"))), APPLY, 2,
     "site.dc: the file has no projection (record 64): give a coordinate-system file that "
     "holds its projection"),
    ("point-without-name", files(METRE_FILE + "66NM" + " " * 16 + "50.1".rjust(16)
                                 + "8.7".rjust(16) + "150.0".rjust(16) + "\n"), APPLY, 2,
     "site.dc, row 8: record 66 (calibration point (WGS 84)) has no point name (its first 16 "
     "characters): give the file as the field software wrote it"),
    ("feet-file-metre-titles",
     files(FEET_FILE, points="Name,E [m],N [m],Elev [m]\nU1,508000,1519000,100\n"),
     APPLY + ["--inverse"], 2,
     "p.csv, row 1: the coordinate columns are titled in m, but the table's unit is set to "
     "usft: correct the titles or the unit setting"),
    ("latitude-beyond-the-pole", files(METRE_FILE, points=GNSS.replace("50.118", "95.118")),
     APPLY, 2, "p.csv, row 2, column x: latitude 95.118 is outside -90..90, but the calibration "
     "takes latitude, longitude, height (degrees, metres): these are not its GNSS points (grid "
     "points go through the inverse)"),
    ("grid-points-forward",
     files(METRE_FILE, points="Name,E,N,Elev\nA,478533.0,5549806.6,103.0\n"), APPLY, 2,
     "p.csv: the points' columns are titled as grid easting and northing, but a site "
     "calibration transforms latitude, longitude and height to the grid: give the GNSS points, "
     "or apply the inverse for grid points"),
    ("lat-lon-given-to-the-inverse", files(METRE_FILE), APPLY + ["--inverse"], 2,
     "p.csv: the points look like latitude and longitude (its columns are titled latitude and "
     "longitude), but the inverse of a site calibration takes grid easting, northing and "
     "elevation: give grid points (title the columns E, N, H if these are grid coordinates), "
     "or apply the calibration forward"),
    ("geoid-with-json-params", {"p.csv": GNSS, "site.json": "{}"},
     ["apply", "{d}/p.csv", "--params", "{d}/site.json", "--geoid", "{d}/p.csv"], 2,
     "--geoid goes with a .dc/.cal file whose vertical adjustment is a geoid model; a coordfit "
     "parameter file names its own geoid"),
    ("point-far-from-the-calibration",
     files(_with_points(METRE_FILE), points="Name,Lat,Lon,h\nA,50.118,8.674,156.41\n"
                                            "FAR,48.1,11.6,500.0\n"), APPLY, 2,
     "p.csv, row 3: point FAR lies 309 km from the calibration's site (centre 50.11000, "
     "8.67500, radius 2,101 m): latitude and longitude look swapped, or the point is not on "
     "this site"),
]


@pytest.mark.parametrize("given, args, code, message", [c[1:] for c in CASES],
                         ids=[c[0] for c in CASES])
def test_trimble_bad_input(tmp_path, given, args, code, message):
    got, out, err = run_case(tmp_path, given, args)
    assert got == code, err
    assert err == "coordfit: error: " + message.format(d=tmp_path) + "\n", err



SITE_JSON = _site_json()  # the example's calibration, as `coordfit fit --json` writes it


EXPORT_CASES = [
    ("fit-a-file-without-points", {"site.dc": METRE_FILE},
     ["fit", "{d}/site.dc", "--model", "site", "--measured-crs", "EPSG:4979"], 2,
     "site.dc: the file holds no calibration points of record 66 (WGS 84): give a "
     "calibration file with its points, or the points as two point files"),
    ("fit-one-point-file", {"p.csv": GNSS}, ["fit", "{d}/p.csv", "--model", "site"], 2,
     "give the reference points (TARGET) after the measured ones; only a .dc/.cal file holds "
     "both"),
    ("export-not-a-site", {"p.json": json.dumps({"model": "similarity"})},
     ["export", "{d}/p.json", "--out", "{d}/site.dc"], 2,
     "p.json: a Trimble coordinate-system file holds a site calibration, but this parameter "
     "file is of model 'similarity': fit the job with model site"),
    ("report-calibration-of-a-3d-model",
     {"m.csv": "a,0,0,0\nb,10,0,0\nc,0,10,0\nd,0,0,10\n",
      "r.csv": "a,1,0,0\nb,11,0,0\nc,1,10,0\nd,1,0,10\n"},
     ["report", "{d}/m.csv", "{d}/r.csv", "-o", "{d}/r.xlsx", "--calibration-out",
      "{d}/site.dc"], 2,
     "--calibration-out writes a site calibration, but the job's model is similarity: set "
     "model = site, or leave it out (the report {d}/r.xlsx is written)"),
    ("export-not-dc", {"site.json": json.dumps(SITE_JSON)},
     ["export", "{d}/site.json", "--out", "{d}/site.txt"], 2,
     "--out {d}/site.txt: coordfit exports a site calibration as a Trimble .dc or .cal file; "
     "name the file so"),
    ("export-exists", {"site.json": json.dumps(SITE_JSON), "site.dc": "00NMDC old file\n"},
     ["export", "{d}/site.json", "--out", "{d}/site.dc"], 2,
     "{d}/site.dc: the output file exists already: choose another name or add --force"),
    ("export-edited", {"site.json": edited(SITE_JSON, vertical__dh=1.0)},
     ["export", "{d}/site.json", "--out", "{d}/site.dc"], 2,
     "the parameter file's proj_string disagrees with its horizontal / vertical blocks"),
]


@pytest.mark.parametrize("given, args, code, message", [c[1:] for c in EXPORT_CASES],
                         ids=[c[0] for c in EXPORT_CASES])
def test_export_bad_input(tmp_path, given, args, code, message):
    got, out, err = run_case(tmp_path, given, args)
    assert got == code, err
    assert err.startswith("coordfit: error: " + message.format(d=tmp_path)), err
    assert not (tmp_path / "site.dc").exists() or "site.dc" in given
