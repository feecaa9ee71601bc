"""`risjam sweep`: a grid over scenario keys / hyperparameters x systems x seeds, run through the sweep executors.

A *point* is one assignment of the swept keys.  ``grid`` options span their product; ``vary`` options are swept one
at a time around the defaults (each varied key takes its values while the other varied keys keep the default), and
the two combine as product(grid) x union(vary).  ``point`` options add explicit points, e.g. the learner ablation's
``--point paper --point clock=true --point clock=true,terminal=true`` (``paper`` or an empty text = no key: the
paper's configuration); they join the vary points: product(grid) x (union(vary) + points), and the default point is
then swept only if given (``--point paper``) or implied by ``--vary``.  Every (system, point) is one job that trains all seeds side by side
as one ensemble, then runs the test protocol; its run directory is

    <out>/runs/<system>/<key=value,key=value>/      (complete iff test/DONE exists)

so a re-run skips finished points and resumes unfinished ones, and a later invocation with more points into the same
``out`` adds them.  A system without RIS (Baseline 1, ``baseline3-N0``) skips the ``--vary`` points that
change only RIS keys (:data:`RIS_ONLY_KEYS`): they cannot change its result.  ``<out>/sweep.csv`` (schema :func:`sweep_table`) has
one row per (point, system, seed, T) of every complete run under ``<out>/runs`` (this invocation's or an earlier
one's): the keys swept by any of them as columns, with the value each point used, the test metrics averaged over the
test episodes, and the median finishing distance (the ζ calibration rule's statistic).

The planner (Baseline 3, ``--systems baseline3-N20``; ``baseline3-N0`` plans without the RIS) is swept like a learner over its settings
(:class:`~risjam.systems.planner.PlannerConfig`, e.g. ``--grid ris_standoff_m=1,5,10,20``): a job plans every T
(``risjam.systems.untrained.planner_run_dir``: config.json, plans/, no checkpoints) and runs the test protocol;
``timing.json`` beside them records the seconds of each plan and of the test; a learner's ``timing.json`` records the
seconds of its training (the whole seed ensemble) and of its test.  A point's planner keys cannot change a
learned system, nor its TD3 keys the planner: such a (system, point) is skipped.
"""

from __future__ import annotations

import itertools
import json
import time
from dataclasses import fields
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np
import pandas as pd

from risjam.storage.atomic import atomic_write_text
from risjam.errors import RisjamError, did_you_mean
from risjam.profiles import Profile
from risjam.storage.schema import TEST_EPISODES, read_sweep, read_table, sweep_table, write_table

SWEEP_CSV = "sweep.csv"
#: scenario keys that only act through the RIS: a point that varies only these is skipped for Baseline 1 (no RIS),
#: whose result it cannot change.
RIS_ONLY_KEYS = frozenset({"N", "n_x", "n_y", "spacing_wavelengths", "ris_geometry", "aoa_sign", "phase_bits",
                           "kappa2", "beta_ris_db", "ris_fading", "q_ris"})


# --------------------------------------------------------------------------------------------------------- the grid
def _kind(key: str) -> str:
    """'scenario', 'hp' (TD3) or 'planner' (Baseline 3's settings) for a sweepable key; unknown keys raise
    RisjamError."""
    from risjam.systems.planner import PlannerConfig
    from risjam.systems.td3 import TD3Config
    from risjam.scenario import FIELD_TYPES

    if key in FIELD_TYPES or key == "N":
        return "scenario"
    if key in {f.name for f in fields(TD3Config)}:
        return "hp"
    if key in {f.name for f in fields(PlannerConfig)}:
        return "planner"
    known = [*FIELD_TYPES, "N", *(f.name for f in fields(TD3Config)), *(f.name for f in fields(PlannerConfig))]
    raise RisjamError(f"unknown sweep key {key!r}: not a scenario key, a TD3 hyperparameter or a planner setting"
                      f"{did_you_mean(key, known)}")


def _system_kind(algo: str) -> str:
    """The kind of setting that acts on a system: 'planner' for Baseline 3, else 'hp'."""
    from risjam.systems.registry import PLANNED

    return "planner" if algo in PLANNED else "hp"


def _settings(items: Mapping[str, str], kind: str) -> dict[str, str]:
    """The entries of ``items`` that are settings of ``kind`` ('hp' or 'planner'); unknown keys count as 'hp' (the
    TD3 check names them)."""
    def kind_of(key: str) -> str:
        try:
            return _kind(key)
        except RisjamError:
            return "hp"

    return {k: v for k, v in items.items() if kind_of(k) == kind}


