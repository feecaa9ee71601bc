"""Training runner: one run directory per (algo, N), every seed of the profile trained side by side as one ensemble.

``train(algo, scenario, profile, out_dir)`` is the single entry point (the CLI calls it).  The loop steps the S seeds'
episodes together through :class:`BatchSim` with B = S (episode e of seed s uses sim key ``(s, e)``, e 1-based) and
makes one gradient update per env step per member, exactly as single-seed TD3 does.  The first
``profile.warmup_steps`` steps of every seed take uniform-random actions and make no updates (not in the paper; SB3's
``learning_starts``).  Rewards and observations are used as the simulator gives them (no scaling) unless a learner
option of :class:`~risjam.systems.td3.TD3Config` asks otherwise (``clock``: the sim appends the remaining time;
``terminal``: the last slot's transition is stored as terminal; ``reward_scale``; ``shaping`` and
``terminal_penalty``: the sim computes that reward, with the learner's ``gamma``).

Collapse diagnostics per (seed, episode) in train.csv: ``saturation``, the fraction of the slots' action components
with |mu(s)| >= :data:`SATURATION_LEVEL` (the noise-free actor output, evaluated in warm-up too);
``accel_saturation``, the same over the three acceleration components only (the collapse rule's column: saturated
phases are harmless, a saturated acceleration is the bang-bang flight); and ``closest_ris_m``, min over slots
t = 1..T_w of ||q_t - q_R|| (NaN for a sim without a scenario, e.g. a test toy).

Run directory (docs/CONTRACTS.md): ``config.json``, ``train.csv`` (schema TRAIN, rewritten atomically at every
checkpoint), ``checkpoints/latest.pt`` (everything needed to resume bit-exactly at an episode boundary), ``policy.pt``
(final actors, see :func:`load_policy`) and ``DONE`` (written last).

Regenerate the golden smoke CSV (only on purpose, after an intended change of the numbers):
``python -m risjam.systems.training --regenerate-golden``.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import signal
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator, Literal, Mapping, Sequence, TextIO

import numpy as np
import pandas as pd
import torch

from risjam.systems.td3 import TD3Config, TD3Ensemble, config_for, mlp_forward
from risjam.storage.atomic import atomic_write_bytes, atomic_write_text, ensure_writable_dir
from risjam.errors import RisjamError
from risjam.storage.blobs import blob_bytes, load_blob, save_blob
from risjam.profiles import Profile
from risjam.storage.rundir import DONE, provenance
from risjam.storage.schema import TRAIN, read_table, system_name, write_table

ALGOS = ("td3", "ddpg", "baseline1", "baseline2")
CHECKPOINT = "checkpoints/latest.pt"
#: |mu(s)| at or above this counts as a saturated action component (pre-tanh |x| >= atanh(0.99) = 2.65, where
#: tanh' = 1 - mu^2 <= 0.02: the actor's gradient through that component is below 2 % of its unsaturated value)
SATURATION_LEVEL = 0.99


# ---------------------------------------------------------------------------------------------------------------------
# Simulator per algorithm (tests monkeypatch make_sim to inject faults or toy envs)
# ---------------------------------------------------------------------------------------------------------------------


def system_scenario(algo: str, scenario):
    """The scenario an algorithm trains on: Baseline 1 = TD3 without the RIS (action = 3 accelerations)."""
    return scenario.replace(ris=False) if algo == "baseline1" else scenario


def make_sim(algo: str, scenario, clock: bool = False, reward=None):
    """BatchSim for ``algo``; Baseline 2 (and the other perfect-CSI systems) set the phases by their own solver.
    ``clock``: observations carry the remaining mission time (the learner's clock option); ``reward``: the learner's
    :class:`~risjam.sim.batch.RewardOptions` (None: the paper's eq-reward)."""
    from risjam.systems.registry import phase_solver_for
    from risjam.sim.batch import BatchSim

    return BatchSim(scenario, phase_solver=phase_solver_for(algo, scenario), clock=clock, reward=reward)


def _after_episode(episode: int) -> None:
    """Hook called after every finished episode (tests raise here to simulate an interrupted run)."""


# ---------------------------------------------------------------------------------------------------------------------
# Stopping on a signal
# ---------------------------------------------------------------------------------------------------------------------


@dataclass
class StopRequest:
    """Set by :func:`stop_on_signals`' handlers; :func:`train` looks at it at every episode boundary."""

    signum: int | None = None


@contextlib.contextmanager
def stop_on_signals(stream: TextIO | None = None) -> Iterator[StopRequest]:
    """While active, the first SIGINT or SIGTERM asks :func:`train` to stop after the current episode, checkpointed;
    a second one stops at once (KeyboardInterrupt).  A signal the process was started ignoring (``cmd &`` in a
    script ignores SIGINT) stays ignored; outside the main thread (no handlers possible) it does nothing."""
    stop = StopRequest()
    if threading.current_thread() is not threading.main_thread():
        yield stop
        return

    def handler(signum: int, frame: object) -> None:
        if stop.signum is not None:
            raise KeyboardInterrupt
        stop.signum = signum
        out = stream or sys.stderr
        out.write(f"\n{signal.Signals(signum).name}: stopping after this episode, with a checkpoint "
                  "(send it again to stop now)\n")
        out.flush()

    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)
           if signal.getsignal(s) is not signal.SIG_IGN}
    try:
        yield stop
    finally:
        for s, h in old.items():
            signal.signal(s, h)


