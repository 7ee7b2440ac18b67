"""What a job's input holds, whatever it was read from: a workbook, an open book in Excel,
or a pair of point files. No spreadsheet library is needed here.

Examples
--------
>>> settings_from(lambda name: ("rigid", "Settings", 2) if name == "cf_model" else None,
...               "job.xlsx")["model"]
'rigid'
"""
from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

from .. import engine
from ..engine.errors import InputError
from ..engine.units import unit_name
from .settings import BY_NAME as SETTING_BY_NAME
from .settings import defaults as default_settings

MEASURED, REFERENCE = TABLE_NAMES = ("Measured", "Reference")


@dataclass
class InputBook:
    """What a template workbook holds.

    Attributes
    ----------
    measured, reference : PointSet
        The points marked for use (Use = Y or blank).
    measured_all, reference_all : PointSet
        Every point of each table (those marked N included).
    settings : dict
        Setting name -> validated value (see :mod:`coordfit.excel_addin.settings`).
    path : Path or None
    raw : dict
        Table name -> its rows of cells, for the report's copies of the inputs.
    notes : list of str
        Rows that were not read (a Total row, rows below a table) and why.
    """

    measured: engine.PointSet
    reference: engine.PointSet
    measured_all: engine.PointSet
    reference_all: engine.PointSet
    settings: dict
    path: Path | None  # None for the tables of an open workbook (the live script)
    raw: dict = field(default_factory=dict)
    notes: list = field(default_factory=list)


def book_of_tables(tables: Mapping[str, tuple[engine.PointSet, engine.PointSet]],
                   settings: dict, *, path: Path | None = None, raw: dict | None = None,
                   notes: list[str] | None = None) -> InputBook:
    """An InputBook from ``tables``: table name -> (points marked for use, every point)."""
    return InputBook(measured=tables[MEASURED][0], reference=tables[REFERENCE][0],
                     measured_all=tables[MEASURED][1], reference_all=tables[REFERENCE][1],
                     settings=settings, path=path, raw=raw or {}, notes=notes or [])


def table_unit(settings: dict, table_name: str) -> str | None:
    """The unit of a table as the settings give it (a table without its own unit is in
    the other's; the results label counts when it names a unit), or None."""
    own, other = (("measured_units", "reference_units") if table_name == MEASURED else
                  ("reference_units", "measured_units"))
    unit = settings.get(own) or settings.get(other)
    if unit:
        return unit
    try:
        return unit_name(settings.get("units"))
    except InputError:  # a label that is no unit coordfit knows ("m a.s.l.")
        return None


def settings_from(lookup: Callable[[str], tuple[object, str, int] | None], label: str
                  ) -> dict:
    """Validated settings; ``lookup(defined_name)`` gives (value, sheet, row) or None."""
    settings = default_settings()
    for name, setting in SETTING_BY_NAME.items():
        found = lookup(f"cf_{name}")
        if found is None:
            continue
        value, sheet, row = found
        try:
            settings[name] = setting.parse(value)
        except InputError as exc:
            raise InputError(exc.reason, source=f"{label}, sheet {sheet}", row=row,
                             column="Value") from None
    return settings


