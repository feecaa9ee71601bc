"""Bugs a round of hand-planted mutations showed the suite could not see: one test per kind, each checked by planting
the bug and watching it fail.

(a) the test protocol giving each seed other test episodes; (b) the simulator's action clip removed; (c) the planner's
stand-off from the BS dropped; (d) the via-waypoint starts leaving at the earliest slot that reaches q_F; (e) the fast
Dinkelbach path's tolerance loosened; (f) the table reader preferring X.csv over X.csv.gz; (g) the atomic writer
leaving its temporary file on Ctrl-C.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from risjam.scenario import load_scenario, scenario_for_test

N = 5  # a 5 x 1 RIS: 8 actions


def _toward_goal(obs: np.ndarray) -> np.ndarray:
    d = -np.asarray(obs[:, :3], float)
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
    return np.concatenate([np.full((len(obs), N), 0.3), d], axis=1)


def test_a_every_seed_flies_the_same_test_episodes(tmp_path: Path):
    """(a) Sec. V-C: the same 500 test episodes for every seed and system.  One policy flown as seeds 0 and 5 gives
    the same rows for both, and episode e is the flight with fading key (2**31 - 1, e) flown alone."""
    import risjam
    from risjam.sim.batch import BatchSim
    from risjam.storage.schema import TEST_EPISODES, read_table

    run = risjam.evaluate({0: _toward_goal, 5: _toward_goal}, N=N, label="twice", out=tmp_path / "twice",
                          durations=[5], episodes=3)
    eps = read_table(next(iter(sorted(run.glob("test/episodes.csv*")))), TEST_EPISODES).sort_values("episode")
    s0, s5 = eps[eps.seed == 0], eps[eps.seed == 5]
    np.testing.assert_array_equal(s0.mean_rate.to_numpy(), s5.mean_rate.to_numpy())
    sc = scenario_for_test(load_scenario({"N": N}), 5.0)
    for e in (0, 2):
        sim = BatchSim(sc)
        obs = sim.reset([(2**31 - 1, e)])
        rates = []
        for _ in range(sc.n_steps):
            res = sim.step(_toward_goal(obs))
            obs = res.obs
            rates.append(float(res.rate[0]))
        for seed_rows in (s0, s5):
            assert seed_rows.mean_rate.iloc[e] == pytest.approx(np.mean(rates), rel=1e-9)


def test_b_actions_outside_the_box_act_as_their_clipped_values():
    """(b) The simulator clips every action to [-1, 1]: phases 1.5 (-> π, not 1.5 π) and accelerations ±3 (-> ±A_max)
    fly exactly as 1 and ±1."""
    from risjam.sim.batch import BatchSim

    sc = load_scenario({"N": N})
    out = []
    for scale in (1.0, 1.5, 3.0):
        sim = BatchSim(sc)
        sim.reset([(7, 0), (7, 1)])
        a = np.tile(np.r_[np.ones(N), 1.0, -1.0, 1.0], (2, 1)) * scale
        res = [sim.step(a) for _ in range(5)][-1]
        out.append((res.theta, res.position, res.acceleration, res.rate))
    for other in out[1:]:
        for x, y in zip(out[0], other):
            np.testing.assert_array_equal(x, y)
    assert np.allclose(np.abs(out[0][0]), np.pi)  # θ = π a at the bound


def test_c_the_planner_keeps_its_stand_off_from_the_bs_jammer_and_ris():
    """(c) The planner's constraints hold ``standoff_m - ||q_t - q_X||`` for X = BS and jammer and the RIS's own
    stand-off, every slot: each block is found in g, computed here from the positions alone."""
    import torch

    from risjam.systems import planner as P

    sc = load_scenario({"N": N, "horizon_s": 3.0, "delta": 0.5})
    cfg = P.planner_config({"draws": "1", "standoff_m": "4", "ris_standoff_m": "6"})
    model = P.Model(sc, P.planning_draws(sc, P.planning_keys(cfg)), cfg)
    rng = np.random.default_rng(0)
    q = rng.uniform(-30, 30, (sc.n_steps, 3)) + [0.0, 0.0, 20.0]
    v = rng.uniform(-5, 5, (sc.n_steps, 3))
    g = model.constraints(torch.tensor(q), torch.tensor(v), None).numpy()
    for node, keep in ((sc.q_bs, 4.0), (sc.q_jammer, 4.0), (sc.q_ris, 6.0)):
        want = keep - np.linalg.norm(q - np.asarray(node), axis=1)
        hits = [i for i in range(g.size - want.size + 1) if np.allclose(g[i:i + want.size], want, rtol=0, atol=1e-9)]
        assert hits, f"no stand-off block for the node at {node}"


def test_d_via_starts_leave_the_waypoint_at_the_latest_slot_that_reaches_q_f():
    """(d) via-bs / via-ris orbit the waypoint as long as possible: the start's schedule reaches q_F, and leaving at
    the next later candidate slot would not."""
    from risjam.systems import planner as P

    sc = scenario_for_test(load_scenario({"N": N}), 30.0)
    radius = sc.goal_radius_m - 0.5
    n = sc.n_steps
    leave = np.unique(np.linspace(0, n, 61).round().astype(np.int64))  # the candidates of start_schedule
    for name, waypoint in (("via-bs", sc.q_bs + [0.0, 0.0, 2.0]), ("via-ris", sc.q_ris + [0.0, 0.0, 1.0])):
        waypoint = np.maximum(waypoint, [-np.inf, -np.inf, sc.z_min_m + 2.0])
        acc, dist = P.start_schedule(sc, name, radius)
        all_acc, all_dist = P.guided_flight(sc, waypoint, leave)
        (i,) = [c for c in range(len(leave)) if np.array_equal(all_acc[c], acc)][:1]
        assert dist <= radius and all_dist[i] == dist
        reaching = np.flatnonzero(all_dist <= radius)
        assert reaching.size >= 2, "a mission where several leave slots reach q_F (else the rule is not tested)"
        assert i == reaching[-1] and (i + 1 == len(leave) or all_dist[i + 1] > radius), name


def test_e_the_fast_dinkelbach_path_stops_at_its_documented_tolerance():
    """(e) The batched solver's default stopping tolerance is the documented 1e-6 (max Newton step |dθ|): the default
    solve is bit for bit the explicit tol=1e-6 one (same machine), and tol=1e-2 stops elsewhere.

    No justified tolerance on the outputs can see 1e-2: measured on 800 Rician slots (N = 20, 40; RIS gains 1-20),
    tol=1e-2 moves the SINR by <= 2e-9 dB and θ by <= 3.3e-5 rad from a tol=1e-12 solve, and its first-order residual
    is no larger than the 1e-6 solve's (Newton converges quadratically, so a step below 1e-2 already lands at ~1e-4 rad
    or better).  That is far below what any figure or claim resolves (rates to 1e-3 bit/s/Hz), so the tolerance is
    pinned as a contract (it sets the cost and the bits of every committed Baseline 2 number), not as accuracy."""
    from risjam.systems.dinkelbach import dinkelbach

    rng = np.random.default_rng(4)
    n, batch = 20, 200
    cn = lambda *s: (rng.standard_normal(s) + 1j * rng.standard_normal(s)) / np.sqrt(2)  # noqa: E731
    ch = {"h_bu": 1e-4 * cn(batch), "h_ju": 1e-4 * cn(batch), "h_br": 3e-3 * cn(batch, n),
          "h_jr": 3e-3 * cn(batch, n), "h_ru": 0.3 * cn(batch, n)}
    p, noise = 1.0, 1e-13
    default = dinkelbach(ch, p, p, noise)
    explicit = dinkelbach(ch, p, p, noise, tol=1e-6)
    loose = dinkelbach(ch, p, p, noise, tol=1e-2)
    np.testing.assert_array_equal(default.theta, explicit.theta)
    np.testing.assert_array_equal(default.iterations, explicit.iterations)
    assert not np.array_equal(default.theta, loose.theta)  # the tolerance reaches the solver
    assert np.abs(10 * np.log10(loose.sinr / default.sinr)).max() < 1e-6  # and is harmless to the SINR


def test_f_the_packed_table_wins_over_a_plain_one_beside_it(tmp_path: Path):
    """(f) ``results compact`` writes X.csv.gz and removes X.csv only after it reads back equal, so with both present
    the packed one is the table: read_table, has_table and table_file take it."""
    from risjam.storage.schema import LANDMARKS, csv_bytes, read_table, table_file

    rows = pd.DataFrame({"name": ["bs"], "x": [0.0], "y": [0.0], "z": [0.0]})
    packed = rows.assign(x=[1.0])
    (tmp_path / "landmarks.csv").write_text(rows.to_csv(index=False))
    (tmp_path / "landmarks.csv.gz").write_bytes(csv_bytes(packed.to_csv(index=False), True))
    assert table_file(tmp_path / "landmarks.csv") == tmp_path / "landmarks.csv.gz"
    assert read_table(tmp_path / "landmarks.csv", LANDMARKS).x.tolist() == [1.0]


def test_g_an_interrupted_atomic_write_leaves_no_temporary_file(tmp_path: Path, monkeypatch):
    """(g) Ctrl-C (KeyboardInterrupt, not an Exception) in the middle of a write: the old file is intact and no
    temporary file is left beside it."""
    from risjam.storage import atomic

    target = tmp_path / "table.csv"
    target.write_text("old")

    def interrupted(fd):
        raise KeyboardInterrupt

    monkeypatch.setattr(atomic.os, "fsync", interrupted)
    with pytest.raises(KeyboardInterrupt):
        atomic.atomic_write_text(target, "new")
    assert target.read_text() == "old"
    assert sorted(os.listdir(tmp_path)) == ["table.csv"]
