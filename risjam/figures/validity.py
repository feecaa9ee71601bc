"""Fig. 16 (beyond the paper): which verdicts survive a physically bounded channel model.

The paper's channel model is unbounded where its optimum is earned: a planar R-U wavefront close to the RIS, no
transceiver distortion, a noise power that reads as a density.  ``beyond_validity`` (``risjam beyond validity``)
re-tests every system under each physical bound alone (R-U distance floor, EVM, noise over the bandwidth) and under
all of them; the paper's model is ``test_episodes`` (its nominal rows, the same episodes: the rows pair up by
(algo, n_elements, seed, episode), and the paper-model rows are taken on the seed-episodes of the bounded ones).  All
at one mission duration T (30 s when present, else the largest T).

* (a) each system's mean rate at T under the paper's model and each bounded one: does the ranking hold?
* (b) the optimality gap under each model: a system's mean rate over Baseline 3's (the model-based planner, N=20
  when present) under the same model: under a bound the better of its committed plan and its re-plan for that bound
  (a local optimiser's plans: each a lower bound of the model's optimum), its committed plan under the paper's model
  (for which it was planned).

Baseline 3 enters (a) twice, as its committed plan flown under the bound and re-planned for it.  Re-planning under
the paper's model gives the committed plan, so the re-planned group's paper bar is the committed plan's value, drawn
again (paler).  Bars are means over the test episodes pooled across seeds, error bars 95% bootstrap CIs (two-stage
over seeds, then episodes; ``figures.data.bootstrap_mean_ci``); in (b) the planner's mean is taken as fixed (the
system's CI divided by it).
"""

from __future__ import annotations

from collections.abc import Collection

import numpy as np
import pandas as pd
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from risjam.figures.data import nominal_rows, require, rows_of, seed_ci
from risjam.figures.style import PAGE_W, new_figure, style, system_style
from risjam.stats.statistics import at_duration, pick_duration

PAPER = "paper"
#: the models of the figure, in their order (any other model in the data follows, alphabetically, before "all")
MODELS = (PAPER, "distance", "evm", "noise", "all", "validated")
_COLOURS = {PAPER: "0.45", "distance": "#0072B2", "evm": "#E69F00", "noise": "#009E73", "all": "#CC79A7",
            "validated": "#D55E00"}
_SPARE = ("#56B4E9", "#F0E442", "#000000")
PLANNER = "baseline3"
PLANNER_N = 20  # the planner every system is measured against, when present (risjam.stats.measures.PLANNER_SYSTEM)
COMMITTED, REPLANNED = "committed", "replanned"
#: non-learned systems after the learned ones, in this order
_AFTER = ("baseline1", "baseline2", PLANNER, "straight", "straight-cophase", "straight-dinkelbach")
_LEARNED_RANK = {"td3": 0, "ddpg": 1}
_RATE = "Data rate (bit/s/Hz)\n(mean ± 95% bootstrap CI)"
_GAP = "Rate ÷ Baseline 3's rate, same model\n(mean ± 95% CI; planner's rate fixed)"

Entry = tuple[str, int, str]  # (algo, n_elements, plan)
Stat = tuple[float, float, float]  # mean, lo, hi
_NAN: Stat = (np.nan, np.nan, np.nan)


def _order(entry: Entry) -> tuple:
    """Learned systems (TD3, DDPG, then b-bit variants, then others) by N; Baselines 1, 2, 3 (committed, then
    re-planned); the straight references."""
    algo, n, plan = entry
    plan_rank = (plan != COMMITTED, plan)
    if algo in _AFTER:
        return (1, _AFTER.index(algo), "", 0, n, plan_rank)
    base, sep, bits = algo.rpartition("-b")
    b = int(bits) if sep and bits.isdigit() and base else 0
    base = base if b else algo
    tier = 0 if base in _LEARNED_RANK and b == 0 else 1 if base in _LEARNED_RANK else 2
    return (0, tier, f"{_LEARNED_RANK.get(base, 9)}{base}", b, n, plan_rank)


def _label(entry: Entry) -> str:
    algo, n, plan = entry
    label = system_style(algo, n).label
    if algo == PLANNER:  # short: two Baseline 3 labels side by side would overlap
        label = "Baseline 3, " + {COMMITTED: "committed plan", REPLANNED: "re-planned"}.get(plan, plan)
    elif plan != COMMITTED:
        label += f" ({plan})"
    return label


