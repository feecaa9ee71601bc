"""Beyond the paper (Fig 16): which results survive a physically bounded channel model.

The paper's model is not valid where its optimum is earned (README "Physical-model bounds"): the planar-wavefront
R-U response needs d_RU >~ 2D²/λ (8.2 m for 5 x 4, 17.7 m for 5 x 8 at ≈ 755 MHz), no transceiver gets past an SINR
of about 1/(2κ²) for an EVM κ, and σ² = -169 dBm reads as a density (-174 dBm/Hz + 5 dB noise figure).
:func:`run_validity` re-tests every complete run of a results directory (its final policy, reference flight or plan:
nothing is re-trained) under each bound of :data:`BOUNDS` alone and under all of them together (model ``all``):

* ``distance``: ``ris_min_distance_m`` = 10 m (inside 10 m the R-U link is evaluated at 10 m on the same ray);
* ``evm``: ``evm`` = 0.08 (3GPP TS 38.104's 64-QAM EVM at both ends; SINR ceiling 18.9 dB);
* ``noise``: ``noise_dbm`` = -109 (σ² over 1 MHz);
* and each named scenario preset of :data:`PRESET_MODELS` as a model of its own (not part of ``all``): ``validated``
  (``risjam/presets/validated.toml``) also bounds the B-U and J-U links at 10 m, keeps a 5 m altitude floor, and is
  the model whose re-planned Baseline 3 the learners' gap is measured against under the validated model.

Order of events: every bounded scenario is built first (a bad bound is an error before any rollout); then per run and
model the run's flight is flown on the test episodes ``(TEST_STREAM, e)`` of the test protocol (common random
numbers: the rows pair with ``test_episodes``, which is the paper-model side, so it is not flown again here) at
T = ``duration_s``; under ``all``, also at every ``grid_durations`` for the systems in ``grid_algos`` (those the
paper's claims compare), so that every test-time claim can be re-decided under the bounded model
(``risjam.stats.validity``).  Baseline 3 enters twice:

* ``plan = committed``: its committed plan (made for the paper's model) flown under the bound: what that plan is worth
  when the model is bounded.
* ``plan = replanned``: planned again for the bounded model with the run's recorded planner settings, at T =
  ``duration_s``: the optimum of that model, against which the learners' optimality gap is measured.  Each re-plan
  is a planner run directory ``<out>/validity/<run>-<model>/`` (config.json with the bounded scenario, ``plans/``), so a
  second call reuses it.  The committed run's own plan cache is never written: its plan is read for the paper's
  model only.

Writes ``out/beyond_validity.csv`` (schema ``risjam.storage.schema.BEYOND_VALIDITY``) and its ``.json``.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any, Mapping, Sequence

from risjam.errors import RisjamError
from risjam.protocol.beyond import (DURATION_S, EPISODES, Run, check_common, episode_rows, find_runs, flight_policy_of,
                                    fly, standard_sim, write_experiment)
from risjam.scenario import Scenario, scenario_for_test
from risjam.storage.schema import BEYOND_VALIDITY

#: each physical bound of Fig 16 as scenario keys (module docstring); model ``all`` applies them together
BOUNDS: dict[str, dict[str, float]] = {
    "distance": {"ris_min_distance_m": 10.0},
    "evm": {"evm": 0.08},
    "noise": {"noise_dbm": -109.0},
}
ALL = "all"
#: shipped scenario presets flown as models of their own, each with the preset's keys (``scenario.preset_overrides``)
PRESET_MODELS: tuple[str, ...] = ("validated",)
#: the mission durations of the paper's protocol: model ``all`` is flown at each (for :data:`GRID_ALGOS`)
GRID_DURATIONS: tuple[float, ...] = (5.0, 10.0, 15.0, 20.0, 25.0, 30.0, 35.0, 40.0)
#: the systems the paper's claims compare (``risjam.stats.claims``: TD3, DDPG, Baselines 1 and 2, the co-phased flight)
GRID_ALGOS: tuple[str, ...] = ("td3", "ddpg", "baseline1", "baseline2", "straight-cophase")
PLANNER = "baseline3"
REPLAN_DIR = "validity"


def models(bounds: Mapping[str, Mapping[str, float]] = BOUNDS, presets: Sequence[str] = ()
           ) -> dict[str, dict[str, Any]]:
    """Model name -> scenario keys: each bound alone, then ``all`` (their union), then each preset of ``presets``
    (its file's keys; ``all`` does not include them)."""
    from risjam.scenario import preset_overrides

    out = {name: dict(keys) for name, keys in bounds.items()}
    if ALL in out:
        raise RisjamError(f"a bound may not be named {ALL!r} (the name of all bounds together)")
    out[ALL] = {k: v for keys in bounds.values() for k, v in keys.items()}
    for name in presets:
        if name in out:
            raise RisjamError(f"preset model {name!r} has the name of a bound")
        keys = preset_overrides(name)
        if not keys:
            raise RisjamError(f"preset {name!r} sets no scenario key: it is the paper's model, not a bounded one")
        out[name] = keys
    return out


def bounded(sc: Scenario, keys: Mapping[str, float]) -> Scenario:
    """``sc`` under a bounded model (its scenario keys replaced; validated by the scenario)."""
    return sc.replace(**dict(keys))


def _committed_plan(run: Run, sc_paper: Scenario):
    """The committed plan of a Baseline 3 run for the mission of ``sc_paper`` (the paper's model, as recorded)."""
    from risjam.systems.untrained import cached_plan

    return cached_plan(sc_paper, run.path)


def _replan(run: Run, sc_bounded: Scenario, model: str, out: Path, log=None):
    """Baseline 3 planned for ``sc_bounded`` with the run's recorded planner settings, cached in its own run
    directory ``<out>/validity/<run>-<model>``."""
    from risjam.storage.rundir import read_config
    from risjam.systems.planner import recorded_planner_config
    from risjam.systems.untrained import cached_plan, planner_run_dir

    cfg = recorded_planner_config(read_config(run.path).get("planner", {}))
    where = planner_run_dir(sc_bounded, out / REPLAN_DIR, [sc_bounded.horizon_s], cfg,
                            name=f"{run.path.name}-{model}", log=log)
    return cached_plan(sc_bounded, where, cfg)


def _planned_flight(plan, sc: Scenario):
    from risjam.systems.registry import flight_policy

    return flight_policy(PLANNER, sc, plan.accelerations)


def run_validity(source, out: str | Path, bounds: Mapping[str, Mapping[str, float]] = BOUNDS,
                 episodes: int = EPISODES, duration_s: float = DURATION_S,
                 grid_durations: Sequence[float] = GRID_DURATIONS, grid_algos: Sequence[str] = GRID_ALGOS,
                 replan: bool = True, presets: Sequence[str] = PRESET_MODELS, inputs: Mapping[str, Any] | None = None,
                 extend: bool = False, log=None) -> Path:
    """Fig 16's data (module docstring): every complete run of ``source`` under each bound, all bounds and each
    preset of ``presets`` at T = ``duration_s``, under all bounds at each of ``grid_durations`` for ``grid_algos``,
    and Baseline 3 re-planned for each model (``replan``); writes ``out/beyond_validity.csv``.

    ``extend``: keep the rows of an existing ``out/beyond_validity.csv`` and fly only the cases it lacks (a model
    it does not have, a run whose seeds it does not have), e.g. a new preset or more seeds of a system.  Refused
    when its settings (episodes, T, grid, a common model's keys) differ from these.  The rows of a case are the
    same whether flown now or then (same episodes, same machine); the runs must be the ones it was made from.  With
    no new run the table keeps its ``inputs`` record (reproduce-all's, which names the runs and settings only)."""
    t0, cpu0 = time.perf_counter(), time.process_time()
    check_common(episodes, duration_s)
    if not bounds:
        raise RisjamError("give at least one bound")
    grid = sorted({float(t) for t in grid_durations} - {float(duration_s)})
    for t in grid:
        check_common(episodes, t)
    runs = find_runs(source)
    if not runs:
        raise RisjamError(f"{source}: no complete run to test")
    out = Path(out)
    named = models(bounds, presets)
    cases = []  # (run, model, T, paper scenario, bounded scenario), all built before any rollout
    for run in runs:
        for model, keys in named.items():
            for t in [float(duration_s), *(grid if model == ALL and run.system in grid_algos else [])]:
                sc = scenario_for_test(run.scenario, t)
                cases.append((run, model, t, sc, bounded(sc, keys)))
    old, old_meta = _extendable(out, named, episodes, duration_s, grid, grid_algos, replan) if extend else (None, {})
    seeds_of = {run.path: _flown_seeds(run) for run in runs} if old is not None else {}
    rows = []
    for run, model, t, sc_paper, sc in cases:
        if old is not None:
            had = _had(old, run, seeds_of[run.path], model, t, replan and t == float(duration_s))
            if had is not None:
                rows.append(had)
                continue
        cols = dict(algo=run.system, n_elements=run.n_elements, model=model, ris_min_distance_m=sc.ris_min_distance_m,
                    evm=sc.evm, noise_dbm=sc.noise_dbm, duration_s=t)
        if run.algo == PLANNER:
            flights = [("committed", _committed_plan(run, sc_paper))]
            if replan and t == float(duration_s):
                flights.append(("replanned", _replan(run, sc, model, out, log)))
            for plan_name, plan in flights:
                per = fly(_planned_flight(plan, sc), standard_sim(run.algo, sc), episodes)
                rows.append(episode_rows((0,), per, plan=plan_name, **cols))
            continue
        policy = flight_policy_of(run, sc)
        per = fly(policy, standard_sim(run.algo, sc, clock=bool(getattr(policy, "clock", False))), episodes)
        rows.append(episode_rows(policy.seeds, per, plan="committed", **cols))
        if log:
            log(f"{run.path.name} {model} T={t:g}s: {per['mean_rate'].mean():.3f} bit/s/Hz")
    paths = [str(r.path.resolve()) for r in runs]
    if old is not None:  # the old table's runs (recorded relative to out's parent), then the new ones
        before = [str((out.resolve().parent / r).resolve()) for r in old_meta.get("runs", [])]
        if inputs is None and set(paths) <= set(before):  # no new run: reproduce-all's record of the inputs holds
            inputs = old_meta.get("inputs")
        paths = before + [p for p in paths if p not in before]
        named = {**old_meta.get("models", {}), **named}
    meta = {"runs": paths, "models": named, "episodes": episodes, "duration_s": duration_s,
            "grid_durations": grid, "grid_algos": list(grid_algos), "replan": bool(replan)}
    return write_experiment(rows, out, BEYOND_VALIDITY, meta, t0, cpu0, inputs)


def extendable(out: str | Path, episodes: int = EPISODES, duration_s: float = DURATION_S,
               grid_durations: Sequence[float] = GRID_DURATIONS, grid_algos: Sequence[str] = GRID_ALGOS,
               replan: bool = True, bounds: Mapping[str, Mapping[str, float]] = BOUNDS,
               presets: Sequence[str] = PRESET_MODELS) -> bool:
    """Whether :func:`run_validity` with these settings may ``extend`` the table in ``out`` (reproduce-all then
    flies only the cases it lacks, e.g. runs that add seeds); False without a table or with other settings."""
    grid = sorted({float(t) for t in grid_durations} - {float(duration_s)})
    try:  # the record only: the table itself is read once, by run_validity
        return _extension_record(Path(out), models(bounds, presets), episodes, duration_s, grid, grid_algos,
                                 replan) is not None
    except RisjamError:
        return False


def _extendable(out: Path, named: Mapping[str, Mapping[str, Any]], episodes: int, duration_s: float,
                grid: Sequence[float], grid_algos: Sequence[str], replan: bool) -> tuple[Any, dict[str, Any]]:
    """The rows and record of ``out/beyond_validity.csv`` if these settings may extend it (None, {}: no table)."""
    from risjam.storage.schema import read_table

    meta = _extension_record(out, named, episodes, duration_s, grid, grid_algos, replan)
    if meta is None:
        return None, {}
    return read_table(out / f"{BEYOND_VALIDITY.name}.csv", BEYOND_VALIDITY), meta


def _extension_record(out: Path, named: Mapping[str, Mapping[str, Any]], episodes: int, duration_s: float,
                      grid: Sequence[float], grid_algos: Sequence[str], replan: bool) -> dict[str, Any] | None:
    """The record of ``out/beyond_validity.csv`` if these settings may extend it (None: no table); RisjamError
    naming the setting that differs."""
    import json

    from risjam.storage.schema import has_table

    table, record = out / f"{BEYOND_VALIDITY.name}.csv", out / f"{BEYOND_VALIDITY.name}.json"
    if not has_table(table):
        return None
    try:
        meta = json.loads(record.read_text())
    except (OSError, ValueError):
        raise RisjamError(f"--extend: {record} is missing or unreadable, so {table.name} cannot be extended") from None
    want = {"episodes": episodes, "duration_s": duration_s, "grid_durations": list(grid),
            "grid_algos": list(grid_algos), "replan": bool(replan)}
    for key, value in want.items():
        if meta.get(key) != value:
            raise RisjamError(f"--extend: {table.name} was made with {key} = {meta.get(key)}, not {value}")
    for model, keys in meta.get("models", {}).items():
        if model in named and dict(named[model]) != keys:
            raise RisjamError(f"--extend: model {model!r} was {keys} in {table.name}, not {dict(named[model])}")
    return meta


def _flown_seeds(run: Run) -> set[int]:
    """The seeds of a run's rows: a learned run's seeds; a plan or a reference flies one flight, recorded as seed 0."""
    from risjam.storage.rundir import read_config

    return {0} if run.algo == PLANNER else set(read_config(run.path).get("profile", {}).get("seeds") or [0])


def _had(old, run: Run, seeds: set[int], model: str, t: float, replanned: bool):
    """The rows of ``old`` for this case (run's system, model, T, every one of ``seeds``; for Baseline 3 its
    committed plan and, if ``replanned``, its re-plan), or None if any of them is missing."""
    import numpy as np

    rows = old[(old["algo"] == run.system) & (old["n_elements"] == run.n_elements) & (old["model"] == model)
               & np.isclose(old["duration_s"], t) & old["seed"].isin(seeds)]
    plans = {"committed", "replanned"} if run.algo == PLANNER and replanned else {"committed"}
    if rows.empty or set(rows["plan"]) != plans or \
            any(set(g["seed"]) != seeds for _, g in rows.groupby("plan")):
        return None
    return rows
