"""Conventions that a one-character change would break without another test noticing: the saturation figure's
collapse rule (window, level) against claims.collapsed_seeds, and the planner's sensitivity matrices and exact
Hessian (the 1/2-slot offset of (1a) and the (slot, axis) order) against brute force."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import torch

from risjam.systems import planner as P
from risjam.systems import planner_solver as PS
from risjam.stats import measures as ms
from risjam.stats import statistics as sts

torch.set_num_threads(1)


def test_saturation_figure_draws_the_collapse_rule_of_the_claims():
    """Each seed's curve is the trailing mean of the last 100 episodes' accel_saturation (naive loop here), its last point
    is collapsed_seeds' ``last_saturation``, and the dotted level is the rule's 0.5."""
    from risjam.figures.training import fig_saturation

    rng = np.random.default_rng(3)
    episodes = np.arange(1, 241)
    sat = {0: rng.uniform(0.3, 1.0, episodes.size), 1: np.linspace(0.0, 0.8, episodes.size) ** 2}
    train = pd.DataFrame([{"algo": "td3", "n_elements": 20, "seed": s, "episode": int(e), "accel_saturation": v}
                          for s, vals in sat.items() for e, v in zip(episodes, vals)])
    fig = fig_saturation(train)
    lines = fig.axes[0].lines
    rule = ms.collapsed_seeds(train).set_index("seed")
    assert sts.COLLAPSE_WINDOW == 100 and sts.COLLAPSE_SATURATION == 0.5
    for s, vals in sat.items():
        naive = [np.mean(vals[max(0, i - 99):i + 1]) for i in range(vals.size)]
        assert np.allclose(lines[s].get_xdata(), episodes) and np.allclose(lines[s].get_ydata(), naive, rtol=1e-12)
        assert lines[s].get_ydata()[-1] == pytest.approx(rule.loc[s, "last_saturation"], rel=1e-12)
        assert rule.loc[s, "episodes"] == 100
    assert np.allclose(lines[2].get_ydata(), np.mean([lines[0].get_ydata(), lines[1].get_ydata()], axis=0))
    level = [ln for ln in lines[3:] if ln.get_linestyle() == ":"]
    assert len(level) == 1 and np.allclose(level[0].get_ydata(), 0.5)
    assert list(rule.collapsed) == [bool(np.mean(sat[s][-100:]) >= 0.5) for s in (0, 1)] == [True, False]


def _kinematics(a: np.ndarray, delta: float) -> np.ndarray:
    """y_t = (q_t, V_t) (n, 6) by the slot-by-slot (1a), (1c) from q_0 = V_0 = 0."""
    q, v, out = np.zeros(3), np.zeros(3), []
    for at in a:
        q, v = q + v * delta + 0.5 * at * delta**2, v + at * delta
        out.append(np.concatenate([q, v]))
    return np.array(out)


def test_sensitivities_and_exact_hessian_match_brute_force():
    """``_sensitivities`` = the Jacobian of the slot-by-slot kinematics (affine: unit perturbations are exact), and
    ``_HessianMap`` = Σ_t J_tᵀ B_t J_t for random symmetric 6 x 6 blocks B_t, in the (slot, axis) order of
    a.reshape(-1).  The Newton method's Hessian rests on both."""
    n, delta = 7, 0.3
    base = _kinematics(np.zeros((n, 3)), delta)
    jac = np.zeros((n, 6, n * 3))  # d y_t / d a.reshape(-1)
    for j in range(n * 3):
        a = np.zeros(n * 3)
        a[j] = 1.0
        jac[:, :, j] = _kinematics(a.reshape(n, 3), delta) - base
    lq, lv = PS.sensitivities(n, delta)
    assert np.allclose(lq, jac[:, 0, 0::3], atol=1e-14) and np.allclose(lv, jac[:, 3, 0::3], atol=1e-14)
    rng = np.random.default_rng(0)
    blocks = rng.normal(size=(n, 6, 6))
    blocks = blocks + blocks.transpose(0, 2, 1)
    want = sum(jac[t].T @ blocks[t] @ jac[t] for t in range(n))
    got = PS.HessianMap(n, delta)(torch.tensor(blocks)).numpy()
    assert np.allclose(got, want, rtol=1e-10, atol=1e-12)
