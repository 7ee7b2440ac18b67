"""An independent reader of Trimble coordinate-system files (.dc, .cal) for the tests.

It shares nothing with ``coordfit.engine.site.trimble``: its own record parser, its own
geodetic <-> geocentric conversions and coordinate-frame Helmert in numpy, PROJ (pyproj)
only for the map projection. Its conventions can be flipped one at a time
(``flip=...``) so that a test can show that the opposite sign is told apart.

Example
-------
>>> text = "00NMDC" + " " * 20 + "111111\\n64NM3" + field(0, 9, 0, 0, 500000, 0, 0.9996)
>>> dc = parse(text + "\\n65NM" + field(6378137.0, 298.257223563))
>>> np.round(grid(dc, 50.0, 9.0, 100.0), 3).tolist()
[500000.0, 5538630.703, 100.0]
"""
import numpy as np
import pyproj

US_FOOT = 1200 / 3937
METRES = {"1": 1.0, "2": 0.3048, "3": US_FOOT}


def field(*values, width=16):
    """Numbers in the format's fixed fields, each with as many decimals as fit (up to 14:
    a value may fill its field, run together with the next)."""
    out = ""
    for v in values:
        places = 14
        while len(f"{v:{width}.{places}f}") > width:
            places -= 1
        out += f"{v:{width}.{places}f}"
    return out


def parse(text):
    """The records of a file: {type: body numbers / text}, points {name: {66: .., 69: ..}}."""
    dc = {"unit": 1.0, "points": {}}
    for line in text.split("\n"):
        line = line.rstrip("\r")
        if len(line) < 4:
            continue
        kind, body = line[:2], line[4:]

        def numbers(first, count, body=body):
            return [float(body[first + 16 * i:first + 16 * (i + 1)]) for i in range(count)]

        if kind == "00":
            dc["unit"] = METRES[body.rstrip()[-5]]
        elif kind == "64":
            dc["projection"] = (body[0], *numbers(1, 7))
        elif kind == "65":
            dc["ellipsoid"] = numbers(0, 2)
        elif kind == "49":
            dc["datum"] = (body[0], *numbers(1, 9))
        elif kind == "50":
            dc["horizontal"] = numbers(0, 6)
        elif kind == "81":
            dc["vertical"] = (body[0], *numbers(1, 5), body[81:].strip())
        elif kind in ("66", "69"):
            name = body[:16].strip()
            dc["points"].setdefault(name, {})[kind] = numbers(16, 3)
    return dc


def to_geocentric(lat, lon, h, a, rf):
    lat, lon = np.radians(lat), np.radians(lon)
    e2 = (2 - 1 / rf) / rf
    n = a / np.sqrt(1 - e2 * np.sin(lat) ** 2)
    return np.array([(n + h) * np.cos(lat) * np.cos(lon), (n + h) * np.cos(lat) * np.sin(lon),
                     (n * (1 - e2) + h) * np.sin(lat)])


def to_geodetic(xyz, a, rf):
    x, y, z = xyz
    e2 = (2 - 1 / rf) / rf
    p = np.hypot(x, y)
    lat = np.arctan2(z, p * (1 - e2))
    for _ in range(10):
        n = a / np.sqrt(1 - e2 * np.sin(lat) ** 2)
        h = p / np.cos(lat) - n
        lat = np.arctan2(z, p * (1 - e2 * n / (n + h)))
    n = a / np.sqrt(1 - e2 * np.sin(lat) ** 2)
    return np.degrees(lat), np.degrees(np.arctan2(y, x)), p / np.cos(lat) - n


def rotation(rx, ry, rz, frame=True):
    """The exact coordinate-frame rotation Rz·Ry·Rx (angles in radians); its transpose for
    the position-vector convention."""
    def axis(k, t):
        c, s = np.cos(t), np.sin(t)
        m = np.eye(3)
        i, j = [(1, 2), (2, 0), (0, 1)][k]
        m[i, i] = m[j, j] = c
        m[i, j], m[j, i] = s, -s
        return m
    r = axis(2, rz) @ axis(1, ry) @ axis(0, rx)
    return r if frame else r.T


def local_geodetic(dc, lat, lon, h, flip=()):
    """WGS 84 to the local datum of record 49 (onto record 65's ellipsoid)."""
    local = dc.get("ellipsoid", [6378137.0, 298.257223563])
    if "datum" not in dc:
        return lat, lon, h
    _, a, rf, rx, ry, rz, tx, ty, tz, ppm = dc["datum"]
    xyz = to_geocentric(lat, lon, h, a, rf)
    r = rotation(*np.radians([rx, ry, rz]), frame="datum" not in flip)
    moved = np.array([tx, ty, tz]) + (1 + ppm * 1e-6) * (r @ xyz)
    return to_geodetic(moved, *local)


def grid(dc, lat, lon, h, flip=(), geoid=None):
    """Easting, northing, elevation (the file's unit) of WGS 84 lat, lon (degrees), h
    (metres). ``geoid``: a function of (lat, lon) giving N in metres."""
    u = dc["unit"]
    lat_l, lon_l, h_l = local_geodetic(dc, lat, lon, h, flip)
    kind, lat0, lon0, _, fn, fe, _, k = dc["projection"]
    a, rf = dc.get("ellipsoid", [6378137.0, 298.257223563])
    proj = pyproj.Proj(proj={"3": "tmerc", ";": "sterea"}[kind], lat_0=lat0, lon_0=lon0, k_0=k,
                       x_0=fe * u, y_0=fn * u, a=a, rf=rf)
    e, n = (np.asarray(c) / u for c in proj(lon_l, lat_l))
    if "horizontal" in dc:
        n0, e0, tn, te, rot, scale = dc["horizontal"]
        t = np.radians(-rot if "horizontal" in flip else rot)
        dn, de = n - n0, e - e0
        n, e = (n0 + tn + scale * (dn * np.cos(t) - de * np.sin(t)),
                e0 + te + scale * (de * np.cos(t) + dn * np.sin(t)))
    height = h_l / u
    if "vertical" in dc:
        vkind, n0, e0, c, sn, se, _ = dc["vertical"]
        if vkind == "2":
            height = (h - geoid(lat, lon)) / u
        sign = -1 if "vertical" in flip else 1
        height = height + c + sign * (sn * (n - n0) + se * (e - e0))
    return np.array([e, n, height], dtype=float)
