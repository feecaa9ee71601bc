"""The reference check's verdicts (issue #30 item 3): our TD3 / DDPG against Stable-Baselines3's, per task.

From the learning curves of ``reference_eval.csv`` (:mod:`risjam.protocol.reference_tasks`), each seed gives one
number per metric, and the seed is the unit (as in every verdict of the REPORT):

* ``final``: the mean of the seed's last :data:`FINAL_EVALS` evaluations (the end of training, with less noise than
  the last evaluation alone);
* ``curve``: the mean of all its evaluations after step 0 (the area under the learning curve over the budget: how
  fast it learns, not only where it ends).

``reference_final.csv``: per (task, algo, impl, metric) the mean over seeds with its 95 % Welch (one-sample t) CI;
``reference_diff.csv``: per (task, algo, metric) ours - SB3 with its Welch CI, Welch's p and the exact permutation p
over seeds (:func:`risjam.stats.statistics.welch_contrast`, :func:`~risjam.stats.statistics.permutation_p`).
"No difference detected" is not a proof of equality: the CI says how large a difference the seeds still allow.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from risjam.errors import RisjamError
from risjam.stats.markdown import table
from risjam.stats.statistics import Term, permutation_p, verdict, welch_contrast

#: the evaluations at the end of a run that make its ``final`` score
FINAL_EVALS = 3
METRICS = ("final", "curve")
VERDICT_WORDS = ("ours higher", "ours lower", "no difference detected")


def per_seed(evals: pd.DataFrame) -> pd.DataFrame:
    """One row per (task, algo, impl, seed) with its ``final`` and ``curve`` scores and its step budget."""
    if evals.empty:
        raise RisjamError("reference check: no evaluations")
    rows = []
    for (task, algo, impl, seed), g in evals.groupby(["task", "algo", "impl", "seed"], sort=True):
        g = g.sort_values("step")
        later = g[g["step"] > 0]["eval_return"].to_numpy(float)
        if later.size == 0:
            raise RisjamError(f"reference check: {impl} {algo} {task} seed {seed} has no evaluation after step 0")
        rows.append({"task": task, "algo": algo, "impl": impl, "seed": int(seed), "steps": int(g["step"].max()),
                     "final": float(later[-FINAL_EVALS:].mean()), "curve": float(later.mean())})
    return pd.DataFrame(rows)


def _term(values: np.ndarray, name: str) -> Term:
    return Term(name, 1.0, np.asarray(values, float), np.zeros((1, len(values))), True)


def final_table(evals: pd.DataFrame) -> pd.DataFrame:
    """``reference_final``: per (task, algo, impl, metric) mean, sd, Welch CI and range over seeds."""
    seeds = per_seed(evals)
    rows = []
    for (task, algo, impl), g in seeds.groupby(["task", "algo", "impl"], sort=True):
        for metric in METRICS:
            v = g[metric].to_numpy(float)
            w = welch_contrast([_term(v, impl)])
            rows.append({"task": task, "algo": algo, "impl": impl, "metric": metric, "seeds": int(v.size),
                         "steps": int(g["steps"].max()), "mean": float(v.mean()),
                         "sd": float(v.std(ddof=1)) if v.size > 1 else float("nan"), "ci_lo": w["t_lo"],
                         "ci_hi": w["t_hi"], "worst_seed": float(v.min()), "best_seed": float(v.max())})
    return pd.DataFrame(rows)


def diff_table(evals: pd.DataFrame) -> pd.DataFrame:
    """``reference_diff``: per (task, algo, metric) with both implementations, ours - SB3, Welch CI and p's."""
    seeds = per_seed(evals)
    rows = []
    for (task, algo), g in seeds.groupby(["task", "algo"], sort=True):
        ours, sb3 = g[g["impl"] == "ours"], g[g["impl"] == "sb3"]
        if ours.empty or sb3.empty:
            continue
        for metric in METRICS:
            a, b = ours[metric].to_numpy(float), sb3[metric].to_numpy(float)
            terms = [_term(a, "ours"), Term("sb3", -1.0, b, np.zeros((1, b.size)), True)]
            w = welch_contrast(terms)
            rows.append({"task": task, "algo": algo, "metric": metric, "seeds_ours": int(a.size),
                         "seeds_sb3": int(b.size), "ours": float(a.mean()), "sb3": float(b.mean()),
                         "diff": float(a.mean() - b.mean()), "ci_lo": w["t_lo"], "ci_hi": w["t_hi"],
                         "p_value": w["p_value"], "p_perm": permutation_p(terms),
                         "verdict": verdict(w["t_lo"], w["t_hi"], +1, VERDICT_WORDS)})
    return pd.DataFrame(rows, columns=["task", "algo", "metric", "seeds_ours", "seeds_sb3", "ours", "sb3", "diff",
                                       "ci_lo", "ci_hi", "p_value", "p_perm", "verdict"])


def _num(v: float) -> str:
    return "–" if not np.isfinite(v) else f"{v:.1f}"


def _p(v: float) -> str:
    return "–" if not np.isfinite(v) else "< 0.001" if v < 0.001 else f"{v:.3f}"


def reference_markdown(results: str | Path) -> str:
    """The REPORT's table of the reference check from ``results/reference/`` ("" when it was not run)."""
    from risjam.storage.schema import REFERENCE_DIFF, REFERENCE_FINAL, has_table, read_table

    root = Path(results) / "reference"
    if not (has_table(root / "reference_final.csv") and has_table(root / "reference_diff.csv")):
        return ""
    fin = read_table(root / "reference_final.csv", REFERENCE_FINAL)
    dif = read_table(root / "reference_diff.csv", REFERENCE_DIFF)
    fin = fin.set_index(["task", "algo", "impl", "metric"])
    rows = []
    for r in dif.itertuples(index=False):
        side = {impl: fin.loc[(r.task, r.algo, impl, r.metric)] for impl in ("ours", "sb3")}
        rows.append([r.task, r.algo.upper(), r.metric, f"{r.seeds_ours} / {r.seeds_sb3}",
                     *(f"{_num(s['mean'])} [{_num(s['ci_lo'])}, {_num(s['ci_hi'])}]" for s in side.values()),
                     f"{_num(r.diff)} [{_num(r.ci_lo)}, {_num(r.ci_hi)}]", _p(r.p_value), _p(r.p_perm), r.verdict])
    steps = ", ".join(f"{t} {int(g['steps'].max())}" for t, g in fin.reset_index().groupby("task"))
    return ("\n### Reference check: our TD3 / DDPG beside Stable-Baselines3 (results/reference/, "
            "figures/fig_reference)\n\n"
            f"Undiscounted evaluation return, identical hyperparameters and budgets (steps per seed: {steps}); final "
            f"= mean of a seed's last {FINAL_EVALS} evaluations, curve = mean of all its evaluations (area under the "
            "learning curve); mean over seeds [95 % Welch CI]; ours − SB3 with Welch's and the exact permutation p "
            "over seeds.\n\n"
            + table(["task", "algorithm", "metric", "seeds (ours / SB3)", "ours", "SB3", "ours − SB3", "p (Welch)",
                     "p (perm.)", "verdict"], rows) + "\n")


__all__ = ["FINAL_EVALS", "METRICS", "diff_table", "final_table", "per_seed", "reference_markdown"]
