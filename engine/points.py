"""Point sets: names, an (n, 3) coordinate array and optional weights.

A :class:`PointSet` is built from an array, from rows as a spreadsheet range
delivers them (lists holding numbers, strings, ``None``), or from a CSV/TXT
file. Every value is validated on the way in, and a bad one raises
:class:`~coordfit.engine.errors.InputError` naming the source, row and column.

Examples
--------
>>> ps = PointSet.from_rows([["Name", "X", "Y", "Z"], ["A", 1, 2, 3], ["B", "4.5", 5, 6]])
>>> ps.names
('A', 'B')
>>> ps.coords[1]
array([4.5, 5. , 6. ])
"""
from __future__ import annotations

import datetime
import math
import numbers
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import InputError
from .name_index import NameIndex
from .units import UNIT_NAMES, factor, unit_name

AXES = ("x", "y", "z")

# Header spellings accepted for each column (compared case-insensitively).
# Largest coordinate magnitude accepted: far beyond any real coordinate (ECEF in
# micrometres is 6.4e12), and small enough that sums of weighted squares cannot overflow.
MAX_COORDINATE = 1e20
# Accepted range of a sigma (and 1 / sqrt of a weight), for the same reason.
SIGMA_RANGE = (1e-20, 1e20)

# The texts Excel shows for error cells (a formula that failed, a lookup that found nothing).
EXCEL_ERRORS = frozenset({"#N/A", "#VALUE!", "#REF!", "#DIV/0!", "#NUM!", "#NAME?", "#NULL!",
                          "#SPILL!", "#CALC!", "#GETTING_DATA", "#FIELD!", "#BLOCKED!",
                          "#CONNECT!", "#BUSY!", "#UNKNOWN!", "#N/A!"})

# Columns of a table without a header row, by position.
POSITIONAL = ("name", "x", "y", "z", "sigma")

_HEADER_ALIASES = {
    "name": {"name", "point", "pt", "id", "pointname", "point name", "station", "label"},
    # latitude first, as in EPSG's geographic CRSs (the site calibration's measured table)
    "x": {"x", "e", "east", "easting", "lat", "latitude"},
    "y": {"y", "n", "north", "northing", "lon", "long", "longitude"},
    "z": {"z", "h", "height", "elevation", "elev", "up"},
    "sigma": {"sigma", "sd", "std", "stddev", "std dev", "s"},
    "weight": {"weight", "w", "wt"},
    "sigma_x": {"sigma_x", "sx", "sigmax", "sd_x"},
    "sigma_y": {"sigma_y", "sy", "sigmay", "sd_y"},
    "sigma_z": {"sigma_z", "sz", "sigmaz", "sd_z"},
    # covariances of the coordinates (units squared), with sigma_x, sigma_y, sigma_z
    "sigma_xy": {"sigma_xy", "sxy", "sigmaxy", "cov_xy"},
    "sigma_xz": {"sigma_xz", "sxz", "sigmaxz", "cov_xz"},
    "sigma_yz": {"sigma_yz", "syz", "sigmayz", "cov_yz"},
    "use": {"use", "used", "use y/n", "in fit"},
}
PER_AXIS = ("sigma_x", "sigma_y", "sigma_z")
# the titles of x and y that make them latitude and longitude (``PointSet.lat_lon_titled``)
LATITUDE_TITLES = frozenset({"lat", "latitude"})
LONGITUDE_TITLES = frozenset({"lon", "long", "longitude"})
# the units a latitude or longitude column may be titled in (``Lat [deg]``)
ANGLE_UNITS = frozenset({"deg", "degree", "degrees", "°", "dd"})
# the titles of x and y that make them grid easting and northing (``PointSet.grid_titled``)
EASTING_TITLES = frozenset({"e", "east", "easting"})
NORTHING_TITLES = frozenset({"n", "north", "northing"})
COVARIANCES = {"sigma_xy": (0, 1), "sigma_xz": (0, 2), "sigma_yz": (1, 2)}
# columns whose title may carry a length unit in brackets (``Sigma [mm]``, ``X (m)``)
UNIT_COLUMNS = frozenset(AXES) | {"sigma", *PER_AXIS}
# a title, then an optional unit or remark in brackets, then an optional ? or :
_TITLE = re.compile(r"^(?P<title>.*?)\s*(?:[\[(](?P<unit>[^\])]*)[\])])?\s*[?:]?\Z", re.S)
# the texts a Use cell may hold, as the mark they stand for: Y (or blank) uses the point,
# N keeps it out of the fit; H and V put it in a site calibration's horizontal or vertical
# adjustment alone (Trimble's use flags)
USE_WORDS = {"": "Y", "y": "Y", "yes": "Y", "true": "Y", "1": "Y",
             "n": "N", "no": "N", "false": "N", "0": "N",
             "h": "H", "horizontal": "H", "v": "V", "vertical": "V"}
# what the marks of a used point say, for messages
USE_MARKS = {"Y": "both adjustments", "H": "horizontal only", "V": "vertical only"}


