"""The 12-parameter affine transform by linear least squares (SVD).

Fu et al., "Establishing relationship between 3D co-ordinate systems" (see
:mod:`engine`): ``X_A = C (X_B - X_C)`` with ``C1..C9`` and
``X_C, Y_C, Z_C``, which is ``target = A source + t`` with ``A = C`` and
``t = -C X_C``. Each target coordinate is a linear function of the source
coordinates, so the three rows of ``[A | t]`` are solved by one weighted
least-squares problem on centred coordinates (``numpy.linalg.lstsq`` uses the
SVD). Geometry that leaves the system underdetermined (fewer than 4 points,
coplanar points) is refused beforehand by :func:`coordfit.engine.geometry.check_geometry`.

Examples
--------
>>> import numpy as np
>>> p = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1]])
>>> A = np.array([[1.0, 0.2, 0], [0, 2, 0], [0.1, 0, 1]])
>>> T = solve_affine(p, p @ A.T + [1, 2, 3], None)
>>> bool(np.allclose(T.matrix, A)), bool(np.allclose(T.translation, [1, 2, 3]))
(True, True)
"""
from __future__ import annotations

import numpy as np

from ..geometry import centre
from ..transform import Transform
from .normal import PointDerivatives, Rows, dense_normal_equations

AFFINE_NAMES = tuple(f"a{i}{j}" for i in range(1, 4) for j in range(1, 4)) + ("tx", "ty", "tz")


def solve_affine(source: np.ndarray, target: np.ndarray, weights: np.ndarray | None
                 ) -> Transform:
    """Weighted least-squares affine transform ``target = A source + t``."""
    if weights is not None and np.ndim(weights) == 2:
        return _solve_affine_per_axis(source, target, weights)
    mu_p, pc = centre(source, weights)
    mu_q, qc = centre(target, weights)
    sw = np.ones(len(pc)) if weights is None else np.sqrt(weights)
    # In centred coordinates the translation of the centred frame is zero.
    A_t, *_ = np.linalg.lstsq(pc * sw[:, None], qc * sw[:, None], rcond=None)
    A = A_t.T
    return Transform(A, mu_q - A @ mu_p)


def _solve_affine_per_axis(source, target, weights) -> Transform:
    """Per-axis weights: each target coordinate is its own weighted linear problem."""
    A, t = np.zeros((3, 3)), np.zeros(3)
    for i in range(3):
        w = weights[:, i]
        mu_p, pc = centre(source, w)
        mu_q = np.average(target[:, i], weights=w)
        sw = np.sqrt(w)
        A[i], *_ = np.linalg.lstsq(pc * sw[:, None], (target[:, i] - mu_q) * sw, rcond=None)
        t[i] = mu_q - A[i] @ mu_p
    return Transform(A, t)


class AffineParametrization(PointDerivatives):
    """Linear residuals of the affine model about ``base`` (for the statistics).

    ``theta = [dA (9, row by row), dt_c (3)]`` in centred coordinates.
    """

    def __init__(self, source: np.ndarray, target: np.ndarray, weights: np.ndarray | None,
                 base: Transform):
        self.base = base
        self.mu_p, self.pc = centre(source, weights)
        self.mu_q, self.qc = centre(target, weights)
        self.dims = 3
        self.n_params = 12
        self.internal_names = list(AFFINE_NAMES)
        self.extent = float(np.abs(self.pc).max()) if len(self.pc) else 1.0
        self.tc0 = base.matrix @ self.mu_p + base.translation - self.mu_q

    def transform(self, theta: np.ndarray) -> Transform:
        A = self.base.matrix + np.asarray(theta[:9]).reshape(3, 3)
        tc = self.tc0 + np.asarray(theta[9:])
        return Transform(A, self.mu_q + tc - A @ self.mu_p)

    def residuals(self, theta: np.ndarray, rows: Rows = slice(None)) -> np.ndarray:
        A = self.base.matrix + np.asarray(theta[:9]).reshape(3, 3)
        return self.qc[rows] - self.pc[rows] @ A.T - (self.tc0 + np.asarray(theta[9:]))

    def jacobian(self, theta: np.ndarray, rows: Rows = slice(None)) -> np.ndarray:
        return self.jacobian_at(theta, self.jacobian_pc[rows])

    def jacobian_at(self, theta: np.ndarray, pc: np.ndarray) -> np.ndarray:
        """The Jacobian for centred source points ``pc`` (linear in them)."""
        J = np.zeros((len(pc), 3, 12))
        for i in range(3):
            J[:, i, 3 * i: 3 * i + 3] = -pc
            J[:, i, 9 + i] = -1.0
        return J

    def normal_equations(self, theta: np.ndarray, weights: np.ndarray | None
                         ) -> tuple[np.ndarray, np.ndarray, float]:
        return dense_normal_equations(self, theta, weights)

    def step_effect(self, step: np.ndarray) -> float:
        """Largest coordinate change the parameter ``step`` causes: the translation's plus
        the matrix rows' over the points' extent."""
        step = np.asarray(step, dtype=float)
        return float(np.abs(step[9:]).max() + np.abs(step[:9]).reshape(3, 3).sum(1).max()
                     * self.extent)

    def step_limits(self) -> tuple[float, float]:
        """A first step's effect that ends an iteration, and the rounding of the
        coordinates (see :func:`~coordfit.engine.solvers.gauss_newton.converged`)."""
        return 1e-12 * self.extent, 1e-15 * self.extent
