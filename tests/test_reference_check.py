"""The reference check (issue #30 item 3): our TD3 / DDPG beside Stable-Baselines3's on Gymnasium tasks.

The hyperparameter map (our TD3Config -> SB3 arguments) is checked against the SB3 model's own attributes after
construction, field by field (so a wrong map fails here, not as a curve that differs); a tiny run writes well-formed
tables and a figure; a complete run is skipped on re-running; bad input is one line.  SB3 is an optional dependency
(the ``reference`` extra): the tests that need it skip without it, and MuJoCo's without mujoco.
"""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
import torch
from typer.testing import CliRunner

from risjam.cli import app
from risjam.errors import RisjamError
from risjam.protocol import reference_tasks as rt
from risjam.stats.reference import diff_table, final_table, per_seed
from risjam.storage.schema import REFERENCE_DIFF, REFERENCE_EVAL, REFERENCE_FINAL, read_table

torch.set_num_threads(1)
runner = CliRunner()
TINY = dict(steps=60, warmup=20, eval_every=30, eval_episodes=1, hp={"batch_size": 16})


def _sb3():
    return pytest.importorskip("stable_baselines3")


def _linears(net: torch.nn.Module) -> list[tuple[int, int]]:
    return [(m.in_features, m.out_features) for m in net.modules() if isinstance(m, torch.nn.Linear)]


@pytest.mark.parametrize("algo", ["td3", "ddpg"])
def test_sb3_model_has_our_hyperparameters_field_by_field(algo):
    """Build the SB3 model from our config and read every hyperparameter back from the model itself."""
    sb3 = _sb3()
    from stable_baselines3.common.noise import NormalActionNoise
    from stable_baselines3.common.type_aliases import TrainFrequencyUnit

    cfg = rt.reference_config(algo, {"adam_eps": "1e-7", "adam_beta1": "0.8"})  # non-default Adam settings travel
    env = rt.make_env("Pendulum-v1")
    model = rt.make_sb3_model(cfg, env, seed=3, warmup=123)
    od, ad = env.observation_space.shape[0], env.action_space.shape[0]
    assert type(model) is (sb3.DDPG if algo == "ddpg" else sb3.TD3)
    assert model.learning_rate == cfg.actor_lr == cfg.critic_lr
    assert model.buffer_size == cfg.buffer_size == model.replay_buffer.buffer_size
    assert model.learning_starts == 123 and model.batch_size == cfg.batch_size
    assert model.tau == cfg.tau and model.gamma == cfg.gamma
    assert (model.train_freq.frequency, model.train_freq.unit) == (1, TrainFrequencyUnit.STEP)
    assert model.gradient_steps == 1 and model.seed == 3
    assert model.policy_delay == cfg.policy_delay
    # target policy smoothing: SB3's DDPG keeps sigma 0.1 but clips the noise to [-0, 0], i.e. none, as our target_std 0
    effective = model.target_policy_noise if model.target_noise_clip > 0 else 0.0
    assert effective == pytest.approx(cfg.target_std) and (cfg.target_std == 0 or
                                                           model.target_noise_clip == cfg.target_noise_clip)
    # exploration: SB3's sigma is a standard deviation, our config holds a variance
    assert isinstance(model.action_noise, NormalActionNoise)
    np.testing.assert_allclose(model.action_noise._sigma, np.full(ad, np.sqrt(cfg.exploration_noise_var)))
    np.testing.assert_allclose(model.action_noise._mu, np.zeros(ad))
    # networks: the same layer sizes as our agent's stacked MLPs, ReLU, tanh output, n_critics twins
    from risjam.systems.td3 import TD3Ensemble

    ours = TD3Ensemble(od, ad, cfg, (0,), terminal=True)
    pairs = lambda sizes: list(zip(sizes[:-1], sizes[1:]))  # noqa: E731
    assert _linears(model.actor) == pairs(ours.actor.sizes)
    assert len(model.critic.q_networks) == cfg.n_critics
    for q in model.critic.q_networks:
        assert _linears(q) == pairs(ours.critic.sizes)
    acts = {type(m).__name__ for m in model.actor.modules()} & {"ReLU", "Tanh", "ELU", "LeakyReLU"}
    assert acts == {"ReLU", "Tanh"} and isinstance(list(model.actor.mu)[-1], torch.nn.Tanh)
    # Adam on both: our learning rates, betas and eps
    for net, lr in ((model.actor, cfg.actor_lr), (model.critic, cfg.critic_lr)):
        opt = net.optimizer
        assert isinstance(opt, torch.optim.Adam)
        group = opt.param_groups[0]
        assert group["lr"] == lr and group["eps"] == cfg.adam_eps == 1e-7
        assert tuple(group["betas"]) == (cfg.adam_beta1, cfg.adam_beta2) == (0.8, 0.999)
        assert group["weight_decay"] == 0
    env.close()


