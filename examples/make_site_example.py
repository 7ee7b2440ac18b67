"""Write the site calibration example (site_gnss.csv, site_grid.csv) with PROJ.

Eight GNSS points (ETRS89, EPSG:4937: latitude, longitude, ellipsoidal height) and
the same points in a local construction grid made from ETRS89 / UTM zone 32N
(EPSG:25832) by a plane Helmert (a false origin, 0.05 degrees of rotation, 35 ppm
of scale), with elevations 47.9 m below the ellipsoid on a plane inclined by
3 and -2 arc-seconds, and centimetre noise. Run ``python examples/make_site_example.py``
to write them again (the seed fixes the noise).
"""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pyproj

HERE = Path(__file__).parent
TRUTH = ("+proj=pipeline +step +proj=axisswap +order=2,1 "
         "+step +proj=unitconvert +xy_in=deg +xy_out=rad "
         "+step +proj=vertoffset +lat_0=50.11 +lon_0=8.68 +dh=-47.9 +slope_lat=3 "
         "+slope_lon=-2 +ellps=GRS80 "
         "+step +proj=utm +zone=32 +ellps=GRS80 "
         "+step +proj=helmert +x=-473000 +y=-5547000 +s=1.000035 +theta=-180")


def main() -> None:
    rng = np.random.default_rng(2024)
    n = 8
    lat = 50.11 + rng.uniform(-0.012, 0.012, n)
    lon = 8.68 + rng.uniform(-0.018, 0.018, n)
    h = 145.0 + rng.uniform(-12.0, 12.0, n)
    x, y, z = pyproj.Transformer.from_pipeline(TRUTH).transform(lat, lon, h)
    x, y, z = (v + rng.normal(0, s, n) for v, s in ((x, 0.008), (y, 0.008), (z, 0.006)))
    names = [f"GCP{k + 1}" for k in range(n)]
    with open(HERE / "site_gnss.csv", "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(["Name", "Lat", "Lon", "h"])
        w.writerows([nm, f"{a:.9f}", f"{b:.9f}", f"{c:.4f}"] for nm, a, b, c in
                    zip(names, lat, lon, h))
    with open(HERE / "site_grid.csv", "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(["Name", "Easting", "Northing", "Elevation"])
        w.writerows([nm, f"{a:.4f}", f"{b:.4f}", f"{c:.4f}"] for nm, a, b, c in
                    zip(names, x, y, z))


if __name__ == "__main__":
    main()
