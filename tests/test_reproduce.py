"""Test protocol and `reproduce-all --profile smoke` end to end; a second invocation does no work."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from matplotlib.image import imread

from risjam.experiments.evaluate import evaluate
from risjam.experiments.profiles import get_profile
from risjam.experiments.reproduce import (
    REFERENCE_SYSTEMS,
    ROBUSTNESS_JAMMERS,
    SYSTEMS,
    TRAINED_SYSTEMS,
    reproduce_all,
    run_name,
)
from risjam.experiments.train import load_policy
from risjam.schema import CLAIMS, CONVERGENCE, GOAL_REACH, LANDMARKS, TEST_EPISODES, TEST_STEPS, TRAIN, read_table


@pytest.fixture(scope="module")
def smoke(tmp_path_factory) -> tuple[Path, list[str]]:
    out = tmp_path_factory.mktemp("smoke")
    lines: list[str] = []
    reproduce_all(get_profile("smoke"), out, max_workers=2, echo=lines.append)
    return out, lines


def test_every_table_valid_and_every_system_present(smoke):
    out, _ = smoke
    profile = get_profile("smoke")
    train = read_table(out / "train.csv", TRAIN)
    eps = read_table(out / "test_episodes.csv", TEST_EPISODES)
    steps = read_table(out / "test_steps.csv", TEST_STEPS)
    read_table(out / "landmarks.csv", LANDMARKS)
    trained = {(a, 0 if a == "baseline1" else n) for a, n in TRAINED_SYSTEMS}
    systems = trained | set(REFERENCE_SYSTEMS)
    assert set(map(tuple, train[["algo", "n_elements"]].drop_duplicates().to_numpy())) == trained
    assert len(train) == len(trained) * profile.episodes * len(profile.seeds)
    nominal = eps[(eps.jammer_x == -25) & (eps.jammer_y == -25)]
    assert set(map(tuple, nominal[["algo", "n_elements"]].drop_duplicates().to_numpy())) == systems
    assert len(nominal) == len(systems) * len(profile.durations_s) * profile.test_episodes
    moved = eps[(eps.jammer_x != -25) | (eps.jammer_y != -25)]
    assert set(moved.algo) == {"td3", "ddpg"}
    assert len(moved) == 4 * len(ROBUSTNESS_JAMMERS) * len(profile.durations_s) * profile.test_episodes
    # the paper's protocol: the trajectory subset has 300 slots (δ = T/300) per (system, T, jammer, episode)
    per = steps.groupby(["algo", "n_elements", "duration_s", "jammer_x", "jammer_y", "episode"]).size()
    assert (per.to_numpy() == 300).all()
    last_t = steps.groupby(["algo", "duration_s"]).t.max().reset_index()
    assert np.allclose(last_t.t, last_t.duration_s)


def test_references_fly_the_same_protocol(smoke):
    """The three references: no training, the same test episodes and T as the trained systems, one flight."""
    out, _ = smoke
    profile = get_profile("smoke")
    eps = read_table(out / "test_episodes.csv", TEST_EPISODES)
    steps = read_table(out / "test_steps.csv", TEST_STEPS)
    refs = eps[eps.algo.isin([a for a, _ in REFERENCE_SYSTEMS])]
    td3 = eps[(eps.algo == "td3") & (eps.n_elements == 20) & (eps.jammer_x == -25)]
    key = ["duration_s", "episode"]
    assert set(map(tuple, refs[key].drop_duplicates().to_numpy())) == set(map(tuple, td3[key].to_numpy()))
    for algo, _ in REFERENCE_SYSTEMS:
        assert not (out / "runs" / run_name(algo, 20) / "train.csv").exists()
        assert (out / "runs" / run_name(algo, 20) / "test" / "DONE").is_file()
    wide = refs.pivot_table(index=key, columns="algo", values="final_distance")
    assert np.allclose(wide.to_numpy(), wide.to_numpy()[:, :1])  # one flight, three RIS settings
    reached = refs.groupby("duration_s").reached.mean().to_dict()
    assert reached == {5.0: 0.0, 30.0: 1.0, 40.0: 1.0}  # 343 m is out of reach in 5 s
    assert np.allclose(refs[refs.duration_s > 5].final_distance, 0.0, atol=1e-3)
    path = steps[steps.algo.isin([a for a, _ in REFERENCE_SYSTEMS])].pivot_table(
        index=["duration_s", "episode", "t"], columns="algo", values="x")
    assert np.allclose(path.to_numpy(), path.to_numpy()[:, :1])
    rate = refs[refs.duration_s == 30.0].groupby("algo").mean_rate.mean()
    assert rate["straight"] < rate["straight-cophase"] <= rate["straight-dinkelbach"] + 1e-9
    assert len(refs) == len(REFERENCE_SYSTEMS) * len(profile.durations_s) * profile.test_episodes


def test_claims_tables_written(smoke):
    out, _ = smoke
    claims = read_table(out / "claims.csv", CLAIMS)
    reach = read_table(out / "goal_reach.csv", GOAL_REACH)
    conv = read_table(out / "convergence.csv", CONVERGENCE)
    assert len(reach) == len(SYSTEMS) and len(conv) == len(TRAINED_SYSTEMS)
    assert set(claims.group) == {"paper", "reference"}
    assert set(claims.verdict) <= {"Reproduced", "Contradicted", "Inconclusive", "Better", "Worse"}
    assert (claims[claims.group == "paper"].verdict == "Inconclusive").all()  # smoke trains one seed
    assert "Verdict rule" in (out / "claims.md").read_text()


def test_all_figures_rendered_nonblank(smoke):
    out, _ = smoke
    for k in range(4, 12):
        img = imread(out / "figures" / f"fig{k}.png")
        assert img.std() > 0.05, f"fig{k} looks blank"
        assert (out / "figures" / f"fig{k}.pdf").stat().st_size > 1000


def test_second_invocation_does_no_work(smoke):
    out, _ = smoke
    run = out / "runs" / run_name("td3", 20)
    before = {p: p.stat().st_mtime_ns for p in run.rglob("*") if p.is_file()}
    lines: list[str] = []
    reproduce_all(get_profile("smoke"), out, max_workers=2, echo=lines.append)
    assert sum("skipped" in ln for ln in lines) == len(SYSTEMS)
    assert not any("completed" in ln or "submitted" in ln for ln in lines)
    assert {p: p.stat().st_mtime_ns for p in run.rglob("*") if p.is_file()} == before


def test_test_protocol_is_noise_free_and_deterministic(smoke, tmp_path):
    out, _ = smoke
    run = out / "runs" / run_name("td3", 20)
    a = evaluate(run, [5.0, 10.0], 6, trajectory_episodes=2, out_dir=tmp_path / "a")
    b = evaluate(run, [5.0, 10.0], 6, trajectory_episodes=2, out_dir=tmp_path / "b")
    for pa, pb in zip(a, b):
        assert pa.read_bytes() == pb.read_bytes()
    eps = pd.read_csv(a[0])
    assert eps.groupby("duration_s").size().to_dict() == {5.0: 6, 10.0: 6}
    # mean rate is sum rate over the 300 slots of every T
    assert np.allclose(eps.mean_rate * 300, eps.sum_rate)
    steps = pd.read_csv(a[1])
    assert steps.episode.nunique() == 2
    # the last slot's distance equals the episode's final distance
    last = steps.sort_values("t").groupby(["duration_s", "episode"]).tail(1).set_index(["duration_s", "episode"])
    merged = eps.set_index(["duration_s", "episode"]).join(last[["distance_to_goal"]], how="inner")
    assert np.allclose(merged.final_distance, merged.distance_to_goal)


def test_policy_is_noise_free(smoke):
    out, _ = smoke
    policy = load_policy(out / "runs" / run_name("ddpg", 40))
    obs = np.random.default_rng(0).standard_normal((1, 5, policy.obs_dim)).astype(np.float32)
    assert np.array_equal(policy.act(obs), policy.act(obs))
    assert policy.act(obs).shape == (1, 5, 43)
