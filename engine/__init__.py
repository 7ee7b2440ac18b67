"""coordfit engine: rigorous 3D coordinate transformations between point sets.

Pure numpy/scipy. The public API:

* :class:`PointSet`, :func:`read_points` -- point tables in;
* :func:`fit` -> :class:`FitResult` -- pairing, estimation and statistics, its options
  in groups (:class:`Matching`, :class:`Observations`, :class:`Tests`);
* :class:`Transform`, :class:`SimilarityTransform`, :class:`Helmert2DTransform`
  -- apply, inverse, compose, parameter views;
* :mod:`coordfit.engine.errors` -- the exception family (exit codes 2, 3, 4).

The two papers the models, solvers and matching modes cite by short name:

* Li et al. 2015 -- Li Mingci, Huang Guiping, Li Bing, Zhou Keqin, Zhang Shuying,
  Lin Dexin, "Problems of coordinate transformation in practice and their
  solutions" (坐标转换在应用中的问题及解决方法), Measurement Technique (计量技术)
  2015(8), doi:10.3969/j.issn.1000-0771.2015.08.07: the Rodrigues-matrix solvers,
  distance and free matching, the example of Table 1.
* Fu et al. -- Fu Yan, Laxmisha Rai, Chen Bin, Li Yi-Chao, "Establishing
  relationship between 3D co-ordinate systems" (一种在多三维协坐标系间建立联系的方法),
  School of Computer Science and Engineering, University of Electronic Science and
  Technology of China, Chengdu (no year, journal or DOI printed on the copy): the
  omega-phi-kappa angles and the 12-parameter form ``X_A = C (X_B - X_C)``.

Examples
--------
>>> from coordfit import engine
>>> src = engine.PointSet.from_array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], names="abc")
>>> dst = engine.PointSet.from_array([[5, 0, 0], [5, 1, 0], [4, 0, 0]], names="abc")
>>> result = engine.fit(src, dst, model="rigid")
>>> round(float(result.transform.opk_deg()[2]), 9)
90.0
"""
from .. import __version__  # noqa: F401  (read from the package metadata)
from .errors import CoordfitError, GeometryError, InputError, MatchError
from .fit import fit
from .fit_options import Matching, Observations, Tests
from .frames import Frame, LocalFrame, looks_geocentric
from .matching import MATCH_MODES, Pairing, find_pairs, match_by_name
from .models import MODELS, ModelSpec
from .parameters import checked_inverse, transformed
from .params import transform_from_dict
from .pointfile import read_points
from .points import PointSet
from .result import FitResult
from .solvers import METHODS
from .transform import Helmert2DTransform, SimilarityTransform, Transform

__all__ = [
    "CoordfitError", "FitResult", "Frame", "LocalFrame", "looks_geocentric", "MATCH_MODES",
    "find_pairs", "GeometryError",
    "Helmert2DTransform", "InputError", "Matching", "Observations", "Tests",
    "METHODS", "MODELS", "MatchError", "ModelSpec", "Pairing", "PointSet", "SimilarityTransform",
    "Transform", "checked_inverse", "fit", "match_by_name", "read_points",
    "transform_from_dict", "transformed",
]
