"""The parity corpus: jobs covering each model, mixed units, check points, sigmas, locks,
the matching modes, robust estimation and a near-miss name, as template workbooks.

Each job is a measured table, a reference table (rows as the template holds them:
Name, X, Y, Z, Use, Sigma...) and the Settings; :func:`write_job` saves it as a
template workbook filled from them, as ``coordfit template --measured ...`` does.
"""
from dataclasses import dataclass, field

import numpy as np

from coordfit import engine
from coordfit.engine.transform import Helmert2DTransform, SimilarityTransform, Transform
from coordfit.excel_addin.files.safe_write import save_workbook
from coordfit.excel_addin.files.template import build_template
from coordfit.excel_addin.settings import validated

from helpers import EXAMPLES

US_FT = 1200.0 / 3937.0
UTM = np.array([512_000.0, 5_402_000.0, 310.0])


@dataclass
class Job:
    name: str
    measured: list                      # rows, header first
    reference: list
    settings: dict = field(default_factory=dict)


def header(sigma=None):
    extra = {None: [], "point": ["Sigma"], "axis": ["Sigma_X", "Sigma_Y", "Sigma_Z"]}[sigma]
    return ["Name", "X", "Y", "Z", "Use", *extra]


def rows_of(names, coords, use=None, sigmas=None, kind=None):
    out = [header(kind)]
    for k, (name, xyz) in enumerate(zip(names, np.asarray(coords, dtype=float).tolist())):
        row = [name, *xyz, None if use is None else use[k]]
        if sigmas is not None:
            s = sigmas[k]
            row += list(s) if np.ndim(s) else [float(s)]
        out.append(row)
    return out


def site(n, seed, spread=150.0, origin=UTM):
    """Reference points of a site: n points around ``origin`` (metres)."""
    rng = np.random.default_rng(seed)
    return origin + rng.uniform(-spread, spread, (n, 3)) * [1.0, 1.0, 0.1], rng


def measured_of(transform: Transform, reference, rng, noise, unit=1.0):
    """Measured coordinates: the reference taken back through ``transform``, noisy, in
    a unit of ``unit`` metres."""
    local = transform.inverse().apply(reference) + rng.normal(0.0, noise, reference.shape)
    return local / unit


def names(n, prefix="P"):
    return [f"{prefix}{k + 1}" for k in range(n)]


def site_job():
    """The 12-point site job: measured in US survey feet, reference in metres, two check
    points (Use = N in the reference), a 5 cm blunder at CP07."""
    ref, rng = site(12, 11)
    T = SimilarityTransform.from_helmert(-1200.0, 850.0, 12.0, 0.0, 0.0, 5400.0, 0.0)
    local = measured_of(T, ref, rng, 0.003, US_FT)
    local[6, 0] += 0.05 / US_FT
    pts = names(12)
    pts[6] = "CP07"
    use = ["Y"] * 12
    use[3] = use[9] = "N"
    return Job("site-usft-m-similarity", rows_of(pts, local), rows_of(pts, ref, use=use),
               {"model": "similarity", "measured_units": "usft", "reference_units": "m",
                "units": "m", "tolerance": 0.04})


def site_calibration_hv_job():
    """The bundled GNSS site calibration (examples/site_*.csv) with two points in the
    horizontal adjustment only (Use H), one in the vertical only (V) and a check point
    (N), an inclined plane and a vertical tolerance."""
    gnss = engine.read_points(EXAMPLES / "site_gnss.csv")
    grid = engine.read_points(EXAMPLES / "site_grid.csv")
    use = ["Y", "H", "Y", "V", "Y", "Y", "H", "N"]
    return Job("site-calibration-h-v-marks", rows_of(gnss.names, gnss.coords),
               rows_of(grid.names, grid.coords, use=use),
               {"model": "site", "measured_crs": "EPSG:4937", "projection": "EPSG:25832",
                "vertical": "plane", "units": "m", "v_tolerance": 0.05, "h_tolerance": 0.02})


