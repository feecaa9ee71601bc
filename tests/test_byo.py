"""Bring your own agent: any policy on the test protocol, into a run directory every other command reads."""

from __future__ import annotations

import json
import textwrap
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

import risjam
from risjam.cli import app
from risjam.errors import RisjamError
from risjam.protocol.byo import check_label
from risjam.storage.schema import TEST_EPISODES, read_table
from risjam.scenario import load_scenario, scenario_for_test

runner = CliRunner()
N = 5  # a 5 x 1 RIS: 8 actions, quick rollouts


def toward_goal(obs: np.ndarray) -> np.ndarray:
    """Scripted: theta = 0, full acceleration along q_F - q (obs[:, :3] = (q - q_F) / 100 m)."""
    d = -np.asarray(obs[:, :3], float)
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
    return np.concatenate([np.zeros((len(obs), N)), d], axis=1)


def hover(obs: np.ndarray) -> np.ndarray:
    return np.zeros((len(obs), N + 3))


def _episodes(run: Path) -> pd.DataFrame:
    return read_table(next(iter(sorted(run.glob("test/episodes.csv*")))), TEST_EPISODES)


def _naive(policy, duration_s: float, episode: int) -> tuple[float, float]:
    """The same test episode flown slot by slot, alone (B = 1), with the protocol's fading key (2**31 - 1, e)."""
    from risjam.sim.batch import BatchSim

    sc = scenario_for_test(load_scenario({"N": N}), duration_s)
    sim = BatchSim(sc)
    obs = sim.reset([(2**31 - 1, episode)])
    rates = []
    for _ in range(sc.n_steps):
        res = sim.step(policy(obs))
        obs = res.obs
        rates.append(float(res.rate[0]))
    return float(np.mean(rates)), float(res.distance[0])


def test_evaluate_flies_the_protocol_episodes_and_writes_a_run_directory(tmp_path: Path):
    """risjam.evaluate = the test episodes flown one by one; config.json holds label, description, provenance."""
    run = risjam.evaluate(toward_goal, N=N, label="to-goal", out=tmp_path / "to-goal", durations=[5, 10],
                          episodes=3, learned=False, description="straight at q_F")
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["label"] == "to-goal" and cfg["description"] == "straight at q_F" and cfg["learned"] is False
    assert {"risjam_version", "git_commit", "scenario"} <= set(cfg) and (run / "DONE").is_file()
    eps = _episodes(run)
    assert set(eps.algo) == {"to-goal"} and set(eps.n_elements) == {N} and len(eps) == 6
    for dur in (5.0, 10.0):
        for e in (0, 2):
            row = eps[(eps.duration_s == dur) & (eps.episode == e)].iloc[0]
            rate, dist = _naive(toward_goal, dur, e)
            assert row.mean_rate == pytest.approx(rate, rel=1e-9) and row.final_distance == pytest.approx(dist)


class _Act:
    def act(self, obs):
        return toward_goal(obs)


class _Predict:  # the Stable-Baselines3 interface
    def predict(self, obs, deterministic=False):
        assert deterministic
        return hover(obs), None


def test_one_policy_per_seed_each_flies_its_own_rows(tmp_path: Path):
    """A mapping {seed: policy}: seed 3 (act) flies toward the goal, seed 7 (predict) hovers; each seed's rows equal
    a run of that policy alone."""
    both = risjam.evaluate({3: _Act(), 7: _Predict()}, N=N, label="pair", out=tmp_path / "pair", durations=[5],
                           episodes=2)
    alone = risjam.evaluate([hover], N=N, label="alone", out=tmp_path / "alone", durations=[5], episodes=2)
    eps, ref = _episodes(both), _episodes(alone)
    assert sorted(set(eps.seed)) == [3, 7]
    np.testing.assert_array_equal(eps[eps.seed == 7].final_distance.to_numpy(), ref.final_distance.to_numpy())
    assert (eps[eps.seed == 3].final_distance.to_numpy() < ref.final_distance.to_numpy()).all()


