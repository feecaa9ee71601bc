"""The planner's "return" objective under the aligned reward (``--hp reward=aligned``): the potential shaping
ζ (d_{t-1} - γ d_t) with the terminal penalty w d_{T_w}, w = ζ, the reward of the aligned learners.

Checked against independent computations (a slot-by-slot Python loop and the telescoped closed form), the torch path
against the numpy path and its gradient against the closed form's; the paper reward stays bit for bit what it was;
the setting is recorded only when not the default (so every committed plan still matches); the start ``learned`` is
ranked by the configured reward, which agrees with ``risjam.stats.returns`` on the committed flights; and a small plan
scores its flown flight by the aligned return.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch
from typer.testing import CliRunner

from risjam.cli import app
from risjam.errors import RisjamError
from risjam.scenario import load_scenario, scenario_for_test
from risjam.sim.batch import ALIGNED_PENALTY_PER_ZETA, PAPER_REWARD, BatchSim, RewardOptions, slot_reward
from risjam.systems import planner as P
from risjam.systems import untrained as R
from risjam.systems.planner_solver import discounted_return, reward_options
from test_planner_return import SMALL_CFG as RETURN_CFG, fly_sim, random_flight, small_scenario  # the small return problem

torch.set_num_threads(1)

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "results"
SMALL_CFG = {**RETURN_CFG, "reward": "aligned", "gamma": "0.997"}
GAMMA = 0.97  # a γ far from 1, so that a missing γ shows


def naive_aligned(rate, positions, sc, gamma, w):
    """Σ_t γ^{t-1} (R_t + ζ (d_{t-1} - γ d_t)) - γ^{T_w-1} w d_{T_w}, slot by slot in Python floats."""
    total, d_prev = 0.0, math.dist(sc.q_start, sc.q_goal)
    n = len(rate)
    for t in range(n):
        d = math.dist(positions[t], sc.q_goal)
        total += gamma**t * (float(rate[t]) + sc.zeta * (d_prev - gamma * d))
        d_prev = d
    return total - gamma ** (n - 1) * w * d_prev


def closed_aligned(rate, positions, sc, gamma, w):
    """The telescoped sum: Σ_t γ^{t-1} R_t + ζ d_0 - γ^{T_w-1} (γ ζ + w) d_{T_w}."""
    n = len(rate)
    rate_part = sum(gamma**t * float(rate[t]) for t in range(n))
    d0, d_end = math.dist(sc.q_start, sc.q_goal), math.dist(positions[-1], sc.q_goal)
    return rate_part + sc.zeta * d0 - gamma ** (n - 1) * (gamma * sc.zeta + w) * d_end


def flight_and_rates(sc, seed=3, k=4):
    _, pos = random_flight(sc, seed)
    rates = np.random.default_rng(seed + 100).uniform(0.0, 8.0, (k, sc.n_steps))
    return pos, rates


# --- the reward and its return ------------------------------------------------------------------------------------

def test_aligned_options_are_the_aligned_learners_reward():
    sc = small_scenario()
    opt = reward_options("aligned", 0.997, sc.zeta)
    assert opt == RewardOptions("potential", 0.997, sc.zeta) and ALIGNED_PENALTY_PER_ZETA == 1.0
    assert reward_options("paper", 0.997, sc.zeta) is PAPER_REWARD
    from risjam.stats.returns import ALIGNED_GAMMA, default_specs  # the table's aligned spec is the same reward

    spec = next(s for s in default_specs(sc.zeta) if s.reward == "aligned" and s.gamma == ALIGNED_GAMMA)
    assert spec.options == reward_options("aligned", ALIGNED_GAMMA, sc.zeta)


def test_aligned_return_equals_a_naive_loop_and_the_closed_form():
    sc = small_scenario()
    pos, rates = flight_and_rates(sc)
    w = sc.zeta
    opt = reward_options("aligned", GAMMA, sc.zeta)
    got = discounted_return(rates, np.broadcast_to(pos, (len(rates), *pos.shape)), sc, GAMMA, options=opt)
    loop = [naive_aligned(r, pos, sc, GAMMA, w) for r in rates]
    closed = [closed_aligned(r, pos, sc, GAMMA, w) for r in rates]
    assert got == pytest.approx(loop, rel=1e-12) and got == pytest.approx(closed, rel=1e-12)
    # one flight (T_w,) as well as a batch; the penalty is there: dropping it changes the return by γ^{T_w-1} w d_T
    one = discounted_return(rates[0], pos, sc, GAMMA, options=opt)
    assert one == pytest.approx(loop[0], rel=1e-12)
    no_pen = discounted_return(rates[0], pos, sc, GAMMA, options=RewardOptions("potential", GAMMA, 0.0))
    d_end = math.dist(pos[-1], sc.q_goal)
    assert no_pen - one == pytest.approx(GAMMA ** (sc.n_steps - 1) * w * d_end, rel=1e-9)


def test_aligned_return_equals_the_simulators_aligned_rewards():
    """The simulator's own rewards under the same options (BatchSim(reward=...), θ = 0), discounted by hand."""
    sc = small_scenario()
    opt = reward_options("aligned", GAMMA, sc.zeta)
    acc, _ = random_flight(sc, seed=5)
    rewards, rate, where = fly_sim(sc, acc, reward=opt)
    by_sim = (rewards * GAMMA ** np.arange(sc.n_steps)).sum(1)
    assert np.allclose(discounted_return(rate, where, sc, GAMMA, options=opt), by_sim, rtol=1e-12, atol=0)
    assert by_sim[0] == pytest.approx(naive_aligned(rate[0], where[0], sc, GAMMA, sc.zeta), rel=1e-12)


