"""Baseline 3 (model-based planner): the plan replays exactly, satisfies (1a)-(1f), the floor and (1b) by independent
arithmetic, its model matches the simulator, it finds a brute-force optimum, and the run directory / CLI work.

Missions are tiny (tens of slots, K <= 3 draws) so the module stays fast; the full problem (300 slots, K = 16) is in
``benchmarks/bench_planner.py``.
"""

from __future__ import annotations

import itertools
import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch
from typer.testing import CliRunner

from risjam.systems import planner as P
from risjam.systems import untrained as R
from risjam.protocol.evaluate import planner_run
from risjam.systems.registry import phase_solver_for
from risjam.cli import app
from risjam.scenario import load_scenario, scenario_for_test
from risjam.sim.batch import BatchSim
from risjam.sim import channels as ch
from risjam.sim import mobility

torch.set_num_threads(1)

# a 4 s mission of 40 slots: q_F 23 m from q_0, the RIS 1-3 m off the direct line (the plan should visit it)
SMALL = dict(horizon_s=4.0, delta=0.1, q_goal=[-180.0, -90.0, 8.0], q_ris=[-189.0, -93.0, 8.0])
#: ris_standoff_m 0: the small mission's q_F lies 9.5 m from its q_R, inside the default 10 m stand-off
SMALL_CFG = {"draws": "3", "starts": "straight,via-ris", "max_iter": "40", "rounds": "4", "ris_standoff_m": "0"}


def small_scenario(**kw):
    return load_scenario({**SMALL, **kw})


# --- the differentiable model mirrors the simulator's physics ---------------------------------------------------------

def test_model_mirrors_channels_mobility_and_the_floor_envelope():
    sc = small_scenario(ju_rician="jammer")
    cfg = P.planner_config({"draws": "2"})
    draws = P.planning_draws(sc, P.planning_keys(cfg))
    model = P.Model(sc, draws, cfg)
    rng = np.random.default_rng(1)
    n = sc.n_steps
    # (1a), (1c): prefix sums vs the slot-by-slot kinematics
    a = rng.uniform(-sc.a_max, sc.a_max, (n, 3))
    q, v = sc.q_start.copy(), sc.v_start.copy()
    qs, vs = [], []
    for t in range(n):
        q, v = q + v * sc.delta + 0.5 * a[t] * sc.delta**2, v + a[t] * sc.delta
        qs.append(q)
        vs.append(v)
    tq, tv = model.trajectory(torch.tensor(a))
    assert np.allclose(tq.numpy(), qs, atol=1e-10) and np.allclose(tv.numpy(), vs, atol=1e-12)
    # |h_BU|², |h_JU|² vs channels.direct_links with the same draws
    pos = sc.q_start + rng.uniform(-50, 50, (n, 3)) + [0, 0, 60]
    g_bu, g_ju = (x.numpy() for x in model.direct_gains(torch.tensor(pos)))
    for k in range(2):
        h_bu, h_ju = ch.direct_links(pos, sc, draws["bu"][k, :, 0], draws["ju"][k, :, 0])
        assert np.allclose(g_bu[k], np.abs(h_bu) ** 2, rtol=1e-9) and np.allclose(g_ju[k], np.abs(h_ju) ** 2, rtol=1e-9)
    # the floor envelope: descent_margin when descending, its slot constant otherwise (continuous at V_z = 0)
    vel = rng.normal(0, 10, (200, 3))
    need = model.floor_need(torch.tensor(vel)).numpy()
    const = 0.5 * sc.a_max * sc.delta**2
    ref = mobility.descent_margin(vel, sc.a_max, sc.delta)
    assert np.allclose(need, np.where(vel[:, 2] < 0, ref, const), atol=1e-12)


# --- the planned flight: replay, constraints, rates, cache, run directory -------------------------------------------

