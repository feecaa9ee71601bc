"""Learner options (clock, terminal, reward scaling, pre-activation penalty), the collapse diagnostics of train.csv,
the collapse rule, and the sweep's explicit points."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pandas as pd
import pytest
import torch
from gymnasium.utils.env_checker import check_env
from typer.testing import CliRunner

import risjam.systems.training as tr
from risjam.systems.td3 import TD3Config, TD3Ensemble, config_for
from risjam.cli import app
from risjam.errors import RisjamError
from risjam.stats.measures import collapsed_seeds
from risjam.profiles import get_profile
from risjam.orchestration.sweep import parse_points, point_name, points
from risjam.scenario import load_scenario
from risjam.storage.schema import TRAIN, read_sweep, read_table, write_table
from risjam.sim.batch import BatchSim
from risjam.sim.env import RisUavEnv, register

SC = load_scenario({"n_x": 2, "n_y": 2}).replace(horizon_s=2.0)  # N = 4, 20 slots
ALL_ON = {"batch_size": "16", "clock": "true", "terminal": "true", "reward_scale": "0.1",
          "pre_activation_weight": "0.01"}


def _np_mlp(net, e: int, x: np.ndarray, tanh_out: bool) -> np.ndarray:
    """Member e of a StackedMLP evaluated with numpy, layer by layer (the independent reference)."""
    h = x.astype(np.float64)
    for i, (W, b) in enumerate(zip(net.W, net.b)):
        h = h @ W[e].numpy().astype(np.float64) + b[e, 0].numpy()
        h = np.maximum(h, 0) if i < len(net.W) - 1 else (np.tanh(h) if tanh_out else h)
    return h


# --- the clock -------------------------------------------------------------------------------------------------------


def test_clock_is_the_remaining_mission_time_and_changes_nothing_else():
    plain, timed = BatchSim(SC), BatchSim(SC, clock=True)
    assert (plain.obs_dim, timed.obs_dim) == (7, 8)
    keys = [(0, 1), (1, 1)]
    o7, o8 = plain.reset(keys), timed.reset(keys)
    assert o8.shape == (2, 8) and np.all(o8[:, 7] == 1.0)
    np.testing.assert_array_equal(o8[:, :7], o7)
    act = np.random.default_rng(0).uniform(-1, 1, (SC.n_steps, 2, plain.action_dim))
    for k in range(1, SC.n_steps + 1):  # after slot k of T_w = 20: (20 - k) / 20
        r7, r8 = plain.step(act[k - 1]), timed.step(act[k - 1])
        np.testing.assert_allclose(r8.obs[:, 7], (20 - k) / 20, rtol=0, atol=1e-7)
        np.testing.assert_array_equal(r8.obs[:, :7], r7.obs)
        np.testing.assert_array_equal(r8.reward, r7.reward)
    assert r8.done and np.all(r8.obs[:, 7] == 0.0)


@pytest.mark.parametrize("clock", [False, True])
def test_env_clock_observation_space_and_check_env(clock):
    env = RisUavEnv(load_scenario({"N": 20}), clock=clock)
    space = env.observation_space
    assert space.shape == (8 if clock else 7,)
    if clock:
        assert space.low[7] == 0.0 and space.high[7] == 1.0
    assert space.low[6] == -10.0 and space.high[6] == 10.0  # the log SINR entry keeps its bounds
    check_env(env, skip_render_check=True)
    obs, _ = env.reset(seed=3)
    if clock:
        assert obs[7] == 1.0
        obs, *_ = env.step(env.action_space.sample())
        assert abs(obs[7] - 299 / 300) < 1e-7
    register()
    made = gym.make("risjam/RisUav-v0", clock=clock, N=20)
    assert made.observation_space.shape == space.shape


# --- config ----------------------------------------------------------------------------------------------------------


def test_options_off_by_default_and_absent_from_the_paper_config():
    cfg = TD3Config()
    assert (cfg.clock, cfg.terminal, cfg.reward_scale, cfg.pre_activation_weight) == (False, False, 1.0, 0.0)
    assert not {"clock", "terminal", "reward_scale", "pre_activation_weight"} & set(cfg.to_dict())
    on = config_for("ddpg", ALL_ON)  # DDPG takes the same options
    assert on.to_dict()["clock"] is True and on.to_dict()["reward_scale"] == 0.1 and on.n_critics == 1
    with pytest.raises(RisjamError, match="terminal.*clock"):
        config_for("td3", {"terminal": "true"})
    with pytest.raises(RisjamError, match="reward_scale"):
        config_for("td3", {"reward_scale": "0"})
    with pytest.raises(RisjamError, match="pre_activation_weight"):
        config_for("td3", {"pre_activation_weight": "-1"})


# --- critic target: terminal and reward scale ------------------------------------------------------------------------


@pytest.mark.parametrize("algo", ["td3", "ddpg"])
@pytest.mark.parametrize("scale", [1.0, 0.1])
def test_target_with_terminal_and_reward_scale_by_hand(algo, scale):
    hp = {"actor_hidden": "4,5,4", "critic_hidden": "6,5", "batch_size": "4", "clock": "true", "terminal": "true",
          "reward_scale": str(scale)}
    cfg = config_for(algo, hp)
    agent = TD3Ensemble(3, 2, cfg, seeds=[7, 8])
    g = torch.Generator().manual_seed(3)
    agent.critic_target.flat.copy_(torch.randn(agent.critic.flat.shape, generator=g))
    next_obs = torch.randn(2, 4, 3, generator=g)
    reward = torch.randn(2, 4, generator=g)
    done = torch.tensor([[0.0, 1.0, 0.0, 1.0], [1.0, 0.0, 0.0, 0.0]])
    noise = (torch.randn(2, 4, 2, generator=g) * 0.8).clamp(-0.5, 0.5) if algo == "td3" else None
    y = agent.target_q(reward, next_obs, noise, done)
    for s in range(2):
        for i in range(4):
            a = _np_mlp(agent.actor_target, s, next_obs[s, i].numpy(), True)
            if noise is not None:
                a = np.clip(a + noise[s, i].numpy(), -1, 1)
            x = np.concatenate([next_obs[s, i].numpy(), a])
            q = min(_np_mlp(agent.critic_target, s * cfg.n_critics + k, x, False)[0] for k in range(cfg.n_critics))
            r = scale * reward[s, i].item()
            expect = r if done[s, i] else r + 0.99 * q  # the last slot: y = c r, no bootstrap
            assert abs(y[s, i].item() - expect) < 1e-5, (s, i)


def test_terminal_flag_stored_for_the_last_slot_only():
    cfg = config_for("td3", {"batch_size": "8", "clock": "true", "terminal": "true"})
    sim = BatchSim(SC, clock=True)
    agent = TD3Ensemble(sim.obs_dim, sim.action_dim, cfg, (0, 1))
    tr.run_episode(agent, sim, 1, SC.n_steps, 10, tr.LoopState())
    done = agent.replay.storage[:, : agent.replay.size, -1]
    assert agent.replay.size == 20 and torch.equal(done[:, -1], torch.ones(2))
    assert torch.equal(done[:, :-1], torch.zeros(2, 19))
    clock = agent.replay.storage[:, : agent.replay.size, 2 * 8 + sim.action_dim]  # the next state's clock entry
    np.testing.assert_allclose(clock.numpy(), np.tile((19 - np.arange(20)) / 20, (2, 1)), atol=1e-7)


# --- collapse diagnostics and the rule -------------------------------------------------------------------------------


class _Recorder:
    """The real BatchSim, recording the positions it reports (for an independent closest-approach computation)."""

    def __init__(self, inner):
        self.inner, self.sc, self.obs_dim, self.action_dim, self.positions = inner, inner.sc, inner.obs_dim, \
            inner.action_dim, []

    def reset(self, keys):
        return self.inner.reset(keys)

    def step(self, action):
        res = self.inner.step(action)
        self.positions.append(res.position.copy())
        return res


def test_saturation_and_closest_approach_against_naive_loops():
    sim = _Recorder(BatchSim(SC))
    agent = TD3Ensemble(sim.obs_dim, sim.action_dim, config_for("td3", {"batch_size": "8"}), (0, 1, 2))
    agent.actor.b[-1][0].fill_(50.0)  # seed 0: every component saturated (tanh(50) = 1)
    agent.actor.b[-1][1, 0, :2] = -50.0  # seed 1: 2 of its 7 components saturated, both phases (N = 4)
    agent.actor.b[-1][2, 0, -1] = 50.0  # seed 2: one component saturated, the vertical acceleration
    rows = tr.run_episode(agent, sim, 1, SC.n_steps, 10**6, tr.LoopState())  # warm-up: random actions, mu evaluated
    sat = [r["saturation"] for r in rows]
    acc = [r["accel_saturation"] for r in rows]
    assert sat[0] == 1.0 and sat[1] == pytest.approx(2 / 7, abs=1e-12) and sat[2] == pytest.approx(1 / 7, abs=1e-12)
    assert acc[0] == 1.0 and acc[1] == 0.0 and acc[2] == pytest.approx(1 / 3, abs=1e-12)  # the last 3: accelerations
    for i, row in enumerate(rows):
        naive = min(float(np.sqrt(sum((p[i, k] - SC.q_ris[k]) ** 2 for k in range(3)))) for p in sim.positions)
        assert row["closest_ris_m"] == pytest.approx(naive, rel=1e-12)


def test_collapse_rule_names_the_saturated_actor_only():
    sc = SC.replace(horizon_s=0.5)  # 5 slots
    sim = BatchSim(sc)
    agent = TD3Ensemble(sim.obs_dim, sim.action_dim, config_for("td3", {"batch_size": "8"}), (0, 1))
    healthy = agent.actor.b[-1][1].clone()
    agent.actor.b[-1].fill_(1e4)  # seed 0: a synthetic collapsed actor throughout; seed 1: for its first 60 episodes
    st, rows = tr.LoopState(), []
    for e in range(1, 121):
        if e == 61:
            agent.actor.b[-1][1].copy_(healthy)  # seed 1 recovers: a freshly initialised (healthy) actor
        rows += tr.run_episode(agent, sim, e, sc.n_steps, 10**6, st)  # warm-up throughout: no update moves them
    train = pd.DataFrame(rows).assign(algo="td3", n_elements=4)
    out = collapsed_seeds(train)
    assert list(out.seed) == [0, 1] and list(out.collapsed) == [True, False] and (out.episodes == 100).all()
    assert out.last_saturation.iloc[0] == 1.0  # seed 1 over episodes 21..120: 40 saturated episodes, 60 healthy
    assert out.last_saturation.iloc[1] == pytest.approx(0.4 + 0.6 * train[(train.seed == 1) & (train.episode > 60)]
                                                        .accel_saturation.mean(), abs=1e-12)
    assert out.last_saturation.iloc[1] < 0.5
    old = collapsed_seeds(train.drop(columns="accel_saturation"))  # a train.csv from before the column: undetermined
    assert old.last_saturation.isna().all() and not old.collapsed.any()


def test_collapse_rule_ignores_saturated_phases():
    """Phases at ±π are one phase: a seed whose phases sit at the bounds but whose accelerations do not is healthy,
    and the rule reads the accelerations alone (all components together would name it collapsed)."""
    train = pd.DataFrame([{"algo": "td3", "n_elements": 20, "seed": s, "episode": e,
                           "saturation": 0.9, "accel_saturation": a}
                          for s, a in ((0, 0.1), (1, 0.8)) for e in range(1, 101)])
    out = collapsed_seeds(train)
    assert list(out.collapsed) == [False, True] and list(out.last_saturation) == pytest.approx([0.1, 0.8])


def test_old_train_csv_without_the_diagnostics_reads_and_round_trips(tmp_path):
    old = tmp_path / "train.csv"
    old.write_text("algo,n_elements,seed,episode,episode_reward,mean_rate,final_distance,steps\n"
                   "td3,20,0,1,283.4545224,1.045692035,334.9107848,300\n")
    df = read_table(old, TRAIN)
    assert df.saturation.isna().all() and df.closest_ris_m.isna().all()
    before = old.read_bytes()
    write_table(df, tmp_path / "again.csv", TRAIN)
    assert (tmp_path / "again.csv").read_bytes() == before  # unrecorded columns are not written
    with pytest.raises(RisjamError, match="NaN"):  # the other columns still refuse NaN
        write_table(df.assign(mean_rate=np.nan), tmp_path / "bad.csv", TRAIN)


# --- resume with every option on -------------------------------------------------------------------------------------


def test_resume_with_all_options_equals_uninterrupted(tmp_path, monkeypatch):
    prof = get_profile("smoke").replace(episodes=5, seeds=(0, 1), checkpoint_every=2, warmup_steps=25)

    def run(out, **kw):
        return tr.train("td3", SC, prof, out, hp_overrides=ALL_ON, progress=False, **kw)

    full = run(tmp_path / "full")
    assert json.loads((full / "config.json").read_text())["obs_dim"] == 8

    def stop(episode):
        if episode == 3:
            raise KeyboardInterrupt

    monkeypatch.setattr(tr, "_after_episode", stop)
    with pytest.raises(KeyboardInterrupt):
        run(tmp_path / "cut")
    monkeypatch.setattr(tr, "_after_episode", lambda e: None)
    cut = run(tmp_path / "cut", resume=True)
    assert (cut / "train.csv").read_bytes() == (full / "train.csv").read_bytes()
    a, b = torch.load(full / "policy.pt", weights_only=False), torch.load(cut / "policy.pt", weights_only=False)
    assert torch.equal(a["actor"], b["actor"])
    pol = tr.load_policy(cut)
    assert pol.clock and pol.obs_dim == 8


# --- sweep points ----------------------------------------------------------------------------------------------------


def test_parse_points_and_their_union_with_vary():
    pts = parse_points(["paper", "clock=True", "clock=true,terminal=true", "reward_scale=0.1"])
    assert pts == [{}, {"clock": "true"}, {"clock": "true", "terminal": "true"}, {"reward_scale": "0.1"}]
    assert [point_name(p) for p in points({}, {}, pts)] == ["default", "clock=true", "clock=true,terminal=true",
                                                            "reward_scale=0.1"]
    assert [point_name(p) for p in points({}, {}, pts[1:])] == ["clock=true", "clock=true,terminal=true",
                                                                "reward_scale=0.1"]  # no paper point unless asked
    both = points({"zeta": ["3"]}, {"gamma": ["0.9"]}, [{"clock": "true"}])
    assert [point_name(p) for p in both] == ["zeta=3", "gamma=0.9,zeta=3", "clock=true,zeta=3"]
    assert parse_points([""]) == [{}] and parse_points(["terminal=true"], base_hp={"clock": "true"})
    for bad, needle in [(["terminal=true"], "clock"), (["clock=maybe"], "clock"), (["nosuch=1"], "nosuch"),
                        (["clock"], "key=value"), (["paper", "default"], "twice"), (["clock=true,clock=false"], "twice")]:
        with pytest.raises(RisjamError, match=needle):
            parse_points(bad)
    with pytest.raises(RisjamError, match="--grid and --point"):
        points({"clock": ["true"]}, {}, [{"clock": "false"}])


def test_sweep_points_accumulate_over_invocations(tmp_path):
    out = tmp_path / "sw"
    base = ["sweep", "--systems", "td3-N20", "--profile", "smoke", "--episodes", "1", "--seeds", "0",
            "--test-episodes", "2", "--durations", "1", "--set", "horizon_s=1", "--workers", "1", "--out", str(out)]
    runner = CliRunner()
    res = runner.invoke(app, [*base, "--point", "paper"])
    assert res.exit_code == 0, res.output
    res = runner.invoke(app, [*base, "--point", "paper", "--point", "clock=true,terminal=true"])
    assert res.exit_code == 0 and res.output.count("skipped") == 1, res.output
    df = read_sweep(out / "sweep.csv")
    assert set(df.point) == {"default", "clock=true,terminal=true"}
    by = df.set_index("point")
    assert by.loc["default", "clock"].lower() == "false"  # recorded: the paper's run leaves the option unwritten
    assert by.loc["clock=true,terminal=true", "terminal"].lower() == "true"
    assert by.loc["clock=true,terminal=true", "varied"] == "clock+terminal" and by.loc["default", "varied"] == "none"
    res = runner.invoke(app, [*base, "--point", "paper"])  # a later invocation keeps every complete point
    assert res.exit_code == 0, res.output
    again = read_sweep(out / "sweep.csv")
    assert set(again.point) == {"default", "clock=true,terminal=true"} and {"clock", "terminal"} <= set(again.columns)
    res = runner.invoke(app, [*base, "--point", "terminal=true"])
    assert res.exit_code == 2 and "clock" in res.output


# --- the saturation figure -------------------------------------------------------------------------------------------


def _train_frame(saturation) -> pd.DataFrame:
    rows = [{"algo": "td3", "n_elements": 20, "seed": s, "episode": e, "episode_reward": 1.0, "mean_rate": 1.0,
             "final_distance": 5.0, "steps": 300, "saturation": 1.0, "accel_saturation": saturation(s, e),
             "closest_ris_m": 50.0}
            for s in (0, 1) for e in range(1, 151)]
    return pd.DataFrame(rows)


def test_saturation_figure_curves_and_skip_notice(tmp_path):
    from risjam.figures.render import draw
    from risjam.figures.training import fig_saturation

    train = _train_frame(lambda s, e: 1.0 if s == 0 else (0.2 if e % 2 else 0.0))
    fig = fig_saturation(train)
    lines = fig.axes[0].get_lines()
    seed0, seed1, mean = (ln.get_ydata() for ln in lines[:3])
    assert np.all(seed0 == 1.0) and seed1[-1] == pytest.approx(0.1)  # trailing 100-episode mean
    assert seed1[0] == pytest.approx(0.2) and mean[-1] == pytest.approx(0.55)
    assert any(np.all(np.asarray(ln.get_ydata()) == 0.5) for ln in lines)  # the collapse rule's level
    d = draw({"train": train}, tmp_path / "a", "all", notice=print)
    assert sorted(p.name for p in d.paths) == ["fig4.pdf", "fig4.png", "saturation.pdf", "saturation.png"]
    notes: list[str] = []
    old = train.assign(saturation=np.nan, accel_saturation=np.nan)
    d = draw({"train": old}, tmp_path / "b", "all", notice=notes.append)  # "all": not drawn, nothing to say
    assert sorted(p.name for p in d.paths) == ["fig4.pdf", "fig4.png"]
    assert not [n for n in notes if "saturation" in n]
    notes.clear()
    d = draw({"train": old}, tmp_path / "c", "saturation", notice=notes.append)  # asked for: skipped with a notice
    assert d.paths == [] and notes == ["saturation skipped: train.csv has no accel_saturation column (written before "
                                       "the diagnostic existed)"]