class TrainingInterrupted(KeyboardInterrupt):
    """:func:`train` stopped by a signal (or KeyboardInterrupt) before its last episode; the run dir is resumable."""

    def __init__(self, run_dir: Path, signum: int, episode: int, checkpoint: int, total: int):
        super().__init__(f"interrupted at episode {episode} of {total}; last checkpoint: episode {checkpoint}")
        self.run_dir, self.signum, self.episode, self.checkpoint = run_dir, signum, episode, checkpoint
        self.total = total

    @property
    def exit_code(self) -> int:
        """128 + the signal number, the shell's convention (130 for SIGINT, 143 for SIGTERM)."""
        return 128 + self.signum


# ---------------------------------------------------------------------------------------------------------------------
# The loop
# ---------------------------------------------------------------------------------------------------------------------


@dataclass
class LoopState:
    """Counters of the loop that live outside the agent (all at an episode boundary)."""

    episode: int = 0  # last completed episode (1-based episodes)
    global_step: int = 0  # env steps taken per seed so far


def run_episode(agent: TD3Ensemble, sim, episode: int, n_steps: int, warmup_steps: int, state: LoopState) -> list[dict]:
    """One training episode for every seed of ``agent``; returns one summary dict per seed.

    Raises RisjamError naming episode and seed on a non-finite action, reward or critic loss.
    """
    S = agent.S
    noise = agent.draw_episode_noise(n_steps)
    obs = torch.from_numpy(np.ascontiguousarray(sim.reset([(s, episode) for s in agent.seeds]), dtype=np.float32))
    ep_reward = np.zeros(S)
    ep_rate = np.zeros(S)
    agent.critic_loss_sum.zero_()
    distance = np.full(S, np.nan)
    q_ris = getattr(getattr(sim, "sc", None), "q_ris", None)  # None: a toy or wrapped sim without a scenario
    closest_ris = np.full(S, np.inf if q_ris is not None else np.nan)
    saturated = torch.zeros(S, dtype=torch.float64)  # saturated (slot, component) pairs of mu(s)
    saturated_accel = torch.zeros(S, dtype=torch.float64)  # the same, acceleration components (the last 3) only
    target = noise.get("target")
    for t in range(n_steps):
        mu = agent.act(obs.unsqueeze(1))[:, 0]  # noise-free mu(s), in warm-up too (the saturation diagnostic)
        at_bound = mu.abs() >= SATURATION_LEVEL
        saturated += at_bound.sum(dim=1)
        saturated_accel += at_bound[:, -3:].sum(dim=1)
        if state.global_step < warmup_steps:
            action = noise["uniform_action"][t]
        else:
            action = mu.add_(noise["explore"][t]).clamp_(-1.0, 1.0)
        a_np = action.numpy()
        if not np.isfinite(a_np).all():
            _raise_nonfinite("action", episode, agent.seeds, np.isfinite(a_np).all(axis=1))
        res = sim.step(a_np)
        if not np.isfinite(res.reward).all():
            _raise_nonfinite("reward", episode, agent.seeds, np.isfinite(res.reward))
        next_obs = torch.from_numpy(np.ascontiguousarray(res.obs, dtype=np.float32))
        agent.replay.add(obs, action, torch.from_numpy(res.reward), next_obs, done=res.done)  # stored only if terminal
        state.global_step += 1
        if state.global_step > warmup_steps:
            agent.update(noise["sample"][t], None if target is None else target[t])
        obs = next_obs
        ep_reward += res.reward
        ep_rate += res.rate
        distance = res.distance
        if q_ris is not None:
            np.minimum(closest_ris, np.linalg.norm(res.position - q_ris, axis=-1), out=closest_ris)
        if res.done:
            n_steps = t + 1
            break
    loss = agent.critic_loss_sum.numpy()
    if not np.isfinite(loss).all():
        _raise_nonfinite("critic loss", episode, agent.seeds, np.isfinite(loss))
    return [
        {"seed": s, "episode": episode, "episode_reward": float(ep_reward[i]), "mean_rate": float(ep_rate[i] / n_steps),
         "final_distance": float(distance[i]), "steps": n_steps,
         "saturation": float(saturated[i]) / (n_steps * agent.act_dim),
         "accel_saturation": float(saturated_accel[i]) / (n_steps * 3), "closest_ris_m": float(closest_ris[i])}
        for i, s in enumerate(agent.seeds)
    ]


