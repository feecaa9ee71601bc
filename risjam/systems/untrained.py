"""Run directories of the systems that are not trained: the reference flights and the planner (Baseline 3).

The planner and the references compute policies and plans; this module gives them their files:

* :func:`reference_run`: ``<out>/<algo>-N<n>/`` with ``config.json`` (algo, n_elements, obs/act dims, scenario,
  description, provenance) and ``DONE`` (nothing to train);
* :func:`planner_run_dir`: ``<out>/baseline3-N<n>/`` (or ``<label>-N<n>/``) with ``config.json`` (algo,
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
    sc = planning_scenario(sc)
    path = plan_path(run_dir, sc, config.get("scenario", {}).get("q_jammer"))
    if path.is_file():
        p = load_plan(path)
        if p.scenario == sc.to_dict() and p.planner == cfg.to_dict():
            return p
    p = plan(sc, cfg, log)
    atomic_write_bytes(path, p.to_bytes())
    return p


def planner_run_dir(scenario: Scenario, out_dir: str | Path, durations_s: Sequence[float], cfg=None,
                    name: str | None = None, log: Log | None = None, label: str | None = None) -> Path:
    """Write ``<out>/<name or baseline3-N<N>>/`` (config.json, a plan per duration, DONE) and return it; no test.
    ``label``: recorded in config.json, it names the system in the test tables (as a trained run's ``--label``)."""
    import torch

    from risjam.systems.planner import ALGO, PlannerConfig
    from risjam.scenario import scenario_for_test

    torch.set_num_threads(1)
    cfg = cfg or PlannerConfig()
    if not scenario.ris:
        raise RisjamError("the planner (Baseline 3) plans the RIS system: scenario key 'ris' must be true")
    if not durations_s or any(not t > 0 for t in durations_s):
        raise RisjamError("the planner needs positive durations")
    run_dir = ensure_writable_dir(Path(out_dir) / (name or f"{ALGO}-N{scenario.n_elements}"))
    config = {"algo": ALGO, "n_elements": scenario.n_elements, "scenario": scenario.to_dict(), "planner": cfg.to_dict(),
              **({"label": label} if label else {})}
    old = _read_run_config(run_dir)
    if {k: old.get(k) for k in config} != config:  # re-created identically: leave an unchanged config.json alone
        write_config(run_dir, config)
    for dur in durations_s:
        p = cached_plan(scenario_for_test(scenario, dur), run_dir, cfg, log)
        if log:
            log(f"T={dur:g}s: start {p.start}, surrogate {p.objective:.3f}, Dinkelbach {p.objective_dinkelbach:.3f} "
                f"bit/s/Hz, final distance {p.final_distance:.2f} m, planned in {p.seconds:.1f} s")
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
