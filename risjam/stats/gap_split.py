"""The gap between the learners and the optimum, split into the paper reward's share and the learner's (schema
``GAP_SPLIT``, ``results/gap_split.csv``; the flights of Fig 17: ``GAP_FLIGHTS``, ``results/gap_flights.csv``).

Two optima of one model: the rate-optimal plan (Baseline 3, (P1): the mean rate with (1b)) and the return-optimal
plan (``--hp objective=return``: the learners' own objective, the discounted return of eq-reward from q_0 at
γ = 0.99, no (1b)).  Per learned system at one T:

* reward gap = rate(return-optimal plan) / rate(rate-optimal plan): what a perfect learner of the paper's reward
  would earn, as a share of the optimum -- the paper's design;
* learner gap = return(learner) / return(return-optimal plan), and rate(learner) / rate(return-optimal plan): how
  well the learner gets what its reward asks for -- ours;
* rate(learner) / rate(rate-optimal plan) = reward gap x (rate learner gap).

Rates are means over the test episodes at the nominal jammer (500 per T); returns are those of the committed
trajectory episodes (:mod:`risjam.stats.returns`, the same function for plans and learners), each averaged per
seed; a system's value is the mean over its seeds, with the per-seed range.  Pure functions over tables
(:func:`gap_split`, :func:`gap_flights`), one reader (:func:`compute`) and one writer (:func:`write`;
``python -m risjam.stats.gap_split``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Sequence

import numpy as np
import pandas as pd

from risjam.errors import RisjamError
from risjam.stats.returns import PAPER_GAMMA, flight_returns, return_table, run_distance0
from risjam.storage.gather import gather, indexed_runs, tables
from risjam.storage.schema import BEYOND_VALIDITY, GAP_FLIGHTS, GAP_SPLIT, RETURNS, read_table, validate, write_table

RATE_PLAN = "runs/baseline3-N20"  # the committed rate-optimal plan, relative to the results directory
RETURN_PLAN = "gap/baseline3-return-N20"  # the return-optimal plan (``risjam baseline planner --hp objective=return``)
BOUNDED_RETURN_PLAN = "gap/baseline3-return-N20-all"  # the same under the bounded model
BOUNDED_MODEL = "all"  # the beyond_validity model of every bound at once
#: the models other than the paper's: gap-split model name -> (beyond_validity model, its return-optimal plan)
MODELS = {"bounded": (BOUNDED_MODEL, BOUNDED_RETURN_PLAN),
          "validated": ("validated", "gap/baseline3-return-N20-validated")}
LEARNED = ("td3", "ddpg", "baseline1", "baseline2")  # registry.LEARNED (stats reads tables, not systems)
FIGURE_LEARNER = ("td3", 20)  # the learner drawn in Fig 17 (its seed of the largest return)


def _learned(algo: str) -> bool:
    return str(algo).split("-b")[0] in LEARNED


def _nominal_at(df: pd.DataFrame, duration_s: float) -> pd.DataFrame:
    return df[df["nominal"].astype(bool) & np.isclose(df["duration_s"], duration_s)]


def paper_returns(returns: pd.DataFrame, duration_s: float) -> pd.DataFrame:
    """Rows of a ``RETURNS`` table at T = ``duration_s``: the paper's reward at γ = 0.99 (the learners' objective)."""
    r = returns[(returns["reward"] == "paper") & np.isclose(returns["gamma"], PAPER_GAMMA)
                & np.isclose(returns["duration_s"], duration_s)]
    return r


def plan_rate(episodes: pd.DataFrame, duration_s: float, what: str) -> float:
    """A plan's mean rate over its test episodes at the nominal jammer and T."""
    e = _nominal_at(episodes, duration_s)
    if e.empty:
        raise RisjamError(f"{what}: no test episode at T = {duration_s:g} s")
    return float(e["mean_rate"].mean())


def plan_return(returns: pd.DataFrame, what: str) -> float:
    """A plan's (one seed's) return from its ``RETURNS`` rows (:func:`paper_returns` already applied)."""
    if len(returns) != 1:
        raise RisjamError(f"{what}: expected one return row, found {len(returns)}")
    return float(returns["episode_return"].iloc[0])


