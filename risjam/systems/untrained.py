"""Run directories of the systems that are not trained: the reference flights and the planner (Baseline 3).

The planner and the references compute policies and plans; this module gives them their files:

* :func:`reference_run`: ``<out>/<algo>-N<n>/`` with ``config.json`` (algo, n_elements, obs/act dims, scenario,
  description, provenance) and ``DONE`` (nothing to train);
* :func:`planner_run_dir`: ``<out>/baseline3-N<n>/`` (or ``<label>-N<n>/``; N = 0 without a RIS) with ``config.json`` (algo,
  n_elements, scenario, planner settings, the label if any, provenance), ``plans/T<T>.npz`` for the given
  durations (:func:`cached_plan`) and ``DONE``; ``risjam.protocol.evaluate.planner_run`` adds the test protocol
  (``risjam baseline planner``);
* :func:`flight_policy`: the fresh flight policy of a non-learned run for one test rollout (the planner's from its
  plan cache: a cached plan whose scenario and settings match is reused, otherwise it plans and caches).

``evaluate`` then runs the test protocol on these directories like on any trained run.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from risjam.storage.atomic import atomic_write_bytes, ensure_writable_dir
from risjam.errors import RisjamError
from risjam.storage.rundir import mark_complete, write_config
from risjam.scenario import Scenario

PLANS_DIR = "plans"
Log = Callable[[str], None]


# ----------------------------------------------------------------------------------------------------- references
def reference_run(algo: str, scenario: Scenario, out_dir: str | Path, name: str | None = None) -> Path:
    """Create (or re-create identically) the run directory ``<out_dir>/<algo>-N<n>`` of a reference; returns it."""
    from risjam.systems.references import ALGOS, DESCRIPTIONS
    from risjam.sim.batch import OBS_DIM

    if algo not in ALGOS:
        raise RisjamError(f"unknown reference {algo!r}; choose one of {', '.join(ALGOS)}")
    if not scenario.ris:
        raise RisjamError(f"reference {algo!r} needs a scenario with a RIS (ris = true)")
    n = scenario.n_elements
    run = ensure_writable_dir(Path(out_dir) / (name or f"{algo}-N{n}"))
    act_dim = n + 3 if algo == "straight" else 3
    write_config(run, {"algo": algo, "n_elements": n, "obs_dim": OBS_DIM, "act_dim": act_dim,
                       "scenario": scenario.to_dict(), "reference": DESCRIPTIONS[algo]})
    mark_complete(run)
    return run


# ----------------------------------------------------------------------------------------------------- the planner
def _read_run_config(run_dir: Path) -> dict[str, Any]:
    try:
        return json.loads((Path(run_dir) / "config.json").read_text())
    except (OSError, json.JSONDecodeError):
        return {}


def plan_path(run_dir: Path, sc: Scenario, nominal_jammer: Sequence[float] | None = None) -> Path:
    """``plans/T<T>.npz`` (``T<T>-J<x>_<y>.npz`` if the jammer is not at ``nominal_jammer``)."""
    name = f"T{sc.horizon_s:g}"
    if nominal_jammer is not None and not np.allclose(sc.q_jammer, nominal_jammer):
        name += f"-J{sc.q_jammer[0]:g}_{sc.q_jammer[1]:g}"
    return Path(run_dir) / PLANS_DIR / f"{name}.npz"


def load_plan(path: Path):
    """The :class:`~risjam.systems.planner.Plan` stored at ``path``."""
    from risjam.systems.planner import Plan

    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise RisjamError(f"cannot read plan file {path}: {exc.strerror or exc}") from None
    return Plan.from_bytes(data, str(path))


def cached_plan(sc: Scenario, run_dir: Path, cfg=None, log: Log | None = None):
    """The run's plan for the mission of scenario ``sc`` (made for ``planner.planning_scenario(sc)``): loaded if
    cached for the same scenario and settings, else planned and cached.  ``cfg``: default the run's recorded one."""
    from risjam.systems.planner import plan, planning_scenario, recorded_planner_config

    config = _read_run_config(run_dir)
    if cfg is None:
        cfg = recorded_planner_config(config.get("planner", {}))
    from risjam.systems.planner import LEARNED_START

    sc = planning_scenario(sc)
    path = plan_path(run_dir, sc, config.get("scenario", {}).get("q_jammer"))
    if path.is_file():
        p = load_plan(path)
        if p.scenario == sc.to_dict() and p.planner == cfg.to_dict():
            return p
    learned = (learned_start(sc, cfg.learned_from, cfg.gamma, cfg.reward_options(sc.zeta))
               if LEARNED_START in cfg.starts else None)
    p = plan(sc, cfg, log, learned=learned)
    atomic_write_bytes(path, p.to_bytes())
    return p


