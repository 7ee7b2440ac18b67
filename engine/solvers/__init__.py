"""Estimators of the transformation parameters, one module per method.

``closed_form`` (svd), ``rodrigues`` (rodrigues, iterative), ``gauss_newton``
(lsq, and the linearisation every result's statistics come from), ``affine``
(the 12-parameter linear least squares) and ``gauss_helmert`` (errors in both
sets, a full 3x3 covariance per point). ``estimate`` is the one entry that runs
the chosen method and returns an ``Estimate``; ``normal`` forms the normal
equations and hat-matrix blocks point block by point block for the statistics.
"""
from .affine import solve_affine
from .closed_form import solve_closed_form
from .gauss_newton import solve_lsq
from .rodrigues import solve_iterative, solve_rodrigues

METHODS = ("svd", "rodrigues", "iterative", "lsq")

__all__ = ["METHODS", "solve_affine", "solve_closed_form", "solve_iterative", "solve_lsq",
           "solve_rodrigues"]
