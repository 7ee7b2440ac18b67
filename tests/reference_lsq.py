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
        base = residuals(vals)
        cols = []
        for k in free:
            h = mp.mpf("1e-25")
            moved = dict(vals)
            moved[k] = vals[k] + h
            cols.append([(a - b) / h for a, b in zip(residuals(moved), base)])
        return mp.matrix(cols).T, base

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
