"""UAV double-integrator mobility, eqs. (1a)-(1f), vectorised over a batch.

The requested acceleration A (clipped per axis to A_max, (1d)) is scaled by the largest s in [0, 1] such that the next
velocity V + s A δ satisfies (1e) V_min <= ||V|| <= V_max and (1f) |V_z| / ||V|| <= sin ϑ.  s = 0 is always feasible
(the current velocity is), so (1a), (1c)-(1f) hold simultaneously for the *applied* acceleration s·A, which is
returned.  Clipping the velocity afterwards instead would break (1a)/(1c).

That is the scenario key ``envelope_rule = "scale"`` (the committed runs').  It is all or nothing along the request:
a request that breaks (1e) or (1f) for every s > 0 -- braking at V_min, climbing at the pitch limit -- is applied as
s = 0, whatever its other components ask, so the action has no effect at all.  A saturated actor stuck there sees
the same transition for every action and gets no gradient to leave: the committed collapsed seeds fly at V_min or at
the pitch limit (``risjam.protocol.collapse``).  ``envelope_rule = "project"`` applies the feasible part of the
request instead: when V + A δ breaks (1e)-(1f), that target velocity is replaced by its nearest feasible velocity
(:func:`project_velocity`: pitch clamped to ±ϑ in its vertical plane, then speed clamped to [V_min, V_max]),
alternated with the (1d) box around V until the point is in both (the corner where the box cuts the envelope).
Where those stall outside the envelope (braking corner requests at V_min: 5 % of them), the nearest point of the speed
sphere inside the box is taken instead, by enumerating the box faces it touches (``_sphere_in_box``).  Then
the acceleration (V' - V)/δ is scaled as above, which keeps (1a), (1c)-(1f) exact whatever the iteration left.
Braking at V_min then still turns the UAV; a descent request at the floor keeps its horizontal part (below).

Each constraint is a quadratic inequality in s; its boundary points are the real roots in [0, 1].  The largest
feasible s is therefore among {0, 1, roots}: all are evaluated at once and the largest feasible one is kept.

The altitude floor z >= z_min (scenario key ``z_min_m``; not in the paper) cannot be enforced by clipping z: at the
pitch limit a UAV needs up to s²(1 - cos ϑ)/A_max ≈ 100 m of height to level out.  So every state must stay in the
*safe set*: z - z_min >= :func:`descent_margin` (the height the pull-up below loses).  The pull-up
(:func:`pull_up`) turns V upward in its vertical plane at constant speed, by Δ = min(A_max δ / ||V||, -pitch) per
slot: it keeps (1d)-(1f) (per-axis |ΔV| <= ||V|| Δ <= A_max δ, speed unchanged, |pitch| shrinks) and maps the safe
set into itself (trapezoidal height loss of a convex sin <= the continuous one; the last partial slot loses at most
A_max δ²/2, the margin's constant).  When the scaled request s·A would leave the safe set, the applied acceleration is
λ s·A + (1 - λ) A_pull-up with the largest λ found by bisection that keeps (1e), (1f) and the safe set (λ = 0 always
does).  Under ``"project"``, a level or climbing UAV (V_z >= 0) first has its vertical request raised to
max(A_z, -V_z/δ), which ends the slot with V_z >= 0 above z (so inside the safe set), and is scaled for (1e)-(1f)
again; only what is still unsafe is blended with the pull-up.  So (1a), (1c)-(1f) and z >= z_min hold together for every request, with a feasible continuation from every
reached state.

The step is compiled (numba, one scalar loop per row): the constraint algebra above is a handful of flops per UAV, so
numpy's per-call overhead on (B, 3) arrays dominated training (``benchmarks/bench_env.py`` measures the ratio).  The
vectorised helpers below are thin loops over the same scalar functions, so every equation exists once.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from risjam.scenario import Scenario

_TOL = 1e-9  # relative slack in the feasibility check (roots are boundary points, exact up to rounding)
_BISECTION_ITERS = 30  # λ to 1e-9 of the blend with the pull-up
_PROJECTION_ITERS = 20  # alternating projections (feasible set, then (1d) box); the scale rule catches the rest


# ----------------------------------------------------------------------------------------------- scalar physics (row)
@njit(cache=True, error_model="numpy")
def _norm3(x: float, y: float, z: float) -> float:
    return math.sqrt(x * x + y * y + z * z)


@njit(cache=True, error_model="numpy")
def _feasible(vx: float, vy: float, vz: float, v_min: float, v_max: float, sin_p: float, tol: float) -> bool:
    """(1e) V_min <= ||V|| <= V_max and (1f) |V_z| <= sin ϑ ||V||, with relative slack tol."""
    sp = _norm3(vx, vy, vz)
    return sp <= v_max * (1 + tol) and sp >= v_min * (1 - tol) and abs(vz) <= sin_p * sp * (1 + tol) + 1e-12


@njit(cache=True, error_model="numpy")
def _margin(vx: float, vy: float, vz: float, a_max: float, delta: float) -> float:
    """Height the pull-up loses from V: (s² - s ||V_xy||)/A_max + A_max δ²/2 when descending, else 0."""
    if vz >= 0:
        return 0.0
    sp = _norm3(vx, vy, vz)
    return (sp * sp - sp * math.sqrt(vx * vx + vy * vy)) / a_max + 0.5 * a_max * (delta * delta)


@njit(cache=True, error_model="numpy")
def _safe(z: float, vx: float, vy: float, vz: float, z_min: float, a_max: float, delta: float) -> bool:
    return z - z_min >= _margin(vx, vy, vz, a_max, delta) - 1e-9


@njit(cache=True, error_model="numpy")
def _pull_up(v: np.ndarray, a_max: float, delta: float, out: np.ndarray) -> None:
    """out <- the acceleration turning a descending v up by min(A_max δ/||V||, -pitch) at constant speed; 0 if level."""
    sp = _norm3(v[0], v[1], v[2])
    horiz = math.sqrt(v[0] * v[0] + v[1] * v[1])
    pitch = math.atan2(v[2], horiz)
    if pitch >= 0:
        out[:] = 0.0
        return
    turn = min(a_max * delta / sp, -pitch)
    hx, hy = (v[0] / horiz, v[1] / horiz) if horiz > 0 else (1.0, 0.0)
    new = pitch + turn
    c = sp * math.cos(new)
    out[0] = (hx * c - v[0]) / delta
    out[1] = (hy * c - v[1]) / delta
    out[2] = (sp * math.sin(new) - v[2]) / delta


@njit(cache=True, error_model="numpy")
def _roots(a: float, b: float, c: float, out: np.ndarray, k: int) -> None:
    """Real roots of a s² + b s + c into out[k], out[k + 1] (NaN where none; degenerate a -> the linear root)."""
    if abs(a) <= 1e-14 * (abs(b) + abs(c) + 1e-300):
        out[k] = -c / b
        out[k + 1] = np.nan
        return
    disc = b * b - 4 * a * c
    if disc >= 0:
        sq = math.sqrt(disc)
        out[k] = (-b - sq) / (2 * a)
        out[k + 1] = (-b + sq) / (2 * a)
    else:
        out[k] = np.nan
        out[k + 1] = np.nan


@njit(cache=True, error_model="numpy")
def _scale(v: np.ndarray, w: np.ndarray, v_min: float, v_max: float, sin_p: float) -> float:
    """Largest s in [0, 1] with V + s w feasible (w = A δ): 1 if the full step is, else the best of {0, roots}."""
    if _feasible(v[0] + w[0], v[1] + w[1], v[2] + w[2], v_min, v_max, sin_p, _TOL):
        return 1.0
    ww = w[0] * w[0] + w[1] * w[1] + w[2] * w[2]
    vw = v[0] * w[0] + v[1] * w[1] + v[2] * w[2]
    vv = v[0] * v[0] + v[1] * v[1] + v[2] * v[2]
    s2 = sin_p * sin_p
    cand = np.empty(6)
    _roots(ww, 2 * vw, vv - v_max * v_max, cand, 0)  # ||V + s w||² = V_max²
    _roots(ww, 2 * vw, vv - v_min * v_min, cand, 2)  # ||V + s w||² = V_min²
    _roots(w[2] * w[2] - s2 * ww, 2 * (v[2] * w[2] - s2 * vw), v[2] * v[2] - s2 * vv, cand, 4)  # V_z² = sin²ϑ||V||²
    best = 0.0  # s = 0 keeps the current (feasible) velocity
    for s in cand:
        if s > best and s <= 1.0 and _feasible(v[0] + s * w[0], v[1] + s * w[1], v[2] + s * w[2],
                                               v_min, v_max, sin_p, _TOL):
            best = s
    return best


@njit(cache=True, error_model="numpy")
def _project(u: np.ndarray, v: np.ndarray, v_min: float, v_max: float, sin_p: float, out: np.ndarray) -> None:
    """out <- the feasible velocity nearest to u: pitch clamped to ±ϑ in u's vertical plane (u's heading, else v's,
    else +x), then speed clamped to [V_min, V_max].  The feasible set is an annular sector in (speed, pitch) about the
    z axis, so the nearest point keeps the heading, lies on the boundary ray when the pitch is out of range (for every
    speed the distance grows with the angle), and is that ray's point clamped to the speed range."""
    horiz = math.sqrt(u[0] * u[0] + u[1] * u[1])
    sp = _norm3(u[0], u[1], u[2])
    if horiz > 0:
        hx, hy = u[0] / horiz, u[1] / horiz
    else:
        vh = math.sqrt(v[0] * v[0] + v[1] * v[1])
        hx, hy = (v[0] / vh, v[1] / vh) if vh > 0 else (1.0, 0.0)
    pitch = math.atan2(u[2], horiz)
    lim = math.asin(sin_p)
    if abs(pitch) > lim:
        sp = sp * math.cos(abs(pitch) - lim)
        pitch = lim if pitch > 0 else -lim
    if sp == 0.0:  # u = 0: v's direction
        vs = _norm3(v[0], v[1], v[2])
        for k in range(3):
            out[k] = v[k] / vs * v_min
        return
    sp = min(max(sp, v_min), v_max)
    c = sp * math.cos(pitch)
    out[0], out[1], out[2] = hx * c, hy * c, sp * math.sin(pitch)


