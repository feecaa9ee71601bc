"""The paper's test protocol (Sec. V-C): noise-free rollouts of a trained policy, all episodes in one batch.

For every mission duration T and every jammer position, each training seed's actor flies ``episodes`` independent
test episodes.  With ``test_slots = "paper"`` every test episode has the trained 300 slots and δ = T/300 (Sec. V-C:
"each consist of 300 steps", δ = T/T_w); ``"fixed_delta"`` keeps δ and flies T/δ slots.  Test episode e uses the
fading key ``(TEST_STREAM, e)`` whatever the system, seed or T, and every link has its own stream (``sim.batch``), so
all systems -- any N, with or without RIS -- see the same direct-link fading: common random numbers.
Outputs (tidy, schema in ``risjam.storage.schema``): ``<run>/test/episodes.csv`` and ``<run>/test/steps.csv`` (per-slot
trajectory of the first ``trajectory_episodes`` episodes per (seed, T, jammer)); ``nominal`` marks the rows flown
against the run's own (trained) jammer position.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import pandas as pd

from risjam.storage.atomic import atomic_write_text, install_dir, staging_dir
from risjam.errors import RisjamError
from risjam.storage.rundir import mark_complete, provenance, read_config, system_of
from risjam.storage.schema import TEST_EPISODES, TEST_STEPS, has_table, system_name, write_table
from risjam.scenario import Scenario, scenario_for_test, scenario_from_record

TEST_STREAM = 2**31 - 1  # first entry of every test episode key; training keys start with the seed


def rollout(policy, algo: str, scenario: Scenario, episodes: int, trajectory_episodes: int,
            ) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Fly every seed's actor for ``episodes`` noise-free episodes in one batch of S*episodes UAVs.

    ``policy.act(obs (S, E, obs_dim)) -> (S, E, act_dim)``.  Returns per-episode arrays (S, E) and per-slot trajectory
    arrays (S, n_traj, T_w[, 3]).
    """
    n_seeds = len(policy.seeds)
    from risjam.systems.training import make_sim, system_scenario

    sim = make_sim(algo, system_scenario(algo, scenario), clock=bool(getattr(policy, "clock", False)))  # clock option
    keys = [(TEST_STREAM, e) for _ in range(n_seeds) for e in range(episodes)]
    obs = sim.reset(keys)
    n_traj = min(trajectory_episodes, episodes)
    steps = scenario.n_steps
    sum_rate = np.zeros(n_seeds * episodes)
    pos = np.zeros((n_seeds, n_traj, steps, 3))
    rates = np.zeros((n_seeds, n_traj, steps))
    dist = np.zeros((n_seeds, n_traj, steps))
    for t in range(steps):
        act = policy.act(obs.reshape(n_seeds, episodes, -1)).reshape(n_seeds * episodes, -1)
        res = sim.step(act)
        obs = res.obs
        sum_rate += res.rate
        pos[:, :, t] = res.position.reshape(n_seeds, episodes, 3)[:, :n_traj]
        rates[:, :, t] = res.rate.reshape(n_seeds, episodes)[:, :n_traj]
        dist[:, :, t] = res.distance.reshape(n_seeds, episodes)[:, :n_traj]
    per_episode = {
        "sum_rate": sum_rate.reshape(n_seeds, episodes),
        "mean_rate": (sum_rate / steps).reshape(n_seeds, episodes),
        "final_distance": res.distance.reshape(n_seeds, episodes),
    }
    return per_episode, {"position": pos, "rate": rates, "distance": dist}


