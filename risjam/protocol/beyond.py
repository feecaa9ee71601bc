"""Beyond the paper (Figs 12-15): what CSI is worth, and what real RIS hardware and a moving jammer do to each system.

Test-time experiments on trained systems (and the non-learned references).  Every test episode e uses the fading key
``(TEST_STREAM, e)`` of the test protocol (``risjam.protocol.evaluate``), so the rows pair up with
``test_episodes`` and across the settings of one experiment (common random numbers).  One function per experiment,
each writing one tidy CSV (schema in :mod:`risjam.storage.schema`) and a ``<table>.json`` with its parameters into ``out``:

* :func:`run_csi` -> ``beyond_csi.csv`` (Fig 12): Baseline 2's flight policy with its Dinkelbach phases computed from
  estimated CSI ĥ = h + e, e ~ CN(0, ε² E|h|²) per link and element (NMSE ε²), or from exact CSI k slots old
  (:class:`ImperfectCsiSolver`).
* :func:`run_phase_bits` -> ``beyond_phase_bits.csv`` (Fig 13): every RIS system with b-bit phase shifters
  (scenario key ``phase_bits``; the simulator applies the nearest level to whatever phases the system asks for, so
  Baseline 2 quantises its continuous optimum and a learned policy its continuous output).
* :func:`run_jammer_motion` -> ``beyond_jammer_motion.csv`` (Fig 14): every system against a moving jammer (scenario
  key ``jammer_motion``); learners stay CSI-free, Baseline 2 keeps perfect CSI of the moving jammer's channels.
* :func:`run_ris_size` -> ``beyond_ris_size.csv`` (Fig 15): the RIS sizes N = n_x n_y along a fixed flight: the three
  references on their straight flight (``risjam.systems.references``) and Baseline 2's Dinkelbach phases along its
  trained flight, replayed open loop (the accelerations it flew at its trained N, so the flight does not change with
  N and nothing is retrained).  TD3 enters Fig 15 at the N it was trained for, from ``test_episodes``.

``source`` is a results directory (its ``runs/*`` that are complete, found by ``risjam.storage.gather``) or a
sequence of run directories.  The ``algo`` column names the system (``risjam.storage.schema.system_name``), so a run trained
with b-bit phases (``td3-b1``) has its own rows.  ``reproduce-all`` runs all four on its gathered runs
(``risjam.orchestration.reproduce.beyond_step``), with the validity experiment of :mod:`risjam.protocol.validity` (Fig 16;
all five by name: :mod:`risjam.protocol.experiments`).
"""

from __future__ import annotations

import json
import math
import os
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import pandas as pd

from risjam.storage.atomic import atomic_write_text, ensure_writable_dir
from risjam.errors import RisjamError
from risjam.protocol.evaluate import TEST_STREAM
from risjam.storage.rundir import is_complete, provenance, system_of
from risjam.scenario import Scenario, load_scenario, scenario_for_test, scenario_from_record
from risjam.storage.schema import (BEYOND_CSI, BEYOND_JAMMER_MOTION, BEYOND_PHASE_BITS, BEYOND_RIS_SIZE, Table, system_name,
                           write_table)
from risjam.sim import channels as ch
from risjam.sim.batch import BatchSim, cscg, episode_streams

DURATION_S = 30.0  # the figures' mission duration T
EPISODES = 500  # test episodes per setting (the paper's test protocol)
NMSE_DB: tuple[float, ...] = (-30.0, -25.0, -20.0, -15.0, -10.0, -5.0, 0.0)
DELAYS: tuple[int, ...] = tuple(range(21))
PHASE_BITS: tuple[int, ...] = (0, 1, 2, 3)  # 0 = continuous
MOTIONS: tuple[str, ...] = ("static", "gauss_markov", "patrol")
#: RIS shapes of Fig 15, N = n_x x n_y: the paper's 5 x 4 and 5 x 8, then square-ish 10 x 10 and 10 x 20
RIS_SHAPES: tuple[tuple[int, int], ...] = ((5, 4), (5, 8), (10, 10), (10, 20))
CSI_CHUNK = 64  # slots of CSI-error draws per episode at a time (part of the error stream's definition)