@njit(cache=True, error_model="numpy")
def _sphere_in_box(u, v, h, v_min, v_max, sin_p, out) -> bool:
    """out <- the feasible velocity nearest to u on the speed sphere ||x|| = r inside the (1d) box |x - v| <= h per
    axis (r = V_min when u is slower, else V_max); False if no candidate is feasible.  On a sphere cut by a box the
    nearest point clamps some axes to a face and radially projects the rest onto the sphere's remaining circle, so
    the 27 patterns (each axis free, at v - h or at v + h) hold it; the pitch limit (1f) is checked, not enforced.
    The fallback where the alternating projections stall in a corner of the box (braking at V_min)."""
    r = v_min if _norm3(u[0], u[1], u[2]) < v_min else v_max
    best = np.inf
    x = np.empty(3)
    for pattern in range(27):
        code, fixed2, free2 = pattern, 0.0, 0.0
        for k in range(3):
            c = code % 3
            code //= 3
            if c == 0:
                x[k] = u[k]
                free2 += u[k] * u[k]
            else:
                x[k] = v[k] - h if c == 1 else v[k] + h
                fixed2 += x[k] * x[k]
        rem = r * r - fixed2
        if rem < 0 or free2 == 0.0:
            continue
        f = math.sqrt(rem / free2)
        code, ok = pattern, True
        for k in range(3):
            if code % 3 == 0:
                x[k] = u[k] * f
                ok = ok and abs(x[k] - v[k]) <= h * (1 + 1e-12)
            code //= 3
        if not ok or not _feasible(x[0], x[1], x[2], v_min, v_max, sin_p, _TOL):
            continue
        d = _norm3(x[0] - u[0], x[1] - u[1], x[2] - u[2])
        if d < best:
            best = d
            out[0], out[1], out[2] = x[0], x[1], x[2]
    return best < np.inf


