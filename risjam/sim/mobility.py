"""UAV double-integrator mobility, eqs. (1a)-(1f), vectorised over a batch.

The requested acceleration A (clipped per axis to A_max, (1d)) is scaled by the largest s in [0, 1] such that the next
velocity V + s A δ satisfies (1e) V_min <= ||V|| <= V_max and (1f) |V_z| / ||V|| <= sin ϑ.  s = 0 is always feasible
(the current velocity is), so (1a), (1c)-(1f) hold simultaneously for the *applied* acceleration s·A, which is
returned.  Clipping the velocity afterwards instead would break (1a)/(1c).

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
does).  So (1a), (1c)-(1f) and z >= z_min hold together for every request, with a feasible continuation from every
reached state.
"""

from __future__ import annotations

import numpy as np

from risjam.scenario import Scenario

_TOL = 1e-9  # relative slack in the feasibility check (roots are boundary points, exact up to rounding)


def _roots(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Real roots of a s² + b s + c (degenerate a -> linear); (B,) coefficients -> (B, 2), NaN where none."""
    out = np.full(a.shape + (2,), np.nan)
    lin = np.abs(a) <= 1e-14 * (np.abs(b) + np.abs(c) + 1e-300)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        disc = b * b - 4 * a * c
        sq = np.sqrt(np.where(disc >= 0, disc, np.nan))
        out[:, 0] = np.where(lin, -c / b, (-b - sq) / (2 * a))
        out[:, 1] = np.where(lin, np.nan, (-b + sq) / (2 * a))
    return out


def feasible_velocity(v: np.ndarray, sc: Scenario, tol: float = _TOL) -> np.ndarray:
    """(1e) and (1f) for velocities v (..., 3) -> bool (...)."""
    speed = np.linalg.norm(v, axis=-1)
    pitch_ok = np.abs(v[..., 2]) <= np.sin(sc.pitch_max_rad) * speed * (1 + tol) + 1e-12
    return (speed <= sc.v_max * (1 + tol)) & (speed >= sc.v_min * (1 - tol)) & pitch_ok


def feasible_scale(v: np.ndarray, a: np.ndarray, sc: Scenario) -> np.ndarray:
    """Largest s in [0, 1] with V + s·A·δ feasible; v, a: (B, 3) -> (B,).

    Rows where the full step s = 1 is feasible (most slots) are answered without the roots.
    """
    w = a * sc.delta
    out = np.ones(v.shape[0])
    limited = ~feasible_velocity(v + w, sc)
    if limited.any():
        out[limited] = _scale_by_roots(v[limited], w[limited], sc)
    return out


def _scale_by_roots(v: np.ndarray, w: np.ndarray, sc: Scenario) -> np.ndarray:
    """feasible_scale for rows whose full step is infeasible: the best of {0, 1, boundary roots}; w = A·δ."""
    ww, vw, vv = np.sum(w * w, -1), np.sum(v * w, -1), np.sum(v * v, -1)
    s2 = np.sin(sc.pitch_max_rad) ** 2
    cand = np.concatenate([
        np.zeros((v.shape[0], 1)), np.ones((v.shape[0], 1)),
        _roots(ww, 2 * vw, vv - sc.v_max**2),  # ||V + s w||² = V_max²
        _roots(ww, 2 * vw, vv - sc.v_min**2),  # ||V + s w||² = V_min²
        _roots(w[:, 2] ** 2 - s2 * ww, 2 * (v[:, 2] * w[:, 2] - s2 * vw), v[:, 2] ** 2 - s2 * vv),  # V_z² = sin²ϑ||V||²
    ], axis=1)
    valid = np.isfinite(cand) & (cand >= 0) & (cand <= 1)
    cand = np.where(valid, cand, 0.0)
    ok = feasible_velocity(v[:, None, :] + cand[..., None] * w[:, None, :], sc) & valid
    ok[:, 0] = True  # s = 0 keeps the current (feasible) velocity
    return np.max(np.where(ok, cand, 0.0), axis=1)


def descent_margin(v: np.ndarray, a_max: float, delta: float) -> np.ndarray:
    """Height above the floor that velocity v (..., 3) needs to level out with :func:`pull_up`; 0 unless descending.

    From speed s and pitch p < 0 the continuous pull-up loses s²(1 - cos p)/A_max = (s² - s ||V_xy||)/A_max; slots
    add at most A_max δ²/2.
    """
    v = np.asarray(v, dtype=np.float64)
    speed = np.linalg.norm(v, axis=-1)
    horiz = np.linalg.norm(v[..., :2], axis=-1)
    need = (speed * speed - speed * horiz) / a_max + 0.5 * a_max * delta**2
    return np.where(v[..., 2] < 0, need, 0.0)


def safe(q: np.ndarray, v: np.ndarray, sc: Scenario) -> np.ndarray:
    """The floor's safe set: z - z_min >= descent_margin(v) (up to rounding); (B, 3) x 2 -> bool (B,)."""
    return q[..., 2] - sc.z_min_m >= descent_margin(v, sc.a_max, sc.delta) - 1e-9


def pull_up(v: np.ndarray, sc: Scenario) -> np.ndarray:
    """Acceleration (B, 3) that turns a descending V upward by min(A_max δ/||V||, -pitch) at constant speed; 0 if level.

    The velocity stays in its vertical plane (heading kept; +x if it has no horizontal part).
    """
    speed = np.linalg.norm(v, axis=-1)
    horiz = np.linalg.norm(v[:, :2], axis=-1)
    pitch = np.arctan2(v[:, 2], horiz)
    turn = np.minimum(sc.a_max * sc.delta / speed, np.maximum(-pitch, 0.0))
    heading = np.where(horiz[:, None] > 0, v[:, :2] / np.where(horiz > 0, horiz, 1.0)[:, None], [1.0, 0.0])
    new = pitch + turn
    v_next = np.concatenate([heading * (speed * np.cos(new))[:, None], (speed * np.sin(new))[:, None]], axis=1)
    return np.where((pitch < 0)[:, None], (v_next - v) / sc.delta, 0.0)


def _kinematics(q: np.ndarray, v: np.ndarray, a: np.ndarray, delta: float) -> tuple[np.ndarray, np.ndarray]:
    """(1a) q' = q + V δ + A δ²/2 and (1c) V' = V + A δ."""
    return q + v * delta + 0.5 * a * delta**2, v + a * delta


def _blend_with_pull_up(q: np.ndarray, v: np.ndarray, a: np.ndarray, sc: Scenario, iters: int = 30) -> np.ndarray:
    """λ a + (1 - λ) pull_up(v) with the largest λ (bisection) keeping (1e), (1f) and the safe set; rows (K, 3)."""
    a_up = pull_up(v, sc)
    lo, hi = np.zeros(v.shape[0]), np.ones(v.shape[0])  # invariant: lo feasible (λ = 0 is the pull-up)
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        cand = mid[:, None] * a + (1 - mid[:, None]) * a_up
        qn, vn = _kinematics(q, v, cand, sc.delta)
        ok = feasible_velocity(vn, sc) & safe(qn, vn, sc)
        lo, hi = np.where(ok, mid, lo), np.where(ok, hi, mid)
    return lo[:, None] * a + (1 - lo[:, None]) * a_up


def step(q: np.ndarray, v: np.ndarray, a_req: np.ndarray, sc: Scenario) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One slot of eqs. (1a), (1c): returns (q_next, v_next, a_applied), all (B, 3).

    a_req is clipped per axis to [-A_max, A_max] (1d), scaled back until (1e)-(1f) hold for v_next, and blended with
    the pull-up where it would leave the floor's safe set (module docstring).
    """
    a = np.clip(a_req, -sc.a_max, sc.a_max)
    a = feasible_scale(v, a, sc)[:, None] * a
    q_next, v_next = _kinematics(q, v, a, sc.delta)
    unsafe = ~safe(q_next, v_next, sc)
    if unsafe.any():
        a[unsafe] = _blend_with_pull_up(q[unsafe], v[unsafe], a[unsafe], sc)
        q_next, v_next = _kinematics(q, v, a, sc.delta)
    return q_next, v_next, a