def test_our_ddpg_is_sb3_ddpg():
    """Our DDPG config is TD3 with one critic, policy delay 1 and no target noise: SB3's DDPG."""
    _sb3()
    cfg = rt.reference_config("ddpg")
    assert (cfg.n_critics, cfg.policy_delay, cfg.target_std) == (1, 1, 0.0)
    name, kw = rt.sb3_kwargs(cfg, 1, 10)
    assert name == "DDPG" and kw["policy_kwargs"]["n_critics"] == 1 and "policy_delay" not in kw


def test_what_sb3_cannot_express_is_one_line():
    _sb3()
    with pytest.raises(RisjamError, match="one learning rate"):
        rt.sb3_kwargs(rt.reference_config("td3", {"critic_lr": "1e-4"}), 1, 10)
    with pytest.raises(RisjamError, match="reward_scale.*no Stable-Baselines3 counterpart"):
        rt.sb3_kwargs(rt.reference_config("td3", {"reward_scale": "0.1"}), 1, 10)


def test_actions_reach_the_env_as_sb3_scales_them():
    _sb3()
    from stable_baselines3.common.policies import BasePolicy

    env = rt.make_env("Pendulum-v1")
    low, high = env.action_space.low.astype(float), env.action_space.high.astype(float)
    policy = type("P", (), {"action_space": env.action_space})()
    a = np.array([[-1.0], [-0.25], [0.0], [0.7], [1.0]])
    np.testing.assert_allclose(rt.to_env_action(a, low, high), BasePolicy.unscale_action(policy, a), atol=1e-7)


def test_evaluation_is_deterministic_and_common_to_every_policy():
    """Evaluation episode j starts from reset(seed=EVAL_SEED + j) for every env: the same policy scores the same."""
    envs = [rt.make_env("Pendulum-v1") for _ in range(2)]
    zero = lambda obs: np.zeros((obs.shape[0], 1))  # noqa: E731
    r = rt.evaluate(zero, envs, episodes=2)
    assert r.shape == (2,) and r[0] == r[1] and np.all(r < 0)
    assert rt.evaluate(zero, envs[:1], episodes=2)[0] == r[0]


def _evals(impl: str, algo: str, values: dict[int, list[float]], task: str = "Pendulum-v1") -> pd.DataFrame:
    return pd.DataFrame([{"impl": impl, "algo": algo, "task": task, "seed": s, "step": 100 * i, "eval_return": v,
                          "episodes": 5} for s, vs in values.items() for i, v in enumerate(vs)])


def test_final_and_difference_tables_on_known_curves():
    ours = _evals("ours", "td3", {0: [-1500, -600, -200, -150, -160], 1: [-1400, -700, -300, -170, -180],
                                 2: [-1300, -500, -250, -140, -150]})
    sb3 = _evals("sb3", "td3", {0: [-1500, -900, -400, -300, -310], 1: [-1200, -800, -500, -320, -330],
                               2: [-1250, -850, -450, -290, -300]})
    evals = pd.concat([ours, sb3], ignore_index=True)
    seeds = per_seed(evals).set_index(["impl", "seed"])
    assert seeds.loc[("ours", 0), "final"] == pytest.approx((-200 - 150 - 160) / 3)  # the last 3 evaluations
    assert seeds.loc[("ours", 0), "curve"] == pytest.approx((-600 - 200 - 150 - 160) / 4)  # after step 0
    fin = final_table(evals).set_index(["impl", "metric"])
    v = seeds.xs("ours")["final"].to_numpy()
    from scipy import stats

    half = stats.t.ppf(0.975, 2) * v.std(ddof=1) / np.sqrt(3)
    assert fin.loc[("ours", "final"), "ci_lo"] == pytest.approx(v.mean() - half)
    dif = diff_table(evals).set_index("metric")
    assert dif.loc["final", "diff"] == pytest.approx(v.mean() - seeds.xs("sb3")["final"].mean())
    assert dif.loc["final", "verdict"] == "ours higher" and dif.loc["final", "ci_lo"] > 0
    twin = pd.concat([ours, ours.assign(impl="sb3")], ignore_index=True)
    same = diff_table(twin).set_index("metric")
    assert same.loc["final", "diff"] == 0 and same.loc["final", "verdict"] == "no difference detected"
    assert same.loc["final", "p_value"] == 1.0