@njit(cache=True, error_model="numpy")
def _scaled_slot(q, v, a, w, delta, v_min, v_max, sin_p, qn, vn) -> None:
    """a <- s a with s = _scale(v, w = a δ); qn, vn <- (1a), (1c) of the slot under it."""
    s = _scale(v, w, v_min, v_max, sin_p)
    for k in range(3):
        a[k] = s * a[k]
        qn[k] = q[k] + v[k] * delta + 0.5 * a[k] * (delta * delta)
        vn[k] = v[k] + a[k] * delta


@njit(cache=True, error_model="numpy")
def _step_rows(q, v, a_req, a_max, delta, v_min, v_max, sin_p, z_min, project, q_out, v_out, a_out) -> None:
    """mobility.step on rows (B, 3): clip (1d), project (``project``) and scale for (1e)-(1f), keep or blend with the
    pull-up to stay safe, (1a), (1c)."""
    d2 = delta * delta
    a, a_up, cand, w = np.empty(3), np.empty(3), np.empty(3), np.empty(3)
    qn, vn, u = np.empty(3), np.empty(3), np.empty(3)
    for i in range(q.shape[0]):
        for k in range(3):
            a[k] = min(max(a_req[i, k], -a_max), a_max)
            w[k] = a[k] * delta
        if project and not _feasible(v[i, 0] + w[0], v[i, 1] + w[1], v[i, 2] + w[2], v_min, v_max, sin_p, _TOL):
            for k in range(3):
                u[k] = v[i, k] + w[k]
            for _ in range(_PROJECTION_ITERS):  # alternate: nearest feasible velocity, then the (1d) box around V
                _project(u, v[i], v_min, v_max, sin_p, vn)
                for k in range(3):
                    u[k] = min(max(vn[k], v[i, k] - a_max * delta), v[i, k] + a_max * delta)
                if _feasible(u[0], u[1], u[2], v_min, v_max, sin_p, _TOL):
                    break
            else:  # stalled in a corner of the box: the nearest feasible point on the speed sphere, if any
                for k in range(3):
                    cand[k] = v[i, k] + w[k]
                if _sphere_in_box(cand, v[i], a_max * delta, v_min, v_max, sin_p, vn):
                    for k in range(3):
                        u[k] = vn[k]
            for k in range(3):
                a[k] = min(max((u[k] - v[i, k]) / delta, -a_max), a_max)
                w[k] = a[k] * delta
        _scaled_slot(q[i], v[i], a, w, delta, v_min, v_max, sin_p, qn, vn)
        if project and v[i, 2] >= 0 and not _safe(qn[2], vn[0], vn[1], vn[2], z_min, a_max, delta):
            a[2] = max(a[2], -v[i, 2] / delta)  # end the slot level or climbing: inside the safe set
            for k in range(3):
                w[k] = a[k] * delta
            _scaled_slot(q[i], v[i], a, w, delta, v_min, v_max, sin_p, qn, vn)
        if not _safe(qn[2], vn[0], vn[1], vn[2], z_min, a_max, delta):
            _pull_up(v[i], a_max, delta, a_up)
            lo, hi = 0.0, 1.0  # invariant: lo feasible (λ = 0 is the pull-up)
            for _ in range(_BISECTION_ITERS):
                mid = 0.5 * (lo + hi)
                for k in range(3):
                    cand[k] = mid * a[k] + (1 - mid) * a_up[k]
                    qn[k] = q[i, k] + v[i, k] * delta + 0.5 * cand[k] * d2
                    vn[k] = v[i, k] + cand[k] * delta
                if (_feasible(vn[0], vn[1], vn[2], v_min, v_max, sin_p, _TOL)
                        and _safe(qn[2], vn[0], vn[1], vn[2], z_min, a_max, delta)):
                    lo = mid
                else:
                    hi = mid
            for k in range(3):
                a[k] = lo * a[k] + (1 - lo) * a_up[k]
                qn[k] = q[i, k] + v[i, k] * delta + 0.5 * a[k] * d2
                vn[k] = v[i, k] + a[k] * delta
        for k in range(3):
            q_out[i, k], v_out[i, k], a_out[i, k] = qn[k], vn[k], a[k]


