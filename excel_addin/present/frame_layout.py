"""What a fit between CRSs, or with a geocentric reference, adds to the report's Summary.

:func:`frame_rows` gives the Summary's rows of a result's frame: the measured and
reference CRSs, that the fit ran in geocentric coordinates, and the local frame of
the residuals (dE, dN, dU). A result without a frame has none.

Examples
--------
>>> import numpy as np; from coordfit import engine
>>> P = np.array([[4157222.5, 664789.3, 4774952.1], [4149043.3, 688836.4, 4778632.2],
...               [4172803.5, 690340.1, 4758129.8], [4177148.4, 642997.6, 4760764.8]])
>>> r = engine.fit(engine.PointSet.from_array(P), engine.PointSet.from_array(P + 0.01))
>>> [row[0] for row in frame_rows(r)]
['Residual frame']
"""
from __future__ import annotations

from ...engine.result import FitResult


def frame_rows(result: FitResult) -> list[list]:
    """The Summary's rows (label, value) of ``result``'s frame; none without one."""
    frame = getattr(result, "frame", None)
    if frame is None:
        return []
    rows = []
    if frame.converts:
        rows += [["Measured CRS", frame.measured_crs or "plain coordinates"],
                 ["Reference CRS", frame.reference_crs or "plain coordinates"],
                 ["Fitted in", "geocentric coordinates (the PROJ pipeline goes from the "
                               "measured CRS to the reference CRS)"]]
    local = frame.local
    if local is not None:
        how = " (recognised by the points' distance from the origin)" if (
            local.how == "recognised") else ""
        rows.append(["Residual frame", f"dE, dN, dU at latitude {local.lat:.6f}, longitude "
                                       f"{local.lon:.6f} ({local.ellipsoid}){how}; "
                                       "dH = hypot(dE, dN)"])
    return rows
