"""The learners' own objective on every committed flight: the return of the reward from q_0, under the paper's reward
and under the aligned one, from the committed test trajectories (schema ``RETURNS``, ``results/returns.csv``).

Why: (P1) maximises the undiscounted sum rate with q_F reached at T (1b), but the paper's learners maximise the
discounted return of eq-reward (γ = 0.99), whose shaping hides a per-slot penalty ζ (1 - γ) d_t
(:class:`risjam.sim.batch.RewardOptions`).  On that return a learner can out-score the rate-optimal plan (Baseline 3)
while earning less rate; the table shows by how much, flight by flight, and whether the aligned reward puts the plan
first.

The rewards of a row (:func:`default_specs`):

* ``paper``: eq-reward, r_t = R_U^t + ζ (d_{t-1} - d_t), discounted at the paper's γ = 0.99 (the learners'
  objective) and undiscounted (γ = 1).
* ``aligned``: potential shaping ζ (d_{t-1} - γ d_t) (Ng, Harada & Russell, ICML 1999) with the terminal penalty
  w = ζ (:data:`~risjam.sim.batch.ALIGNED_PENALTY_PER_ZETA`: a metre short of q_F at T costs what a metre of
  progress earns, on top of the potential's own -γ^{T_w} ζ d_{T_w}), at γ = 0.997 (:data:`ALIGNED_GAMMA`:
  1/(1 - γ) = 333 slots, one mission of T_w = 300) and undiscounted.  Its return is
  Σ_t γ^{t-1} R_U^t + ζ d_0 - γ^{T_w-1} (γ ζ + w) d_{T_w}: the discounted rate, a constant, and (1b) as a penalty.

The per-slot reward is :func:`risjam.sim.batch.slot_reward`, the one place it is computed (the simulator's); d_0 =
||q_0 - q_F|| comes from the run's scenario (config.json), R_U^t and d_t = ||q_t - q_F|| of slots t = 1..T_w from its
``test_steps`` at the nominal jammer.  Pure functions over tables (:func:`flight_returns`, :func:`return_table`),
one reader of a results directory (:func:`compute`) and one writer (:func:`write`; ``python -m risjam.stats.returns
[RESULTS]``).
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
import pandas as pd

from risjam.errors import RisjamError
from risjam.sim.batch import ALIGNED_PENALTY_PER_ZETA, RewardOptions, slot_reward
from risjam.storage.gather import gather, indexed_runs, tables
from risjam.storage.schema import RETURNS, read_table, validate, write_table

PAPER_GAMMA = 0.99  # Table II
ALIGNED_GAMMA = 0.997  # a horizon 1/(1 - γ) of about one mission (T_w = 300 slots)
# ALIGNED_PENALTY_PER_ZETA (w / ζ) lives in risjam.sim.batch, the lowest room that the planner can import too
EPISODE = ["algo", "n_elements", "seed", "duration_s", "episode"]
ROW = ["algo", "n_elements", "seed", "duration_s"]


@dataclass(frozen=True)
class ReturnSpec:
    """One reward and discount of the table: ``gamma`` is both the discount of the return and γ of the potential."""

    reward: str  # the row's name: paper | aligned
    shaping: str
    terminal_penalty: float
    gamma: float

    @property
    def options(self) -> RewardOptions:
        return RewardOptions(self.shaping, self.gamma, self.terminal_penalty)


def default_specs(zeta: float) -> tuple[ReturnSpec, ...]:
    """The paper's reward at γ = 0.99 and 1, and the aligned reward (w = ζ) at γ = 0.997 and 1 (module docstring)."""
    w = ALIGNED_PENALTY_PER_ZETA * float(zeta)
    return (ReturnSpec("paper", "paper", 0.0, PAPER_GAMMA), ReturnSpec("paper", "paper", 0.0, 1.0),
            ReturnSpec("aligned", "potential", w, ALIGNED_GAMMA), ReturnSpec("aligned", "potential", w, 1.0))


