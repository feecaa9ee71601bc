"""UAV double-integrator mobility, eqs. (1a)-(1f), vectorised over a batch.

The requested acceleration A (clipped per axis to A_max, (1d)) is scaled by the largest s in [0, 1] such that the next
velocity V + s A δ satisfies (1e) V_min <= ||V|| <= V_max and (1f) |V_z| / ||V|| <= sin ϑ.  s = 0 is always feasible
(the current velocity is), so (1a), (1c)-(1f) hold simultaneously for the *applied* acceleration s·A, which is
returned.  Clipping the velocity afterwards instead would break (1a)/(1c).

Each constraint is a quadratic inequality in s; its boundary points are the real roots in [0, 1].  The largest
feasible s is therefore among {0, 1, roots}: all are evaluated at once and the largest feasible one is kept.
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


def step(q: np.ndarray, v: np.ndarray, a_req: np.ndarray, sc: Scenario) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One slot of eqs. (1a), (1c): returns (q_next, v_next, a_applied), all (B, 3).

    a_req is clipped per axis to [-A_max, A_max] (1d) and then scaled back until (1e)-(1f) hold for v_next.
    """
    a = np.clip(a_req, -sc.a_max, sc.a_max)
    a = feasible_scale(v, a, sc)[:, None] * a
    q_next = q + v * sc.delta + 0.5 * a * sc.delta**2
    v_next = v + a * sc.delta
    return q_next, v_next, a
