"""Fig 17 (beyond the paper): the gap split's flights seen from above -- the rate-optimal plan (Baseline 3, (P1)),
the return-optimal plan (the learners' objective, eq-reward at γ = 0.99) and one learner (``gap_flights.csv``,
:mod:`risjam.stats.gap_split`), with the BS, jammer, RIS, q_0 and q_F marked."""

from __future__ import annotations

import pandas as pd
from matplotlib.figure import Figure

from risjam.errors import RisjamError
from risjam.figures.data import require
from risjam.figures.style import COLUMN_W, new_figure, style, system_style
from risjam.figures.trajectory import draw_landmarks

#: flight -> (label prefix, colour, line style); the learner's label names its system and seed
FLIGHT_STYLE = {
    "rate-plan": ("Rate-optimal plan (Baseline 3)", "#1f55d4", "-"),
    "return-plan": ("Return-optimal plan (eq-reward, $\\gamma$ = 0.99)", "#d62728", "--"),
    "learner": ("", "#2ca02c", "-."),
}


def fig17(gap_flights: pd.DataFrame, landmarks: pd.DataFrame) -> Figure:
    """Fig 17: the x-y projection of each flight of ``gap_flights`` (schema ``GAP_FLIGHTS``) over ``landmarks``."""
    require(gap_flights, "fig17", "gap_flights")
    require(landmarks, "fig17", "landmarks")
    unknown = sorted(set(gap_flights["flight"]) - set(FLIGHT_STYLE))
    if unknown:
        raise RisjamError(f"fig17: unknown flights {unknown} (known: {', '.join(FLIGHT_STYLE)})")
    durations = sorted(set(gap_flights["duration_s"]))
    with style():
        fig = new_figure(COLUMN_W, 3.4)
        ax = fig.subplots()
        for name, (label, color, ls) in FLIGHT_STYLE.items():
            f = gap_flights[gap_flights["flight"] == name].sort_values("t")
            if f.empty:
                continue
            if name == "learner":
                who = system_style(f["algo"].iloc[0], int(f["n_elements"].iloc[0])).label
                label = f"{who}, seed {f['seed'].iloc[0]}"
            ax.plot(f["x"], f["y"], color=color, ls=ls, lw=1.1, label=label)
        draw_landmarks(ax, landmarks, "xy")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_title(f"Rate- and return-optimal flights, T = {', '.join(f'{t:g}' for t in durations)} s")
        fig.legend(*ax.get_legend_handles_labels(), loc="outside lower center", ncols=2, fontsize=5.5,
                   frameon=False, handlelength=1.8, columnspacing=0.8)
    return fig


__all__ = ["fig17"]
