"""Why a learned seed collapses: its final actor on its own flight, read against the flight envelope (issue #30).

The test-time collapse rule (``risjam.stats.measures.frozen_flights``, ``collapse.csv``) names the seeds whose UAV
flies at constant velocity.  This module says why, from the committed actors (``policy.pt``; the critics are not
committed, so the Q-landscape is read off the transitions: where no action changes the next state, Q(s, ·) is flat
in the acceleration and the actor gets no gradient from it).

Order of events: for every learned run of a results directory (its ``gathered.json``), all seeds' final actors fly
one noise-free episode side by side, the test protocol's first episode key, on the training mission (T = 30 s,
δ = 0.1 s).  At every slot, before the step:

* the deterministic request μ(s): the share of its phase and of its acceleration components at the tanh bound
  (|μ| >= 0.99, where tanh' <= 0.02);
* the acceleration the mobility model applies to it: the slot is *dead* when that is below 1e-9 m/s² on every axis
  while the request is not; at dead slots, which bound of the envelope the UAV sits on (V_min, V_max, the pitch
  limit, the altitude floor);
* :data:`NOISE_DRAWS` draws of the training's exploration noise (N(0, σ²) on the acceleration components, clipped to
  [-1, 1] as in training) on the same state: the share of draws that move the UAV under the run's own
  ``envelope_rule`` and under ``"project"``, and the share of the noise the clip leaves (1 inside the box, 1/2 for a
  component at its bound: the noise pointing outwards is cut).  Each (system, training seed) draws from a stream
  of its own (:func:`noise_stream`): its draws depend neither on the runs diagnosed beside it nor on the other
  seeds of its ensemble.

One row per (run, system, seed): :data:`risjam.storage.schema.COLLAPSE_DIAGNOSIS`, written to
``collapse_diagnosis.csv`` of the results (or sweep) directory.
"""

from __future__ import annotations

import zlib
from pathlib import Path

import numpy as np
import pandas as pd

from risjam.errors import RisjamError
from risjam.scenario import scenario_from_record
from risjam.sim import mobility
from risjam.storage.gather import GatheredRun, find_runs, indexed_runs
from risjam.storage.rundir import read_config
from risjam.storage.schema import COLLAPSE_DIAGNOSIS, system_name, write_table

NOISE_DRAWS = 64  # exploration draws per (seed, slot)
SATURATION_LEVEL = 0.99  # |mu| at the tanh bound (the training diagnostic's level)
DEAD_MPS2 = 1e-9  # an applied acceleration below this on every axis moves nothing
BOUND_REL = 1e-6  # relative slack of "on the bound"
FLOOR_M = 0.1  # within this of z_min: on the floor (the pull-up levels out within ~1 cm of it)
DIAGNOSIS_CSV = "collapse_diagnosis.csv"


def _bound_held(q: np.ndarray, v: np.ndarray, sc) -> np.ndarray:
    """(B,) the envelope bound each UAV sits on: 'v_max', 'v_min', 'pitch' or 'floor' (the last of these that holds), or ''."""
    speed = np.linalg.norm(v, axis=-1)
    out = np.full(len(v), "", dtype=object)
    checks = [("v_max", speed >= sc.v_max * (1 - BOUND_REL)), ("v_min", speed <= sc.v_min * (1 + BOUND_REL)),
              ("pitch", np.abs(v[:, 2]) >= np.sin(sc.pitch_max_rad) * speed * (1 - BOUND_REL)),
              ("floor", q[:, 2] - sc.z_min_m <= FLOOR_M)]
    for name, held in checks:  # the later checks win: the floor and the pitch limit explain more than the speed
        out[held] = name
    return out


def noise_stream(seed: int, system: str, n_elements: int, training_seed: int) -> np.random.Generator:
    """The exploration draws of one (system, training seed) under diagnosis seed ``seed``."""
    return np.random.default_rng([seed, zlib.crc32(system.encode()), n_elements, training_seed])