@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    """`run` on the small mission: plans T = 4 s, runs the test protocol (2 episodes), writes the run dir."""
    out = tmp_path_factory.mktemp("planner")
    sc = small_scenario()
    run_dir = planner_run(sc, out, [4.0], episodes=2, cfg=P.planner_config(SMALL_CFG), trajectory_episodes=1)
    return sc, run_dir


def independent_bound(channels, sc):
    """Triangle-inequality bound of the optimal-phase rate, from the simulator's channels (no planner code)."""
    a = np.abs(np.conj(channels["h_ru"]) * channels["h_br"]).sum(-1)
    b = np.abs(np.conj(channels["h_ru"]) * channels["h_jr"]).sum(-1)
    num = sc.p_bs_w * (np.abs(channels["h_bu"]) + a) ** 2
    den = sc.p_jam_w * np.maximum(np.abs(channels["h_ju"]) - b, 0.0) ** 2 + sc.noise_w
    return np.log2(1 + num / den)


def test_run_directory_and_cached_plan(small_run, monkeypatch):
    sc, run_dir = small_run
    assert run_dir.name == "baseline3-N20" and (run_dir / "DONE").is_file()
    config = json.loads((run_dir / "config.json").read_text())
    assert config["algo"] == "baseline3" and config["n_elements"] == 20 and "git_commit" in config
    assert config["planner"]["draws"] == 3 and config["scenario"]["q_ris"] == SMALL["q_ris"]
    plan = R.load_plan(run_dir / "plans" / "T4.npz")
    assert plan.accelerations.shape == (40, 3) and plan.history[plan.start].shape[1] == 3 and plan.seconds > 0
    # the test protocol flew it: every episode reaches q_F, all with the same (open-loop) path
    eps = pd.read_csv(run_dir / "test" / "episodes.csv")
    assert (eps["algo"] == "baseline3").all() and eps["reached"].eq(1).all()
    steps = pd.read_csv(run_dir / "test" / "steps.csv")
    assert np.allclose(steps[["x", "y", "z"]].to_numpy(), plan.positions, atol=1e-5)
    # evaluation reuses the cache (no re-planning) and the policy flies one slot per call
    monkeypatch.setattr(P, "plan", lambda *a, **k: pytest.fail("re-planned although cached"))
    policy = R.flight_policy("baseline3", scenario_for_test(sc, 4.0), run_dir)
    first = policy.act(np.zeros((1, 5, 7), np.float32))
    assert first.shape == (1, 5, 3) and first.dtype == np.float32 and np.all(np.abs(first) <= 1)
    assert np.allclose(first[0, 0], plan.accelerations[0] / sc.a_max, atol=1e-7)
    assert np.allclose(policy.act(np.zeros((1, 5, 7)))[0, 3], plan.accelerations[1] / sc.a_max, atol=1e-7)