def test_report_table_comes_from_the_committed_csvs(tmp_path):
    from risjam.stats.reference import reference_markdown
    from risjam.storage.schema import write_table

    assert reference_markdown(tmp_path) == ""  # not run: no section
    evals = pd.concat([_evals(i, a, {0: [-1000, -500, -200], 1: [-900, -400, -250]}) for i in ("ours", "sb3")
                       for a in ("td3", "ddpg")], ignore_index=True)
    write_table(final_table(evals), tmp_path / "reference" / "reference_final.csv", REFERENCE_FINAL)
    write_table(diff_table(evals), tmp_path / "reference" / "reference_diff.csv", REFERENCE_DIFF)
    md = reference_markdown(tmp_path)
    assert md.count("| Pendulum-v1 |") == 4 and "steps per seed: Pendulum-v1 200" in md
    assert "| -337.5 [" in md and "no difference detected" in md  # (-500 - 200) / 2, (-400 - 250) / 2


def test_figure_has_one_panel_per_task_and_algorithm():
    from risjam.figures.reference import fig_reference
    from risjam.figures.style import close

    evals = pd.concat([_evals(i, a, {0: [-1000, -500], 1: [-900, -400]}, t) for i in ("ours", "sb3")
                       for a in ("td3", "ddpg") for t in ("Pendulum-v1", "InvertedPendulum-v5")], ignore_index=True)
    fig = fig_reference(evals)
    assert len(fig.axes) == 4
    assert {ax.get_title() for ax in fig.axes} == {f"{a} on {t}" for a in ("TD3", "DDPG")
                                                   for t in ("Pendulum-v1", "InvertedPendulum-v5")}
    assert all(len(ax.get_lines()) == 2 for ax in fig.axes)
    close(fig)


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    """Both implementations, both algorithms, 2 seeds, 60 steps of Pendulum-v1 (a few seconds)."""
    _sb3()
    from risjam.orchestration.reference import reference_check

    out = tmp_path_factory.mktemp("reference")
    lines: list[str] = []
    paths = reference_check(["Pendulum-v1"], ["td3", "ddpg"], ["ours", "sb3"], [0, 1], out, echo=lines.append,
                            **TINY)
    return out, paths, lines


def test_tiny_run_writes_well_formed_tables(tiny_run):
    out, paths, lines = tiny_run
    evals = read_table(paths["reference_eval"], REFERENCE_EVAL)
    assert set(map(tuple, evals[["impl", "algo"]].drop_duplicates().to_numpy())) == {
        (i, a) for i in ("ours", "sb3") for a in ("td3", "ddpg")}
    assert sorted(evals["step"].unique()) == [0, 30, 60] and set(evals["seed"]) == {0, 1}
    assert np.isfinite(evals["eval_return"]).all() and (evals["eval_return"] < 0).all()
    fin = read_table(paths["reference_final"], REFERENCE_FINAL)
    assert len(fin) == 2 * 2 * 2 and (fin["seeds"] == 2).all() and (fin["steps"] == 60).all()
    assert (fin["ci_lo"] <= fin["mean"]).all() and (fin["mean"] <= fin["ci_hi"]).all()
    dif = read_table(paths["reference_diff"], REFERENCE_DIFF)
    assert len(dif) == 2 * 2
    assert paths["figure_png"].is_file() and paths["figure_pdf"].is_file()
    cfg = json.loads((out / "sb3-td3-Pendulum-v1" / "config.json").read_text())
    assert cfg["sb3"]["class"] == "TD3" and cfg["sb3"]["action_noise"]["NormalActionNoise"]["sigma"] == 0.1
    assert cfg["sb3"]["learning_starts"] == 20 and cfg["sb3"]["batch_size"] == 16
    assert {"torch", "gymnasium", "stable-baselines3", "risjam_version"} <= set(cfg["versions"])
    assert json.loads((out / "sb3-ddpg-Pendulum-v1" / "config.json").read_text())["sb3"]["class"] == "DDPG"
    timing = json.loads((out / "ours-td3-Pendulum-v1" / "timing.json").read_text())
    assert timing["seed_steps"] == 120 and timing["cpu_train_ms_per_seed_step"] > 0
    assert any("final return" in line for line in lines)


