"""Sensitivity figure of a sweep: test rate and finishing distance at one T against each swept key, per system.

Reads ``sweep.csv`` alone (schema :func:`risjam.storage.schema.sweep_table`).  One column of panels per swept key: the
``--grid`` keys share one panel (x = the first grid key, the others as separate lines), every ``--vary`` key gets its
own, drawn from its points plus the default point.  Each point shows the mean over training seeds with a 95 %
Student-t interval over seeds (with 3 seeds a percentile bootstrap cannot reach 95 % coverage; the t interval is the
honest small-sample choice) and every seed as a light dot.  The finishing-distance panels draw the goal radius.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from scipy import stats

from risjam.errors import RisjamError
from risjam.figures.style import COLUMN_W, new_figure, style, system_style
from risjam.storage.schema import SWEEP_METRICS


def seed_ci(values: np.ndarray, level: float = 0.95) -> tuple[float, float, float]:
    """(mean, lo, hi): Student-t interval of the mean over seeds; a single seed gives a zero-width interval."""
    v = np.asarray(values, dtype=float)
    m = float(v.mean())
    if v.size < 2:
        return m, m, m
    half = float(stats.t.ppf(0.5 + level / 2, v.size - 1) * v.std(ddof=1) / np.sqrt(v.size))
    return m, m - half, m + half


def _as_axis(values: pd.Series) -> tuple[np.ndarray, list[str] | None]:
    """Numeric x if every value parses as a number, else categorical positions and their labels."""
    try:
        return values.astype(float).to_numpy(), None
    except ValueError:
        labels = list(dict.fromkeys(values))
        return values.map({v: i for i, v in enumerate(labels)}).to_numpy(dtype=float), labels


def panels(sweep: pd.DataFrame) -> list[tuple[str, pd.DataFrame]]:
    """(x key, rows) per panel: the grid keys' panel and one per varied key (its points + the default point)."""
    keys = [c for c in sweep.columns if c not in SWEEP_METRICS]
    vary = [k for k in dict.fromkeys(sweep["varied"]) if k != "none"]
    grid = [k for k in keys if k not in vary]
    base = sweep[sweep["varied"] == "none"]
    out = []
    if grid:
        out.append((grid[0], base))
    for k in vary:
        out.append((k, pd.concat([base, sweep[sweep["varied"] == k]])))
    return out


def sensitivity(sweep: pd.DataFrame, duration_s: float | None = None) -> Figure:
    """Mean test rate (top) and median finishing distance (bottom) at T = ``duration_s`` against each swept key.

    ``duration_s`` defaults to 30 s (the training duration) when the sweep tested it, else its longest T.
    """
    if sweep.empty:
        raise RisjamError("sweep.csv has no rows")
    if duration_s is None:
        duration_s = 30.0 if np.isclose(sweep["duration_s"], 30.0).any() else float(sweep["duration_s"].max())
    df = sweep[np.isclose(sweep["duration_s"], duration_s)]
    if df.empty:
        raise RisjamError(f"no rows at T = {duration_s:g} s (have {sorted(map(float, sweep.duration_s.unique()))})")
    cols = panels(df)
    keys = [c for c in df.columns if c not in SWEEP_METRICS]
    with style():
        fig = new_figure(max(COLUMN_W, 2.0 * len(cols)), 4.2)
        axes = fig.subplots(2, len(cols), squeeze=False, sharex="col")
        for j, (key, rows) in enumerate(cols):
            others = [k for k in keys if k != key and rows[k].nunique() > 1 and k not in set(df["varied"])]
            for (algo, n, *rest), g in rows.groupby(["algo", "n_elements", *others], sort=True):
                s = system_style(algo, int(n))
                label = s.label + "".join(f", {k}={v}" for k, v in zip(others, rest))
                x_all, cats = _as_axis(g[key])
                g = g.assign(_x=x_all)
                for i, (metric, ylabel) in enumerate((("mean_rate", "Data rate (bit/s/Hz)"),
                                                      ("final_distance", "Median finishing distance (m)"))):
                    ax = axes[i, j]
                    summ = [(x, *seed_ci(h[metric].to_numpy())) for x, h in g.groupby("_x")]
                    xs, m, lo, hi = map(np.array, zip(*summ))
                    ax.errorbar(xs, m, yerr=np.vstack([m - lo, hi - m]), color=s.color, marker=s.marker,
                                ls=s.linestyle, ms=3.5, capsize=2, elinewidth=0.7, label=label if i == 0 else None)
                    ax.scatter(g["_x"], g[metric], color=s.color, s=6, alpha=0.35, linewidths=0)
                    if j == 0:
                        ax.set_ylabel(ylabel)
                    if cats is not None:
                        ax.set_xticks(range(len(cats)))
                        ax.set_xticklabels(cats)
                    elif len(xs) > 2 and xs.min() > 0 and xs.max() / xs.min() >= 20:
                        ax.set_xscale("log")
            axes[1, j].set_xlabel(key)
            for radius in rows["goal_radius_m"].unique():
                axes[1, j].axhline(radius, color="0.4", lw=0.7, ls=":", label=None)
            axes[1, j].set_yscale("symlog", linthresh=10.0)
            axes[1, j].set_ylim(bottom=0.0)
        n_seeds = int(df.groupby(["point", "algo", "n_elements"]).seed.nunique().median())
        fig.suptitle(f"T = {duration_s:g} s; mean ± 95% t-interval over {n_seeds} training seeds (dots: seeds)",
                     fontsize=7)
        handles, labels = axes[0, 0].get_legend_handles_labels()
        for ax in axes[0, 1:]:
            h, lab = ax.get_legend_handles_labels()
            for hh, ll in zip(h, lab):
                if ll not in labels:
                    handles.append(hh)
                    labels.append(ll)
        fig.legend(handles, labels, loc="outside lower center", ncols=2, frameon=False)
    return fig
