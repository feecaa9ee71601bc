"""Training runner: determinism, golden CSV, run-dir rules, save/load, resume equivalence, NaN guard, baselines and a
fast learning check."""

from __future__ import annotations

import json
import re
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest
import torch

import risjam.systems.training as tr
from risjam.errors import RisjamError
from risjam.profiles import get_profile
from risjam.scenario import load_scenario
from risjam.storage.schema import TRAIN, read_table

SC = load_scenario({"n_x": 2, "n_y": 2}).replace(horizon_s=2.0)  # N = 4, 20 slots per episode
HP = {"batch_size": "16"}


def _prof(**kw):
    base = dict(episodes=4, seeds=(0, 1), checkpoint_every=2, warmup_steps=25)
    base.update(kw)
    return get_profile("smoke").replace(**base)


def _train(out: Path, algo: str = "td3", **kw):
    prof = kw.pop("profile", _prof())
    return tr.train(algo, SC, prof, out, hp_overrides=kw.pop("hp", HP), progress=False, **kw)


def test_run_dir_contents_and_schema(tmp_path):
    run = _train(tmp_path)
    assert run == tmp_path / "td3-N4"
    for name in ("config.json", "train.csv", "policy.pt", "DONE", "checkpoints/latest.pt"):
        assert (run / name).is_file(), name
    df = read_table(run / "train.csv", TRAIN)
    assert len(df) == 8 and set(df.seed) == {0, 1} and list(df.episode[df.seed == 0]) == [1, 2, 3, 4]
    assert (df.steps == 20).all() and (df.algo == "td3").all() and (df.n_elements == 4).all()
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["algo"] == "td3" and cfg["hyperparameters"]["batch_size"] == 16 and cfg["profile"]["episodes"] == 4
    assert cfg["scenario"]["horizon_s"] == 2.0 and cfg["risjam_version"]


def test_determinism_byte_identical(tmp_path):
    a = _train(tmp_path / "a")
    b = _train(tmp_path / "b")
    assert (a / "train.csv").read_bytes() == (b / "train.csv").read_bytes()


#: The golden was recorded on another CPU; float32 torch kernels and float64 numpy loops round differently per
#: instruction set and the drift grows through training. Measured on an AVX2 machine: 9.5e-9 relative (native
#: kernels), 1.7e-8 (ATEN_CPU_CAPABILITY=default, NUMBA_CPU_NAME=generic). Planted bugs move it by more: TD3's
#: target-noise clamp removed 2.7e-6, two links' random streams swapped 1e-1. (The clamp has its own direct test.)
GOLDEN_RTOL = 3e-7


@pytest.mark.numeric
def test_golden_smoke_csv(tmp_path):
    """Fresh golden run == tests/golden/train_smoke.csv to cross-platform rounding (GOLDEN_RTOL); integer columns
    exactly.

    Regenerate (only on purpose, after an intended change of the numbers):
        python -m risjam.systems.training --regenerate-golden
    """
    golden = pd.read_csv(tr.GOLDEN)
    fresh = pd.read_csv(tr.golden_run(tmp_path) / "train.csv")[list(golden.columns)]  # the golden file's columns
    pd.testing.assert_frame_equal(fresh, golden, check_exact=False, rtol=GOLDEN_RTOL, atol=0)
    ints = [c for c in golden.columns if pd.api.types.is_integer_dtype(golden[c])]
    pd.testing.assert_frame_equal(fresh[ints], golden[ints])  # seed, episode, steps, N: exact


def test_existing_run_dir_rules(tmp_path):
    run = _train(tmp_path)
    with pytest.raises(RisjamError, match="not empty"):
        _train(tmp_path)
    before = (run / "train.csv").read_bytes()
    assert _train(tmp_path, resume=True) == run  # complete run + resume: nothing to do
    assert (run / "train.csv").read_bytes() == before


def test_unknown_hyperparameter_and_algo(tmp_path):
    with pytest.raises(RisjamError, match="learning_rate"):
        _train(tmp_path, hp={"learning_rate": "1"})
    with pytest.raises(RisjamError, match="sac"):
        _train(tmp_path, algo="sac")


