"""The .dc/.cal writer's refusals word for word, and what a written file holds where the
mutation run found it unchecked: a shift written without slopes, no geoid name without a
geoid, the plane's miss in millimetres, a projection of more than one step."""
import numpy as np
import pytest
from test_trimble_export import site_json
from trimble_reference import parse

from coordfit.engine.errors import InputError
from coordfit.engine.site import trimble_export
from coordfit.engine.site.trimble_export import calibration_text


def _record(text, kind):
    return next(line for line in text.splitlines() if line.startswith(kind))


def test_a_shift_is_written_as_a_plane_without_slopes():
    data = site_json(vertical="shift")
    dc = parse(calibration_text(data))
    kind, _, _, constant, slope_n, slope_e, *name = dc["vertical"]
    assert (slope_n, slope_e) == (0.0, 0.0) and constant != 0.0
    assert kind == "1"  # an inclined plane, its slopes 0


def test_a_file_without_a_geoid_names_none():
    text = calibration_text(site_json())
    record = _record(text, "81")
    assert record[4] == "1" and record[4 + 81:].strip() == ""


def test_the_plane_refusal_gives_the_miss_in_millimetres_and_the_source(monkeypatch):
    """coordfit's offsets made 3 mm rough (a cosine over the sample square): no plane
    meets them, and the message says by how many millimetres."""
    data = site_json()
    real = trimble_export._offset

    def rough(*args, **kwargs):
        offset = real(*args, **kwargs)
        return offset + 0.003 * np.cos(np.arange(len(offset)))

    monkeypatch.setattr(trimble_export, "_offset", rough)
    with pytest.raises(InputError) as caught:
        calibration_text(data, "site.json")
    message = str(caught.value)
    assert message.startswith("site.json: no inclined plane on the grid gives the "
                              "calibration's elevations to 0.1 mm over the site (it misses "
                              "them by up to ")
    assert message.endswith(" mm): the site is too large or its slopes too steep for the "
                            ".dc/.cal file's plane; use the PROJ pipeline, or calibrate a "
                            "smaller site")
    # the miss is in millimetres: about the 3 mm of roughness
    missed = float(message.split("up to ")[1].split(" mm")[0])
    assert 2.0 < missed < 6.0


def test_a_projection_of_two_steps_is_refused_naming_them():
    """A projection whose PROJ string holds a second step (here a no-op, in the
    projection and the pipeline alike, so the views agree): record 64 holds one."""
    data = site_json()
    utm = "+step +proj=utm +zone=32 +ellps=GRS80"
    for key in ("projection", "proj_string"):
        assert utm in data[key]
        data[key] = data[key].replace(utm, utm + " +step +proj=noop")
    with pytest.raises(InputError) as caught:
        calibration_text(data, "site.json")
    assert str(caught.value) == (
        "site.json: the calibration's projection takes the PROJ steps +proj=utm +zone=32 "
        "+ellps=GRS80; +proj=noop, which a .dc/.cal projection record cannot hold: fit the "
        "calibration with a projected CRS in metres, easting first, or local")
