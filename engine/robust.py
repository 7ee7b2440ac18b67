"""Robust estimation by iteratively reweighted least squares (Huber, Danish method).

Each round takes every point's largest residual component (times the square
root of its own weight), divides it by the scale ``σ`` (the a-priori σ0, else
a robust estimate, 1.4826 × the median of those values), and sets the point's
weight factor to

* Huber: ``1`` for ``|e| <= k``, ``k / |e|`` beyond (``k = 1.5``);
* Danish (Krarup): ``1`` for ``|e| <= c``, ``exp(1 - (e / c)²)`` beyond (``c = 2``),
  continuous at ``c`` and falling fast, so gross errors lose their weight.

It stops when no factor changes by more than 1e-6 (at most 50 rounds). The final
factors are reported per point; nothing is removed, and the statistics and tests
of the result use the points' own weights at the robust estimate.

Examples
--------
>>> import numpy as np
>>> huber_weights(np.array([0.5, 3.0])).tolist()
[1.0, 0.5]
>>> np.round(danish_weights(np.array([1.0, 4.0])), 4).tolist()
[1.0, 0.0498]
"""
from __future__ import annotations

import numpy as np

from .errors import InputError
from .solvers.estimate import estimate
from .stats import observation_weights

HUBER_K = 1.5
DANISH_C = 2.0
MAX_ROUNDS = 50
METHODS = ("huber", "danish")


def huber_weights(e: np.ndarray, k: float = HUBER_K) -> np.ndarray:
    a = np.abs(e)
    return np.where(a <= k, 1.0, k / np.maximum(a, 1e-300))


def danish_weights(e: np.ndarray, c: float = DANISH_C) -> np.ndarray:
    a = np.abs(e)
    return np.where(a <= c, 1.0, np.exp(1.0 - (a / c) ** 2))


def reweighted(P, Q, w, spec, method: str, kind: str, start, sigma0_apriori=None):
    """Robust estimate: returns (transform, info dict with the final weight factors)."""

    if kind not in METHODS:
        raise InputError(f"unknown robust method {kind!r}: choose one of {', '.join(METHODS)}")
    dims = spec.dims
    base = np.ones(len(P)) if w is None else np.asarray(w, dtype=float)
    root = np.sqrt(observation_weights(w, len(P), dims))
    factor = np.ones(len(P))
    transform = start
    rounds = 0
    weigh = huber_weights if kind == "huber" else danish_weights
    for rounds in range(1, MAX_ROUNDS + 1):  # noqa: B007 - the count is returned
        v = (Q - transform.apply(P))[:, :dims]
        e = (np.abs(v) * root).max(axis=1)
        scale = sigma0_apriori or 1.4826 * float(np.median(e))
        if not scale > 0:
            break
        new = np.maximum(weigh(e / scale), 1e-12)
        done = np.max(np.abs(new - factor)) < 1e-6
        factor = new
        scaled = base * (factor[:, None] if base.ndim == 2 else factor)
        transform = estimate(P, Q, scaled, spec, method).transform
        if done:
            break
    info = {"method": kind, "constant": HUBER_K if kind == "huber" else DANISH_C,
            "iterations": rounds, "weights": factor,
            "note": "the estimate uses these weight factors; its statistics and tests use the "
                    "points' own weights, so the downweighted points are tested too"}
    return transform, info
