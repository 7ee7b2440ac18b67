"""An independent 50-digit least-squares reference for the Helmert family (mpmath).

Written without any coordfit code: parameters in the user's frame (translation,
rotation angles of R = Rx(rx) Ry(ry) Rz(rz), scale), Gauss-Newton on the exact
model with a numerical Jacobian at 50 digits, covariance ``sigma0^2 (J^T P J)^-1``.
"""
import mpmath as mp

mp.mp.dps = 50


def _rot(rx, ry, rz):
    cx, sx, cy, sy, cz, sz = mp.cos(rx), mp.sin(rx), mp.cos(ry), mp.sin(ry), mp.cos(rz), mp.sin(rz)
    Rx = mp.matrix([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    Ry = mp.matrix([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    Rz = mp.matrix([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return Rx * Ry * Rz


def numeric_jacobian(fun, vals, free):
    """Forward differences (h = 1e-25) of the list ``fun(vals)`` by the ``free`` names:
    (matrix, value at ``vals`` as a column)."""
    base = fun(vals)
    cols = []
    for k in free:
        h = mp.mpf("1e-25")
        moved = dict(vals)
        moved[k] = vals[k] + h
        cols.append([(a - b) / h for a, b in zip(fun(moved), base)])
    return mp.matrix(cols).T, mp.matrix(base)


def helmert_reference(P, Q, start, free, weights=None, iterations=30):
    """Least squares of ``Q = s R P + t`` over the ``free`` names of
    ``tx ty tz rx ry rz s`` (the others stay at ``start``).

    Returns (values dict, std dict, sigma0) as mpmath numbers.
    """
    names = ["tx", "ty", "tz", "rx", "ry", "rz", "s"]
    x = {k: mp.mpf(repr(float(start[k]))) for k in names}
    P = [[mp.mpf(repr(float(c))) for c in p] for p in P]
    Q = [[mp.mpf(repr(float(c))) for c in q] for q in Q]
    w = [mp.mpf(1)] * len(P) if weights is None else [mp.mpf(repr(float(v))) for v in weights]

    def residuals(vals):
        R = _rot(vals["rx"], vals["ry"], vals["rz"])
        out = []
        for p, q in zip(P, Q):
            y = R * mp.matrix(p)
            for i, t in enumerate(("tx", "ty", "tz")):
                out.append(q[i] - vals["s"] * y[i] - vals[t])
        return out

    def jacobian(vals):
        J, base = numeric_jacobian(residuals, vals, free)
        return J, list(base)

    for _ in range(iterations):
        J, v = jacobian(x)
        W = mp.diag([w[i // 3] for i in range(len(v))])
        N = J.T * W * J
        g = J.T * W * mp.matrix(v)
        step = mp.lu_solve(N, g)
        for i, k in enumerate(free):
            x[k] -= step[i]  # v = q - f(x), so J = -df/dx
        if max(abs(s) for s in step) < mp.mpf("1e-40"):
            break
    J, v = jacobian(x)
    W = mp.diag([w[i // 3] for i in range(len(v))])
    vtpv = sum(W[i, i] * v[i] ** 2 for i in range(len(v)))
    dof = len(v) - len(free)
    sigma0 = mp.sqrt(vtpv / dof)
    Qxx = (J.T * W * J) ** -1
    std = {k: sigma0 * mp.sqrt(Qxx[i, i]) for i, k in enumerate(free)}
    return x, std, sigma0


def gauss_helmert_reference(P, Q, cov_source, cov_target, start, free, iterations=40):
    """Errors in both sets with a full 3x3 covariance per point (either set's may be None):
    the condition ``q - e_t = s R (p - e_s) + t``, solved at 50 digits by minimising
    ``sum f' M^-1 f`` (``f = q - s R p - t``, ``M = S_t + s^2 R S_s R'``), Gauss-Newton on
    ``L^-1 f`` (``L L' = M``, both differentiated numerically, so the derivative of ``M`` is
    in), and the Gauss-Helmert covariance ``sigma0^2 (sum A' M^-1 A)^-1`` with ``A`` at the
    corrected source points ``p - e_s``, ``e_s = -S_s s R' M^-1 f``.

    Returns (values dict, std dict, sigma0) as mpmath numbers.
    """
    names = ["tx", "ty", "tz", "rx", "ry", "rz", "s"]
    x = {k: mp.mpf(repr(float(start[k]))) for k in names}

    def mpm(a):
        return mp.matrix([[mp.mpf(repr(float(c))) for c in row] for row in a])

    P = [mp.matrix([mp.mpf(repr(float(c))) for c in p]) for p in P]
    Q = [mp.matrix([mp.mpf(repr(float(c))) for c in q]) for q in Q]
    zero = mp.zeros(3, 3)
    Ss = [zero] * len(P) if cov_source is None else [mpm(c) for c in cov_source]
    St = [zero] * len(P) if cov_target is None else [mpm(c) for c in cov_target]

    def parts(vals, points=None):
        R = _rot(vals["rx"], vals["ry"], vals["rz"])
        s = vals["s"]
        t = mp.matrix([vals["tx"], vals["ty"], vals["tz"]])
        out = []
        for k, (p, q) in enumerate(zip(points or P, Q)):
            f = q - s * (R * p) - t
            M = St[k] + (s * s) * (R * Ss[k] * R.T)
            out.append((f, M, R, s))
        return out

    def whitened(vals):
        r = []
        for f, M, _, _ in parts(vals):
            r.extend(mp.lu_solve(mp.cholesky(M), f))
        return r

    for _ in range(iterations):
        J, r = numeric_jacobian(whitened, x, free)
        step = mp.lu_solve(J.T * J, J.T * r)
        for i, k in enumerate(free):
            x[k] -= step[i]
        # the forward differences (h = 1e-25) leave steps of about 1e-29
        if max(abs(v) for v in step) < mp.mpf("1e-24"):
            break
    pieces = parts(x)
    cost = sum((f.T * mp.lu_solve(M, f))[0] for f, M, _, _ in pieces)
    corrected = []
    for k, (f, M, R, s) in enumerate(pieces):
        lam = mp.lu_solve(M, f)
        corrected.append(P[k] + Ss[k] * (s * R.T) * lam)  # p - e_s

    def moved_points(vals):  # s R p_hat + t
        R = _rot(vals["rx"], vals["ry"], vals["rz"])
        t = mp.matrix([vals["tx"], vals["ty"], vals["tz"]])
        out = []
        for p in corrected:
            out.extend(vals["s"] * (R * p) + t)
        return out

    A, _ = numeric_jacobian(moved_points, x, free)
    N = mp.zeros(len(free), len(free))
    for k, (_, M, _, _) in enumerate(pieces):
        Ak = A[3 * k:3 * k + 3, :]
        N += Ak.T * mp.inverse(M) * Ak
    dof = 3 * len(P) - len(free)
    sigma0 = mp.sqrt(cost / dof)
    Qxx = N ** -1
    std = {k: sigma0 * mp.sqrt(Qxx[i, i]) for i, k in enumerate(free)}
    return x, std, sigma0
