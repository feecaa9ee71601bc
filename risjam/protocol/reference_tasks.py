"""Reference check of risjam's TD3 / DDPG (issue #30 item 3): our update code and Stable-Baselines3's on standard
Gymnasium tasks, with the same hyperparameters, step budget and evaluation.

*Ours* is :class:`~risjam.systems.td3.TD3Ensemble`, the paper learner's agent and update (no re-implementation): the S
seeds are one stacked ensemble, each with a Gymnasium env of its own, stepped in lockstep (an env whose episode ends
is reset on its own, so the members' episodes need not align).  *SB3* is ``stable_baselines3.TD3`` / ``DDPG`` built by
:func:`sb3_kwargs`, an explicit field-by-field map of our :class:`~risjam.systems.td3.TD3Config`, one seed at a time.

The loop around our agent follows SB3's off-policy loop, so that the update code is the one thing that differs:

* actions live in [-1, 1] (our tanh, SB3's ``scale_action``) and reach the env as ``low + (a + 1) (high - low) / 2``
  (SB3's ``unscale_action``); the replay stores the [-1, 1] action;
* the first ``warmup`` steps act uniformly at random and make no update (SB3's ``learning_starts``), then one update
  per env step (``train_freq`` 1, ``gradient_steps`` 1); SB3 adds the exploration noise to the warm-up's random
  actions too (then clips), and so does this loop (the paper's loop, ``risjam.systems.training``, does not);
* exploration noise N(0, sigma^2) on every action coordinate, sigma = ``TD3Config.exploration_std`` (the config holds
  a *variance*: sigma = sqrt(exploration_noise_var) for the real noise model), added to the tanh output, then
  clipped to [-1, 1];
* a *terminated* transition stores done = 1 (no bootstrap from it), a *truncated* one (the time limit) done = 0, and
  its next state is the last observation of the episode, not the reset one (SB3's ``terminal_observation`` and
  ``handle_timeout_termination``).

Evaluation: after env step k (k = 0, ``eval_every``, 2 ``eval_every``, ..., and the last step), before the update
of step k (where SB3's callback runs), the undiscounted return of ``eval_episodes`` deterministic episodes on an
evaluation env of its own; episode j starts from ``reset(seed=EVAL_SEED + j)`` at every evaluation, for every seed
and both implementations (common random numbers).  Tidy rows: schema ``REFERENCE_EVAL``.

A run directory per (impl, algo, task), ``<out>/<impl>-<algo>-<task>/``: ``config.json`` (the settings, the
hyperparameters, the SB3 arguments, the package versions), ``eval.csv``, ``timing.json`` and ``DONE`` (last); SB3's
seeds run one after another, each kept in ``parts/`` when done, so an interrupted run resumes at the next seed.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Mapping, Sequence

import numpy as np
import pandas as pd

from risjam.errors import RisjamError, did_you_mean
from risjam.storage.atomic import atomic_write_text
from risjam.storage.rundir import DONE, is_complete, mark_complete, provenance
from risjam.storage.schema import REFERENCE_EVAL, has_table, read_table, write_table
from risjam.systems.td3 import TD3Config, config_for

if TYPE_CHECKING:  # pragma: no cover
    import gymnasium
    from stable_baselines3.td3 import TD3

IMPLS = ("ours", "sb3")
ALGOS = ("td3", "ddpg")
#: evaluation episode j of every evaluation starts from reset(seed=EVAL_SEED + j)
EVAL_SEED = 1_000_000
#: random numbers of our agent are drawn this many env steps at a time (per member, from the member's generator)
NOISE_CHUNK = 1000


@dataclass(frozen=True)
class Task:
    """A Gymnasium task of the check with its default budget and evaluation schedule."""

    name: str
    steps: int  # default step budget per seed
    eval_every: int  # env steps between evaluations
    eval_episodes: int  # deterministic episodes per evaluation
    requires: str | None  # the pip package the env needs beyond gymnasium (the ``reference`` extra), or None
    why: str


TASKS: dict[str, Task] = {t.name: t for t in (
    Task("Pendulum-v1", 20_000, 1000, 5, None,
         "the classic continuous-control check: 200-step episodes, no termination; rl-baselines3-zoo trains TD3 on "
         "it for 20k steps"),
    Task("InvertedPendulum-v5", 30_000, 2000, 3, "mujoco",
         "MuJoCo: up to 1000 steps, terminated when the pole falls, so done flags matter; another observation scale "
         "and action range (+-3); our TD3 seed 0 balances from 18k steps on; starts vary by +-0.01 only, so 3 "
         "evaluation episodes suffice (a balancing policy's evaluation is 1000 steps per episode)"),
)}

#: the hyperparameters of the check (TD3Config fields), the same for both implementations and both tasks: the paper's
#: networks (actor 64-128-64, critic 64-128), batch 128, tau 5e-3, gamma 0.99, and for Pendulum-sized tasks Fujimoto
#: et al.'s TD3 noise (exploration sigma 0.1, target sigma 0.2 clipped at 0.5: variances 0.01, 0.04) and one
#: learning rate 1e-3 for actor and critic (SB3 has one learning rate for both)
REFERENCE_HP: dict[str, Any] = {"actor_lr": 1e-3, "critic_lr": 1e-3, "exploration_noise_var": 0.01,
                                "batch_size": 128, "buffer_size": 100_000, "gamma": 0.99, "tau": 5e-3}
#: TD3 only (DDPG keeps DDPGConfig's no target noise)
REFERENCE_TD3_HP: dict[str, Any] = {"target_noise_var": 0.04, "target_noise_clip": 0.5}
#: uniform-random steps before the first update (SB3's learning_starts)
WARMUP_STEPS = 1000


def task_of(name: str) -> Task:
    """The :class:`Task` called ``name``; an unknown name is a RisjamError naming the closest known one."""
    if name not in TASKS:
        raise RisjamError(f"unknown task {name!r}{did_you_mean(name, TASKS)}; known: {', '.join(TASKS)}")
    return TASKS[name]


def reference_config(algo: str, overrides: Mapping[str, Any] | None = None) -> TD3Config:
    """The check's hyperparameters for ``algo`` (td3 | ddpg): :data:`REFERENCE_HP` (+ :data:`REFERENCE_TD3_HP` for
    TD3) over the config's defaults, then ``overrides`` (``--hp``)."""
    if algo not in ALGOS:
        raise RisjamError(f"unknown algorithm {algo!r}{did_you_mean(algo, ALGOS)}; choose {' or '.join(ALGOS)}")
    base = {**REFERENCE_HP, **(REFERENCE_TD3_HP if algo == "td3" else {})}
    return config_for(algo, {**base, **dict(overrides or {})})