#: scenario keys a committed flight must share with the planned mission to be its start (the geometry, the
#: mobility model and ζ; the replay check in :func:`learned_start` catches the rest)
_FLIGHT_KEYS = ("q_start", "q_goal", "v_min", "v_max", "a_max", "pitch_max_deg", "v_start_speed", "v_start_heading",
                "z_min_m", "envelope_rule", "zeta", "start_jitter_m", "test_slots")


def learned_flights(sc: Scenario, results: str | Path, gamma: float, options=None) -> "pd.DataFrame":
    """Every committed learned flight (systems ``registry.LEARNED``) of ``results`` (its ``gathered.json``, else
    every run beneath it) at the mission's T and the nominal jammer: one row per (run, seed, episode) with its
    return from q_0 of eq-reward, or of the reward ``options`` (``batch.RewardOptions``, e.g. the planner's
    ``PlannerConfig.reward_options``; None: eq-reward), by ``planner_solver.discounted_return`` at γ = ``gamma``,
    and, in ``positions``, its q_1..q_{T_w} (T_w, 3).  Runs whose scenario differs from ``sc`` in
    :data:`_FLIGHT_KEYS` are left out."""
    import pandas as pd

    from risjam.scenario import scenario_from_record
    from risjam.sim.batch import PAPER_REWARD
    from risjam.storage.gather import gather, indexed_runs, tables
    from risjam.systems.planner_solver import discounted_return
    from risjam.systems.registry import LEARNED

    options = PAPER_REWARD if options is None else options
    results = Path(results)
    if not results.is_dir():
        raise RisjamError(f"planner start 'learned': no results directory {results} (--hp learned_from=DIR)")
    runs = indexed_runs(results)
    runs = [r for r in (gather([results]) if runs is None else runs)
            if r.test_dir is not None and r.config.get("algo") in LEARNED]
    want = sc.to_dict()
    rows = []
    for run in runs:
        trained = scenario_from_record(run.config["scenario"]).to_dict()
        if any(trained.get(k) != want.get(k) for k in _FLIGHT_KEYS):
            continue
        steps = tables([run], names=("test_steps",))["test_steps"]
        steps = steps[steps["nominal"].astype(bool) & np.isclose(steps["duration_s"], sc.horizon_s)]
        for (algo, n, seed, ep), f in steps.groupby(["algo", "n_elements", "seed", "episode"], sort=True):
            if len(f) != sc.n_steps:
                continue
            f = f.sort_values("t")
            q = f[["x", "y", "z"]].to_numpy(float)
            ret = float(discounted_return(f["rate"].to_numpy(float), q, sc, gamma, options=options))
            rows.append({"run": run.path.name, "algo": algo, "n_elements": int(n), "seed": int(seed),
                         "episode": int(ep), "episode_return": ret, "positions": q})
    return pd.DataFrame(rows, columns=["run", "algo", "n_elements", "seed", "episode", "episode_return", "positions"])


REPLAY_TOL_M = 0.05  # a learned start's replay against its committed positions (learned_start)