def _raise_nonfinite(what: str, episode: int, seeds: Sequence[int], ok: np.ndarray) -> None:
    bad = [s for s, good in zip(seeds, np.asarray(ok).reshape(-1)) if not good]
    raise RisjamError(f"non-finite {what} in training episode {episode} (seed {', '.join(map(str, bad))}); "
                      "the last checkpoint is intact")


# ---------------------------------------------------------------------------------------------------------------------
# Run directory
# ---------------------------------------------------------------------------------------------------------------------


def _config_dict(algo: str, scenario, profile: Profile, cfg: TD3Config, obs_dim: int, act_dim: int) -> dict:
    return {
        "algo": algo,
        "n_elements": scenario.n_elements if scenario.ris else 0,
        "obs_dim": obs_dim,
        "act_dim": act_dim,
        "scenario": scenario.to_dict(),
        "hyperparameters": cfg.to_dict(),
        "profile": profile.to_dict(),
        **provenance(),
    }


def _comparable(cfg: Mapping[str, Any]) -> str:
    """What must match for a resume: everything but the version stamp, the commit and the episode count."""
    d = {k: v for k, v in cfg.items() if k not in ("risjam_version", "git_commit")}
    d["profile"] = {k: v for k, v in d["profile"].items() if k != "episodes"}
    return json.dumps(d, sort_keys=True, default=str)


def _resume_state(run_dir: Path, config: dict, agent: TD3Ensemble) -> tuple[LoopState, list[dict]]:
    """Restore ``agent`` from the run's checkpoint and return the loop state and rows to continue from.

    Starts from scratch only when no finished episode would be lost (the run dir holds no train.csv or policy.pt);
    otherwise a changed configuration, a corrupt checkpoint or a missing one is a RisjamError, raised before anything
    in the run dir is written.
    """
    cfg_path, ck_path = run_dir / "config.json", run_dir / CHECKPOINT
    if cfg_path.exists():
        try:
            old = json.loads(cfg_path.read_text())
            same = _comparable(old) == _comparable(json.loads(json.dumps(config, default=str)))
        except (ValueError, KeyError, TypeError, AttributeError) as exc:
            raise RisjamError(f"corrupt run config {cfg_path}: {_one_line(exc)}") from None
        if not same:
            raise RisjamError(f"{cfg_path}: the run was started with another scenario/hyperparameters/profile; "
                              "use a new run name")
    if ck_path.exists():
        if not cfg_path.exists():
            raise RisjamError(f"cannot resume {run_dir}: {CHECKPOINT} exists but config.json is missing")
        ck = load_blob(ck_path, "checkpoint")  # weights_only: refuses a file whose unpickling could run code
        try:
            agent_state, state, rows = ck["agent"], LoopState(ck["episode"], ck["global_step"]), list(ck["rows"])
        except Exception as exc:
            raise RisjamError(f"corrupt checkpoint {ck_path}: {_one_line(exc)}") from None
        agent.load_state_dict(agent_state)
        return state, rows
    kept = [name for name in ("train.csv", "train.csv.gz", "policy.pt") if (run_dir / name).exists()]
    if kept:
        raise RisjamError(f"cannot resume {run_dir}: it has {' and '.join(kept)} but no checkpoint {CHECKPOINT}; "
                          "resuming would restart at episode 1 and overwrite them (use a new run name)")
    return LoopState(), []


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def _save_checkpoint(run_dir: Path, agent: TD3Ensemble, state: LoopState, rows: list[dict], algo: str, n: int) -> None:
    data = blob_bytes({"agent": agent.state_dict(with_replay=True), "episode": state.episode,
                       "global_step": state.global_step, "rows": rows})
    _write_rows(run_dir, rows, algo, n)  # train.csv first: it never runs ahead of the checkpoint
    atomic_write_bytes(run_dir / CHECKPOINT, data)


