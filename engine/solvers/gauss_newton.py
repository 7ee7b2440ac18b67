"""Rigorous Gauss-Newton adjustment of the rigid / similarity family.

The model is linearised about a current estimate ``(s0, R0, t0)`` in centred
coordinates, ``q_c = s exp([d]x) R0 p_c + t_c``, with the internal parameters
``theta = [dt_c (3), d (3 rotation-vector increments), ds]``, whatever is
locked: centring keeps UTM and ECEF coordinates exact. A locked translation
holds in the user's frame (``t_k = 0``), so its centred component follows the
rotation and scale, ``t_c,k = s (R mu_p)_k - mu_q,k``, and carries their lever
arm. Locked rotation axes simply drop their columns: a rotation about one
axis only stays about that axis because its increments do. The same
linearisation at any solver's estimate gives every result its covariance.

Examples
--------
>>> import numpy as np
>>> from coordfit.engine.models import ModelSpec
>>> from coordfit.engine.transform import SimilarityTransform
>>> p = np.random.default_rng(1).uniform(-50, 50, (8, 3))
>>> truth = SimilarityTransform.from_helmert(10, -5, 3, 2.0, -1.0, 30.0, 12.0)
>>> T, rounds = solve_lsq(p, truth(p), None, ModelSpec.build("similarity"))
>>> bool(np.allclose(T.matrix, truth.matrix, atol=1e-12)), rounds <= 3
(True, True)
"""
from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..geometry import centre
from ..models import ModelSpec
from ..rotations import ARCSEC_PER_RAD, cross_sum, euler_xyz_rates, rotvec_to_matrix, skew
from ..transform import Helmert2DTransform, SimilarityTransform
from .closed_form import solve_closed_form
from .normal import PointDerivatives, Rows, dense_normal_equations

# Order of the internal parameters before locked ones are dropped.
_INTERNAL = ("tx", "ty", "tz", "rx", "ry", "rz", "scale")
_MINUS_IDENTITY = -np.eye(3)  # the translations' block of the Jacobian
# the reported angles whose derivatives angle_rows gives
ANGLE_VALUES = ("rx_arcsec", "ry_arcsec", "rz_arcsec", "omega_deg", "phi_deg", "kappa_deg",
                "angle_deg")


