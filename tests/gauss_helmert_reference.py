"""An independent errors-in-variables reference for the 3D similarity transformation.

Written without any coordfit code (numpy and scipy only) and without eliminating the
corrections: the unknowns are the seven parameters *and* the adjusted ("true") source
points, the observations are both point sets, and scipy's ``least_squares`` minimises
the weighted sum of squares of the corrections to both sets, ``vₛᵀ Σₛ⁻¹ vₛ + vₜᵀ Σₜ⁻¹ vₜ``.
The model is ``q + v_t = s R (p + v_s) + t`` per point, ``p`` the measured (source)
point with covariance ``Σₛ``, ``q`` the reference (target) point with covariance ``Σₜ``.
The rotation is ``R = Rx(a) Ry(b) Rz(c) R0`` with small angles about the closed-form
start ``R0``, the scale a factor.

Counting from first principles: ``6n`` observations (three coordinates of each point of
both sets), ``3n + 7`` unknowns (the adjusted source points and the parameters), so
``dof = 3n - 7``; ``sigma0 = sqrt(vᵀPv / dof)``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

N_PARAMS = 7  # tx, ty, tz, three rotation angles, scale


def sigma_blocks(sigmas, n):
    """Diagonal 3x3 covariances (n, 3, 3) from sigmas per point (n,) or per axis (n, 3)."""
    s = np.asarray(sigmas, dtype=float)
    s = np.broadcast_to(s[:, None] if s.ndim == 1 else s, (n, 3))
    out = np.zeros((n, 3, 3))
    out[:, [0, 1, 2], [0, 1, 2]] = s ** 2
    return out


def umeyama(P, Q):
    """Closed-form (Horn/Umeyama, SVD) similarity ``Q ≈ s R P + t``, no reflection.

    Returns ``(s, R, t)``.

    Examples
    --------
    >>> P = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    >>> s, R, t = umeyama(P, 2 * P + 5)
    >>> round(s, 12), np.allclose(R, np.eye(3)), t.round(12).tolist()
    (2.0, True, [5.0, 5.0, 5.0])
    """
    P, Q = np.asarray(P, dtype=float), np.asarray(Q, dtype=float)
    cp, cq = P.mean(axis=0), Q.mean(axis=0)
    A, B = P - cp, Q - cq
    U, S, Vt = np.linalg.svd(B.T @ A)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    R = U @ D @ Vt
    s = float(np.trace(np.diag(S) @ D) / np.sum(A * A))
    return s, R, cq - s * R @ cp


def _rot(a, b, c):
    """``Rx(a) Ry(b) Rz(c)`` and its three derivatives by ``a``, ``b``, ``c``."""
    ca, sa, cb, sb, cc, sc = np.cos(a), np.sin(a), np.cos(b), np.sin(b), np.cos(c), np.sin(c)
    Rx = np.array([[1, 0, 0], [0, ca, -sa], [0, sa, ca]])
    Ry = np.array([[cb, 0, sb], [0, 1, 0], [-sb, 0, cb]])
    Rz = np.array([[cc, -sc, 0], [sc, cc, 0], [0, 0, 1]])
    dRx = np.array([[0, 0, 0], [0, -sa, -ca], [0, ca, -sa]])
    dRy = np.array([[-sb, 0, cb], [0, 0, 0], [-cb, 0, -sb]])
    dRz = np.array([[-sc, -cc, 0], [cc, -sc, 0], [0, 0, 0]])
    return Rx @ Ry @ Rz, (dRx @ Ry @ Rz, Rx @ dRy @ Rz, Rx @ Ry @ dRz)


@dataclass
class ErrorsInVariablesSolution:
    """The optimum of :func:`errors_in_variables_similarity`.

    ``v_source = p̂ - p`` and ``v_target = q̂ - q`` are the corrections of the observations
    (n, 3), ``points`` the adjusted source points ``p̂``; ``cov_ts`` is the covariance
    (a posteriori, ``sigma0²`` times the cofactors) of ``(tx, ty, tz, s)``, which does not
    depend on how the rotation is parametrised.
    """

    scale: float
    rotation: np.ndarray
    translation: np.ndarray
    points: np.ndarray
    v_source: np.ndarray
    v_target: np.ndarray
    vtpv: float
    n_observations: int
    n_unknowns: int
    dof: int
    sigma0: float
    cov_ts: np.ndarray
    result: object  # scipy's OptimizeResult
    polish_steps: list  # sizes of the Gauss-Newton steps taken after it (whitened units)

    def __call__(self, P):
        return self.scale * np.asarray(P, dtype=float) @ self.rotation.T + self.translation


def errors_in_variables_similarity(P, Q, cov_source, cov_target, start, *, method="lm"):
    """Errors in both sets: minimise the weighted squares of the corrections of both sets.

    Parameters
    ----------
    P, Q : array_like, shape (n, 3)
        Measured (source) and reference (target) coordinates.
    cov_source, cov_target : array_like, shape (n, 3, 3)
        Each point's covariance (absolute; :func:`sigma_blocks` builds diagonal ones).
    start : tuple
        ``(s, R, t)`` to start from, e.g. :func:`umeyama`; the adjusted points start at ``P``.
    method : {"lm", "trf"}
        scipy's ``least_squares`` method; run with ``xtol = ftol = gtol = 1e-15`` on the
        analytic Jacobian of the whitened corrections ``L⁻¹ v`` (``L Lᵀ = Σ``).

    Near the optimum the cost changes by less than its own rounding long before the
    gradient vanishes, so ``least_squares`` stops on ``xtol`` a few 1e-9 rad short of the
    stationary point (seen with full covariances); Gauss-Newton steps on the same
    residuals and Jacobian (``lstsq``) then finish it, each taken while the step shrinks.

    Returns
    -------
    ErrorsInVariablesSolution
        Parameters, corrections of both sets, ``vᵀPv``, the counts, ``sigma0``.

    Examples
    --------
    >>> rng = np.random.default_rng(1)
    >>> P0 = rng.uniform(-10, 10, (6, 3))
    >>> Q = 2.0 * P0 + 1.0 + rng.normal(0, 0.01, P0.shape)
    >>> P = P0 + rng.normal(0, 0.01, P0.shape)
    >>> cov = sigma_blocks(np.full(6, 0.01), 6)
    >>> sol = errors_in_variables_similarity(P, Q, cov, cov, umeyama(P, Q))
    >>> sol.n_observations, sol.n_unknowns, sol.dof
    (36, 25, 11)
    >>> bool(abs(sol.scale - 2.0) < 1e-3), bool(0.3 < sol.sigma0 < 3)
    (True, True)
    """
    P, Q = np.asarray(P, dtype=float), np.asarray(Q, dtype=float)
    n = len(P)
    Ws = np.linalg.inv(np.linalg.cholesky(np.asarray(cov_source, dtype=float)))  # L⁻¹
    Wt = np.linalg.inv(np.linalg.cholesky(np.asarray(cov_target, dtype=float)))
    # centred coordinates: q' = s R p' + t' with t' = t - cq + s R cp
    cp, cq = P.mean(axis=0), Q.mean(axis=0)
    Pc, Qc = P - cp, Q - cq
    s0, R0, t0 = start
    R0 = np.asarray(R0, dtype=float)
    x0 = np.r_[np.asarray(t0, dtype=float) - cq + s0 * R0 @ cp, 0.0, 0.0, 0.0, s0, Pc.ravel()]

    def unpack(x):
        R, dR = _rot(*x[3:6])
        return x[:3], R @ R0, [d @ R0 for d in dR], x[6], x[7:].reshape(n, 3)

    def corrections(x):
        t, R, _, s, X = unpack(x)
        return X - Pc, s * X @ R.T + t - Qc

    def fun(x):
        vs, vt = corrections(x)
        return np.r_[np.einsum("kij,kj->ki", Ws, vs).ravel(),
                     np.einsum("kij,kj->ki", Wt, vt).ravel()]

    def jac(x):
        t, R, dR, s, X = unpack(x)
        J = np.zeros((6 * n, N_PARAMS + 3 * n))
        for k in range(n):
            rs, rt, cx = slice(3 * k, 3 * k + 3), slice(3 * n + 3 * k, 3 * n + 3 * k + 3), \
                slice(N_PARAMS + 3 * k, N_PARAMS + 3 * k + 3)
            J[rs, cx] = Ws[k]
            J[rt, 0:3] = Wt[k]
            for j in range(3):
                J[rt, 3 + j] = Wt[k] @ (s * dR[j] @ X[k])
            J[rt, 6] = Wt[k] @ (R @ X[k])
            J[rt, cx] = Wt[k] @ (s * R)
        return J

    out = least_squares(fun, x0, jac=jac, method=method, x_scale="jac",
                        xtol=1e-15, ftol=1e-15, gtol=1e-15, max_nfev=10_000)
    x, polish = _gauss_newton_polish(fun, jac, out.x)
    # a reference that did not converge proves nothing: a further Gauss-Newton step from
    # x must be nothing (parameters in radians, metres and scale)
    step = np.linalg.lstsq(jac(x), -fun(x), rcond=None)[0]
    if not out.success or np.abs(step).max() > 1e-10 * max(1.0, np.abs(x).max()):
        raise RuntimeError(f"the errors-in-variables reference did not converge "
                           f"(status {out.status}, next step {np.abs(step).max():.3g})")
    t, R, dR, s, X = unpack(x)
    vs, vt = corrections(x)
    r = fun(x)
    vtpv = float(r @ r)
    m, u = 6 * n, 3 * n + N_PARAMS  # observations: both sets; unknowns: points and params
    dof = m - u
    sigma0 = float(np.sqrt(vtpv / dof))
    Rj = np.linalg.qr(jac(x), mode="r")
    Rinv = np.linalg.inv(Rj)
    cof = (Rinv @ Rinv.T)[:N_PARAMS, :N_PARAMS]
    # t = t' + cq - s R cp from the centred translation t', the angles and the scale
    G = np.zeros((4, N_PARAMS))
    G[:3, :3], G[:3, 6], G[3, 6] = np.eye(3), -R @ cp, 1.0
    for j in range(3):
        G[:3, 3 + j] = -s * dR[j] @ cp
    return ErrorsInVariablesSolution(
        scale=float(s), rotation=R, translation=t + cq - s * R @ cp, points=X + cp,
        v_source=vs, v_target=vt, vtpv=vtpv, n_observations=m, n_unknowns=u, dof=dof,
        sigma0=sigma0, cov_ts=sigma0 ** 2 * G @ cof @ G.T, result=out, polish_steps=polish)


def _gauss_newton_polish(fun, jac, x, max_steps=20):
    """Gauss-Newton steps from ``x`` while they shrink; returns ``x`` and the step sizes
    (the steps' effect on the whitened residuals, ``|J dx|``)."""
    sizes = []
    for _ in range(max_steps):
        J = jac(x)
        dx = np.linalg.lstsq(J, -fun(x), rcond=None)[0]
        size = float(np.linalg.norm(J @ dx))
        if size == 0.0 or (sizes and size >= sizes[-1]):
            break
        x = x + dx
        sizes.append(size)
    return x, sizes
