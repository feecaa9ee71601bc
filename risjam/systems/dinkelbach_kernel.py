"""Compiled core of the batched Baseline-2 solver: Dinkelbach-Newton on one normalised slot at a time (numba).

The algorithm is described in :mod:`risjam.systems.dinkelbach`. It is written as scalar loops over the N elements
of one (row, start) pair because a vectorised numpy step spent ~2 us per array operation on 20-100 element arrays
(~60 operations per step) and made the solver only 2-4x faster than pymanopt per slot at B = 1.

All solver functions work on the normalised problem gamma = |c + a^T v|^2 / (|d + b^T v|^2 + s) of ``normalise``.
Phases move by the Cayley retraction v <- v (1 + j x/2) / (1 - j x/2) (unit modulus, e^{jx} to third order, no
trigonometry). ``error_model="numpy"``: a division by zero gives inf/nan, which the step guards catch.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_HALF_PI = 0.5 * math.pi
NULL_ITERS = 3  # Gauss-Newton projections per ridge step
RIDGE_BETA2 = 1e-4  # |beta|^2 below which ridge steps are tried (normalised: the jammer cancelled by > 40 dB)
MAX_ESCAPES = 4  # saddle escapes per (row, start) pair
_ESCAPE_STEPS = (1.0, 0.3, 0.1, 0.03, 0.01, 0.003, 0.001)  # escape line search: max |d theta| of the trial step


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
def _newton_parts(a, b, v, al, be, gam, grad, dg, u) -> tuple[float, float, float]:
    """Gradient and Hessian of F = f - gamma g in theta at v: grad (N,), H = diag(dg) + U C U^T with
    U = [Re p, Im p, Re q, Im q] (N, 4), p = a v, q = b v, C = diag(2, 2, -2 gamma, -2 gamma).

    Returns (max |dg|, max dg, ||p||^2) for the damping shift and the eigenvalue bound.
    """
    cal, cbe = al.conjugate(), be.conjugate()
    maxabs = 0.0
    maxdg = -math.inf
    sp2 = 0.0
    for i in range(a.size):
        p = a[i] * v[i]
        q = b[i] * v[i]
        cp, cq = cal * p, cbe * q
        grad[i] = -2.0 * cp.imag + 2.0 * gam * cq.imag
        dg[i] = -2.0 * cp.real + 2.0 * gam * cq.real
        u[i, 0], u[i, 1], u[i, 2], u[i, 3] = p.real, p.imag, q.real, q.imag
        maxabs = max(maxabs, abs(dg[i]))
        maxdg = max(maxdg, dg[i])
        sp2 += _abs2(p)
    return maxabs, maxdg, sp2


@njit(cache=True, error_model="numpy")
def _woodbury(dsh, u, cm, r, out, dinv) -> None:
    """out = (diag(dsh) + U diag(cm) U^T)^-1 r for U (N, 4), in O(N) by the Woodbury identity.

    (D + U C U^T)^-1 r = y - D^-1 U z with y = D^-1 r and (I + C U^T D^-1 U) z = C U^T y. Non-finite entries of
    the 4 x 4 system (a zero of D) are set to 0. dinv: (N,) scratch.
    """
    w00 = w01 = w02 = w03 = w11 = w12 = w13 = w22 = w23 = w33 = 0.0
    t0 = t1 = t2 = t3 = 0.0
    for i in range(dsh.size):
        di = 1.0 / dsh[i]
        yi = di * r[i]
        dinv[i] = di
        out[i] = yi
        u0, u1, u2, u3 = u[i, 0], u[i, 1], u[i, 2], u[i, 3]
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
    wm = np.empty((4, 4))
    wm[0, 0], wm[0, 1], wm[0, 2], wm[0, 3] = w00, w01, w02, w03
    wm[1, 0], wm[1, 1], wm[1, 2], wm[1, 3] = w01, w11, w12, w13
    wm[2, 0], wm[2, 1], wm[2, 2], wm[2, 3] = w02, w12, w22, w23
    wm[3, 0], wm[3, 1], wm[3, 2], wm[3, 3] = w03, w13, w23, w33
    uty = (t0, t1, t2, t3)
    core = np.empty((4, 4))
    rhs = np.empty(4)
    for r_ in range(4):
        for col in range(4):
            val = (1.0 if r_ == col else 0.0) + cm[r_] * wm[r_, col]
            core[r_, col] = val if math.isfinite(val) else 0.0
        val = cm[r_] * uty[r_]
        rhs[r_] = val if math.isfinite(val) else 0.0
    z = np.empty(4)
    _solve4(core, rhs, z)
    for i in range(dsh.size):
        out[i] -= dinv[i] * (u[i, 0] * z[0] + u[i, 1] * z[1] + u[i, 2] * z[2] + u[i, 3] * z[3])


@njit(cache=True, error_model="numpy")
def _n_positive(dsh, u, cm) -> int:
    """Number of positive eigenvalues of diag(dsh) + U diag(cm) U^T (cm without zeros), in O(N); -1 if dsh has a zero.

    Haynsworth inertia additivity on K = [[D, U], [U^T, -C^-1]]: n+(K) = n+(D) + n+(-C^-1 - U^T D^-1 U)
    = n+(-C^-1) + n+(D + U C U^T).
    """
    npos = 0
    sm = np.zeros((4, 4))
    for r in range(4):
        sm[r, r] = -1.0 / cm[r]
        if cm[r] < 0:
            npos -= 1
    for i in range(dsh.size):
        if dsh[i] == 0:
            return -1
        if dsh[i] > 0:
            npos += 1
        for r in range(4):
            for col in range(4):
                sm[r, col] -= u[i, r] * u[i, col] / dsh[i]
    if not np.all(np.isfinite(sm)):
        return -1
    ev = np.linalg.eigvalsh(sm)
    tiny = 1e-13 * np.max(np.abs(ev))
    for k in range(4):
        if ev[k] > tiny:
            npos += 1
    return npos


@njit(cache=True, error_model="numpy")
def _top_eigvec(dg, u, cm, hi, out) -> bool:
    """Eigenvector of H = diag(dg) + U diag(cm) U^T for its largest eigenvalue, known to be in (0, hi]: O(N) per step.

    Bisection on the shift sigma with the inertia count n+(H - sigma I) >= 1 <=> lambda_max > sigma, then two steps of
    inverse iteration at the bracket's upper end. Returns False if the eigenvalue is not positive after all.
    """
    n = dg.size
    dsh = np.empty(n)
    dinv = np.empty(n)
    lo = 0.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        for i in range(n):
            dsh[i] = dg[i] - mid
        k = _n_positive(dsh, u, cm)
        if k < 0:  # mid hit a diagonal entry exactly: nudge
            mid *= 1.0 + 1e-12
            for i in range(n):
                dsh[i] = dg[i] - mid
            k = _n_positive(dsh, u, cm)
        if k >= 1:
            lo = mid
        else:
            hi = mid
        if hi - lo <= 1e-4 * hi:
            break
    if not lo > 0:
        return False
    sigma = hi + 1e-4 * hi
    for i in range(n):
        dsh[i] = dg[i] - sigma
        out[i] = 1.0 + 0.5 * math.sin(1.0 + i)  # generic start vector
    x = np.empty(n)
    for _ in range(2):
        _woodbury(dsh, u, cm, out, x, dinv)
        nrm = 0.0
        for i in range(n):
            nrm = max(nrm, abs(x[i]))
        if not (nrm > 0 and math.isfinite(nrm)):
            return False
        for i in range(n):
            out[i] = x[i] / nrm
    return True


@njit(cache=True, error_model="numpy")
def _escape_saddle(a, b, c, d, s, v, gam, al, be):
    """If v is a saddle of gamma (not a local maximum), move v along the Hessian's top eigenvector; else leave it.

    At a stationary point Hess gamma = H / g with H = diag(dg) + U C U^T, U = [Re p, Im p, Re q, Im q],
    C = diag(2, 2, -2 gamma, -2 gamma) (the Hessian of f - gamma g in theta). Its number of positive eigenvalues
    follows in O(N) (``_n_positive``); only when it is > 0 is the top eigenvector e found (``_top_eigvec``, also O(N)
    per bisection step). Trial points v exp(j t e), t in _ESCAPE_STEPS (largest first, stopping at the first t that
    improves), both signs, each also projected back onto the current jammer level; the best is written to v.
    Returns (gamma, alpha, beta) at v (unchanged if there was no escape). Without this, the ridge steps converge
    quickly, but often to one of the ridge's saddles, 0.03-0.5 dB below the maximum.
    """
    n = a.size
    if not gam > 0:
        return gam, al, be
    dg = np.empty(n)
    u = np.empty((n, 4))
    _, maxdg, sp2 = _newton_parts(a, b, v, al, be, gam, np.empty(n), dg, u)
    hi = max(maxdg, 0.0) + 2.0 * sp2  # lambda_max(D + 2 P P^T - 2 gamma Q Q^T) <= max D + 2 ||P||_F^2
    cm = np.array([2.0, 2.0, -2.0 * gam, -2.0 * gam])
    if _n_positive(dg, u, cm) == 0:
        return gam, al, be  # a local maximum (or the inertia is unknown: -1 falls through to the eigenvector)
    e = np.empty(n)
    if not _top_eigvec(dg, u, cm, hi * (1.0 + 1e-9) + 1e-300, e):
        return gam, al, be
    best_g, best_a, best_b = gam, al, be
    best_v = v.copy()
    trial = np.empty(n, dtype=np.complex128)
    proj = np.empty(n, dtype=np.complex128)
    step = np.empty(n)
    for t in _ESCAPE_STEPS:
        for sgn in (1.0, -1.0):
            for i in range(n):
                trial[i] = v[i] * _rot(sgn * t * e[i])
            _null_jammer(b, d, be, trial, proj, step, NULL_ITERS)
            for pt in (trial, proj):
                gk, ak, bk = _ratio(a, b, c, d, s, pt)
                if gk > best_g:
                    best_g, best_a, best_b = gk, ak, bk
                    best_v[:] = pt
        if best_g > gam:
            break
    v[:] = best_v
    return best_g, best_a, best_b


@njit(cache=True, error_model="numpy")
def _null_jammer(b, d, target, v_in, out, step, iters: int) -> None:
    """out = v_in moved by up to ``iters`` minimum-norm Gauss-Newton phase steps towards beta = d + b^T v = target.

    beta's Jacobian in theta is the 2 x N real matrix J = [Re(j b v); Im(j b v)]; each step is
    delta = -J^T (J J^T)^{-1} [Re beta; Im beta] (capped at pi/2), applied by the Cayley retraction. Stops early when
    |beta| no longer decreases. On the 85-110 dB ridge the null is a curved (N-2)-dimensional set; one step leaves
    an O(|delta|^2) residual that caps the Newton step length, a few make the projection exact.
    """
    n = b.size
    out[:] = v_in
    be = d - target
    for i in range(n):
        be += b[i] * out[i]
    for _ in range(iters):
        m11 = m12 = m22 = 0.0
        for i in range(n):
            qn = b[i] * out[i]
            jr, ji = -qn.imag, qn.real
            m11 += jr * jr
            m12 += jr * ji
            m22 += ji * ji
        det = m11 * m22 - m12 * m12
        if not det > 0:
            return
        y1 = (m22 * be.real - m12 * be.imag) / det
        y2 = (m11 * be.imag - m12 * be.real) / det
        for i in range(n):
            qn = b[i] * out[i]
            step[i] = -(-qn.imag * y1 + qn.real * y2)
        _capped(step, _HALF_PI)
        bn = d - target
        for i in range(n):
            step_v = out[i] * _rot(step[i])
            bn += b[i] * step_v
        if not _abs2(bn) < _abs2(be):
            return
        for i in range(n):
            out[i] *= _rot(step[i])
        be = bn


@njit(cache=True, error_model="numpy")
def _ascend(a, b, c, d, s, bn2, v, tol, max_iter, hist):
    """Run one (row, start) pair to convergence in place on v; hist[t] = gamma after step t (carried forward).

    Each step keeps the best of its candidates: the damped Newton point, the MM ascent point, the stationary-family
    projection and, where the jammer is nearly nulled, the Newton point projected onto the jammer level it aimed at
    and onto the null. When the pair stops at a saddle, ``_escape_saddle`` moves it off (at most MAX_ESCAPES
    times). Returns (gamma, steps taken, accepted steps).
    """
    n = a.size
    gam, al, be = _ratio(a, b, c, d, s, v)
    hist[0] = gam
    mu = 1e-3
    accepted = 0
    escapes = 0
    t = 0
    grad = np.empty(n)
    dg = np.empty(n)
    dinv = np.empty(n)
    dsh = np.empty(n)
    x = np.empty(n)
    u = np.empty((n, 4))
    dth = np.empty(n)
    d2 = np.empty(n)
    cand = np.empty((5, n), dtype=np.complex128)
    work = np.empty(n, dtype=np.complex128)
    cm = np.empty(4)
    while t < max_iter:
        t += 1
        # damped Newton on F = f - gamma g in theta (exact Hessian = diag(dg) + U C U^T, Woodbury, O(N))
        maxdg, _, sp2 = _newton_parts(a, b, v, al, be, gam, grad, dg, u)
        shift = mu * (maxdg + 2.0 * sp2)
        for i in range(n):
            dsh[i] = dg[i] - shift
        cm[0], cm[1], cm[2], cm[3] = 2.0, 2.0, -2.0 * gam, -2.0 * gam
        _woodbury(dsh, u, cm, grad, x, dinv)
        big = 0.0
        for i in range(n):
            dth[i] = -x[i] if math.isfinite(x[i]) else 0.0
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
        # ridge steps, only where the jammer is nearly nulled: the Newton point projected back onto the linearised
        # jammer level it aimed at, and onto the null beta = 0 (Gauss-Newton, see _null_jammer)
        n_cand = 3
        if _abs2(be) < RIDGE_BETA2:
            target = be
            for i in range(n):
                target += 1j * complex(u[i, 2], u[i, 3]) * dth[i]  # beta + J dth, q = b v
            _null_jammer(b, d, target, cand[0], cand[3], d2, NULL_ITERS)
            _null_jammer(b, d, 0j, cand[0], cand[4], d2, NULL_ITERS)
            n_cand = 5
        # keep the best candidate (the first of equals)
        pick = -1
        gbest = -math.inf
        abest = 0j
        bbest = 0j
        for k in range(n_cand):
            gk, ak, bk = _ratio(a, b, c, d, s, cand[k])
            if not math.isfinite(gk):
                gk = -math.inf
            if gk > gbest or pick < 0:
                pick, gbest, abest, bbest = k, gk, ak, bk
        upd = gbest > gam
        newton = upd and (pick == 0 or pick >= 3)
        done = (not upd) or (gbest - gam <= 1e-15 * gam) or (newton and big <= tol)
        if upd:
            v[:] = cand[pick]
            gam, al, be = gbest, abest, bbest
            accepted += 1
        if newton:
            mu = 0.0 if mu < 1e-9 else mu * 0.1
        else:
            mu = min(max(mu * 10.0, 1e-6), 1e3)
        if done and escapes < MAX_ESCAPES:
            escapes += 1
            g_esc, al_esc, be_esc = _escape_saddle(a, b, c, d, s, v, gam, al, be)
            if g_esc > gam:  # v was moved off a saddle: go on climbing from there
                gam, al, be = g_esc, al_esc, be_esc
                accepted += 1
                mu = 1e-3
                done = False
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


@njit(cache=True, error_model="numpy")
def normalise(h_bu, h_ju, h_br, h_jr, h_ru, p_bs_w, p_jam_w, noise_w):
    """Slot problems in O(1) units: gamma = ratio_scale |c + a^T v|^2 / (|d + b^T v|^2 + s), rows flattened.

    f is divided by F0 = (|h_BU| + sum |a|)^2 >= max_v |alpha|^2 and g by G0 = P_J (|h_JU| + sum |b|)^2 + sigma^2
    >= max_v g (triangle inequality), which leaves the argmax unchanged; raw amplitudes are 1e-5..1e-8 and
    sigma^2 ~ 1e-20 W. With P_J = 0 the jammer terms vanish and s = 1. Inputs h_bu, h_ju (M,), h_br, h_jr, h_ru
    (M, N); returns a, b (M, N), c, d, s, ratio_scale (M,).
    """
    m, n = h_ru.shape
    jam = 1.0 if p_jam_w > 0 else 0.0
    a = np.empty((m, n), dtype=np.complex128)
    b = np.empty((m, n), dtype=np.complex128)
    c = np.empty(m, dtype=np.complex128)
    d = np.empty(m, dtype=np.complex128)
    s = np.empty(m)
    scale = np.empty(m)
    for r in range(m):
        amp_f = abs(h_bu[r])
        amp_b = abs(h_ju[r]) * jam
        for i in range(n):
            hr = h_ru[r, i].conjugate()
            a[r, i] = hr * h_br[r, i]
            b[r, i] = hr * h_jr[r, i] * jam
            amp_f += abs(a[r, i])
            amp_b += abs(b[r, i])
        if not amp_f > 0:
            amp_f = 1.0
        g0 = p_jam_w * amp_b * amp_b + noise_w
        amp_g = math.sqrt(g0 / p_jam_w) if p_jam_w > 0 else 1.0
        for i in range(n):
            a[r, i] /= amp_f
            b[r, i] /= amp_g
        c[r] = h_bu[r] / amp_f
        d[r] = h_ju[r] * jam / amp_g
        s[r] = noise_w / g0 if p_jam_w > 0 else 1.0
        scale[r] = p_bs_w * amp_f * amp_f / g0
    return a, b, c, d, s, scale


@njit(cache=True, error_model="numpy")
def optimal_theta(h_bu, h_ju, h_br, h_jr, h_ru, p_bs_w, p_jam_w, noise_w, theta0, grid_w, n_grid, tol, max_iter):
    """Channels -> SINR-maximising phases (M, N) in [-pi, pi) in one compiled call (normalise + solve_rows + angle).

    theta0: warm-start phases (M, N), or a (0, N) array for none. The training path: no Python between the raw
    channels and the phases, which matters at B = 1.
    """
    a, b, c, d, s, _ = normalise(h_bu, h_ju, h_br, h_jr, h_ru, p_bs_w, p_jam_w, noise_w)
    warm = np.empty(theta0.shape, dtype=np.complex128)
    for r in range(theta0.shape[0]):
        for i in range(theta0.shape[1]):
            warm[r, i] = _cis(theta0[r, i])
    v = solve_rows(a, b, c, d, s, warm, grid_w, n_grid, tol, max_iter)[0]
    theta = np.empty(v.shape)
    for r in range(v.shape[0]):
        for i in range(v.shape[1]):
            x = _angle(v[r, i])
            theta[r, i] = -math.pi if x >= math.pi else x
    return theta