class SimilarityParametrization(PointDerivatives):
    """Residuals and Jacobian of ``spec`` linearised about ``base``.

    Parameters
    ----------
    source, target : ndarray, shape (n, 3)
    weights : ndarray, shape (n,), optional
    spec : ModelSpec
        rigid, similarity, translation or helmert2d.
    base : SimilarityTransform
        Linearisation point; ``theta = 0`` reproduces it.
    """

    def __init__(self, source: np.ndarray, target: np.ndarray, weights: np.ndarray | None,
                 spec: ModelSpec, base: SimilarityTransform):
        self.spec = spec
        self.base = base
        self.mu_p, self.pc = centre(source, weights)
        self.mu_q, self.qc = centre(target, weights)
        self.locked_t = list(spec.locked_translation_axes)
        self.dims = spec.dims
        free = set(spec.free_parameters)
        self.extent = float(np.abs(self.pc).max()) if len(self.pc) else 1.0
        self.free = [i for i, p in enumerate(_INTERNAL) if p in free]
        # translation of the centred frame: q_c = s R p_c + t_c
        self.tc0 = base.scale * base.rotation @ self.mu_p + base.translation - self.mu_q

    @property
    def n_params(self) -> int:  # type: ignore[override]  # read-only: follows the free ones
        return len(self.free)

    @property
    def translation_columns(self) -> tuple:
        """Columns of theta that move only the translation (not rotation or scale)."""
        return tuple(k for k, name in enumerate(self.internal_names) if name.startswith("t"))

    @property
    def scale_column(self) -> int | None:
        """The column of theta that is the scale increment (None when it is held)."""
        names = self.internal_names
        return names.index("scale") if "scale" in names else None

    @property
    def internal_names(self) -> list:
        """Names of the free internal parameters, in order."""
        return [_INTERNAL[i] for i in self.free]

    def angle_rows(self, convention: str) -> dict | None:
        """Exact ``d value / d theta`` of the reported angles at ``theta = 0``: the
        Helmert angles (arc-seconds, in ``convention``), omega, phi, kappa (degrees) and
        a plane rotation's angle; None at gimbal lock (no derivative exists there).

        The rotation increments turn ``R = exp([d]x) R0``; the coordinate-frame angles
        are those of ``R^T``, which turns by ``-R0^T d``.
        """
        R0 = self.base.rotation
        to_opk = euler_xyz_rates(R0)
        to_helmert = to_opk if convention == "position_vector" else euler_xyz_rates(R0.T)
        if to_opk is None or to_helmert is None:
            return None
        if convention != "position_vector":
            to_helmert = -to_helmert @ R0.T
        full = np.zeros((7, 7))  # the values' derivatives by all 7 internal parameters
        full[:3, 3:6] = to_helmert * ARCSEC_PER_RAD
        full[3:6, 3:6] = np.degrees(to_opk)
        full[6, 5] = np.degrees(1.0)  # a plane rotation turns with the increment about Z
        return dict(zip(ANGLE_VALUES, full[:, self.free]))

    def _rotation(self, full) -> np.ndarray:
        """``exp([d]x) R0`` for the rotation increments ``d`` of ``full`` (R0 itself at
        ``d = 0``, where every statistic is taken)."""
        d = full[3:6]
        if not d.any():
            return self.base.rotation
        return rotvec_to_matrix(d) @ self.base.rotation

    def _full(self, theta):
        full = np.zeros(7)
        full[self.free] = theta
        return full

    def _tc(self, full, R, s) -> np.ndarray:
        """The translation of the centred frame; locked components follow R and s."""
        tc = self.tc0 + full[:3]
        if self.locked_t:
            m = s * R @ self.mu_p
            tc[self.locked_t] = m[self.locked_t] - self.mu_q[self.locked_t]
        return tc

    def transform(self, theta: np.ndarray) -> SimilarityTransform:
        """The transform at ``theta`` (internal, free parameters only)."""
        full = self._full(theta)
        R = self._rotation(full)
        s = self.base.scale + full[6]
        t = self.mu_q + self._tc(full, R, s) - s * R @ self.mu_p
        t[self.locked_t] = 0.0
        if self.spec.name == "helmert2d":
            angle = float(np.degrees(np.arctan2(R[1, 0], R[0, 0])))
            return Helmert2DTransform(s, angle, t[0], t[1])
        return SimilarityTransform(s, R, t, kind=self.spec.name)

    def _rotated(self, theta, rows=slice(None)):
        full = self._full(theta)
        R = self._rotation(full)
        return full, R, self.pc[rows] @ R.T

    def residuals(self, theta: np.ndarray, rows: Rows = slice(None)) -> np.ndarray:
        """``v = q_c - (s R p_c + t_c)``, shape (n, dims), for the points ``rows``."""
        full, R, v = self._rotated(theta, rows)
        s = self.base.scale + full[6]
        v *= -s  # in place: v = q_c - s y - t_c with one array
        v += self.qc[rows]
        v -= self._tc(full, R, s)
        return v[:, : self.dims]

    def normal_equations(self, theta: np.ndarray, weights: np.ndarray | None
                         ) -> tuple[np.ndarray, np.ndarray, float]:
        """``N = J^T P J``, ``g = J^T P v`` and the cost ``v^T P v``.

        In 3D they are summed in closed form from ``y = R p_c`` and ``v``
        without forming J (the Jacobian blocks are ``-I``, ``s [y]x``, ``-y``).
        """
        if self.dims != 3 or self.locked_t or (weights is not None and weights.ndim == 2):
            return dense_normal_equations(self, theta, weights)
        full, _, y = self._rotated(theta)
        s = self.base.scale + full[6]
        v = self.qc - s * y - (self.tc0 + full[:3])
        if weights is None:
            wy, wv, sum_w = y, v, float(len(y))
        else:
            wy, wv, sum_w = weights[:, None] * y, weights[:, None] * v, weights.sum()
        sum_wy = wy.sum(axis=0)
        yy = wy.T @ y                                   # sum w y y^T
        yv = y.T @ wv                                   # sum w y v^T
        N = np.zeros((7, 7))
        N[:3, :3] = np.eye(3) * sum_w
        N[:3, 3:6] = -s * skew(sum_wy)
        N[:3, 6] = sum_wy
        N[3:6, 3:6] = s * s * (np.trace(yy) * np.eye(3) - yy)
        N[6, 6] = np.trace(yy)                          # the rotation-scale block is zero
        N = np.triu(N) + np.triu(N, 1).T
        g = np.concatenate([-wv.sum(axis=0), -s * cross_sum(yv), [-np.trace(yv)]])
        cost = float(np.einsum("ij,ij->", v, wv))
        f = self.free
        return N[np.ix_(f, f)], g[f], cost

    def jacobian(self, theta: np.ndarray, rows: Rows = slice(None)) -> np.ndarray:
        """``d v / d theta``, shape (n, dims, n_params), for the points ``rows``."""
        return self.jacobian_at(theta, self.jacobian_pc[rows])

    def step_effect(self, step: np.ndarray) -> float:
        """Largest coordinate change the parameter ``step`` causes (see :func:`_effect`)."""
        return _effect(self, step)

    def step_limits(self) -> tuple[float, float]:
        """A first step's effect that ends the iteration and the rounding of the
        coordinates (see :func:`converged`)."""
        return _negligible(self), _rounding(self)

    def jacobian_at(self, theta: np.ndarray, pc: np.ndarray) -> np.ndarray:
        """The Jacobian for centred source points ``pc`` (affine in them)."""
        full = self._full(theta)
        R = self._rotation(full)
        y = pc @ R.T
        s = self.base.scale + full[6]
        n = len(y)
        J = np.zeros((n, 3, 7))
        J[:, :, :3] = _MINUS_IDENTITY
        # d(exp([d]x) y)/dd = -[y]x, so dv/dd = s [y]x
        J[:, 0, 4], J[:, 0, 5] = -s * y[:, 2], s * y[:, 1]
        J[:, 1, 3], J[:, 1, 5] = s * y[:, 2], -s * y[:, 0]
        J[:, 2, 3], J[:, 2, 4] = -s * y[:, 1], s * y[:, 0]
        J[:, :, 6] = -y
        if self.locked_t:
            # a locked component's t_c,k = s (R mu_p)_k moves with rotation and scale
            m = R @ self.mu_p
            lever = skew(m)
            for k in self.locked_t:
                J[:, k, 3:6] += s * lever[k]
                J[:, k, 6] -= m[k]
        if self.dims == 3 and len(self.free) == 7:
            return J
        return J[:, : self.dims][:, :, self.free]