@njit(cache=True, error_model="numpy")
def _margin_rows(v, a_max, delta, out) -> None:
    for i in range(v.shape[0]):
        out[i] = _margin(v[i, 0], v[i, 1], v[i, 2], a_max, delta)


@njit(cache=True, error_model="numpy")
def _feasible_rows(v, v_min, v_max, sin_p, tol, out) -> None:
    for i in range(v.shape[0]):
        out[i] = _feasible(v[i, 0], v[i, 1], v[i, 2], v_min, v_max, sin_p, tol)


@njit(cache=True, error_model="numpy")
def _pull_up_rows(v, a_max, delta, out) -> None:
    for i in range(v.shape[0]):
        _pull_up(v[i], a_max, delta, out[i])


@njit(cache=True, error_model="numpy")
def _project_rows(u, v, v_min, v_max, sin_p, out) -> None:
    for i in range(u.shape[0]):
        _project(u[i], v[i], v_min, v_max, sin_p, out[i])


@njit(cache=True, error_model="numpy")
def _scale_rows(v, a, delta, v_min, v_max, sin_p, out) -> None:
    for i in range(v.shape[0]):
        out[i] = _scale(v[i], a[i] * delta, v_min, v_max, sin_p)


# ----------------------------------------------------------------------------------------- vectorised public helpers
def _rows(x: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(x, dtype=np.float64).reshape(-1, 3))