# --------------------------------------------------------------------------------------------------------- runs
@dataclass(frozen=True)
class Run:
    path: Path
    algo: str
    n_elements: int
    scenario: Scenario  # as trained (recorded), before any test-time change

    @property
    def system(self) -> str:
        """The ``algo`` column of its rows (``risjam.storage.schema.system_name``: e.g. td3-b1 when trained at b = 1)."""
        return system_name(self.algo, self.scenario.phase_bits)


def find_runs(source: str | Path | Sequence[str | Path]) -> list[Run]:
    """The complete runs of a results directory (its ``runs/``, gathered by ``risjam.storage.gather``; runs
    without ``DONE`` are left out) or of the given run directories (each must be complete)."""
    from risjam.storage.gather import gather, is_run_dir

    if isinstance(source, (str, Path)):
        root = Path(source)
        if is_run_dir(root):
            paths, explicit = [root], True
        elif (root / "runs").is_dir():
            paths, explicit = [root / "runs"], False
        else:
            raise RisjamError(f"{root}: neither a run directory (config.json) nor a results directory with runs/")
    else:
        paths, explicit = [Path(p) for p in source], True
        for path in paths:
            if not is_run_dir(path):
                raise RisjamError(f"not a run directory (no config.json): {path}")
    runs = []
    for found in gather(paths):
        if not is_complete(found.path):
            if explicit:
                raise RisjamError(f"run {found.path} is not complete (no DONE)")
            continue
        try:
            algo, n = system_of(found.config)
            sc = scenario_from_record(found.config["scenario"])
        except (KeyError, TypeError, RisjamError) as exc:
            raise RisjamError(f"{found.path / 'config.json'}: no complete scenario ({exc})") from None
        runs.append(Run(found.path, algo, n, sc))
    return runs


def flight_policy_of(run: Run, sc: Scenario):
    from risjam.systems.registry import NON_LEARNED
    from risjam.systems.untrained import flight_policy
    from risjam.systems.training import load_policy

    return flight_policy(run.algo, sc, run.path) if run.algo in NON_LEARNED else load_policy(run.path)


# ------------------------------------------------------------------------------------------------------ rollout
def fly(policy, sim: BatchSim, episodes: int) -> dict[str, np.ndarray]:
    """The test protocol's noise-free rollout (as ``evaluate.rollout``, without trajectories) on a given simulator:
    every seed of ``policy`` flies test episodes 0..episodes-1 in one batch; per-episode arrays (S, E)."""
    n_seeds = len(policy.seeds)
    keys = [(TEST_STREAM, e) for _ in range(n_seeds) for e in range(episodes)]
    obs = sim.reset(keys)
    sum_rate = np.zeros(len(keys))
    for _ in range(sim.sc.n_steps):
        act = policy.act(obs.reshape(n_seeds, episodes, -1)).reshape(n_seeds * episodes, -1)
        res = sim.step(act)
        obs = res.obs
        sum_rate += res.rate
    dist = res.distance.reshape(n_seeds, episodes)
    return {"sum_rate": sum_rate.reshape(n_seeds, episodes), "mean_rate": (sum_rate / sim.sc.n_steps).reshape(
        n_seeds, episodes), "final_distance": dist, "reached": (dist <= sim.sc.goal_radius_m).astype(np.int64)}


def standard_sim(algo: str, sc: Scenario, clock: bool = False) -> BatchSim:
    """The system's simulator for ``sc``; ``clock``: a policy trained with the clock option sees the remaining time."""
    from risjam.systems.training import make_sim, system_scenario

    return make_sim(algo, system_scenario(algo, sc), clock=clock)


def episode_rows(seeds: Sequence[int], per_ep: Mapping[str, np.ndarray], **cols: Any) -> pd.DataFrame:
    parts = []
    for i, seed in enumerate(seeds):
        e = per_ep["mean_rate"].shape[1]
        outcome = {k: per_ep[k][i] for k in ("mean_rate", "final_distance", "reached")}  # sum_rate: not stored
        parts.append(pd.DataFrame({**cols, "seed": seed, "episode": np.arange(e), **outcome}))
    return pd.concat(parts, ignore_index=True)