def test_policy_round_trip(tmp_path):
    run = _train(tmp_path)
    pol = tr.load_policy(run)
    assert pol.seeds == (0, 1) and (pol.obs_dim, pol.act_dim) == (7, 7) and pol.hyperparameters["batch_size"] == 16
    ck = torch.load(run / tr.CHECKPOINT, weights_only=False)
    agent = tr.TD3Ensemble(7, 7, tr.config_for("td3", HP), (0, 1))
    agent.load_state_dict(ck["agent"])
    obs = np.random.default_rng(0).normal(size=(2, 5, 7)).astype(np.float32)
    expect = agent.act(torch.from_numpy(obs)).numpy()
    np.testing.assert_array_equal(pol.act(obs), expect)
    assert np.abs(expect).max() <= 1.0
    # the checkpoint restores the whole agent state
    again = tr.TD3Ensemble(7, 7, tr.config_for("td3", HP), (0, 1))
    again.load_state_dict(agent.state_dict())
    assert torch.equal(again.critic_target.flat, agent.critic_target.flat)
    assert torch.equal(again.replay.storage, agent.replay.storage) and again.n_updates == agent.n_updates
    with pytest.raises(RisjamError, match="policy"):
        tr.load_policy(tmp_path / "nowhere")


@pytest.mark.parametrize("algo", ["td3", "ddpg"])
def test_resume_equals_uninterrupted(tmp_path, monkeypatch, algo):
    full = _train(tmp_path / "full", algo=algo, profile=_prof(episodes=5))

    def stop(episode):
        if episode == 3:
            raise KeyboardInterrupt

    monkeypatch.setattr(tr, "_after_episode", stop)
    with pytest.raises(KeyboardInterrupt):
        _train(tmp_path / "cut", algo=algo, profile=_prof(episodes=5))
    cut = tmp_path / "cut" / f"{algo}-N4"
    assert not (cut / "DONE").exists() and len(read_table(cut / "train.csv", TRAIN)) == 4  # checkpoint after ep. 2
    monkeypatch.setattr(tr, "_after_episode", lambda e: None)
    _train(tmp_path / "cut", algo=algo, profile=_prof(episodes=5), resume=True)
    assert (cut / "train.csv").read_bytes() == (full / "train.csv").read_bytes()
    a, b = torch.load(full / "policy.pt", weights_only=False), torch.load(cut / "policy.pt", weights_only=False)
    assert torch.equal(a["actor"], b["actor"])


def test_resume_with_other_settings_refused(tmp_path, monkeypatch):
    monkeypatch.setattr(tr, "_after_episode", lambda e: (_ for _ in ()).throw(KeyboardInterrupt) if e == 2 else None)
    with pytest.raises(KeyboardInterrupt):
        _train(tmp_path)
    monkeypatch.setattr(tr, "_after_episode", lambda e: None)
    with pytest.raises(RisjamError, match="another"):
        _train(tmp_path, hp={"batch_size": "8"}, resume=True)


def _cut(out: Path, monkeypatch, after: int) -> Path:
    """A td3 run interrupted after episode ``after`` (checkpoints every 2 episodes); returns its run dir."""

    def stop(episode):
        if episode == after:
            raise KeyboardInterrupt

    monkeypatch.setattr(tr, "_after_episode", stop)
    with pytest.raises(KeyboardInterrupt):
        _train(out)
    monkeypatch.setattr(tr, "_after_episode", lambda e: None)
    return out / "td3-N4"


def _snapshot(run: Path) -> dict:
    return {str(p.relative_to(run)): p.read_bytes() for p in sorted(run.rglob("*")) if p.is_file()}


@pytest.mark.parametrize("damage", ["missing", "missing with config", "garbage", "truncated", "not a checkpoint"])
def test_resume_refused_without_readable_checkpoint(tmp_path, monkeypatch, damage):
    """Rows but no readable checkpoint: resume raises one line and leaves every byte of the run dir as it was."""
    run = _cut(tmp_path, monkeypatch, after=3)  # train.csv and checkpoint hold episodes 1-2
    ck = run / tr.CHECKPOINT
    if damage.startswith("missing"):
        ck.unlink()
        if damage == "missing":
            (run / "config.json").unlink()
    elif damage == "garbage":
        ck.write_bytes(b"garbage\n\x00")
    elif damage == "truncated":
        ck.write_bytes(ck.read_bytes()[:1000])
    else:
        torch.save([1, 2], ck)
    before = _snapshot(run)
    assert "train.csv" in before
    with pytest.raises(RisjamError, match="no checkpoint" if damage.startswith("missing") else "corrupt checkpoint") \
            as err:
        _train(tmp_path, resume=True)
    assert "\n" not in str(err.value)
    assert _snapshot(run) == before