def test_planned_flight_replays_exactly_and_satisfies_the_constraints(small_run):
    sc, run_dir = small_run
    plan = R.load_plan(run_dir / "plans" / "T4.npz")
    cfg = P.planner_config(SMALL_CFG)
    keys = [(cfg.seed, e) for e in range(1, cfg.draws + 1)]  # the planning keys: training-style, not the test keys
    sim = BatchSim(sc, phase_solver=phase_solver_for("baseline3", sc))
    sim.reset(keys)
    policy = R.flight_policy("baseline3", scenario_for_test(sc, 4.0), run_dir)
    q, v, acc, rates, bound = [], [], [], [], []
    for _ in range(sc.n_steps):
        res = sim.step(policy.act(np.zeros((1, len(keys), 7)))[0])
        q.append(res.position[0])
        v.append(res.velocity[0])
        acc.append(res.acceleration[0])
        rates.append(res.rate)
        bound.append(independent_bound(res.channels, sc))
    q, v, acc, rates, bound = map(np.array, (q, v, acc, rates, bound))
    # the same positions as the planner's own model, and the schedule applied unscaled
    assert np.abs(q - plan.positions).max() < 1e-5
    assert np.abs(acc - plan.accelerations).max() < 1e-6 and plan.scaled_slots == 0
    # (1a), (1c) by arithmetic; (1d)-(1f); the floor's braking envelope; (1b) within the goal radius
    qp, vp = np.vstack([sc.q_start, q[:-1]]), np.vstack([sc.v_start, v[:-1]])
    assert np.abs(q - (qp + vp * sc.delta + 0.5 * acc * sc.delta**2)).max() < 1e-9
    assert np.abs(v - (vp + acc * sc.delta)).max() < 1e-9
    speed = np.linalg.norm(v, axis=1)
    assert np.abs(acc).max() <= sc.a_max + 1e-9
    assert speed.min() >= sc.v_min and speed.max() <= sc.v_max
    assert np.all(np.abs(v[:, 2]) <= math.sin(math.radians(sc.pitch_max_deg)) * speed + 1e-12)
    horiz = np.linalg.norm(v[:, :2], axis=1)
    envelope = np.where(v[:, 2] < 0, (speed**2 - speed * horiz) / sc.a_max + 0.5 * sc.a_max * sc.delta**2, 0.0)
    assert np.all(q[:, 2] - sc.z_min_m >= envelope)
    assert np.linalg.norm(q[-1] - sc.q_goal) <= sc.goal_radius_m and plan.reachable
    # rates: the replay's Dinkelbach mean rate is the planner's score; the bound holds slot by slot and the planner's
    # model evaluates the same bound at the same positions with the same draws (its fading = the simulator's)
    assert rates.mean() == pytest.approx(plan.objective_dinkelbach, rel=1e-6)  # float32 actions vs float64
    assert np.all(rates <= bound + 1e-9)
    exact = P.Model(sc, P.planning_draws(sc, keys), P.planner_config({**SMALL_CFG, "null_smoothing": "0"}))
    model_bound = exact.rates(torch.tensor(q)).numpy().T  # (T_w, K)
    assert np.allclose(model_bound, bound, rtol=1e-9)
    # it uses the RIS: the plan passes within 3 m of it, where the rate far exceeds the straight flight's
    assert np.linalg.norm(q - sc.q_ris, axis=1).min() < 3.0


def test_starts_are_recorded_and_the_best_wins(small_run, record_property):
    """Different starts may end in different local optima (the RIS basin vs the direct one): the gap is recorded."""
    _, run_dir = small_run
    plan = R.load_plan(run_dir / "plans" / "T4.npz")
    objs = {k: v["objective"] for k, v in plan.starts.items()}
    record_property("start_objectives", objs)
    feasible = {k: o for k, o in objs.items() if plan.starts[k]["violation"] <= plan.planner["feas_tol"]} or objs
    assert set(objs) == {"straight", "via-ris"} and plan.objective == max(feasible.values())
    for name, hist in plan.history.items():  # the objective history starts at the start's value and is recorded
        assert hist[0, 0] == 0 and hist[-1, 1] == pytest.approx(objs[name])


# --- a brute-force optimum -----------------------------------------------------------------------------------------