def write_experiment(rows: list[pd.DataFrame], out: str | Path, table: Table, meta: Mapping[str, Any], t0: float,
           cpu0: float, inputs: Mapping[str, Any] | None = None) -> Path:
    """Write ``out/<table>.csv`` and ``out/<table>.json`` (parameters, times, provenance and, if given, ``inputs``:
    the record ``reproduce-all`` compares to decide whether the table is up to date)."""
    if not rows:
        raise RisjamError(f"{table.name}: nothing to write")
    out = Path(out)
    ensure_writable_dir(out)
    if "runs" in meta:  # relative to the output's parent (results/runs/td3-N20): a record holds no machine path
        base = out.resolve().parent
        meta = {**meta, "runs": [os.path.relpath(Path(r).resolve(), base) for r in meta["runs"]]}
    path = write_table(pd.concat(rows, ignore_index=True), out / f"{table.name}.csv", table)
    atomic_write_text(out / f"{table.name}.json", json.dumps(
        {**meta, **({"inputs": dict(inputs)} if inputs is not None else {}),
         "wall_time_s": round(time.perf_counter() - t0, 3), "cpu_time_s": round(time.process_time() - cpu0, 3),
         **provenance()}, indent=2, default=str) + "\n")
    return path


def _fly_each(runs: Sequence[Run], settings: Sequence[Any], scenario_of: Callable[[Run, Any], Scenario],
              columns_of: Callable[[Run, Any, Scenario], Mapping[str, Any]], episodes: int,
              duration_s: float) -> list[pd.DataFrame]:
    """Every run flown (its own flight policy, the standard simulator) under the scenario of every setting, one rows
    frame per (run, setting) with the setting's ``columns_of``.  All scenarios are built first, so a bad setting is an
    error before any rollout."""
    scenarios = {(r.path, s): scenario_of(r, s) for r in runs for s in settings}
    rows = []
    for run in runs:
        for setting in settings:
            sc = scenarios[(run.path, setting)]
            policy = flight_policy_of(run, sc)
            per = fly(policy, standard_sim(run.algo, sc, clock=bool(getattr(policy, "clock", False))), episodes)
            rows.append(episode_rows(policy.seeds, per, algo=run.system, n_elements=run.n_elements, duration_s=duration_s,
                              **columns_of(run, setting, sc)))
    return rows


def check_common(episodes: int, duration_s: float) -> None:
    if not isinstance(episodes, (int, np.integer)) or episodes <= 0:
        raise RisjamError(f"episodes must be a positive integer, got {episodes!r}")
    if not (math.isfinite(duration_s) and duration_s > 0):
        raise RisjamError(f"duration must be a positive number of seconds, got {duration_s!r}")