@dataclass(frozen=True)
class PointSet:
    """Named 3D points with optional per-point weights.

    Parameters
    ----------
    names : tuple of str
        Unique point names.
    coords : ndarray, shape (n, 3)
        Coordinates in the user's unit.
    weights : ndarray, shape (n,) or (n, 3), optional
        Relative weights (``1 / sigma**2`` when built from sigmas), one per
        point or one per coordinate (sigma_x, sigma_y, sigma_z). ``None``
        means equal weights.
    label : str
        Where the points came from (file, sheet), used in messages.
    rows : tuple of int
        The row (line) number of each point in its source, for messages.
    from_sigmas : bool
        The weights are ``1 / sigma**2`` of stated sigmas (absolute: the a-priori
        sigma0 is then 1), not relative weights.
    covariance : ndarray, shape (n, 3, 3), optional
        Full covariance of each point when it has covariances as well as sigmas
        (``sigma_xy, sigma_xz, sigma_yz``); the weights are then ``1 / sigma_x**2``, ...
    lat_lon_titled : bool
        x and y were read from columns titled latitude and longitude (``lat``, ``lon``,
        ...): x is the latitude and y the longitude, in whichever order the columns
        stood; a CRS that holds longitude first needs them swapped.
    grid_titled : bool
        x and y were read from columns titled easting and northing (``E``, ``N``, ...).
    uses : tuple of str
        Each point's Use mark: ``Y`` (every coordinate counts), ``H`` (a site
        calibration's horizontal adjustment only) or ``V`` (its vertical one only);
        empty when every point is ``Y``.

    Examples
    --------
    >>> ps = PointSet.from_array([[0, 0, 0], [1, 0, 0]], names=["a", "b"])
    >>> len(ps), ps.index("b")
    (2, 1)
    """

    names: tuple
    coords: np.ndarray
    weights: np.ndarray | None = None
    label: str = ""
    rows: tuple = field(default=())
    from_sigmas: bool = False
    covariance: np.ndarray | None = None
    lat_lon_titled: bool = False
    grid_titled: bool = False
    uses: tuple = ()

    def __post_init__(self):
        coords = np.asarray(self.coords, dtype=float)
        if coords.ndim != 2 or coords.shape[1] != 3:
            raise InputError(f"expected an (n, 3) coordinate array, got shape {coords.shape}",
                             source=self.label or None)
        object.__setattr__(self, "coords", coords)
        object.__setattr__(self, "names", tuple(map(str, self.names)))
        if len(self.names) != len(coords):
            raise InputError(f"{len(self.names)} names for {len(coords)} points",
                             source=self.label or None)
        if not self.rows:
            object.__setattr__(self, "rows", tuple(range(1, len(coords) + 1)))
        if self.weights is not None:
            w = np.asarray(self.weights, dtype=float)
            if w.shape not in ((len(coords),), (len(coords), 3)):
                raise InputError(f"expected {len(coords)} weights, got shape {w.shape}",
                                 source=self.label or None)
            object.__setattr__(self, "weights", w)
        if self.covariance is not None:
            object.__setattr__(self, "covariance", _checked_covariance(self))
        if self.uses and set(self.uses) <= {"Y"}:
            object.__setattr__(self, "uses", ())
        if self.uses and len(self.uses) != len(coords):
            raise InputError(f"{len(self.uses)} Use marks for {len(coords)} points",
                             source=self.label or None)
        _check_finite(self)
        _check_unique_names(self)

    @property
    def variances(self) -> NDArray[np.float64] | None:
        """Per-point variances (sigma²) when the weights come from stated sigmas, else None:
        (n,), per axis (n, 3), or the full covariances (n, 3, 3) when the points have them."""
        if not self.from_sigmas or self.weights is None:
            return None
        return self.covariance if self.covariance is not None else 1.0 / self.weights

    @property
    def point_covariance(self) -> NDArray[np.float64] | None:
        """The 3x3 covariance of each point (n, 3, 3) from its sigmas or covariances (relative
        ones from weights), or None without weights."""
        if self.covariance is not None:
            return self.covariance
        if self.weights is None:
            return None
        v = 1.0 / self.weights
        if v.ndim == 1:
            v = np.repeat(v[:, None], 3, axis=1)
        out = np.zeros((len(v), 3, 3))
        out[:, [0, 1, 2], [0, 1, 2]] = v
        return out

    def __len__(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        """Position of the point called ``name``."""
        position = self.name_index.position(name)
        if position < 0:
            raise KeyError(f"no point named {name!r} in {self.label or 'the point set'}")
        return position

    @property
    def name_index(self) -> NameIndex:
        """The names hashed and sorted, for duplicate checks and joins (built once)."""
        cached = self.__dict__.get("_name_index")
        if cached is None:
            cached = NameIndex.of(self.names)
            object.__setattr__(self, "_name_index", cached)
        return cached

    def __getstate__(self) -> dict:
        # string hashes differ between processes: the name index is rebuilt, not pickled
        return {k: v for k, v in self.__dict__.items() if k != "_name_index"}

    def subset(self, indices: Sequence[int]) -> PointSet:
        """The points at ``indices``, in that order."""
        idx = np.asarray(indices, dtype=int)
        return PointSet(
            names=tuple(self.names[i] for i in idx),
            coords=self.coords[idx],
            weights=None if self.weights is None else self.weights[idx],
            label=self.label,
            rows=tuple(self.rows[i] for i in idx),
            from_sigmas=self.from_sigmas,
            covariance=None if self.covariance is None else self.covariance[idx],
            lat_lon_titled=self.lat_lon_titled, grid_titled=self.grid_titled,
            uses=tuple(self.uses[i] for i in idx) if self.uses else (),
        )

    def use_of(self, k: int) -> str:
        """The Use mark of point ``k``: Y, H or V.

        Examples
        --------
        >>> PointSet.from_array(np.zeros((2, 3))).use_of(1)
        'Y'
        """
        return self.uses[k] if self.uses else "Y"

    def scaled(self, factor: float) -> PointSet:
        """The same points in another unit: coordinates times ``factor``, and weights
        (1 / sigma^2) divided by its square.

        Examples
        --------
        >>> PointSet.from_array([[1000.0, 0, 0]], sigmas=[2.0]).scaled(1e-3).coords
        array([[1., 0., 0.]])
        """
        if factor == 1.0:
            return self
        return PointSet(names=self.names, coords=self.coords * factor,
                        weights=None if self.weights is None else self.weights / factor ** 2,
                        label=self.label, rows=self.rows, from_sigmas=self.from_sigmas,
                        covariance=None if self.covariance is None
                        else self.covariance * factor ** 2, lat_lon_titled=self.lat_lon_titled,
                        grid_titled=self.grid_titled, uses=self.uses)

    # ------------------------------------------------------------------ builders
    @classmethod
    def from_array(cls, coords: ArrayLike, names: Iterable | None = None,
                   weights: ArrayLike | None = None, label: str = "",
                   sigmas: ArrayLike | None = None, covariances: ArrayLike | None = None
                   ) -> PointSet:
        """Build from an (n, 3) array; names default to ``P1 .. Pn``; ``sigmas`` (one per
        point) give absolute weights ``1 / sigma**2``, ``weights`` relative ones;
        ``covariances`` (n, 3, 3) give each point's full covariance (absolute).

        Examples
        --------
        >>> PointSet.from_array(np.zeros((2, 3))).names
        ('P1', 'P2')
        """
        coords = np.asarray(coords, dtype=float)
        if names is None:
            names = [f"P{i + 1}" for i in range(len(coords))]
        if covariances is not None:
            covariances = np.asarray(covariances, dtype=float)
            sigmas = np.sqrt(np.abs(np.einsum("kii->ki", covariances)))
        if sigmas is not None:  # one per point, or (n, 3) per axis
            weights = 1.0 / np.asarray(sigmas, dtype=float) ** 2
        return cls(names=tuple(names), coords=coords, weights=weights, label=label,  # type: ignore[arg-type]  # __post_init__ makes it an array
                   from_sigmas=sigmas is not None, covariance=covariances)

    @classmethod
    def from_rows(cls, rows: Sequence[Sequence[Any]], *, label: str = "",
                  first_row: int = 1, blank_rows: str = "error", decimal: str = ".",
                  columns: dict | None = None, header: bool | None = None,
                  max_fields: int | None = None, separator: str = "",
                  unit: str | None = None, notes: list | None = None) -> PointSet:
        """Build from rows of cells: ``name, x, y, z[, sigma | weight]``.

        Parameters
        ----------
        rows : sequence of sequences
            Cells as a spreadsheet range or CSV reader delivers them: numbers,
            strings, ``None`` or ``""`` for blanks. An optional first row of
            column titles is recognised (Name, X, Y, Z, Sigma, Weight, and
            common synonyms such as Easting/Northing/Height).
        label : str
            Name of the file or sheet, used in messages.
        first_row : int
            Row number of ``rows[0]`` as the user sees it.
        blank_rows : {"error", "skip"}
            Blank rows at the end are always ignored (a table sized larger
            than its data). A blank row followed by more data is an error with
            ``"error"`` (a spreadsheet table should be contiguous) and is
            skipped with ``"skip"`` (blank lines in a text file).
        decimal : {".", ","}
            ``","`` accepts a decimal comma (as well as a point) in numbers
            given as text.
        columns : dict, optional
            Column positions (``name``, ``x``, ``y``, ``z``, optional
            ``sigma`` / ``weight``) decided by the caller; ``header`` then
            says whether ``rows[0]`` is a header row.
        max_fields : int, optional
            Without a header row, refuse rows with more fields than this;
            with one, rows with more fields than the header (a text file
            whose fields do not line up).
        separator : str
            How the fields of a text file are separated, for messages
            (``"comma"`` adds the decimal-comma hint).
        unit : str, optional
            The table's length unit when known elsewhere (a setting). A unit in a
            column title (``X [m]``, ``Sigma [mm]``) is checked against it; sigmas
            titled with another unit than the coordinates' are converted to theirs.
        notes : list, optional
            Receives a line for each titled column that is not read.

        Returns
        -------
        PointSet

        Raises
        ------
        InputError
            On a non-numeric, missing or non-finite coordinate, an Excel
            error cell, a date where a number belongs, a missing or duplicate
            name, a bad sigma, a Sigma column filled on some rows only, both a
            Sigma and a Weight column, a unit in a title that disagrees, a row
            with too many fields, an unrecognised header, or an empty table.

        Examples
        --------
        >>> PointSet.from_rows([["p1", "1,5", "2", "3"]], decimal=",").coords
        array([[1.5, 2. , 3. ]])
        """
        rows = [r if r is not None else () for r in rows]  # read, never changed
        last = next((i for i in range(len(rows) - 1, -1, -1) if not _is_blank_row(rows[i])),
                    -1)
        rows = rows[: last + 1]
        if not rows:
            raise InputError("the table holds no points: enter name, x, y, z in each row",
                             source=label or None)
        # text files: comment and blank lines before the header or the first point
        lead = next(i for i, r in enumerate(rows) if not _is_blank_row(r)) \
            if blank_rows == "skip" else 0
        if columns is None:
            columns, start = column_layout(rows[lead], label=label, row=first_row + lead)
        else:
            start = 1 if header else 0
        start += lead
        has_header = start > lead
        width_limit = (max_fields if not has_header else
                       (_used_width(rows[lead]) if max_fields else None))
        weights: list[float | list[float | None] | None]  # per point: one, per axis, or none
        names, coords, weights, line_numbers = [], [], [], []
        if "weight" in columns and "sigma" in columns:
            raise InputError("the table has both a Sigma and a Weight column: keep one of them "
                             "(a weight is 1 / sigma^2)", source=label or None,
                             row=first_row + lead)
        sigma_factor, covariance_factor = (
            _title_units(rows[lead], columns, unit, label, first_row + lead, notes)
            if has_header else (1.0, 1.0))
        weight_key = "weight" if "weight" in columns else "sigma" if "sigma" in columns else None
        per_axis = [k for k in PER_AXIS if k in columns]
        if per_axis and (weight_key or len(per_axis) < 3):
            raise InputError(
                "give either one Sigma per point or all three of sigma_x, sigma_y, sigma_z "
                f"(the header has {', '.join(([weight_key] if weight_key else []) + per_axis)})",
                source=label or None, row=first_row + lead)
        covariance_keys = [k for k in COVARIANCES if k in columns]
        if covariance_keys and len(per_axis) < 3:
            raise InputError(
                f"the covariance column{'s' if len(covariance_keys) > 1 else ''} "
                f"{', '.join(covariance_keys)} need{'' if len(covariance_keys) > 1 else 's'} "
                "sigma_x, sigma_y and sigma_z as well: "
                "add those columns", source=label or None, row=first_row + lead)
        covariances = []
        # the usual table holds plain numbers only: read its coordinates in one go; any
        # other cell sends the coordinates through the cell-by-cell reader and its messages
        plain = _plain_numbers(rows[start:], [columns[a] for a in AXES])
        for offset, row in enumerate(rows[start:], start=start):
            line = first_row + offset
            if _is_blank_row(row):
                if blank_rows == "skip":
                    continue
                raise InputError(
                    "the row is blank but more points follow: delete the blank row "
                    "or move the points below it up", source=label or None, row=line)
            if width_limit is not None:
                _check_width(row, width_limit, has_header, separator, label, line)
            names.append(_read_name(row, columns["name"], label, line))
            if plain is None:
                coords.append([_read_number(row, columns[a], a.upper(), label, line, decimal)
                               for a in AXES])
            if weight_key is not None:
                weights.append(_read_weight(row, columns[weight_key], weight_key, label, line,
                                            decimal))
            elif per_axis:
                axis_w = [_read_weight(row, columns[k], k, label, line, decimal)
                          for k in PER_AXIS]
                if any(v is None for v in axis_w) and not all(v is None for v in axis_w):
                    blank = PER_AXIS[[v is None for v in axis_w].index(True)]
                    raise InputError(f"the {blank} is blank, but the other sigmas of the point "
                                     "are given: give all three of sigma_x, sigma_y, sigma_z, "
                                     "or none", source=label or None, row=line, column=blank)
                weights.append(None if axis_w[0] is None else axis_w)
                if covariance_keys:
                    covariances.append(_read_covariances(row, columns, covariance_keys,
                                                         axis_w, label, line, decimal))
            line_numbers.append(line)
        if not names:
            raise InputError("the table has a header but no points below it", source=label or None)
        if weight_key != "weight":  # a blank relative weight is 1, as documented
            _check_filled(weights, line_numbers, weight_key or "sigma_x", label)
        w = None
        if weight_key is not None and any(v is not None for v in weights):
            w = np.array([1.0 if v is None else v for v in weights]) / sigma_factor ** 2
        elif per_axis and any(v is not None for v in weights):
            w = np.array(weights) / sigma_factor ** 2
        covariance = None
        if w is not None and w.ndim == 2 and any(c for c in covariances):
            covariance = np.zeros((len(w), 3, 3))
            covariance[:, [0, 1, 2], [0, 1, 2]] = 1.0 / w
            for k, pairs in enumerate(covariances):
                for (i, j), value in pairs:
                    covariance[k, i, j] = covariance[k, j, i] = value * covariance_factor
        return cls(names=tuple(names), coords=plain if plain is not None else
                   np.array(coords, dtype=float), weights=w,
                   label=label, rows=tuple(line_numbers),
                   from_sigmas=w is not None and weight_key != "weight", covariance=covariance,
                   lat_lon_titled=has_header and _titled(rows[lead], columns, LATITUDE_TITLES,
                                                         LONGITUDE_TITLES),
                   grid_titled=has_header and _titled(rows[lead], columns, EASTING_TITLES,
                                                      NORTHING_TITLES))


# ---------------------------------------------------------------------- helpers
def _plain_numbers(rows, positions) -> np.ndarray | None:
    """The cells at ``positions`` of every row as a float array when each is a finite
    int or float (not a bool, text or blank); None otherwise."""
    try:
        cells = [[row[p] for p in positions] for row in rows]
    except IndexError:  # a short row: a missing coordinate
        return None
    if not all(type(v) is float or type(v) is int for r in cells for v in r):
        return None
    try:
        values = np.array(cells, dtype=float).reshape(len(cells), len(positions))
    except OverflowError:  # an integer too large for a float: named cell by cell
        return None
    return values if np.isfinite(values).all() else None


def _is_blank_row(row) -> bool:
    return all(c is None or (isinstance(c, str) and not c.strip()) for c in row)


def is_excel_error(cell: object) -> bool:
    """True for the text of an Excel error cell (``#N/A``, ``#VALUE!``, ...)."""
    return isinstance(cell, str) and cell.strip().upper() in EXCEL_ERRORS


def _is_number_text(cell) -> bool:
    if isinstance(cell, bool):
        return False
    if isinstance(cell, numbers.Real):
        return True
    if isinstance(cell, str):
        return number_text(cell, ",") is not None
    return False


def number_text(text: str, decimal: str = ".") -> float | None:
    """The number a text holds, or None: ASCII digits with an optional sign, decimal
    point (also a comma with ``decimal=","``) and exponent, or inf / infinity / nan.
    Python's own ``float`` also takes ``12_34.5`` and other scripts' digits; a
    coordinate must not.

    Examples
    --------
    >>> number_text("1,5", ","), number_text("12_34.5"), number_text("-Infinity")
    (1.5, None, -inf)
    """
    if decimal == ",":
        text = text.replace(",", ".")
    try:
        value = float(text)
    except ValueError:
        return None
    # what float takes besides ASCII digits, sign, point, exponent and inf / nan
    return None if "_" in text or not text.isascii() else value


def _titled(titles, columns: dict, x_titles: frozenset, y_titles: frozenset) -> bool:
    """Whether the header ``titles`` name the x and y columns with one of ``x_titles``
    and ``y_titles`` (latitude and longitude, or easting and northing)."""
    def title(key):
        pos = columns[key]
        return _title_parts(titles[pos] if pos < len(titles) else None)[0]
    return title("x") in x_titles and title("y") in y_titles


def _title_parts(title) -> tuple[str, str | None]:
    """A header title split into its lower-case words and what brackets after it hold:
    ``"Sigma [mm]"`` -> ``("sigma", "mm")``, ``"Use?"`` -> ``("use", None)``."""
    text = str(title).strip().lower() if title is not None else ""
    found = _TITLE.match(text)
    return found["title"].strip(), found["unit"].strip() if found["unit"] is not None else None  # type: ignore[index]  # the pattern matches any text


def header_key(title: object) -> str | None:
    """The column a header title names (``name``, ``x``, ``sigma``, ...), or None.

    A title may end in ``?`` or ``:``, and carry a unit in brackets (``Sigma [mm]``, on
    coordinates and sigmas) or ``(Y/N)`` (on Use); anything else in brackets makes the
    title one this reader does not know.

    Examples
    --------
    >>> header_key("Sigma [mm]"), header_key("Use (Y/N)"), header_key("Use?"), header_key("X [deg]")
    ('sigma', 'use', 'use', None)
    """
    text, inside = _title_parts(title)
    key = next((key for key, aliases in _HEADER_ALIASES.items() if text in aliases), None)
    if inside is None or key is None:
        return key
    if key == "use":
        return key if inside.replace(" ", "") in ("y/n", "yes/no") else None
    if key in COVARIANCES:  # units squared; a plain length unit is refused when read
        return key if _is_unit(_squared_base(inside) or inside) else None
    if _is_angle(key, text, inside):
        return key
    return key if key in UNIT_COLUMNS and _is_unit(inside) else None


def _is_angle(key: str, text: str, inside: str | None) -> bool:
    """Whether a title is a latitude or longitude in degrees (``Lat [deg]``)."""
    return (key in ("x", "y") and text in LATITUDE_TITLES | LONGITUDE_TITLES
            and inside in ANGLE_UNITS)


def _squared_base(text: str) -> str | None:
    """The length unit of a unit squared (``mm2``, ``mm^2``, ``mm²`` -> ``mm``), else None.

    Examples
    --------
    >>> _squared_base("mm2"), _squared_base("m^2"), _squared_base("usft²"), _squared_base("mm")
    ('mm', 'm', 'usft', None)
    """
    for mark in ("^2", "**2", "²", "2"):
        if text.endswith(mark) and _is_unit(text[: -len(mark)].strip()):
            return text[: -len(mark)].strip()
    return None


def _is_unit(text: str) -> bool:
    try:
        return unit_name(text) is not None
    except InputError:
        return False


def _title_units(titles, columns: dict, unit, label, row, notes) -> tuple[float, float]:
    """Check the units in a header's titles; what the sigmas and the covariances are
    multiplied by to be in the coordinates' unit (squared). A covariance column without
    a unit is in the sigmas' unit squared. Titles of columns not read are added to
    ``notes``."""
    def stated(key):
        if key not in columns:
            return None
        text, inside = _title_parts(titles[columns[key]])
        return None if _is_angle(key, text, inside) else unit_name(inside)

    coordinate_units = {u for u in map(stated, AXES) if u}
    if len(coordinate_units) > 1:
        raise InputError(f"the coordinate columns are titled in different units "
                         f"({', '.join(sorted(coordinate_units))}): give X, Y and Z in one unit",
                         source=label or None, row=row)
    table_unit = unit_name(unit)
    coordinate_unit = next(iter(coordinate_units), None)
    if coordinate_unit and table_unit and coordinate_unit != table_unit:
        raise InputError(f"the coordinate columns are titled in {coordinate_unit}, but the "
                         f"table's unit is set to {table_unit}: correct the titles or the "
                         "unit setting", source=label or None, row=row)
    table_unit = table_unit or coordinate_unit
    if table_unit is None and _titled(titles, columns, LATITUDE_TITLES, LONGITUDE_TITLES):
        table_unit = "m"  # latitude, longitude and height: the heights and sigmas in metres
    sigma_units = {(k, u) for k in ("sigma", *PER_AXIS) if (u := stated(k))}
    if len({u for _, u in sigma_units}) > 1:
        raise InputError("the sigma columns are titled in different units: give them in one",
                         source=label or None, row=row)
    if notes is not None:
        read = set(columns.values())
        for pos, title in enumerate(titles):
            if pos not in read and title is not None and str(title).strip():
                notes.append(f"{label + ': ' if label else ''}column {str(title).strip()!r} "
                             f"(column {pos + 1}) is not one coordfit reads: not read")
    covariance_units = _covariance_units(titles, columns, label, row)
    if not sigma_units and not covariance_units:
        return 1.0, 1.0
    for key, given in (*sorted(sigma_units), *sorted(covariance_units)):
        if table_unit is None:
            what = "sigmas'" if key in ("sigma", *PER_AXIS) else "covariances'"
            raise InputError(f"the column {str(titles[columns[key]]).strip()!r} gives the "
                             f"{what} unit, but not the coordinates': title them in it too "
                             f"(X [{given}], ...), set the table's unit, or title the column "
                             "without a unit", source=label or None, row=row)
    sigma_factor = factor(next(iter(sorted(sigma_units)))[1], table_unit) if sigma_units else 1.0
    covariance_factor = (factor(next(iter(covariance_units))[1], table_unit) ** 2
                         if covariance_units else sigma_factor ** 2)
    return sigma_factor, covariance_factor


def _covariance_units(titles, columns: dict, label, row) -> set:
    """The (column, length unit) of covariance columns titled in a unit squared
    (``sigma_xy [mm2]``: ``mm``); a covariance titled in a plain length unit, or
    covariances titled in different units, are refused."""
    found = set()
    for key in COVARIANCES:
        if key not in columns:
            continue
        title = str(titles[columns[key]]).strip()
        inside = _title_parts(title)[1]
        if inside is None:
            continue
        base = _squared_base(inside)
        if base is None:
            raise InputError(f"the column {title!r} gives a covariance in {inside}, but a "
                             "covariance is in units squared: title it "
                             f"{key} [{unit_name(inside)}2] (or without a unit: the sigmas' "
                             "unit squared)", source=label or None, row=row)
        found.add((key, unit_name(base)))
    if len({u for _, u in found}) > 1:
        raise InputError("the covariance columns are titled in different units: give them "
                         "in one", source=label or None, row=row)
    return found


def _check_filled(values: list, lines: list, key: str, label) -> None:
    """Refuse a sigma column filled on some rows and blank on others: a blank would
    silently mean a sigma of one unit."""
    blank = [line for v, line in zip(values, lines) if v is None]
    if not values or not blank or len(blank) == len(values):
        return
    given = next(line for v, line in zip(values, lines) if v is not None)
    column = key if key.startswith("sigma_") else key.capitalize()
    rows = ", ".join(map(str, blank[:5])) + (", ..." if len(blank) > 5 else "")
    raise InputError(f"the {key} is blank here ({len(blank)} row(s): {rows}) but given on "
                     f"other rows (e.g. row {given}): give every point its {key}, or none",
                     source=label or None, row=blank[0], column=column)


def column_layout(first: Sequence[object], *, label: str = "", row: int = 1,
                  positional: Sequence[str] = POSITIONAL) -> tuple[dict[str, int], int]:
    """Column positions, and 1 if ``first`` is a header row else 0.

    A row is a header when its X, Y and Z cells hold no numbers and no Excel
    errors; its titles must then name the columns (Name, X, Y, Z, ...), or
    the row is refused rather than guessed at.

    Examples
    --------
    >>> column_layout(["Point", "East", "North", "Height", "sd"])
    ({'name': 0, 'x': 1, 'y': 2, 'z': 3, 'sigma': 4}, 1)
    >>> column_layout(["A", 1, 2, 3])
    ({'name': 0, 'x': 1, 'y': 2, 'z': 3, 'sigma': 4}, 0)
    """
    middle = first[1:4]
    if (len(first) < 4 or any(_is_number_text(c) or is_excel_error(c) for c in middle)
            or any(c is None or not str(c).strip() for c in middle)):
        return {key: pos for pos, key in enumerate(positional)}, 0
    columns: dict = {}
    for pos, title in enumerate(first):
        key = header_key(title)
        if key is not None and key in columns:
            raise InputError(f"columns {columns[key] + 1} and {pos + 1} ({first[columns[key]]!r} "
                             f"and {title!r}) are both titled as {key}: keep one of them, or "
                             "retitle the other", source=label or None, row=row)
        if key is not None:
            columns[key] = pos
    if "name" not in columns and all(k in columns for k in AXES):
        # an unfamiliar title for the name column (e.g. "Pt-ID"): the first other column
        other = next((p for p in range(len(first)) if p not in columns.values()), None)
        if other is not None:
            columns["name"] = other
    missing = [k for k in ("name", *AXES) if k not in columns]
    if missing:
        titles = ", ".join(repr(str(c).strip()) for c in first if c is not None)
        units = sorted({inside for text, inside in map(_title_parts, first) if inside and any(
            text in _HEADER_ALIASES[k] for k in UNIT_COLUMNS) and not _is_unit(inside)})
        known = (f" (a unit in brackets is one of {', '.join(UNIT_NAMES)}, not "
                 f"{', '.join(units)})" if units else "")
        raise InputError(
            f"the first row looks like a header ({titles}), but it names no "
            f"{', '.join(m.upper() if m != 'name' else 'Name' for m in missing)} column"
            f"{known}: title the columns Name, X, Y, Z (Easting, Northing, Height also work), "
            "or start with a row of points", source=label or None, row=row)
    return columns, 1


def _used_width(row) -> int:
    used = len(row)
    while used and (row[used - 1] is None or not str(row[used - 1]).strip()):
        used -= 1
    return used


def _check_width(row, limit, has_header, separator, label, line) -> None:
    used = _used_width(row)
    if used <= limit:
        return
    sep = f"{separator}-separated " if separator else ""
    if has_header:
        expected = f"{limit} (one per column of the header line)"
    elif limit == 4:
        expected = "4 (name, x, y, z)"
    else:
        expected = f"{limit} (name, x, y, z, sigma)"
    hint = ("if the numbers use decimal commas, separate the fields with semicolons; "
            "name extra columns in a header line" if separator == "comma"
            else "name extra columns in a header line")
    raise InputError(f"the line has {used} {sep}fields, expected {expected}: {hint}",
                     source=label or None, row=line)


def _cell(row, pos):
    return row[pos] if pos < len(row) else None


def _error_cell(cell, label, line, column) -> None:
    if is_excel_error(cell):
        raise InputError(f"the cell holds the Excel error {cell.strip()}: correct the formula "
                         "or enter the value", source=label or None, row=line, column=column)


def _read_name(row, pos, label, line) -> str:
    cell = _cell(row, pos)
    if cell is None or (isinstance(cell, str) and not cell.strip()):
        raise InputError("the point has no name: enter a name in the first column",
                         source=label or None, row=line, column="Name")
    _error_cell(cell, label, line, "Name")
    if isinstance(cell, (datetime.date, datetime.time)):
        raise InputError(f"the name is a date or time ({cell}): the spreadsheet turned the "
                         "name into a date; format the column as Text and type the name again",
                         source=label or None, row=line, column="Name")
    if isinstance(cell, float) and cell.is_integer():
        return str(int(cell))  # Excel delivers point number 12 as 12.0
    return str(cell).strip()


def _read_number(row, pos, column, label, line, decimal) -> float:
    cell = _cell(row, pos)
    if type(cell) is str:  # the usual text of a number, read at once
        value = number_text(cell, decimal)
        if value is not None and math.isfinite(value):
            return value
    if cell is None or (isinstance(cell, str) and not cell.strip()):
        raise InputError("the coordinate is missing: enter a number",
                         source=label or None, row=line, column=column)
    _error_cell(cell, label, line, column)
    if isinstance(cell, (datetime.date, datetime.time, datetime.timedelta)):
        raise InputError(f"the cell holds a date or time ({cell}), not a number: format the "
                         "column as Number and enter the value", source=label or None,
                         row=line, column=column)
    if isinstance(cell, bool) or not isinstance(cell, (numbers.Real, str)):
        raise InputError(f"{cell!r} is not a number", source=label or None, row=line,
                         column=column)
    if isinstance(cell, str):
        value = number_text(cell, decimal)
        if value is None:
            text = cell.strip()
            hint = (" (use a decimal point, or semicolons between fields)" if "," in text else
                    " (a number holds no underscore)" if "_" in text else "")
            raise InputError(f"{text!r} is not a number{hint}", source=label or None,
                             row=line, column=column)
    else:
        try:
            value = float(cell)
        except OverflowError:
            value = math.inf
    if not math.isfinite(value):
        raise InputError(f"{value} is not a finite number: enter the measured value",
                         source=label or None, row=line, column=column)
    return value


def _read_weight(row, pos, key, label, line, decimal) -> float | None:
    """The weight of a row from its sigma (``1 / sigma**2``) or weight column."""
    cell = _cell(row, pos)
    if cell is None or (isinstance(cell, str) and not cell.strip()):
        return None
    column = key if key.startswith("sigma_") else key.capitalize()
    value = _read_number(row, pos, column, label, line, decimal)
    if value <= 0:
        raise InputError(f"the {key} must be positive, got {value:g}", source=label or None,
                         row=line, column=column)
    low, high = SIGMA_RANGE
    if key == "weight":
        low, high = 1.0 / high ** 2, 1.0 / low ** 2
    if not low <= value <= high:
        raise InputError(f"the {key} {value:g} is outside the range {low:g} to {high:g}: "
                         "check its unit", source=label or None, row=line, column=column)
    return value if key == "weight" else 1.0 / (value * value)  # sigma, sigma_x, ...


def _read_covariances(row, columns, keys, axis_weights, label, line, decimal) -> list:
    """The ``((i, j), covariance)`` cells of a row (blank: 0), refused without sigmas."""
    out = []
    for key in keys:
        cell = _cell(row, columns[key])
        if cell is None or (isinstance(cell, str) and not cell.strip()):
            continue
        if axis_weights[0] is None:
            raise InputError(f"the point has a covariance {key} but no sigma_x, sigma_y, "
                             "sigma_z: give its sigmas, or clear the covariance",
                             source=label or None, row=line, column=key)
        out.append((COVARIANCES[key], _read_number(row, columns[key], key, label, line,
                                                   decimal)))
    return out


def use_mark(cell: object, *, source: str = "", row: int | None = None) -> str:
    """The mark a Use cell holds: Y (also blank, yes, TRUE, 1), N (no, FALSE, 0), H
    (horizontal) or V (vertical).

    Examples
    --------
    >>> use_mark("n"), use_mark(None), use_mark(True), use_mark(" h ")
    ('N', 'Y', 'Y', 'H')
    """
    if is_excel_error(cell):
        raise InputError(f"the cell holds the Excel error {str(cell).strip()}: enter Y or N",
                         source=source or None, row=row, column="Use")
    if isinstance(cell, bool):
        return "Y" if cell else "N"
    if isinstance(cell, float) and cell.is_integer():
        cell = int(cell)
    text = "" if cell is None else str(cell).strip().lower()
    if text not in USE_WORDS:
        raise InputError(f"Use must be Y, N, H (horizontal only) or V (vertical only), got "
                         f"{cell!r}", source=source or None, row=row, column="Use")
    return USE_WORDS[text]


def use_flag(cell: object, *, source: str = "", row: int | None = None) -> bool:
    """True unless the Use cell says N (no, FALSE, 0).

    Examples
    --------
    >>> use_flag("n"), use_flag(None), use_flag(True), use_flag("V")
    (False, True, True, True)
    """
    return use_mark(cell, source=source, row=row) != "N"


def used_points(every: PointSet, rows: Sequence, use_column: int | None, *,
                first_row: int = 1, label: str = "") -> PointSet:
    """The points of ``every`` whose Use cell (column ``use_column`` of ``rows``, the
    cells ``every`` was read from) is not N, with their marks (``PointSet.uses``);
    ``every`` itself without a Use column.

    Examples
    --------
    >>> rows = [["Name", "X", "Y", "Z", "Use"], ["a", 0, 0, 0, "H"], ["b", 1, 0, 0, "N"]]
    >>> used = used_points(PointSet.from_rows(rows), rows, 4)
    >>> used.names, used.uses
    (('a',), ('H',))
    """
    if use_column is None:
        return every
    marks = [use_mark(_cell(rows[line - first_row], use_column), source=label, row=line)
             for line in every.rows]
    picked = [k for k, mark in enumerate(marks) if mark != "N"]
    used = every if len(picked) == len(every) else every.subset(picked)
    uses = tuple(marks[k] for k in picked)
    return replace(used, uses=uses) if set(uses) - {"Y"} else used


def refuse_partial_use(ps: PointSet, model: str) -> None:
    """Refuse Use marks H and V outside a site calibration: a 3D fit uses every coordinate
    of a point or none.

    Examples
    --------
    >>> refuse_partial_use(PointSet.from_array(np.zeros((1, 3))), "similarity")
    """
    marked = [k for k in range(len(ps)) if ps.use_of(k) != "Y"]
    if marked:
        k = marked[0]
        raise InputError(f"point {ps.names[k]} is marked {ps.uses[k]} "
                         f"({USE_MARKS[ps.uses[k]]}): H and V are a site calibration's "
                         f"marks (model = site); a {model} fit uses a point (Y) or keeps it "
                         "out (N)", source=ps.label or None, row=ps.rows[k], column="Use")


def _check_finite(ps: PointSet) -> None:
    bad = ~np.isfinite(ps.coords)
    if bad.any():
        i, j = np.argwhere(bad)[0]
        raise InputError(f"{ps.coords[i, j]} is not a finite number", source=ps.label or None,
                         row=ps.rows[i], column=AXES[j].upper())
    big = np.abs(ps.coords) > MAX_COORDINATE
    if big.any():
        i, j = np.argwhere(big)[0]
        raise InputError(f"{ps.coords[i, j]:g} is too large for a coordinate (the limit is "
                         f"{MAX_COORDINATE:g}): check the column and the unit",
                         source=ps.label or None, row=ps.rows[i], column=AXES[j].upper())
    if ps.weights is not None:
        low, high = 1.0 / SIGMA_RANGE[1] ** 2, 1.0 / SIGMA_RANGE[0] ** 2
        badw = ~np.isfinite(ps.weights) | (ps.weights < low) | (ps.weights > high)
        if badw.any():
            i = int(np.argmax(badw.reshape(len(badw), -1).any(axis=1)))
            raise InputError(f"weight {np.ravel(ps.weights[i])[0]:g} must be a positive "
                             f"number from {low:g} to {high:g}", source=ps.label or None,
                             row=ps.rows[i], column="Weight")


def _check_unique_names(ps: PointSet) -> None:
    repeat = ps.name_index.first_repeat()
    if repeat is not None:
        first, again = repeat
        name, row = ps.names[again], ps.rows[again]
        raise InputError(
            f"point name {name!r} appears twice (rows {ps.rows[first]} and {row}): "
            "rename one of them", source=ps.label or None, row=row, column="Name")


def _checked_covariance(ps: PointSet) -> NDArray[np.float64]:
    """The points' covariances (n, 3, 3), refused unless each is symmetric positive definite."""
    C = np.asarray(ps.covariance, dtype=float)
    if C.shape != (len(ps.coords), 3, 3):
        raise InputError(f"expected {len(ps.coords)} 3x3 covariances, got shape {C.shape}",
                         source=ps.label or None)
    bad = ~np.isfinite(C).all(axis=(1, 2))
    if not bad.any():
        with np.errstate(invalid="ignore"):
            eig = np.linalg.eigvalsh(0.5 * (C + C.transpose(0, 2, 1)))
        bad = ~(eig[:, 0] > 1e-12 * np.abs(eig[:, 2]))
    if bad.any():
        i = int(np.argmax(bad))
        raise InputError("the sigmas and covariances of the point do not form a positive "
                         "definite covariance matrix (each |sigma_xy| must be below "
                         "sigma_x sigma_y, and the three together consistent): check "
                         "sigma_xy, sigma_xz, sigma_yz", source=ps.label or None,
                         row=ps.rows[i], column=_offending_covariance(C[i]))
    return C


def _offending_covariance(C: np.ndarray) -> str:
    """The covariance column of the 3x3 ``C`` to blame: the first whose correlation is
    not below 1 in size, else the largest correlation (the three together are
    inconsistent)."""
    sd = np.sqrt(np.abs(np.diag(C)))
    correlation = {}
    for key, (i, j) in COVARIANCES.items():
        with np.errstate(invalid="ignore", divide="ignore"):
            correlation[key] = abs(C[i, j]) / (sd[i] * sd[j])
        if not np.isfinite(C[i, j]) or not correlation[key] < 1.0:
            return key
    return max(correlation, key=lambda k: np.nan_to_num(correlation[k]))
