"""Fig. 4: per-episode and average rewards of TD3/DDPG and the baselines during training, seeds as the unit."""

from __future__ import annotations

import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.ticker import MaxNLocator

from risjam.figures.data import CI_NOTE_SEEDS, bootstrap_curve_ci, require, rows_of
from risjam.figures.style import PAGE_W, SYSTEMS, new_figure, style
from risjam.stats.statistics import COLLAPSE_COLUMN, COLLAPSE_SATURATION, COLLAPSE_WINDOW, convergence_stats


def running_average(rewards: np.ndarray) -> np.ndarray:
    """r̄_i = (1/i) sum_{j<=i} r_j along the last axis (Section V-B), NaN-aware per row."""
    r = np.asarray(rewards, dtype=float)
    ok = ~np.isnan(r)
    return np.cumsum(np.where(ok, r, 0.0), axis=-1) / np.maximum(np.cumsum(ok, axis=-1), 1)


def fig4(train: pd.DataFrame) -> Figure:
    """Fig. 4: 2x3 panels (a) TD3 N=20, (b) TD3 N=40, (c) Baseline 2 N=20, (d) DDPG N=20, (e) DDPG N=40,
    (f) Baseline 1 (w/o RIS).

    Each panel, over the training seeds: the per-episode reward ``episode_reward`` (thin, system colour) and its
    running average r̄_i (thick black), each the mean over seeds (r̄_i taken per seed first) with a 95 % bootstrap
    band over seeds; with several seeds, every seed's r̄_i as a light line.  Markers: the episode of maximum
    seed-mean reward (gold star; the paper's "maximum reward at the 654th episode") and, per seed, the episode at which
    its smoothed curve covers 95 % of its rise (``risjam.stats.statistics.convergence_stats``; grey ticks on the
    x axis); the panel's note gives both statistics' spread over seeds.  A system absent from ``train`` keeps its
    panel, labelled "no data".
    """
    train = require(train, "fig4", "train")
    with style():
        fig = new_figure(PAGE_W, 4.1)
        axes = fig.subplots(2, 3)
        for i, (ax, sty) in enumerate(zip(axes.flat, SYSTEMS, strict=True)):
            ax.set_title(f"({'abcdef'[i]}) {sty.label}")
            sub = rows_of(train, sty.key)
            if len(sub) == 0:
                ax.text(0.5, 0.5, "no data", transform=ax.transAxes, ha="center", va="center", color="0.4")
                ax.set_xticks([])
                ax.set_yticks([])
                continue
            wide = sub.pivot(index="seed", columns="episode", values="episode_reward").sort_index(axis=1)
            episodes = wide.columns.to_numpy()
            per_ep = wide.to_numpy(float)  # (S, E)
            n_seeds = per_ep.shape[0]
            avg = running_average(per_ep)
            m, lo, hi = bootstrap_curve_ci(per_ep)
            am, alo, ahi = bootstrap_curve_ci(avg)
            # the 3000-point noisy curves and bands are rasterized in the PDF (the averages stay vector): 0.8 -> 0.2 MB
            ax.plot(episodes, m, color=sty.color, lw=0.4, alpha=0.55, label="per-episode reward", rasterized=True)
            if n_seeds > 1:
                for row in avg:
                    ax.plot(episodes, row, color="0.35", lw=0.5, alpha=0.45, rasterized=True)
            ax.plot(episodes, am, color="k", lw=1.4, label="average reward $\\bar r_i$")
            if n_seeds > 1:
                ax.fill_between(episodes, lo, hi, color=sty.color, alpha=0.15, lw=0, rasterized=True)
                ax.fill_between(episodes, alo, ahi, color="k", alpha=0.25, lw=0, rasterized=True)
            k = int(np.nanargmax(m))
            ax.plot(episodes[k], m[k], marker="*", ms=7, color="gold", mec="k", mew=0.5, ls="none")
            stats = [convergence_stats(episodes[ok], row[ok]) for row in per_ep for ok in [~np.isnan(row)]]
            conv = np.array([s["conv95_episode"] for s in stats])
            peaks = np.array([s["max_reward_episode"] for s in stats])
            ax.plot(conv, np.zeros_like(conv), transform=ax.get_xaxis_transform(), marker="|", ms=6, mew=1.0,
                    color="0.3", ls="none", clip_on=False)
            # short enough to sit inside the axes, and clipped to them: it never covers a tick label
            ax.text(0.97, 0.04, _spread_note(peaks, conv), transform=ax.transAxes, ha="right", va="bottom",
                    fontsize=5.8, color="0.15", clip_on=True,
                    bbox={"boxstyle": "round,pad=0.2", "fc": "white", "ec": "none", "alpha": 0.7})
            ax.xaxis.set_major_locator(MaxNLocator(integer=True))  # episodes are whole: no 1.5 on a short run
            ax.text(0.03, 0.95, f"{n_seeds} seed{'s' if n_seeds > 1 else ''}", transform=ax.transAxes,
                    ha="left", va="top", fontsize=6, color="0.3")
        for ax in axes[-1]:
            ax.set_xlabel("Episode")
        for ax in axes[:, 0]:
            ax.set_ylabel("Reward")
        handles = [
            Line2D([], [], color="0.45", lw=0.6, label="per-episode reward (colour: system)"),
            Line2D([], [], color="k", lw=1.4, label="average reward $\\bar r_i$"),
            Line2D([], [], color="0.35", lw=0.5, alpha=0.6, label="$\\bar r_i$ of each seed"),
            Line2D([], [], marker="*", ms=7, color="gold", mec="k", mew=0.5, ls="none", label="maximum reward"),
            Line2D([], [], marker="|", ms=6, mew=1.0, color="0.3", ls="none",
                   label="converged: 95 % of the rise reached (per seed)"),
        ]
        note = CI_NOTE_SEEDS if train["seed"].nunique() > 1 else None
        fig.legend(handles=handles, loc="outside lower center", ncols=5, title=note, frameon=False)
    return fig