def diagnose_run(run_dir: Path, config: dict, seed: int = 0) -> list[dict]:
    """The diagnosis rows of one learned run (one per seed)."""
    from risjam.protocol.evaluate import TEST_STREAM
    from risjam.systems.td3 import TD3Config
    from risjam.systems.training import load_policy, make_sim, system_scenario

    policy = load_policy(run_dir)
    algo, n = config["algo"], int(config["n_elements"])
    sc = system_scenario(algo, scenario_from_record(config["scenario"]))
    projected = sc.replace(envelope_rule="project")
    hp = policy.hyperparameters
    std = TD3Config(exploration_noise_var=float(hp["exploration_noise_var"]),
                    noise_model=str(hp.get("noise_model", "real"))).exploration_std
    sim = make_sim(algo, sc, clock=policy.clock)
    seeds = policy.seeds
    S, K = len(seeds), NOISE_DRAWS
    streams = [noise_stream(seed, system_name(algo, sc.phase_bits), n, int(s)) for s in seeds]
    obs = sim.reset([(TEST_STREAM, 0)] * S)  # the test protocol's first episode key
    acc = {k: np.zeros(S) for k in ("acc_sat", "phase_sat", "dead", "live_own", "live_project", "kept", "speed")}
    locks = [[] for _ in range(S)]
    min_z = np.full(S, np.inf)
    for _ in range(sc.n_steps):
        mu = policy.act(obs.reshape(S, 1, -1)).reshape(S, -1).astype(np.float64)
        q, v, mu_a = sim.q.copy(), sim.v.copy(), mu[:, -3:]
        acc["acc_sat"] += np.mean(np.abs(mu_a) >= SATURATION_LEVEL, axis=1)
        acc["phase_sat"] += np.mean(np.abs(mu[:, :-3]) >= SATURATION_LEVEL, axis=1) if mu.shape[1] > 3 else 0.0
        _, _, applied = mobility.step(q, v, sc.a_max * mu_a, sc)
        dead = (np.abs(applied).max(axis=1) < DEAD_MPS2) & (np.abs(mu_a).max(axis=1) > 0)
        acc["dead"] += dead
        held = _bound_held(q, v, sc)
        for i in np.flatnonzero(dead):
            locks[i].append(held[i] or "none")
        eps = std * np.stack([g.standard_normal((K, 3)) for g in streams])
        noisy = np.clip(mu_a[:, None, :] + eps, -1.0, 1.0)
        rows_q, rows_v = np.repeat(q, K, axis=0), np.repeat(v, K, axis=0)
        for key, scen in (("live_own", sc), ("live_project", projected)):
            a = mobility.step(rows_q, rows_v, sc.a_max * noisy.reshape(-1, 3), scen)[2]
            acc[key] += np.mean(np.abs(a).max(axis=1).reshape(S, K) >= DEAD_MPS2, axis=1)
        acc["kept"] += np.mean(np.abs(noisy - mu_a[:, None, :]).sum(-1) / np.abs(eps).sum(-1), axis=1)
        acc["speed"] += np.linalg.norm(v, axis=1)
        res = sim.step(mu)
        obs = res.obs
        np.minimum(min_z, res.position[:, 2], out=min_z)
    T = sc.n_steps
    rows = []
    for i, s in enumerate(seeds):
        names, counts = np.unique(locks[i], return_counts=True) if locks[i] else (np.array(["none"]), [0])
        rows.append({"algo": system_name(algo, sc.phase_bits), "n_elements": n, "seed": int(s),
                     "duration_s": float(sc.horizon_s), "envelope_rule": sc.envelope_rule,
                     "accel_saturation": acc["acc_sat"][i] / T, "phase_saturation": acc["phase_sat"][i] / T,
                     "dead_share": acc["dead"][i] / T, "lock": str(names[int(np.argmax(counts))]),
                     "live_noise": acc["live_own"][i] / T, "live_noise_project": acc["live_project"][i] / T,
                     "noise_kept": acc["kept"][i] / T, "mean_speed": acc["speed"][i] / T,
                     "min_altitude_m": float(min_z[i])})
    return rows


def diagnose(results: str | Path, seed: int = 0) -> pd.DataFrame:
    """The :data:`COLLAPSE_DIAGNOSIS` table of every learned run listed in ``results/gathered.json``, or, without one
    (a sweep directory), of every run directory beneath ``results``."""
    from risjam.systems.registry import LEARNED

    results = Path(results)
    runs = indexed_runs(results)
    if runs is None:  # a sweep directory: every run directory beneath it
        runs = [GatheredRun(p, read_config(p), None) for p in find_runs(results)]
    learned = [r for r in runs if r.config.get("algo") in LEARNED and (r.path / "policy.pt").is_file()]
    if not learned:
        raise RisjamError(f"{results} holds no learned run with a policy.pt")
    rows = [{"run": r.path.relative_to(results).as_posix(), **row}
            for r in learned for row in diagnose_run(r.path, r.config, seed)]
    df = pd.DataFrame(rows, columns=list(COLLAPSE_DIAGNOSIS.columns))
    return df.sort_values(["run", "algo", "n_elements", "seed"], kind="stable").reset_index(drop=True)


def write_diagnosis(results: str | Path, seed: int = 0) -> Path:
    """``results/collapse_diagnosis.csv`` (atomic); returns the file written."""
    return write_table(diagnose(results, seed), Path(results) / DIAGNOSIS_CSV, COLLAPSE_DIAGNOSIS)