def equilibrated_inverse(N: np.ndarray) -> np.ndarray:
    """``N^-1`` of a symmetric normal matrix, computed on ``D N D`` with
    ``D = diag(N)^-1/2`` so that parameters of very different size (metres of
    translation, radians of rotation, far from the origin) lose nothing. A
    rank-deficient matrix gives its pseudo-inverse (only exact degeneracy is cut).

    Examples
    --------
    >>> N = np.diag([1e20, 1e-4])
    >>> np.allclose(equilibrated_inverse(N), np.diag([1e-20, 1e4]))
    True
    """
    d = np.sqrt(np.abs(np.diag(N)))
    d[d == 0] = 1.0
    Ns = N / np.outer(d, d)
    try:
        inv = np.linalg.inv(Ns)
        eig = np.abs(np.linalg.eigvalsh(Ns))  # its condition number (Ns is symmetric)
        if not np.isfinite(inv).all() or eig.max() > 1e14 * eig.min():
            raise np.linalg.LinAlgError
    except np.linalg.LinAlgError:
        inv = np.linalg.pinv(Ns, rcond=1e-14, hermitian=True)
    return inv / np.outer(d, d)


def equilibrated_solve(N: np.ndarray, g: np.ndarray) -> np.ndarray:
    """``N^-1 g`` through :func:`equilibrated_inverse`."""
    return equilibrated_inverse(N) @ g