def site_calibration_usft_job():
    """A state-plane site calibration in US survey feet (EPSG:2236, made with PROJ, 6 mm of
    noise), a point in the horizontal adjustment only and one in the vertical only, a
    check point, an offset-only vertical adjustment and tolerances in US feet."""
    from test_site_feet import _florida

    gnss, grid = _florida(n=9, seed=7)
    rng = np.random.default_rng(8)
    noisy = grid.coords + rng.normal(0.0, 0.006 / US_FT, grid.coords.shape)
    use = ["Y", "Y", "H", "Y", "V", "Y", "Y", "N", "Y"]
    return Job("site-calibration-usft-h-v", rows_of(gnss.names, gnss.coords),
               rows_of(grid.names, noisy, use=use),
               {"model": "site", "measured_crs": "EPSG:6319", "projection": "EPSG:2236",
                "vertical": "shift", "reference_units": "usft", "h_tolerance": 0.06,
                "v_tolerance": 0.08})


def corpus() -> list[Job]:
    jobs = []
    table1 = [engine.read_points(EXAMPLES / f"seed1_{k}.csv") for k in ("measured", "reference")]
    jobs.append(Job("table1-rigid-mm", *[rows_of(p.names, p.coords) for p in table1],
                    {"model": "rigid", "units": "mm"}))
    jobs.append(site_job())
    jobs.append(site_calibration_hv_job())
    jobs.append(site_calibration_usft_job())

    ref, rng = site(9, 21)
    A = Transform([[1.0002, 0.0003, -0.0001], [-0.0002, 0.9997, 0.0004], [0.0001, 0.0, 1.0001]],
                  [3.0, -4.0, 1.5])
    local = measured_of(A, ref, rng, 0.002) * 1000.0  # in mm
    jobs.append(Job("affine-mm-m", rows_of(names(9), local), rows_of(names(9), ref),
                    {"model": "affine", "measured_units": "mm", "reference_units": "m",
                     "units": "m"}))

    ref, rng = site(6, 31)
    shift = SimilarityTransform.from_helmert(0.42, -0.17, 0.05, 0, 0, 0, 0)
    jobs.append(Job("translation-check-point", rows_of(names(6), measured_of(shift, ref, rng,
                                                                             0.004),
                                                       use=["Y", "Y", "Y", "Y", "Y", "N"]),
                    rows_of(names(6), ref), {"model": "translation", "units": "m"}))

    ref, rng = site(7, 41)
    plane = Helmert2DTransform(1.00004, 33.0, 120.0, -80.0)
    jobs.append(Job("helmert2d-ft-m", rows_of(names(7), measured_of(plane, ref, rng, 0.003,
                                                                    0.3048)),
                    rows_of(names(7), ref), {"model": "helmert2d", "measured_units": "ft",
                                             "reference_units": "m", "units": "m"}))

    ref, rng = site(8, 51)
    T = SimilarityTransform.from_helmert(5.0, -3.0, 1.0, 2.0, -1.5, 30.0, 12.0)
    sig = rng.uniform(0.002, 0.01, 8)
    local = T.inverse().apply(ref) + rng.normal(0.0, 1.0, (8, 3)) * sig[:, None]
    jobs.append(Job("similarity-point-sigmas", rows_of(names(8), local, sigmas=sig,
                                                       kind="point"),
                    rows_of(names(8), ref), {"model": "similarity", "units": "m",
                                             "angles": "arcsec"}))

    ref, rng = site(8, 61)
    T = SimilarityTransform.from_helmert(-2.0, 7.0, 0.3, 0, 0, 900.0, 0.0)
    axis_sig = np.column_stack([rng.uniform(0.002, 0.004, 8)] * 2 + [rng.uniform(0.01, 0.02, 8)])
    local = T.inverse().apply(ref) + rng.normal(0.0, 1.0, (8, 3)) * axis_sig
    jobs.append(Job("rigid-axis-sigmas-locked", rows_of(names(8), local, sigmas=axis_sig,
                                                        kind="axis"),
                    rows_of(names(8), ref), {"model": "rigid", "lock": "rx, ry",
                                             "units": "m"}))

    ref, rng = site(10, 71, spread=60.0)
    T = SimilarityTransform.from_helmert(4.0, 9.0, -0.5, 0, 0, 2000.0, 0.0)
    local = measured_of(T, ref, rng, 0.002)
    m_names = names(10)
    for k in (3, 5, 6, 8):
        m_names[k] = f"S{k}"  # found by distance, not by name
    jobs.append(Job("rigid-distance-known", rows_of(m_names, local), rows_of(names(10), ref),
                    {"model": "rigid", "matching": "distance", "known": "S3=P4",
                     "units": "m"}))

    ref, rng = site(9, 81, spread=40.0)
    T = SimilarityTransform.from_helmert(1.0, 2.0, 0.5, 0, 0, 40000.0, 0.0)
    local = measured_of(T, ref, rng, 0.001)
    order = rng.permutation(9)
    jobs.append(Job("rigid-free", rows_of([f"q{k}" for k in range(9)], local[order]),
                    rows_of(names(9), ref), {"model": "rigid", "matching": "free",
                                             "units": "m"}))

    ref, rng = site(10, 91)
    T = SimilarityTransform.from_helmert(0.5, -0.5, 0.2, 1.0, 1.0, 20.0, 5.0)
    local = measured_of(T, ref, rng, 0.002)
    local[4] += [0.3, -0.2, 0.1]
    jobs.append(Job("similarity-robust-huber", rows_of(names(10), local), rows_of(names(10), ref),
                    {"model": "similarity", "robust": "huber", "units": "m"}))

    ref, rng = site(8, 101)
    T = SimilarityTransform.from_helmert(2.0, 1.0, 0.0, 0, 0, 300.0, 0.0)
    local = measured_of(T, ref, rng, 0.002)
    m_names = names(8)
    m_names[2] = "p3"  # the reference has P3: a near miss, not paired by name
    m_names[5] = "P06"  # the reference has P6
    jobs.append(Job("rigid-near-miss-names", rows_of(m_names, local), rows_of(names(8), ref),
                    {"model": "rigid", "units": "m"}))

    ref, rng = site(8, 111)
    T = SimilarityTransform.from_helmert(2.0, 1.0, 0.0, 0, 0, 300.0, 0.0)
    local = measured_of(T, ref, rng, 0.002)
    jobs.append(Job("rigid-ignore-case-lsq", rows_of([n.lower() for n in names(8)], local),
                    rows_of(names(8), ref), {"model": "rigid", "ignore_case": True,
                                             "solver": "lsq", "units": "m"}))

    ref, rng = site(8, 121)
    T = SimilarityTransform.from_helmert(10.0, 20.0, 0.0, 0, 0, 60.0, 0.0)
    local = measured_of(T, ref, rng, 0.002)
    jobs.append(Job("similarity-fixed-scale-sigma0", rows_of(names(8), local),
                    rows_of(names(8), ref),
                    {"model": "similarity", "fixed_scale": 1.0, "sigma0": 0.002,
                     "convention": "coordinate_frame", "units": "m"}))

    ref, rng = site(6, 131)
    T = SimilarityTransform.from_helmert(5.0, -3.0, 0.5, 0, 0, 15.0, 0.0)
    commented = [row + [title] for row, title in zip(
        rows_of(names(6), measured_of(T, ref, rng, 0.002)),
        ["comment", "pillar", "nail", None, "bolt", "reset", "nail"])]
    jobs.append(Job("rigid-comment-column", commented, rows_of(names(6), ref),
                    {"model": "rigid", "units": "m"}))
    jobs += verdict_jobs()
    return jobs


