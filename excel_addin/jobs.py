"""The application layer: one way from point sets and settings to a result, for every front end.

:func:`run_job` is what the command line, the report and batch writers, the
Excel functions and the live script call. :func:`describe` phrases an engine
error for a front end, turning its hints (the settings that would help) into
that front end's words: a flag on the command line, a setting in a
workbook, an argument of a function.

Examples
--------
>>> from coordfit import engine
>>> from coordfit.excel_addin.settings import validated
>>> a = engine.PointSet.from_array([[0, 0, 0], [10, 0, 0], [0, 10, 0], [0, 0, 10]], names="abcd")
>>> b = engine.PointSet.from_array(a.coords + 5.0, names="abcd")
>>> round(run_job(a, b, validated({"model": "rigid"})).rms, 12)
0.0
>>> err = engine.MatchError("use free matching", hint=(("matching", "free"),))
>>> describe(err, "cli"), describe(err, "workbook")
('use free matching (--match free)', 'use free matching (Settings: matching = free)')
"""
from __future__ import annotations

import contextlib
import dataclasses
import os
import time
import warnings
from collections.abc import Iterator, Sequence
from typing import TYPE_CHECKING

import numpy as np

from .. import engine
from ..engine.checkpoints import paired_check_points
from ..engine.errors import CoordfitError
from ..engine.fit import checked_request
from .settings import BY_NAME, fit_arguments, shown_value, unit_factor
from .site_job import fit_site_pairs, is_site, run_site_job, site_pairs

if TYPE_CHECKING:
    from .books import InputBook


def run_job(measured: engine.PointSet, reference: engine.PointSet, settings: dict,
            timings: dict | None = None, *, measured_all: engine.PointSet | None = None,
            reference_all: engine.PointSet | None = None,
            notes: Sequence[str] = ()) -> engine.FitResult:
    """Match and fit ``measured`` onto ``reference`` with validated ``settings``.

    The measured points are converted to the reference unit first (settings
    ``measured_units`` and ``reference_units``). Given every point of both tables
    (``measured_all``, ``reference_all``: those marked Use = N included), the
    result carries the check points. ``notes`` are what the readers of the tables
    said (columns or rows not read): the result carries them, so every front end
    shows them. ``timings``, when given, receives the seconds spent matching and
    fitting.
    """
    points_to_fit(measured, reference, measured_all, reference_all)
    if is_site(settings):
        site = run_site_job(measured, reference, settings, timings, measured_all=measured_all,
                            reference_all=reference_all, notes=notes)
        if settings.get("outliers") == "exclude" and site.outliers.any():
            every = None if measured_all is None or reference_all is None else (measured_all,
                                                                                reference_all)
            return without_outliers(site, measured, reference, site_pairing(site, measured,
                                                                             reference),
                                    settings, every, notes)
        return site
    t0 = time.perf_counter()
    measured, reference, measured_all, reference_all = tables_in_frame(
        settings, measured, reference, measured_all, reference_all)
    pairing = job_pairs(measured, reference, settings)
    t1 = time.perf_counter()
    every = None if measured_all is None or reference_all is None else (measured_all,
                                                                        reference_all)
    result = fit_pairs(measured, reference, pairing, settings, every=every, notes=notes)
    if settings.get("outliers") == "exclude" and result.outliers.any():
        result = without_outliers(result, measured, reference, pairing, settings, every, notes)
    if timings is not None:
        timings["match"] = t1 - t0
        timings["fit"] = time.perf_counter() - t1
    return result


