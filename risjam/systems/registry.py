"""Systems that fly the test protocol without a trained actor: how each one acts, and how it sets the RIS phases.

Every system is named by its ``algo`` (the column that tells systems apart in every table):

* learned (a ``policy.pt`` in the run directory): ``td3``, ``ddpg``, ``baseline1``, ``baseline2``;
* non-learned (a run directory with ``config.json`` and no policy): the reference flights ``straight``,
  ``straight-cophase``, ``straight-dinkelbach`` (:mod:`risjam.systems.references`) and the model-based planner
  ``baseline3`` (:mod:`risjam.systems.planner`).

A *flight policy* has the interface of a trained one, ``seeds`` and ``act(obs (S, B, obs_dim)) -> (S, B, act_dim)``,
and is built fresh for every test rollout (it may keep per-slot state, e.g. an open-loop acceleration schedule).
A *phase solver* (``BatchSim(phase_solver=...)``) sets θ from the slot's channels; if it has a ``reset(channels)``
method, ``BatchSim.reset`` calls it with the initial slot's channels.
"""

from __future__ import annotations

from typing import Any, Callable

import numpy as np

from risjam.scenario import Scenario

LEARNED = ("td3", "ddpg", "baseline1", "baseline2")
REFERENCES = ("straight", "straight-cophase", "straight-dinkelbach")
PLANNED = ("baseline3",)
NON_LEARNED = REFERENCES + PLANNED
#: systems whose phases come from Dinkelbach's per-slot optimum under perfect CSI (Baseline 2's solver)
DINKELBACH_PHASES = ("baseline2", "baseline3", "straight-dinkelbach")


def phase_solver_for(algo: str, scenario: Scenario) -> Callable | None:
    """The phase solver of ``algo`` (None: the action's first N entries set θ, or there is no RIS)."""
    if algo in DINKELBACH_PHASES:
        from risjam.systems.dinkelbach import dinkelbach_solver  # lazy: heavy optional module (numba)

        return dinkelbach_solver(scenario)
    if algo == "straight-cophase":
        from risjam.systems.references import CoPhaseSolver

        return CoPhaseSolver()
    return None


def flight_policy(algo: str, scenario: Scenario, accelerations: np.ndarray | None = None) -> Any:
    """A fresh flight policy of the non-learned system ``algo`` for one test rollout on ``scenario``; the planner
    flies ``accelerations`` (T_w, 3), its plan for this mission (``risjam.systems.untrained`` finds it)."""
    if algo in REFERENCES:
        from risjam.systems.references import straight_policy

        return straight_policy(scenario, with_phases=algo == "straight")
    if algo in PLANNED:
        from risjam.systems.planner import PlannedPolicy

        if accelerations is None:
            raise ValueError("the planner's flight policy needs its planned accelerations")
        return PlannedPolicy(accelerations, scenario.a_max)
    raise KeyError(algo)
