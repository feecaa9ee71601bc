"""Which results survive a physically bounded model (Fig 16), as numbers with CIs, from the tidy CSVs alone.

``beyond_validity.csv`` (``risjam.protocol.validity``) holds every system re-tested under each bound of the model and
under all of them; its paper-model side is ``test_episodes`` (the same test episodes: common random numbers).

* :func:`validity_effects` -> ``findings_validity.csv``: per system, plan and model at T, the mean rate under the
  bounded model minus the paper's, paired per seed and episode (the same policy on the same fading), with its 95 %
  two-stage CI, the goal-reach fractions, and the optimality gap under the bounded model: the rate as a fraction of
  the best Baseline 3 plan flown under that model (:func:`risjam.stats.measures.optimality_gap` on that model's
  episodes): the re-plan for the model or the committed plan, whichever earns more (a local optimiser's plans are
  lower bounds of the optimum; ``planner_plan`` says which).  Baseline 3's re-planned row compares the re-plan with
  the committed plan under the paper's model.
* :func:`validity_claims` -> ``validity_claims.csv``: every claim of ``claims.csv`` decided again on the test episodes
  under all bounds (:func:`bounded_episodes`) with the same estimator and rule (:mod:`risjam.stats.claims`), beside
  its paper-model verdict.  A training-curve claim is "Not re-tested" (nothing was re-trained).  For a verdict that
  flips, ``cause`` names the seeds whose removal from the bounded test alone restores the paper-model verdict
  (leave one seed out, per learned system of the claim), or says that no single seed does.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd

from risjam.stats.claims import Claim, claims_for, evaluate_claims
from risjam.stats.measures import PLANNER_SYSTEM, SystemScores, optimality_gap, system_scores
from risjam.stats.statistics import (N_BOOT, at_duration, common_episodes, difference, episode_counts, episode_term,
                                     is_learned, outcome_cube, system_label)
from risjam.storage.schema import BEYOND_VALIDITY, FINDINGS_VALIDITY, VALIDITY_CLAIMS, read_optional

ALL = "all"
PLANNER = "baseline3"
NOT_RETESTED = "Not re-tested"
_EPISODE_COLUMNS = ["algo", "n_elements", "seed", "duration_s", "episode", "mean_rate", "final_distance", "reached"]


def _as_test(df: pd.DataFrame) -> pd.DataFrame:
    """Rows of beyond_validity as a nominal ``test_episodes``-like frame (what ``system_scores`` reads)."""
    return df[_EPISODE_COLUMNS].assign(nominal=True).reset_index(drop=True)


def bounded_episodes(validity: pd.DataFrame, model: str) -> pd.DataFrame:
    """The test episodes under ``model`` as a nominal ``test_episodes``-like frame: every system's committed flight
    (Baseline 3's committed plan; no claim compares Baseline 3)."""
    return _as_test(validity[(validity["model"] == model) & (validity["plan"] == "committed")])


def _paper_rows(test_episodes: pd.DataFrame, algo: str, n: int, duration_s: float) -> pd.DataFrame:
    te = at_duration(test_episodes[test_episodes["nominal"]], duration_s)
    return te[(te["algo"] == algo) & (te["n_elements"] == n)]


def _gap_table(validity: pd.DataFrame, model: str, duration_s: float, n_boot: int) -> tuple[pd.DataFrame, str]:
    """optimality_gap under ``model`` against the best Baseline 3 plan flown under it (the committed plan or the
    re-plan for the model, whichever earns more: the planner is a local optimiser, so each is a lower bound of the
    model's optimum), and which plan that is; the other plan is one more row, ``<planner> (<plan> plan)``."""
    df = at_duration(validity[validity["model"] == model], duration_s)
    labels = sorted({system_label(a, n) for a, n in zip(df.algo, df.n_elements) if a == PLANNER})
    planner = PLANNER_SYSTEM if PLANNER_SYSTEM in labels or not labels else labels[0]
    mine = df[[system_label(a, n) == planner for a, n in zip(df.algo, df.n_elements)]]
    plans = {str(p): g for p, g in mine.groupby("plan")}
    if not plans:
        return optimality_gap({}, duration_s, planner).set_index("system"), ""
    best = max(sorted(plans), key=lambda p: plans[p]["mean_rate"].mean())
    others = df[(df["algo"] != PLANNER) & (df["plan"] == "committed")]
    scores = system_scores(_as_test(pd.concat([others, plans[best]])), n_boot)
    for name, g in plans.items():
        if name != best:
            scores[f"{planner} ({name} plan)"] = system_scores(_as_test(g), n_boot)[planner]
    return optimality_gap(scores, duration_s, planner).set_index("system"), best


def validity_effects(validity: pd.DataFrame, test_episodes: pd.DataFrame, duration_s: float = 30.0,
                     n_boot: int = N_BOOT) -> pd.DataFrame:
    """``findings_validity`` (module docstring) at T = ``duration_s``."""
    df = at_duration(validity, duration_s)
    gaps = {m: _gap_table(validity, m, duration_s, n_boot) for m in df["model"].unique()}  # (table, best plan)
    rows = []
    for (algo, n, plan, model), g in df.groupby(["algo", "n_elements", "plan", "model"], sort=True):
        paper = _paper_rows(test_episodes, algo, n, duration_s)  # a re-plan: against the committed plan's rows
        paper = paper[paper["seed"].isin(g["seed"].unique())]  # the seeds flown under the bound (all of the policy's)
        if paper.empty:
            continue
        episodes = common_episodes(g[["seed", "episode", "mean_rate"]], paper[["seed", "episode", "mean_rate"]])
        counts = episode_counts(duration_s, episodes.size, n_boot)
        learned = is_learned(str(algo))
        bounded_cube = outcome_cube(g, [], [()], episodes)[0]
        paper_cube = outcome_cube(paper, [], [()], episodes)[0]
        system = system_label(algo, n)
        d, lo, hi = difference(episode_term(system, bounded_cube - paper_cube, counts, learned), None,
                               f"validity-{algo}-{n}-{plan}-{model}")
        reached = outcome_cube(g, [], [()], episodes, "reached")[0]
        paper_reached = outcome_cube(paper, [], [()], episodes, "reached")[0]
        table, best = gaps[model]
        gap_key = f"{system} ({plan} plan)" if algo == PLANNER else system
        gap = table.loc[gap_key] if gap_key in table.index else None
        if algo == PLANNER and plan == best:  # the reference plan of its model
            gap = pd.Series({"planner_rate": bounded_cube.mean(), "fraction": 1.0, "ci_lo": 1.0, "ci_hi": 1.0})
        nan = float("nan")
        rows.append({"system": system, "algo": algo, "n_elements": n, "plan": plan, "model": model,
                     "duration_s": duration_s, "seeds": bounded_cube.shape[0], "episodes": episodes.size,
                     "paper_rate": float(paper_cube.mean()), "rate": float(bounded_cube.mean()), "diff": d,
                     "ci_lo": lo, "ci_hi": hi, "ratio": float(bounded_cube.mean() / paper_cube.mean()),
                     "paper_reached": float(paper_reached.mean()), "reached": float(reached.mean()),
                     "planner_plan": best if gap is not None else "",
                     "planner_rate": float(gap.planner_rate) if gap is not None else nan,
                     "fraction": float(gap.fraction) if gap is not None else nan,
                     "fraction_ci_lo": float(gap.ci_lo) if gap is not None else nan,
                     "fraction_ci_hi": float(gap.ci_hi) if gap is not None else nan})
    return pd.DataFrame(rows, columns=list(FINDINGS_VALIDITY.columns))


def _without_seed(sc: SystemScores, i: int) -> SystemScores:
    keep = np.arange(sc.seeds.size) != i
    return replace(sc, seeds=sc.seeds[keep], point={m: v[keep] for m, v in sc.point.items()},
                   replicates={m: v[:, keep] for m, v in sc.replicates.items()}, episodes=sc.episodes[keep])


def _cause(claim: Claim, scores: dict[str, SystemScores], conv: pd.DataFrame, paper_verdict: str) -> str:
    """The seeds whose removal from the bounded test restores ``paper_verdict`` (``system seed k; ...``)."""
    found = []
    for system in dict.fromkeys(s for s, _ in (*claim.side_a, *claim.side_b)):
        sc = scores[system]
        if not sc.learned or sc.seeds.size < 3:
            continue
        for i, seed in enumerate(sc.seeds):
            table, _ = evaluate_claims([claim], {**scores, system: _without_seed(sc, i)}, conv)
            if len(table) and table["verdict"].iloc[0] == paper_verdict:
                found.append(f"{system} seed {int(seed)}")
    return "; ".join(found) if found else "no single seed"


def validity_claims(validity: pd.DataFrame, claims: pd.DataFrame, conv: pd.DataFrame, n_boot: int = N_BOOT
                    ) -> pd.DataFrame:
    """``validity_claims`` (module docstring): each row of ``claims`` (claims.csv) with its verdict under all bounds."""
    scores = system_scores(bounded_episodes(validity, ALL), n_boot)
    by_id = {c.claim_id: c for c in claims_for(scores)}
    bounded, _ = evaluate_claims(list(by_id.values()), scores, conv)
    bounded = bounded.set_index("claim_id")
    rows = []
    for _, c in claims.iterrows():
        row = {k: c[k] for k in ("claim_id", "group", "statement", "metric", "duration", "system_a", "system_b",
                                 "paper_direction", "verdict", "diff", "ci_lo", "ci_hi", "p_value",
                                 "verdict_bootstrap")}
        nan = float("nan")
        b = bounded.loc[c.claim_id] if (c["duration"] != "training" and c.claim_id in bounded.index) else None
        if b is None or b["duration"] != c["duration"]:
            row.update(bounded_verdict=NOT_RETESTED, bounded_diff=nan, bounded_ci_lo=nan, bounded_ci_hi=nan,
                       bounded_p_value=nan, bounded_verdict_bootstrap=NOT_RETESTED, flipped=False, cause="")
        else:
            flipped = b["verdict"] != c["verdict"]
            row.update(bounded_verdict=b["verdict"], bounded_diff=float(b["diff"]), bounded_ci_lo=float(b["ci_lo"]),
                       bounded_ci_hi=float(b["ci_hi"]), bounded_p_value=float(b["p_value"]),
                       bounded_verdict_bootstrap=b["verdict_bootstrap"], flipped=bool(flipped),
                       cause=_cause(by_id[c.claim_id], scores, conv, c["verdict"]) if flipped else "")
        rows.append(row)
    return pd.DataFrame(rows, columns=list(VALIDITY_CLAIMS.columns))


def read_validity(results: str | Path) -> pd.DataFrame | None:
    """``<results>/beyond_validity.csv`` (or .csv.gz), None when the experiment was not run."""
    return read_optional(Path(results) / f"{BEYOND_VALIDITY.name}.csv", BEYOND_VALIDITY)