def parse_axes(items: Iterable[str] | None, option: str) -> dict[str, list[str]]:
    """``["zeta=1,3,10", "N=20,40"]`` -> {"zeta": ["1", "3", "10"], ...}; each value is validated for its key."""
    from risjam.systems.planner import planner_config
    from risjam.systems.td3 import config_for
    from risjam.scenario import load_scenario

    axes: dict[str, list[str]] = {}
    for item in items or []:
        if "=" not in item:
            raise RisjamError(f"{option} {item!r} is not of the form key=v1,v2,...")
        key, raw = (s.strip() for s in item.split("=", 1))
        values = [v.strip() for v in raw.split(",")]
        if not any(values):
            raise RisjamError(f"{option} {key!r} has an empty grid")
        if not all(values):  # "1,,3" or "1,3,": a typo, not a two-point grid
            raise RisjamError(f"{option} {item}: an empty item; expected comma-separated values")
        if key in axes:
            raise RisjamError(f"{option} {key!r} is given twice")
        if len(set(values)) != len(values):
            raise RisjamError(f"{option} {key!r} repeats a value: {raw!r}")
        kind = _kind(key)
        for v in values:  # the one-line error of every other command, naming key and value
            if kind == "scenario":
                load_scenario({key: v})
            elif kind == "planner":
                planner_config({key: v})
            else:
                config_for("td3", {key: v})
        axes[key] = values
    return axes


#: ``--point`` texts naming the point with no key (the paper's configuration; directory ``default``)
PAPER_POINT = ("paper", "default", "")


def parse_points(items: Iterable[str] | None, option: str = "--point",
                 base_hp: Mapping[str, str] | None = None) -> list[dict[str, str]]:
    """``["paper", "clock=true,terminal=true"]`` -> [{}, {"clock": "true", "terminal": "true"}]; scenario values are
    validated as for ``--grid``, a point's hyperparameters together, over ``base_hp`` (e.g. terminal needs clock)."""
    from risjam.systems.planner import planner_config
    from risjam.systems.td3 import TD3Config, config_for

    bools = {f.name for f in fields(TD3Config) if f.type in (bool, "bool")}
    out: list[dict[str, str]] = []
    for item in items or []:
        text = item.strip()
        point: dict[str, str] = {}
        if text.lower() not in PAPER_POINT:
            for part in text.split(","):
                if "=" not in part:
                    raise RisjamError(f"{option} {item!r}: {part.strip()!r} is not of the form key=value "
                                      "(a point is key=value,key=value or 'paper')")
                key, value = (x.strip() for x in part.split("=", 1))
                if key in point:
                    raise RisjamError(f"{option} {item!r} gives {key!r} twice")
                if not value:
                    raise RisjamError(f"{option} {item!r}: {key!r} has no value")
                if _kind(key) == "scenario":
                    parse_axes([f"{key}={value}"], option)  # the value checks of --grid
                point[key] = value.lower() if key in bools else value
            config_for("td3", {**_settings(base_hp or {}, "hp"), **_settings(point, "hp")})
            planner_config({**_settings(base_hp or {}, "planner"), **_settings(point, "planner")})
        if point in out:
            raise RisjamError(f"{option} {item!r} is given twice")
        out.append(point)
    return out


def points(grid: Mapping[str, list[str]], vary: Mapping[str, list[str]],
           explicit: Sequence[Mapping[str, str]] = ()) -> list[dict[str, str]]:
    """product(grid) x (union over vary keys of their values (others at default) + the explicit points); duplicates
    removed, order kept."""
    overlap = set(grid) & set(vary)
    if overlap:
        raise RisjamError(f"sweep keys {sorted(overlap)} are both in --grid and --vary")
    clash = set(grid) & {k for p in explicit for k in p}
    if clash:
        raise RisjamError(f"sweep keys {sorted(clash)} are both in --grid and --point")
    base = [dict(zip(grid, combo)) for combo in itertools.product(*grid.values())] or [{}]
    singles: list[dict[str, str]] = [] if explicit and not vary else [{}]
    singles += [{k: v} for k, vs in vary.items() for v in vs] + [dict(p) for p in explicit]
    out, seen = [], set()
    for b in base:
        for s in singles:
            p = {**b, **s}
            tag = point_name(p)
            if tag not in seen:
                seen.add(tag)
                out.append(p)
    return out


