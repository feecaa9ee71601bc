"""Fig. 11 (extension): robustness of the learned TD3/DDPG policies to the jammer position.

The paper's conclusion claims TD3 "demonstrates robustness against different locations of the jammer" without a
figure; this one shows it: data rate and finishing distance at T = 30 s (or the largest T tested off-nominal) for every
tested jammer position, the trained (nominal) position first as the reference.  Bars are means over all test episodes
pooled across seeds, error bars 95% bootstrap CIs (two-stage over seeds, then episodes, when there are several).
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from risjam.errors import RisjamError
from risjam.figures.data import (
    at_jammer,
    jammer_positions,
    landmark_jammer,
    most_frequent_jammer,
    require,
    rows_of,
    seed_ci,
    systems,
)
from risjam.figures.style import PAGE_W, new_figure, style, system_style
from risjam.stats.statistics import at_duration, pick_duration

ROBUST_ALGOS = ("td3", "ddpg")


def fig11(test_episodes: pd.DataFrame, landmarks: pd.DataFrame | None = None,
          duration_s: float | None = None) -> Figure:
    """Fig. 11: grouped bars (one group per jammer position, one bar per TD3/DDPG system) of (a) mean data rate and
    (b) mean finishing distance with 95% bootstrap CIs.  Nominal position: that of the rows marked ``nominal``, else
    the landmarks' jammer if it was tested, else the most frequent position.  Raises :class:`RisjamError` when no
    off-nominal position was tested."""
    df = require(test_episodes, "fig11", "test_episodes")
    df = df[df["algo"].isin(ROBUST_ALGOS)]
    require(df, "fig11", "test_episodes (TD3/DDPG rows)")
    marked = df[df["nominal"].to_numpy(bool)] if "nominal" in df.columns else df.iloc[:0]
    nominal = most_frequent_jammer(marked) if len(marked) else landmark_jammer(landmarks)
    if nominal is None or len(at_jammer(df, nominal)) == 0:
        nominal = most_frequent_jammer(df)
    off = df.drop(at_jammer(df, nominal).index)
    if len(off) == 0:
        raise RisjamError("fig11: no test_episodes rows with a jammer position other than the nominal "
                          f"({nominal[0]:g}, {nominal[1]:g})")
    duration_s = pick_duration(off, duration_s)
    df = at_duration(df, duration_s)
    others = [p for p in jammer_positions(at_duration(off, duration_s))]
    positions = [nominal, *others]
    keys = systems(df)
    width = 0.8 / max(len(keys), 1)
    with style():
        fig = new_figure(PAGE_W, 2.5)
        axes = fig.subplots(1, 2)
        for ax, column, ylabel, letter in zip(
            axes, ("mean_rate", "final_distance"), ("Data rate (bit/s/Hz)", "Finishing distance (m)"), "ab",
            strict=True,
        ):
            for i, key in enumerate(keys):
                s = system_style(*key)
                sub = rows_of(df, key)
                stats = [seed_ci(r, column) for r in (at_jammer(sub, p) for p in positions)]
                m, lo, hi = (np.array(v) for v in zip(*stats, strict=True))
                x = np.arange(len(positions)) + (i - (len(keys) - 1) / 2) * width
                ax.bar(x, m, width * 0.92, color=s.color, alpha=0.85, label=s.label,
                       hatch="//" if s.linestyle == "--" else None, edgecolor="white", lw=0.3)
                ax.errorbar(x, m, yerr=np.vstack([m - lo, hi - m]), fmt="none", ecolor="k", elinewidth=0.7,
                            capsize=2, capthick=0.7)
            ax.set_xticks(np.arange(len(positions)))
            ax.set_xticklabels([f"({x:g}, {y:g})" + ("\nnominal" if j == 0 else "")
                                for j, (x, y) in enumerate(positions)])
            ax.set_xlabel("Jammer position (x, y) (m)")
            ax.set_ylabel(f"{ylabel}\n(mean ± 95% bootstrap CI)")
            ax.set_title(f"({letter}) T = {duration_s:g} s")
            ax.grid(axis="x", visible=False)
        fig.legend(*axes[0].get_legend_handles_labels(), loc="outside upper center", ncols=len(keys),
                   frameon=False)
    return fig