def evaluate(run_dir: str | Path, durations_s: Sequence[float], episodes: int,
             jammers: Sequence[tuple[float, float]] | None = None, trajectory_episodes: int = 3,
             out_dir: str | Path | None = None, policy=None) -> tuple[Path, Path]:
    """Run the test protocol for a trained run; write ``episodes.csv`` and ``steps.csv``; return their paths.

    ``jammers``: (x, y) jammer positions to test (z = 0); default: the trained position only.  ``policy``: fly this
    (``seeds``, ``act``) instead of the run's own (a user's policy, :mod:`risjam.protocol.byo`).  The ``algo``
    column is the run's ``label`` (config.json) when it has one, else :func:`system_name`.

    The tables are ``.csv.gz`` when large (:func:`risjam.storage.schema.write_table`); ``test_config.json`` (the
    settings, :func:`run_name`, provenance) and ``DONE`` go beside them.  The test is built in a hidden directory
    beside ``out_dir`` (default ``<run>/test``) and put in place whole (:func:`risjam.storage.atomic.install_dir`): a
    test already there stays intact until the new one is complete, and none of its files (a stale DONE) survives.
    This function replaces; :func:`run_test` never replaces unasked.
    """
    from risjam.systems.training import load_policy

    run_dir = Path(run_dir)
    config = read_config(run_dir)
    algo, n_elements = system_of(config)
    try:
        base = scenario_from_record(config["scenario"])
    except (KeyError, TypeError, RisjamError) as exc:
        raise RisjamError(f"{run_dir / 'config.json'}: no complete scenario ({exc})") from None
    if episodes <= 0 or not durations_s or any(t <= 0 for t in durations_s):
        raise RisjamError("test needs episodes > 0 and positive durations")
    from risjam.systems.registry import NON_LEARNED
    from risjam.systems.untrained import flight_policy

    learned = algo not in NON_LEARNED
    label = config.get("label") or system_name(algo, base.phase_bits)
    if policy is None and algo == "policy":  # risjam.protocol.byo.ALGO: a scored policy has no trained actor here
        raise RisjamError(f"{run_dir} is a scored policy run ({config.get('policy', 'risjam.evaluate')}), not a "
                          f"trained one: re-score it in place with `risjam test {config.get('policy', '--policy ...')}"
                          f" --out {run_dir} --replace` (or risjam.evaluate(..., out=..., replace=True))")
    if policy is None:
        policy = load_policy(run_dir) if learned else None
    jammers = list(jammers) if jammers else [tuple(base.q_jammer[:2])]
    ep_rows, step_rows = [], []
    for jx, jy in jammers:
        nominal = bool(np.isclose(jx, base.q_jammer[0], rtol=0, atol=1e-6)
                       and np.isclose(jy, base.q_jammer[1], rtol=0, atol=1e-6))
        for dur in durations_s:
            sc = scenario_for_test(base, dur).replace(q_jammer=[float(jx), float(jy), float(base.q_jammer[2])])
            if not learned:
                policy = flight_policy(algo, sc, run_dir)  # fresh per rollout: it may plan for this T
            per_ep, traj = rollout(policy, algo, sc, episodes, trajectory_episodes)
            for i, seed in enumerate(policy.seeds):
                ep_rows.append(pd.DataFrame({
                    "algo": label, "n_elements": n_elements, "seed": seed, "duration_s": float(dur),
                    "jammer_x": float(jx), "jammer_y": float(jy), "nominal": nominal, "episode": np.arange(episodes),
                    "mean_rate": per_ep["mean_rate"][i], "sum_rate": per_ep["sum_rate"][i],
                    "final_distance": per_ep["final_distance"][i],
                    "reached": (per_ep["final_distance"][i] <= sc.goal_radius_m).astype(np.int64),
                }))
                n_traj, steps = traj["rate"].shape[1:]
                t = np.tile((np.arange(steps) + 1) * sc.delta, n_traj)
                p = traj["position"][i].reshape(-1, 3)
                step_rows.append(pd.DataFrame({
                    "algo": label, "n_elements": n_elements, "seed": seed, "duration_s": float(dur),
                    "jammer_x": float(jx), "jammer_y": float(jy), "nominal": nominal,
                    "episode": np.repeat(np.arange(n_traj), steps),
                    "t": np.round(t, 9), "x": p[:, 0], "y": p[:, 1], "z": p[:, 2],
                    "rate": traj["rate"][i].reshape(-1), "distance_to_goal": traj["distance"][i].reshape(-1),
                }))
    out = Path(out_dir) if out_dir is not None else run_dir / "test"
    staged = staging_dir(out)
    try:
        ep_path = write_table(pd.concat(ep_rows, ignore_index=True), staged / "episodes.csv", TEST_EPISODES)
        st_path = write_table(pd.concat(step_rows, ignore_index=True), staged / "steps.csv", TEST_STEPS)
        extra = dict(getattr(policy, "provenance", None) or {})  # a user's policy: its origin and versions
        if hasattr(policy, "clipped_fraction"):
            extra["actions_clipped_fraction"] = float(policy.clipped_fraction)
        meta = {"durations_s": list(map(float, durations_s)), "episodes": episodes, "jammers": jammers,
                "trajectory_episodes": trajectory_episodes, "run": run_name(run_dir), **extra, **provenance()}
        atomic_write_text(staged / "test_config.json", json.dumps(meta, indent=2))
        mark_complete(staged)
        install_dir(staged, out)
    except BaseException:
        import shutil

        shutil.rmtree(staged, ignore_errors=True)
        raise
    return out / ep_path.name, out / st_path.name


def run_name(run_dir: str | Path) -> str:
    """What ``test_config.json`` records as ``run``: the run directory's name, never a machine path (files written
    before held the path as given, often absolute; readers use only the settings,
    :meth:`risjam.storage.gather.ProtocolSettings.read`)."""
    return Path(os.path.abspath(run_dir)).name


def protocol_settings(run_dir: str | Path, durations_s: Sequence[float], episodes: int,
                  jammers: Sequence[tuple[float, float]] | None = None, trajectory_episodes: int = 3):
    """The :class:`~risjam.storage.gather.ProtocolSettings` :func:`evaluate` records for these arguments
    (``jammers`` None: the run's trained jammer position)."""
    from risjam.storage.gather import ProtocolSettings

    if not jammers:
        try:
            q = read_config(run_dir)["scenario"]["q_jammer"]
            jammers = [(float(q[0]), float(q[1]))]
        except (KeyError, TypeError, IndexError, ValueError) as exc:
            raise RisjamError(f"{Path(run_dir) / 'config.json'}: no complete scenario ({exc})") from None
    return ProtocolSettings.of(durations_s, episodes, jammers, trajectory_episodes)