def test_ensemble_member_evaluates_like_its_own_run(tiny_run):
    """Step 0 is the initial policy: each member of our ensemble scores as seed s alone (its own generator)."""
    out, _, _ = tiny_run
    df, _ = rt.train_ours("Pendulum-v1", rt.reference_config("td3", TINY["hp"]), [1], steps=1, warmup=1,
                          eval_every=1, eval_episodes=1)
    both = read_table(out / "ours-td3-Pendulum-v1" / "eval.csv", REFERENCE_EVAL)
    mine = both[(both["seed"] == 1) & (both["step"] == 0)]["eval_return"].iloc[0]
    assert df[df["step"] == 0]["eval_return"].iloc[0] == pytest.approx(mine, rel=1e-6)


def test_resume_skips_a_finished_run(tiny_run, monkeypatch):
    out, paths, _ = tiny_run
    from risjam.orchestration.reference import reference_check

    before = {p: p.read_bytes() for p in out.rglob("*.csv")}
    boom = lambda *a, **k: pytest.fail("a complete run was trained again")  # noqa: E731
    monkeypatch.setattr(rt, "train_ours", boom)
    monkeypatch.setattr(rt, "train_sb3", boom)
    lines: list[str] = []
    reference_check(["Pendulum-v1"], ["td3", "ddpg"], ["ours", "sb3"], [0, 1], out, echo=lines.append, **TINY)
    assert sum("complete, skipped" in line for line in lines) == 4
    assert {p: p.read_bytes() for p in out.rglob("*.csv")} == before
    with pytest.raises(RisjamError, match="other settings.*steps"):
        reference_check(["Pendulum-v1"], ["td3"], ["ours"], [0, 1], out, **{**TINY, "steps": 90})


def test_other_settings_are_refused_before_any_work(tiny_run, tmp_path, monkeypatch):
    """ours-td3 is new here, sb3-td3 was run with 60 steps: asking for 90 trains nothing."""
    import shutil

    from risjam.orchestration.reference import reference_check

    out, _, _ = tiny_run
    shutil.copytree(out / "sb3-td3-Pendulum-v1", tmp_path / "sb3-td3-Pendulum-v1")
    monkeypatch.setattr(rt, "train_ours", lambda *a, **k: pytest.fail("trained before the refusal"))
    with pytest.raises(RisjamError, match="sb3-td3-Pendulum-v1 holds a run with other settings \\(steps\\)"):
        reference_check(["Pendulum-v1"], ["td3"], ["ours", "sb3"], [0, 1], tmp_path, **{**TINY, "steps": 90})
    assert not (tmp_path / "ours-td3-Pendulum-v1").exists()


def test_sb3_resumes_at_the_next_seed(tmp_path, monkeypatch):
    """An SB3 run interrupted after its first seed keeps that seed (parts/) and trains only the rest."""
    _sb3()
    settings = rt.settings_for("sb3", "td3", "Pendulum-v1", [0, 1], **{**TINY, "eval_every": 60})
    calls: list[int] = []
    real = rt.train_sb3

    def once(task, cfg, seed, *a):
        calls.append(seed)
        if seed == 1 and calls.count(1) == 1:
            raise KeyboardInterrupt
        return real(task, cfg, seed, *a)

    monkeypatch.setattr(rt, "train_sb3", once)
    with pytest.raises(KeyboardInterrupt):
        rt.run_reference(settings, tmp_path)
    assert not (tmp_path / settings.name / "DONE").exists()
    rt.run_reference(settings, tmp_path)
    assert calls == [0, 1, 1] and (tmp_path / settings.name / "DONE").is_file()


