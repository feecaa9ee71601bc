"""Baseline 3 without the RIS (N = 0, ``ris = false``; issue #31 item 2): the planner's model is the simulator's
physics of that scenario (its predicted rate along the plan is the rate BatchSim gives the same flight), brute force
over a grid of schedules does not beat its plan, q_R is no stand-off when no RIS is there, and the run directory,
CLI and sweep name it ``baseline3-N0``.

Missions are tiny (3-40 slots, K <= 2 draws) so the module stays fast.
"""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch
from typer.testing import CliRunner

from risjam.cli import app
from risjam.protocol.evaluate import TEST_STREAM, planner_run
from risjam.scenario import load_scenario, scenario_for_test
from risjam.sim import channels as ch
from risjam.sim.batch import BatchSim
from risjam.systems import planner as P
from risjam.systems import untrained as R

torch.set_num_threads(1)

#: the validated model's bounds on the direct links, EVM and noise (risjam/presets/validated.toml), without a RIS
BOUNDED = dict(ris=False, bs_min_distance_m=10.0, jammer_min_distance_m=10.0, evm=0.08, noise_dbm=-109.0)
#: a 4 s mission of 40 slots that starts 14 m from the BS (inside the reach of its 10 m bound) and ends 23 m away
SMALL = dict(horizon_s=4.0, delta=0.1, q_start=[-14.0, -2.0, 5.0], q_goal=[6.0, -12.0, 9.0], goal_radius_m=10.0)
#: 6 rounds: with 4, on some CPUs neither start reached the feasibility tolerance (the stand-off broken by 1 mm)
SMALL_CFG = {"draws": "2", "starts": "straight,via-bs", "max_iter": "60", "rounds": "6"}


def fly_independently(sc, accelerations: np.ndarray, keys) -> np.ndarray:
    """Per-slot rates (B, T_w) of the open-loop schedule flown through BatchSim, float64 actions, no planner code."""
    sim = BatchSim(sc)
    sim.reset(list(keys))
    rates = []
    for t in range(sc.n_steps):
        rates.append(sim.step(np.tile(accelerations[t] / sc.a_max, (len(keys), 1))).rate)
    return np.array(rates).T


