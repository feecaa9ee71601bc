"""Baseline 3 with a RIS stand-off: the planner's rate and the learners' optimality gap against plans that keep
``ris_standoff_m`` from q_R (schema ``STANDOFF``, ``results/sensitivity/standoff/standoff.csv``).

Why: the committed plan (stand-off 1 m, the reference distance of ρ) passes 1.4 m from the RIS and earns most of
its rate within 10 m of it, inside N = 20's far-field distance (8.2 m at ~755 MHz), where the channel model is not
valid; the optimality gap of the learners (:func:`risjam.stats.measures.optimality_gap`) is then measured against
an inadmissible plan.  A sweep over the stand-off (``risjam sweep --systems baseline3-N20 --grid
ris_standoff_m=1,5,10,20``, :mod:`risjam.orchestration.sweep`) gives one planner run per stand-off; this module turns
their test tables and the committed learned systems' into one row per (plan, stand-off, T, learned system), where
plan is ``sweep`` (the sweep's runs, planned by one version of the code) or ``committed`` (``results/runs/
baseline3-N20``, the plan the REPORT's optimality gap uses: 1 m, planned by an earlier version; the same settings
planned now give another local optimum, so both are kept):

* the planner's mean rate over the test episodes with its 95 % CI (percentile of the episode bootstrap that
  :func:`~risjam.stats.measures.system_scores` draws, the one the gap is paired with);
* its closest approach to q_R and the share of its summed rate earned within ``radius_m`` (10 m) of q_R, from the
  per-slot trajectory episodes of its test (:func:`risjam.stats.findings.ris_proximity`; the plan is one fixed
  flight, so the positions are the same in every episode, only the fading differs);
* each learned system's rate as a fraction of that plan's (:func:`~risjam.stats.measures.optimality_gap`, its
  two-stage bootstrap CI), at the nominal jammer.

:func:`standoff_table` is pure (tidy frames in, the table out); :func:`build` reads the committed CSVs
(``python -m risjam.stats.standoff results``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np
import pandas as pd

from risjam.errors import RisjamError
from risjam.stats.findings import ris_proximity
from risjam.stats.measures import optimality_gap, system_scores
from risjam.stats.statistics import is_learned, percentile_ci, system_label
from risjam.storage.schema import STANDOFF

STANDOFF_DIR = Path("sensitivity") / "standoff"
STANDOFF_CSV = "standoff.csv"
DURATIONS_S = (30.0, 40.0)
COMMITTED_PLANNER = "baseline3-N20"
RADIUS_M = 10.0  # N = 20's far-field distance 8.2 m lies inside


def _share_within(steps: pd.DataFrame, q_ris: Sequence[float], radius_m: float) -> tuple[float, float]:
    """(closest approach to q_R, share of the summed rate within ``radius_m``) of one system's trajectory rows."""
    prox = ris_proximity(steps, q_ris, nominal_only=True)
    if len(prox) != 1:
        raise RisjamError(f"expected one planner trajectory per (stand-off, T), found {len(prox)}")
    col = f"share_{radius_m:g}m"
    if col not in prox:
        raise RisjamError(f"no share within {radius_m:g} m in ris_proximity (radii: {list(prox.columns)})")
    return float(prox.closest_m.iloc[0]), float(prox[col].iloc[0])


def standoff_table(planner_episodes: pd.DataFrame, planner_steps: pd.DataFrame, learned_episodes: pd.DataFrame,
                   q_ris: Sequence[float], durations_s: Sequence[float] = DURATIONS_S,
                   radius_m: float = RADIUS_M) -> pd.DataFrame:
    """One row per (plan, stand-off, T, learned system) (schema ``STANDOFF``).

    ``planner_episodes`` / ``planner_steps``: the planner runs' ``test_episodes`` / ``test_steps`` rows with columns
    ``plan`` (a name for the run) and ``standoff_m`` (the RIS stand-off the plan kept); ``learned_episodes``: test
    episodes of the systems to measure (only learned systems at the nominal jammer count).  A T missing for a plan
    is a RisjamError; a learned system not tested at T is left out of that T's rows."""
    for name, df in (("planner_episodes", planner_episodes), ("planner_steps", planner_steps)):
        if not {"plan", "standoff_m"} <= set(df.columns):
            raise RisjamError(f"{name} needs 'plan' and 'standoff_m' columns")
    learned = learned_episodes[learned_episodes.nominal.astype(bool)
                               & np.array([is_learned(str(a)) for a in learned_episodes.algo], dtype=bool)]
    learned_scores = system_scores(learned)
    rows = []
    plans = planner_episodes[["plan", "standoff_m"]].drop_duplicates().sort_values(["plan", "standoff_m"])
    for plan_name, s in plans.itertuples(index=False):
        eps = planner_episodes[(planner_episodes.plan == plan_name) & np.isclose(planner_episodes.standoff_m, s)
                               & planner_episodes.nominal.astype(bool)]
        steps = planner_steps[(planner_steps.plan == plan_name) & np.isclose(planner_steps.standoff_m, s)]
        if eps[["algo", "n_elements"]].drop_duplicates().shape[0] != 1:
            raise RisjamError(f"stand-off {s:g} m: expected one planner system, found "
                              f"{eps[['algo', 'n_elements']].drop_duplicates().to_dict('records')}")
        planner_name = system_label(str(eps.algo.iloc[0]), int(eps.n_elements.iloc[0]))
        p_scores = system_scores(eps)[planner_name]
        if p_scores.seeds.size != 1:
            raise RisjamError(f"stand-off {s:g} m: the planner has one plan, found seeds {list(p_scores.seeds)}")
        scores = {**{k: v for k, v in learned_scores.items() if k != planner_name}, planner_name: p_scores}
        for dur in durations_s:
            hit = np.nonzero(np.isclose(p_scores.durations, dur))[0]
            if hit.size == 0:
                raise RisjamError(f"stand-off {s:g} m: the planner was not tested at T = {dur:g} s")
            j = int(hit[0])
            rate = float(p_scores.point["mean_rate"][0, j])
            lo, hi = percentile_ci(p_scores.replicates["mean_rate"][:, 0, j])
            closest, share = _share_within(steps[np.isclose(steps.duration_s, dur)], q_ris, radius_m)
            planner = {"plan": str(plan_name), "standoff_m": float(s), "duration_s": float(dur), "planner_rate": rate,
                       "planner_ci_lo": lo, "planner_ci_hi": hi, "planner_episodes": int(p_scores.episodes[0, j]),
                       "planner_reached": float(p_scores.point["reached"][0, j]), "closest_m": closest,
                       "share_within_10m": share}
            gap = optimality_gap(scores, float(dur), planner_name)
            for g in gap.itertuples():
                rows.append({**planner, "system": g.system, "algo": g.algo, "n_elements": int(g.n_elements),
                             "seeds": int(g.seeds), "rate": g.rate, "fraction": g.fraction, "ci_lo": g.ci_lo,
                             "ci_hi": g.ci_hi, "reached": g.reached})
    return pd.DataFrame(rows, columns=list(STANDOFF.columns))


