"""Robust estimation by iteratively reweighted least squares (Huber, Danish method).

Each round tests every point at its own weight, the others at their current
robust weights (:func:`coordfit.engine.stats.adjust` with ``factor``): its standardized
residual components ``u`` (unit variance for a good point) and its point
quantity ``Ω_k = v_kᵀ Q_vv,k⁻¹ v_k`` (χ² with d degrees of freedom times σ²).
The weight function takes the quantity per dimension,

    ``e_k = sqrt(Ω_k / d) / σ``,

so one constant means the same in 1, 2 and 3 dimensions (``E e_k² = 1`` for a
good point), and sets the point's weight factor to

* Huber: ``1`` for ``e <= k``, ``k / e`` beyond (``k = 1.5``; Huber 1981, ch. 7);
* Danish (Krarup, Kubik and Juhl 1980): ``1`` for ``e <= c``, ``exp(1 - (e / c)²)``
  beyond (``c = 2``), continuous at ``c`` and falling fast, so gross errors lose
  their weight.

The scale ``σ`` is the a-priori σ0 where it is known (stated sigmas: σ0 = 1).
Otherwise it is the consistent robust scale of the standardized residual
components, ``σ = MAD / Φ⁻¹(3/4) = 1.4826 median |u|`` (Huber 1981, ch. 5;
Koch 1999), a consistent estimate of σ for normal errors that
stays put when up to half of the components are gross errors.

The rounds start from least squares, which spreads a gross error over every
residual. The robust scale grows with that spread; a known σ0 does not, and every
point may then lie beyond Danish's ``c``, where its weights redescend to nothing.
So Danish with a known σ0 takes out, while more than half of the points lie
beyond ``c``, the point with the largest ``e`` (its factor at the floor of 1e-12, data
snooping's choice), one a round, fewer than half of them in all and the rest
keeping a redundancy; the weight function then takes over from that estimate, for
the points taken out too (see :func:`reweighted`).

It stops when no factor changes by more than 1e-6 (at most 50 rounds). Nothing is
removed: the final estimate is the least-squares one with the weights times the
factors, and its tests (the same quantities, with σ as σ0) report a gross error
however little weight it kept, the factors shown as information.

Examples
--------
>>> import numpy as np
>>> huber_weights(np.array([0.5, 3.0])).tolist()
[1.0, 0.5]
>>> np.round(danish_weights(np.array([1.0, 4.0])), 4).tolist()
[1.0, 0.0498]
"""
from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, TypedDict

import numpy as np

from .errors import InputError
from .stats import adjust

if TYPE_CHECKING:
    from .pair_estimator import Solution

HUBER_K = 1.5
DANISH_C = 2.0
MAX_ROUNDS = 50
FLOOR = 1e-12  # the smallest factor: the point stays in the estimate and its tests
METHODS = ("huber", "danish")
# 1 / Phi^-1(3/4): the MAD of a normal sample times this estimates its sigma
MAD_CONSISTENCY = 1.482602218505602


class RobustInfo(TypedDict):
    """What :func:`reweighted` reports of its estimate (the JSON's ``robust``)."""

    method: str
    constant: float
    iterations: int
    weights: np.ndarray
    scale: float | None
    scale_source: str
    test_quantity: str
    note: str


def huber_weights(e: np.ndarray, k: float = HUBER_K) -> np.ndarray:
    a = np.abs(e)
    return np.where(a <= k, 1.0, k / np.maximum(a, 1e-300))


def danish_weights(e: np.ndarray, c: float = DANISH_C) -> np.ndarray:
    a = np.abs(e)
    return np.where(a <= c, 1.0, np.exp(1.0 - (a / c) ** 2))


def robust_scale(u: np.ndarray) -> float:
    """``1.4826 median |u|`` over the finite standardized components ``u``.

    Examples
    --------
    >>> robust_scale(np.array([-1.0, 0.5, 2.0, 100.0]))
    2.223903327758403
    """
    a = np.abs(np.asarray(u, dtype=float))
    a = a[np.isfinite(a)]
    return MAD_CONSISTENCY * float(np.median(a)) if len(a) else float("nan")