def test_the_torch_path_equals_the_numpy_path_and_its_gradient_the_closed_forms():
    sc = small_scenario()
    pos, rates = flight_and_rates(sc)
    opt = reward_options("aligned", GAMMA, sc.zeta)
    q = torch.tensor(pos, requires_grad=True)
    got = discounted_return(torch.tensor(rates), q, sc, GAMMA, torch, opt)
    ref = discounted_return(rates, np.broadcast_to(pos, (len(rates), *pos.shape)), sc, GAMMA, options=opt)
    assert got.detach().numpy() == pytest.approx(ref, rel=1e-9)
    # d/dq of the closed form (rates held fixed): 0 at every slot but the last (the potential telescopes), where it
    # is -γ^{T_w-1} (γ ζ + w) (q_T - q_F)/d_T per draw
    (grad,) = torch.autograd.grad(got.sum(), q)
    u = (pos[-1] - sc.q_goal) / np.linalg.norm(pos[-1] - sc.q_goal)
    want = np.zeros_like(pos)
    want[-1] = -len(rates) * GAMMA ** (sc.n_steps - 1) * (GAMMA * sc.zeta + sc.zeta) * u
    assert np.abs(grad.numpy() - want).max() < 1e-9 * np.abs(want).max()


def test_model_mission_return_uses_the_configured_reward():
    sc = small_scenario()
    cfg = P.planner_config({"draws": "2", "objective": "return", "starts": "straight", "gamma": str(GAMMA),
                            "reward": "aligned"})
    model = P.Model(sc, P.planning_draws(sc, P.planning_keys(cfg)), cfg)
    _, pos = random_flight(sc)
    q = torch.tensor(pos)
    rates = model.rates(q).numpy()
    loop = np.mean([naive_aligned(r, pos, sc, GAMMA, sc.zeta) for r in rates])
    assert model.mission_return(q).item() == pytest.approx(loop, rel=1e-9)
    paper_cfg = P.planner_config({"draws": "2", "objective": "return", "starts": "straight", "gamma": str(GAMMA)})
    paper = P.Model(sc, P.planning_draws(sc, P.planning_keys(paper_cfg)), paper_cfg)
    assert paper.mission_return(q).item() != pytest.approx(loop, rel=1e-6)  # the paper reward is another number


