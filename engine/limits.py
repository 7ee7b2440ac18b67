"""The accepted range of every numeric argument of a fit, declared once.

Far beyond any real job, and narrow enough that the statistics cannot overflow
or divide by zero (a ``fixed_scale`` of 1e300, an a-priori sigma0 of 1e-320).
The settings schema (``coordfit.excel_addin.settings``) gives its number settings
these ranges, and :func:`coordfit.engine.fit` checks them itself, since the Excel
functions and scripts call it directly.

Examples
--------
>>> check_fit_ranges(fixed_scale=1.5, tolerance=None)
>>> check_fit_ranges(sigma0_apriori=1e-320)
Traceback (most recent call last):
...
coordfit.engine.errors.InputError: sigma0 is 1e-320: it must be a number from 1e-12 to 1e+12
"""
from __future__ import annotations

import numbers

from .errors import InputError

NUMBER_RANGE = (1e-12, 1e12)            # tolerances, a held scale, sigma0, thresholds
PROBABILITY_RANGE = (1e-9, 1.0 - 1e-9)  # test levels and power

# argument of engine.fit -> (the setting that gives it, its range)
FIT_RANGES = {
    "tolerance": ("tolerance", NUMBER_RANGE),
    "fixed_scale": ("fixed_scale", NUMBER_RANGE),
    "outlier_threshold": ("outlier_threshold", NUMBER_RANGE),
    "sigma0_apriori": ("sigma0", NUMBER_RANGE),
    "alpha": ("alpha", PROBABILITY_RANGE),
    "alpha0": ("alpha0", PROBABILITY_RANGE),
    "beta0": ("beta0", PROBABILITY_RANGE),
}


def check_fit_ranges(**values: object) -> None:
    """Refuse an argument outside its range (None means not given).

    Raises
    ------
    InputError
        Naming the setting, the value and the range.
    """
    for name, value in values.items():
        if value is None:
            continue
        setting, (low, high) = FIT_RANGES[name]
        if type(value) is float and low <= value <= high:
            continue  # the usual case, without the abstract number check
        if isinstance(value, bool) or not isinstance(value, numbers.Real) or not (
                low <= value <= high):  # type: ignore[operator]  # numbers.Real has no <= in typeshed
            shown = repr(value)
            if isinstance(value, int) and not isinstance(value, bool) and len(shown) > 20:
                shown = f"a number of {len(shown)} digits"
            raise InputError(f"{setting} is {shown}: it must be a number from {low:.9g} to "
                             f"{high:.9g}")
