"""Estimators of the transformation parameters, one module per method.

``closed_form`` (svd), ``rodrigues`` (rodrigues, iterative), ``gauss_newton``
(lsq, and the linearisation every result's statistics come from) and
``affine`` (the 12-parameter linear least squares).
"""
from .affine import solve_affine
from .closed_form import solve_closed_form
from .gauss_newton import solve_lsq
from .rodrigues import solve_iterative, solve_rodrigues

METHODS = ("svd", "rodrigues", "iterative", "lsq")

__all__ = ["METHODS", "solve_affine", "solve_closed_form", "solve_iterative", "solve_lsq",
           "solve_rodrigues"]