# ------------------------------------------------------------------------------------------- 1. imperfect CSI
class ImperfectCsiSolver:
    """Baseline 2's phase solver (``dinkelbach.dinkelbach_solver``, Dinkelbach's per-slot optimum, warm-started from the
    applied phases) fed with imperfect CSI: the estimate ĥ = h + e of every link, e ~ CN(0, ε² E|h|²) with E|h|²
    the link's mean power at the slot's positions (``channels.mean_link_power``: per link and element, over the fading),
    acquired every slot and used ``delay_slots`` slots later (the oldest estimate while fewer slots have passed).

    ``nmse_db = None`` (ε = 0) and ``delay_slots = 0`` is Baseline 2 exactly.  The error draws come from the episode's
    own stream (link ``"csi"`` of ``sim.batch.episode_streams``: the true channels are untouched), CSCG(0, 1) in
    chunks of :data:`CSI_CHUNK` slots, a slot's row laid out as [h_bu, h_ju, h_br (N), h_jr (N), h_ru (N)]; the reset
    slot consumes the first row.  ``BatchSim`` binds it (``bind(sim, keys)``) before ``reset(channels)``.
    """

    def __init__(self, scenario: Scenario, nmse_db: float | None = None, delay_slots: int = 0):
        from risjam.systems.dinkelbach import dinkelbach_solver

        if nmse_db is not None and not math.isfinite(nmse_db):
            raise RisjamError(f"NMSE must be a finite number of dB, got {nmse_db!r}")
        if isinstance(delay_slots, bool) or not isinstance(delay_slots, (int, np.integer)) or delay_slots < 0:
            raise RisjamError(f"CSI delay must be a whole number of slots >= 0, got {delay_slots!r}")
        self.sc, self.delay = scenario, int(delay_slots)
        self.eps2 = 0.0 if nmse_db is None else 10.0 ** (float(nmse_db) / 10.0)
        self._solve = dinkelbach_solver(scenario)
        self._sim: BatchSim | None = None
        self._buffer: deque = deque(maxlen=self.delay + 1)

    def bind(self, sim: BatchSim, keys: Sequence) -> None:
        self._sim = sim
        self._gens = [episode_streams(k, ("csi",))["csi"] for k in keys]
        self._pos = CSI_CHUNK

    def reset(self, channels: dict) -> None:
        self._buffer.clear()
        self._buffer.append(self.estimate(channels))

    def __call__(self, channels: dict, theta_prev: np.ndarray) -> np.ndarray:
        self._buffer.append(self.estimate(channels))
        return self._solve(self._buffer[0], theta_prev)  # the oldest kept: delay_slots old

    def estimate(self, channels: dict) -> dict:
        """ĥ of this slot (the channels themselves when ε = 0; then no error draws are consumed)."""
        if self.eps2 == 0.0:
            return channels
        if self._sim is None:
            raise RisjamError("ImperfectCsiSolver needs BatchSim to bind it (bind(sim, keys)) before use")
        n = channels["h_ru"].shape[-1]
        if self._pos == CSI_CHUNK:
            self._chunk = cscg(self._gens, (CSI_CHUNK, 2 + 3 * n))
            self._pos = 0
        w = self._chunk[:, self._pos]
        self._pos += 1
        power = ch.mean_link_power(self._sim.q, self.sc, self._sim.jammer_position)
        draws = {"h_bu": w[:, 0], "h_ju": w[:, 1], "h_br": w[:, 2:2 + n], "h_jr": w[:, 2 + n:2 + 2 * n],
                 "h_ru": w[:, 2 + 2 * n:]}
        return {k: channels[k] + np.sqrt(self.eps2 * power[k]) * draws[k] for k in draws}


def run_csi(source, out: str | Path, nmse_db: Sequence[float] = NMSE_DB, delays: Sequence[int] = DELAYS,
            episodes: int = EPISODES, duration_s: float = DURATION_S,
            inputs: Mapping[str, Any] | None = None) -> Path:
    """Fig 12's data: every complete Baseline 2 run of ``source`` flown with :class:`ImperfectCsiSolver` at each NMSE
    (dB, fresh CSI) and each delay (slots, exact CSI) at T = ``duration_s``; writes ``out/beyond_csi.csv``."""
    t0, cpu0 = time.perf_counter(), time.process_time()
    check_common(episodes, duration_s)
    if not nmse_db and not delays:
        raise RisjamError("give at least one NMSE or one delay")
    runs = [r for r in find_runs(source) if r.algo == "baseline2"]
    if not runs:
        raise RisjamError(f"{source}: no complete Baseline 2 run (algo baseline2) to test")
    from risjam.systems.training import load_policy

    settings = [("nmse_db", float(x), dict(nmse_db=float(x))) for x in nmse_db]
    settings += [("delay_slots", float(k), dict(delay_slots=k)) for k in delays]
    rows = []
    for run in runs:
        sc = scenario_for_test(run.scenario, duration_s)
        solvers = [(imp, lvl, ImperfectCsiSolver(sc, **kw)) for imp, lvl, kw in settings]  # validates every value
        policy = load_policy(run.path)
        for imp, lvl, solver in solvers:
            per = fly(policy, BatchSim(sc, phase_solver=solver), episodes)
            rows.append(episode_rows(policy.seeds, per, algo=run.system, n_elements=run.n_elements, duration_s=duration_s,
                              impairment=imp, level=lvl))
    meta = {"runs": [str(r.path) for r in runs], "nmse_db": list(map(float, nmse_db)), "delays": list(delays),
            "episodes": episodes, "duration_s": duration_s,
            "error_model": "h_hat = h + e, e ~ CN(0, eps^2 E|h|^2) per link and element; "
                           "delayed: exact CSI k slots old"}
    return write_experiment(rows, out, BEYOND_CSI, meta, t0, cpu0, inputs)