def gap_split(learner_returns: pd.DataFrame | None, learner_episodes: pd.DataFrame, rate_plan_rate: float,
              return_plan_rate: float, rate_plan_return: float, return_plan_return: float, duration_s: float = 30.0,
              model: str = "paper") -> pd.DataFrame:
    """The ``GAP_SPLIT`` rows of every learned system of ``learner_episodes`` (a test_episodes table) at T.

    ``learner_returns``: a ``RETURNS`` table (None, or a system missing from it: the return columns are NaN, e.g.
    under a model whose test flights are not recorded); the plans' rates and returns as numbers."""
    eps = _nominal_at(learner_episodes, duration_s)
    eps = eps[eps["algo"].map(_learned)]
    if eps.empty:
        raise RisjamError(f"gap split: no learned system tested at T = {duration_s:g} s")
    rates = eps.groupby(["algo", "n_elements", "seed"], sort=True)["mean_rate"].mean()
    rets = None
    if learner_returns is not None:
        rets = paper_returns(learner_returns, duration_s).set_index(["algo", "n_elements", "seed"])["episode_return"]
    rows = []
    for (algo, n), seed_rates in rates.groupby(level=["algo", "n_elements"], sort=True):
        rate_ratio = seed_rates.to_numpy() / return_plan_rate
        row = {"model": model, "algo": algo, "n_elements": int(n), "duration_s": float(duration_s),
               "seeds": int(len(seed_rates)), "rate_plan_rate": rate_plan_rate, "return_plan_rate": return_plan_rate,
               "reward_gap": return_plan_rate / rate_plan_rate, "rate_plan_return": rate_plan_return,
               "return_plan_return": return_plan_return, "learner_rate": float(seed_rates.mean()),
               "rate_gap": float(rate_ratio.mean()), "rate_gap_min": float(rate_ratio.min()),
               "rate_gap_max": float(rate_ratio.max()), "rate_vs_rate_plan": float(seed_rates.mean()) / rate_plan_rate}
        seeds_ret = rets.reindex(seed_rates.index) if rets is not None else None
        if seeds_ret is not None and seeds_ret.notna().all():
            ratio = seeds_ret.to_numpy() / return_plan_return
            row.update(learner_return=float(seeds_ret.mean()), return_gap=float(ratio.mean()),
                       return_gap_min=float(ratio.min()), return_gap_max=float(ratio.max()))
        else:
            row.update(learner_return=np.nan, return_gap=np.nan, return_gap_min=np.nan, return_gap_max=np.nan)
        rows.append(row)
    return validate(pd.DataFrame(rows, columns=list(GAP_SPLIT.columns)), GAP_SPLIT, where="gap split")


def gap_flights(steps: dict[str, pd.DataFrame], duration_s: float = 30.0) -> pd.DataFrame:
    """The ``GAP_FLIGHTS`` table: flight name -> a test_steps frame holding that one flight (nominal, at T)."""
    parts = []
    for name, df in steps.items():
        f = _nominal_at(df, duration_s).sort_values("t")
        if f.empty or f[["algo", "n_elements", "seed", "episode"]].drop_duplicates().shape[0] != 1:
            raise RisjamError(f"gap flights: {name} is not one flight at T = {duration_s:g} s")
        parts.append(f.assign(flight=name)[list(GAP_FLIGHTS.columns)])
    return validate(pd.concat(parts, ignore_index=True), GAP_FLIGHTS, where="gap flights")


def plan_tables(run_dir: Path, duration_s: float) -> tuple[float, float, pd.DataFrame]:
    """(mean rate, return, test_steps) of a plan's run directory."""
    runs = [r for r in gather([run_dir]) if r.test_dir is not None]
    if not runs:
        raise RisjamError(f"{run_dir}: no tested plan")
    tabs = tables(runs, names=("test_episodes", "test_steps"))
    d0, zeta = run_distance0(runs[0].config)
    ret = paper_returns(return_table(flight_returns(tabs["test_steps"], d0, zeta)), duration_s)
    return plan_rate(tabs["test_episodes"], duration_s, str(run_dir)), plan_return(ret, str(run_dir)), \
        tabs["test_steps"]