def without_outliers(result: engine.FitResult, measured: engine.PointSet,
                     reference: engine.PointSet, pairing: engine.Pairing, settings: dict,
                     every: tuple | None, notes: Sequence[str]) -> engine.FitResult:
    """``outliers = exclude``: the fit of ``pairing`` without the pairs ``result`` flags
    (the final round of data snooping), with those points as check points under it and
    a warning naming each.

    Examples
    --------
    >>> from coordfit import engine
    >>> from coordfit.excel_addin.settings import validated
    >>> import numpy as np
    >>> a = engine.PointSet.from_array(np.array([[0, 0, 0], [10, 0, 0], [0, 10, 0], [0, 0, 10],
    ...                                          [10, 10, 0], [10, 0, 10], [0, 10, 10]], float),
    ...                                "abcdefg")
    >>> b = engine.PointSet.from_array(a.coords + np.array([[0, 0, 0.5]] + [[0, 0, 0]] * 6),
    ...                                a.names)
    >>> r = run_job(a, b, validated({"model": "rigid", "outliers": "exclude"}))
    >>> r.excluded, r.n_common, r.check.target_names, round(float(r.check.ds[0]), 6)
    (('a',), 6, ('a',), 0.5)
    """
    keep = ~np.asarray(result.outliers, dtype=bool)
    si, ti = pairing.source_index[keep], pairing.target_index[keep]
    reduced = engine.Pairing(source_index=si, target_index=ti,
                             how=[h for h, k in zip(pairing.how, keep) if k],
                             unmatched_source=list(pairing.unmatched_source),
                             unmatched_target=list(pairing.unmatched_target),
                             mode=pairing.mode, notes=list(pairing.notes),
                             warnings=list(pairing.warnings))
    refit = fit_pairs(measured, reference, reduced, settings, every=every, notes=notes)
    out_s, out_t = pairing.source_index[~keep], pairing.target_index[~keep]
    dropped = measured.subset(out_s)
    if refit.frame is not None and refit.frame.converts:  # the points are in the fit's frame
        moved = engine.transformed(refit.transform, dropped.coords, label=measured.label)
    else:
        moved = refit.moved(refit.measured_points(dropped).coords, label=measured.label)
    dims = 2 if (refit.model == "helmert2d" or (refit.model == "site" and getattr(
        refit, "vertical_fit", None) is None)) else 3
    names = tuple(reference.names[i] for i in out_t)
    extra = paired_check_points(moved, reference.coords[out_t], dropped.names, names, dims=dims)
    warnings = [f"point {name} was flagged by the tests and left out of the fit "
                "(outliers = exclude): it is reported as a check point" for name in names]
    return dataclasses.replace(refit, check=refit.check.joined(extra), excluded=names,
                               warnings=[*refit.warnings, *warnings],
                               notes=[*refit.notes, f"outliers = exclude: the fit is the "
                                      f"final round of data snooping, without "
                                      f"{', '.join(names)}"])


def site_pairing(result: engine.FitResult, measured: engine.PointSet,
                 reference: engine.PointSet) -> engine.Pairing:
    """The pairs of a fitted job, by its source and target names (what a site job paired
    within its own fit)."""
    s_at = {n: i for i, n in enumerate(measured.names)}
    t_at = {n: i for i, n in enumerate(reference.names)}
    return engine.Pairing(source_index=np.array([s_at[n] for n in result.source_names],
                                                dtype=np.intp),
                          target_index=np.array([t_at[n] for n in result.target_names],
                                                dtype=np.intp),
                          how=list(result.how), unmatched_source=list(result.unmatched_source),
                          unmatched_target=list(result.unmatched_target), mode=result.match)


def points_to_fit(measured: engine.PointSet, reference: engine.PointSet,
                  measured_all: engine.PointSet | None,
                  reference_all: engine.PointSet | None) -> None:
    """Refuse a job whose Use column leaves nothing to fit: every point of a table marked
    Use = N, or every name the tables share marked N in one of them.

    Raises
    ------
    InputError
        Naming the table and what to do.
    """
    for used, every in ((measured, measured_all), (reference, reference_all)):
        if every is not None and len(every) and not len(used):
            raise engine.InputError(
                f"every point ({len(every)}) is marked Use = N, a check point, so none is left "
                "to fit the transformation: mark the points to fit Use = Y",
                source=every.label or None)
    if measured_all is None or reference_all is None:
        return
    if measured is measured_all and reference is reference_all:  # no point marked N
        return
    shared = set(measured_all.names) & set(reference_all.names)
    if shared and not set(measured.names) & set(reference.names) & shared:
        names = sorted(shared)
        shown = ", ".join(names[:5]) + (f" and {len(names) - 5} more" if len(names) > 5 else "")
        raise engine.InputError(
            f"the points whose names appear in both tables ({shown}) are each marked Use = N "
            "in one of them, so no common point is left to fit the transformation: mark the "
            "points to fit Use = Y in both tables")


