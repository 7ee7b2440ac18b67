"""The options of a fit in three groups, as scipy.odr and JAG3D group theirs: which points
pair up (:class:`Matching`), how the coordinates are taken (:class:`Observations`: their
units, their weights, robust reweighting) and the statistical tests (:class:`Tests`).

:func:`coordfit.engine.fit` takes each group as one value (``matching=``, ``observations=``,
``tests=``) or the groups' fields as keywords of their own (what the settings schema
passes); :func:`grouped` turns either into the three values.

Examples
--------
>>> groups = grouped({"alpha0": 0.01, "match": "free"})
>>> groups["tests"].alpha0, groups["tests"].beta0, groups["matching"].match
(0.01, 0.8, 'free')
>>> grouped({}, tests=Tests(sigma0_apriori=1.0))["tests"].sigma0_apriori
1.0
"""
from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TypedDict, cast

from .matching import Pairing
from .quantiles import DEFAULT_ALPHA, DEFAULT_ALPHA0, DEFAULT_BETA0


@dataclass(frozen=True)
class Matching:
    """Which source point pairs with which target point.

    Attributes
    ----------
    match : {"name", "distance", "free"}
        How common points are found (see :func:`coordfit.engine.matching.find_pairs`).
    known : sequence of (str, str)
        Extra known pairs (measured name, reference name) for distance matching.
    tolerance : float, optional
        Matching tolerance in coordinate units.
    seed : int
        Seed of free matching.
    ignore_case : bool
        Compare names trimmed and case-insensitively.
    pairing : Pairing, optional
        Common points found beforehand; overrides ``match``.
    """

    match: str = "name"
    known: Sequence[tuple[str, str]] = ()
    tolerance: float | None = None
    seed: int = 0
    ignore_case: bool = False
    pairing: Pairing | None = None


@dataclass(frozen=True)
class Observations:
    """How the coordinates are taken.

    Attributes
    ----------
    units : dict, optional
        The tables' units, ``{"measured": "ft", "reference": "m", "results": "m"}``:
        the measured coordinates (and sigmas) are converted to the reference unit
        before matching and the fit, and the result keeps the units.
    use_weights : bool
        Use the points' weights (sigmas) when present.
    robust : {None, "none", "huber", "danish"}
        Iteratively reweighted estimation (see :mod:`coordfit.engine.robust`); the tests
        then run on the final, reweighted solution.
    """

    units: dict[str, str | None] | None = None
    use_weights: bool = True
    robust: str | None = None


@dataclass(frozen=True)
class Tests:
    """The statistical tests of the adjustment (see :mod:`coordfit.engine.statistical_tests`).

    Attributes
    ----------
    alpha : float
        Level of the global model test.
    alpha0, beta0 : float
        Level and power of data snooping (Baarda's B-method).
    sigma0_apriori : float, optional
        A-priori standard deviation of unit weight; default 1 when the points
        carry sigmas (weights), else unknown (Pope's tau-test, no global test).
    outlier_threshold : float, optional
        Flag points whose standardized residual exceeds this instead of by the
        point test (None: the test decides).
    """

    __test__ = False  # a value, not a test case for pytest to collect

    alpha: float = DEFAULT_ALPHA
    alpha0: float = DEFAULT_ALPHA0
    beta0: float = DEFAULT_BETA0
    sigma0_apriori: float | None = None
    outlier_threshold: float | None = None


GROUPS = {"matching": Matching, "observations": Observations, "tests": Tests}
FIELDS = {name: tuple(f.name for f in dataclasses.fields(kind)) for name, kind in GROUPS.items()}


class Groups(TypedDict):
    """The three groups of a fit's arguments, as :func:`grouped` gives them."""

    matching: Matching
    observations: Observations
    tests: Tests


def grouped(keywords: dict[str, object], **values: object) -> Groups:
    """The three groups, ``{"matching": Matching, "observations": ..., "tests": ...}``,
    from the group ``values`` given (None: its defaults) and the groups' fields given as
    flat ``keywords``.

    Raises
    ------
    TypeError
        A keyword that is no field of a group, a field given both ways, or a group
        value of the wrong type (mistakes of the calling code, as Python's own).
    """
    rest = dict(keywords)
    out: dict[str, object] = {}
    for name, kind in GROUPS.items():
        flat = {k: rest.pop(k) for k in FIELDS[name] if k in rest} if rest else {}
        value = values.get(name)
        if value is None:
            value = kind(**flat)
        elif not isinstance(value, kind):
            raise TypeError(f"fit() argument {name} must be a {kind.__name__}, "
                            f"not {type(value).__name__}")
        elif flat:
            raise TypeError(f"fit() got {', '.join(sorted(flat))} both in {name}= and as "
                            "keyword arguments")
        out[name] = value
    if rest:
        raise TypeError(f"fit() got an unexpected keyword argument {sorted(rest)[0]!r}")
    return cast(Groups, out)  # each value checked against its group's type above