def run_test(run_dir: str | Path, durations_s: Sequence[float], episodes: int,
             jammers: Sequence[tuple[float, float]] | None = None, trajectory_episodes: int = 3,
             out_dir: str | Path | None = None, replace: bool = False, **evaluate_kw: Any) -> tuple[Path, str]:
    """Test a run without ever replacing a test unasked; return (test directory, what happened).

    What happened: ``"kept"`` (a test with these settings is already there; nothing ran), ``"wrote"`` (into a new
    directory) or ``"replaced"``.  Without ``out_dir`` the test goes to ``<run>/test`` if the run has none, else
    beside it into ``<run>/test-<settings>/`` (:func:`risjam.storage.gather.test_target`, as reproduce-all
    does); with ``replace`` it replaces the run's test with these settings, or else ``<run>/test``.  An ``out_dir``
    holding a test with other settings is a RisjamError unless ``replace``.  Replacing is atomic (:func:`evaluate`);
    ``evaluate_kw`` goes to :func:`evaluate`.
    """
    from risjam.storage.gather import ProtocolSettings, pick_test, test_target

    run_dir = Path(run_dir)
    settings = protocol_settings(run_dir, durations_s, episodes, jammers, trajectory_episodes)
    if out_dir is not None:
        target = Path(out_dir)
        held = (target / "test_config.json").is_file() or has_table(target / "episodes.csv")
        if held and not replace:
            if ProtocolSettings.read(target) == settings:
                return target, "kept"
            raise RisjamError(f"{target} holds a test with other settings: --replace replaces it, or choose "
                              "another --out")
    elif replace:
        target = pick_test(run_dir, settings) or run_dir / "test"
    else:
        target = test_target(run_dir, settings)
        if ProtocolSettings.read(target) == settings and has_table(target / "episodes.csv"):
            return target, "kept"
    existed = target.is_dir() and any(target.iterdir())
    evaluate(run_dir, settings.durations_s, settings.episodes, list(settings.jammers), settings.trajectory_episodes,
             target, **evaluate_kw)
    return target, "replaced" if existed else "wrote"


def summary(episodes: pd.DataFrame) -> pd.DataFrame:
    """Per (jammer position, T) over seeds and test episodes: mean rate, mean final distance, fraction reached."""
    keys = ["jammer_x", "jammer_y", "duration_s"]
    return (episodes.groupby(keys, sort=True)
            .agg(mean_rate=("mean_rate", "mean"), final_distance=("final_distance", "mean"),
                 reached=("reached", "mean"))
            .reset_index())


def summary_text(episodes_csv: str | Path) -> str:
    """:func:`summary` of a test's ``episodes.csv`` (or ``.csv.gz``) as a short plain-text table (one block per
    jammer position)."""
    from risjam.storage.schema import read_table

    eps = read_table(Path(episodes_csv), TEST_EPISODES)
    table = summary(eps)
    algo, n = eps.algo.iloc[0], int(eps.n_elements.iloc[0])
    n_seeds, n_eps = eps.seed.nunique(), eps.episode.nunique()
    lines = [f"{algo} N={n}: means over {n_seeds} seed{'s' if n_seeds > 1 else ''} x {n_eps} test episodes per T"]
    for (jx, jy), block in table.groupby(["jammer_x", "jammer_y"], sort=True):
        lines += [f"jammer at ({jx:g}, {jy:g}) m", f"{'T (s)':>7}  {'rate (bit/s/Hz)':>15}  {'final distance (m)':>18}"
                  f"  {'reached (0-1)':>13}"]  # goal reach: a fraction everywhere (tables, claims, this summary)
        lines += [f"{r.duration_s:>7g}  {r.mean_rate:>15.3f}  {r.final_distance:>18.1f}  {r.reached:>13.2f}"
                  for r in block.itertuples()]
    return "\n".join(lines)


def planner_run(scenario: Scenario, out_dir: Path, durations_s: Sequence[float], episodes: int, cfg=None,
                trajectory_episodes: int = 3, log: Callable[[str], None] | None = None,
                label: str | None = None) -> Path:
    """``risjam baseline planner``: ``untrained.planner_run_dir`` (plans, cached), then the test protocol into
    ``<run>/test``.  ``label`` (checked by the caller, :func:`risjam.protocol.byo.check_label`) names the system in
    the tables instead of ``baseline3``; the run directory is then ``<label>-N<n>``."""
    from risjam.systems.untrained import planned_elements, planner_run_dir

    if episodes <= 0:
        raise RisjamError("the planner needs episodes > 0 and positive durations")
    name = f"{label}-N{planned_elements(scenario)}" if label else None
    run_dir = planner_run_dir(scenario, out_dir, durations_s, cfg, name=name, log=log, label=label)
    evaluate(run_dir, list(durations_s), episodes, None, trajectory_episodes)
    return run_dir