def _effect(param, step) -> float:
    """Largest coordinate change a parameter step causes (user units): a translation moves
    the points by itself, a rotation or scale step by its size times the lever arm, the
    points' extent about their centroid plus, when a translation is locked, the distance
    ``|mu|`` of the centroid from the origin (the locked component follows ``s R mu``).

    Examples
    --------
    >>> from types import SimpleNamespace
    >>> param = SimpleNamespace(extent=10.0, mu_p=np.array([3e6, 4e6, 0.0]), locked_t=[2],
    ...                         _full=lambda step: np.asarray(step, dtype=float))
    >>> _effect(param, [0, 0, 0, 1e-12, 0, 0, 0])
    5.00001e-06
    """
    full = param._full(step)
    lever = param.extent + _centroid_lever(param)
    return float(max(np.abs(full[:3]).max(), np.abs(full[3:]).max() * lever))


def _centroid_lever(param) -> float:
    """With a locked translation the rotation turns about the origin, not the centroid:
    the centroid's distance is a lever arm too (0 without a lock)."""
    return float(np.linalg.norm(param.mu_p)) if param.locked_t else 0.0


def _negligible(param) -> float:
    """A first step's effect below which the start is converged once the step is taken:
    1e-12 of the extent, plus, with a locked translation, the rounding of coordinates of
    the centroid's size."""
    return 1e-12 * param.extent + 1e-15 * _centroid_lever(param)


def _rounding(param) -> float:
    """A step's effect at the rounding of the coordinates (a few ulps of the extent and,
    with a locked translation, of the centroid's distance): nothing is left to gain."""
    return 1e-15 * (param.extent + _centroid_lever(param))


# steps that in a row no longer shrink to half the last one: the iteration has reached
# the accuracy its sums allow (above the rounding of the coordinates, e.g. a large misfit
# levered by a far centroid), and ends there
STALLED_STEPS = 3


class StepControl:
    """When a Gauss-Newton or Gauss-Helmert iteration ends, from the effects of its steps
    on the points: :func:`converged` for each step, and the end after
    :data:`STALLED_STEPS` steps in a row that no longer shrink to half the last.

    Examples
    --------
    >>> control = StepControl(negligible=1e-12, rounding=1e-15)
    >>> control.judge(1e-3)                   # a first step: go on, take it
    (False, True)
    >>> for effect in (0.9e-3, 0.8e-3, 0.7e-3):
    ...     control.taken(control.previous or 1e-3)
    ...     control.judge(effect)
    (False, True)
    (False, True)
    (True, False)
    """

    def __init__(self, negligible: float, rounding: float):
        self.negligible, self.rounding = negligible, rounding
        self.previous: float | None = None  # the last step's effect as taken
        self.stalls = 0

    def judge(self, effect: float) -> tuple[bool, bool]:
        """``stop, take`` for a step of ``effect``: whether it ends the iteration, and
        whether it is still taken."""
        shrinking = self.previous is None or effect <= 0.5 * self.previous
        self.stalls = 0 if shrinking else self.stalls + 1
        if self.stalls >= STALLED_STEPS:
            return True, False
        return converged(effect, self.previous, self.negligible, self.rounding)

    def small(self, predicted: float, current: float, effect: float) -> bool:
        """Whether the step is taken whole (see :func:`small_step`)."""
        return small_step(predicted, current, effect, self.previous)

    def taken(self, effect: float) -> None:
        """A step moved the points by ``effect`` (its share after step halving)."""
        self.previous = effect


def converged(effect: float, previous: float | None, negligible: float,
              rounding: float) -> tuple[bool, bool]:
    """Whether a Gauss-Newton step of ``effect`` on the points (``previous``: the last
    step's, None for the first) ends the iteration, and whether it is still taken.

    A step at the rounding of the coordinates is not taken: it is noise. Gauss-Newton
    converges linearly at the rate ``effect / previous`` (about the residuals over the
    extent), so the step after this one would move the points by ``effect**2 /
    previous``: when that is at the rounding level this step is the last, taken without
    evaluating the model again. A first step has no rate yet: it is the last when it is
    ``negligible`` (its successor is then far below rounding for any fit whose residuals
    are small against the extent). A ``negligible`` step that no longer shrinks has
    reached the rounding of the sums: it is the last too.

    Returns
    -------
    stop, take : bool

    Examples
    --------
    >>> converged(1e-17, 1e-9, 1e-12, 1e-15)    # at rounding: stop, not taken
    (True, False)
    >>> converged(4e-9, 1e-4, 1e-12, 1e-15)     # the next one would be 1.6e-13: go on
    (False, True)
    >>> converged(4e-12, 3e-7, 1e-12, 1e-15)    # the next one would be 5e-17: the last
    (True, True)
    >>> converged(1e-3, 1e-4, 1e-12, 1e-15)     # growing after a halved step: go on
    (False, True)
    """
    if not effect >= rounding:
        return True, False
    if previous is None:
        return effect < negligible, True
    levelled = effect > 0.5 * previous and effect < negligible
    return effect * effect < rounding * previous or levelled, True


