"""Baseline 3's destination constraint (1b) and its augmented-Lagrangian multiplier, on missions where (1b) binds.

The small mission of tests/test_planner.py ends inside the goal bound with or without (1b); here a mission near the
BS (no RIS: the surrogate is the exact rate and smooth) makes the unconstrained optimum loiter at the BS and finish
far from q_F, so (1b) must do the work.  The multiplier update λ <- max(0, λ + μ g) is checked in closed form on a
toy model whose round optima are known.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
import torch

from risjam.systems import planner as P
from risjam.scenario import load_scenario

torch.set_num_threads(1)

# T = 3 s of 6 slots, 3 m from the BS; q_F 12 m further along +x with a 3 m goal radius: the BS's rate pulls the
# flight back (unconstrained, the plan ends ~14 m from q_F), so ||q_T - q_F|| <= 3 - 0.5 m is the binding constraint
BINDING = dict(ris=False, horizon_s=3.0, delta=0.5, goal_radius_m=3.0, q_start=[3.0, 0.0, 6.0],
               q_goal=[15.0, 0.0, 6.0])
BINDING_CFG = {"draws": "1", "starts": "straight", "max_iter": "100", "rounds": "6", "evaluate_dinkelbach": "false"}


def final_position(sc, accelerations: np.ndarray) -> np.ndarray:
    """q_{T_w} by the slot-by-slot kinematics (1a), (1c), independent of the planner's prefix sums."""
    q, v = np.array(sc.q_start, float), np.array(sc.v_start, float)
    for a in accelerations:
        q, v = q + v * sc.delta + 0.5 * a * sc.delta**2, v + a * sc.delta
    return q


def test_destination_constraint_binds_and_holds():
    """(1b): the planned flight ends within the (tightened) goal radius to the solver's feasibility tolerance, and
    the augmented Lagrangian converges; the same start optimised without (1b) ends outside the goal radius (so the
    constraint, not the objective, brings the flight to q_F)."""
    sc = load_scenario(BINDING)
    cfg = P.planner_config(BINDING_CFG)
    plan = P.plan(sc, cfg)
    assert plan.reachable and plan.goal_radius == pytest.approx(sc.goal_radius_m - cfg.margin_goal_m)
    dist = float(np.linalg.norm(final_position(sc, plan.accelerations) - sc.q_goal))
    assert dist == pytest.approx(plan.final_distance, abs=1e-9)
    assert dist <= plan.goal_radius + cfg.feas_tol and dist <= sc.goal_radius_m
    assert plan.starts["straight"]["violation"] <= cfg.feas_tol and plan.starts["straight"]["converged"]
    # without (1b) the optimum stays by the BS
    model = P.Model(sc, P.planning_draws(sc, P.planning_keys(cfg)), cfg)
    a0, _ = P.start_schedule(sc, "straight", plan.goal_radius)
    free = P.solve(model, a0, None, cfg, "free")
    free_dist = float(np.linalg.norm(final_position(sc, free.requested) - sc.q_goal))
    assert free_dist > sc.goal_radius_m + 5.0
    assert free.objective > plan.objective  # (1b) costs rate: it is active


class ToyModel:
    """A mission whose surrogate mean rate is x_T (the final x coordinate) and whose one constraint is x_T <= b:
    the Lagrange multiplier of the optimum is λ* = 1 (objective_scale 1), and a round with multiplier λ and penalty
    weight μ has its optimum at x_T = b + (1 - λ)/μ (the PHR merit -x_T + (max(0, λ + μ g)² - λ²)/(2μ))."""

    def __init__(self, n: int, delta: float, bound: float):
        self.sc = SimpleNamespace(delta=delta, a_max=2.0, q_goal=np.zeros(3))
        self.n, self.bound = n, bound

    def trajectory(self, a):
        v = self.sc.delta * torch.cumsum(a, 0)  # q_0 = V_0 = 0
        v_prev = torch.cat([torch.zeros((1, 3), dtype=a.dtype), v[:-1]], 0)
        return torch.cumsum(v_prev * self.sc.delta + 0.5 * self.sc.delta**2 * a, 0), v

    def rates(self, q):
        return q[-1, 0].expand(1, self.n)

    def constraints(self, q, v, goal_radius):
        if goal_radius is None:
            return q.new_zeros(0)
        return (q[-1, 0] - self.bound).reshape(1)


def test_multiplier_update_is_lambda_plus_mu_g():
    """Round 1 (λ = 0, μ = μ0 = 10) ends at x_T = b + 1/μ0, violated by g = 0.1; λ <- max(0, λ + μ g) = 1 = λ*, so the
    next round's optimum is x_T = b exactly and the solve converges feasible.  The flipped update max(0, λ - μ g) keeps
    λ = 0 and leaves x_T = b + 1/μ (0.01 m after the 10 x penalty increase) on every later round."""
    model = ToyModel(n=4, delta=0.5, bound=1.0)  # x_T in [-4, 4] over the box: b = 1 and b + 0.1 are interior
    cfg = P.planner_config({"rounds": "3", "max_iter": "200", "mu0": "10"})
    out = P.solve(model, np.zeros((4, 3)), 1.0, cfg, "toy")
    x_t = float(final_position(SimpleNamespace(q_start=np.zeros(3), v_start=np.zeros(3), delta=0.5),
                               out.requested)[0])
    assert out.history[0][2] == 0.0  # the start is feasible: the violation after round 1 is the penalty's own
    assert x_t == pytest.approx(1.0, abs=1e-6) and out.violation <= 1e-6 and out.converged
    assert out.objective == pytest.approx(1.0, abs=1e-6)