# ------------------------------------------------------------------------------------------- 2. discrete phases
def run_phase_bits(source, out: str | Path, bits: Sequence[int] = PHASE_BITS, episodes: int = EPISODES,
                   duration_s: float = DURATION_S,
            inputs: Mapping[str, Any] | None = None) -> Path:
    """Fig 13's data: every complete RIS system of ``source`` tested with ``phase_bits = b`` for each b (0 =
    continuous) at T = ``duration_s``, whatever it was trained with; writes ``out/beyond_phase_bits.csv``."""
    t0, cpu0 = time.perf_counter(), time.process_time()
    check_common(episodes, duration_s)
    if not bits:
        raise RisjamError("give at least one phase resolution (bits)")
    runs = [r for r in find_runs(source) if r.n_elements > 0]
    if not runs:
        raise RisjamError(f"{source}: no complete run of a system with a RIS")
    rows = _fly_each(runs, bits, lambda r, b: scenario_for_test(r.scenario, duration_s).replace(phase_bits=b),
                     lambda r, b, sc: {"trained_phase_bits": r.scenario.phase_bits, "phase_bits": int(b)},
                     episodes, duration_s)
    meta = {"runs": [str(r.path) for r in runs], "bits": list(map(int, bits)), "episodes": episodes,
            "duration_s": duration_s}
    return write_experiment(rows, out, BEYOND_PHASE_BITS, meta, t0, cpu0, inputs)


# ------------------------------------------------------------------------------------------- 3. moving jammer
def run_jammer_motion(source, out: str | Path, motions: Sequence[str] = MOTIONS, speed_mps: float | None = None,
                      memory: float | None = None, patrol_radius_m: float | None = None, episodes: int = EPISODES,
                      duration_s: float = DURATION_S,
            inputs: Mapping[str, Any] | None = None) -> Path:
    """Fig 14's data: every complete system of ``source`` tested with ``jammer_motion = m`` for each motion model at
    T = ``duration_s``; the motion parameters default to each run's scenario (the shipped defaults for runs that
    predate them); writes ``out/beyond_jammer_motion.csv``."""
    t0, cpu0 = time.perf_counter(), time.process_time()
    check_common(episodes, duration_s)
    if not motions:
        raise RisjamError("give at least one jammer motion model")
    params = {k: v for k, v in (("jammer_speed_mps", speed_mps), ("jammer_memory", memory),
                                ("jammer_patrol_radius_m", patrol_radius_m)) if v is not None}
    runs = find_runs(source)
    if not runs:
        raise RisjamError(f"{source}: no complete run to test")
    rows = _fly_each(runs, motions,
                     lambda r, m: scenario_for_test(r.scenario, duration_s).replace(jammer_motion=m, **params),
                     lambda r, m, sc: {"jammer_motion": m, "jammer_speed_mps": sc.jammer_speed_mps,
                                       "jammer_memory": sc.jammer_memory,
                                       "jammer_patrol_radius_m": sc.jammer_patrol_radius_m},
                     episodes, duration_s)
    meta = {"runs": [str(r.path) for r in runs], "motions": list(motions), "overrides": params,
            "episodes": episodes, "duration_s": duration_s}
    return write_experiment(rows, out, BEYOND_JAMMER_MOTION, meta, t0, cpu0, inputs)


# ------------------------------------------------------------------------------------------------- 4. RIS size
class _Recorder:
    """A flight policy that remembers the actions of another one (S, E, act_dim) per slot."""

    def __init__(self, policy):
        self.policy, self.seeds, self.actions = policy, policy.seeds, []

    def act(self, obs: np.ndarray) -> np.ndarray:
        a = np.array(self.policy.act(obs), copy=True)
        self.actions.append(a)
        return a