def step_halving(cost_at: Callable[[float], tuple], current: float, small: bool
                 ) -> tuple | None:
    """The first of the factors 1, 1/2, 1/4, ... (down to 1e-6) at which a step does not
    raise the cost ``current``: ``(factor, *cost_at(factor))``, or None.

    ``cost_at(factor)`` returns the cost there first (then whatever else the caller keeps).
    A ``small`` step, whose predicted fall of the cost is below the cost's own rounding
    while the steps shrink, is taken whole: the cost cannot tell it from noise.

    Examples
    --------
    >>> step_halving(lambda f: ((1 - 3 * f) ** 2,), 1.0, False)[0]  # overshoots at 1
    0.5
    """
    factor = 1.0
    while factor > 1e-6:
        out = cost_at(factor)
        if out[0] <= current * (1 + 1e-15) + 1e-300 or small:
            return (factor, *out)
        factor *= 0.5
    return None


def small_step(predicted: float, current: float, effect: float, previous: float | None
               ) -> bool:
    """Whether a step's predicted fall of the cost is too small for the cost to resolve
    (1e-8 of it: the cost's rounding at large extent-to-noise ratios is not far below)
    while the iteration converges (it is the first step, or less than half the last)."""
    return predicted <= 1e-8 * current and (previous is None or effect < 0.5 * previous)


def gauss_newton(param: SimilarityParametrization, weights: np.ndarray | None, *,
                 max_iter: int = 50) -> tuple[np.ndarray, int]:
    """Minimise ``sum w |v|^2`` from ``theta = 0`` by Gauss-Newton with step halving,
    until the step is at the rounding of the coordinates (see :func:`converged`).

    Returns the final ``theta`` and the number of iterations.
    """
    theta = np.zeros(param.n_params)
    if param.n_params == 0:
        return theta, 0
    it, control = 0, StepControl(*param.step_limits())
    N, g, current = param.normal_equations(theta, weights)
    for it in range(1, max_iter + 1):  # noqa: B007 - the count is returned
        step = -equilibrated_solve(N, g)
        predicted = -g @ step  # Gauss-Newton's predicted fall of the cost
        effect = param.step_effect(step)
        stop, take = control.judge(effect)
        if not (predicted > 0 and take):
            break
        if stop:  # the last step, well inside the linearisation: not evaluated again
            theta = theta + step
            break

        def cost_at(factor, theta=theta, step=step):
            N, g, c = param.normal_equations(theta + factor * step, weights)
            return c, N, g

        found = step_halving(cost_at, current, control.small(predicted, current, effect))
        if found is None:
            break
        lam, current, N, g = found
        theta = theta + lam * step
        control.taken(lam * effect)
    return theta, it


def solve_lsq(source: np.ndarray, target: np.ndarray, weights: np.ndarray | None,
              spec: ModelSpec, start: SimilarityTransform | None = None
              ) -> tuple[SimilarityTransform, int]:
    """Rigorous least squares for the rigid / similarity family.

    Starts from the closed-form optimum of the same model without locked
    translations (``start`` overrides) and iterates Gauss-Newton.

    Returns
    -------
    transform : SimilarityTransform
    iterations : int
    """
    if start is None:
        start_spec = ModelSpec(spec.name, spec.fixed_scale,
                               tuple(p for p in spec.locked if not p.startswith("t")))
        start = solve_closed_form(source, target, weights, start_spec)
        locked_t = list(spec.locked_translation_axes)
        if locked_t:
            t = start.translation.copy()
            t[locked_t] = 0.0
            start = SimilarityTransform(start.scale, start.rotation, t, kind=start.kind)
    param = SimilarityParametrization(source, target, weights, spec, start)
    theta, iterations = gauss_newton(param, weights)
    return param.transform(theta), iterations