def test_planner_finds_the_brute_force_optimum():
    """3 slots of 1 s, no RIS (the surrogate is the exact rate), K = 1 draw: every request in {-A, 0, A}³ per slot
    (19683 schedules) flown through BatchSim.  No pitch/floor limit binds, so the objective, nearly linear over the
    box, has its maximum at a vertex; the planner must find that vertex's rate to 1e-6 (relative)."""
    sc = load_scenario(ris=False, horizon_s=3.0, delta=1.0, pitch_max_deg=90.0, z_min_m=-1000.0,
                       q_start=[-60.0, -30.0, 20.0], q_goal=[-40.0, -20.0, 25.0], goal_radius_m=1000.0)
    cfg = P.planner_config({"draws": "1", "starts": "straight,via-bs", "margin_speed": "0", "margin_pitch": "0",
                            "margin_floor_m": "0", "standoff_m": "0"})
    grid = np.array(list(itertools.product([-sc.a_max, 0.0, sc.a_max], repeat=3)))
    combos = np.array(list(itertools.product(range(len(grid)), repeat=3)))  # (19683, 3 slots)
    keys = [(cfg.seed, e) for e in range(1, cfg.draws + 1)]
    sim = BatchSim(sc)
    sim.reset([k for _ in combos for k in keys])
    total = np.zeros(len(combos) * len(keys))
    feasible = np.ones(len(combos) * len(keys), bool)
    for t in range(3):
        act = np.repeat(grid[combos[:, t]], len(keys), axis=0) / sc.a_max
        res = sim.step(act)
        feasible &= np.all(np.abs(res.acceleration - act * sc.a_max) < 1e-12, axis=1)  # applied unscaled
        total += res.rate
    mean = (total.reshape(len(combos), len(keys)).mean(1)) / 3
    feasible = feasible.reshape(len(combos), len(keys)).all(1)
    best = np.max(np.where(feasible, mean, -np.inf))
    plan = P.plan(sc, cfg)
    assert plan.objective == pytest.approx(best, rel=1e-6)
    argbest = grid[combos[np.argmax(np.where(feasible, mean, -np.inf))]]
    assert np.allclose(plan.accelerations, argbest, atol=1e-3)


# --- the CLI ----------------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("args, needle", [
    (("--hp", "warp=1"), "warp"),
    (("--hp", "draws=x"), "draws"),
    (("--set", "v_min=80"), "v_min"),
    (("--durations", "4,x"), "--durations"),
])
def test_cli_bad_input_is_one_line(tmp_path: Path, args, needle):
    result = CliRunner().invoke(app, ["baseline", "planner", "--out", str(tmp_path), *args])
    lines = [ln for ln in result.output.strip().splitlines() if ln.strip()]
    assert result.exit_code == 2 and len(lines) == 1 and lines[0].startswith("risjam: error:") and needle in lines[0]


def test_cli_unwritable_out_is_one_line(tmp_path: Path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    result = CliRunner().invoke(app, ["baseline", "planner", "--out", str(blocker / "x")])
    assert result.exit_code == 2 and result.output.strip().startswith("risjam: error: cannot write")


def _cli_planner(tmp_path: Path, *args: str):
    """``risjam baseline planner`` on the small mission (T = 4 s, 2 test episodes, SMALL_CFG) into tmp_path/runs."""
    toml = tmp_path / "small.toml"
    toml.write_text("".join(f"{k} = {json.dumps(v)}\n" for k, v in SMALL.items()))
    hp = [a for k, v in SMALL_CFG.items() for a in ("--hp", f"{k}={v}")]
    return CliRunner().invoke(app, ["baseline", "planner", "--out", str(tmp_path / "runs"), "--scenario", str(toml),
                                    "--durations", "4", "--episodes", "2", *hp, *args])


def test_cli_label_names_the_planner_in_its_tables(tmp_path: Path):
    """--label works as for `risjam test` / `train`: run dir <label>-N<n>, config.json's label, the algo column of
    the test tables and of the gathered tables."""
    from risjam.storage.gather import load
    from risjam.storage.schema import TEST_EPISODES, read_table

    result = _cli_planner(tmp_path, "--label", "planner-k3")
    assert result.exit_code == 0, result.output
    run = tmp_path / "runs" / "planner-k3-N20"
    assert sorted(p.name for p in (tmp_path / "runs").iterdir()) == ["planner-k3-N20"]
    config = json.loads((run / "config.json").read_text())
    assert config["algo"] == "baseline3" and config["label"] == "planner-k3"
    eps = read_table(next(run.glob("test/episodes.csv*")), TEST_EPISODES)
    assert set(eps.algo) == {"planner-k3"} and len(eps) == 2
    assert set(load([tmp_path / "runs"])["test_episodes"].algo) == {"planner-k3"}
    bad = _cli_planner(tmp_path, "--label", "baseline3")  # a built-in name: refused before planning, one line
    assert bad.exit_code == 2 and "built-in system" in bad.output and len(bad.output.strip().splitlines()) == 1
