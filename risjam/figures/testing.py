"""Figs. 7-10: test metrics of the learned policies vs the mission duration T (nominal jammer position only).

Error bars are 95% percentile-bootstrap confidence intervals of the mean over all test episodes of a (system, T)
(``spread="ci"``, the default): the episodes are resampled with one training seed, the seeds and then their episodes
with several (see ``risjam.figures.data.bootstrap_mean_ci``); ``spread="std"``
draws +-1 standard deviation of the pooled episodes instead (the dispersion of single missions).  The choice is
written into the axis label.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Literal

import numpy as np
import pandas as pd
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.font_manager import FontProperties
from matplotlib.textpath import TextToPath

from risjam.errors import RisjamError
from risjam.figures.data import nominal_rows, require, rows_of, summarize, systems
from risjam.figures.style import COLUMN_W, RC, new_figure, style, system_style
from risjam.stats.statistics import at_duration

Spread = Literal["ci", "std"]
_SPREAD_NOTE = {"ci": "mean ± 95% bootstrap CI", "std": "mean ± 1 std"}
_TEXT_PATH = TextToPath()
_DODGE_S = 0.25  # horizontal offset between systems at one T, seconds, so error bars do not overlap


def _metric_vs_duration(
    test_episodes: pd.DataFrame,
    column: str,
    ylabel: str,
    fig_id: str,
    jammer: Sequence[float] | None,
    spread: Spread,
    set_apart: Callable[[tuple[str, int]], bool] | None = None,
) -> Figure:
    """One error-bar line per system vs T.  When ``set_apart`` (a predicate on system keys) selects some but not all
    systems: two stacked panels sharing T, (a) the others on their own y scale, (b) every system."""
    if spread not in _SPREAD_NOTE:
        raise RisjamError(f"{fig_id}: spread must be 'ci' or 'std', got {spread!r}")
    df = nominal_rows(require(test_episodes, fig_id, "test_episodes"), jammer)
    keys = systems(df)
    apart = [k for k in keys if set_apart is not None and set_apart(k)]
    panels = [[k for k in keys if k not in apart], keys] if apart and len(apart) < len(keys) else [keys]
    with style():
        fig = new_figure(COLUMN_W, 3.1 if len(panels) == 1 else 5.0)
        axes = np.atleast_1d(fig.subplots(len(panels), 1, sharex=True))
        for ax, shown in zip(axes, panels, strict=True):
            for key in shown:
                i = keys.index(key)  # one dodge per system, the same in both panels
                s = system_style(*key)
                st = summarize(rows_of(df, key), column)
                x = st["duration_s"].to_numpy() + (i - (len(keys) - 1) / 2) * _DODGE_S
                y = st["mean"].to_numpy()
                if spread == "ci":
                    err = np.vstack([y - st["lo"].to_numpy(), st["hi"].to_numpy() - y])
                else:
                    err = st["std"].to_numpy()
                ax.errorbar(x, y, yerr=err, color=s.color, marker=s.marker, ls=s.linestyle, ms=3.5, capsize=2,
                            elinewidth=0.7, capthick=0.7, label=s.label,
                            mfc="none" if s.marker != "x" else s.color)
            ax.set_ylabel(f"{ylabel}\n({_SPREAD_NOTE[spread]})")
        if len(panels) == 2:
            names = ", ".join(system_style(*k).label for k in apart)
            axes[0].set_title(f"(a) without {names}", fontsize=7)
            axes[1].set_title("(b) all systems", fontsize=7)
        axes[-1].set_xlabel("Mission duration T (s)")
        durations = sorted(df["duration_s"].unique())
        axes[-1].set_xticks(durations)
        axes[-1].set_xticklabels([f"{d:g}" for d in durations])
        fig.legend(*axes[-1].get_legend_handles_labels(), loc="outside lower center", ncols=2, frameon=False,
                   title=wrap_note(_sample_note(df)))
    return fig


def sample_counts(df: pd.DataFrame) -> dict[tuple[str, int], tuple[int, int]]:
    """Per system: (training seeds, test episodes per seed and point -- the median over its points)."""
    out = {}
    for key in systems(df):
        sub = rows_of(df, key)
        per_seed = sub.groupby(["duration_s", "seed"]).size()
        out[key] = (int(sub["seed"].nunique()), int(per_seed.median()))
    return out


def _phrase(seeds: int, eps: int) -> str:
    return f"{seeds} seed{'s' if seeds > 1 else ''} × {eps} test episodes"


def sample_note(df: pd.DataFrame) -> str | None:
    """The legend title: what a point averages, per system -- training seeds × test episodes per seed (median over
    its points).  One phrase when every system has the same counts; otherwise the largest group by its size and every
    other system by name, so a 1-seed agent beside 5-seed systems is never described as 5-seed."""
    if len(df) == 0:
        return None
    groups: dict[tuple[int, int], list[tuple[str, int]]] = {}
    for key, c in sample_counts(df).items():
        groups.setdefault(c, []).append(key)
    order = sorted(groups, key=lambda c: (-len(groups[c]), c))
    if len(order) == 1:
        return f"{_phrase(*order[0])} per system and point"
    main, rest = order[0], order[1:]
    parts = [f"{_phrase(*main)} per point ({len(groups[main])} systems)" if len(groups[main]) > 1
             else f"{system_style(*groups[main][0]).label}: {_phrase(*main)}"]
    parts += [f"{', '.join(system_style(*k).label for k in groups[c])}: {_phrase(*c)}" for c in rest]
    return "; ".join(parts)


_sample_note = sample_note

_NOTE_PT = RC["legend.title_fontsize"]


def wrap_note(text: str | None, width_in: float = COLUMN_W) -> str | None:
    """``text`` broken into lines no wider than 95% of ``width_in`` at the legend-title font size (measured glyph
    widths, so deterministic): between its "; " parts where possible, else at spaces.  A constrained-layout figure
    shrinks its axes to fit a wider legend title."""
    if not text:
        return text
    limit = 0.95 * width_in * 72.0
    font = FontProperties(size=_NOTE_PT)

    def width(s: str) -> float:
        return _TEXT_PATH.get_text_width_height_descent(s, font, ismath=False)[0]

    lines: list[str] = []
    for part in text.split("; "):
        words = part.split(" ")
        piece = words[0]
        pieces = []
        for w in words[1:]:
            if width(f"{piece} {w}") <= limit:
                piece = f"{piece} {w}"
            else:
                pieces.append(piece)
                piece = w
        pieces.append(piece)
        if lines and width(f"{lines[-1]}; {pieces[0]}") <= limit:
            lines[-1] = f"{lines[-1]}; {pieces[0]}"
            pieces = pieces[1:]
        elif lines:
            lines[-1] += ";"
        lines += pieces
    return "\n".join(lines)


def fig7(test_episodes: pd.DataFrame, jammer: Sequence[float] | None = None, spread: Spread = "ci") -> Figure:
    """Fig. 7: received data rate (``mean_rate``, bit/s/Hz) vs mission duration T, one line per system, averaged
    over the test runs (500 in the paper) with error bars; nominal jammer only (``jammer`` or each system's most
    frequent position).

    With Baseline 3 (the planner, ``baseline3``: up to ~13 bit/s/Hz against ~1-2 for the paper's systems) beside
    other systems, two stacked panels sharing T: (a) every system but the planner on its own y scale, so the
    paper's comparison stays legible, and (b) all systems on one linear scale, so the planner's lead is shown
    honestly.  Not a broken axis (it hides the planner's rise through the gap) nor a log scale (1-2 would still be
    a sliver of 1-13)."""
    return _metric_vs_duration(test_episodes, "mean_rate", "Data rate (bit/s/Hz)", "fig7", jammer, spread,
                               set_apart=lambda key: key[0] == "baseline3")


def fig8(test_episodes: pd.DataFrame, jammer: Sequence[float] | None = None, spread: Spread = "ci") -> Figure:
    """Fig. 8: finishing distance ||q_T - q_F|| (``final_distance``, m) vs mission duration T, with error bars."""
    return _metric_vs_duration(test_episodes, "final_distance", "Finishing distance (m)", "fig8", jammer, spread)


def _ecdf(ax: Axes, values: np.ndarray, **kw) -> None:
    x = np.sort(np.asarray(values, dtype=float))
    y = np.arange(1, x.size + 1) / x.size
    ax.step(np.r_[x[0], x], np.r_[0.0, y], where="post", **kw)


def fig9(
    test_episodes: pd.DataFrame, durations: Sequence[float] = (30.0, 40.0), jammer: Sequence[float] | None = None
) -> Figure:
    """Fig. 9: empirical CDF of the finishing distance at T = 30 and 40 s (one panel each), one curve per system,
    over all test episodes pooled across seeds; nominal jammer only."""
    df = nominal_rows(require(test_episodes, "fig9", "test_episodes"), jammer)
    if not any(len(at_duration(df, d)) for d in durations):
        raise RisjamError(f"fig9: no test_episodes rows at T in {[float(d) for d in durations]} s")
    with style():
        fig = new_figure(COLUMN_W, 1.4 + 1.8 * len(durations))
        axes = np.atleast_1d(fig.subplots(len(durations), 1, sharex=True))
        for i, (ax, d) in enumerate(zip(axes, durations, strict=True)):
            sub = at_duration(df, d)
            for key in systems(sub):
                s = system_style(*key)
                _ecdf(ax, rows_of(sub, key)["final_distance"].to_numpy(), color=s.color, ls=s.linestyle,
                      lw=1.1, label=s.label)
            if len(sub) == 0:
                ax.text(0.5, 0.5, "no data", transform=ax.transAxes, ha="center", va="center", color="0.4")
            ax.set_title(f"({'abcdefgh'[i]}) T = {d:g} s")
            ax.set_ylabel("CDF")
            ax.set_ylim(0, 1.02)
        axes[-1].set_xlabel("Finishing distance to destination (m)")
        ax0 = next((a for a in axes if a.lines), axes[0])
        fig.legend(*ax0.get_legend_handles_labels(), loc="outside lower center", ncols=2, frameon=False,
                   title=wrap_note(_sample_note(df)))
    return fig


def fig10(test_episodes: pd.DataFrame, jammer: Sequence[float] | None = None) -> Figure:
    """Fig. 10: mean data rate vs mean finishing distance, one marker per (system, T) for T = 5..40 s, the points
    of a system joined in order of T; T (s) is written next to the points (every point of the first system, the
    shortest and longest T of the others, to keep the plot readable; a label that would cover an earlier one is left
    out).  Means over pooled seed-episodes."""
    df = nominal_rows(require(test_episodes, "fig10", "test_episodes"), jammer)
    with style():
        fig = new_figure(COLUMN_W, 3.3)
        ax = fig.add_subplot()
        wanted = []  # (x, y, text, colour, offset), in the order labels are wanted
        for i, key in enumerate(systems(df)):
            s = system_style(*key)
            sub = rows_of(df, key)
            g = sub.groupby("duration_s")[["final_distance", "mean_rate"]].mean().sort_index()
            ax.plot(g["final_distance"], g["mean_rate"], color=s.color, ls=s.linestyle, marker=s.marker, ms=3.5,
                    mfc="none" if s.marker != "x" else s.color, label=s.label)
            label_at = range(len(g)) if i == 0 else sorted({0, len(g) - 1})
            wanted += [(g["final_distance"].iloc[j], g["mean_rate"].iloc[j], f"{g.index[j]:g}", s.color,
                        (2, -7) if i == 0 else (3, 2)) for j in label_at]
        for x, y, text, color, offset in _without_overlaps(ax, wanted):
            ax.annotate(text, (x, y), xytext=offset, textcoords="offset points", fontsize=5.5, color=color)
        ax.set_xlabel("Mean finishing distance to destination (m)")
        ax.set_ylabel("Mean data rate (bit/s/Hz)")
        fig.legend(*ax.get_legend_handles_labels(), loc="outside lower center", ncols=2, frameon=False,
                   title=wrap_note(f"point labels: mission duration T (s); {sample_note(df)}"))
    return fig


_LABEL_BOX = (0.055, 0.035)  # width, height of a 5.5 pt label of up to 2 digits, in axes fractions (3.5 in column)


def _without_overlaps(ax: Axes, wanted: list) -> list:
    """The point labels of Fig. 10 that can be drawn without covering an earlier one (first come, first kept): each
    label's box, in axes fractions at its offset from its point, is kept only if it overlaps no kept box."""
    ax.autoscale_view()
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    w, h = _LABEL_BOX
    inch = 72.0 * ax.figure.get_size_inches()  # points per figure width / height
    kept, boxes = [], []
    for x, y, text, color, (dx, dy) in wanted:
        bx = (x - x0) / (x1 - x0 or 1.0) + dx / inch[0]
        by = (y - y0) / (y1 - y0 or 1.0) + dy / inch[1]
        box = (bx, by, bx + w * max(1, len(text)) / 2, by + h)
        if any(box[0] < b[2] and b[0] < box[2] and box[1] < b[3] and b[1] < box[3] for b in boxes):
            continue
        boxes.append(box)
        kept.append((x, y, text, color, (dx, dy)))
    return kept