def test_the_paper_reward_is_bit_for_bit_what_it_was():
    """slot_reward and discounted_return under the paper's reward are the old expressions exactly; the terminal
    penalty's arithmetic form equals the old np.where bit for bit (the learners' aligned numbers are unchanged)."""
    sc = small_scenario()
    pos, rates = flight_and_rates(sc)
    d = np.linalg.norm(pos - sc.q_goal, axis=-1)
    d_prev = np.r_[np.linalg.norm(sc.q_start - sc.q_goal), d[:-1]]
    old = ((rates + sc.zeta * (d_prev - d)) * GAMMA ** np.arange(sc.n_steps, dtype=np.float64)).sum(-1)
    new = discounted_return(rates, np.broadcast_to(pos, (len(rates), *pos.shape)), sc, GAMMA)
    assert np.array_equal(new, old)
    assert np.array_equal(discounted_return(rates, np.broadcast_to(pos, (len(rates), *pos.shape)), sc, GAMMA,
                                            options=PAPER_REWARD), old)
    assert np.array_equal(slot_reward(rates, d_prev, d, sc.zeta), rates + sc.zeta * (d_prev - d))
    last = np.arange(sc.n_steps) == sc.n_steps - 1
    for opt in (RewardOptions("potential", 0.997, 30.0), RewardOptions("paper", 0.99, 12.5)):
        base = slot_reward(rates, d_prev, d, sc.zeta, RewardOptions(opt.shaping, opt.gamma, 0.0))
        was = np.where(last, base - opt.terminal_penalty * d, base)
        assert np.array_equal(slot_reward(rates, d_prev, d, sc.zeta, opt, last), was)
        for flag in (True, False):  # a scalar ``last``, as BatchSim passes it
            was = np.where(flag, base - opt.terminal_penalty * d, base)
            assert np.array_equal(slot_reward(rates, d_prev, d, sc.zeta, opt, flag), was)


# --- the setting -----------------------------------------------------------------------------------------------------

def test_reward_is_recorded_only_when_set_and_validated():
    assert P.PlannerConfig().reward == "paper" and "reward" not in P.PlannerConfig().to_dict()
    ret = P.planner_config({"objective": "return"})
    assert "reward" not in ret.to_dict() and ret.to_dict()["gamma"] == 0.99
    aligned = P.planner_config({"objective": "return", "reward": "aligned", "gamma": "0.997"})
    assert aligned.to_dict()["reward"] == "aligned" and aligned.to_dict()["gamma"] == 0.997
    assert P.recorded_planner_config(aligned.to_dict()) == aligned
    assert P.recorded_planner_config({}).reward == "paper"
    with pytest.raises(RisjamError, match=r"'reward'.*paper or aligned.*'rate'") as err:
        P.planner_config({"objective": "return", "reward": "rate"})
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("run", ["runs/baseline3-N20", "gap/baseline3-return-N20"])
def test_every_committed_plan_still_matches_its_settings(run):
    """The recorded settings of a committed run give back its config.json and its cached plan's, so the plan is
    reused, not re-planned."""
    config = json.loads((RESULTS / run / "config.json").read_text())["planner"]
    cfg = P.recorded_planner_config(config)
    assert cfg.reward == "paper" and cfg.to_dict() == config
    for path in sorted((RESULTS / run / "plans").glob("T*.npz")):
        assert R.load_plan(path).planner == cfg.to_dict(), path


def test_cli_bad_reward_is_one_line(tmp_path: Path):
    res = CliRunner().invoke(app, ["baseline", "planner", "--hp", "objective=return", "--hp", "reward=best",
                                   "--durations", "4", "--out", str(tmp_path)])
    assert res.exit_code != 0 and "reward" in res.output and "aligned" in res.output
    assert "Traceback" not in res.output


# --- the learned start ---------------------------------------------------------------------------------------------