def point_name(point: Mapping[str, str]) -> str:
    """Directory name of a point: ``key=value,key=value`` in key order, or ``default``."""
    return ",".join(f"{k}={v}" for k, v in sorted(point.items())) or "default"


# ------------------------------------------------------------------------------------------------------------ jobs
def sweep_job(algo: str, n: int, scenario_overrides: dict, hp_overrides: dict, profile: dict,
              durations_s: list[float], run_parent: str) -> str:
    """Train (resuming) and test one (system, point); top-level so that pool workers can run it.  The planner
    (Baseline 3): plan every T (``hp_overrides`` are its settings; cached plans are reused) and test instead."""
    from risjam.protocol.evaluate import evaluate
    from risjam.storage.rundir import mark_complete
    from risjam.systems.training import train
    from risjam.scenario import load_scenario

    prof = Profile(**{**profile, "seeds": tuple(profile["seeds"]), "durations_s": tuple(profile["durations_s"])})
    scenario = load_scenario({"N": n, **scenario_overrides} if algo != "baseline1" and n else scenario_overrides)
    parent = Path(run_parent)
    if _system_kind(algo) == "planner":
        scenario = scenario if n else scenario.replace(ris=False)  # baseline3-N0: the optimal flight without the RIS
        return _planner_job(scenario, hp_overrides, prof, durations_s, parent)
    resumed = (parent / "checkpoints").is_dir()  # a run that an earlier invocation started
    t0 = time.monotonic()
    run = train(algo, scenario, prof, parent.parent, hp_overrides=hp_overrides, resume=True, progress=False,
                run_name=parent.name)
    train_s = time.monotonic() - t0  # this invocation's only, if resumed
    t0 = time.monotonic()
    evaluate(run, durations_s, prof.test_episodes, None, prof.trajectory_episodes, run / "test")
    test_s = time.monotonic() - t0
    atomic_write_text(run / "timing.json", json.dumps({"train_s": train_s, "test_s": test_s, "resumed": resumed,
                                                       "seeds": len(prof.seeds), "episodes": prof.episodes},
                                                      indent=2) + "\n")
    mark_complete(run / "test")
    return str(run)


def _planner_job(scenario, settings: Mapping[str, str], prof: Profile, durations_s: Sequence[float],
                 run_dir: Path) -> str:
    """The planner's job: ``planner_run_dir`` (a plan per T), the test protocol into ``<run>/test``, timing.json."""
    from risjam.protocol.evaluate import evaluate
    from risjam.storage.rundir import mark_complete
    from risjam.systems.planner import planner_config
    from risjam.systems.untrained import planner_run_dir

    cfg = planner_config(settings)
    plan_s: dict[str, float] = {}
    for dur in durations_s:  # one T at a time, to time each plan (a cached plan: the seconds of this look-up)
        t0 = time.monotonic()
        run = planner_run_dir(scenario, run_dir.parent, [dur], cfg, name=run_dir.name)
        plan_s[f"{dur:g}"] = time.monotonic() - t0
    t0 = time.monotonic()
    evaluate(run, durations_s, prof.test_episodes, None, prof.trajectory_episodes, run / "test")
    test_s = time.monotonic() - t0
    mark_complete(run / "test")
    atomic_write_text(run / "timing.json", json.dumps({"plan_s": plan_s, "test_s": test_s,
                                                       "test_episodes": prof.test_episodes}, indent=2) + "\n")
    return str(run)


def parse_systems(text: str) -> list[tuple[str, int]]:
    """``"td3-N20,baseline1-N0"`` -> [("td3", 20), ("baseline1", 0)]; the planner is ``baseline3-N<n>`` (N = 0:
    without the RIS)."""
    from risjam.systems.registry import PLANNED
    from risjam.systems.training import ALGOS

    out = []
    known = [*ALGOS, *PLANNED]
    for name in (s.strip() for s in text.split(",") if s.strip()):
        algo, _, n = name.rpartition("-N")
        no_ris = ("baseline1",) + tuple(PLANNED)  # the planner plans N = 0 too (baseline3-N0: Baseline 1's physics)
        if (algo not in known or not n.isdigit() or (algo == "baseline1" and n != "0")
                or (n == "0" and algo not in no_ris)):
            raise RisjamError(f"unknown system {name!r}: expected <algo>-N<n> with algo in {known} "
                              "(baseline1-N0 has no RIS; baseline3-N0 is the planner without it)")
        if n != "0":
            from risjam.scenario import load_scenario

            load_scenario(N=int(n))  # N must be a valid array size
        out.append((algo, int(n)))
    if not out:
        raise RisjamError("--systems is empty")
    return out