def taken_out(e: np.ndarray, factor: np.ndarray, constant: float, dof: int, dims: int
                ) -> int | None:
    """The point a round of the start takes out, or None when the start is over.

    While more than half of the points lie beyond ``constant``, the one with the
    largest ``e`` of those still in; fewer than half are taken out, and the rest keep
    a redundancy of at least ``dims`` (``dof`` is that of all the points).

    Examples
    --------
    >>> taken_out(np.array([9.0, 30.0, 12.0, 5.0]), np.ones(4), 2.0, 6, 3)
    1
    >>> taken_out(np.array([1.0, 30.0, 1.2, 0.5]), np.ones(4), 2.0, 6, 3) is None
    True
    """
    n = len(e)
    out = int(np.count_nonzero(factor < 1.0))
    if (2 * np.count_nonzero(e > constant) <= n or 2 * (out + 1) >= n
            or dof - dims * (out + 1) < dims):
        return None
    return int(np.argmax(np.where(factor < 1.0, -np.inf, e)))


def reweighted(solve: Callable[..., Solution], first: Solution, kind: str,
               sigma0_apriori: float | None = None, lambda0: float = 17.07
               ) -> tuple[Solution, RobustInfo]:
    """Robust estimate.

    Parameters
    ----------
    solve : callable
        ``solve(factor=..., start=...) -> Solution`` (transform, param, own weights):
        the least-squares estimate with the weights times the factors.
    first : Solution
        The least-squares estimate (all factors 1).
    kind : {"huber", "danish"}
    sigma0_apriori : float, optional
        The scale when known; else the robust scale of each round.

    Returns
    -------
    (Solution, info dict: method, constant, iterations, weights, scale, notes)

    Notes
    -----
    Danish with a known scale may take points out in its first rounds
    (:func:`taken_out`). Least squares spread one gross error over every residual,
    and against σ0 every point can lie far beyond ``c``: the factors then all fell to
    the floor, equal factors gave least squares again, and tested against the others
    at the floor every point looked clean in the next round, so the rounds
    alternated between the two up to the cap with every point flagged. Taking out
    the point the tests single out leaves an estimate of the others, against which
    the clean points lie within ``c`` again. With good data (at most half of the
    points beyond ``c``) nothing is taken out and the rounds are those from least
    squares. The robust scale grows with the spread of the residuals, keeping about
    half of the points within the constant, and Huber's ``k / e`` falls only as
    ``1 / e``, so neither reaches the floor at every point: both start from least
    squares.
    """
    if kind not in METHODS:
        raise InputError(f"unknown robust method {kind!r}: choose one of {', '.join(METHODS)}")
    weigh = huber_weights if kind == "huber" else danish_weights
    solution = first
    n = len(first.param.pc)
    factor = np.ones(n)
    scale = sigma0_apriori
    starting = kind == "danish" and sigma0_apriori is not None
    rounds = 0
    for rounds in range(1, MAX_ROUNDS + 1):  # noqa: B007 - the count is returned
        tests = adjust(solution.param, solution.weights, sigma0_apriori=1.0, lambda0=lambda0,
                       factor=factor)
        if sigma0_apriori is None:
            scale = robust_scale(tests.w)  # type: ignore[arg-type]  # a full adjustment has w
        if not scale > 0:  # type: ignore[operator]  # sigma0_apriori or the robust scale
            break
        e = np.sqrt(np.nan_to_num(tests.point_statistic, nan=0.0)) / scale  # per dimension
        dims = tests.residuals.shape[1]
        worst = taken_out(e, factor, DANISH_C, tests.dof, dims) if starting else None
        if worst is not None:
            factor = factor.copy()
            factor[worst] = FLOOR
            solution = solve(factor=factor, start=solution.transform)
            continue
        starting = False
        new = np.maximum(weigh(e), FLOOR)
        done = np.max(np.abs(new - factor)) < 1e-6
        factor = new
        solution = solve(factor=factor, start=solution.transform)
        if done:
            break
    if scale is None or not scale > 0:
        scale = sigma0_apriori
    info: RobustInfo = {"method": kind, "constant": HUBER_K if kind == "huber" else DANISH_C,
            "iterations": rounds, "weights": factor, "scale": scale,
            "scale_source": "sigma0_apriori" if sigma0_apriori is not None else "MAD",
            "test_quantity": "e = sqrt(v_k' Qvv_k^-1 v_k / d) / scale",
            "note": "the estimate uses these weight factors; each point is tested at its own "
                    "weight, the others at theirs, with the scale as sigma0, so a "
                    "downweighted point is still reported"}
    return solution, info