def _write_rows(run_dir: Path, rows: list[dict], algo: str, n: int) -> None:
    df = pd.DataFrame(rows, columns=[c for c in TRAIN.columns if c not in ("algo", "n_elements")])
    df.insert(0, "n_elements", n)
    df.insert(0, "algo", algo)
    write_table(df, run_dir / "train.csv", TRAIN)


def _save_policy(run_dir: Path, agent: TD3Ensemble, algo: str, n: int) -> None:
    save_blob(run_dir / "policy.pt", {"actor": agent.actor.pack(), "sizes": list(agent.actor.sizes),
                                      "seeds": list(agent.seeds), "obs_dim": agent.obs_dim, "act_dim": agent.act_dim,
                                      "hyperparameters": agent.cfg.to_dict(), "algo": algo, "n_elements": n})


@contextlib.contextmanager
def flushed_denormals() -> Iterator[None]:
    """Flush denormals to zero inside the block, restoring the caller's mode after (it is global CPU state).

    Adam's second moments of rarely excited weights sink into the float32 denormals, where x86 arithmetic is ~20x
    slower: unflushed, the critics' Adam step took a third of a 5-seed training step late in a run
    (``benchmarks/bench_train.py`` measures with and without).
    """
    was = torch.tensor([1e-40], dtype=torch.float32).mul_(1.0).item() == 0.0
    torch.set_flush_denormal(True)
    try:
        yield
    finally:
        torch.set_flush_denormal(was)