def planner_tables(sweep_dir: str | Path, committed: str | Path | None = None
                   ) -> tuple[pd.DataFrame, pd.DataFrame, list[float]]:
    """The planner runs under ``<sweep_dir>/runs`` (plan ``sweep``) and the run ``committed`` (plan ``committed``):
    their test episodes and steps with ``plan`` and ``standoff_m`` (the stand-off each plan kept,
    max(standoff_m, ris_standoff_m) of its recorded settings), and q_R."""
    from risjam.storage.gather import gather, tables
    from risjam.systems.planner import recorded_planner_config

    runs = [("sweep", r) for r in gather([Path(sweep_dir) / "runs"], complete_only=True) if "planner" in r.config]
    if not runs:
        raise RisjamError(f"{sweep_dir}: no complete planner runs under runs/")
    if committed is not None:
        runs += [("committed", r) for r in gather([Path(committed)]) if "planner" in r.config and r.test_dir]
    eps, steps, q_ris = [], [], None
    for plan_name, run in runs:
        tabs = tables([run], names=("test_episodes", "test_steps"))
        s = recorded_planner_config(run.config["planner"]).ris_distance_m
        eps.append(tabs["test_episodes"].assign(plan=plan_name, standoff_m=s))
        steps.append(tabs["test_steps"].assign(plan=plan_name, standoff_m=s))
        q = list(map(float, run.config["scenario"]["q_ris"]))
        if q_ris is not None and not np.allclose(q, q_ris):
            raise RisjamError(f"{run.path}: another q_R ({q}) than the other planner runs ({q_ris})")
        q_ris = q
    eps_all = pd.concat(eps, ignore_index=True)
    dup = eps_all.groupby(["plan", "standoff_m"]).apply(
        lambda g: g[["seed", "duration_s", "episode"]].duplicated().any(), include_groups=False)
    if dup.any():
        raise RisjamError(f"{sweep_dir}: several planner runs keep the same stand-off "
                          f"{list(dup[dup].index)} m (e.g. ris_standoff_m = 0 and 1)")
    return eps_all, pd.concat(steps, ignore_index=True), q_ris


def build(results: str | Path, sweep_dir: str | Path | None = None) -> pd.DataFrame:
    """:func:`standoff_table` from the committed CSVs: the planner runs of ``sweep_dir`` (default
    ``<results>/sensitivity/standoff``), the committed plan ``<results>/runs/baseline3-N20`` and the learned systems
    of ``results`` (its gathered runs)."""
    from risjam.storage.gather import gathered_tables

    results = Path(results)
    sweep_dir = Path(sweep_dir) if sweep_dir is not None else results / STANDOFF_DIR
    committed = results / "runs" / COMMITTED_PLANNER
    p_eps, p_steps, q_ris = planner_tables(sweep_dir, committed if committed.is_dir() else None)
    test = gathered_tables(results, ("test_episodes",)).get("test_episodes")
    if test is None:
        raise RisjamError(f"{results}: no test_episodes of the committed systems")
    durations = [float(t) for t in DURATIONS_S if np.isclose(p_eps.duration_s, t).any()]
    return standoff_table(p_eps, p_steps, test, q_ris, durations)


def _main(argv: Sequence[str] | None = None) -> None:
    """``python -m risjam.stats.standoff RESULTS [--sweep DIR]``: write ``<sweep>/standoff.csv``."""
    import argparse

    from risjam.storage.schema import write_table

    ap = argparse.ArgumentParser(description=_main.__doc__)
    ap.add_argument("results", type=Path)
    ap.add_argument("--sweep", type=Path, default=None,
                    help="the stand-off sweep (default RESULTS/sensitivity/standoff)")
    args = ap.parse_args(argv)
    sweep_dir = args.sweep if args.sweep is not None else args.results / STANDOFF_DIR
    table = build(args.results, sweep_dir)
    path = write_table(table, sweep_dir / STANDOFF_CSV, STANDOFF, compress=False)
    print(f"wrote {path} ({len(table)} rows)")


if __name__ == "__main__":  # pragma: no cover
    _main()
