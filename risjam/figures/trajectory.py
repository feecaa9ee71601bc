"""Figs. 5 and 6: the UAV trajectories of each system (every seed's first test episode at the nominal jammer), in 3D
and projected.

The non-learning references are systems like any other (their own labels, ``risjam.figures.style.REFERENCES``); the
three straight flights share one path, so all but the first are labelled "(same path as ...)", naming it.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from risjam.errors import RisjamError
from risjam.figures.data import (
    landmark_jammer,
    nominal_rows,
    require,
    rows_of,
    systems,
)
from risjam.figures.style import COLUMN_W, new_figure, style, system_style
from risjam.stats.statistics import at_duration, pick_duration


# Caption of Figs. 5/6: green/red dots start/destination, orange/yellow triangles BS/jammer, blue square RIS.
LANDMARK_STYLE = {
    "start": {"marker": "o", "color": "#2ca02c", "label": "Start $q_0$"},
    "goal": {"marker": "o", "color": "#e41a1c", "label": "Destination $q_F$"},
    "bs": {"marker": "^", "color": "#ff7f00", "label": "BS"},
    "jammer": {"marker": "^", "color": "#ffd92f", "label": "Jammer"},
    "ris": {"marker": "s", "color": "#1f55d4", "label": "RIS"},
}


def seed_episodes(
    test_steps: pd.DataFrame, landmarks: pd.DataFrame | None, duration_s: float | None = None
) -> tuple[float, dict[tuple[str, int], dict[int, pd.DataFrame]]]:
    """Every seed's first test episode per system: at T = ``duration_s`` (default 30 s if present, else the largest
    T) and the nominal jammer (:func:`~risjam.figures.data.nominal_rows`, given the landmarks' jammer).

    Returns the duration used and ``{system: {seed: rows sorted by t}}`` (seeds ascending); systems without such rows
    are skipped.
    """
    duration_s = pick_duration(test_steps, duration_s)
    jam = landmark_jammer(landmarks)
    out: dict[tuple[str, int], dict[int, pd.DataFrame]] = {}
    for key in systems(test_steps):
        sub = at_duration(rows_of(test_steps, key), duration_s)
        if len(sub) == 0:
            continue
        sub = nominal_rows(sub, jam)
        per_seed = {}
        for seed, g in sorted(sub.groupby("seed"), key=lambda kv: kv[0]):
            per_seed[int(seed)] = g[g["episode"] == g["episode"].min()].sort_values("t")
        if per_seed:
            out[key] = per_seed
    return float(duration_s), out


def _other_seeds(per_seed: dict[int, pd.DataFrame]) -> list[pd.DataFrame]:
    return list(per_seed.values())[1:]


def _seed_note(per_seed: dict[int, pd.DataFrame]) -> str:
    """Legend suffix of a system with several seeds: which seed is the full line."""
    seeds = list(per_seed)
    more = len(seeds) - 1
    return f" (seed {seeds[0]}; light: {more} more seed{'s' if more > 1 else ''})" if more else ""


def path_labels(trajs: dict[tuple[str, int], pd.DataFrame],
                per_seed: dict[tuple[str, int], dict[int, pd.DataFrame]] | None = None) -> dict[tuple[str, int], str]:
    """Legend label per system; a system flying exactly the path of one listed before it (the reference flights
    differ only in their RIS phases; a user's agent may copy a committed one) is labelled "(same path as <that
    system>[, seed <s>])", since its line hides under the other (the seed named when that system has several)."""
    out: dict[tuple[str, int], str] = {}
    seen: list[tuple[tuple[str, int], np.ndarray]] = []
    for key, tr in trajs.items():
        xyz = tr[["x", "y", "z"]].to_numpy(float)
        under = next((k for k, p in seen if p.shape == xyz.shape and np.allclose(p, xyz, atol=1e-6, rtol=0)), None)
        out[key] = system_style(*key).label
        if under is not None:
            seeds = list((per_seed or {}).get(under, {}))
            seed = f", seed {seeds[0]}" if len(seeds) > 1 else ""
            out[key] += f" (same path as {system_style(*under).label}{seed})"
        seen.append((key, xyz))
    return out


def draw_landmarks(ax: Axes, landmarks: pd.DataFrame, dims: str) -> None:
    """Mark the landmarks present (``dims`` = "xy" or "xyz")."""
    for name, kw in LANDMARK_STYLE.items():
        row = landmarks[landmarks["name"] == name]
        if len(row) == 0:
            continue
        coords = [[row[d].iloc[0]] for d in dims]
        ax.plot(*coords, ls="none", mec="k", mew=0.5, ms=6, zorder=5, **kw)


def ground_level(landmarks: pd.DataFrame) -> float | None:
    """The altitude floor z_min of the landmarks' ``ground`` row (absent in results made before the floor)."""
    row = landmarks[landmarks["name"] == "ground"]
    return float(row["z"].iloc[0]) if len(row) else None


def _trajectories(test_steps: pd.DataFrame, landmarks: pd.DataFrame, fig: str, duration_s: float | None):
    require(test_steps, fig, "test_steps")
    require(landmarks, fig, "landmarks")
    t_used, per_seed = seed_episodes(test_steps, landmarks, duration_s)
    if not per_seed:
        raise RisjamError(f"{fig}: no test_steps rows at T={t_used:g} s")
    return t_used, {key: next(iter(seeds.values())) for key, seeds in per_seed.items()}, per_seed


def fig5(test_steps: pd.DataFrame, landmarks: pd.DataFrame, duration_s: float | None = None) -> Figure:
    """Fig. 5: 3D UAV trajectory per system (the first test episode of the first seed, T = 30 s; a learned system's
    other seeds as light lines) with the landmarks:
    green/red dots start/destination, orange/yellow triangles BS/jammer, blue square RIS reference point."""
    t_used, trajs, per_seed = _trajectories(test_steps, landmarks, "fig5", duration_s)
    with style():
        fig = new_figure(COLUMN_W, 3.3)
        ax = fig.add_subplot(projection="3d")
        labels = path_labels(trajs, per_seed)
        for key, tr in trajs.items():
            s = system_style(*key)
            ax.plot(tr["x"], tr["y"], tr["z"], color=s.color, ls=s.linestyle, lw=1.1,
                    label=labels[key] + _seed_note(per_seed[key]))
            for other in _other_seeds(per_seed[key]):
                ax.plot(other["x"], other["y"], other["z"], color=s.color, ls=s.linestyle, lw=0.5, alpha=0.4)
        draw_landmarks(ax, landmarks, "xyz")
        z0 = ground_level(landmarks)
        if z0 is not None:  # the ground plane z = z_min under the flights
            (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
            gx, gy = np.meshgrid([x0, x1], [y0, y1])
            ax.plot_surface(gx, gy, np.full_like(gx, z0), color="#8c6d46", alpha=0.18, linewidth=0, zorder=0)
            ax.set_xlim(x0, x1)
            ax.set_ylim(y0, y1)
            ax.set_zlim(bottom=min(ax.get_zlim()[0], z0))
        ax.set_xlabel("x (m)", labelpad=-4)
        ax.set_ylabel("y (m)", labelpad=-4)
        ax.set_zlabel("z (m)", labelpad=-6)
        ax.tick_params(pad=-2, labelsize=6)
        for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
            axis.set_major_locator(MaxNLocator(4))
        ax.view_init(elev=22, azim=-60)
        ax.text2D(0.0, 0.97, f"T = {t_used:g} s", transform=ax.transAxes, fontsize=7)
        fig.legend(loc="outside lower center", ncols=3, fontsize=5.5, frameon=False, handlelength=1.8,
                   columnspacing=0.8)
    return fig


def fig6(test_steps: pd.DataFrame, landmarks: pd.DataFrame, duration_s: float | None = None) -> Figure:
    """Fig. 6: (a) the trajectories of Fig. 5 projected on the x-y plane with the same landmarks, (b) altitude z
    over time t."""
    t_used, trajs, per_seed = _trajectories(test_steps, landmarks, "fig6", duration_s)
    with style():
        fig = new_figure(COLUMN_W, 5.0)
        ax_xy, ax_z = fig.subplots(2, 1, height_ratios=[1.35, 1])
        labels = path_labels(trajs, per_seed)
        for key, tr in trajs.items():
            s = system_style(*key)
            label = labels[key] + _seed_note(per_seed[key])
            ax_xy.plot(tr["x"], tr["y"], color=s.color, ls=s.linestyle, lw=1.1, label=label)
            ax_z.plot(tr["t"], tr["z"], color=s.color, ls=s.linestyle, lw=1.1, label=label)
            for other in _other_seeds(per_seed[key]):
                ax_xy.plot(other["x"], other["y"], color=s.color, ls=s.linestyle, lw=0.5, alpha=0.4)
                ax_z.plot(other["t"], other["z"], color=s.color, ls=s.linestyle, lw=0.5, alpha=0.4)
        draw_landmarks(ax_xy, landmarks, "xy")
        ax_xy.set_xlabel("x (m)")
        ax_xy.set_ylabel("y (m)")
        ax_xy.set_aspect("equal", adjustable="datalim")
        ax_xy.set_title(f"(a) x-y projection, T = {t_used:g} s")
        fig.legend(*ax_xy.get_legend_handles_labels(), loc="outside lower center", ncols=3, fontsize=5.5,
                   frameon=False, handlelength=1.8, columnspacing=0.8)
        z0 = ground_level(landmarks)
        if z0 is not None:
            lo = min(ax_z.get_ylim()[0], z0 - 5.0)
            ax_z.axhspan(lo, z0, color="#8c6d46", alpha=0.25, lw=0)
            ax_z.axhline(z0, color="#8c6d46", lw=0.8)
            ax_z.text(0.01, z0, f" ground z = {z0:g} m", transform=ax_z.get_yaxis_transform(), fontsize=6,
                      va="bottom", color="#5b4630")
            ax_z.set_ylim(bottom=lo)
        ax_z.set_xlabel("t (s)")
        ax_z.set_ylabel("z (m)")
        ax_z.set_title("(b) altitude")
    return fig