def flight_returns(steps: pd.DataFrame, d0: float, zeta: float, specs: Sequence[ReturnSpec] | None = None) -> pd.DataFrame:
    """Per flight (algo, n_elements, seed, duration_s, episode) at the nominal jammer and per spec: the return
    Σ_{t=1}^{T_w} γ^{t-1} r_t from q_0 (``episode_return``), its rate part Σ_t γ^{t-1} R_U^t (``rate_return``), the mean
    rate and ||q_{T_w} - q_F||.

    ``steps``: a ``test_steps`` table; every flight must hold its slots t = k T / T_w, k = 1..T_w (the last slot is
    where the terminal penalty falls), else RisjamError.  ``d0`` = ||q_0 - q_F||; ``specs``: :func:`default_specs`.
    """
    specs = tuple(default_specs(zeta) if specs is None else specs)
    need = [*EPISODE, "nominal", "t", "rate", "distance_to_goal"]
    missing = [c for c in need if c not in steps.columns]
    if missing:
        raise RisjamError(f"test_steps table lacks columns {missing}")
    df = steps[steps["nominal"].astype(bool)].sort_values([*EPISODE, "t"], kind="stable")
    if df.empty:
        raise RisjamError("test_steps table holds no flight at the nominal jammer")
    flight = df.groupby(EPISODE, sort=False).ngroup().to_numpy()  # contiguous ids 0, 1, ... (sorted above)
    starts = np.flatnonzero(np.r_[True, flight[1:] != flight[:-1]])
    sizes = np.diff(np.r_[starts, len(flight)])
    k = np.arange(len(flight)) - np.repeat(starts, sizes)  # 0-based slot index: slot t = k + 1
    n = np.repeat(sizes, sizes)
    t, T = df["t"].to_numpy(float), df["duration_s"].to_numpy(float)
    bad = ~np.isclose(t, (k + 1) * T / n, rtol=1e-6, atol=0.0)
    if bad.any():
        row = df.iloc[int(np.flatnonzero(bad)[0])]
        raise RisjamError(f"test_steps of {row['algo']} N={row['n_elements']} seed {row['seed']} T={row['duration_s']:g} s "
                          f"episode {row['episode']}: slots are not t = k T/T_w, k = 1..T_w (a flight is incomplete)")
    rate, d = df["rate"].to_numpy(float), df["distance_to_goal"].to_numpy(float)
    d_prev = np.r_[np.nan, d[:-1]]
    d_prev[starts] = float(d0)
    last = k == n - 1
    heads = df.iloc[starts][EPISODE].reset_index(drop=True)
    heads["mean_rate"] = np.bincount(flight, rate) / sizes
    heads["final_distance"] = d[last]
    out = []
    for spec in specs:
        r = slot_reward(rate, d_prev, d, float(zeta), spec.options, last)  # eq-reward or its variant
        disc = spec.gamma ** k
        part = heads.assign(reward=spec.reward, shaping=spec.shaping, terminal_penalty=float(spec.terminal_penalty),
                            gamma=float(spec.gamma), zeta=float(zeta), episode_return=np.bincount(flight, disc * r),
                            rate_return=np.bincount(flight, disc * rate))
        out.append(part)
    return pd.concat(out, ignore_index=True)


def return_table(flights: pd.DataFrame) -> pd.DataFrame:
    """:func:`flight_returns` averaged over the episodes of each (system, seed, T, reward, γ): the ``RETURNS`` table,
    sorted by its key."""
    key = [*ROW, "reward", "gamma"]
    g = flights.groupby([*key, "shaping", "terminal_penalty", "zeta"], sort=False)
    out = g.agg(episodes=("episode", "nunique"), episode_return=("episode_return", "mean"),
                rate_return=("rate_return", "mean"), mean_rate=("mean_rate", "mean"),
                final_distance=("final_distance", "mean")).reset_index()
    out = out.sort_values(key, kind="stable").reset_index(drop=True)
    return out[list(RETURNS.columns)]


def run_distance0(config: dict) -> tuple[float, float]:
    """(d_0 = ||q_0 - q_F||, ζ) of a run's recorded scenario; a scenario with a random start is a RisjamError (its
    q_0 is in no table)."""
    from risjam.scenario import scenario_from_record

    sc = scenario_from_record(config["scenario"])
    if sc.start_jitter_m > 0:
        raise RisjamError(f"scenario with start_jitter_m = {sc.start_jitter_m:g}: q_0 of a test flight is not "
                          "recorded, so its return from q_0 cannot be computed")
    return float(np.linalg.norm(sc.q_start - sc.q_goal)), float(sc.zeta)


def compute(results: str | Path) -> pd.DataFrame:
    """The ``RETURNS`` table of every run of ``results`` (those its ``gathered.json`` lists, else every run beneath
    it), each with its own test steps, d_0 and ζ."""
    runs = indexed_runs(results)
    runs = [r for r in (gather([results]) if runs is None else runs) if r.test_dir is not None]
    if not runs:
        raise RisjamError(f"{results}: no run with a test")
    parts = []
    for run in runs:
        d0, zeta = run_distance0(run.config)
        parts.append(return_table(flight_returns(tables([run], names=("test_steps",))["test_steps"], d0, zeta)))
    table = pd.concat(parts, ignore_index=True).sort_values(list(RETURNS.key), kind="stable")
    return validate(table, RETURNS, where=f"returns of {results}")


def write(results: str | Path, out: str | Path | None = None) -> Path:
    """Write :func:`compute`'s table to ``out`` (default ``results/returns.csv``; stored as ``returns.csv.gz`` above
    :data:`risjam.storage.schema.COMPRESS_ABOVE`, as every table), atomically; return the file written."""
    out = Path(out) if out is not None else Path(results) / "returns.csv"
    return write_table(compute(results), out, RETURNS)


def summary(table: pd.DataFrame, duration_s: float = 30.0) -> pd.DataFrame:
    """Per system, reward and γ at one T: the mean, smallest and largest per-seed return over seeds."""
    df = table[np.isclose(table["duration_s"], duration_s)]
    g = df.groupby(["algo", "n_elements", "reward", "gamma"], sort=True)["episode_return"]
    return g.agg(seeds="count", mean="mean", seed_min="min", seed_max="max").reset_index()


def _main(argv: Sequence[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="python -m risjam.stats.returns", description=__doc__.split("\n")[0])
    ap.add_argument("results", nargs="?", type=Path, default=Path("results"), help="results directory (default: results)")
    ap.add_argument("--out", type=Path, default=None, help="output CSV (default: RESULTS/returns.csv)")
    args = ap.parse_args(argv)
    try:
        path = write(args.results, args.out)
    except RisjamError as exc:
        print(f"risjam: error: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
    print(f"wrote {path}")
    print(summary(read_table(path, RETURNS)).to_string(index=False, formatters={"gamma": "{:g}".format}, float_format="%.1f"))


if __name__ == "__main__":  # pragma: no cover
    _main()