def train(
    algo: str,
    scenario,
    profile: Profile,
    out_dir: Path,
    hp_overrides: Mapping[str, Any] | None = None,
    resume: bool = False,
    progress: bool | Literal["bar", "lines"] = True,
    run_name: str | None = None,
    stop: StopRequest | None = None,
    label: str | None = None,
    workers: int = 1,
) -> Path:
    """Train ``algo`` on ``scenario`` for ``profile.episodes`` episodes x every seed of ``profile``; return the run dir.

    ``workers`` > 1: the seeds are split into that many stacks (:func:`seed_stacks`), each trained by its own process
    (one torch thread) as a sub-run ``.parts/seeds-<first>-<last>`` of the run dir, merged into the run dir's
    train.csv and policy.pt when all are done (:func:`_train_split`); per seed the numbers are bit-identical to one
    stack of all seeds on the same machine.

    algo: td3 | ddpg | baseline1 (TD3 without RIS) | baseline2 (TD3 on accelerations + Dinkelbach phases).
    An existing non-empty run dir raises RisjamError unless ``resume``; ``resume`` continues from the last checkpoint
    (a run whose DONE exists is returned untouched) and reproduces the uninterrupted run's train.csv byte for byte, or
    raises RisjamError, leaving the run dir as it was, when there is no readable checkpoint to continue its rows from.
    progress: True / "bar" = a rich progress bar, "lines" = a plain-text line every :func:`progress_every` episodes,
    False = silent.  ``stop`` (from :func:`stop_on_signals`) set: the run is checkpointed at the end of the current
    episode and TrainingInterrupted raised; a KeyboardInterrupt inside an episode raises TrainingInterrupted too, naming
    the last checkpoint.
    """
    if algo not in ALGOS:
        raise RisjamError(f"unknown algo {algo!r}; choose one of {list(ALGOS)}")
    if workers < 1:
        raise RisjamError(f"--workers {workers}: need at least one worker process")
    cfg = config_for(algo, hp_overrides)
    sc = system_scenario(algo, scenario)
    n = sc.n_elements if sc.ris else 0
    system = system_name(algo, sc.phase_bits)  # the algo column of train.csv (risjam.storage.schema.system_name) ...
    label = label or system  # ... or the user's --label (kept in config.json, so the test tables carry it too)
    run_dir = Path(out_dir) / (run_name or f"{algo}-N{n}")
    if (run_dir / DONE).exists() and resume:
        return run_dir
    if run_dir.is_dir() and any(run_dir.iterdir()) and not resume:
        raise RisjamError(f"run directory {run_dir} exists and is not empty; continue it with --resume, "
                          "or choose another --out")
    ensure_writable_dir(out_dir)
    stacks = seed_stacks(profile.seeds, workers)
    if resume and (run_dir / PARTS).is_dir() != (len(stacks) > 1):
        raise RisjamError(f"cannot resume {run_dir} with --workers {workers}: it was started "
                          + ("split into seed stacks; resume it with the same --workers" if (run_dir / PARTS).is_dir()
                             else "as one stack; resume it without --workers"))
    if len(stacks) > 1:
        return _train_split(algo, sc, profile, run_dir, stacks, hp_overrides, resume, progress, stop, label, n, cfg)

    torch.set_num_threads(1)  # small MLPs are overhead-bound: one thread per process is fastest (and deterministic)
    sim = make_sim(algo, sc, clock=cfg.clock, reward=cfg.reward_options)  # the learner's reward, its gamma
    agent = TD3Ensemble(sim.obs_dim, sim.action_dim, cfg, profile.seeds)
    config = _config_dict(algo, sc, profile, cfg, sim.obs_dim, sim.action_dim)
    config.update({"label": label} if label != system else {})
    state, rows = _resume_state(run_dir, config, agent) if resume and run_dir.is_dir() else (LoopState(), [])
    ensure_writable_dir(run_dir)
    atomic_write_text(run_dir / "config.json", json.dumps(config, indent=2, default=str) + "\n")

    n_steps, total = sc.n_steps, profile.episodes
    checkpointed = state.episode  # episode of the checkpoint on disk (0: none)
    mode = {True: "bar", False: "off"}.get(progress, progress)  # type: ignore[call-overload]
    try:
        with torch.no_grad(), flushed_denormals(), _Progress(mode, run_dir.name, state.episode, total, agent.S) as bar:
            while state.episode < total:
                t0 = time.perf_counter()
                episode = state.episode + 1
                out = run_episode(agent, sim, episode, n_steps, profile.warmup_steps, state)
                state.episode = episode
                rows.extend(out)
                if episode % profile.checkpoint_every == 0 or episode == total:
                    _save_checkpoint(run_dir, agent, state, rows, label, n)
                    checkpointed = episode
                bar.update(episode, out, agent.S * out[0]["steps"] / (time.perf_counter() - t0))
                _after_episode(episode)
                if stop is not None and stop.signum is not None and episode < total:
                    if checkpointed != episode:
                        _save_checkpoint(run_dir, agent, state, rows, label, n)
                        checkpointed = episode
                    raise TrainingInterrupted(run_dir, stop.signum, episode, checkpointed, total)
    except TrainingInterrupted:
        raise
    except KeyboardInterrupt:
        signum = stop.signum if stop is not None and stop.signum is not None else signal.SIGINT
        raise TrainingInterrupted(run_dir, int(signum), state.episode, checkpointed, total) from None
    _write_rows(run_dir, rows, label, n)
    _save_policy(run_dir, agent, algo, n)
    atomic_write_text(run_dir / DONE, time.strftime("%Y-%m-%dT%H:%M:%S") + "\n")
    return run_dir


# ---------------------------------------------------------------------------------------------------------------------
# Several seed stacks in parallel (train(..., workers=K))
# ---------------------------------------------------------------------------------------------------------------------

PARTS = ".parts"  # the sub-runs of a split run (a dot: risjam.storage.gather.find_runs does not look inside)


def seed_stacks(seeds: Sequence[int], workers: int) -> list[tuple[int, ...]]:
    """``seeds`` in ``workers`` consecutive stacks of sizes differing by at most one, larger first (never empty):
    0-9 with 2 workers -> (0..4), (5..9); 0-9 with 3 -> (0..3), (4..6), (7..9)."""
    k = max(1, min(workers, len(seeds)))
    q, r = divmod(len(seeds), k)
    out, i = [], 0
    for j in range(k):
        m = q + (j < r)
        out.append(tuple(seeds[i : i + m]))
        i += m
    return out


def _part_name(stack: Sequence[int]) -> str:
    return f"seeds-{stack[0]}-{stack[-1]}"


