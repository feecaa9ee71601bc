"""Figs. 12-15 (beyond the paper): what CSI is worth, discrete RIS phases, a moving jammer, the RIS size.

Each figure reads its ``beyond_*`` table (written by ``risjam beyond ...``) and, for Figs. 12 and 15, the CSI-free
systems' rows of ``test_episodes``; all at one mission duration T (30 s when present, else the largest T).  Points are
means over the test episodes pooled across seeds, bars / bands 95% bootstrap CIs (two-stage over seeds, then
episodes, when there are several; see ``figures.data.bootstrap_mean_ci``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from risjam.figures.data import nominal_rows, require, rows_of, seed_ci, summarize, systems
from risjam.figures.style import PAGE_W, new_figure, style, system_style
from risjam.stats.statistics import CSI_FREE_ALGOS, at_duration, crossover, pick_duration

_RATE = "Data rate (bit/s/Hz)\n(mean ± 95% bootstrap CI)"
_DIST = "Finishing distance (m)\n(mean ± 95% bootstrap CI)"
_LABELS = {"straight": "straight flight, θ = 0", "straight-cophase": "straight flight, co-phased",
           "straight-dinkelbach": "straight flight + Dinkelbach (full CSI)"}
# colours from the one style table (risjam.figures.style), so a reference looks the same in every figure
_REF_STYLE = {algo: (system_style(algo, 20).color, system_style(algo, 20).marker, ls) for algo, ls in
              (("straight", ":"), ("straight-cophase", "--"), ("straight-dinkelbach", "-."), ("baseline2", "-"))}


def _label(algo: str, n: int) -> str:
    return _LABELS.get(algo, system_style(algo, n).label)


def _reference_lines(ax: Axes, test_episodes: pd.DataFrame | None, duration_s: float, algos: Sequence[str]
                     ) -> list[tuple[str, str, float]]:
    """Horizontal mean lines with CI bands for the ``algos`` systems of test_episodes at T; (label, colour, mean)."""
    if test_episodes is None or len(test_episodes) == 0:
        return []
    df = at_duration(test_episodes[test_episodes["algo"].isin(algos)], duration_s)
    if len(df) == 0:
        return []
    out = []
    for key in systems(nominal_rows(df)):
        s = system_style(*key)
        colour = _REF_STYLE.get(key[0], (s.color,))[0]
        m, lo, hi = seed_ci(rows_of(nominal_rows(df), key))
        label = _label(*key) + (f", N={key[1]}" if key[0] in _LABELS else "")
        ax.axhline(m, color=colour, ls=s.linestyle if key[0] not in _LABELS else "--", lw=1.0, label=label)
        ax.axhspan(lo, hi, color=colour, alpha=0.15, lw=0)
        out.append((label, colour, m))
    return out


def fig12(beyond_csi: pd.DataFrame, test_episodes: pd.DataFrame | None = None,
          duration_s: float | None = None) -> Figure:
    """Fig. 12: Baseline 2's rate at T against (a) the CSI NMSE ε² (dB) and (b) the CSI delay k (slots), with the
    CSI-free systems of ``test_episodes`` as horizontal lines (95% CI bands) and a marker (with its x) where one of
    them overtakes Baseline 2.  Baseline 2 with perfect CSI (delay 0) is the dashed line of panel (a)."""
    df = require(beyond_csi, "fig12", "beyond_csi")
    t = pick_duration(df, duration_s)
    df = at_duration(df, t)
    require(df, "fig12", f"beyond_csi (T = {t:g} s)")
    panels = (("nmse_db", "CSI estimation error NMSE ε² (dB)", "a"), ("delay_slots", "CSI delay k (slots)", "b"))
    with style():
        fig = new_figure(PAGE_W, 2.7)
        axes = fig.subplots(1, 2, sharey=True)
        for ax, (imp, xlabel, letter) in zip(axes, panels, strict=True):
            sub = df[df["impairment"] == imp]
            refs = _reference_lines(ax, test_episodes, t, CSI_FREE_ALGOS)
            for key in systems(df):
                s = system_style(*key)
                name = "Baseline 2" if key[0] == "baseline2" else s.label
                name = f"{name}, N={key[1]}"
                if imp == "nmse_db":
                    perfect = rows_of(df[(df["impairment"] == "delay_slots") & (df["level"] == 0)], key)
                    if len(perfect):
                        m, lo, hi = seed_ci(perfect)
                        ax.axhline(m, color=s.color, ls=(0, (4, 2)), lw=0.8, label=f"{name}, perfect CSI")
                st = summarize(rows_of(sub, key), "mean_rate", by=("level",))
                if len(st) == 0:
                    continue
                x, y = st["level"].to_numpy(), st["mean"].to_numpy()
                ax.errorbar(x, y, yerr=np.vstack([y - st["lo"].to_numpy(), st["hi"].to_numpy() - y]), color=s.color,
                            marker=s.marker, ls="-", ms=3.5, capsize=2, elinewidth=0.7, capthick=0.7, mfc="none",
                            label=f"{name}, {'estimated' if imp == 'nmse_db' else 'outdated'} CSI")
                for label, colour, level in refs:
                    xc = crossover(x, y, level)
                    if xc is not None:
                        ahead = xc == x.min() and y[np.argmin(x)] <= level  # ahead at the best CSI already
                        ax.plot([xc], [level], marker="v", color=colour, ms=6, mec="k", mew=0.5, ls="none")
                        ax.annotate(("≤" if ahead else "") + f"{xc:.3g}", (xc, level), xytext=(0, 5),
                                    textcoords="offset points",
                                    ha="center", fontsize=6, color=colour)
            if len(sub) == 0:
                ax.text(0.5, 0.5, "no data", transform=ax.transAxes, ha="center", va="center", color="0.5")
            ax.set_xlabel(xlabel)
            if imp == "delay_slots":
                ax.xaxis.set_major_locator(MaxNLocator(integer=True))
            ax.set_title(f"({letter}) T = {t:g} s" + ("; ▼ a CSI-free system overtakes" if letter == "a" else ""))
        axes[0].set_ylabel(_RATE)
        handles, labels = {}, []
        for ax in axes:
            for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
                if lab not in handles:
                    handles[lab] = h
                    labels.append(lab)
        fig.legend([handles[lab] for lab in labels], labels, loc="outside upper center", ncols=3, frameon=False)
    return fig


def fig13(beyond_phase_bits: pd.DataFrame, duration_s: float | None = None) -> Figure:
    """Fig. 13: rate at T of every RIS system against the phase resolution b (bits; continuous at the right)."""
    df = require(beyond_phase_bits, "fig13", "beyond_phase_bits")
    t = pick_duration(df, duration_s)
    df = at_duration(df, t)
    require(df, "fig13", f"beyond_phase_bits (T = {t:g} s)")
    bits = sorted(int(b) for b in df["phase_bits"].unique())
    order = [b for b in bits if b > 0] + ([0] if 0 in bits else [])
    pos = {b: i for i, b in enumerate(order)}
    groups = df[["algo", "n_elements", "trained_phase_bits"]].drop_duplicates()
    keys = [(a, n, int(tb)) for (a, n) in systems(df)
            for tb in sorted(groups[(groups["algo"] == a) & (groups["n_elements"] == n)]["trained_phase_bits"])]
    dodge = 0.3 / max(len(keys), 1)
    with style():
        fig = new_figure(PAGE_W / 2 + 0.4, 3.0)
        ax = fig.add_subplot()
        for i, (algo, n, tb) in enumerate(keys):
            s = system_style(algo, n)
            colour, marker, ls = _REF_STYLE[algo] if algo in _LABELS else (s.color, s.marker, s.linestyle)
            sub = df[(df["algo"] == algo) & (df["n_elements"] == n) & (df["trained_phase_bits"] == tb)]
            st = summarize(sub, "mean_rate", by=("phase_bits",))
            x = np.array([pos[int(b)] for b in st["phase_bits"]]) + (i - (len(keys) - 1) / 2) * dodge
            srt = np.argsort(x)
            y = st["mean"].to_numpy()
            label = _label(algo, n) + (f", N={n}" if algo in _LABELS else "")
            label += f" (trained b={tb})" if tb and "trained at b=" not in label else ""
            ax.errorbar(x[srt], y[srt], yerr=np.vstack([y - st["lo"].to_numpy(), st["hi"].to_numpy() - y])[:, srt],
                        color=colour, marker=marker, ls=ls, ms=3.5, capsize=2, elinewidth=0.7, capthick=0.7,
                        mfc="none", label=label)
        ax.set_xticks(range(len(order)))
        ax.set_xticklabels([f"{b}" if b else "cont." for b in order])
        ax.set_xlabel("RIS phase resolution b (bits)")
        ax.set_ylabel(_RATE)
        ax.set_title(f"T = {t:g} s; trained with continuous phases unless noted")
        ax.legend(loc="best", ncols=1)
    return fig


def _motion_label(row: pd.Series) -> str:
    m = str(row["jammer_motion"])
    if m == "static":
        return "static"
    if m == "gauss_markov":
        return f"Gauss-Markov\n{row['jammer_speed_mps']:g} m/s, α={row['jammer_memory']:g}"
    if m == "patrol":
        return f"patrol\n{row['jammer_speed_mps']:g} m/s, R={row['jammer_patrol_radius_m']:g} m"
    return m


def fig14(beyond_jammer_motion: pd.DataFrame, duration_s: float | None = None) -> Figure:
    """Fig. 14: (a) rate and (b) finishing distance at T per system (bars) and jammer motion model (groups; the
    static jammer first, the reference)."""
    df = require(beyond_jammer_motion, "fig14", "beyond_jammer_motion")
    t = pick_duration(df, duration_s)
    df = at_duration(df, t)
    require(df, "fig14", f"beyond_jammer_motion (T = {t:g} s)")
    params = ["jammer_motion", "jammer_speed_mps", "jammer_memory", "jammer_patrol_radius_m"]
    rank = {"static": 0, "gauss_markov": 1, "patrol": 2}
    settings = df[params].drop_duplicates()
    settings = settings.assign(_r=settings["jammer_motion"].map(rank).fillna(9)).sort_values(["_r", *params[1:]])
    if (settings["jammer_motion"] == "static").sum() > 1:  # the static jammer ignores the parameters: one group
        settings = pd.concat([settings[settings["jammer_motion"] == "static"].iloc[:1],
                              settings[settings["jammer_motion"] != "static"]])
    keys = systems(df)
    width = 0.8 / max(len(keys), 1)
    with style():
        fig = new_figure(PAGE_W, 2.7)
        axes = fig.subplots(1, 2)
        for ax, column, ylabel, letter in zip(axes, ("mean_rate", "final_distance"), (_RATE, _DIST), "ab",
                                              strict=True):
            for i, key in enumerate(keys):
                s = system_style(*key)
                colour = _REF_STYLE[key[0]][0] if key[0] in _LABELS else s.color
                sub = rows_of(df, key)
                stats = []
                for _, st in settings.iterrows():
                    pick = sub["jammer_motion"] == st["jammer_motion"]
                    if st["jammer_motion"] != "static":
                        for p in params[1:]:
                            pick &= np.isclose(sub[p].to_numpy(float), float(st[p]))
                    stats.append(seed_ci(sub[pick], column) if pick.any() else (np.nan, np.nan, np.nan))
                m, lo, hi = (np.array(v) for v in zip(*stats, strict=True))
                x = np.arange(len(settings)) + (i - (len(keys) - 1) / 2) * width
                ax.bar(x, m, width * 0.92, color=colour, alpha=0.85, edgecolor="white", lw=0.3,
                       label=_label(*key) + (f", N={key[1]}" if key[0] in _LABELS else ""),
                       hatch="//" if s.linestyle == "--" else None)
                ax.errorbar(x, m, yerr=np.vstack([m - lo, hi - m]), fmt="none", ecolor="k", elinewidth=0.7, capsize=2,
                            capthick=0.7)
            ax.set_xticks(np.arange(len(settings)))
            ax.set_xticklabels([_motion_label(r) for _, r in settings.iterrows()])
            ax.set_xlabel("Jammer motion")
            ax.set_ylabel(ylabel)
            ax.set_title(f"({letter}) T = {t:g} s")
            ax.grid(axis="x", visible=False)
        fig.legend(*axes[0].get_legend_handles_labels(), loc="outside upper center", ncols=min(len(keys), 4),
                   frameon=False)
    return fig


def fig15(beyond_ris_size: pd.DataFrame, test_episodes: pd.DataFrame | None = None,
          duration_s: float | None = None) -> Figure:
    """Fig. 15: rate at T against the RIS size N (log axis): the references along the straight flight, Baseline 2's
    Dinkelbach phases along its trained flight (replayed, not retrained), TD3 at the N it was trained for (from
    ``test_episodes``) and Baseline 1 (no RIS) as a horizontal line."""
    df = require(beyond_ris_size, "fig15", "beyond_ris_size")
    t = pick_duration(df, duration_s)
    df = at_duration(df, t)
    require(df, "fig15", f"beyond_ris_size (T = {t:g} s)")
    ref_order = ["straight", "straight-cophase", "straight-dinkelbach", "baseline2"]
    curves = df[["algo", "flight"]].drop_duplicates()
    curves = curves.assign(_r=curves["algo"].map({a: i for i, a in enumerate(ref_order)}).fillna(9))
    ns = sorted(int(n) for n in df["n_elements"].unique())
    with style():
        fig = new_figure(PAGE_W / 2 + 0.4, 3.0)
        ax = fig.add_subplot()
        for _, c in curves.sort_values(["_r", "algo", "flight"]).iterrows():
            algo, flight = str(c["algo"]), str(c["flight"])
            colour, marker, ls = _REF_STYLE.get(algo, (system_style(algo, 20).color, "P", "-"))
            sub = df[(df["algo"] == algo) & (df["flight"] == flight)]
            st = summarize(sub, "mean_rate", by=("n_elements",))
            x, y = st["n_elements"].to_numpy(float), st["mean"].to_numpy()
            label = _LABELS.get(algo) or (f"Baseline 2 phases on its flight ({flight.split('-')[-1]})"
                                          if algo == "baseline2" else f"{algo} ({flight})")
            ax.errorbar(x, y, yerr=np.vstack([y - st["lo"].to_numpy(), st["hi"].to_numpy() - y]), color=colour,
                        marker=marker, ls=ls, ms=3.5, capsize=2, elinewidth=0.7, capthick=0.7, mfc="none",
                        label=label)
        if test_episodes is not None and len(test_episodes):
            te = nominal_rows(at_duration(test_episodes, t)) if len(at_duration(test_episodes, t)) else None
            if te is not None:
                for key in systems(te[te["algo"] == "td3"]):
                    s = system_style(*key)
                    m, lo, hi = seed_ci(rows_of(te, key))
                    ax.errorbar([key[1]], [m], yerr=[[m - lo], [hi - m]], color=s.color, marker="*", ms=8, ls="none",
                                capsize=2, elinewidth=0.7, label=f"{s.label} (trained at this N)")
                    if key[1] not in ns:
                        ns.append(key[1])
                for key in systems(te[te["algo"] == "baseline1"]):
                    s = system_style(*key)
                    m, lo, hi = seed_ci(rows_of(te, key))
                    ax.axhline(m, color=s.color, ls=s.linestyle, lw=1.0, label=s.label)
                    ax.axhspan(lo, hi, color=s.color, alpha=0.15, lw=0)
        ax.set_xscale("log")
        ns = sorted(set(ns))
        ax.set_xticks(ns)
        ax.set_xticklabels([f"{n}" for n in ns])
        ax.minorticks_off()
        ax.set_xlabel("RIS elements N = N_x N_y")
        ax.set_ylabel(_RATE)
        ax.set_title(f"T = {t:g} s; flights fixed, phases per system")
        ax.legend(loc="best")
    return fig


__all__ = ["fig12", "fig13", "fig14", "fig15"]