def _spread_note(peaks: np.ndarray, conv: np.ndarray) -> str:
    """Per-seed max-reward and 95 %-rise episodes: the value with one seed, else median [min-max] over seeds."""
    def spread(x: np.ndarray) -> str:
        if x.size == 1:
            return f"{int(x[0])}"
        return f"{np.median(x):.0f} [{int(x.min())}–{int(x.max())}]"

    return f"max reward: ep. {spread(peaks)}\n95 % of rise: ep. {spread(conv)}"


def fig_saturation(train: pd.DataFrame) -> Figure:
    """Actor saturation over training, from train.csv's ``accel_saturation`` column, the collapse rule's (not a
    figure of the paper).

    One panel per system with recorded saturation: each seed's trailing mean over the last 100 episodes of the
    fraction of acceleration components with |mu(s)| >= 0.99 (thin, system colour), their mean over seeds (thick black),
    and the collapse rule's level 0.5 (dotted; a seed at or above it over its last 100 episodes is named collapsed by
    ``stats.measures.collapsed_seeds``).  Raises RisjamError when no row has the column recorded (a
    train.csv written before it), so that ``risjam plot`` skips the figure with a notice.
    """
    from risjam.errors import RisjamError
    from risjam.figures.data import systems
    from risjam.figures.style import system_style

    train = require(train, "saturation", "train")
    if COLLAPSE_COLUMN not in train.columns or train[COLLAPSE_COLUMN].isna().all():
        raise RisjamError(f"saturation: train.csv has no {COLLAPSE_COLUMN} column (written before the diagnostic "
                          "existed)")
    train = train[train[COLLAPSE_COLUMN].notna()]
    keys = systems(train)
    ncols = min(3, len(keys))
    nrows = -(-len(keys) // ncols)
    with style():
        fig = new_figure(PAGE_W if ncols > 1 else PAGE_W / 2, 1.9 * nrows + 0.5)
        axes = np.atleast_1d(fig.subplots(nrows, ncols, squeeze=False)).ravel()
        for ax, key in zip(axes, keys):
            sty = system_style(*key)
            sub = rows_of(train, key)
            wide = sub.pivot(index="seed", columns="episode", values=COLLAPSE_COLUMN).sort_index(axis=1)
            episodes = wide.columns.to_numpy()
            trailing = wide.T.rolling(COLLAPSE_WINDOW, min_periods=1).mean().T.to_numpy(float)  # (S, E)
            for row in trailing:
                ax.plot(episodes, row, color=sty.color, lw=0.7, alpha=0.8)
            ax.plot(episodes, np.nanmean(trailing, axis=0), color="k", lw=1.3)
            ax.axhline(COLLAPSE_SATURATION, color="0.4", lw=0.8, ls=":")
            ax.set_ylim(-0.03, 1.03)
            ax.set_title(sty.label)
            ax.xaxis.set_major_locator(MaxNLocator(integer=True))
            ax.text(0.03, 0.95, f"{len(wide)} seed{'s' if len(wide) > 1 else ''}", transform=ax.transAxes,
                    ha="left", va="top", fontsize=6, color="0.3")
        for ax in axes[len(keys):]:
            ax.set_visible(False)
        for ax in axes[:len(keys)]:
            ax.set_xlabel("Episode")
        for ax in axes[::ncols]:
            ax.set_ylabel("Saturated fraction")
        handles = [
            Line2D([], [], color="0.45", lw=0.7, label="one seed (colour: system)"),
            Line2D([], [], color="k", lw=1.3, label="mean over seeds"),
            Line2D([], [], color="0.4", lw=0.8, ls=":", label="collapse rule: 0.5"),
        ]
        fig.legend(handles=handles, loc="outside lower center", ncols=3, frameon=False,
                   title="trailing 100-episode mean of the fraction of action components with |mu(s)| >= 0.99")
    return fig