def _part_worker(conn, args: tuple) -> None:
    """One seed stack in its own process: train it as a sub-run; report ("done",) / ("interrupted", ...) / ("error",
    message).  SIGINT is ignored (the parent forwards Ctrl-C once, as SIGTERM: stop after this episode)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    algo, sc, profile, parts_dir, name, hp_overrides, resume, progress, label = args
    try:
        with stop_on_signals() as stop:
            conn.send(("ready",))  # SIGTERM is now "stop after this episode"
            train(algo, sc, profile, parts_dir, hp_overrides=hp_overrides, resume=resume, progress=progress,
                  run_name=name, stop=stop, label=label)
        conn.send(("done",))
    except TrainingInterrupted as exc:
        conn.send(("interrupted", exc.signum, exc.episode, exc.checkpoint))
    except RisjamError as exc:
        conn.send(("error", str(exc)))
    except BaseException as exc:  # noqa: BLE001 - a bug: reported with its type, the parent raises
        conn.send(("error", f"{type(exc).__name__}: {_one_line(exc)}"))
    finally:
        conn.close()


def _train_split(algo: str, sc, profile: Profile, run_dir: Path, stacks: list[tuple[int, ...]], hp_overrides,
                 resume: bool, progress, stop: StopRequest | None, label: str, n: int, cfg: TD3Config) -> Path:
    """Train each seed stack in its own process as ``run_dir/.parts/seeds-a-b`` (an ordinary, resumable run dir),
    then merge: train.csv (rows in the one-stack order: by episode, then seed as listed), policy.pt (actors in seed
    order), config.json and DONE last, each written atomically; then the parts are removed.  A first SIGINT/SIGTERM
    is forwarded once to the workers (each stops after its episode, checkpointed), a second one again (they stop at
    once); either way TrainingInterrupted names the earliest part's checkpoint."""
    import multiprocessing

    parts_dir = run_dir / PARTS
    sim = make_sim(algo, sc, clock=cfg.clock)
    config = _config_dict(algo, sc, profile, cfg, sim.obs_dim, sim.action_dim)
    config.update({"label": label} if label != system_name(algo, sc.phase_bits) else {})
    config["seed_stacks"] = [list(st) for st in stacks]
    cfg_path = run_dir / "config.json"
    if resume and cfg_path.exists():
        try:
            old = json.loads(cfg_path.read_text())
        except ValueError as exc:
            raise RisjamError(f"corrupt run config {cfg_path}: {_one_line(exc)}") from None
        if old.get("seed_stacks") != config["seed_stacks"]:
            raise RisjamError(f"cannot resume {run_dir}: it was started with seed stacks {old.get('seed_stacks')}, "
                              f"not {config['seed_stacks']}; resume it with the same --seeds and --workers")
        if _comparable({k: v for k, v in old.items() if k != "seed_stacks"}) != _comparable(
                json.loads(json.dumps({k: v for k, v in config.items() if k != "seed_stacks"}, default=str))):
            raise RisjamError(f"{cfg_path}: the run was started with another scenario/hyperparameters/profile; "
                              "use a new run name")
    ensure_writable_dir(parts_dir)
    atomic_write_text(cfg_path, json.dumps(config, indent=2, default=str) + "\n")
    mode = {True: "lines", False: False, "bar": "lines"}.get(progress, progress)  # one line stream per stack

    ctx = multiprocessing.get_context("spawn")
    procs = []
    for st in stacks:
        recv, send = ctx.Pipe(duplex=False)
        args = (algo, sc, profile.replace(seeds=st), parts_dir, _part_name(st), hp_overrides,
                resume and (parts_dir / _part_name(st)).is_dir(), mode, label)
        p = ctx.Process(target=_part_worker, args=(send, args), name=_part_name(st))
        p.start()
        send.close()
        procs.append((st, p, recv))
    ready: set = set()
    forwarded: dict = {}  # stack -> signals forwarded to its worker
    reports: dict = {}
    wanted = 0  # signals to forward: 1 after the first SIGINT/SIGTERM, 2 after the second
    try:
        while len(reports) < len(procs):
            try:
                for st, p, recv in procs:
                    if st in reports:
                        continue
                    if recv.poll(0.1):
                        msg = recv.recv()
                        if msg[0] == "ready":
                            ready.add(st)
                        else:
                            reports[st] = msg
                    elif not p.is_alive() and not recv.poll():
                        reports[st] = ("error", f"worker process exited with code {p.exitcode}")
                if stop is not None and stop.signum is not None:
                    wanted = max(wanted, 1)
                for st, p, _ in procs:  # only to ready workers: before that SIGTERM would kill a worker outright
                    while st in ready and st not in reports and forwarded.get(st, 0) < wanted and p.is_alive():
                        forwarded[st] = forwarded.get(st, 0) + 1
                        os.kill(p.pid, signal.SIGTERM)
            except KeyboardInterrupt:  # a second signal: the workers stop at once
                wanted = 2
    finally:
        for _, p, _ in procs:
            p.join()
    errors = [f"seeds {_part_name(st)[6:]}: {r[1]}" for st, r in reports.items() if r[0] == "error"]
    if errors:
        raise RisjamError(f"training {run_dir.name} failed in {'; '.join(errors)} (the other stacks' checkpoints "
                          f"are in {parts_dir})")
    stopped = [r for r in reports.values() if r[0] == "interrupted"]
    if stopped:
        signum = stop.signum if stop is not None and stop.signum is not None else stopped[0][1]
        raise TrainingInterrupted(run_dir, int(signum), min(r[2] for r in stopped), min(r[3] for r in stopped),
                                  profile.episodes)
    _merge_parts(run_dir, [parts_dir / _part_name(st) for st in stacks], profile, label, n)
    shutil.rmtree(parts_dir)  # merged and DONE: the parts (their checkpoints, copies of the merged tables) are spent
    return run_dir