def verdict_jobs() -> list[Job]:
    """Jobs whose verdict rests on the statistical tests: a blunder that data snooping
    flags, sigmas that the global test rejects, and the blunder left out
    (``outliers = exclude``)."""
    ref, rng = site(9, 141)
    T = SimilarityTransform.from_helmert(3.0, -2.0, 0.4, 0, 0, 120.0, 0.0)
    local = measured_of(T, ref, rng, 0.002)
    local[3] += [0.0, 0.04, 0.03]  # 5 cm at P4
    blunder = (rows_of(names(9), local), rows_of(names(9), ref))
    ref, rng = site(8, 151)
    sig = np.full(8, 0.02)  # stated 2 cm, scattered 1 mm: the global test rejects
    local = T.inverse().apply(ref) + rng.normal(0.0, 0.001, (8, 3))
    return [Job("rigid-flagged-outlier", *blunder, {"model": "rigid", "units": "m"}),
            Job("rigid-global-test-rejected", rows_of(names(8), local, sigmas=sig,
                                                      kind="point"),
                rows_of(names(8), ref), {"model": "rigid", "units": "m"}),
            Job("rigid-outliers-exclude", *blunder, {"model": "rigid", "units": "m",
                                                     "outliers": "exclude"})]


def write_job(job: Job, path):
    """The job as a template workbook (filled from its tables, its Settings set)."""
    settings = validated(job.settings)
    save_workbook(build_template(measured=job.measured, reference=job.reference,
                                 settings=settings), path)
    return path