@pytest.mark.parametrize("args, message", [
    (["--task", "Pendulum-v9"], "unknown task 'Pendulum-v9' (did you mean 'Pendulum-v1'?)"),
    (["--algos", "td4"], "unknown algorithm 'td4' (did you mean 'td3'?)"),
    (["--impls", "sb2"], "unknown implementation 'sb2' (did you mean 'sb3'?)"),
    (["--hp", "actor_lrr=1e-3"], "unknown hyperparameter 'actor_lrr'"),
    (["--steps", "100", "--warmup", "100"], "warmup 100 leaves no update in 100 steps"),
])
def test_bad_input_is_one_line(tmp_path, args, message):
    res = runner.invoke(app, ["reference-check", "--out", str(tmp_path / "ref"), *args])
    assert res.exit_code == 2, res.output
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("risjam: error: ") and message in lines[0]
    assert not any((tmp_path / "ref").iterdir())  # nothing ran


def _recording_agent(monkeypatch) -> list:
    """Make train_ours keep its agent (to read its replay)."""
    from risjam.systems import td3

    made: list = []

    class Recorded(td3.TD3Ensemble):
        def __init__(self, *a, **k):
            super().__init__(*a, **k)
            made.append(self)

    monkeypatch.setattr(td3, "TD3Ensemble", Recorded)
    return made


def test_time_limits_bootstrap_and_keep_the_last_state(monkeypatch):
    """Pendulum only truncates (200 steps): every done flag is 0, and the transition at the time limit stores the
    episode's last state as s', not the next episode's first (SB3's terminal_observation)."""
    made = _recording_agent(monkeypatch)
    rt.train_ours("Pendulum-v1", rt.reference_config("ddpg", TINY["hp"]), [0, 1], steps=210, warmup=210,
                  eval_every=210, eval_episodes=1)
    rows, od, ad = made[0].replay.storage[:, :210], 3, 1
    assert made[0].replay.with_done and (rows[:, :, -1] == 0).all()
    nxt, obs = rows[:, :, od + ad + 1: 2 * od + ad + 1], rows[:, :, :od]
    torch.testing.assert_close(nxt[:, :199], obs[:, 1:200])  # within an episode s' is the next row's s
    assert (nxt[:, 199] != obs[:, 200]).any(dim=1).all()  # at the limit: the last state, then a reset


def test_inverted_pendulum_stores_terminations_as_done(monkeypatch):
    """The MuJoCo task (the reference extra): a fallen pole is terminal (done = 1, its s' the fallen state)."""
    pytest.importorskip("mujoco")
    made = _recording_agent(monkeypatch)
    cfg = rt.reference_config("td3", TINY["hp"])
    df, _ = rt.train_ours("InvertedPendulum-v5", cfg, [0, 1], steps=60, warmup=30, eval_every=30, eval_episodes=1)
    assert sorted(df["step"].unique()) == [0, 30, 60] and (df["eval_return"] >= 1).all()
    rows, od, ad = made[0].replay.storage[:, :60], 4, 1
    done = rows[:, :, -1]
    assert set(done.unique().tolist()) == {0.0, 1.0} and (done.sum(dim=1) >= 1).all()
    angle = rows[:, :, od + ad + 1 + 1]  # s'[1]: the pole's angle; the env terminates beyond |0.2| rad
    assert (angle[done == 1].abs() > 0.2).all() and (angle[done == 0].abs() <= 0.2).all()


def test_a_missing_simulator_names_the_extra(monkeypatch):
    import gymnasium as gym

    def no_mujoco(*a, **k):
        raise gym.error.DependencyNotInstalled("No module named 'mujoco'")

    monkeypatch.setattr(gym, "make", no_mujoco)
    with pytest.raises(RisjamError, match=r"cannot make task InvertedPendulum-v5 \(needs mujoco: pip install -e "
                                          r"\"\.\[reference\]\"\): No module named 'mujoco'"):
        rt.make_env("InvertedPendulum-v5")
