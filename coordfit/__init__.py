"""coordfit: rigorous 3D coordinate transformations between point tables, with an Excel add-in.

The installed distribution holds one top-level package, ``coordfit``:

* :mod:`coordfit.engine` -- point sets, models, solvers, matching and the statistics
  (numpy and scipy; pyproj for the GNSS site calibration);
* :mod:`coordfit.excel_addin` -- the application (settings, jobs, batch) and its front
  ends: the ``coordfit`` command line, the Excel functions and the live script;
* :mod:`coordfit.examples` -- the bundled example tables.

Importing this package loads neither of them.

Examples
--------
>>> import coordfit
>>> coordfit.__version__.count(".") >= 1
True
"""
from importlib.metadata import version

# the one place the version is read: the package metadata written from pyproject.toml
__version__ = version("coordfit")