def _merge_parts(run_dir: Path, parts: list[Path], profile: Profile, label: str, n: int) -> None:
    """The parts' train.csv and policy.pt as the run dir's own, as one stack of all seeds would have written them."""
    order = {s: i for i, s in enumerate(profile.seeds)}
    rows = pd.concat([read_table(p / "train.csv", TRAIN) for p in parts], ignore_index=True)
    rows = rows.assign(_o=rows["seed"].map(order)).sort_values(["episode", "_o"], kind="stable").drop(columns="_o")
    write_table(rows.reset_index(drop=True), run_dir / "train.csv", TRAIN)
    blobs = [load_blob(p / "policy.pt", "policy file") for p in parts]
    merged = dict(blobs[0], actor=torch.cat([b["actor"] for b in blobs]),
                  seeds=[s for b in blobs for s in b["seeds"]])
    save_blob(run_dir / "policy.pt", merged)
    atomic_write_text(run_dir / DONE, time.strftime("%Y-%m-%dT%H:%M:%S") + "\n")


def progress_every(total: int) -> int:
    """Episodes between plain-text progress lines: the smallest of 1, 2, 5, 10, 20, 50, ... giving <= 50 lines."""
    step, k = 1, 0
    while total > 50 * step:
        k += 1
        step = (1, 2, 5)[k % 3] * 10 ** (k // 3)
    return step


def _clock(seconds: float) -> str:
    s = int(round(seconds))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"


class _Progress:
    """Training progress: a rich bar ("bar": episode, mean reward over seeds, env steps/s summed over seeds), a
    plain-text line every :func:`progress_every` episodes ("lines"; for logs, nohup, pipes), or nothing ("off")."""

    def __init__(self, mode: str, label: str, done: int, total: int, n_seeds: int, stream: TextIO | None = None):
        self.mode, self.label, self.done, self.total, self.n_seeds = mode, label, done, total, n_seeds
        self.stream, self.every = stream, progress_every(total)
        self._window: list[dict] = []

    def _print(self, text: str) -> None:
        out = self.stream or sys.stdout
        out.write(text + "\n")
        out.flush()

    def __enter__(self) -> "_Progress":
        self._t0 = time.perf_counter()
        if self.mode == "bar":
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

            self._p = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                               TextColumn("reward {task.fields[reward]:.1f}  {task.fields[sps]:.0f} steps/s"),
                               TimeRemainingColumn())
            self._p.start()
            self._task = self._p.add_task(self.label, total=self.total, completed=self.done, reward=math.nan, sps=0.0)
        elif self.mode == "lines":
            seeds = f"{self.n_seeds} seed{'s' if self.n_seeds > 1 else ''}"
            start = f"resuming at episode {self.done + 1}" if self.done else "starting"
            every = "episode" if self.every == 1 else f"{self.every} episodes"
            self._print(f"{self.label}: {start} of {self.total} x {seeds}; a line every {every} with the means over "
                        "seeds and those episodes of reward, rate (bit/s/Hz) and final distance (m)")
        return self

    def update(self, episode: int, rows: Sequence[Mapping[str, Any]], sps: float) -> None:
        if self.mode == "bar":
            reward = float(np.mean([r["episode_reward"] for r in rows]))
            self._p.update(self._task, completed=episode, reward=reward, sps=sps)
        elif self.mode == "lines":
            self._window.extend(rows)
            if episode % self.every and episode != self.total and episode != self.done + 1:
                return
            elapsed = time.perf_counter() - self._t0
            eta = elapsed / (episode - self.done) * (self.total - episode)
            mean = {k: float(np.mean([r[k] for r in self._window]))
                    for k in ("episode_reward", "mean_rate", "final_distance")}
            self._window = []
            self._print(f"{self.label} episode {episode}/{self.total}  reward {mean['episode_reward']:.1f}  "
                        f"rate {mean['mean_rate']:.3f}  distance {mean['final_distance']:.1f} m  "
                        f"elapsed {_clock(elapsed)}  ETA {_clock(eta)}")

    def __exit__(self, *exc: object) -> None:
        if self.mode == "bar":
            self._p.stop()


