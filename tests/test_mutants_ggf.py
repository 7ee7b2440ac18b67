"""The .ggf reader at its edges, as the mutation run showed them untested: the smallest
grid (3 x 3), a spacing of 0, negative rows, the extent's tolerance for small and large
spacings, the longitude's own message, a header exactly as long as the format's, the
magic at its offset, a 32-character name, the null value kept, and the point a hole
lies next to named among several."""
import struct

import numpy as np
import pytest

from coordfit.engine.errors import InputError
from coordfit.engine.site.ggf import HEADER_BYTES, lagrange_weights, read_ggf


def ggf(tmp_path, *, rows=3, cols=3, lat0=50.0, lon0=8.0, dlat=0.1, dlon=0.1, lat_max=None,
        lon_max=None, name=b"G", null=-88.8888, magic_at=2, values=None, cut_values=False):
    """A .ggf file written from the layout, every header field settable."""
    head = bytearray(HEADER_BYTES)
    struct.pack_into("<h", head, 0, 1)
    head[magic_at:magic_at + 13] = b"TNL GRID FILE"
    head[0x10:0x10 + len(name)] = name
    struct.pack_into("<6d", head, 0x30, lat0,
                     lat0 + dlat * (rows - 1) if lat_max is None else lat_max, lon0,
                     lon0 + dlon * (cols - 1) if lon_max is None else lon_max, dlat, dlon)
    struct.pack_into("<2i", head, 0x60, rows, cols)
    struct.pack_into("<d", head, 0x78, null)
    if values is None:
        values = np.arange(max(rows, 0) * max(cols, 0), dtype="<f4") + 40.0
    body = b"" if cut_values else np.asarray(values, dtype="<f4").tobytes()
    path = tmp_path / "g.ggf"
    path.write_bytes(bytes(head) + body)
    return path


def refusal(path):
    with pytest.raises(InputError) as info:
        read_ggf(path)
    return str(info.value)


def test_the_smallest_grid_3_by_3_is_read(tmp_path):
    g = read_ggf(ggf(tmp_path, rows=3, cols=3))
    assert g.values.shape == (3, 3) and g.values[0, 0] == 40.0 and g.values[2, 2] == 48.0
    assert g.null == pytest.approx(-88.8888)
    for rows, cols in ((2, 3), (3, 2)):
        assert refusal(ggf(tmp_path, rows=rows, cols=cols)) == (
            f"g.ggf: the geoid grid's header is damaged: it has {rows} rows and {cols} "
            "columns (at least 3 of each); give the .ggf file as its publisher distributes it")


def test_a_spacing_of_zero_and_negative_rows_are_refused_as_such(tmp_path):
    assert refusal(ggf(tmp_path, dlon=0.0, lon_max=8.2)) == (
        "g.ggf: the geoid grid's header is damaged: its spacing is 0.1 by 0.0 degrees; give "
        "the .ggf file as its publisher distributes it")
    assert refusal(ggf(tmp_path, rows=-1, values=[])) == (
        "g.ggf: the geoid grid's header is damaged: it has -1 rows and 3 columns (at least 3 "
        "of each); give the .ggf file as its publisher distributes it")


def test_the_extent_agrees_with_the_spacing_to_a_millionth(tmp_path):
    """1e-6 of the larger of a degree and the spacing: 1.5e-6 off is refused for a 0.1
    degree spacing, 1e-6 accepted for a 2 degree one (2e-6 allowed)."""
    assert refusal(ggf(tmp_path, lat_max=50.2 + 1.5e-6)) == (
        f"g.ggf: the geoid grid's header is damaged: its latitudes 50.0 to {50.2 + 1.5e-6!r} "
        "are not 3 nodes 0.1 apart; give the .ggf file as its publisher distributes it")
    read_ggf(ggf(tmp_path, lat_max=50.2 + 0.5e-6))
    read_ggf(ggf(tmp_path, dlat=2.0, lat_max=54.0 + 1e-6))
    assert refusal(ggf(tmp_path, lon_max=8.3)) == (
        "g.ggf: the geoid grid's header is damaged: its longitudes 8.0 to 8.3 are not 3 nodes "
        "0.1 apart; give the .ggf file as its publisher distributes it")


def test_a_header_without_values_and_a_misplaced_magic(tmp_path):
    assert refusal(ggf(tmp_path, cut_values=True)) == (
        f"g.ggf: the geoid grid holds {HEADER_BYTES} bytes, but its header's 3 rows and 3 "
        f"columns need {HEADER_BYTES + 36}: the file is damaged or cut short; give it whole")
    # the magic two bytes late (ending where the name begins, the name left blank)
    assert refusal(ggf(tmp_path, magic_at=4, name=b"")) == (
        "g.ggf: not a Trimble geoid grid (.ggf): its header does not read 'TNL GRID FILE'; "
        "give a .ggf, GTX or GeoTIFF grid")


def test_a_name_of_the_full_32_characters(tmp_path):
    name = b"A" * 32
    # the byte after the name (lat_min's first, 0xCD for 50.1) is not part of it
    assert read_ggf(ggf(tmp_path, name=name, lat0=50.1)).name == "A" * 32
    assert read_ggf(ggf(tmp_path, name=b"short\0junk")).name == "short"


def test_the_point_next_to_a_hole_is_the_one_named(tmp_path):
    values = np.full(25, 45.0)
    values[24] = -88.8888  # the south-east corner
    g = read_ggf(ggf(tmp_path, rows=5, cols=5, values=values))
    assert np.isnan(g.values[4, 4])
    with pytest.raises(InputError) as info:
        g.undulation([50.35, 50.05], [8.05, 8.35])
    assert str(info.value).startswith("g.ggf: point 2 (latitude 50.050000, longitude "
                                      "8.350000) lies next to nodes the geoid grid has no "
                                      "value for")


def test_lagrange_weights_of_an_array_of_offsets_stack_last():
    t = np.array([[0.0, 0.5], [-0.5, 1.0]])
    w = lagrange_weights(t)
    assert w.shape == (2, 2, 3)
    np.testing.assert_allclose(w[0, 1], [-0.125, 0.75, 0.375])
    np.testing.assert_allclose(w[1, 0], [0.375, 0.75, -0.125])
    np.testing.assert_allclose(w.sum(axis=-1), 1.0)