def fit_book(book: InputBook, timings: dict | None = None) -> engine.FitResult:
    """Match and fit the points of an :class:`~coordfit.excel_addin.books.InputBook` (its readers'
    notes go with the result)."""
    return run_job(book.measured, book.reference, book.settings, timings,
                   measured_all=book.measured_all, reference_all=book.reference_all,
                   notes=book.notes)


@contextlib.contextmanager
def library_warnings_hidden() -> Iterator[None]:
    """Hide the libraries' warnings (openpyxl, numpy) unless ``COORDFIT_DEBUG`` is set:
    a user sees coordfit's own messages, a developer everything."""
    with warnings.catch_warnings():
        if not os.environ.get("COORDFIT_DEBUG"):
            warnings.simplefilter("ignore")
        yield


MATCHING_ARGUMENTS = ("match", "known", "tolerance", "seed")


def job_units(settings: dict) -> dict:
    """The tables' units of a job (unit names or None), as :func:`coordfit.engine.fit`
    takes them."""
    return {"measured": settings.get("measured_units") or None,
            "reference": settings.get("reference_units") or None,
            "results": settings.get("units") or None}


def job_pairs(measured: engine.PointSet, reference: engine.PointSet,
              settings: dict) -> engine.Pairing:
    """The common points of a job (the request is checked first, before any matching),
    found with the measured points in the reference unit."""
    if is_site(settings):
        return site_pairs(measured, reference, settings)
    args = fit_arguments(settings)
    spec = checked_request(args["model"], args["method"], args["convention"],
                           fixed_scale=args["fixed_scale"], locked=args["locked"])
    return engine.find_pairs(measured.scaled(unit_factor(settings)), reference, args["match"],
                             spec=spec, known=args["known"], tolerance=args["tolerance"],
                             seed=args["seed"], ignore_case=args["ignore_case"])


def fit_pairs(measured: engine.PointSet, reference: engine.PointSet, pairing: engine.Pairing,
              settings: dict, *, every: tuple | None = None,
              notes: Sequence[str] = ()) -> engine.FitResult:
    """The fit of a job's common points with every other setting; ``every`` (every point of
    both tables) gives the result its check points, ``notes`` (the readers') go with it.
    With ``measured_crs`` or ``reference_crs`` the points are in the fit's geocentric
    coordinates (:func:`tables_in_frame`)."""
    if is_site(settings):
        return fit_site_pairs(measured, reference, pairing, settings, every=every, notes=notes)
    args = fit_arguments(settings)
    return engine.fit(measured, reference, pairing=pairing, units=job_units(settings),
                      every=every, notes=notes, frame=job_frame(settings),
                      **{k: v for k, v in args.items() if k not in MATCHING_ARGUMENTS})


def job_frame(settings: dict) -> engine.Frame | None:
    """The frame of a 3D job with ``measured_crs`` or ``reference_crs`` (None without).

    Raises
    ------
    InputError
        Naming the setting: a CRS neither geographic nor geocentric, a plane model, a
        table's units set beside its CRS.
    """
    measured_crs = settings.get("measured_crs") or ""
    reference_crs = settings.get("reference_crs") or ""
    if not (measured_crs or reference_crs):
        return None
    given = (("measured_crs", measured_crs), ("reference_crs", reference_crs))
    name, value = next((n, v) for n, v in given if v)
    if settings.get("model") == "helmert2d":
        raise engine.InputError(f"setting {name} is {value!r}: the helmert2d model works on "
                                "plane coordinates; use a 3D model (similarity) for geographic "
                                "or geocentric points, or model = site to calibrate GNSS points "
                                "onto a grid", hint=(("model", "similarity"),))
    for crs, units in (("measured_crs", "measured_units"), ("reference_crs", "reference_units")):
        if settings.get(crs) and settings.get(units):
            raise engine.InputError(f"setting {units} is {settings[units]!r}: the table's CRS "
                                    f"(setting {crs}) states its units (degrees and metres); "
                                    f"leave {units} blank", hint=((units, None),))
    from ..engine.site.frames import frame_of  # PROJ: a job between CRSs only

    return frame_of(measured_crs, reference_crs)