def make_env(task: str) -> "gymnasium.Env":
    """``gymnasium.make(task)`` for a task of :data:`TASKS`; a missing simulator is a RisjamError naming the extra."""
    import gymnasium as gym

    spec = task_of(task)
    try:
        env = gym.make(spec.name)
    except (gym.error.Error, ImportError) as exc:
        need = f" (needs {spec.requires}: pip install -e \".[reference]\")" if spec.requires else ""
        raise RisjamError(f"cannot make task {task}{need}: {str(exc).splitlines()[0]}") from None
    if not isinstance(env.action_space, gym.spaces.Box) or len(env.action_space.shape) != 1:
        raise RisjamError(f"task {task}: needs a 1-D Box action space, has {env.action_space}")
    return env


def to_env_action(a: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """[-1, 1] -> [low, high]: ``low + (a + 1) (high - low) / 2``, Stable-Baselines3's ``unscale_action``."""
    return low + 0.5 * (np.asarray(a, dtype=np.float64) + 1.0) * (high - low)


def _bounds(env: "gymnasium.Env") -> tuple[np.ndarray, np.ndarray]:
    return env.action_space.low.astype(np.float64), env.action_space.high.astype(np.float64)


def available(impl: str) -> str | None:
    """None if ``impl`` can run here, else why not (SB3 is an optional dependency)."""
    if impl == "sb3":
        try:
            import stable_baselines3  # noqa: F401
        except ImportError:
            return "stable-baselines3 is not installed (pip install -e \".[reference]\")"
    return None


# ---------------------------------------------------------------------------------------------------------- evaluation
def evaluate(act: Callable[[np.ndarray], np.ndarray], envs: Sequence["gymnasium.Env"],
             episodes: int) -> np.ndarray:
    """Mean undiscounted return of ``episodes`` deterministic episodes for each of ``envs`` (one per policy).

    ``act`` maps the observations (P, obs_dim) of the P envs to env-space actions (P, act_dim); the envs step in
    lockstep, each through its own episodes, episode j from ``reset(seed=EVAL_SEED + j)``.  Returns (P,).
    """
    P = len(envs)
    returns = np.zeros((P, episodes))
    episode = np.zeros(P, dtype=int)
    obs = np.stack([np.asarray(env.reset(seed=EVAL_SEED)[0], dtype=np.float64) for env in envs])
    active = np.ones(P, dtype=bool)
    while active.any():
        actions = act(obs)
        for i in np.flatnonzero(active):
            o, r, terminated, truncated, _ = envs[i].step(actions[i])
            returns[i, episode[i]] += float(r)
            if terminated or truncated:
                episode[i] += 1
                if episode[i] == episodes:
                    active[i] = False
                    continue
                o, _ = envs[i].reset(seed=EVAL_SEED + int(episode[i]))
            obs[i] = o
    return returns.mean(axis=1)


def _is_eval_step(step: int, steps: int, every: int) -> bool:
    return step % every == 0 or step == steps


# ------------------------------------------------------------------------------------------------------------- ours
def train_ours(task: str, cfg: TD3Config, seeds: Sequence[int], steps: int, warmup: int, eval_every: int,
               eval_episodes: int) -> tuple[pd.DataFrame, dict[str, float]]:
    """Train our agent on ``task``, the ``seeds`` as one ensemble; returns the evaluations (columns seed, step,
    eval_return) and the CPU seconds spent training and evaluating."""
    import torch

    from risjam.systems.td3 import TD3Ensemble
    from risjam.systems.training import flushed_denormals

    torch.set_num_threads(1)
    seeds = [int(s) for s in seeds]
    S = len(seeds)
    envs, eval_envs = [make_env(task) for _ in seeds], [make_env(task) for _ in seeds]
    low, high = _bounds(envs[0])
    od, ad = envs[0].observation_space.shape[0], envs[0].action_space.shape[0]
    agent = TD3Ensemble(od, ad, cfg, seeds, terminal=True)

    def act(obs: np.ndarray) -> np.ndarray:
        a = agent.act(torch.from_numpy(obs.astype(np.float32)).unsqueeze(1))[:, 0]
        return to_env_action(a.numpy(), low, high)

    rows: list[tuple[int, int, float]] = []
    cpu_eval = 0.0

    def record(step: int) -> None:
        nonlocal cpu_eval
        c0 = time.process_time()
        rows.extend((s, step, float(r)) for s, r in zip(seeds, evaluate(act, eval_envs, eval_episodes)))
        cpu_eval += time.process_time() - c0

    c_start = time.process_time()
    with torch.no_grad(), flushed_denormals():
        obs = np.stack([np.asarray(env.reset(seed=s)[0], dtype=np.float32) for env, s in zip(envs, seeds)])
        record(0)
        noise: dict[str, torch.Tensor] = {}
        reward, done = np.zeros(S, dtype=np.float32), np.zeros(S, dtype=np.float32)
        stored, following = np.empty_like(obs), np.empty_like(obs)
        for t in range(steps):
            k = t % NOISE_CHUNK
            if k == 0:
                noise = agent.draw_episode_noise(NOISE_CHUNK)
            o_t = torch.from_numpy(obs)
            a = noise["uniform_action"][k].clone() if t < warmup else agent.act(o_t.unsqueeze(1))[:, 0]
            a = a.add_(noise["explore"][k]).clamp_(-1.0, 1.0)  # SB3: noise on the warm-up's random actions too
            env_a = to_env_action(a.numpy(), low, high)
            for i, env in enumerate(envs):
                o2, r, terminated, truncated, _ = env.step(env_a[i])
                stored[i], reward[i], done[i] = o2, r, float(terminated)
                if terminated or truncated:
                    o2, _ = env.reset()
                following[i] = o2
            agent.replay.add(o_t, a, torch.from_numpy(reward), torch.from_numpy(stored), done=torch.from_numpy(done))
            step = t + 1
            if _is_eval_step(step, steps, eval_every):
                record(step)
            if step > warmup:
                agent.update(noise["sample"][k], noise["target"][k] if "target" in noise else None)
            obs = following.copy()
    total = time.process_time() - c_start
    for env in (*envs, *eval_envs):
        env.close()
    df = pd.DataFrame(rows, columns=["seed", "step", "eval_return"])
    return df, {"cpu_train_s": total - cpu_eval, "cpu_eval_s": cpu_eval}


# -------------------------------------------------------------------------------------------------------------- SB3
def sb3_kwargs(cfg: TD3Config, action_dim: int, warmup: int) -> tuple[str, dict[str, Any]]:
    """Our config as Stable-Baselines3 arguments: ``("TD3" | "DDPG", kwargs)``, field by field.

    DDPG (one critic, policy delay 1, no target noise) is SB3's ``DDPG``, which is its TD3 with exactly those three;
    any other config is its ``TD3``.  Exploration noise: ``NormalActionNoise`` with sigma = ``cfg.exploration_std``
    (the config holds a variance); target noise sigma = ``cfg.target_std``.  What SB3 cannot express is a
    RisjamError: two learning rates (SB3 sets one schedule on both optimisers at every train call) and the RIS
    learner's options (reward scale, pre-activation penalty, shaping, clock, terminal penalty).
    """
    import torch
    from stable_baselines3.common.noise import NormalActionNoise

    if cfg.actor_lr != cfg.critic_lr:
        raise RisjamError(f"SB3 has one learning rate for actor and critic; got actor_lr {cfg.actor_lr:g}, critic_lr "
                          f"{cfg.critic_lr:g} (set both with --hp)")
    extras = {k: getattr(cfg, k) for k in ("reward_scale", "pre_activation_weight", "shaping", "clock", "terminal",
                                           "terminal_penalty")}
    defaults = {"reward_scale": 1.0, "pre_activation_weight": 0.0, "shaping": "paper", "clock": False,
                "terminal": False, "terminal_penalty": 0.0}
    changed = sorted(k for k in extras if extras[k] != defaults[k])
    if changed:
        raise RisjamError(f"hyperparameters {', '.join(changed)} have no Stable-Baselines3 counterpart")
    ddpg = cfg.n_critics == 1 and cfg.policy_delay == 1 and cfg.target_std == 0.0
    kw: dict[str, Any] = {
        "learning_rate": cfg.actor_lr,
        "buffer_size": cfg.buffer_size,
        "learning_starts": int(warmup),
        "batch_size": cfg.batch_size,
        "tau": cfg.tau,
        "gamma": cfg.gamma,
        "train_freq": (1, "step"),
        "gradient_steps": 1,
        "action_noise": NormalActionNoise(np.zeros(action_dim), np.full(action_dim, cfg.exploration_std)),
        "policy_kwargs": {
            "net_arch": {"pi": list(cfg.actor_hidden), "qf": list(cfg.critic_hidden)},
            "activation_fn": torch.nn.ReLU,
            "n_critics": cfg.n_critics,
            "optimizer_class": torch.optim.Adam,
            "optimizer_kwargs": {"betas": (cfg.adam_beta1, cfg.adam_beta2), "eps": cfg.adam_eps},
        },
    }
    if not ddpg:
        kw.update(policy_delay=cfg.policy_delay, target_policy_noise=cfg.target_std,
                  target_noise_clip=cfg.target_noise_clip)
    return ("DDPG" if ddpg else "TD3"), kw


def make_sb3_model(cfg: TD3Config, env: "gymnasium.Env", seed: int, warmup: int) -> "TD3":
    """The SB3 model of :func:`sb3_kwargs` on ``env`` (CPU, ``seed``): a ``TD3`` or its subclass ``DDPG``."""
    import stable_baselines3

    name, kw = sb3_kwargs(cfg, env.action_space.shape[0], warmup)
    return getattr(stable_baselines3, name)("MlpPolicy", env, seed=int(seed), device="cpu", verbose=0, **kw)


def describe_sb3_kwargs(cfg: TD3Config, action_dim: int, warmup: int) -> dict[str, Any]:
    """:func:`sb3_kwargs` as plain JSON (config.json): classes by name, the noise by its sigma."""
    name, kw = sb3_kwargs(cfg, action_dim, warmup)
    pk = dict(kw["policy_kwargs"])
    pk.update(activation_fn=pk["activation_fn"].__name__, optimizer_class=pk["optimizer_class"].__name__)
    out = {k: v for k, v in kw.items() if k not in ("action_noise", "policy_kwargs")}
    return {"class": name, **out, "action_noise": {"NormalActionNoise": {"sigma": cfg.exploration_std}},
            "policy_kwargs": pk}


def train_sb3(task: str, cfg: TD3Config, seed: int, steps: int, warmup: int, eval_every: int,
              eval_episodes: int) -> tuple[pd.DataFrame, dict[str, float]]:
    """Train SB3's TD3 / DDPG (:func:`make_sb3_model`) on ``task`` for one seed; evaluations as :func:`train_ours`."""
    import torch
    from stable_baselines3.common.callbacks import BaseCallback

    torch.set_num_threads(1)
    env, eval_env = make_env(task), make_env(task)
    model = make_sb3_model(cfg, env, seed, warmup)
    rows: list[tuple[int, int, float]] = []
    cpu_eval = 0.0

    def act(obs: np.ndarray) -> np.ndarray:
        return np.asarray(model.predict(obs.astype(eval_env.observation_space.dtype), deterministic=True)[0],
                          dtype=np.float64)

    def record(step: int) -> None:
        nonlocal cpu_eval
        c0 = time.process_time()
        rows.append((int(seed), step, float(evaluate(act, [eval_env], eval_episodes)[0])))
        cpu_eval += time.process_time() - c0

    class Evaluations(BaseCallback):
        """After env step k, before its update (SB3 calls on_step between the two)."""

        def _on_step(self) -> bool:
            if _is_eval_step(self.num_timesteps, steps, eval_every):
                record(self.num_timesteps)
            return True

    c_start = time.process_time()
    record(0)
    model.learn(total_timesteps=steps, callback=Evaluations())
    total = time.process_time() - c_start
    env.close()
    eval_env.close()
    return pd.DataFrame(rows, columns=["seed", "step", "eval_return"]), {"cpu_train_s": total - cpu_eval,
                                                                         "cpu_eval_s": cpu_eval}


# ------------------------------------------------------------------------------------------------- run directories
@dataclass(frozen=True)
class Settings:
    """What one run of the check is: a run directory holds exactly one of these."""

    impl: str
    algo: str
    task: str
    seeds: tuple[int, ...]
    steps: int
    warmup: int
    eval_every: int
    eval_episodes: int
    hp: tuple[tuple[str, str], ...] = ()  # --hp overrides, sorted

    def __post_init__(self) -> None:
        task_of(self.task)
        if self.impl not in IMPLS:
            raise RisjamError(f"unknown implementation {self.impl!r}{did_you_mean(self.impl, IMPLS)}; choose "
                              f"{' or '.join(IMPLS)}")
        reference_config(self.algo, dict(self.hp))  # unknown algorithm or hyperparameter: one line
        if not self.seeds:
            raise RisjamError("no seeds given")
        for name in ("steps", "eval_every", "eval_episodes"):
            if getattr(self, name) < 1:
                raise RisjamError(f"{name.replace('_', '-')} must be a positive integer, got {getattr(self, name)}")
        if self.warmup < 0:
            raise RisjamError(f"warmup must be >= 0, got {self.warmup}")
        if self.warmup >= self.steps:
            raise RisjamError(f"warmup {self.warmup} leaves no update in {self.steps} steps")

    @property
    def name(self) -> str:
        return f"{self.impl}-{self.algo}-{self.task}"

    @property
    def config(self) -> TD3Config:
        return reference_config(self.algo, dict(self.hp))

    def to_dict(self) -> dict[str, Any]:
        return {"impl": self.impl, "algo": self.algo, "task": self.task, "seeds": list(self.seeds),
                "steps": self.steps, "warmup": self.warmup, "eval_every": self.eval_every,
                "eval_episodes": self.eval_episodes, "hp_overrides": dict(self.hp)}


def settings_for(impl: str, algo: str, task: str, seeds: Sequence[int], steps: int | None = None,
                 warmup: int | None = None, eval_every: int | None = None, eval_episodes: int | None = None,
                 hp: Mapping[str, Any] | None = None) -> Settings:
    """:class:`Settings` with the task's defaults for what is not given."""
    spec = task_of(task)
    return Settings(impl, algo, task, tuple(int(s) for s in seeds), spec.steps if steps is None else int(steps),
                    WARMUP_STEPS if warmup is None else int(warmup),
                    spec.eval_every if eval_every is None else int(eval_every),
                    spec.eval_episodes if eval_episodes is None else int(eval_episodes),
                    tuple(sorted((str(k), str(v)) for k, v in (hp or {}).items())))


def package_versions() -> dict[str, str]:
    """Versions of the packages behind the numbers (those installed)."""
    from importlib.metadata import PackageNotFoundError, version

    out = provenance()
    for name in ("numpy", "torch", "gymnasium", "stable-baselines3", "mujoco"):
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            pass
    return out


def check_settings(run_dir: str | Path, settings: Settings) -> None:
    """A RisjamError if ``run_dir`` holds a run with other settings than ``settings`` (nothing there: fine)."""
    run_dir = Path(run_dir)
    path = run_dir / "config.json"
    if not path.is_file():
        return
    try:
        recorded = json.loads(path.read_text())["settings"]
    except (ValueError, KeyError, TypeError) as exc:
        raise RisjamError(f"corrupt {path}: {exc}") from None
    if recorded != settings.to_dict():
        diff = sorted(k for k in set(recorded) | set(settings.to_dict())
                      if recorded.get(k) != settings.to_dict().get(k))
        raise RisjamError(f"{run_dir} holds a run with other settings ({', '.join(diff)}); use another --out or "
                          "remove it")


def run_reference(settings: Settings, out: str | Path, echo: Callable[[str], None] = lambda s: None) -> Path:
    """One run directory ``out/<impl>-<algo>-<task>/`` (complete or left resumable); a complete one with the same
    settings is skipped, one with other settings is a RisjamError."""
    run_dir = Path(out) / settings.name
    check_settings(run_dir, settings)
    if is_complete(run_dir):
        echo(f"{settings.name}: complete, skipped")
        return run_dir
    why = available(settings.impl)
    if why:
        raise RisjamError(f"{settings.name}: {why}")
    cfg = settings.config
    probe = make_env(settings.task)
    act_dim = probe.action_space.shape[0]
    probe.close()
    record = {"settings": settings.to_dict(), "hyperparameters": cfg.to_dict(),
              "exploration_std": cfg.exploration_std, "target_std": cfg.target_std,
              "versions": package_versions()}
    if settings.impl == "sb3":
        record["sb3"] = describe_sb3_kwargs(cfg, act_dim, settings.warmup)
    run_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_text(run_dir / "config.json", json.dumps(record, indent=2, default=str))
    args = (settings.task, cfg)
    sched = (settings.steps, settings.warmup, settings.eval_every, settings.eval_episodes)
    t0 = time.perf_counter()
    if settings.impl == "ours":
        df, cpu = train_ours(*args, settings.seeds, *sched)
        timing = {**cpu, "wall_s": time.perf_counter() - t0}
    else:
        parts, timing = [], {"cpu_train_s": 0.0, "cpu_eval_s": 0.0, "wall_s": 0.0}
        for seed in settings.seeds:
            part = run_dir / "parts" / f"seed-{seed}.csv"
            part_timing = part.with_suffix(".json")
            if has_table(part) and part_timing.is_file():
                parts.append(read_table(part, REFERENCE_EVAL))
                echo(f"{settings.name}: seed {seed} done before, kept")
            else:
                s0 = time.perf_counter()
                d, cpu = train_sb3(*args, seed, *sched)
                cpu["wall_s"] = time.perf_counter() - s0
                d = _tidy(d, settings)
                write_table(d, part, REFERENCE_EVAL)
                atomic_write_text(part_timing, json.dumps(cpu, indent=2))
                parts.append(d)
                echo(f"{settings.name}: seed {seed} in {cpu['wall_s']:.0f} s")
            for k, v in json.loads(part_timing.read_text()).items():
                timing[k] = timing.get(k, 0.0) + float(v)
        df = pd.concat(parts, ignore_index=True)
    seed_steps = len(settings.seeds) * settings.steps
    timing.update(seed_steps=seed_steps, cpu_train_ms_per_seed_step=1e3 * timing["cpu_train_s"] / seed_steps)
    write_table(_tidy(df, settings), run_dir / "eval.csv", REFERENCE_EVAL)
    atomic_write_text(run_dir / "timing.json", json.dumps(timing, indent=2))
    mark_complete(run_dir)
    echo(f"{settings.name}: {len(settings.seeds)} seeds x {settings.steps} steps, "
         f"{timing['cpu_train_ms_per_seed_step']:.2f} ms CPU per seed-step (training), "
         f"{timing['cpu_eval_s']:.0f} s CPU evaluating")
    return run_dir


def _tidy(df: pd.DataFrame, settings: Settings) -> pd.DataFrame:
    out = df.copy()
    if "impl" not in out.columns:
        out.insert(0, "impl", settings.impl)
        out.insert(1, "algo", settings.algo)
        out.insert(2, "task", settings.task)
        out["episodes"] = settings.eval_episodes
    return out[list(REFERENCE_EVAL.columns)].sort_values(["seed", "step"], kind="stable").reset_index(drop=True)


def gather(out: str | Path) -> pd.DataFrame:
    """The evaluations of every complete run directory under ``out`` (schema ``REFERENCE_EVAL``)."""
    frames = [read_table(d / "eval.csv", REFERENCE_EVAL) for d in sorted(Path(out).iterdir())
              if d.is_dir() and (d / DONE).is_file() and has_table(d / "eval.csv")] if Path(out).is_dir() else []
    if not frames:
        raise RisjamError(f"no complete reference run under {out}")
    return pd.concat(frames, ignore_index=True)


def timings(out: str | Path) -> dict[str, dict[str, float]]:
    """``timing.json`` of every complete run directory under ``out``, by run name."""
    return {d.name: json.loads((d / "timing.json").read_text()) for d in sorted(Path(out).iterdir())
            if d.is_dir() and (d / DONE).is_file() and (d / "timing.json").is_file()}


__all__ = ["ALGOS", "EVAL_SEED", "IMPLS", "REFERENCE_HP", "REFERENCE_TD3_HP", "Settings", "TASKS", "Task",
           "WARMUP_STEPS", "available", "check_settings", "evaluate", "gather", "make_env", "make_sb3_model",
           "reference_config", "run_reference", "sb3_kwargs", "settings_for", "task_of", "timings", "to_env_action",
           "train_ours", "train_sb3"]