def feasible_velocity(v: np.ndarray, sc: Scenario, tol: float = _TOL) -> np.ndarray:
    """(1e) and (1f) for velocities v (..., 3) -> bool (...)."""
    v = np.asarray(v, dtype=np.float64)
    out = np.empty(v.size // 3, dtype=np.bool_)
    _feasible_rows(_rows(v), sc.v_min, sc.v_max, math.sin(sc.pitch_max_rad), tol, out)
    return out.reshape(v.shape[:-1])


def feasible_scale(v: np.ndarray, a: np.ndarray, sc: Scenario) -> np.ndarray:
    """Largest s in [0, 1] with V + s·A·δ feasible; v, a: (B, 3) -> (B,)."""
    out = np.empty(len(v))
    _scale_rows(_rows(v), _rows(a), sc.delta, sc.v_min, sc.v_max, math.sin(sc.pitch_max_rad), out)
    return out


def descent_margin(v: np.ndarray, a_max: float, delta: float) -> np.ndarray:
    """Height above the floor that velocity v (..., 3) needs to level out with :func:`pull_up`; 0 unless descending.

    From speed s and pitch p < 0 the continuous pull-up loses s²(1 - cos p)/A_max = (s² - s ||V_xy||)/A_max; slots
    add at most A_max δ²/2.
    """
    v = np.asarray(v, dtype=np.float64)
    out = np.empty(v.size // 3)
    _margin_rows(_rows(v), float(a_max), float(delta), out)
    return out.reshape(v.shape[:-1])


def safe(q: np.ndarray, v: np.ndarray, sc: Scenario) -> np.ndarray:
    """The floor's safe set: z - z_min >= descent_margin(v) (up to rounding); (B, 3) x 2 -> bool (B,)."""
    return np.asarray(q)[..., 2] - sc.z_min_m >= descent_margin(v, sc.a_max, sc.delta) - 1e-9


def pull_up(v: np.ndarray, sc: Scenario) -> np.ndarray:
    """Acceleration (B, 3) that turns a descending V upward by min(A_max δ/||V||, -pitch) at constant speed; 0 if level.

    The velocity stays in its vertical plane (heading kept; +x if it has no horizontal part).
    """
    v = _rows(v)
    out = np.empty_like(v)
    _pull_up_rows(v, sc.a_max, sc.delta, out)
    return out


def project_velocity(u: np.ndarray, v: np.ndarray, sc: Scenario) -> np.ndarray:
    """The feasible velocity ((1e)-(1f)) nearest to each target velocity u (B, 3); v (B, 3) gives the heading where u
    has none.  The ``envelope_rule = "project"`` step applies it to V + A δ when that breaks (1e)-(1f)."""
    u, v = _rows(u), _rows(v)
    out = np.empty_like(u)
    _project_rows(u, v, sc.v_min, sc.v_max, math.sin(sc.pitch_max_rad), out)
    return out


def step(q: np.ndarray, v: np.ndarray, a_req: np.ndarray, sc: Scenario) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One slot of eqs. (1a), (1c): returns (q_next, v_next, a_applied), all (B, 3).

    a_req is clipped per axis to [-A_max, A_max] (1d), scaled back until (1e)-(1f) hold for v_next (after the
    projection of its target velocity under ``envelope_rule = "project"``), and blended with the pull-up where it
    would leave the floor's safe set (module docstring).
    """
    q, v, a_req = _rows(q), _rows(v), _rows(a_req)
    q_out, v_out, a_out = np.empty_like(q), np.empty_like(v), np.empty_like(v)
    _step_rows(q, v, a_req, sc.a_max, sc.delta, sc.v_min, sc.v_max, math.sin(sc.pitch_max_rad), sc.z_min_m,
               sc.envelope_rule == "project", q_out, v_out, a_out)
    return q_out, v_out, a_out