def compute(results: str | Path, duration_s: float = 30.0, rate_plan: str | Path | None = None,
            return_plan: str | Path | None = None) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(``GAP_SPLIT``, ``GAP_FLIGHTS``) of ``results`` at the paper's model: the learners of its ``gathered.json``
    (else every run beneath it) and its ``returns.csv``, the plans of :data:`RATE_PLAN` and :data:`RETURN_PLAN`."""
    results = Path(results)
    rate_dir = Path(rate_plan) if rate_plan is not None else results / RATE_PLAN
    return_dir = Path(return_plan) if return_plan is not None else results / RETURN_PLAN
    rate_r, rate_ret, rate_steps = plan_tables(rate_dir, duration_s)
    ret_r, ret_ret, ret_steps = plan_tables(return_dir, duration_s)
    runs = indexed_runs(results)
    runs = [r for r in (gather([results]) if runs is None else runs) if r.test_dir is not None]
    episodes = tables(runs, names=("test_episodes",))["test_episodes"]
    returns = read_table(results / "returns.csv", RETURNS)
    split = gap_split(returns, episodes, rate_r, ret_r, rate_ret, ret_ret, duration_s)
    algo, n = FIGURE_LEARNER
    mine = paper_returns(returns, duration_s)
    mine = mine[(mine["algo"] == algo) & (mine["n_elements"] == n)]
    if mine.empty:
        raise RisjamError(f"gap flights: no {algo} N={n} return at T = {duration_s:g} s")
    seed = int(mine.loc[mine["episode_return"].idxmax(), "seed"])
    learner_run = [r for r in runs if r.config.get("algo") == algo and r.path.name == f"{algo}-N{n}"]
    learner_steps = tables(learner_run, names=("test_steps",))["test_steps"]
    first = lambda df: df[df["episode"] == df["episode"].min()]  # noqa: E731  each system's first test episode
    flights = gap_flights({"rate-plan": first(_nominal_at(rate_steps, duration_s)),
                           "return-plan": first(_nominal_at(ret_steps, duration_s)),
                           "learner": first(_nominal_at(learner_steps[learner_steps["seed"] == seed], duration_s))},
                          duration_s)
    return split, flights


def compute_bounded(results: str | Path, duration_s: float = 30.0, return_plan: str | Path | None = None,
                    model: str = "bounded", validity: pd.DataFrame | None = None) -> pd.DataFrame:
    """The ``GAP_SPLIT`` rows under a bounded model of :data:`MODELS` (``bounded``: ``beyond_validity`` model "all",
    ris_min_distance_m, evm, noise_dbm bounded; ``validated``: the validated preset, every link >= 10 m and a 5 m
    floor besides): the better of Baseline 3's two plans under it (the committed plan flown there, or its re-plan
    for it: both a local optimiser's lower bounds, as in ``findings_validity``) and the learners as committed (rates
    of ``beyond_validity.csv``), the return-optimal plan of the model's entry in :data:`MODELS`.  The learners' and
    the rate plan's returns are NaN: their test flights under that model are not recorded.  ``validity``: the
    ``beyond_validity`` table, if already read (else it is read from ``results``)."""
    if model not in MODELS:
        raise RisjamError(f"gap split: unknown model {model!r}; models: paper, {', '.join(MODELS)}")
    validity_model, plan_dir = MODELS[model]
    results = Path(results)
    bv = read_table(results / "beyond_validity.csv", BEYOND_VALIDITY) if validity is None else validity
    bv = bv[(bv["model"] == validity_model) & np.isclose(bv["duration_s"], duration_s)].assign(nominal=True)
    planner = bv[bv["algo"] == "baseline3"]  # the committed plan flown under the bounds, and its re-plan for them
    if planner.empty:
        raise RisjamError(f"gap split: beyond_validity.csv has no Baseline 3 under model {validity_model!r} "
                          f"at T = {duration_s:g} s (risjam beyond validity)")
    rate_plan_rate = max(plan_rate(g, duration_s, f"{model} rate-optimal plan ({plan})")
                         for plan, g in planner.groupby("plan", sort=True))
    learners = bv[(bv["plan"] == "committed") & bv["algo"].map(_learned)]
    ret_r, ret_ret, _ = plan_tables(Path(return_plan) if return_plan is not None else results / plan_dir,
                                     duration_s)
    return gap_split(None, learners, rate_plan_rate, ret_r,
                     float("nan"), ret_ret, duration_s, model=model)


def write(results: str | Path, duration_s: float = 30.0) -> list[Path]:
    """Write ``results/gap_split.csv`` (the paper's model, and each model of :data:`MODELS` whose return-optimal
    plan exists) and ``results/gap_flights.csv`` (atomically); return the files."""
    split, flights = compute(results, duration_s)
    models = [m for m, (_, plan) in MODELS.items() if (Path(results) / plan).is_dir()]
    validity = read_table(Path(results) / "beyond_validity.csv", BEYOND_VALIDITY) if models else None  # read once
    extra = [compute_bounded(results, duration_s, model=m, validity=validity) for m in models]
    split = pd.concat([split, *extra], ignore_index=True)
    return [write_table(split, Path(results) / "gap_split.csv", GAP_SPLIT),
            write_table(flights, Path(results) / "gap_flights.csv", GAP_FLIGHTS)]


def _main(argv: Sequence[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="python -m risjam.stats.gap_split", description=__doc__.split("\n")[0])
    ap.add_argument("results", nargs="?", type=Path, default=Path("results"),
                    help="results directory (default: results)")
    ap.add_argument("--duration", type=float, default=30.0, help="mission duration T, s (default 30)")
    args = ap.parse_args(argv)
    try:
        paths = write(args.results, args.duration)
    except RisjamError as exc:
        print(f"risjam: error: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
    for p in paths:
        print(f"wrote {p}")
    print(read_table(paths[0], GAP_SPLIT).to_string(index=False, float_format="%.3f"))


if __name__ == "__main__":  # pragma: no cover
    _main()
