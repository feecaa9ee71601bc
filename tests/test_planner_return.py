"""The planner's second objective (``objective = "return"``, issue #30): the learners' discounted return of eq-reward.

Its return equals a naive slot-by-slot loop and the simulator's own rewards; a plan made with it keeps (1a), (1c)-(1f)
and the floor but not (1b), starts from a learned flight reconstructed exactly from its positions, and records its
settings; on the committed results no learned flight beats the return-optimal plan on that return; the gap split
and Fig 17 are recomputed from the raw tables.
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
from risjam.scenario import load_scenario
from risjam.sim import mobility
from risjam.sim.batch import BatchSim
from risjam.systems import planner as P
from risjam.systems import untrained as R
from risjam.systems.planner_solver import discounted_return

torch.set_num_threads(1)

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "results"
SMALL = dict(horizon_s=4.0, delta=0.1, q_goal=[-180.0, -90.0, 8.0], q_ris=[-189.0, -93.0, 8.0])
SMALL_CFG = {"draws": "3", "starts": "straight,via-ris", "max_iter": "40", "rounds": "4", "ris_standoff_m": "0",
             "objective": "return"}


def small_scenario(**kw):
    return load_scenario({**SMALL, **kw})


def random_flight(sc, seed=3):
    """A feasible flight of the mobility model from q_0: applied accelerations, positions (T_w, 3)."""
    rng = np.random.default_rng(seed)
    q, v = sc.q_start[None].copy(), sc.v_start[None].copy()
    acc, pos = [], []
    for _ in range(sc.n_steps):
        q, v, a = mobility.step(q, v, rng.uniform(-sc.a_max, sc.a_max, (1, 3)), sc)
        acc.append(a[0])
        pos.append(q[0])
    return np.array(acc), np.array(pos)


def fly_sim(sc, acc, reward=None, keys=((0, 1), (0, 2))):
    """The schedule ``acc`` flown through BatchSim (θ = 0) on ``keys``: rewards, rates (K, T_w), positions (K, T_w, 3)."""
    sim = BatchSim(sc) if reward is None else BatchSim(sc, reward=reward)
    sim.reset(list(keys))
    rewards, rate, where = [], [], []
    for t in range(sc.n_steps):
        res = sim.step(np.concatenate([np.zeros((len(keys), sim.action_dim - 3)),
                                       np.tile(acc[t] / sc.a_max, (len(keys), 1))], 1))
        rewards.append(res.reward)
        rate.append(res.rate)
        where.append(res.position)
    return np.array(rewards).T, np.array(rate).T, np.transpose(np.array(where), (1, 0, 2))


def naive_return(rate, positions, sc, gamma):
    """Σ_t γ^{t-1} (R_t + ζ (d_{t-1} - d_t)), slot by slot in Python floats."""
    total, d_prev = 0.0, math.dist(sc.q_start, sc.q_goal)
    for t in range(len(rate)):
        d = math.dist(positions[t], sc.q_goal)
        total += gamma**t * (float(rate[t]) + sc.zeta * (d_prev - d))
        d_prev = d
    return total


# --- the objective ------------------------------------------------------------------------------------------------

def test_return_objective_equals_a_naive_loop_and_the_simulators_rewards():
    sc = small_scenario()
    cfg = P.planner_config({"draws": "2", "objective": "return", "starts": "straight", "gamma": "0.97"})
    model = P.Model(sc, P.planning_draws(sc, P.planning_keys(cfg)), cfg)
    _, pos = random_flight(sc)
    q = torch.tensor(pos)
    rates = model.rates(q).numpy()  # (K, T_w) surrogate rates at the flight's positions
    loop = np.mean([naive_return(r, pos, sc, 0.97) for r in rates])
    assert model.mission_return(q).item() == pytest.approx(loop, rel=1e-12)
    # the numpy form of the same function, against the simulator's own eq-reward of a flown schedule (θ = 0)
    acc, _ = random_flight(sc, seed=5)
    rewards, rate, where = fly_sim(sc, acc)
    by_sim = (rewards * 0.97 ** np.arange(sc.n_steps)).sum(1)
    assert np.allclose(discounted_return(rate, where, sc, 0.97), by_sim, rtol=1e-12)
    assert discounted_return(rate[0], where[0], sc, 0.97) == pytest.approx(naive_return(rate[0], where[0], sc, 0.97),
                                                                            rel=1e-12)


def test_positions_invert_to_the_accelerations_that_flew_them():
    sc = small_scenario()
    acc, pos = random_flight(sc)
    assert np.abs(P.accelerations_from_positions(sc, pos) - acc).max() < 1e-9
    with pytest.raises(RisjamError, match="positions"):
        P.accelerations_from_positions(sc, pos[:-1])


# --- a plan for the return --------------------------------------------------------------------------------------------

def test_return_plan_keeps_the_constraints_but_not_1b_and_beats_its_starts():
    sc = small_scenario()
    cfg = P.planner_config({**SMALL_CFG, "starts": "straight,via-ris,learned"})
    acc, pos = random_flight(sc, seed=7)  # a "learned" start: any feasible flight
    p = P.plan(sc, cfg, learned=(acc, {"flight": "random"}))
    assert p.planner["objective"] == "return" and p.planner["gamma"] == 0.99 and p.goal_radius == math.inf
    assert p.starts["learned"]["flight"] == "random"
    # the winner's surrogate return is at least every start's before optimisation
    assert p.objective >= max(p.history[k][0, 1] for k in p.history) - 1e-9
    q, v, applied = P.replay_mobility(sc, p.accelerations)
    assert np.abs(q - p.positions).max() < 1e-9 and p.scaled_slots == 0
    speed = np.linalg.norm(v, axis=1)
    assert speed.min() >= sc.v_min and speed.max() <= sc.v_max and np.abs(applied).max() <= sc.a_max + 1e-12
    assert np.all(np.abs(v[:, 2]) <= math.sin(math.radians(sc.pitch_max_deg)) * speed + 1e-12)
    assert q[:, 2].min() >= sc.z_min_m
    # Dinkelbach's score is the return of the plan flown through the simulator on the planning draws
    from risjam.systems.dinkelbach import dinkelbach_solver

    flown = P.fly(sc, p.accelerations, P.planning_keys(cfg), dinkelbach_solver(sc))
    naive = np.mean([naive_return(r, w, sc, 0.99) for r, w in zip(flown["rate"], flown["position"])])
    assert p.objective_dinkelbach == pytest.approx(naive, rel=1e-9)


def test_the_rate_objective_is_the_default_and_its_records_are_unchanged():
    rate = P.PlannerConfig()
    assert rate.objective == "rate" and "objective" not in rate.to_dict() and "gamma" not in rate.to_dict()
    assert P.recorded_planner_config({}).objective == "rate"  # a plan recorded without the setting
    committed = json.loads((RESULTS / "runs" / "baseline3-N20" / "config.json").read_text())["planner"]
    assert P.recorded_planner_config(committed).to_dict() == committed
    ret = P.planner_config({"objective": "return"})
    assert ret.starts[-1] == "learned" and ret.to_dict()["gamma"] == 0.99 and ret.to_dict()["learned_from"]
    assert P.planner_config({"objective": "return", "starts": "straight"}).starts == ("straight",)
    with pytest.raises(RisjamError, match="objective"):
        P.planner_config({"objective": "rates"})
    with pytest.raises(RisjamError, match="gamma"):
        P.planner_config({"objective": "return", "gamma": "1.5"})
    with pytest.raises(RisjamError, match="learned"):
        P.plan(small_scenario(), P.planner_config({**SMALL_CFG, "starts": "learned"}))


def test_cli_bad_objective_is_one_line(tmp_path: Path):
    res = CliRunner().invoke(app, ["baseline", "planner", "--hp", "objective=best", "--durations", "4",
                                   "--out", str(tmp_path)])
    assert res.exit_code != 0 and "objective" in res.output and "Traceback" not in res.output
    res = CliRunner().invoke(app, ["baseline", "planner", "--hp", "objective=return", "--hp",
                                   f"learned_from={tmp_path / 'none'}", "--durations", "4", "--out", str(tmp_path)])
    assert res.exit_code != 0 and "learned" in res.output and "Traceback" not in res.output


# --- the committed results --------------------------------------------------------------------------------------------

def committed_return_plan():
    run = RESULTS / "gap" / "baseline3-return-N20"
    if not (run / "test" / "DONE").is_file():
        pytest.fail(f"the return-optimal plan's run is not committed: {run}")
    return run


def test_the_learned_start_is_the_best_committed_flight_and_replays():
    plan = R.load_plan(committed_return_plan() / "plans" / "T30.npz")
    start = plan.starts["learned"]
    returns = pd.read_csv(RESULTS / "returns.csv.gz")
    paper = returns[(returns.reward == "paper") & (returns.gamma == 0.99) & (returns.duration_s == 30)]
    learned = paper[paper.algo.str.split("-b").str[0].isin(["td3", "ddpg", "baseline1", "baseline2"])]
    top = learned.loc[learned.episode_return.idxmax()]
    assert start["flight"].startswith(f"{top.algo} N={top.n_elements} seed {top.seed} ")
    assert start["committed_return"] >= top.episode_return  # the best episode of the best seed
    assert start["replay_error_m"] < R.REPLAY_TOL_M and plan.accelerations.shape == (300, 3)


@pytest.mark.numeric
def test_no_committed_flight_beats_the_return_optimal_plan():
    """On the learners' own objective (eq-reward from q_0, γ = 0.99, T = 30 s, the paper's model), computed by one
    function (risjam.stats.returns) for every committed flight and the plan."""
    from risjam.stats.returns import flight_returns, return_table, run_distance0
    from risjam.storage.gather import gather, tables

    run = gather([committed_return_plan()])[0]
    d0, zeta = run_distance0(run.config)
    mine = return_table(flight_returns(tables([run], names=("test_steps",))["test_steps"], d0, zeta))
    mine = mine[(mine.reward == "paper") & (mine.gamma == 0.99) & (mine.duration_s == 30)]
    assert len(mine) == 1 and mine.episodes.iloc[0] == 3
    plan_return = float(mine.episode_return.iloc[0])
    returns = pd.read_csv(RESULTS / "returns.csv.gz")
    others = returns[(returns.reward == "paper") & (returns.gamma == 0.99) & (returns.duration_s == 30)]
    assert len(others) >= 35 and others.algo.nunique() >= 8
    best = others.loc[others.episode_return.idxmax()]
    assert plan_return > best.episode_return, f"{best.algo} seed {best.seed} beats the plan"
    # and the rate-optimal plan is among the beaten: the two objectives differ
    assert others[others.algo == "baseline3"].episode_return.max() < plan_return


def test_gap_split_table_recomputed_from_the_raw_csvs():
    split = pd.read_csv(RESULTS / "gap_split.csv")
    paper = split[split.model == "paper"].set_index(["algo", "n_elements"])
    assert set(paper.index) >= {("td3", 20), ("td3", 40), ("ddpg", 20), ("ddpg", 40), ("baseline1", 0),
                                ("baseline2", 20)}
    ep = lambda run: pd.read_csv(next((RESULTS / run / "test").glob("episodes.csv*")))  # noqa: E731
    ep_of = lambda run: pd.read_csv(next((RESULTS / run).glob("test-*4jam*/episodes.csv*")))  # noqa: E731
    rate_plan = ep("runs/baseline3-N20").query("duration_s == 30").mean_rate.mean()
    return_plan = ep("gap/baseline3-return-N20").query("duration_s == 30").mean_rate.mean()
    assert paper.reward_gap.to_numpy() == pytest.approx(return_plan / rate_plan, rel=1e-9)
    td3 = pd.concat([ep("runs/td3-N20"), ep_of("runs/seeds5-9/td3-N20")])  # seeds 0-4 and 5-9
    td3 = td3.query("duration_s == 30 and jammer_x == -25 and jammer_y == -25")
    assert sorted(td3.seed.unique()) == list(range(10))
    per_seed = td3.groupby("seed").mean_rate.mean() / return_plan
    row = paper.loc[("td3", 20)]
    assert row.rate_gap == pytest.approx(per_seed.mean(), rel=1e-9)
    assert (row.rate_gap_min, row.rate_gap_max) == pytest.approx((per_seed.min(), per_seed.max()), rel=1e-9)
    returns = pd.read_csv(RESULTS / "returns.csv.gz").query("reward == 'paper' and gamma == 0.99 and duration_s == 30")
    td3_ret = returns.query("algo == 'td3' and n_elements == 20").episode_return / row.return_plan_return
    assert row.return_gap == pytest.approx(td3_ret.mean(), rel=1e-9)
    assert (paper.return_gap_max < 1).all()  # no learned seed beats the return-optimal plan


def test_gap_split_under_the_validated_model_recomputed_from_the_raw_csvs():
    """The validated rows of gap_split.csv from beyond_validity.csv (model validated) and the validated
    return-optimal plan's own test; and that plan was made under the preset and keeps its bounds: >= 10 m from the
    BS, the jammer and the RIS and >= 5 m altitude in every slot.  Bugs caught: the paper-model plan used as the
    validated one, the committed (paper) rate plan taken instead of the better of the two under the model."""
    import tomllib

    from risjam.scenario import preset_path

    split = pd.read_csv(RESULTS / "gap_split.csv")
    v = split[split.model == "validated"].set_index(["algo", "n_elements"])
    bv = pd.read_csv(RESULTS / "beyond_validity.csv.gz").query("model == 'validated' and duration_s == 30")
    rate_plan = bv.query("algo == 'baseline3'").groupby("plan").mean_rate.mean().max()
    plan_dir = RESULTS / "gap" / "baseline3-return-N20-validated"
    return_plan = pd.read_csv(next((plan_dir / "test").glob("episodes.csv*"))).query("duration_s == 30").mean_rate.mean()
    assert v.reward_gap.to_numpy() == pytest.approx(return_plan / rate_plan, rel=1e-9)
    assert v.rate_plan_rate.to_numpy() == pytest.approx(rate_plan, rel=1e-9)
    td3 = bv.query("algo == 'td3' and n_elements == 20 and plan == 'committed'").groupby("seed").mean_rate.mean()
    assert v.loc[("td3", 20)].rate_gap == pytest.approx((td3 / return_plan).mean(), rel=1e-9)
    recorded = json.loads((plan_dir / "config.json").read_text())["scenario"]
    for key, value in tomllib.loads(preset_path("validated").read_text()).items():
        assert recorded[key] == value, key
    steps = pd.read_csv(next((plan_dir / "test").glob("steps.csv*")))
    q = steps[["x", "y", "z"]].to_numpy()
    for node in ("q_bs", "q_jammer", "q_ris"):
        assert np.linalg.norm(q - np.asarray(recorded[node]), axis=1).min() >= 10.0 - 1e-3, node
    assert q[:, 2].min() >= 5.0 - 1e-6


def test_fig17_draws_the_three_flights_from_the_table():
    from risjam.figures.gap import fig17

    from risjam.storage.schema import GAP_FLIGHTS, read_table

    flights = read_table(RESULTS / "gap_flights.csv", GAP_FLIGHTS)  # stored as .csv.gz
    marks = pd.read_csv(RESULTS / "landmarks.csv")
    assert set(flights.flight) == {"rate-plan", "return-plan", "learner"}
    fig = fig17(flights, marks)
    ax = fig.axes[0]
    assert len([ln for ln in ax.get_lines() if len(ln.get_xdata()) > 1]) == 3
    with pytest.raises(RisjamError, match="unknown flights"):
        fig17(flights.assign(flight="other"), marks)
    with pytest.raises(RisjamError, match="no data"):
        fig17(flights.iloc[:0], marks)