class _Replay:
    """Open-loop replay of recorded actions: the same flight whatever the observations."""

    def __init__(self, seeds: Sequence[int], actions: Sequence[np.ndarray]):
        self.seeds, self.actions, self.t = tuple(seeds), actions, 0

    def act(self, obs: np.ndarray) -> np.ndarray:
        a = self.actions[self.t]
        self.t += 1
        return a


def _base_scenario(runs: Sequence[Run]) -> Scenario:
    """The physics of the references in Fig 15: Baseline 2's run, else a TD3 run, else any run, else the defaults."""
    for algo in ("baseline2", "td3"):
        for r in runs:
            if r.algo == algo:
                return r.scenario
    return runs[0].scenario if runs else load_scenario()


def run_ris_size(source, out: str | Path, shapes: Sequence[tuple[int, int]] = RIS_SHAPES,
                 references: Sequence[str] | None = None, episodes: int = EPISODES,
                 duration_s: float = DURATION_S,
            inputs: Mapping[str, Any] | None = None) -> Path:
    """Fig 15's data at T = ``duration_s`` for each RIS shape (n_x, n_y): the references (default all three) along
    their straight flight on the physics of :func:`_base_scenario`, and every complete Baseline 2 run's Dinkelbach
    phases along its trained flight replayed open loop; writes ``out/beyond_ris_size.csv``."""
    from risjam.systems.registry import REFERENCES, flight_policy
    from risjam.systems.training import load_policy

    t0, cpu0 = time.perf_counter(), time.process_time()
    check_common(episodes, duration_s)
    references = REFERENCES if references is None else tuple(references)
    unknown = [a for a in references if a not in REFERENCES]
    if unknown:
        raise RisjamError(f"unknown reference(s) {unknown}; choose from {', '.join(REFERENCES)}")
    if not shapes:
        raise RisjamError("give at least one RIS shape n_x x n_y")
    runs = find_runs(source) if source is not None else []
    b2 = [r for r in runs if r.algo == "baseline2"]
    base = scenario_for_test(_base_scenario(runs), duration_s)
    sized = {(nx, ny): base.replace(n_x=nx, n_y=ny, ris=True) for nx, ny in shapes}  # validates every shape
    rows = []
    for (nx, ny), sc in sized.items():
        for algo in references:
            policy = flight_policy(algo, sc)
            per = fly(policy, standard_sim(algo, sc), episodes)
            rows.append(episode_rows(policy.seeds, per, algo=algo, n_elements=nx * ny, n_x=nx, n_y=ny, flight="straight",
                              duration_s=duration_s))
    for run in b2:
        sc0 = scenario_for_test(run.scenario, duration_s)
        recorder = _Recorder(load_policy(run.path))
        fly(recorder, standard_sim("baseline2", sc0), episodes)  # its own flight, at its trained N
        for nx, ny in shapes:
            sc = scenario_for_test(run.scenario, duration_s).replace(n_x=nx, n_y=ny)
            per = fly(_Replay(recorder.seeds, recorder.actions), standard_sim("baseline2", sc), episodes)
            rows.append(episode_rows(recorder.seeds, per, algo="baseline2", n_elements=nx * ny, n_x=nx, n_y=ny,
                              flight=f"baseline2-N{run.n_elements}", duration_s=duration_s))
    meta = {"runs": [str(r.path) for r in b2], "shapes": [list(s) for s in shapes], "references": list(references),
            "episodes": episodes, "duration_s": duration_s}
    return write_experiment(rows, out, BEYOND_RIS_SIZE, meta, t0, cpu0, inputs)


#: what marks a directory as a committed reproduction (``reproduce-all`` writes it): written only on request
REPORT_FILE = "REPORT.md"


def default_out(results: str | Path, out: str | Path | None) -> Path:
    """Where ``risjam beyond ...`` writes: ``out``, else ``results`` -- unless ``results`` is a committed
    reproduction (it holds ``REPORT.md``), whose tables change only with an explicit ``--out`` naming it."""
    if out is not None:
        return Path(out)
    if (Path(results) / REPORT_FILE).is_file():
        raise RisjamError(f"--results {results} is a committed reproduction ({REPORT_FILE}): name the output "
                          f"directory with --out DIR (--out {results} to update it)")
    return Path(results)