def system_name(algo: str, n: int) -> str:
    return f"{algo}-N{n}"


def run_sweep_grid(systems: Sequence[tuple[str, int]], grid: Mapping[str, list[str]],
                   vary: Mapping[str, list[str]], profile: Profile, out: str | Path,
                   durations_s: Sequence[float] = (30.0,), scenario_overrides: Mapping[str, str] | None = None,
                   hp_overrides: Mapping[str, str] | None = None, executor: str = "local",
                   address: str | None = None, max_workers: int | None = None,
                   echo: Callable[[str], None] = print,
                   explicit_points: Sequence[Mapping[str, str]] = ()) -> pd.DataFrame:
    """Run every (system, point) not yet complete, then gather ``out/sweep.csv``; returns that table."""
    from risjam.orchestration.executors import Job, run_sweep

    out = Path(out)
    base_sc, base_hp = dict(scenario_overrides or {}), dict(hp_overrides or {})
    if not durations_s or any(t <= 0 for t in durations_s):
        raise RisjamError("sweep needs positive test durations")
    prof = profile.replace(durations_s=tuple(float(t) for t in durations_s))
    pts = points(grid, vary, explicit_points)
    jobs = []
    for p in pts:
        sc = {**base_sc, **{k: v for k, v in p.items() if _kind(k) == "scenario"}}
        for algo, n in systems:
            kind = _system_kind(algo)
            other = {k for k in p if _kind(k) in ("hp", "planner") and _kind(k) != kind}
            if other:
                continue  # TD3 keys cannot change the planner, planner keys no learner
            hp = {**_settings(base_hp, kind), **{k: v for k, v in p.items() if _kind(k) == kind}}
            if n == 0 and p and set(p) - set(grid) and set(p) - set(grid) <= RIS_ONLY_KEYS:
                continue  # a --vary point of RIS-only keys cannot change a system without RIS
            run_parent = out / "runs" / system_name(algo, n) / point_name(p)
            jobs.append(Job(name=f"{system_name(algo, n)}/{point_name(p)}", fn=sweep_job,
                            kwargs={"algo": algo, "n": n, "scenario_overrides": sc, "hp_overrides": hp,
                                    "profile": prof.to_dict(), "durations_s": list(prof.durations_s),
                                    "run_parent": str(run_parent)},
                            run_dir=run_parent / "test"))
    spec = {"systems": [system_name(a, n) for a, n in systems], "grid": dict(grid), "vary": dict(vary),
            "points": [point_name(p) for p in explicit_points], "profile": prof.to_dict(), "scenario_overrides": base_sc, "hp_overrides": base_hp}
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "sweep_config.json", json.dumps(spec, indent=2) + "\n")
    start, done = time.monotonic(), [0]

    def on_event(kind: str, name: str, detail: Any = None) -> None:
        if kind in ("completed", "skipped", "failed"):
            done[0] += 1
        echo(f"[{done[0]}/{len(jobs)} {time.monotonic() - start:7.1f}s] {name} {kind}{': ' + detail if detail else ''}")

    echo(f"sweep: {len(pts)} points x {len(systems)} systems, seeds {list(prof.seeds)}, "
         f"{prof.episodes} episodes -> {out}")
    report = run_sweep(jobs, executor=executor, max_workers=max_workers, address=address, on_event=on_event)
    point_keys = [k for p in explicit_points for k in p if k not in vary]
    table = summarise(out, list(grid), [*vary, *dict.fromkeys(point_keys)])
    echo(f"sweep finished in {time.monotonic() - start:.1f} s; {len(table)} rows in {out / SWEEP_CSV}")
    if report.failed:
        raise RisjamError("failed sweep points: " + "; ".join(f"{k}: {v}" for k, v in report.failed.items()))
    return table