@pytest.mark.parametrize("bounds", [{"ris": False}, BOUNDED], ids=["paper", "validated"])
def test_the_planner_model_is_the_simulator_physics_without_a_ris(bounds):
    """At any position, inside the links' bounds too, Model.rates = the simulator's rate (channels_from_draws,
    sinr with the scenario's EVM, rate) on the same draws: no surrogate is left when N = 0."""
    sc = load_scenario({**SMALL, **bounds})
    cfg = P.planner_config(SMALL_CFG)
    draws = P.planning_draws(sc, P.planning_keys(cfg))
    model = P.Model(sc, draws, cfg)
    rng = np.random.default_rng(3)
    near_bs = rng.uniform(-8, 8, (sc.n_steps // 2, 3)) + [0, 0, 9]  # within 10 m of q_B
    near_jam = sc.q_jammer + rng.uniform(-6, 6, (sc.n_steps - len(near_bs), 3)) + [0, 0, 7]
    pos = np.vstack([near_bs, near_jam])
    predicted = model.rates(torch.tensor(pos)).numpy()  # (K, T_w)
    for k in range(cfg.draws):
        w = {link: draws[link][k] for link in ch.LINKS}
        channels = ch.channels_from_draws(pos, sc, w)
        assert channels["h_ru"].shape == (len(pos), 0)  # the simulator has no RIS here either
        gamma = ch.sinr(channels, np.zeros((len(pos), 0)), sc.p_bs_w, sc.p_jam_w, sc.noise_w, sc.evm)
        np.testing.assert_allclose(predicted[k], ch.rate(gamma), rtol=1e-12, atol=0)


@pytest.fixture(scope="module")
def no_ris_run(tmp_path_factory):
    """The planner run of the small mission under the bounded model without a RIS: plan, then 3 test episodes."""
    out = tmp_path_factory.mktemp("planner-n0")
    sc = load_scenario({**SMALL, **BOUNDED})
    return sc, planner_run(sc, out, [4.0], episodes=3, cfg=P.planner_config(SMALL_CFG), trajectory_episodes=1)


def test_the_predicted_rate_along_the_plan_is_the_simulators(no_ris_run):
    """Along the plan, the planner's own rate (its objective and Model.rates at the plan's positions) equals the
    rate BatchSim gives that flight on the planning draws, and the test protocol's rates are BatchSim's on the
    test keys."""
    sc, run_dir = no_ris_run
    cfg = P.planner_config(SMALL_CFG)
    plan = R.load_plan(run_dir / "plans" / "T4.npz")
    assert plan.scaled_slots == 0 and plan.reachable and plan.final_distance <= sc.goal_radius_m
    keys = P.planning_keys(cfg)
    flown = fly_independently(sc, plan.accelerations, keys)  # (K, T_w)
    model = P.Model(sc, P.planning_draws(sc, keys), cfg)
    np.testing.assert_allclose(model.rates(torch.tensor(plan.positions)).numpy(), flown, rtol=1e-9)
    assert plan.objective == pytest.approx(flown.mean(), rel=1e-9)
    assert plan.objective_dinkelbach == pytest.approx(flown.mean(), rel=1e-9)  # scored through BatchSim, no phases
    # the plan keeps the bound of each direct link as its stand-off, and the bound binds: it goes to 10 m of q_B
    # (to the solver's feasibility tolerance, which the chosen start met)
    assert min(s["violation"] for s in plan.starts.values()) <= cfg.feas_tol
    d_bs = np.linalg.norm(plan.positions - sc.q_bs, axis=1)
    assert d_bs.min() >= 10.0 - cfg.feas_tol and d_bs.min() < 10.5
    # the test protocol: episodes.csv holds BatchSim's rate of this flight on the test keys (TEST_STREAM, e)
    eps = pd.read_csv(run_dir / "test" / "episodes.csv").sort_values("episode")
    test_rates = fly_independently(scenario_for_test(sc, 4.0), plan.accelerations,
                                   [(TEST_STREAM, e) for e in range(3)])
    np.testing.assert_allclose(eps["mean_rate"].to_numpy(), test_rates.mean(axis=1), rtol=1e-6)  # float32 actions


def test_the_run_is_baseline3_n0(no_ris_run):
    sc, run_dir = no_ris_run
    assert run_dir.name == "baseline3-N0" and (run_dir / "DONE").is_file()
    config = json.loads((run_dir / "config.json").read_text())
    assert config["algo"] == "baseline3" and config["n_elements"] == 0 and config["scenario"]["ris"] is False
    eps = pd.read_csv(run_dir / "test" / "episodes.csv")
    assert set(eps["algo"]) == {"baseline3"} and set(eps["n_elements"]) == {0}


def _brute_force(sc, keys) -> tuple[float, np.ndarray]:
    """The best mean rate over every schedule in {-A, 0, A}³ per slot (19683 of them) flown through BatchSim that
    keeps d >= 10 m from q_B and q_J (the bounded links' stand-offs) with every request applied unscaled."""
    grid = np.array(list(itertools.product([-sc.a_max, 0.0, sc.a_max], repeat=3)))
    combos = np.array(list(itertools.product(range(len(grid)), repeat=3)))
    sim = BatchSim(sc)
    sim.reset([k for _ in combos for k in keys])
    total, feasible = np.zeros(len(combos) * len(keys)), np.ones(len(combos) * len(keys), bool)
    for t in range(3):
        act = np.repeat(grid[combos[:, t]], len(keys), axis=0) / sc.a_max
        res = sim.step(act)
        feasible &= np.all(np.abs(res.acceleration - act * sc.a_max) < 1e-12, axis=1)
        for node in (sc.q_bs, sc.q_jammer):
            feasible &= np.linalg.norm(res.position - node, axis=1) >= 10.0
        total += res.rate
    mean = total.reshape(len(combos), len(keys)).mean(1) / 3
    feasible = feasible.reshape(len(combos), len(keys)).all(1)
    best = int(np.argmax(np.where(feasible, mean, -np.inf)))
    return float(mean[best]), grid[combos[best]]


def test_brute_force_does_not_beat_the_plan_and_q_r_is_no_stand_off():
    """3 slots of 1 s under the bounded model without a RIS, 12 m from the BS (its 10 m bound within reach), K = 1:
    no schedule of the {-A, 0, A} grid that keeps the stand-offs beats the plan.  q_R is placed on the brute-force
    optimum's path with the planner's default 10 m RIS stand-off in force: without a RIS it must not keep the plan
    away (a stand-off from empty space would cost rate the grid then wins)."""
    base = dict(horizon_s=3.0, delta=1.0, pitch_max_deg=90.0, z_min_m=-1000.0, q_start=[-13.0, -4.0, 3.0],
                q_goal=[-6.0, 8.0, 4.0], goal_radius_m=1000.0, v_start_speed=2.0)
    cfg = P.planner_config({"draws": "1", "starts": "straight,via-bs", "margin_speed": "0", "margin_pitch": "0",
                            "margin_floor_m": "0"})
    assert cfg.ris_distance_m == P.FAR_FIELD_STANDOFF_M
    keys = P.planning_keys(cfg)
    sc = load_scenario({**base, **BOUNDED})
    best, schedule = _brute_force(sc, keys)
    q, _, _ = P.replay_mobility(sc, schedule)
    sc = sc.replace(q_ris=q[1].tolist())  # the RIS point on the best grid flight's second slot
    assert _brute_force(sc, keys)[0] == best  # without a RIS, q_R changes nothing in the simulator
    plan = P.plan(sc, cfg)
    flown = fly_independently(sc, plan.accelerations, keys).mean()
    assert plan.objective == pytest.approx(flown, rel=1e-9)
    assert flown >= best * (1 - 1e-6), f"brute force {best:.6f} beats the plan {flown:.6f}"
    assert np.linalg.norm(plan.positions - sc.q_bs, axis=1).min() >= 10.0 - 1e-6


def test_cli_and_sweep_plan_n0(tmp_path: Path):
    """``risjam baseline planner --N 0`` plans without the RIS into baseline3-N0; the sweep accepts baseline3-N0
    (and still refuses a learner at N = 0)."""
    from risjam.errors import RisjamError
    from risjam.orchestration.sweep import parse_systems

    toml = tmp_path / "small.toml"
    toml.write_text("".join(f"{k} = {json.dumps(v)}\n" for k, v in SMALL.items()))
    hp = [a for k, v in SMALL_CFG.items() for a in ("--hp", f"{k}={v}")]
    result = CliRunner().invoke(app, ["baseline", "planner", "--N", "0", "--out", str(tmp_path / "runs"),
                                      "--scenario", str(toml), "--durations", "4", "--episodes", "2", *hp])
    assert result.exit_code == 0, result.output
    config = json.loads((tmp_path / "runs" / "baseline3-N0" / "config.json").read_text())
    assert config["n_elements"] == 0 and config["scenario"]["ris"] is False
    assert parse_systems("baseline3-N0,baseline3-N20") == [("baseline3", 0), ("baseline3", 20)]
    with pytest.raises(RisjamError, match="td3-N0"):
        parse_systems("td3-N0")