@pytest.mark.parametrize("policy, needle", [
    (lambda obs: np.zeros((len(obs), 3)), "action shape"),
    (lambda obs: np.full((len(obs), N + 3), np.nan), "non-finite"),
    ("not a policy", "not a policy"),
])
def test_a_bad_policy_is_one_error_and_leaves_nothing(tmp_path: Path, policy, needle):
    out = tmp_path / "bad"
    with pytest.raises(RisjamError, match=needle):
        risjam.evaluate(policy, N=N, label="bad", out=out, durations=[5], episodes=2)
    assert not out.exists()


def test_an_existing_run_directory_is_never_replaced(tmp_path: Path):
    out = tmp_path / "taken"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    with pytest.raises(RisjamError, match="never replaced"):
        risjam.evaluate(hover, N=N, label="x", out=out, durations=[5], episodes=2)
    assert [p.name for p in out.iterdir()] == ["keep.txt"]


@pytest.mark.parametrize("label", ["td3", "td3-b1", "baseline3", "a b", "", "-x", "x" * 41])
def test_labels_that_could_be_confused_are_refused(label):
    with pytest.raises(RisjamError, match="label"):
        check_label(label)


def test_cli_policy_module_attr_and_factory(tmp_path: Path, monkeypatch):
    """`risjam test --policy mod:attr` and `mod:factory()` import from the current directory."""
    (tmp_path / "mypolicies.py").write_text(textwrap.dedent(f"""
        import numpy as np
        def hover_policy(obs):
            return np.zeros((len(obs), {N} + 3))
        def make():
            return hover_policy
    """))
    monkeypatch.chdir(tmp_path)
    common = ["--N", str(N), "--durations", "5", "--episodes", "2"]
    r = runner.invoke(app, ["test", "--policy", "mypolicies:hover_policy", *common])
    assert r.exit_code == 0, r.output
    assert "runs/hover-policy-N5" in r.output and "risjam compare" in r.output
    r = runner.invoke(app, ["test", "--policy", "mypolicies:make()", "--label", "made", "--scripted",
                            "--out", "made", *common])
    assert r.exit_code == 0, r.output
    assert json.loads((tmp_path / "made" / "config.json").read_text())["learned"] is False
    np.testing.assert_array_equal(_episodes(tmp_path / "made").final_distance,
                                  _episodes(tmp_path / "runs" / "hover-policy-N5").final_distance)
    r = runner.invoke(app, ["test", "--policy", "mypolicies:nothing", *common])
    assert r.exit_code == 2 and "no attribute" in r.output
    r = runner.invoke(app, ["test", "--durations", "5"])
    assert r.exit_code == 2 and "--policy" in r.output


def test_end_to_end_evaluate_plot_compare(tmp_path: Path):
    """evaluate -> run dir -> plot --run (Fig 7, legend naming the system's seeds x episodes) -> compare against a
    tiny results directory of runs built here."""
    from risjam.protocol.evaluate import evaluate as protocol
    from risjam.systems.untrained import reference_run

    sc = load_scenario({"N": N})
    ref = reference_run("straight-cophase", sc, tmp_path / "results" / "runs")
    protocol(ref, [5.0, 10.0], 6)
    mine = risjam.evaluate(hover, N=N, label="hover", out=tmp_path / "hover", durations=[5, 10], episodes=6,
                           learned=False)
    r = runner.invoke(app, ["plot", "--run", str(mine), "--run", str(tmp_path / "results"), "--fig", "7",
                            "--out", str(tmp_path / "figs")])
    assert r.exit_code == 0, r.output
    assert (tmp_path / "figs" / "fig7.png").is_file()
    r = runner.invoke(app, ["compare", "--run", str(mine), "--results", str(tmp_path / "results")])
    assert r.exit_code == 0, r.output
    table = pd.read_csv(mine / "compare.csv")
    assert len(table) == 3 * 2 and set(table.system_b) == {f"straight-cophase N={N}"}
    # hovering at the start never reaches q_F: farther from it than flying straight, never better
    dist = table[(table.metric == "final_distance")]
    assert (dist["diff"] > 0).all() and (dist.verdict == "Worse").all() and (dist.p_better == 0).all()
    assert "Worse" in (mine / "compare.md").read_text() and "Verdict rule" in (mine / "compare.md").read_text()