# ---------------------------------------------------------------------------------------------------------------------
# Policy for the test protocol
# ---------------------------------------------------------------------------------------------------------------------


class Policy:
    """Noise-free final actors mu(s; theta_a) of every seed of a run (no replay buffer, no critics)."""

    def __init__(self, blob: Mapping[str, Any]):
        from risjam.systems.td3 import StackedMLP

        self.seeds: tuple[int, ...] = tuple(blob["seeds"])
        self.obs_dim, self.act_dim = int(blob["obs_dim"]), int(blob["act_dim"])
        self.algo, self.n_elements = blob.get("algo"), blob.get("n_elements")
        self.hyperparameters = dict(blob["hyperparameters"])
        #: trained with the clock option: fly it in a ``BatchSim(clock=True)`` (the test protocol does)
        self.clock = bool(self.hyperparameters.get("clock", False))
        self._net = StackedMLP(blob["sizes"], len(self.seeds), tanh_out=True)
        self._net.unpack_(blob["actor"])

    def act(self, obs: np.ndarray) -> np.ndarray:
        """obs (S, B, obs_dim) -> actions (S, B, act_dim) float32 in [-1, 1]; S = len(self.seeds), in that order."""
        obs = np.asarray(obs, dtype=np.float32)
        if obs.ndim != 3 or obs.shape[0] != len(self.seeds) or obs.shape[2] != self.obs_dim:
            raise ValueError(f"obs shape {obs.shape}, expected ({len(self.seeds)}, B, {self.obs_dim})")
        with torch.no_grad():
            return mlp_forward(self._net.W, self._net.b, torch.from_numpy(np.ascontiguousarray(obs)), True)[-1].numpy()


def load_policy(run_dir: Path) -> Policy:
    path = Path(run_dir) / "policy.pt"
    if not path.is_file():
        raise RisjamError(f"missing policy file {path} (is the training run complete?)")
    blob = load_blob(path, "policy file")  # weights_only: refuses a file whose unpickling could run code
    try:
        return Policy(blob)
    except (KeyError, TypeError, ValueError, RuntimeError) as exc:
        raise RisjamError(f"corrupt policy file {path}: {_one_line(exc)}") from None


# ---------------------------------------------------------------------------------------------------------------------
# Golden file
# ---------------------------------------------------------------------------------------------------------------------

GOLDEN = Path(__file__).resolve().parents[2] / "tests" / "golden" / "train_smoke.csv"


def golden_run(out_dir: Path) -> Path:
    """The small deterministic run behind tests/golden/train_smoke.csv (td3, N=4, 3 episodes of 40 slots, 2 seeds)."""
    from risjam.profiles import get_profile
    from risjam.scenario import load_scenario

    sc = load_scenario({"n_x": 2, "n_y": 2}).replace(horizon_s=4.0)
    prof = get_profile("smoke").replace(episodes=3, seeds=(0, 1), checkpoint_every=2, warmup_steps=50)
    return train("td3", sc, prof, out_dir, hp_overrides={"batch_size": "32"}, progress=False, run_name="golden")


def _main(argv: Sequence[str] | None = None) -> None:
    import argparse
    import tempfile

    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--regenerate-golden", action="store_true", help=f"rewrite {GOLDEN}")
    args = p.parse_args(argv)
    if args.regenerate_golden:
        with tempfile.TemporaryDirectory() as tmp:
            run = golden_run(Path(tmp))
            GOLDEN.parent.mkdir(parents=True, exist_ok=True)
            GOLDEN.write_bytes((run / "train.csv").read_bytes())
        print(f"wrote {GOLDEN}")
    else:
        p.print_help()


if __name__ == "__main__":
    _main()
