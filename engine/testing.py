"""The tests of an adjustment: critical values of the global test and of data snooping.

* Global model test (GNU Gama's test on the reference standard deviation):
  ``T = vᵀPv / σ0²`` against the χ² distribution with the degrees of freedom,
  two-sided at level ``alpha``.
* Data snooping per coordinate: Baarda's w-test (σ0 known a priori, normal
  distribution, Baarda 1968) or Pope's τ-test (σ0 estimated, τ distribution,
  Pope 1976), at level ``alpha0``.
* Per point (JAG3D's multi-dimensional test): ``T = v_kᵀ Q_vv,k⁻¹ v_k / (d σ0²)``
  over the point's d×d block of Q_vv, against F(d, ∞) a priori or
  F(d, dof − d) a posteriori, at the level ``alpha_d`` that gives it the same
  non-centrality ``λ0`` (and so the same power ``beta0``) as the 1-D test
  (Baarda's B-method).
* Minimal detectable bias of a coordinate: ``∇ = σ_i sqrt(λ0 / r_i)``.

Examples
--------
>>> round(noncentrality(0.001, 0.80), 2)
17.07
>>> round(w_critical(0.001), 3)
3.291
>>> round(tau_critical(0.001, 8), 3)
2.541
"""
from __future__ import annotations

# The quantiles come from scipy.special (scipy.stats computes them with the same
# functions, but importing it takes three times as long).
import math
from functools import lru_cache

DEFAULT_ALPHA = 0.05
DEFAULT_ALPHA0 = 0.001
DEFAULT_BETA0 = 0.80


@lru_cache(maxsize=256)
def noncentrality(alpha0: float, beta0: float) -> float:
    """``λ0 = (z_{1-α0/2} + z_{β0})²``: the bias a 1-D test detects with power β0."""
    from scipy.special import ndtri

    return float((-ndtri(alpha0 / 2) + ndtri(beta0)) ** 2)


@lru_cache(maxsize=256)
def w_critical(alpha0: float) -> float:
    """Critical value of Baarda's w-test (two-sided, standard normal)."""
    from scipy.special import ndtri

    return float(-ndtri(alpha0 / 2))


@lru_cache(maxsize=256)
def tau_critical(alpha0: float, dof: int) -> float:
    """Critical value of Pope's τ-test with ``dof`` degrees of freedom (NaN below 2).

    ``τ = sqrt(dof) t / sqrt(dof - 1 + t²)`` with ``t`` the Student quantile of
    ``dof - 1`` degrees of freedom.
    """
    if dof < 2:
        return float("nan")
    from scipy.special import stdtrit

    t = float(-stdtrit(dof - 1, alpha0 / 2))
    return math.sqrt(dof) * t / math.sqrt(dof - 1 + t * t)


@lru_cache(maxsize=256)
def point_level(d: int, alpha0: float, beta0: float) -> float:
    """``alpha_d`` of the d-dimensional point test with the 1-D test's λ0 and β0."""
    if d == 1:
        return alpha0
    from scipy.special import chdtrc, chndtrix

    lam = noncentrality(alpha0, beta0)
    crit = float(chndtrix(1 - beta0, d, lam))
    return float(chdtrc(d, crit))


@lru_cache(maxsize=1024)
def point_critical(d: int, dof: int, alpha0: float, beta0: float, apriori: bool) -> float:
    """Critical value of the point test: F(d, ∞) a priori, F(d, dof − d) a posteriori."""
    level = point_level(d, alpha0, beta0)
    if apriori:
        from scipy.special import chdtri

        return float(chdtri(d, level)) / d
    if dof - d < 1:
        return float("nan")
    from scipy.special import fdtri

    return float(fdtri(d, dof - d, 1.0 - level))


@lru_cache(maxsize=256)
def global_bounds(dof: int, alpha: float) -> tuple[float, float]:
    """Two-sided χ² bounds of ``vᵀPv / σ0²``."""
    from scipy.special import chdtri, gammaincinv

    return float(2 * gammaincinv(dof / 2, alpha / 2)), float(chdtri(dof, alpha / 2))


def global_test(vtpv: float, dof: int, sigma0_apriori: float, alpha: float) -> dict | None:
    """The global model test, or None without redundancy.

    Examples
    --------
    >>> g = global_test(10.0, 8, 1.0, 0.05)
    >>> g["passed"], round(g["lower"], 3), round(g["upper"], 3)
    (True, 2.18, 17.535)
    """
    if dof < 1:
        return None
    lower, upper = global_bounds(dof, alpha)
    statistic = vtpv / sigma0_apriori ** 2
    return {"statistic": statistic, "dof": dof, "alpha": alpha, "lower": lower, "upper": upper,
            "variance_ratio": statistic / dof, "passed": bool(lower <= statistic <= upper),
            "test": "chi-square of vTPv / sigma0_apriori^2, two-sided"}
