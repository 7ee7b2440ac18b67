"""Trimble calibration-file benchmark: applying a .dc file to many WGS 84 points against
pyproj and numpy doing the same steps.

The file is the test suite's seven-parameter UTM file (datum, projection, horizontal
adjustment, inclined plane). coordfit's :class:`~coordfit.engine.site.trimble.DcTransform`
is built once (as ``coordfit apply`` builds it) and applied to N points; the peer is what
a user would write with pyproj: one Transformer for the datum change (``cart``,
``helmert``, ``inv cart``) and one for the projection, built once, then the horizontal
and vertical adjustments in numpy. The two run alternately, best of ``--repeat``; the
largest difference between their grids is printed as a check that they do the same work.

Goal: at N = 1e5 coordfit's apply costs <= 1.2x the peer's.

Run: ``python bench/bench_trimble.py [--size 100000] [--repeat 7]``
"""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np
import pyproj
from bench_solvers import timed

from coordfit.engine.site.trimble import DcTransform, read_dc

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from test_trimble_dc import METRE_FILE  # noqa: E402  (the test suite's hand-written file)

LIMIT = 1.2


def peer(dc):
    """The same steps with pyproj Transformers built once, and numpy."""
    d, p, h, v = dc.datum, dc.projection, dc.horizontal, dc.vertical
    rx, ry, rz = (3600.0 * r for r in d.rotation_deg)
    datum = pyproj.Transformer.from_pipeline(
        "+proj=pipeline +step +proj=unitconvert +xy_in=deg +xy_out=rad "
        f"+step +proj=cart +a={d.wgs84[0]} +rf={d.wgs84[1]} "
        f"+step +proj=helmert +x={d.translation[0]} +y={d.translation[1]} "
        f"+z={d.translation[2]} +rx={rx} +ry={ry} +rz={rz} +s={d.scale_ppm} "
        "+convention=coordinate_frame +exact "
        f"+step +inv +proj=cart +a={p.a} +rf={p.rf} "
        "+step +proj=unitconvert +xy_in=rad +xy_out=deg")
    grid = pyproj.Transformer.from_pipeline(
        f"+proj=tmerc +lat_0={p.lat0} +lon_0={p.lon0} +k_0={p.scale} "
        f"+x_0={p.false_easting} +y_0={p.false_northing} +a={p.a} +rf={p.rf}")
    c, s = np.cos(np.radians(h.rotation_deg)), np.sin(np.radians(h.rotation_deg))

    def apply(lat, lon, height):
        lon_l, lat_l, h_l = datum.transform(lon, lat, height)
        e, n = grid.transform(lon_l, lat_l)
        dn, de = n - h.north0, e - h.east0
        n2 = h.north0 + h.t_north + h.scale * (dn * c - de * s)
        e2 = h.east0 + h.t_east + h.scale * (de * c + dn * s)
        elev = h_l + v.constant + v.slope_north * (n2 - v.north0) + v.slope_east * (e2 - v.east0)
        return np.column_stack([e2, n2, elev])
    return apply


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=100_000)
    ap.add_argument("--repeat", type=int, default=7)
    args = ap.parse_args()
    print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    rng = np.random.default_rng(1)
    n = args.size
    pts = np.column_stack([50.11 + rng.uniform(-0.05, 0.05, n),
                           8.67 + rng.uniform(-0.08, 0.08, n), rng.uniform(80, 300, n)])
    dc = read_dc(METRE_FILE)
    ours = DcTransform(dc)
    theirs = peer(dc)
    gap = np.abs(ours.apply(pts) - theirs(*pts.T)).max()
    best_ours, best_peer = np.inf, np.inf
    for _ in range(args.repeat):  # interleaved rounds: both see the same machine
        best_ours = min(best_ours, timed(lambda: ours.apply(pts), 1))
        best_peer = min(best_peer, timed(lambda: theirs(*pts.T), 1))
    ratio = best_ours / best_peer
    print(f"apply a .dc to {n:,} points: coordfit {best_ours * 1e3:.1f} ms, pyproj + numpy "
          f"{best_peer * 1e3:.1f} ms, ratio {ratio:.2f}x (goal <= {LIMIT}x): "
          f"{'PASS' if ratio <= LIMIT else 'FAIL'}; largest difference {gap:.1e} m")
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
