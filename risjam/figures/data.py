"""Selection and statistics shared by the figures: systems present, nominal jammer, bootstrap intervals.

Confidence intervals are percentile bootstraps with a fixed :class:`numpy.random.Generator` seed
(:data:`BOOT_SEED`, a fresh generator per series), so a figure is a deterministic function of its tables:

* training curves (Fig. 4): 95% CI of the mean over *seeds* (resample whole seeds, per episode);
* test metrics (Figs. 7, 8, 11): 95% CI of the mean test value. With one training seed the test episodes are
  resampled; with several, a two-stage bootstrap resamples the seeds and then each drawn seed's episodes, because
  seed-to-seed variation of the trained policy dwarfs the episode noise (pooling seed-episodes would hide it).
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence

import numpy as np
import pandas as pd

from risjam.errors import RisjamError
from risjam.figures.style import system_order

BOOT_SEED = 20240607
N_BOOT = 1000
CI_LEVEL = 0.95
CI_NOTE_SEEDS = "mean over seeds, band: 95% bootstrap CI over seeds"
CI_NOTE_EPISODES = "mean, bars: 95% bootstrap CI (over seeds, then episodes)"
_ATOL = 1e-6  # metres / seconds: float keys from CSV compare with a tolerance


def require(df: pd.DataFrame | None, fig: str, table: str) -> pd.DataFrame:
    """Raise :class:`RisjamError` naming the figure and the table when there is nothing to plot."""
    if df is None or len(df) == 0:
        raise RisjamError(f"{fig}: no data in the {table} table")
    return df


def systems(df: pd.DataFrame) -> list[tuple[str, int]]:
    """System keys ``(algo, n_elements)`` present in ``df``, in the canonical order."""
    keys = {(str(a), int(n)) for a, n in df[["algo", "n_elements"]].drop_duplicates().itertuples(index=False)}
    return system_order(list(keys))


def rows_of(df: pd.DataFrame, key: tuple[str, int]) -> pd.DataFrame:
    """The rows of one system."""
    return df[(df["algo"] == key[0]) & (df["n_elements"] == key[1])]


def at_jammer(df: pd.DataFrame, jammer: Sequence[float]) -> pd.DataFrame:
    jx, jy = float(jammer[0]), float(jammer[1])
    ok = np.isclose(df["jammer_x"].to_numpy(float), jx, atol=_ATOL) & np.isclose(
        df["jammer_y"].to_numpy(float), jy, atol=_ATOL
    )
    return df[ok]


def jammer_positions(df: pd.DataFrame) -> list[tuple[float, float]]:
    """Distinct (jammer_x, jammer_y) in ``df``, sorted."""
    pos = df[["jammer_x", "jammer_y"]].drop_duplicates().itertuples(index=False)
    return sorted((float(x), float(y)) for x, y in pos)


def most_frequent_jammer(df: pd.DataFrame) -> tuple[float, float]:
    """The trained (nominal) jammer position of one system's rows.

    The nominal position is the one tested at the most mission durations (the robustness tests of other positions
    use a single T), ties broken by row count, then by position.
    """
    g = df.groupby(["jammer_x", "jammer_y"])
    stats = pd.DataFrame({"n_dur": g["duration_s"].nunique(), "n": g.size()}).reset_index()
    stats = stats.sort_values(["n_dur", "n", "jammer_x", "jammer_y"], ascending=[False, False, True, True])
    top = stats.iloc[0]
    return (float(top["jammer_x"]), float(top["jammer_y"]))


def landmark_jammer(landmarks: pd.DataFrame | None) -> tuple[float, float] | None:
    """(x, y) of the ``jammer`` landmark, or None when absent."""
    if landmarks is None:
        return None
    row = landmarks[landmarks["name"] == "jammer"]
    if len(row) == 0:
        return None
    return (float(row["x"].iloc[0]), float(row["y"].iloc[0]))


def nominal_rows(df: pd.DataFrame, jammer: Sequence[float] | None = None) -> pd.DataFrame:
    """Rows at the nominal jammer position, per system.

    The rows the table marks ``nominal``; for a system without such rows (or a frame without the column) the rows
    at ``jammer`` (x, y) if given, else its most frequent position (:func:`most_frequent_jammer`).
    """
    parts = []
    for key in systems(df):
        sub = rows_of(df, key)
        picked = sub[sub["nominal"].to_numpy(bool)] if "nominal" in sub.columns else sub.iloc[:0]
        if len(picked) == 0 and jammer is not None:
            picked = at_jammer(sub, jammer)
        if len(picked) == 0:
            picked = at_jammer(sub, most_frequent_jammer(sub))
        parts.append(picked)
    return pd.concat(parts) if parts else df.iloc[:0]


def bootstrap_mean_ci(values: np.ndarray, seed: int = BOOT_SEED, n_boot: int = N_BOOT,
                      groups: np.ndarray | None = None) -> tuple[float, float, float]:
    """Mean of a 1-D sample and its percentile-bootstrap 95% CI.

    groups: optional cluster label per value (the training seed). With two or more clusters the bootstrap is
    two-stage: draw clusters with replacement, then each drawn cluster's values with replacement; a replicate's
    mean is over all values drawn. Otherwise the values are resampled directly.
    """
    x = np.asarray(values, dtype=float)
    if x.size == 0:
        return (np.nan, np.nan, np.nan)
    mean = float(x.mean())
    if x.size == 1:
        return (mean, mean, mean)
    rng = np.random.default_rng(seed)
    labels = None if groups is None else np.unique(np.asarray(groups))
    if labels is None or labels.size < 2:
        means = x[rng.integers(0, x.size, size=(n_boot, x.size))].mean(axis=1)
    else:
        g = np.asarray(groups)
        members = [x[g == lab] for lab in labels]
        sizes = np.array([m.size for m in members], dtype=float)
        # stage 2 for every cluster and replicate: the mean of its values resampled (n_boot, C)
        inner = np.stack([m[rng.integers(0, m.size, size=(n_boot, m.size))].mean(axis=1) for m in members], axis=1)
        pick = rng.integers(0, labels.size, size=(n_boot, labels.size))  # stage 1: clusters drawn
        rows = np.arange(n_boot)[:, None]
        means = (inner[rows, pick] * sizes[pick]).sum(axis=1) / sizes[pick].sum(axis=1)
    a = (1 - CI_LEVEL) / 2
    lo, hi = np.quantile(means, [a, 1 - a])
    return (mean, float(lo), float(hi))


def bootstrap_curve_ci(
    curves: np.ndarray, seed: int = BOOT_SEED, n_boot: int = N_BOOT
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean over seeds of curves ``(S, E)`` (NaN = episode missing for that seed) and a 95% CI over seeds.

    Whole seeds are resampled (a seed's curve is one draw), so the band reflects seed-to-seed variation.  With a
    single seed the band collapses onto the mean.
    """
    c = np.asarray(curves, dtype=float)
    with warnings.catch_warnings():  # all-NaN columns (episode absent in a resample) are expected
        warnings.simplefilter("ignore", RuntimeWarning)
        mean = np.nanmean(c, axis=0)
        if c.shape[0] < 2:
            return mean, mean.copy(), mean.copy()
        rng = np.random.default_rng(seed)
        s = c.shape[0]
        idx = rng.integers(0, s, size=(n_boot, s))
        counts = np.zeros((n_boot, s))  # how often each seed is drawn: a mean over draws is a weighted mean
        np.add.at(counts, (np.arange(n_boot)[:, None], idx), 1.0)
        present = ~np.isnan(c)
        means = (counts @ np.where(present, c, 0.0)) / (counts @ present)  # (n_boot, E), NaN if no seed drawn
        a = (1 - CI_LEVEL) / 2
        lo, hi = np.nanquantile(means, [a, 1 - a], axis=0)
    return mean, lo, hi


def seed_ci(df: pd.DataFrame, column: str = "mean_rate") -> tuple[float, float, float]:
    """Mean of ``column`` over the rows and its bootstrap CI, two-stage over the ``seed`` column when it holds several
    (:func:`bootstrap_mean_ci`; NaN for no rows)."""
    return bootstrap_mean_ci(df[column].to_numpy(float), groups=df["seed"].to_numpy() if "seed" in df else None)


def summarize(df: pd.DataFrame, column: str, by: Sequence[str] = ("duration_s",)) -> pd.DataFrame:
    """Per group: n, mean and std of ``column`` over the seed-episode rows, and its bootstrap CI (lo, hi), two-stage
    over seeds when the group has several (see :func:`bootstrap_mean_ci`)."""
    out = []
    for vals, g in df.groupby(list(by), sort=True):
        vals = vals if isinstance(vals, tuple) else (vals,)
        mean, lo, hi = seed_ci(g, column)
        out.append((*vals, len(g), mean, lo, hi, float(g[column].std(ddof=1)) if len(g) > 1 else 0.0))
    return pd.DataFrame(out, columns=[*by, "n", "mean", "lo", "hi", "std"])
