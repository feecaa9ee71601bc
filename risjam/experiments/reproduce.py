"""`reproduce-all`: train the six systems of Fig 4, fly the three reference flights, test all of them with the same
protocol, gather tidy CSVs, render Figs 4-11, summarise.

Each system is one sweep job writing its own run directory ``<out>/runs/<algo>-N<n>/``; the job is complete iff its
test directory holds ``DONE``, so a re-run after an interruption (or from a committed ``results/``) only does what is
missing.  An existing test with other settings (e.g. a user's own ``risjam test``) is never replaced: the protocol's
test then goes into ``test-<settings>/`` (:func:`risjam.experiments.gather.test_target`), and gathering picks the test
with the protocol's settings.  A run trained with another profile than the one asked for is a one-line error before
any work (:func:`check_profiles`), never a silent skip.  The references (``straight``, ``straight-cophase``,
``straight-dinkelbach``, :mod:`risjam.baselines.references`) need no training: their job writes ``config.json`` and
runs the test protocol (seconds).
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any, Callable

import pandas as pd

from risjam.errors import RisjamError
from risjam.experiments.gather import GatheredRun, ProtocolSettings, gather, is_run_dir, pick_test, tables, test_target
from risjam.experiments.gather import landmarks as scenario_landmarks
from risjam.experiments.gather import write_tables
from risjam.experiments.profiles import Profile
from risjam.experiments.rundir import mark_complete, read_config

# (algo, N) of Fig 4 (a)-(f); Baseline 1 has no RIS.
TRAINED_SYSTEMS: tuple[tuple[str, int], ...] = (
    ("td3", 20), ("td3", 40), ("baseline2", 20), ("ddpg", 20), ("ddpg", 40), ("baseline1", 20),
)
# The non-learning reference flights (straight to q_F, θ = 0 / co-phased / Dinkelbach), on the N = 20 RIS.
REFERENCE_SYSTEMS: tuple[tuple[str, int], ...] = (("straight", 20), ("straight-cophase", 20), ("straight-dinkelbach", 20))
# Everything reproduce-all runs by default (and the names its --systems option accepts).
SYSTEMS: tuple[tuple[str, int], ...] = TRAINED_SYSTEMS + REFERENCE_SYSTEMS
# Jammer positions (x, y) for the robustness extension (Fig 11), besides the trained one; chosen around the BS at
# distances 30-85 m, none used in training.
ROBUSTNESS_JAMMERS: tuple[tuple[float, float], ...] = ((-60.0, -60.0), (10.0, -40.0), (-40.0, 10.0))


def run_name(algo: str, n: int) -> str:
    return f"{algo}-N{0 if algo == 'baseline1' else n}"


def protocol(algo: str, profile: Profile, scenario) -> ProtocolSettings:
    """The test protocol's settings for one system: the profile's durations, test and trajectory episodes; the
    nominal jammer, plus :data:`ROBUSTNESS_JAMMERS` for TD3 and DDPG."""
    jammers = [tuple(scenario.q_jammer[:2])]
    if algo in ("td3", "ddpg"):
        jammers += list(ROBUSTNESS_JAMMERS)
    return ProtocolSettings.of(profile.durations_s, profile.test_episodes, jammers, profile.trajectory_episodes)


def _profile(profile: dict) -> Profile:
    return Profile(**{**profile, "seeds": tuple(profile["seeds"]), "durations_s": tuple(profile["durations_s"])})


def system_job(algo: str, n: int, profile: dict, scenario_overrides: dict, runs_dir: str,
               test_name: str = "test") -> str:
    """Train (resuming whatever exists) and test one system into ``<run>/<test_name>``; a top-level function so
    worker processes can run it.  A test already there with the protocol's settings is kept (only marked complete).

    A reference flight has nothing to train: its run directory is created and tested with the same protocol (same
    durations, test episodes and fading keys) as the trained systems.
    """
    from risjam.baselines.systems import REFERENCES
    from risjam.experiments.evaluate import evaluate
    from risjam.experiments.train import train
    from risjam.scenario import load_scenario

    prof = _profile(profile)
    scenario = load_scenario({**scenario_overrides, "N": n})
    if algo in REFERENCES:
        from risjam.baselines.references import reference_run

        run = reference_run(algo, scenario, Path(runs_dir), name=run_name(algo, n))
    else:
        run = train(algo, scenario, prof, Path(runs_dir), resume=True, progress=False, run_name=run_name(algo, n))
    settings = protocol(algo, prof, scenario)
    test_dir = run / test_name
    if pick_test(run, settings) != test_dir:
        evaluate(run, settings.durations_s, settings.episodes, list(settings.jammers), settings.trajectory_episodes,
                 test_dir)
    mark_complete(test_dir)
    return str(run)


#: profile fields that shape the training (the others only shape the test, which gets its own directory)
TRAINING_FIELDS = ("name", "episodes", "seeds", "checkpoint_every", "warmup_steps")


def _describe(profile: dict) -> str:
    return f"{profile['name']}, {profile['episodes']} episodes, seeds {','.join(map(str, profile['seeds']))}"


def check_profiles(runs_dir: Path, systems: tuple[tuple[str, int], ...], profile: Profile) -> None:
    """Raise one RisjamError naming every existing run of ``systems`` that was trained with another profile."""
    want = json.loads(json.dumps(profile.to_dict()))
    bad = []
    for algo, n in systems:
        path = Path(runs_dir) / run_name(algo, n)
        if not is_run_dir(path):
            continue
        had = read_config(path).get("profile")
        if had is None:  # a reference or planner run: nothing trained
            continue
        if any(had.get(k) != want[k] for k in TRAINING_FIELDS):
            bad.append(f"{path} was trained with profile {_describe(had)}")
    if bad:
        raise RisjamError(f"{'; '.join(bad)}, not the asked-for {_describe(want)}: ask for its profile, or write "
                          "to another --out")


def gathered_runs(runs_dir: Path, profile: Profile, scenario_overrides: dict) -> list[GatheredRun]:
    """The runs to gather: every system of :data:`SYSTEMS` whose test with this protocol is complete, then any other
    run directory under ``runs_dir`` (e.g. a planner run) with its default test, in that order."""
    from risjam.scenario import load_scenario

    managed = {run_name(a, n): (a, n) for a, n in SYSTEMS}

    def settings_for(run: GatheredRun) -> ProtocolSettings | None:
        if run.path.parent != Path(runs_dir) or run.path.name not in managed:
            return None
        algo, n = managed[run.path.name]
        return protocol(algo, profile, load_scenario({**scenario_overrides, "N": n}))

    runs = gather([runs_dir], settings_for) if Path(runs_dir).is_dir() else []
    runs = [r for r in runs
            if r.path.name not in managed or (r.test_dir is not None and (r.test_dir / "DONE").is_file())]
    order = {name: i for i, name in enumerate(managed)}
    return sorted(runs, key=lambda r: (order.get(r.path.name, len(order)), str(r.path)))


def summary(out: Path) -> pd.DataFrame:
    """Per system: episode of maximum (seed-mean) training reward (systems without training: empty), and test
    rate / distance / goal reached at the nominal jammer and T = 30 s (or the largest T tested)."""
    from risjam.experiments.claims import measure

    tables = measure(out)
    per_t = tables["per_duration"]
    t_ref = 30.0 if (per_t.duration_s == 30.0).any() else per_t.duration_s.max()
    at_t = per_t[per_t.duration_s == t_ref].set_index("system")
    training = tables["training"].set_index("system")
    nan = float("nan")
    rows = []
    for system in [*training.index, *[s for s in at_t.index if s not in training.index]]:
        r = training.loc[system] if system in training.index else None
        t = at_t.loc[system] if system in at_t.index else None
        rows.append({"system": system, "episodes": int(r.episodes) if r is not None else 0,
                     "max_reward_episode": int(r.max_reward_episode) if r is not None else 0,
                     "max_reward": float(r.max_reward) if r is not None else nan,
                     f"rate_T{t_ref:g}": float(t.mean_rate) if t is not None else nan,
                     f"distance_T{t_ref:g}": float(t.final_distance) if t is not None else nan,
                     f"reached_T{t_ref:g}": float(t.reached) if t is not None else nan})
    return pd.DataFrame(rows)


def reproduce_all(profile: Profile, out: str | Path, executor: str = "local", address: str | None = None,
                  max_workers: int | None = None, scenario_overrides: dict[str, Any] | None = None,
                  echo: Callable[[str], None] = print,
                  systems: tuple[tuple[str, int], ...] = SYSTEMS) -> pd.DataFrame:
    """Run the reproduction of ``systems`` (default: the six trained systems and the three references) into ``out``;
    returns the summary table (also printed).

    Figures and the summary cover every run gathered from ``out/runs`` (:func:`gathered_runs`), not only those run
    now; a figure lacking its inputs is skipped with a notice.
    """
    from risjam.experiments.executors import Job, run_sweep
    from risjam.figures import render
    from risjam.scenario import load_scenario

    out = Path(out)
    overrides = dict(scenario_overrides or {})
    runs_dir = out / "runs"
    check_profiles(runs_dir, systems, profile)
    jobs = []
    for a, n in systems:
        run = runs_dir / run_name(a, n)
        test_dir = test_target(run, protocol(a, profile, load_scenario({**overrides, "N": n})))
        jobs.append(Job(name=run_name(a, n), fn=system_job,
                        kwargs={"algo": a, "n": n, "profile": profile.to_dict(), "scenario_overrides": overrides,
                                "runs_dir": str(runs_dir), "test_name": test_dir.name},
                        run_dir=test_dir))
    start = time.monotonic()
    done = [0]

    def on_event(kind: str, name: str, detail: Any = None) -> None:
        if kind in ("completed", "skipped", "failed"):
            done[0] += 1
        suffix = f": {detail}" if detail else ""
        echo(f"[{done[0]}/{len(jobs)} {time.monotonic() - start:7.1f}s] {name} {kind}{suffix}")

    echo(f"reproduce-all: profile {profile.name}, {len(jobs)} systems, seeds {list(profile.seeds)}, -> {out}")
    report = run_sweep(jobs, executor=executor, max_workers=max_workers, address=address, on_event=on_event)
    runs = gathered_runs(runs_dir, profile, overrides)
    kept = {r.path for r in runs}
    for a, n in SYSTEMS:
        path = runs_dir / run_name(a, n)
        if is_run_dir(path) and path not in kept and (a, n) not in systems:
            echo(f"note: {path} not gathered: it has no complete test with profile {profile.name}'s protocol")
    tabs = tables(runs, echo) if runs else {"landmarks": scenario_landmarks(load_scenario(overrides))}
    write_tables(tabs, out)
    render(out, out / "figures", "all", notice=echo)
    from risjam.experiments.claims import write as write_claims

    write_claims(out)  # claims.csv, goal_reach.csv, convergence.csv, claims.md: every verdict from the CSVs
    table = summary(out)
    echo(table.to_string(index=False, float_format=lambda v: f"{v:.3f}"))
    echo(f"reproduce-all finished in {time.monotonic() - start:.1f} s")
    if report.failed:
        raise RisjamError("failed systems: " + "; ".join(f"{k}: {v}" for k, v in report.failed.items()))
    return table
