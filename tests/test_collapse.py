"""The test-time collapse rule (``measures.frozen_flights``): on constructed flights and on the committed ones."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from risjam.stats.measures import frozen_flights

RESULTS = Path(__file__).resolve().parents[1] / "results"
#: the committed learned seeds that fly one of three identical flights (positions equal to 1e-3 m at every slot);
#: of the later seeds 5-9, TD3 N=40 seed 7 flies the first one and TD3 N=20 seed 7 the third
IDENTICAL = {("td3", 20, 3), ("ddpg", 20, 0), ("ddpg", 20, 1), ("ddpg", 40, 2), ("ddpg", 40, 3),  # (-147.5, -72.0, 12.9)
             ("td3", 40, 7),
             ("ddpg", 20, 3), ("ddpg", 40, 1),  # (-89.7, -129.8, 70.7)
             ("ddpg", 40, 0), ("ddpg", 40, 4), ("td3-b1", 20, 3), ("td3", 20, 7)}  # (-34.0, 39.2, 0.0)
#: learned seeds committed: 5 per system, 10 for TD3 N=20, TD3 N=40, Baseline 1 and Baseline 2
LEARNED_SEEDS = 55
#: frozen too, but each into a flight of its own: along the floor at a constant 6.48 and 14.59 m/s
FROZEN_UNIQUE = {("ddpg", 20, 2), ("td3", 40, 2)}


def _steps(flights: dict[tuple[str, int, int], np.ndarray], delta: float = 0.1) -> pd.DataFrame:
    rows = []
    for (algo, n, seed), q in flights.items():
        for k, (x, y, z) in enumerate(q):
            rows.append({"algo": algo, "n_elements": n, "seed": seed, "duration_s": 30.0, "nominal": True,
                         "episode": 0, "t": (k + 1) * delta, "x": x, "y": y, "z": z})
    return pd.DataFrame(rows)


def test_constant_velocity_is_frozen_and_a_steered_flight_is_not():
    t = np.arange(1, 301)[:, None] * 0.1
    creep = np.array([-200.0, -100.0, 5.0]) + t * np.array([2.0, 0.0, 0.0])  # V_min straight on: s = 0 every slot
    turn = np.hstack([50 * np.cos(t / 10), 50 * np.sin(t / 10), 5 + 0 * t])  # 0.5 m/s^2 of centripetal acceleration
    half = np.vstack([turn[:150], turn[149] + (t[:150] - t[0] + 0.1) * (turn[149] - turn[148]) / 0.1])
    df = frozen_flights(_steps({("td3", 20, 0): creep, ("td3", 20, 1): turn, ("td3", 20, 2): half,
                                ("td3", 20, 3): creep.copy()})).set_index("seed")
    assert df.frozen_share[0] == pytest.approx(1.0) and df.frozen_share[1] == 0.0
    assert df.frozen_share[2] == pytest.approx(149 / 298, abs=0.01)  # the second half: constant velocity
    assert df.collapsed.tolist() == [True, False, True, True]
    assert df.identical_to[0] == "td3 N=20 seed 3" and df.identical_to[1] == ""


def test_non_learned_systems_are_left_out():
    q = np.zeros((300, 3)) + np.arange(300)[:, None] * np.array([0.2, 0.0, 0.0])
    df = frozen_flights(_steps({("straight", 20, 0): q, ("baseline3", 20, 0): q, ("td3", 20, 0): q}))
    assert df.algo.tolist() == ["td3"]


@pytest.mark.skipif(not (RESULTS / "gathered.json").is_file(), reason="no committed results")
def test_committed_collapse_rule_names_the_identical_flights_and_no_steering_seed():
    """All 12 committed seeds that fly an identical flight are collapsed, and so are the 2 that froze into a flight of
    their own; the other learned seeds steer (frozen share <= 0.38 against >= 0.80: a margin either side of 0.5)."""
    from risjam.storage.gather import gathered_table

    df = frozen_flights(gathered_table(RESULTS, "test_steps"))
    assert len(df) == LEARNED_SEEDS
    key = list(zip(df.algo, df.n_elements, df.seed))
    named = {k for k, c in zip(key, df.collapsed) if c}
    assert named == IDENTICAL | FROZEN_UNIQUE
    assert {k for k, s in zip(key, df.identical_to) if s} == IDENTICAL
    shares = dict(zip(key, df.frozen_share))
    assert min(shares[k] for k in named) >= 0.8 and max(v for k, v in shares.items() if k not in named) <= 0.4


# --------------------------------------------------------------------------------- why: risjam.protocol.collapse
def _constant_actor_run(tmp_path: Path, accel: dict[int, list[float]]) -> Path:
    """A results directory whose one learned run's actors output a constant action per seed: phases 0, the given
    acceleration request (in [-1, 1]^3).  Built from the golden training run with its last layer replaced (weights
    0, bias atanh(action)), so it is a real policy.pt flown by the real test-time code."""
    import json

    import torch

    from risjam.storage.blobs import load_blob, save_blob
    from risjam.systems.td3 import StackedMLP
    from risjam.systems.training import golden_run

    run = golden_run(tmp_path / "runs")
    blob = load_blob(run / "policy.pt", "policy")
    net = StackedMLP(blob["sizes"], len(blob["seeds"]), tanh_out=True)
    net.unpack_(blob["actor"])
    with torch.no_grad():
        net.W[-1].zero_()
        for i, seed in enumerate(blob["seeds"]):
            target = torch.zeros(blob["act_dim"], dtype=net.b[-1].dtype)
            target[-3:] = torch.tensor(accel[seed], dtype=target.dtype)
            net.b[-1][i].copy_(torch.atanh(target.clamp(-0.999999, 0.999999)).reshape(net.b[-1][i].shape))
    blob["actor"] = net.pack()
    save_blob(run / "policy.pt", blob)
    (tmp_path / "gathered.json").write_text(json.dumps({"runs": [{"run": str(run.relative_to(tmp_path)),
                                                                  "test": None}]}))
    return run


def test_diagnosis_reads_the_v_min_lock_and_agrees_with_the_flight(tmp_path):
    """Seed 0 brakes at full saturation from the V_min start (every axis against V_0, which points at q_F): under
    "scale" no slot applies any of it; seed 1 accelerates gently and is never dead.  The dead share is checked
    against the flight itself, flown independently through BatchSim (applied acceleration = ΔV/δ)."""
    from risjam.protocol.collapse import diagnose
    from risjam.protocol.evaluate import TEST_STREAM
    from risjam.scenario import scenario_from_record
    from risjam.storage.rundir import read_config
    from risjam.systems.training import load_policy, make_sim

    run = _constant_actor_run(tmp_path, {0: [-1.0, -1.0, -1.0], 1: [0.2, 0.2, 0.2]})
    df = diagnose(tmp_path).set_index("seed")
    sc = scenario_from_record(read_config(run)["scenario"])
    policy = load_policy(run)
    sim = make_sim("td3", sc)
    obs, v_prev, dead = sim.reset([(TEST_STREAM, 0)] * 2), sim.v.copy(), np.zeros(2)
    for _ in range(sc.n_steps):
        res = sim.step(policy.act(obs.reshape(2, 1, -1)).reshape(2, -1))
        dead += np.abs((res.velocity - v_prev) / sc.delta).max(axis=1) < 1e-9
        obs, v_prev = res.obs, res.velocity.copy()
    np.testing.assert_allclose(df.dead_share.to_numpy(), dead / sc.n_steps, atol=1e-12)
    assert df.dead_share[0] == 1.0 and df.dead_share[1] == 0.0
    assert df.lock[0] == "v_min" and df.lock[1] == "none"
    assert df.accel_saturation[0] == 1.0 and df.accel_saturation[1] == 0.0
    assert df.mean_speed[0] == pytest.approx(sc.v_min)
    assert df.live_noise[0] < 0.1 and df.live_noise_project[0] > 0.95  # the rule, not the noise, holds it
    assert df.noise_kept[0] == pytest.approx(0.5, abs=0.05) and df.noise_kept[1] > 0.9  # half the noise clipped


def test_a_seeds_diagnosis_does_not_depend_on_the_runs_beside_it(tmp_path):
    """The same run diagnosed alone, and twice in one results directory (two copies listed one after the other):
    every row is the same, the exploration draws included.  One stream shared over the runs in listing order would
    give the second copy other draws, so adding a run to a tree would move the rows of every run listed after it."""
    import json
    import shutil

    from risjam.protocol.collapse import diagnose

    run = _constant_actor_run(tmp_path / "alone", {0: [-1.0, -1.0, -1.0], 1: [0.2, 0.2, 0.2]})
    alone = diagnose(tmp_path / "alone").drop(columns="run")
    both = tmp_path / "both"
    for name in ("first", "second"):
        shutil.copytree(run, both / "runs" / name)
    (both / "gathered.json").write_text(json.dumps({"runs": [{"run": f"runs/{name}", "test": None}
                                                             for name in ("first", "second")]}))
    df = diagnose(both)
    assert df.run.tolist() == ["runs/first"] * 2 + ["runs/second"] * 2
    for name in ("first", "second"):
        pd.testing.assert_frame_equal(df[df.run == f"runs/{name}"].drop(columns="run").reset_index(drop=True), alone)
    assert 0.4 < alone.noise_kept[0] < 0.6  # the draws matter: seed 0's request sits on the bound


def test_committed_diagnosis_explains_every_collapsed_seed():
    """On the committed table: every seed the collapse rule names sits on a bound with most slots dead and is
    saturated; no other seed is dead in half its slots; "project" would let the exploration move every one."""
    from risjam.storage.schema import COLLAPSE, COLLAPSE_DIAGNOSIS, has_table, read_table

    if not has_table(RESULTS / "collapse_diagnosis.csv"):
        pytest.skip("no committed collapse_diagnosis.csv")
    diag = read_table(RESULTS / "collapse_diagnosis.csv", COLLAPSE_DIAGNOSIS)
    rule = read_table(RESULTS / "collapse.csv", COLLAPSE)
    both = rule.merge(diag, on=["algo", "n_elements", "seed"])
    assert len(both) == len(rule) == len(diag)
    c, o = both[both.collapsed], both[~both.collapsed]
    assert set(zip(c.algo, c.n_elements, c.seed)) == IDENTICAL | FROZEN_UNIQUE
    assert (c.dead_share >= 0.8).all() and (o.dead_share < 0.5).all()
    assert set(c.lock) <= {"v_min", "pitch", "floor"} and (c.accel_saturation >= 0.95).all()
    assert (both.live_noise_project >= 0.99).all()
