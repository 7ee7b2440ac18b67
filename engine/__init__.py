"""coordfit engine: rigorous 3D coordinate transformations between point sets.

Pure numpy/scipy. The public API:

* :class:`PointSet`, :func:`read_points` -- point tables in;
* :func:`fit` -> :class:`FitResult` -- pairing, estimation and statistics;
* :class:`Transform`, :class:`SimilarityTransform`, :class:`Helmert2DTransform`
  -- apply, inverse, compose, parameter views;
* :mod:`engine.errors` -- the exception family (exit codes 2, 3, 4).

Examples
--------
>>> import engine
>>> src = engine.PointSet.from_array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], names="abc")
>>> dst = engine.PointSet.from_array([[5, 0, 0], [5, 1, 0], [4, 0, 0]], names="abc")
>>> result = engine.fit(src, dst, model="rigid")
>>> round(float(result.transform.opk_deg()[2]), 9)
90.0
"""
from .errors import CoordfitError, GeometryError, InputError, MatchError
from .fit import fit
from .matching import MATCH_MODES, Pairing, find_pairs, match_by_name
from .models import MODELS, ModelSpec
from .params import checked_inverse, transform_from_dict, transformed
from .pointfile import read_points
from .points import PointSet
from .result import FitResult
from .solvers import METHODS
from .transform import Helmert2DTransform, SimilarityTransform, Transform

__version__ = "0.1.0"

__all__ = [
    "CoordfitError", "FitResult", "MATCH_MODES", "find_pairs", "GeometryError",
    "Helmert2DTransform", "InputError",
    "METHODS", "MODELS", "MatchError", "ModelSpec", "Pairing", "PointSet", "SimilarityTransform",
    "Transform", "checked_inverse", "fit", "match_by_name", "read_points",
    "transform_from_dict", "transformed",
]