def test_resume_before_first_checkpoint_starts_from_scratch(tmp_path, monkeypatch):
    """Only config.json written (cut before the first checkpoint): resume = the uninterrupted run."""
    full = _train(tmp_path / "full")
    run = _cut(tmp_path / "cut", monkeypatch, after=1)
    assert [p.name for p in run.iterdir()] == ["config.json"]
    _train(tmp_path / "cut", resume=True)
    assert (run / "train.csv").read_bytes() == (full / "train.csv").read_bytes()


def test_corrupt_run_config_refuses_resume(tmp_path, monkeypatch):
    run = _cut(tmp_path, monkeypatch, after=3)
    (run / "config.json").write_text("{not json")
    before = _snapshot(run)
    with pytest.raises(RisjamError, match="corrupt run config"):
        _train(tmp_path, resume=True)
    assert _snapshot(run) == before


def test_unwritable_out_dir(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    for out in (blocker, blocker / "sub"):
        with pytest.raises(RisjamError, match=f"cannot write to {re.escape(str(out))}: Not a directory"):
            _train(out)
    assert blocker.read_text() == "x"


class _NaNSim:
    """Wraps the real BatchSim; its observations turn NaN from episode ``bad_episode`` on (seed index 1)."""

    def __init__(self, inner, bad_episode):
        self.inner, self.bad, self.obs_dim, self.action_dim = inner, bad_episode, inner.obs_dim, inner.action_dim

    def reset(self, keys):
        self.episode = keys[0][1]
        return self.inner.reset(keys)

    def step(self, action):
        res = self.inner.step(action)
        if self.episode >= self.bad:
            res.obs = res.obs.copy()
            res.obs[1] = np.nan
        return res


def test_nan_guard_names_episode_and_keeps_checkpoint(tmp_path, monkeypatch):
    real = tr.make_sim
    monkeypatch.setattr(tr, "make_sim", lambda algo, sc, **kw: _NaNSim(real(algo, sc, **kw), 3))
    with pytest.raises(RisjamError, match=r"episode 3 \(seed 1\)"):
        _train(tmp_path, profile=_prof(warmup_steps=0))
    run = tmp_path / "td3-N4"
    assert not (run / "DONE").exists()
    assert torch.load(run / tr.CHECKPOINT, weights_only=False)["episode"] == 2
    assert len(read_table(run / "train.csv", TRAIN)) == 4


def test_baseline1_has_no_ris(tmp_path):
    run = _train(tmp_path, algo="baseline1", profile=_prof(episodes=2))
    assert run.name == "baseline1-N0"
    assert tr.load_policy(run).act_dim == 3
    df = read_table(run / "train.csv", TRAIN)
    assert (df.n_elements == 0).all() and (df.algo == "baseline1").all()


def test_baseline2_uses_the_phase_solver(tmp_path, monkeypatch):
    calls = []

    def optimal_phases(channels, p_bs_w, p_jam_w, noise_w, solver="batched", theta0=None, evm=0.0):
        calls.append((solver, theta0.shape))
        return np.angle(channels["h_ru"])  # any deterministic phase rule will do for the stub

    from risjam.systems import dinkelbach

    monkeypatch.setattr(dinkelbach, "optimal_phases", optimal_phases)  # dinkelbach_solver calls it per slot
    run = _train(tmp_path, algo="baseline2", profile=_prof(episodes=2))
    assert run.name == "baseline2-N4" and tr.load_policy(run).act_dim == 3
    assert calls and calls[0] == ("batched", (2, 4))


# --- a real (fast) learning check ------------------------------------------------------------------------------------


class _ToySim:
    """A BatchSim-shaped toy: random 2-d states, reward -||a - a*(s)||^2 with a*(s) = (0.8 s0, -0.6 s1, 0.5).

    The zero action earns -E||a*||^2 per step; a policy that learns a* earns ~0.
    """

    obs_dim, action_dim, n_steps = 2, 3, 50

    def reset(self, keys):
        self.rngs = [np.random.default_rng(k) for k in keys]
        self.t = 0
        self.s = np.stack([g.uniform(-1, 1, 2) for g in self.rngs]).astype(np.float32)
        return self.s

    def step(self, action):
        target = np.stack([0.8 * self.s[:, 0], -0.6 * self.s[:, 1], np.full(len(self.s), 0.5)], 1)
        r = -((np.asarray(action) - target) ** 2).sum(1)
        self.t += 1
        self.s = np.stack([g.uniform(-1, 1, 2) for g in self.rngs]).astype(np.float32)
        return SimpleNamespace(obs=self.s, reward=r, rate=np.zeros(len(r)), distance=np.zeros(len(r)),
                               done=self.t >= self.n_steps)


def test_td3_learns_toy_task():
    torch.set_num_threads(1)
    sim = _ToySim()
    cfg = tr.config_for("td3", {"actor_lr": "1e-3", "gamma": "0.5"})
    agent = tr.TD3Ensemble(2, 3, cfg, (0,))
    st = tr.LoopState()
    with torch.no_grad():
        for e in range(1, 61):  # 3000 steps
            tr.run_episode(agent, sim, e, sim.n_steps, 500, st)
        obs = torch.from_numpy(np.random.default_rng(9).uniform(-1, 1, (1, 500, 2)).astype(np.float32))
        a = agent.act(obs)[0].numpy()
    s = obs[0].numpy()
    target = np.stack([0.8 * s[:, 0], -0.6 * s[:, 1], np.full(500, 0.5)], 1)
    learned = -((a - target) ** 2).sum(1).mean()
    zero = -(target**2).sum(1).mean()
    assert learned > 0.2 * zero  # recovers > 80 % of the gap between the zero action and the optimum (0)


def test_progress_bar_runs(tmp_path, capsys):
    tr.train("ddpg", SC, _prof(episodes=1, seeds=(0,)), tmp_path, hp_overrides=HP, progress=True)
    assert (tmp_path / "ddpg-N4" / "DONE").exists()


def test_interrupt_inside_the_loop_names_the_last_checkpoint(tmp_path, monkeypatch):
    """A KeyboardInterrupt after episode 3 (checkpoints every 2): TrainingInterrupted says episode 3, checkpoint 2."""
    monkeypatch.setattr(tr, "_after_episode", lambda e: (_ for _ in ()).throw(KeyboardInterrupt) if e == 3 else None)
    with pytest.raises(tr.TrainingInterrupted) as err:
        _train(tmp_path)
    exc = err.value
    assert (exc.episode, exc.checkpoint, exc.total, exc.exit_code) == (3, 2, 4, 130)
    assert torch.load(tmp_path / "td3-N4" / tr.CHECKPOINT, weights_only=False)["episode"] == 2


def test_stop_request_checkpoints_the_episode_and_resume_stays_exact(tmp_path, monkeypatch):
    """A stop request during episode 3 ends the run after it with a checkpoint at 3 (not a checkpoint multiple), and
    resuming from that checkpoint reproduces the uninterrupted run byte for byte."""
    import signal

    full = _train(tmp_path / "full", profile=_prof(episodes=5))
    stop = tr.StopRequest()
    monkeypatch.setattr(tr, "_after_episode", lambda e: setattr(stop, "signum", signal.SIGTERM) if e == 3 else None)
    with pytest.raises(tr.TrainingInterrupted) as err:
        _train(tmp_path / "cut", profile=_prof(episodes=5), stop=stop)
    assert (err.value.episode, err.value.checkpoint, err.value.exit_code) == (3, 3, 143)
    cut = tmp_path / "cut" / "td3-N4"
    assert torch.load(cut / tr.CHECKPOINT, weights_only=False)["episode"] == 3
    assert len(read_table(cut / "train.csv", TRAIN)) == 6 and not (cut / "DONE").exists()
    monkeypatch.setattr(tr, "_after_episode", lambda e: None)
    _train(tmp_path / "cut", profile=_prof(episodes=5), resume=True)
    assert (cut / "train.csv").read_bytes() == (full / "train.csv").read_bytes()
    a, b = torch.load(full / "policy.pt", weights_only=False), torch.load(cut / "policy.pt", weights_only=False)
    assert torch.equal(a["actor"], b["actor"])


def test_stop_request_in_the_last_episode_completes_the_run(tmp_path, monkeypatch):
    stop = tr.StopRequest()
    monkeypatch.setattr(tr, "_after_episode", lambda e: setattr(stop, "signum", 2) if e == 4 else None)
    run = _train(tmp_path, stop=stop)
    assert (run / "DONE").exists()


def test_stop_on_signals_first_asks_second_interrupts_then_restores():
    import os
    import signal

    before = signal.getsignal(signal.SIGTERM)
    with tr.stop_on_signals(stream=open(os.devnull, "w")) as stop:
        os.kill(os.getpid(), signal.SIGTERM)
        assert stop.signum == signal.SIGTERM
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGINT)
    assert signal.getsignal(signal.SIGTERM) is before