# ---------------------------------------------------------------------------------------------------------- gather
def _recorded_value(config: Mapping[str, Any], key: str) -> str:
    """The value a run used for a swept key, as text (scenario, alias N, hyperparameter or planner setting)."""
    from risjam.systems.td3 import LEARNER_OPTIONS

    sc, hp, planned = config["scenario"], config.get("hyperparameters", {}), "planner" in config
    if key == "N":
        return str(int(sc["n_x"]) * int(sc["n_y"]))
    if key in sc:
        value = sc[key]
    elif (_kind(key) == "planner") != planned:
        return "n.a."  # a planner setting of a learned run, a TD3 key of the planner's (mixed sweeps)
    elif planned:  # the planner's settings, defaults filled in (legacy ones unrecorded)
        from risjam.systems.planner import recorded_planner_config

        value = getattr(recorded_planner_config(config["planner"]), key)
    else:
        value = hp[key] if key in hp else LEARNER_OPTIONS[key]  # options at default: not written
    return str(value).lower() if isinstance(value, bool) else str(value)


def _name_keys(name: str) -> list[str]:
    """The keys in a point's directory name (``default``: none)."""
    return [] if name == "default" else [part.split("=", 1)[0] for part in name.split(",") if "=" in part]


def summarise(out: str | Path, grid_keys: Sequence[str], vary_keys: Sequence[str] = ()) -> pd.DataFrame:
    """Summarise every complete run under ``out/runs`` (:func:`risjam.storage.gather.gather`) into
    ``out/sweep.csv`` (atomically) and return it.

    Columns: ``grid_keys``, ``vary_keys`` and every other key named by a complete run's point (an earlier invocation's
    ``--point``/``--vary``).  ``varied`` is the run's point keys outside ``grid_keys`` ("none" if none; joined by
    "+" for an explicit point of several keys, e.g. ``clock+terminal``)."""
    from risjam.storage.gather import gather

    out = Path(out)
    found = gather([out / "runs"], complete_only=True) if (out / "runs").is_dir() else []
    keys = list(dict.fromkeys([*grid_keys, *vary_keys, *(k for g in found for k in _name_keys(g.path.name))]))
    table = sweep_table(keys)
    rows = []
    for gathered in found:
        run, config = gathered.path, gathered.config
        eps = read_table(gathered.test_dir / "episodes.csv", TEST_EPISODES)
        values = {k: _recorded_value(config, k) for k in keys}
        varied = ["+".join(k for k in _name_keys(run.name) if k not in grid_keys)]
        algo = config["algo"]  # the algorithm: a phase_bits point is a point, not another system (td3-b1)
        for (n, seed, dur), g in eps.groupby(["n_elements", "seed", "duration_s"]):
            rows.append({**values, "point": run.name, "varied": varied[0] or "none", "algo": algo,
                         "n_elements": n, "seed": seed, "duration_s": dur,
                         "episodes": len(g), "mean_rate": g.mean_rate.mean(),
                         "final_distance": float(np.median(g.final_distance)),
                         "mean_final_distance": g.final_distance.mean(), "reached": g.reached.mean(),
                         "train_episodes": int(config.get("profile", {}).get("episodes", 0)),  # planner: 0
                         "goal_radius_m": float(config["scenario"]["goal_radius_m"])})
    df = pd.DataFrame(rows, columns=list(table.columns))
    write_table(df, out / SWEEP_CSV, table)
    return read_sweep(out / SWEEP_CSV)


# -------------------------------------------------------------------------------------------------------- analysis
def calibrate(sweep: pd.DataFrame, key: str, algo: str = "td3", n_elements: int = 20, duration_s: float = 30.0,
              min_seeds: int = 2) -> tuple[str | None, pd.DataFrame]:
    """The smallest value of ``key`` at which at least ``min_seeds`` seeds of the system end, in the median over the
    test episodes at T = ``duration_s``, within the goal radius (eq. 1b); None if no value does.  Also returns the
    per-value table (seeds reaching, seeds, median distances) the decision rests on."""
    df = sweep[(sweep.algo == algo) & (sweep.n_elements == n_elements) & np.isclose(sweep.duration_s, duration_s)]
    if df.empty:
        raise RisjamError(f"no sweep rows for {algo}-N{n_elements} at T = {duration_s:g} s")
    rows = []
    for value, g in df.groupby(key):
        ok = g.final_distance <= g.goal_radius_m
        rows.append({key: value, "seeds": len(g), "seeds_within_radius": int(ok.sum()),
                     "median_distances_m": " / ".join(f"{d:.1f}" for d in g.sort_values("seed").final_distance),
                     "median_over_seeds_m": float(np.median(g.final_distance)),
                     "mean_rate": float(g.mean_rate.mean()), "meets_rule": bool(ok.sum() >= min_seeds)})
    table = pd.DataFrame(rows)
    table = table.iloc[np.argsort(table[key].astype(float).to_numpy())].reset_index(drop=True)
    passing = table[table.meets_rule]
    return (None if passing.empty else str(passing[key].iloc[0])), table