def tables_in_frame(settings: dict, measured: engine.PointSet, reference: engine.PointSet,
                    measured_all: engine.PointSet | None = None,
                    reference_all: engine.PointSet | None = None) -> tuple:
    """The tables of a 3D job in the coordinates its fit runs in: with ``measured_crs`` or
    ``reference_crs``, geocentric (as given without).

    Raises
    ------
    InputError
        A table titled lat, lon without its CRS; a geographic measured table whose
        reference is neither given a CRS nor geocentric.

    Examples
    --------
    >>> from coordfit.excel_addin.settings import validated
    >>> ps = engine.PointSet.from_rows([["Name", "Lat", "Lon", "h"], ["a", 50.0, 8.0, 100.0]])
    >>> tables_in_frame(validated({}), ps, ps)
    Traceback (most recent call last):
    ...
    coordfit.engine.errors.InputError: the measured points' columns are titled latitude ...
    """
    frame = job_frame(settings)  # the settings' own faults first
    for ps, setting in ((measured, "measured_crs"), (reference, "reference_crs")):
        if ps.lat_lon_titled and not settings.get(setting):
            raise engine.InputError(
                f"the {setting.split('_')[0]} points' columns are titled latitude and "
                f"longitude, but setting {setting} is blank, so they would be fitted as plain "
                f"coordinates: set {setting} (e.g. EPSG:4937), or use model = site to "
                "calibrate GNSS points onto a grid", source=ps.label or None,
                hint=((setting, "EPSG:4937"),))
    if frame is None:
        return measured, reference, measured_all, reference_all
    from ..engine.site.frames import table_in_fit  # PROJ: a job between CRSs only

    def converted(ps, setting, steps):
        return None if ps is None else table_in_fit(ps, settings.get(setting) or "", setting,
                                                    steps)

    m, m_all = (converted(p, "measured_crs", frame.measured_steps)
                for p in (measured, measured_all))
    r, r_all = (converted(p, "reference_crs", frame.to_reference_steps)
                for p in (reference, reference_all))
    if frame.measured_steps and not frame.reference_crs and not engine.looks_geocentric(
            r.coords):
        raise engine.InputError(
            f"setting measured_crs is {frame.measured_crs!r}: the fit runs in geocentric "
            "coordinates, but the reference points are not geocentric (not all 6,300-6,400 km "
            "from the origin): give the reference table's CRS (setting reference_crs), or set "
            "model = site to calibrate GNSS points onto a grid", hint=(("model", "site"),))
    return m, r, m_all, r_all


def _cli_phrase(name: str, value) -> str:
    setting = BY_NAME[name]
    if setting.kind == "pairs":
        return f"{setting.flag} MEASURED=REFERENCE"
    if setting.kind == "bool":
        return setting.flag if value in (None, True) else f"--no-{setting.flag[2:]}"
    return f"{setting.flag} {value if value is not None else name.upper()}"


def _workbook_phrase(name: str, value) -> str:
    return f"Settings: {name}" + (f" = {shown_value(value)}" if value is not None else "")


def _function_phrase(name: str, value, arguments: dict) -> str:
    argument = arguments.get(name)
    if argument:
        return f"argument {argument}" + (f' = "{value}"' if value is not None else "")
    return f"settings range: {name}" + (f" = {shown_value(value)}" if value is not None
                                        else "")


def describe(exc: CoordfitError, front_end: str = "cli", *, arguments: dict | None = None) -> str:
    """The message of ``exc`` with its hints in the words of ``front_end``.

    Parameters
    ----------
    front_end : {"cli", "workbook", "function"}
    arguments : dict, optional
        For ``function``: setting name -> the function's own argument name.
    """
    text = str(exc)
    hints = getattr(exc, "hint", ())
    if not hints:
        return text
    if front_end == "cli":
        phrases = [_cli_phrase(n, v) for n, v in hints]
    elif front_end == "workbook":
        phrases = [_workbook_phrase(n, v) for n, v in hints]
    else:
        phrases = [_function_phrase(n, v, arguments or {}) for n, v in hints]
    return f"{text} ({', '.join(phrases)})"