def learned_start(sc: Scenario, results: str | Path, gamma: float, options=None) -> tuple[np.ndarray, dict[str, Any]]:
    """The planner's start ``learned``: the committed learned flight of ``results`` with the largest return of
    eq-reward, or of the reward ``options`` (the planner's objective; :func:`learned_flights`), at γ = ``gamma``, as
    its accelerations reconstructed from its positions (``planner.accelerations_from_positions``), and what it is
    (recorded in the plan).  Checked: their replay through ``mobility.step`` reproduces the positions within
    :data:`REPLAY_TOL_M` (the CSV's 10 significant digits, ~1e-7 m, pass undamped into the inverted velocities: 4 mm
    after 300 slots measured; a start needs no more)."""
    from risjam.systems.planner import accelerations_from_positions, replay_mobility

    flights = learned_flights(sc, results, gamma, options)
    if flights.empty:
        raise RisjamError(f"planner start 'learned': no committed learned flight at T = {sc.horizon_s:g} s in "
                          f"{results} (--hp learned_from=DIR, or --hp starts without 'learned')")
    best = flights.loc[flights["episode_return"].idxmax()]
    acc = accelerations_from_positions(sc, best["positions"])
    q, _, _ = replay_mobility(sc, np.clip(acc, -sc.a_max, sc.a_max))
    err = float(np.abs(q - best["positions"]).max())
    if err > REPLAY_TOL_M:
        raise RisjamError(f"planner start 'learned': the flight of {best['run']} seed {best['seed']} does not replay "
                          f"through the mobility model ({err:.2g} m off)")
    info = {"flight": f"{best['algo']} N={best['n_elements']} seed {best['seed']} episode {best['episode']}",
            "run": str(best["run"]), "committed_return": float(best["episode_return"]), "replay_error_m": err}
    return acc, info


def planned_elements(scenario: Scenario) -> int:
    """N of the planned system: N_x N_y with a RIS, 0 without (``ris = false``, Baseline 1's physics), as the run
    directory's name (``baseline3-N0``) and the tables' ``n_elements`` record it."""
    return scenario.n_elements if scenario.ris else 0


def planner_run_dir(scenario: Scenario, out_dir: str | Path, durations_s: Sequence[float], cfg=None,
                    name: str | None = None, log: Log | None = None, label: str | None = None) -> Path:
    """Write ``<out>/<name or baseline3-N<N>>/`` (config.json, a plan per duration, DONE) and return it; no test.
    ``label``: recorded in config.json, it names the system in the test tables (as a trained run's ``--label``).
    A scenario without a RIS (``ris = false``) is planned as N = 0 (``planner`` module docstring)."""
    import torch

    from risjam.systems.planner import ALGO, PlannerConfig
    from risjam.scenario import scenario_for_test

    torch.set_num_threads(1)
    cfg = cfg or PlannerConfig()
    if not durations_s or any(not t > 0 for t in durations_s):
        raise RisjamError("the planner needs positive durations")
    n = planned_elements(scenario)
    run_dir = ensure_writable_dir(Path(out_dir) / (name or f"{ALGO}-N{n}"))
    config = {"algo": ALGO, "n_elements": n, "scenario": scenario.to_dict(), "planner": cfg.to_dict(),
              **({"label": label} if label else {})}
    old = _read_run_config(run_dir)
    if {k: old.get(k) for k in config} != config:  # re-created identically: leave an unchanged config.json alone
        write_config(run_dir, config)
    for dur in durations_s:
        p = cached_plan(scenario_for_test(scenario, dur), run_dir, cfg, log)
        if log:
            unit = " (return)" if cfg.objective == "return" else " bit/s/Hz"
            log(f"T={dur:g}s: start {p.start}, surrogate {p.objective:.3f}, Dinkelbach {p.objective_dinkelbach:.3f}"
                f"{unit}, final distance {p.final_distance:.2f} m, planned in {p.seconds:.1f} s")
    mark_complete(run_dir)
    return run_dir


# ---------------------------------------------------------------------------------------------- flight policies
def flight_policy(algo: str, scenario: Scenario, run_dir: Path | None) -> Any:
    """A fresh flight policy of the non-learned system ``algo`` for one test rollout on ``scenario``."""
    from risjam.systems import registry as systems

    if algo in systems.PLANNED:
        if run_dir is None:
            raise RisjamError("the planner's flight needs its run directory (plan cache)")
        return systems.flight_policy(algo, scenario, cached_plan(scenario, Path(run_dir)).accelerations)
    return systems.flight_policy(algo, scenario)
