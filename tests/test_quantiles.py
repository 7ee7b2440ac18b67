"""The critical values shipped for the default levels are scipy.special's to the last bit,
and a plain fit in a fresh process does not import scipy.special."""
import json
import subprocess
import sys

import numpy as np
import pytest
import scipy.special
import scipy.stats

from coordfit.engine import quantiles
from coordfit.engine.quantiles import (
    DEFAULT_ALPHA,
    DEFAULT_ALPHA0,
    DEFAULT_BETA0,
    MAX_DOF,
    global_bounds,
    noncentrality,
    point_critical,
    point_level,
    tau_critical,
    w_critical,
)

from helpers import ROOT


def test_every_entry_of_the_table_is_the_installed_scipy_value_to_the_last_bit():
    shipped = quantiles._shipped()
    computed = quantiles.table_values()
    assert set(shipped) - {"scipy_version"} == set(computed)
    for name, values in computed.items():
        # NaN only where the value is undefined (dof too small, row 0 of the dimensions)
        np.testing.assert_array_equal(shipped[name], values, err_msg=name, strict=True)
        assert shipped[name].tobytes() == values.tobytes(), name
    assert shipped["tau_critical"].shape == (MAX_DOF + 1,)
    assert shipped["point_critical"].shape == (4, MAX_DOF + 1)


def test_the_table_is_what_scipy_stats_gives_for_the_same_quantiles():
    """An independent route (scipy.stats' distributions) to the same values."""
    a0, b0 = DEFAULT_ALPHA0, DEFAULT_BETA0
    lam = (scipy.stats.norm.isf(a0 / 2) + scipy.stats.norm.ppf(b0)) ** 2
    assert noncentrality(a0, b0) == pytest.approx(lam, rel=1e-14)
    assert w_critical(a0) == pytest.approx(scipy.stats.norm.isf(a0 / 2), rel=1e-14)
    for dof in (1, 2, 7, 100, MAX_DOF):
        lower, upper = global_bounds(dof, DEFAULT_ALPHA)
        assert lower == pytest.approx(scipy.stats.chi2.ppf(DEFAULT_ALPHA / 2, dof), rel=1e-12)
        assert upper == pytest.approx(scipy.stats.chi2.isf(DEFAULT_ALPHA / 2, dof), rel=1e-12)
    for d in (2, 3):
        level = point_level(d, a0, b0)
        crit = scipy.stats.ncx2.ppf(1 - b0, d, lam)
        assert level == pytest.approx(scipy.stats.chi2.sf(crit, d), rel=1e-9)
        assert point_critical(d, 50, a0, b0, True) == pytest.approx(
            scipy.stats.chi2.isf(level, d) / d, rel=1e-12)
        assert point_critical(d, 50, a0, b0, False) == pytest.approx(
            scipy.stats.f.isf(level, d, 50 - d), rel=1e-12)
    t = scipy.stats.t.isf(a0 / 2, 9)
    assert tau_critical(a0, 10) == pytest.approx(np.sqrt(10) * t / np.sqrt(9 + t * t), rel=1e-13)


@pytest.mark.parametrize("call", [
    lambda: noncentrality(0.01, 0.8), lambda: w_critical(0.01),
    lambda: tau_critical(0.001, MAX_DOF + 5), lambda: point_level(2, 0.001, 0.9),
    lambda: point_critical(3, MAX_DOF + 1, 0.001, 0.8, False),
    lambda: global_bounds(MAX_DOF + 1, 0.05), lambda: global_bounds(10, 0.01)])
def test_other_levels_and_larger_adjustments_are_computed(call):
    assert np.isfinite(call()).all()


def test_other_levels_are_scipys_values():
    assert w_critical(0.01) == float(-scipy.special.ndtri(0.005))
    assert global_bounds(MAX_DOF + 1, 0.05)[1] == float(scipy.special.chdtri(MAX_DOF + 1, 0.025))


def test_a_plain_fit_in_a_fresh_process_does_not_import_scipy_special():
    code = ("import sys, json\n"
            "from coordfit.excel_addin.frontends.cli import main\n"
            "try:\n    main(['fit', 'examples/seed1_measured.csv', 'examples/seed1_reference.csv',"
            " '--json'])\nexcept SystemExit:\n    pass\n"
            "print(json.dumps(sorted(m for m in sys.modules if m.startswith('scipy.s'))),"
            " file=sys.stderr)\n")
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                          text=True, timeout=120)
    assert '"rms"' in done.stdout
    modules = json.loads(done.stderr.strip().splitlines()[-1])
    assert "scipy.special" not in modules and "scipy.stats" not in modules
