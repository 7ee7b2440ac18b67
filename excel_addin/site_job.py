"""The site calibration's job: settings to :func:`coordfit.engine.site.fit_site`, check
points, units.

:mod:`coordfit.excel_addin.jobs` sends every job with ``model = site`` here, so the
command line, the report, the functions and the live script get the one answer.

Examples
--------
>>> from coordfit.excel_addin.settings import validated
>>> is_site(validated({"model": "site"})), is_site(validated({"model": "rigid"}))
(True, False)
>>> checked(validated({"model": "site"}))
Traceback (most recent call last):
...
coordfit.engine.errors.InputError: the site model calibrates geographic GNSS points onto a grid: ...
"""
from __future__ import annotations

import time
from collections.abc import Sequence
from typing import TYPE_CHECKING

from .. import engine
from ..engine.errors import InputError
from ..engine.units import GRID_UNITS
from .settings import fit_arguments

if TYPE_CHECKING:
    from ..engine.site.result import SiteResult

MATCHING = ("match", "known", "tolerance", "seed", "ignore_case")
HORIZONTAL = ("method", "use_weights", "convention", "outlier_threshold", "sigma0_apriori",
              "alpha", "alpha0", "beta0", "robust", "fixed_scale", "locked")


def is_site(settings: dict) -> bool:
    """Whether the job is a site calibration (a 3D model with a measured_crs is a fit
    between CRSs, :mod:`coordfit.excel_addin.jobs`)."""
    return settings.get("model") == "site"


def checked(settings: dict) -> dict:
    """The site settings after checking that they go together.

    Raises
    ------
    InputError
        Naming the settings.
    """
    if settings.get("reference_crs"):
        raise InputError(f"setting reference_crs is {settings['reference_crs']!r}: the site "
                         "model's reference is its grid, given by the setting projection; "
                         "leave reference_crs blank", hint=(("reference_crs", None),))
    if not settings.get("measured_crs"):
        raise InputError("the site model calibrates geographic GNSS points onto a grid: give "
                         "the measured table's CRS (setting measured_crs), e.g. EPSG:4937",
                         hint=(("measured_crs", "EPSG:4937"),))
    if settings.get("measured_units"):
        raise InputError(f"setting measured_units is {settings['measured_units']!r}: the site "
                         "model's measured table is in degrees and metres; leave it blank")
    # the grid's unit: reference_units, else units (the tables' unit, the measured one
    # being degrees)
    named = "reference_units" if settings.get("reference_units") else "units"
    if settings.get(named) not in (None, "", *GRID_UNITS):
        raise InputError(f"setting {named} is {settings[named]!r}: a site calibration's grid "
                         "is in metres (m), international feet (ft) or US survey feet (usft)",
                         hint=((named, None),))
    return _horizontal_checked(settings)


PLANE_LOCKABLE = ("tx", "ty", "rz")


def _horizontal_checked(settings: dict) -> dict:
    """The settings of the horizontal adjustment (a plane Helmert) in the site's words."""
    other = [p for p in (q.strip().lower() for q in settings.get("lock") or ()) if p
             and p not in PLANE_LOCKABLE]
    if other:
        raise InputError(f"setting lock has {', '.join(other)}: the site's horizontal "
                         "adjustment (the plane Helmert of the projected points onto the grid) "
                         "has only tx, ty and the rotation rz to lock, and the vertical "
                         "adjustment (offset and slopes) none; choose from tx, ty, rz or "
                         "leave lock blank")
    if settings.get("solver") in ("rodrigues", "iterative"):
        raise InputError(f"setting solver is {settings['solver']!r}: the site's horizontal "
                         "adjustment is a plane Helmert, which the svd or lsq solver "
                         "estimates", hint=(("solver", "svd"),))
    return settings


def _site_arguments(settings: dict) -> dict:
    return {"crs": settings["measured_crs"], "projection": settings.get("projection") or "local"}


def site_pairs(measured: engine.PointSet, reference: engine.PointSet,
               settings: dict) -> engine.Pairing:
    """The common points of a site job."""
    from ..engine.site.fit import site_pairs as pairs

    args = fit_arguments(checked(settings))
    return pairs(measured, reference, **_site_arguments(settings),
                 fixed_scale=args["fixed_scale"], locked=args["locked"],
                 units=site_units(settings), **{k: args[k] for k in MATCHING})


def site_units(settings: dict) -> dict:
    """A site job's units: latitude and longitude in degrees (heights in metres) measured,
    the grid's unit (metres unless set) reference and results."""
    grid = settings.get("reference_units") or settings.get("units") or "m"
    return {"measured": "deg", "reference": grid, "results": grid}


def fit_site_pairs(measured: engine.PointSet, reference: engine.PointSet,
                   pairing: engine.Pairing | None, settings: dict, *,
                   every: tuple[engine.PointSet, engine.PointSet] | None = None,
                   notes: Sequence[str] = ()) -> SiteResult:
    """The site fit of a job's common points (found here when ``pairing`` is None);
    ``every`` (every point of both tables) gives the result its check points, ``notes``
    (the readers') go with it."""
    from ..engine.site import fit_site

    args = fit_arguments(checked(settings))
    return fit_site(measured, reference, **_site_arguments(settings),
                    vertical=settings.get("vertical") or "plane",
                    geoid=settings.get("geoid") or None, pairing=pairing,
                    max_scale_ppm=settings.get("max_scale_ppm"),
                    max_slope_ppm=settings.get("max_slope_ppm"),
                    units=site_units(settings), every=every,
                    notes=notes, v_tolerance=settings.get("v_tolerance"),
                    **{k: args[k] for k in MATCHING + HORIZONTAL})


def run_site_job(measured: engine.PointSet, reference: engine.PointSet, settings: dict,
                 timings: dict | None = None, *, measured_all: engine.PointSet | None = None,
                 reference_all: engine.PointSet | None = None, notes: Sequence[str] = ()
                 ) -> SiteResult:
    """:func:`coordfit.excel_addin.jobs.run_job` for a site calibration."""
    t0 = time.perf_counter()
    every = None if measured_all is None or reference_all is None else (measured_all,
                                                                        reference_all)
    result = fit_site_pairs(measured, reference, None, settings, every=every, notes=notes)
    if timings is not None:
        timings["match"] = 0.0
        timings["fit"] = time.perf_counter() - t0
    return result
