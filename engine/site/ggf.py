"""Trimble geoid grids (.ggf), read and interpolated.

The layout (little-endian): an int16 version, ``TNL GRID FILE``, the grid's name (32
characters) at 0x10, the doubles lat_min, lat_max, lon_min, lon_max, dlat, dlon (degrees)
at 0x30, the int32 rows and columns at 0x60, the double null value at 0x78, and from
byte 0x92 the float32 undulations, the first row at the northern edge, each row from
west to east. Values between nodes are interpolated biquadratically: the 3 x 3 Lagrange
polynomial on the nodes around the nearest one.

Examples
--------
>>> lagrange_weights(np.array([0.0, 0.5]))  # at a node, and half-way to the next
array([[-0.   ,  1.   ,  0.   ],
       [-0.125,  0.75 ,  0.375]])
"""
from __future__ import annotations

import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InputError

MAGIC = b"TNL GRID FILE"
HEADER_BYTES = 0x92


@dataclass(frozen=True)
class GeoidGrid:
    """A .ggf grid: its extent (degrees), spacing and values (rows from the north)."""

    name: str
    lat_min: float
    lat_max: float
    lon_min: float
    lon_max: float
    dlat: float
    dlon: float
    values: np.ndarray  # (rows, cols), row 0 at lat_max
    null: float
    source: str = ""

    def undulation(self, lat: ArrayLike, lon: ArrayLike) -> NDArray[np.float64]:
        """N at each (lat, lon) in degrees, biquadratically.

        Raises
        ------
        InputError
            A point outside the grid, or next to its null values.
        """
        lat, lon = np.atleast_1d(np.asarray(lat, dtype=float)), np.atleast_1d(
            np.asarray(lon, dtype=float))
        rows, cols = self.values.shape
        outside = ~((lat >= self.lat_min) & (lat <= self.lat_max)
                    & (lon >= self.lon_min) & (lon <= self.lon_max))
        if outside.any():
            k = int(np.flatnonzero(outside)[0])
            raise InputError(f"point {k + 1} (latitude {lat[k]:.6f}, longitude {lon[k]:.6f}) "
                             f"lies outside the geoid grid (latitude {self.lat_min:g} to "
                             f"{self.lat_max:g}, longitude {self.lon_min:g} to "
                             f"{self.lon_max:g}): give the grid that covers the site",
                             source=self.source or None)
        # row and column of each point as real numbers; the 3 x 3 nodes about the nearest
        # node, moved inwards at the edges
        r = (self.lat_max - lat) / self.dlat
        c = (lon - self.lon_min) / self.dlon
        r0 = np.clip(np.rint(r), 1, rows - 2).astype(int)
        c0 = np.clip(np.rint(c), 1, cols - 2).astype(int)
        wr, wc = lagrange_weights(r - r0), lagrange_weights(c - c0)
        offsets = np.arange(-1, 2)
        block = self.values[(r0[:, None] + offsets)[:, :, None],
                            (c0[:, None] + offsets)[:, None, :]]  # (n, 3, 3)
        missing = np.isnan(block).any(axis=(1, 2))
        if missing.any():
            k = int(np.flatnonzero(missing)[0])
            raise InputError(f"point {k + 1} (latitude {lat[k]:.6f}, longitude {lon[k]:.6f}) "
                             "lies next to nodes the geoid grid has no value for: give the "
                             "grid that covers the site", source=self.source or None)
        return np.einsum("ni,nij,nj->n", wr, block, wc)


def lagrange_weights(t: np.ndarray) -> NDArray[np.float64]:
    """The weights of the nodes at -1, 0, +1 for a point ``t`` node spacings from the
    middle one (quadratic Lagrange)."""
    t = np.asarray(t, dtype=float)
    return np.stack([t * (t - 1) / 2, (1 - t) * (1 + t), t * (t + 1) / 2], axis=-1)


def read_ggf(path: str | Path) -> GeoidGrid:
    """Read a .ggf geoid grid.

    Raises
    ------
    InputError
        A file that is not a Trimble grid, a damaged header (no positive spacing, fewer
        than 3 rows or columns, an extent that disagrees with them) or a file cut short.
    """
    path = Path(path)
    label = path.name
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise InputError(f"cannot read the geoid grid: {exc.strerror}", source=label) from None

    def damaged(what: str) -> InputError:
        return InputError(f"the geoid grid's header is damaged: {what}; give the .ggf file "
                          "as its publisher distributes it", source=label)

    if len(data) < HEADER_BYTES or MAGIC not in data[2:0x10]:
        raise InputError("not a Trimble geoid grid (.ggf): its header does not read "
                         "'TNL GRID FILE'; give a .ggf, GTX or GeoTIFF grid", source=label)
    name = data[0x10:0x30].split(b"\0", 1)[0].decode("latin-1").strip()
    lat_min, lat_max, lon_min, lon_max, dlat, dlon = struct.unpack_from("<6d", data, 0x30)
    rows, cols = struct.unpack_from("<2i", data, 0x60)
    (null,) = struct.unpack_from("<d", data, 0x78)
    if not (dlat > 0 and dlon > 0):
        raise damaged(f"its spacing is {dlat!r} by {dlon!r} degrees")
    if rows < 3 or cols < 3:
        raise damaged(f"it has {rows} rows and {cols} columns (at least 3 of each)")
    for low, high, step, count, what in ((lat_min, lat_max, dlat, rows, "latitude"),
                                         (lon_min, lon_max, dlon, cols, "longitude")):
        if abs(low + (count - 1) * step - high) > 1e-6 * max(1.0, abs(step)):
            raise damaged(f"its {what}s {low!r} to {high!r} are not {count} nodes {step!r} "
                          "apart")
    size = HEADER_BYTES + 4 * rows * cols
    if len(data) != size:
        raise InputError(f"the geoid grid holds {len(data)} bytes, but its header's {rows} "
                         f"rows and {cols} columns need {size}: the file is damaged or cut "
                         "short; give it whole", source=label)
    values = np.frombuffer(data, dtype="<f4", count=rows * cols,
                           offset=HEADER_BYTES).astype(float).reshape(rows, cols)
    values[values == np.float32(null)] = np.nan
    return GeoidGrid(name, lat_min, lat_max, lon_min, lon_max, dlat, dlon, values, null,
                     label)
