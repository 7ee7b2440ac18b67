"""GNSS site calibration: geographic points through PROJ onto a local grid.

* :mod:`coordfit.engine.site.crs` -- the measured CRS, the projection, the datum change, the geoid;
* :mod:`coordfit.engine.site.vertical` -- EPSG 1046 vertical offset and slope;
* :mod:`coordfit.engine.site.pipeline` -- the calibration as one transformation and PROJ pipeline;
* :mod:`coordfit.engine.site.fit` -- :func:`fit_site`, the two adjustments;
* :mod:`coordfit.engine.site.result` -- :class:`SiteResult`.
"""
from .fit import fit_site
from .result import SiteResult, VerticalFit
from .vertical import MODES as VERTICAL_MODES

__all__ = ["SiteResult", "VERTICAL_MODES", "VerticalFit", "fit_site"]
