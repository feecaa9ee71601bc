"""`reproduce-all`: train the six systems of Fig 4, fly the three reference flights, test all of them with the same
protocol, gather tidy CSVs, render Figs 4-11, summarise.

Each system is one sweep job writing its own run directory ``<out>/runs/<algo>-N<n>/``; the job is complete iff
``test/DONE`` exists, so a re-run after an interruption (or from a committed ``results/``) only does what is missing.
The references (``straight``, ``straight-cophase``, ``straight-dinkelbach``, :mod:`risjam.baselines.references`) need
no training: their job writes ``config.json`` and runs the test protocol (seconds).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any, Callable

import pandas as pd

from risjam.experiments.profiles import Profile
from risjam.experiments.rundir import mark_complete
from risjam.schema import LANDMARKS, TEST_EPISODES, TEST_STEPS, TRAIN, read_table, write_table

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


def system_job(algo: str, n: int, profile: dict, scenario_overrides: dict, runs_dir: str) -> str:
    """Train (resuming whatever exists) and test one system; a top-level function so worker processes can run it.

    A reference flight has nothing to train: its run directory is created and tested with the same protocol (same
    durations, test episodes and fading keys) as the trained systems.
    """
    from risjam.baselines.systems import REFERENCES
    from risjam.experiments.evaluate import evaluate
    from risjam.experiments.train import train
    from risjam.scenario import load_scenario

    prof = Profile(**{**profile, "seeds": tuple(profile["seeds"]), "durations_s": tuple(profile["durations_s"])})
    scenario = load_scenario({**scenario_overrides, "N": n})
    if algo in REFERENCES:
        from risjam.baselines.references import reference_run

        run = reference_run(algo, scenario, Path(runs_dir), name=run_name(algo, n))
    else:
        run = train(algo, scenario, prof, Path(runs_dir), resume=True, progress=False, run_name=run_name(algo, n))
    jammers = None
    if algo in ("td3", "ddpg"):
        jammers = [tuple(scenario.q_jammer[:2]), *ROBUSTNESS_JAMMERS]
    evaluate(run, prof.durations_s, prof.test_episodes, jammers, prof.trajectory_episodes, run / "test")
    mark_complete(run / "test")
    return str(run)


def landmarks(scenario_overrides: dict) -> pd.DataFrame:
    from risjam.scenario import load_scenario

    sc = load_scenario(scenario_overrides)
    pts = {"start": sc.q_start, "goal": sc.q_goal, "bs": sc.q_bs, "jammer": sc.q_jammer, "ris": sc.q_ris,
           "ground": [0.0, 0.0, sc.z_min_m]}  # the altitude floor: only its z is meaningful
    return pd.DataFrame([{"name": k, "x": v[0], "y": v[1], "z": v[2]} for k, v in pts.items()])


def gather(runs: list[Path], out: Path, scenario_overrides: dict) -> None:
    """Concatenate every run's tables into ``out/{train,test_episodes,test_steps,landmarks}.csv``."""
    for table, rel, name in ((TRAIN, "train.csv", "train.csv"), (TEST_EPISODES, "test/episodes.csv",
                             "test_episodes.csv"), (TEST_STEPS, "test/steps.csv", "test_steps.csv")):
        frames = [read_table(r / rel, table) for r in runs if (r / rel).is_file()]
        if frames:
            write_table(pd.concat(frames, ignore_index=True), out / name, table)
    write_table(landmarks(scenario_overrides), out / "landmarks.csv", LANDMARKS)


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


def render_available(out: Path, echo: Callable[[str], None] = print) -> list[Path]:
    """All figures into ``out/figures``; when some cannot be drawn (e.g. only the references ran, so there is no
    train.csv for Fig 4 and no TD3/DDPG for Fig 11), every figure that can be drawn, naming the others."""
    from risjam.errors import RisjamError
    from risjam.figures import render
    from risjam.figures.render import FIGURES, OPTIONAL_FIGS

    try:
        return render(out, out / "figures", "all")
    except RisjamError:
        pass
    paths: list[Path] = []
    for fid, (_, tables) in FIGURES.items():
        if fid in OPTIONAL_FIGS and not (out / f"{tables[0].name}.csv").is_file():
            continue
        try:
            paths += render(out, out / "figures", fid)
        except RisjamError as exc:
            echo(f"fig{fid} not drawn: {exc}")
    return paths


def reproduce_all(profile: Profile, out: str | Path, executor: str = "local", address: str | None = None,
                  max_workers: int | None = None, scenario_overrides: dict[str, Any] | None = None,
                  echo: Callable[[str], None] = print,
                  systems: tuple[tuple[str, int], ...] = SYSTEMS) -> pd.DataFrame:
    """Run the reproduction of ``systems`` (default: the six trained systems and the three references) into ``out``;
    returns the summary table (also printed).

    Figures and the summary cover every system whose run is complete in ``out``, not only those run now.
    """
    from risjam.errors import RisjamError
    from risjam.experiments.executors import Job, run_sweep

    out = Path(out)
    overrides = dict(scenario_overrides or {})
    runs_dir = out / "runs"
    jobs = [Job(name=run_name(a, n), fn=system_job,
                kwargs={"algo": a, "n": n, "profile": profile.to_dict(), "scenario_overrides": overrides,
                        "runs_dir": str(runs_dir)},
                run_dir=runs_dir / run_name(a, n) / "test") for a, n in systems]
    start = time.monotonic()
    done = [0]

    def on_event(kind: str, name: str, detail: Any = None) -> None:
        if kind in ("completed", "skipped", "failed"):
            done[0] += 1
        suffix = f": {detail}" if detail else ""
        echo(f"[{done[0]}/{len(jobs)} {time.monotonic() - start:7.1f}s] {name} {kind}{suffix}")

    echo(f"reproduce-all: profile {profile.name}, {len(jobs)} systems, seeds {list(profile.seeds)}, -> {out}")
    report = run_sweep(jobs, executor=executor, max_workers=max_workers, address=address, on_event=on_event)
    finished = [runs_dir / run_name(a, n) for a, n in SYSTEMS if (runs_dir / run_name(a, n) / "test" / "DONE").is_file()]
    gather(finished, out, overrides)
    render_available(out, echo)
    from risjam.experiments.claims import write as write_claims

    write_claims(out)  # claims.csv, goal_reach.csv, convergence.csv, claims.md: every verdict from the CSVs
    table = summary(out)
    echo(table.to_string(index=False, float_format=lambda v: f"{v:.3f}"))
    echo(f"reproduce-all finished in {time.monotonic() - start:.1f} s")
    if report.failed:
        raise RisjamError("failed systems: " + "; ".join(f"{k}: {v}" for k, v in report.failed.items()))
    return table