def _model_label(model: str, df: pd.DataFrame) -> str:
    """Legend label of a model, with its bound read from its rows."""
    rows = df[df["model"] == model]

    def value(column: str, default: float) -> float:
        v = rows[column].dropna() if column in rows.columns else ()
        return float(v.iloc[0]) if len(v) else default

    if model == PAPER:
        return "paper's model (unbounded)"
    if model == "distance":
        return f"R-U distance ≥ {value('ris_min_distance_m', 10.0):g} m"
    if model == "evm":
        return f"EVM {100 * value('evm', 0.08):g} %"
    if model == "noise":
        return f"σ² = {value('noise_dbm', -109.0):g} dBm"
    if model == "all":
        return "all bounds"
    if model == "validated":
        return "validated model (every link ≥ 10 m, 5 m floor, EVM, noise)"
    return model


def _paired(paper: pd.DataFrame, bounded: pd.DataFrame) -> pd.DataFrame:
    """The paper-model rows on the (seed, episode) pairs of ``bounded`` (the same fading draws)."""
    keys = bounded[["seed", "episode"]].drop_duplicates()
    return paper.merge(keys, on=["seed", "episode"], how="inner")


def _stats(df: pd.DataFrame, paper: pd.DataFrame | None, entries: list[Entry], models: list[str]
           ) -> dict[tuple[Entry, str], Stat]:
    """Mean and CI of the rate of every (entry, model); the paper model from ``paper`` (paired, committed plan)."""
    out: dict[tuple[Entry, str], Stat] = {}
    for entry in entries:
        algo, n, plan = entry
        sub = rows_of(df, (algo, n))
        for model in models:
            if model == PAPER:
                committed = sub[sub["plan"] == COMMITTED]
                if paper is None or len(committed) == 0:
                    out[entry, model] = _NAN
                    continue
                # re-planned under the paper's model is the committed plan: the same rows
                out[entry, model] = seed_ci(_paired(rows_of(paper, (algo, n)), committed))
            else:
                out[entry, model] = seed_ci(sub[(sub["plan"] == plan) & (sub["model"] == model)])
    return out


def _bars(ax: Axes, entries: list[Entry], models: list[str], values: dict[tuple[Entry, str], Stat],
          labels: dict[str, str], pale: Collection[tuple[Entry, str]] = ()) -> None:
    """Grouped bars: one group per entry, one bar per model (gid ``algo|n|plan|model``), black CI bars."""
    width = 0.84 / max(len(models), 1)
    for j, model in enumerate(models):
        x = np.arange(len(entries)) + (j - (len(models) - 1) / 2) * width
        m, lo, hi = (np.array(v, dtype=float) for v in zip(*(values[e, model] for e in entries), strict=True))
        bars = ax.bar(x, m, width * 0.92, color=_COLOURS.get(model, _SPARE[j % len(_SPARE)]), edgecolor="white",
                      lw=0.3, label=labels[model], hatch="///" if model == "all" else None)
        for e, rect in zip(entries, bars, strict=True):
            rect.set_gid(f"{e[0]}|{e[1]}|{e[2]}|{model}")
            if (e, model) in pale:
                rect.set_alpha(0.45)
        ok = np.isfinite(m)
        if ok.any():
            ax.errorbar(x[ok], m[ok], yerr=np.vstack([m[ok] - lo[ok], hi[ok] - m[ok]]), fmt="none", ecolor="k",
                        elinewidth=0.6, capsize=1.5, capthick=0.6)
    ax.set_xticks(np.arange(len(entries)))
    ax.set_xticklabels([_label(e) for e in entries], rotation=25, ha="right", rotation_mode="anchor", fontsize=6.5)
    ax.set_xlim(-0.6, len(entries) - 0.4)
    ax.grid(axis="x", visible=False)


def _planner(df: pd.DataFrame, paper: pd.DataFrame | None, models: list[str]) -> tuple[int | None, dict[str, float]]:
    """The planner's N (:data:`PLANNER_N` when present, else the smallest; None without any Baseline 3) and its mean
    rate under each model: under a bound the better of its committed plan and its re-plan for that bound (as
    ``risjam.stats.validity``), under the paper's model its committed plan (``test_episodes``, on the seed-episodes
    of its committed rows in ``df`` when it has some)."""
    ns = {int(n) for n in df.loc[df["algo"] == PLANNER, "n_elements"]}
    if paper is not None:
        ns |= {int(n) for n in paper.loc[paper["algo"] == PLANNER, "n_elements"]}
    if not ns:
        return None, {}
    pn = PLANNER_N if PLANNER_N in ns else min(ns)
    rows = rows_of(df, (PLANNER, pn))
    ref = {}
    for m in models:  # the better of its plans under the model (both are lower bounds of the model's optimum)
        if m != PAPER:
            means = [seed_ci(g)[0] for _, g in rows[rows["model"] == m].groupby("plan")]
            ref[m] = max(means) if means else np.nan
    if PAPER in models and paper is not None:
        committed = rows[rows["plan"] == COMMITTED]
        p_rows = rows_of(paper, (PLANNER, pn))
        ref[PAPER] = seed_ci(_paired(p_rows, committed) if len(committed) else p_rows)[0]
    return pn, ref