def test_the_learned_start_is_ranked_by_the_configured_reward(tmp_path: Path, monkeypatch):
    """cached_plan hands the configured reward and γ to learned_start (the plan itself is not made here)."""
    seen = {}

    class Stop(Exception):
        pass

    def fake_start(sc, results, gamma, options=None):
        seen.update(gamma=gamma, options=options, zeta=sc.zeta)
        raise Stop

    monkeypatch.setattr(R, "learned_start", fake_start)
    sc = small_scenario()
    cfg = P.planner_config({**SMALL_CFG, "starts": "straight,learned"})
    with pytest.raises(Stop):
        R.cached_plan(sc, tmp_path, cfg)
    assert seen == {"gamma": 0.997, "options": RewardOptions("potential", 0.997, sc.zeta), "zeta": sc.zeta}
    with pytest.raises(Stop):
        R.cached_plan(sc, tmp_path, P.planner_config({"objective": "return", "starts": "straight,learned"}))
    assert seen["gamma"] == 0.99 and seen["options"] == PAPER_REWARD


def test_committed_flights_aligned_returns_agree_with_the_returns_table():
    """learned_flights under the aligned reward at γ = 0.997, averaged per seed, is the ``aligned`` row of
    results/returns.csv (computed by risjam.stats.returns from the same steps); and the learned start under that
    reward is the flight of the largest aligned return."""
    from risjam.stats.returns import ALIGNED_GAMMA

    sc = P.planning_scenario(scenario_for_test(load_scenario({}), 30.0))
    opt = reward_options("aligned", ALIGNED_GAMMA, sc.zeta)
    flights = R.learned_flights(sc, RESULTS, ALIGNED_GAMMA, opt)
    assert len(flights) >= 30
    mine = flights.groupby(["algo", "n_elements", "seed"]).episode_return.mean().rename("mine").reset_index()
    table = pd.read_csv(RESULTS / "returns.csv.gz").query("reward == 'aligned' and duration_s == 30")
    table = table[np.isclose(table.gamma, ALIGNED_GAMMA)]
    both = mine.merge(table, on=["algo", "n_elements", "seed"], how="inner")
    assert len(both) == len(mine)
    assert both.mine.to_numpy() == pytest.approx(both.episode_return.to_numpy(), rel=1e-9)
    paper = R.learned_flights(sc, RESULTS, 0.99)
    assert not np.allclose(paper.episode_return, flights.episode_return)
    _, info = R.learned_start(sc, RESULTS, ALIGNED_GAMMA, opt)
    top = flights.loc[flights.episode_return.idxmax()]
    assert info["committed_return"] == top.episode_return
    assert info["flight"] == f"{top.algo} N={top.n_elements} seed {top.seed} episode {top.episode}"


# --- a small plan -------------------------------------------------------------------------------------------------

def test_an_aligned_plan_scores_its_flight_by_the_aligned_return():
    sc = small_scenario()
    cfg = P.planner_config({**SMALL_CFG, "starts": "straight,via-ris,learned"})
    acc, _ = random_flight(sc, seed=7)
    p = P.plan(sc, cfg, learned=(acc, {"flight": "random"}))
    assert p.planner["reward"] == "aligned" and p.planner["gamma"] == 0.997 and p.goal_radius == math.inf
    assert p.objective >= max(p.history[k][0, 1] for k in p.history) - 1e-9
    assert p.scaled_slots == 0
    # the surrogate objective is the aligned return of the planned positions on the model's rates
    model = P.Model(sc, P.planning_draws(sc, P.planning_keys(cfg)), cfg)
    rates = model.rates(torch.tensor(p.positions)).numpy()
    surrogate = np.mean([naive_aligned(r, p.positions, sc, 0.997, sc.zeta) for r in rates])
    assert p.objective == pytest.approx(surrogate, rel=1e-6)
    from risjam.systems.dinkelbach import dinkelbach_solver

    flown = P.fly(sc, p.accelerations, P.planning_keys(cfg), dinkelbach_solver(sc))
    naive = np.mean([naive_aligned(r, w, sc, 0.997, sc.zeta) for r, w in zip(flown["rate"], flown["position"])])
    assert p.objective_dinkelbach == pytest.approx(naive, rel=1e-9)