def test_stop_on_signals_leaves_an_ignored_signal_ignored():
    import os
    import signal

    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        with tr.stop_on_signals() as stop:
            os.kill(os.getpid(), signal.SIGINT)
            assert stop.signum is None
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, old)


@pytest.mark.parametrize("total, every", [(1, 1), (3, 1), (50, 1), (51, 2), (100, 2), (101, 5), (150, 5), (250, 5),
                                          (251, 10), (3000, 100), (100000, 2000)])
def test_progress_every(total, every):
    assert tr.progress_every(total) == every


def test_progress_lines_report_the_episodes_means(tmp_path):
    """Plain-text lines (for logs): first episode, every k-th and the last, each with the means over seeds and the
    episodes since the previous line, as train.csv has them."""
    import io

    buf = io.StringIO()
    prof = _prof(episodes=4)
    with tr._Progress("lines", "td3-N4", 0, 4, 2, stream=buf) as bar:
        bar.every = 2
        run = _train(tmp_path, profile=prof)
        df = read_table(run / "train.csv", TRAIN)
        for e in range(1, 5):
            rows = df[df.episode == e].to_dict("records")
            bar.update(e, rows, 100.0)
    lines = buf.getvalue().splitlines()
    assert lines[0].startswith("td3-N4: starting of 4 x 2 seeds")
    got = [re.match(r"td3-N4 episode (\d)/4  reward (\S+)  rate (\S+)  distance (\S+) m  elapsed \S+  ETA \S+$", ln)
           for ln in lines[1:]]
    assert all(got), lines
    assert [int(m.group(1)) for m in got] == [1, 2, 4]
    for m, window in zip(got, ([1], [2], [3, 4])):
        w = df[df.episode.isin(window)]
        assert m.group(2) == f"{w.episode_reward.mean():.1f}" and m.group(3) == f"{w.mean_rate.mean():.3f}"
        assert m.group(4) == f"{w.final_distance.mean():.1f}"


def test_progress_lines_mode_of_train(tmp_path, capsys):
    tr.train("td3", SC, _prof(episodes=2, seeds=(0,)), tmp_path, hp_overrides=HP, progress="lines")
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("td3-N4: starting of 2 x 1 seed;") and out[1].startswith("td3-N4 episode 1/2  reward")
    assert out[2].startswith("td3-N4 episode 2/2") and len(out) == 3


def test_training_restores_the_callers_denormal_mode(tmp_path):
    """Training flushes denormals (a speed measure) but leaves the process's floating-point mode as it found it."""
    import torch

    from risjam.systems.training import flushed_denormals

    def flushing() -> bool:
        return torch.tensor([1e-40], dtype=torch.float32).mul_(1.0).item() == 0.0

    assert not flushing()
    with flushed_denormals():
        assert flushing()
        with flushed_denormals():
            assert flushing()
        assert flushing()  # the nested block restores the outer (flushing) mode
    assert not flushing()
    tr.train("td3", load_scenario(n_x=2, n_y=2, horizon_s=1.0), get_profile("smoke").replace(episodes=1, warmup_steps=5),
          tmp_path, progress=False)
    assert not flushing()