def closest(table: pd.DataFrame, key: str) -> str:
    """The fallback when no value meets the rule: the value whose median over seeds of the finishing distance is
    smallest (ties: the smaller value), i.e. the one that comes nearest to (1b) for a typical seed."""
    order = np.lexsort((table[key].astype(float).to_numpy(), table.median_over_seeds_m.to_numpy()))
    return str(table[key].iloc[order[0]])


def choice_effects(sweep: pd.DataFrame, duration_s: float = 30.0, level: float = 0.95) -> pd.DataFrame:
    """Per system and ``--vary`` point: the change of mean rate and median finishing distance against the default
    point, difference of seed means with a Welch t interval (seeds are independent training runs at each point, so
    they are not paired)."""
    from scipy import stats

    from risjam.storage.schema import SWEEP_METRICS

    df = sweep[np.isclose(sweep.duration_s, duration_s)]
    keys = [c for c in df.columns if c not in SWEEP_METRICS]
    base = df[df.varied == "none"]
    rows = []
    for (point, varied, algo, n), g in df[df.varied != "none"].groupby(["point", "varied", "algo", "n_elements"]):
        vkeys = varied.split("+")  # an explicit point may set several keys
        same = np.ones(len(base), dtype=bool)
        for k in keys:
            if k not in vkeys:  # the default point with the same --grid values
                same &= (base[k] == g[k].iloc[0]).to_numpy()
        b = base[same & (base.algo == algo).to_numpy() & (base.n_elements == n).to_numpy()]
        if b.empty:
            continue
        grid = "".join(f", {k}={g[k].iloc[0]}" for k in keys if k not in vkeys and base[k].nunique() > 1)
        row = {"system": system_name(algo, int(n)) + grid, "key": varied,
               "value": ",".join(str(g[k].iloc[0]) for k in vkeys),
               "default": ",".join(str(b[k].iloc[0]) for k in vkeys), "seeds": len(g)}
        for metric, name in (("mean_rate", "rate"), ("final_distance", "distance")):
            x, y = g[metric].to_numpy(float), b[metric].to_numpy(float)
            d = x.mean() - y.mean()
            vx, vy = x.var(ddof=1) / x.size, y.var(ddof=1) / y.size
            dof = (vx + vy) ** 2 / (vx**2 / (x.size - 1) + vy**2 / (y.size - 1)) if vx + vy > 0 else np.inf
            half = float(stats.t.ppf(0.5 + level / 2, dof) * np.sqrt(vx + vy)) if vx + vy > 0 else 0.0
            row.update({f"{name}_default": y.mean(), f"{name}": x.mean(), f"d_{name}": d,
                        f"d_{name}_lo": d - half, f"d_{name}_hi": d + half})
        rows.append(row)
    return pd.DataFrame(rows)


def _main(argv: Sequence[str] | None = None) -> None:
    """``python -m risjam.orchestration.sweep DIR [--calibrate KEY]``: the markdown tables of a sweep (REPORT input)."""
    import argparse

    ap = argparse.ArgumentParser(description=_main.__doc__)
    ap.add_argument("sweep_dir", type=Path)
    ap.add_argument("--calibrate", help="print the calibration rule's table for this --grid key")
    args = ap.parse_args(argv)
    from risjam.stats.markdown import markdown_table

    df = read_sweep(args.sweep_dir / SWEEP_CSV)
    if args.calibrate:
        value, table = calibrate(df, args.calibrate)
        print(markdown_table(table, ".2f"))
        print(f"\nsmallest {args.calibrate} meeting the rule: {value}")
        if value is None:
            print(f"no value meets it; closest (smallest median over seeds of the finishing distance): "
                  f"{args.calibrate} = {closest(table, args.calibrate)}")
    effects = choice_effects(df)
    if not effects.empty:
        print(markdown_table(effects, ".2f"))


if __name__ == "__main__":  # pragma: no cover
    _main()