def _usable(rate: float) -> bool:
    return bool(np.isfinite(rate) and rate > 0)


def _divide(stat: Stat, rate: float) -> Stat:
    """A system's (mean, lo, hi) over the planner's mean rate (taken as fixed); NaN without a positive planner rate."""
    if not _usable(rate):
        return _NAN
    return (stat[0] / rate, stat[1] / rate, stat[2] / rate)


def fig16(beyond_validity: pd.DataFrame, test_episodes: pd.DataFrame | None = None,
          duration_s: float | None = None) -> Figure:
    """Fig. 16: (a) each system's mean rate at T under the paper's model (``test_episodes``, nominal jammer) and under
    each physical bound of ``beyond_validity``; (b) its rate as a fraction of Baseline 3's under the same model
    (re-planned under a bound, committed under the paper's model).  See the module docstring."""
    df = require(beyond_validity, "fig16", "beyond_validity")
    t = pick_duration(df, duration_s)
    df = at_duration(df, t)
    require(df, "fig16", f"beyond_validity (T = {t:g} s)")
    paper = None
    if test_episodes is not None and len(test_episodes):
        te = at_duration(test_episodes, t)
        paper = nominal_rows(te) if len(te) else None
    known = [m for m in MODELS if m in set(df["model"]) and m != PAPER]
    extra = sorted(m for m in set(df["model"]) if m not in MODELS)
    after = ("all", "validated")  # all bounds together, then the validated preset, last
    bounded = [m for m in known if m not in after] + extra + [m for m in after if m in known]
    entries = sorted({(str(a), int(n), str(p)) for a, n, p in
                      df[["algo", "n_elements", "plan"]].drop_duplicates().itertuples(index=False)}, key=_order)
    values = _stats(df, paper, entries, [PAPER, *bounded])
    models = ([PAPER] if any(np.isfinite(values[e, PAPER][0]) for e in entries) else []) + bounded
    labels = {m: _model_label(m, df) for m in models}
    pale = {(e, PAPER) for e in entries if e[0] == PLANNER and e[2] != COMMITTED}

    others = [e for e in entries if e[0] != PLANNER]
    pn, ref = _planner(df, paper, models)
    gaps = {(e, m): _divide(values[e, m], ref.get(m, np.nan)) for e in others for m in models}
    missing = [labels[m] for m in models if not _usable(ref.get(m, np.nan))]
    if pn is None:
        note = "no Baseline 3 (the planner) in the data:\nno optimality gap to draw"
    elif not others:
        note = "no system besides Baseline 3 in the data"
    else:
        note = ("no Baseline 3 rate under: " + ", ".join(missing)) if missing else None
    with style():
        fig = new_figure(PAGE_W, 5.6)
        ax_a, ax_b = fig.subplots(2, 1)
        _bars(ax_a, entries, models, values, labels, pale)
        ax_a.set_ylabel(_RATE)
        ax_a.set_title(f"(a) Mean data rate at T = {t:g} s under the paper's model and each physical bound")
        if others and pn is not None:  # bars of the systems (NaN where the planner is missing)
            _bars(ax_b, others, models, gaps, labels)
            ax_b.axhline(1.0, color="k", lw=0.7, ls="--")
        else:
            ax_b.set_xticks([])
            ax_b.set_yticks([])
        if note:
            drawn = bool(others) and pn is not None
            ax_b.text(0.5, 0.92 if drawn else 0.5, note, transform=ax_b.transAxes, ha="center", va="center",
                      color="0.35", fontsize=7)
        ax_b.set_ylabel(_GAP)
        planner = "Baseline 3" if pn is None else f"Baseline 3 (N={pn})"
        ax_b.set_title(f"(b) Optimality gap at T = {t:g} s: ÷ {planner}'s better plan under each model")
        fig.legend(*ax_a.get_legend_handles_labels(), loc="outside upper center", ncols=len(models), frameon=False,
                   title="channel model")
    return fig


__all__ = ["fig16"]
