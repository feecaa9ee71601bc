"""Compiled core of the batched Baseline-2 solver: Dinkelbach-Newton on one normalised slot at a time (numba).

The algorithm is the one described in :mod:`risjam.baselines.dinkelbach`; this module only runs it without numpy's
per-call overhead. At B = 1 a vectorised numpy step spends ~2 us per array operation on 20-100 element arrays and
~60 operations per step, which made the solver only 2-4x faster than pymanopt per slot; written as scalar loops over
the N elements of one (row, start) pair, a step costs well under a microsecond per element.

All functions work on the normalised problem gamma = |c + a^T v|^2 / (|d + b^T v|^2 + s) of ``_Problem``.
``error_model="numpy"``: a division by zero gives inf/nan (as under ``np.errstate(ignore)``), which the step
guards treat exactly as the numpy formulation did.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_HALF_PI = 0.5 * math.pi


@njit(cache=True, error_model="numpy")
def _angle(z: complex) -> float:
    return math.atan2(z.imag, z.real)


@njit(cache=True, error_model="numpy")
def _cis(x: float) -> complex:
    return complex(math.cos(x), math.sin(x))


@njit(cache=True, error_model="numpy")
def _abs2(z: complex) -> float:
    return z.real * z.real + z.imag * z.imag


@njit(cache=True, error_model="numpy")
def _rot(x: float) -> complex:
    """Cayley retraction (1 + j x/2) / (1 - j x/2): unit modulus, e^{j x} to third order, no trigonometry."""
    h = 0.25 * x * x
    return complex(1.0 - h, x) / (1.0 + h)


@njit(cache=True, error_model="numpy")
def best_phase(p0: float, p1: complex, q0: float, q1: complex) -> tuple[complex, float]:
    """argmax_phi (p0 + Re(p1 z)) / (q0 + Re(q1 z)), z = e^{j phi}, q0 > |q1|: the two stationary points in closed form.

    d/dphi = 0  <=>  Re(j (q0 p1 - p0 q1) z) = -Im(conj(p1) q1), since Re(j P) Re(Q) - Re(P) Re(j Q) = Im(conj(P) Q).
    Returns (z, ratio at z).
    """
    k = q0 * p1 - p0 * q1
    m = (p1.conjugate() * q1).imag
    ka = abs(k)
    x = m / (ka if ka > 0 else 1.0)
    ang = math.asin(min(1.0, max(-1.0, x)))
    kap = _angle(k)
    z1, z2 = _cis(ang - kap), _cis(math.pi - ang - kap)
    r1 = (p0 + (p1 * z1).real) / (q0 + (q1 * z1).real)
    r2 = (p0 + (p1 * z2).real) / (q0 + (q1 * z2).real)
    if r1 >= r2:
        return z1, r1
    return z2, r2


@njit(cache=True, error_model="numpy")
def _family_dir(a, b, w, out) -> None:
    """out = exp(j angle(conj(a) - w conj(b))) (entries with a zero argument set to 1)."""
    for n in range(a.size):
        u = a[n].conjugate() - w * b[n].conjugate()
        mag = abs(u)
        out[n] = u / mag if mag > 0 else 1.0 + 0j


@njit(cache=True, error_model="numpy")
def _family_value(a, b, c, d, s, u) -> tuple[complex, float]:
    """Best global phase z for direction u and the ratio of z u."""
    aa = 0j
    bb = 0j
    for n in range(a.size):
        aa += a[n] * u[n]
        bb += b[n] * u[n]
    return best_phase(_abs2(c) + _abs2(aa), 2.0 * c.conjugate() * aa, _abs2(d) + _abs2(bb) + s, 2.0 * d.conjugate() * bb)


@njit(cache=True, error_model="numpy")
def family_points(a, b, c, d, s, w):
    """Best member of the stationary family v = e^{j phi} exp(j angle(conj(a) - w conj(b))) for each row and each w.

    a, b (M, N); c, d (M,); s (M,); w (M, G) -> v (M, G, N), ratio (M, G).
    """
    m, n = a.shape
    g = w.shape[1]
    v = np.empty((m, g, n), dtype=np.complex128)
    val = np.empty((m, g))
    for r in range(m):
        for k in range(g):
            _family_dir(a[r], b[r], w[r, k], v[r, k])
            z, val[r, k] = _family_value(a[r], b[r], c[r], d[r], s[r], v[r, k])
            for i in range(n):
                v[r, k, i] *= z
    return v, val


@njit(cache=True, error_model="numpy")
def _ratio(a, b, c, d, s, v) -> tuple[float, complex, complex]:
    """gamma(v), alpha = c + a^T v, beta = d + b^T v."""
    al = c
    be = d
    for n in range(a.size):
        al += a[n] * v[n]
        be += b[n] * v[n]
    return _abs2(al) / (_abs2(be) + s), al, be


@njit(cache=True, error_model="numpy")
def _solve4(core, rhs, out) -> None:
    """out = core^{-1} rhs by Gaussian elimination with partial pivoting; pseudo-inverse if core is singular."""
    mat = core.copy()
    x = rhs.copy()
    for col in range(4):
        piv = col
        for r in range(col + 1, 4):
            if abs(mat[r, col]) > abs(mat[piv, col]):
                piv = r
        if mat[piv, col] == 0.0:
            out[:] = np.linalg.pinv(core) @ rhs
            return
        if piv != col:
            for j in range(4):
                mat[col, j], mat[piv, j] = mat[piv, j], mat[col, j]
            x[col], x[piv] = x[piv], x[col]
        for r in range(col + 1, 4):
            f = mat[r, col] / mat[col, col]
            for j in range(col, 4):
                mat[r, j] -= f * mat[col, j]
            x[r] -= f * x[col]
    for r in range(3, -1, -1):
        acc = x[r]
        for j in range(r + 1, 4):
            acc -= mat[r, j] * out[j]
        out[r] = acc / mat[r, r]


@njit(cache=True, error_model="numpy")
def _capped(step, limit: float) -> None:
    """Scale step so that max |step| <= limit."""
    big = 0.0
    for n in range(step.size):
        big = max(big, abs(step[n]))
    if big > limit:
        step *= limit / big


@njit(cache=True, error_model="numpy")
def _unit_or(x, fallback, out) -> None:
    """out = x / |x| entrywise, fallback where x = 0."""
    for n in range(x.size):
        mag = math.sqrt(_abs2(x[n]))
        out[n] = x[n] / mag if mag > 0 else fallback[n]


@njit(cache=True, error_model="numpy")
def _ascend(a, b, c, d, s, bn2, v, tol, max_iter, hist):
    """Run one (row, start) pair to convergence in place on v; hist[t] = gamma after step t (carried forward).

    Each step keeps the best of four candidates (damped Newton, Newton + jammer-null correction, MM ascent,
    stationary-family projection); see the module docstring of risjam.baselines.dinkelbach. Returns (gamma, steps
    taken, accepted steps).
    """
    n = a.size
    gam, al, be = _ratio(a, b, c, d, s, v)
    hist[0] = gam
    mu = 1e-3
    accepted = 0
    t = 0
    p = np.empty(n, dtype=np.complex128)
    q = np.empty(n, dtype=np.complex128)
    grad = np.empty(n)
    dg = np.empty(n)
    dinv = np.empty(n)
    y = np.empty(n)
    dth = np.empty(n)
    d2 = np.empty(n)
    cand = np.empty((4, n), dtype=np.complex128)
    work = np.empty(n, dtype=np.complex128)
    wm = np.empty((4, 4))
    uty = np.empty(4)
    core = np.empty((4, 4))
    rhs = np.empty(4)
    z = np.empty(4)
    cm = np.empty(4)
    while t < max_iter:
        t += 1
        # damped Newton on F = f - gamma g in theta (exact Hessian = diag(dg) + U C U^T, Woodbury, O(N))
        cal, cbe = al.conjugate(), be.conjugate()
        maxdg = 0.0
        sp2 = 0.0
        for i in range(n):
            p[i] = a[i] * v[i]
            q[i] = b[i] * v[i]
            cp, cq = cal * p[i], cbe * q[i]
            grad[i] = -2.0 * cp.imag + 2.0 * gam * cq.imag
            dg[i] = -2.0 * cp.real + 2.0 * gam * cq.real
            maxdg = max(maxdg, abs(dg[i]))
            sp2 += _abs2(p[i])
        shift = mu * (maxdg + 2.0 * sp2)
        # W = U^T diag(dinv) U and U^T y with U = [Re p, Im p, Re q, Im q] (N, 4), accumulated in scalars
        w00 = w01 = w02 = w03 = w11 = w12 = w13 = w22 = w23 = w33 = 0.0
        t0 = t1 = t2 = t3 = 0.0
        for i in range(n):
            di = 1.0 / (dg[i] - shift)
            yi = di * grad[i]
            dinv[i] = di
            y[i] = yi
            u0, u1, u2, u3 = p[i].real, p[i].imag, q[i].real, q[i].imag
            t0 += u0 * yi
            t1 += u1 * yi
            t2 += u2 * yi
            t3 += u3 * yi
            e0, e1, e2 = u0 * di, u1 * di, u2 * di
            w00 += u0 * e0
            w01 += u1 * e0
            w02 += u2 * e0
            w03 += u3 * e0
            w11 += u1 * e1
            w12 += u2 * e1
            w13 += u3 * e1
            w22 += u2 * e2
            w23 += u3 * e2
            w33 += u3 * u3 * di
        wm[0, 0], wm[0, 1], wm[0, 2], wm[0, 3] = w00, w01, w02, w03
        wm[1, 0], wm[1, 1], wm[1, 2], wm[1, 3] = w01, w11, w12, w13
        wm[2, 0], wm[2, 1], wm[2, 2], wm[2, 3] = w02, w12, w22, w23
        wm[3, 0], wm[3, 1], wm[3, 2], wm[3, 3] = w03, w13, w23, w33
        uty[0], uty[1], uty[2], uty[3] = t0, t1, t2, t3
        cm[0], cm[1], cm[2], cm[3] = 2.0, 2.0, -2.0 * gam, -2.0 * gam
        for r in range(4):
            for col in range(4):
                val = (1.0 if r == col else 0.0) + cm[r] * wm[r, col]
                core[r, col] = val if math.isfinite(val) else 0.0
            val = cm[r] * uty[r]
            rhs[r] = val if math.isfinite(val) else 0.0
        _solve4(core, rhs, z)
        big = 0.0
        for i in range(n):
            corr = p[i].real * z[0] + p[i].imag * z[1] + q[i].real * z[2] + q[i].imag * z[3]
            val = -(y[i] - dinv[i] * corr)
            dth[i] = val if math.isfinite(val) else 0.0
            big = max(big, abs(dth[i]))
        _capped(dth, _HALF_PI)
        for i in range(n):
            cand[0, i] = v[i] * _rot(dth[i])
        # MM ascent step
        gb = gam * be
        for i in range(n):
            work[i] = a[i].conjugate() * al - gb * b[i].conjugate() + (gam * bn2) * v[i]
        _unit_or(work, v, cand[1])
        # stationary-family projection at the Newton point
        gn, aln, ben = _ratio(a, b, c, d, s, cand[0])
        gbn = gn * ben
        for i in range(n):
            work[i] = a[i].conjugate() * aln - gbn * b[i].conjugate()
        _unit_or(work, v, cand[2])
        # second-order correction: minimum-norm phase change cancelling the linearised jammer term at the Newton point
        m11 = m12 = m22 = 0.0
        for i in range(n):
            qn = b[i] * cand[0, i]
            jr, ji = -qn.imag, qn.real
            m11 += jr * jr
            m12 += jr * ji
            m22 += ji * ji
        det = m11 * m22 - m12 * m12
        if not det > 0:
            det = math.inf
        y1 = (m22 * ben.real - m12 * ben.imag) / det
        y2 = (m11 * ben.imag - m12 * ben.real) / det
        for i in range(n):
            qn = b[i] * cand[0, i]
            d2[i] = -(-qn.imag * y1 + qn.real * y2)
        _capped(d2, _HALF_PI)
        for i in range(n):
            cand[3, i] = cand[0, i] * _rot(d2[i])
        # keep the best candidate (first of equals), as the vectorised argmax did
        pick = -1
        gbest = -math.inf
        abest = 0j
        bbest = 0j
        for k in range(4):
            gk, ak, bk = _ratio(a, b, c, d, s, cand[k])
            if not math.isfinite(gk):
                gk = -math.inf
            if gk > gbest or pick < 0:
                pick, gbest, abest, bbest = k, gk, ak, bk
        upd = gbest > gam
        newton = upd and (pick == 0 or pick == 3)
        done = (not upd) or (gbest - gam <= 1e-15 * gam) or (newton and big <= tol)
        if upd:
            v[:] = cand[pick]
            gam, al, be = gbest, abest, bbest
            accepted += 1
        if newton:
            mu = 0.0 if mu < 1e-9 else mu * 0.1
        else:
            mu = min(max(mu * 10.0, 1e-6), 1e3)
        hist[t] = gam
        if done:
            break
    for k in range(t + 1, hist.size):
        hist[k] = gam
    return gam, t, accepted


@njit(cache=True, error_model="numpy")
def solve_rows(a, b, c, d, s, warm, grid_w, n_grid, tol, max_iter):
    """Batched solver over M rows: a, b (M, N); c, d, s (M,); warm (M, N) or (0, N) for none; grid_w (G,) complex.

    Starts per row: warm start (if any), the n_grid best members of the stationary family on grid_w, BS co-phasing,
    the Dinkelbach-gradient step from the RIS-absent point and jammer anti-phasing. Returns v (M, N) of the best
    start per row, lambdas (L, M) (per-row best ratio after each step, non-decreasing; L = 1 + the largest number of
    steps any start took) and iterations (M,) (accepted steps of the winning start).
    """
    m, n = a.shape
    has_warm = warm.shape[0] == m and m > 0
    kk = (1 if has_warm else 0) + n_grid + 3
    g = grid_w.size
    hist = np.full((max_iter + 1, m), -math.inf)
    h1 = np.empty(max_iter + 1)
    v_out = np.empty((m, n), dtype=np.complex128)
    iters = np.zeros(m, dtype=np.int64)
    starts = np.empty((kk, n), dtype=np.complex128)
    vals = np.empty(g)
    used = 0
    for r in range(m):
        ar, br, cr, dr, sr = a[r], b[r], c[r], d[r], s[r]
        bn2 = 0.0
        for i in range(n):
            bn2 += _abs2(br[i])
        k0 = 0
        if has_warm:
            starts[0] = warm[r]
            k0 = 1
        for j in range(g):
            _family_dir(ar, br, grid_w[j], starts[k0])
            val = _family_value(ar, br, cr, dr, sr, starts[k0])[1]
            vals[j] = val if not math.isnan(val) else -math.inf
        order = np.argsort(-vals)
        for k in range(n_grid):
            _family_dir(ar, br, grid_w[order[k]], starts[k0 + k])
            zk = _family_value(ar, br, cr, dr, sr, starts[k0 + k])[0]
            starts[k0 + k] *= zk
        k1 = k0 + n_grid
        lam0 = _abs2(cr) / (_abs2(dr) + sr)
        for i in range(n):
            starts[k1, i] = _cis(_angle(cr) - _angle(ar[i]))
            starts[k1 + 1, i] = _cis(_angle(ar[i].conjugate() * cr - lam0 * dr * br[i].conjugate()))
            starts[k1 + 2, i] = _cis(_angle(dr) + math.pi - _angle(br[i]))
        best_g = -math.inf
        best_k = -1
        for k in range(kk):
            gk, steps, acc = _ascend(ar, br, cr, dr, sr, bn2, starts[k], tol, max_iter, h1)
            used = max(used, steps)
            for t in range(max_iter + 1):
                hist[t, r] = max(hist[t, r], h1[t])
            if gk > best_g or best_k < 0:
                best_g, best_k = gk, k
                iters[r] = acc
        v_out[r] = starts[best_k]
    return v_out, hist[: used + 1].copy(), iters
