"""The reference check's learning curves (issue #30 item 3): our TD3 / DDPG beside Stable-Baselines3's, one panel
per (task, algorithm), the evaluation return's mean over seeds with its 95 % Welch (Student-t) band, from
``reference_eval.csv`` (schema ``REFERENCE_EVAL``) alone."""

from __future__ import annotations

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from risjam.figures.data import require
from risjam.figures.style import COLUMN_W, PAGE_W, new_figure, style
from risjam.stats.statistics import Term, welch_contrast

#: implementation -> (legend label, colour, line style)
IMPL_STYLE = {"ours": ("risjam (ours)", "#1f77b4", "-"), "sb3": ("Stable-Baselines3", "#d62728", "--")}
_ALGO_NAMES = {"td3": "TD3", "ddpg": "DDPG"}


def curve(g: pd.DataFrame) -> pd.DataFrame:
    """Per step of one (impl, algo, task): seeds, mean return and its 95 % Welch (one-sample t) CI over seeds."""
    rows = []
    for step, s in g.groupby("step", sort=True):
        v = s["eval_return"].to_numpy(float)
        w = welch_contrast([Term("", 1.0, v, np.zeros((1, v.size)), True)])
        rows.append({"step": int(step), "seeds": int(v.size), "mean": float(v.mean()), "lo": w["t_lo"],
                     "hi": w["t_hi"]})
    return pd.DataFrame(rows)


def fig_reference(evals: pd.DataFrame) -> Figure:
    """Learning curves of ``evals`` (schema ``REFERENCE_EVAL``): rows = tasks, columns = algorithms, ours vs SB3."""
    require(evals, "fig_reference", "reference_eval")
    tasks = sorted(evals["task"].unique())
    algos = [a for a in ("td3", "ddpg") if a in set(evals["algo"])] + sorted(set(evals["algo"]) - {"td3", "ddpg"})
    with style():
        fig = new_figure(COLUMN_W if len(algos) == 1 else PAGE_W, 0.4 + 2.0 * len(tasks))
        axes = np.atleast_2d(fig.subplots(len(tasks), len(algos), squeeze=False))
        for i, task in enumerate(tasks):
            for j, algo in enumerate(algos):
                ax = axes[i, j]
                sub = evals[(evals["task"] == task) & (evals["algo"] == algo)]
                for impl, (label, color, ls) in {**IMPL_STYLE, **{k: (k, "0.4", ":") for k in
                                                                   set(sub["impl"]) - set(IMPL_STYLE)}}.items():
                    g = sub[sub["impl"] == impl]
                    if g.empty:
                        continue
                    c = curve(g)
                    n = int(c["seeds"].max())
                    x = c["step"] / 1000.0
                    ax.plot(x, c["mean"], color=color, ls=ls, lw=1.1, label=f"{label}, {n} seed{'s' * (n > 1)}")
                    finite = np.isfinite(c["lo"]) & np.isfinite(c["hi"])
                    ax.fill_between(x[finite], c["lo"][finite], c["hi"][finite], color=color, alpha=0.18, lw=0)
                ax.set_title(f"{_ALGO_NAMES.get(algo, algo)} on {task}")
                ax.set_xlabel("env steps (thousands)")
                if j == 0:
                    ax.set_ylabel("evaluation return")
                ax.legend(loc="lower right", frameon=False)
        fig.suptitle("Reference check: mean over seeds, band: 95 % Student-t CI over seeds", fontsize=7)
    return fig


__all__ = ["IMPL_STYLE", "curve", "fig_reference"]
