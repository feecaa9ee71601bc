"""The estimators that the claims, the findings, the comparison and the figures share, on per-seed scores.

Percentile bootstraps with a fixed seed (:data:`BOOT_SEED`), two-stage over training seeds then (paired) test
episodes (:func:`contrast_stats`, :func:`bootstrap_side`, :func:`episode_counts`); P(A better) (:func:`p_contrast`,
:func:`prob_improvement`); the IQM; the verdict rule (:func:`verdict`); the convergence statistics of a training
curve (:func:`convergence_stats`); the collapse rule's constants; the crossover of a curve with a level; the
outcome cubes of per-episode tables (:func:`common_episodes`, :func:`outcome_cube`, :func:`episode_term`,
:func:`difference`).  The
rationale of each choice (why the seed is the unit, why not rliable, the coverage with few seeds) is in
:mod:`risjam.stats.claims`.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

from risjam.errors import RisjamError

BOOT_SEED = 20240607
N_BOOT = 2000
CI_LEVEL = 0.95
#: the collapse rule of ``measures.collapsed_seeds``: mean ``accel_saturation`` (train.csv: the fraction of the
#: episode's (slot, acceleration component) with |mu(s)| >= 0.99) over a seed's last 100 episodes >= 0.5
COLLAPSE_COLUMN, COLLAPSE_WINDOW, COLLAPSE_SATURATION = "accel_saturation", 100, 0.5
#: the test-time collapse rule of ``measures.frozen_flights``: a slot is *frozen* when the applied acceleration
#: (second difference of the positions over delta^2) is below FROZEN_ACCEL_MPS2 on every axis; a seed is collapsed
#: when at least FROZEN_SHARE of its trajectory episodes' slots are frozen.  Flights are *identical* when their
#: positions agree to IDENTICAL_M at every slot.
FROZEN_ACCEL_MPS2, FROZEN_SHARE, IDENTICAL_M = 1e-3, 0.5, 1e-3
#: the CSI-free systems (Fig. 12's horizontal references, the findings' CSI crossover): they need no CSI of the
#: jammer's links (TD3 learns the phases from the SINR; the co-phased straight flight aligns the BS path only)
CSI_FREE_ALGOS = ("td3", "straight-cophase")
NOMINAL_T = 30.0
_ATOL = 1e-6  # seconds: float keys from CSV compare with a tolerance


def system_label(algo: str, n: int) -> str:
    return f"{algo} N={n}"


def is_learned(algo: str) -> bool:
    from risjam.systems.registry import NON_LEARNED

    return algo not in NON_LEARNED


def spearman(x: np.ndarray, y: np.ndarray) -> float:
    rx, ry = pd.Series(x).rank().to_numpy(), pd.Series(y).rank().to_numpy()
    if np.std(rx) == 0 or np.std(ry) == 0:
        return float("nan")
    return float(np.corrcoef(rx, ry)[0, 1])


def ols_slope(y: np.ndarray, t: np.ndarray) -> np.ndarray:
    """OLS slope of y (..., D) on t (D,)."""
    tc = t - t.mean()
    return np.sum((y - y.mean(axis=-1, keepdims=True)) * tc, axis=-1) / np.sum(tc * tc)



def prob_improvement(a: Sequence[float], b: Sequence[float]) -> float:
    """P(X > Y) + P(X = Y)/2 for X uniform over ``a`` and Y over ``b`` (all pairs)."""
    a, b = np.asarray(a, float)[:, None], np.asarray(b, float)[None, :]
    return float(np.mean((a > b) + 0.5 * (a == b)))


def iqm(x: Sequence[float]) -> float:
    """Interquartile mean: drop int(n/4) values at each end of the sorted sample and average the rest (the same as
    ``scipy.stats.trim_mean(x, 0.25)``, rliable's IQM)."""
    v = np.sort(np.asarray(x, float))
    k = int(0.25 * v.size)
    return float(v[k:v.size - k].mean())


def tail_probability(level: float = CI_LEVEL) -> float:
    """(1 - level) / 2 rounded to 12 decimals: 0.025 for 95 %, where the float expression gives 0.025000000000000022,
    which moves an order-statistic quantile (``method="inverted_cdf"``, 2000 replicates) by one replicate."""
    return round((1.0 - level) / 2.0, 12)


def percentile_ci(replicates: np.ndarray, level: float = CI_LEVEL) -> tuple[float, float]:
    a = (1 - level) / 2
    lo, hi = np.quantile(replicates, [a, 1 - a])
    return float(lo), float(hi)


@dataclass(frozen=True)
class Term:
    """One system's per-seed scores in a contrast: ``point`` (S,) and stage-2 (episode) replicates (n_boot, S)."""

    system: str
    weight: float
    point: np.ndarray
    replicates: np.ndarray
    learned: bool


def contrast_stats(side_a: Sequence[Term], side_b: Sequence[Term], direction: int, key: str,
                   n_boot: int | None = None) -> dict[str, float]:
    """Difference (A - B), its two-stage bootstrap CI, IQM difference and P(A better than B) for a linear contrast.

    A side's value is sum_k w_k mean_seeds(score_k).  Stage 1 draws every learned term's seeds with replacement
    (a learned term with one seed makes the CI unbounded); stage 2 is in the terms' replicates.  ``direction``: +1 if
    the paper says A > B, -1 if A < B; ``key`` seeds the stage-1 generator.
    """
    terms = _signed(side_a, side_b)
    n_boot = n_boot or min(t.replicates.shape[0] for t in terms)
    rng = np.random.default_rng([BOOT_SEED, zlib.crc32(key.encode())])
    boot = bootstrap_side(terms, n_boot, rng)
    lo, hi = (-np.inf, np.inf) if boot is None else percentile_ci(boot)
    value = lambda side, f: float(sum(t.weight * f(t.point) for t in side))  # noqa: E731
    mean_a, mean_b = value(side_a, np.mean), value(side_b, np.mean)
    iqm_a, iqm_b = value(side_a, iqm), value(side_b, iqm)
    return {"mean_a": mean_a, "mean_b": mean_b, "diff": mean_a - mean_b, "ci_lo": lo, "ci_hi": hi,
            "iqm_a": iqm_a, "iqm_b": iqm_b, "iqm_diff": iqm_a - iqm_b,
            "p_improve": p_contrast(terms, direction)}


def bootstrap_side(terms: Sequence[Term], n_boot: int, rng: np.random.Generator) -> np.ndarray | None:
    """Two-stage bootstrap replicates (n_boot,) of sum_k w_k mean_seeds(score_k); None when a learned term has a
    single seed (its spread over seeds is unknown: the CI is unbounded).  Stage 1 draws each learned term's seeds
    with replacement from ``rng``; stage 2 is in the terms' (paired) episode replicates."""
    boot = np.zeros(n_boot)
    for t in terms:
        s = t.point.size
        reps = t.replicates[:n_boot]
        if t.learned and s < 2:
            return None
        if t.learned:
            pick = rng.integers(0, s, size=(n_boot, s))
            boot += t.weight * np.take_along_axis(reps, pick, axis=1).mean(axis=1)
        else:
            boot += t.weight * reps.mean(axis=1)
    return boot


def p_contrast(terms: Sequence[Term], direction: int, max_combos: int = 200_000) -> float:
    """P(direction * sum_k w_k X_k > 0) + ties/2, X_k uniform over term k's seed scores, by explicit enumeration."""
    sizes = [t.point.size for t in terms]
    if int(np.prod(sizes)) > max_combos:  # pragma: no cover - many seeds: Monte Carlo over combinations
        rng = np.random.default_rng(BOOT_SEED)
        total = sum(t.weight * t.point[rng.integers(0, t.point.size, max_combos)] for t in terms)
    else:
        total = np.zeros(sizes)
        for k, t in enumerate(terms):
            shape = [1] * len(terms)
            shape[k] = t.point.size
            total = total + t.weight * t.point.reshape(shape)
    total = direction * np.asarray(total, float).ravel()
    scale = max(1.0, float(np.max(np.abs(total))) if total.size else 1.0)
    tie = np.abs(total) <= 1e-12 * scale
    return float(np.mean((total > 0) & ~tie) + 0.5 * np.mean(tie))


def verdict(lo: float, hi: float, direction: int, words: tuple[str, str, str] = ("Reproduced", "Contradicted",
                                                                                    "Inconclusive")) -> str:
    """The verdict rule on a CI [lo, hi] of A - B with the paper's ``direction`` (+1: A > B, -1: A < B)."""
    if not (np.isfinite(lo) and np.isfinite(hi)):
        return words[2]
    a, b = sorted((direction * lo, direction * hi))
    if a > 0:
        return words[0]
    if b < 0:
        return words[1]
    return words[2]


def episode_counts(duration: float, n_episodes: int, n_boot: int) -> np.ndarray:
    """Resampling counts (n_boot, E) of the test episodes at T; shared by every system and seed (paired bootstrap)."""
    return resample_counts(np.random.default_rng([BOOT_SEED, int(round(duration * 1e6)), n_episodes]), n_episodes,
                           n_boot)


def resample_counts(rng: np.random.Generator, n_episodes: int, n_boot: int) -> np.ndarray:
    """(n_boot, E) counts of E episodes drawn with replacement, n_boot times: replicate means are counts @ x / E."""
    idx = rng.integers(0, n_episodes, size=(n_boot, n_episodes))
    counts = np.zeros((n_boot, n_episodes))
    np.add.at(counts, (np.arange(n_boot)[:, None], idx), 1.0)
    return counts



# ----------------------------------------------------------------------------------------- convergence statistics
CONVERGENCE_FRACTION = 0.95
MAX_WINDOW = 100


def smoothing_window(episodes: int) -> int:
    """Window w of the convergence statistics: a tenth of the training, at most 100 episodes (the paper's 3000-episode
    runs: w = 100), at least 1."""
    return int(max(1, min(MAX_WINDOW, episodes // 10)))


def trailing_mean(rewards: np.ndarray, window: int) -> np.ndarray:
    """s_i = mean of r_{i-w+1..i} (the first w-1 episodes: the mean of those so far), along the last axis."""
    r = np.asarray(rewards, dtype=float)
    c = np.concatenate([np.zeros(r.shape[:-1] + (1,)), np.cumsum(r, axis=-1)], axis=-1)
    i = np.arange(1, r.shape[-1] + 1)
    lo = np.maximum(i - window, 0)
    return (c[..., i] - c[..., lo]) / (i - lo)


def convergence_stats(episodes: np.ndarray, rewards: np.ndarray) -> dict[str, float | int]:
    """Convergence statistics of one seed's training curve (``episodes`` ascending, ``rewards`` per episode).

    * ``max_reward_episode``: the episode of maximum per-episode reward (the statistic the paper quotes, "maximum
      reward at the 654th episode"); it lands on one noisy episode and is not robust.
    * ``conv95_episode``: the first episode i >= w at which the smoothed curve s_i (trailing mean over
      w = :func:`smoothing_window` episodes) has covered 95 % of the rise from its initial level I = s_w (mean of the
      first w episodes) to its final level F = s_E (mean of the last w episodes): s_i >= I + 0.95 (F - I).  Offset- and
      scale-free (rewards may be negative); a curve that never rises above its start (F <= I) has converged at w.
    """
    ep = np.asarray(episodes)
    r = np.asarray(rewards, dtype=float)
    w = smoothing_window(r.size)
    s = trailing_mean(r, w)
    initial, final = float(s[w - 1]), float(s[-1])
    threshold = initial + CONVERGENCE_FRACTION * (final - initial)
    hit = np.nonzero(s[w - 1:] >= threshold - 1e-12 * max(1.0, abs(threshold)))[0]
    k = int(np.argmax(r))
    return {"episodes": int(r.size), "window": w, "max_reward_episode": int(ep[k]), "max_reward": float(r[k]),
            "conv95_episode": int(ep[w - 1 + hit[0]]), "initial_level": initial, "final_level": final}


# -------------------------------------------------------------------------------------------------- curves and T
def at_duration(df: pd.DataFrame, duration_s: float) -> pd.DataFrame:
    """The rows of ``df`` at mission duration ``duration_s`` (float keys read from CSV: within 1e-6 s)."""
    return df[np.isclose(df["duration_s"].to_numpy(float), duration_s, atol=_ATOL)]


def pick_duration(df: pd.DataFrame, duration_s: float | None = None) -> float:
    """``duration_s`` if given, else 30 s when present, else the largest T of ``df``."""
    if duration_s is not None:
        return float(duration_s)
    return NOMINAL_T if len(at_duration(df, NOMINAL_T)) else float(df["duration_s"].max())


def crossover(x: Sequence[float], y: Sequence[float], level: float) -> float | None:
    """The first x at which the curve y(x) (sorted by x, linear between points) falls to ``level`` or below: where a
    constant ``level`` overtakes it.  ``x[0]`` if it is at or below already; None if it never is."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    order = np.argsort(x)
    x, y = x[order], y[order]
    if len(x) == 0:
        return None
    if y[0] <= level:
        return float(x[0])
    for i in range(1, len(x)):
        if y[i] <= level:
            return float(x[i - 1] + (y[i - 1] - level) / (y[i - 1] - y[i]) * (x[i] - x[i - 1]))
    return None


# ---------------------------------------------------------------------------------- outcome cubes (per-episode tables)
def common_episodes(*frames: pd.DataFrame) -> np.ndarray:
    """The episode indices present for every seed (and setting) of every frame: the ones that pair up."""
    common: set | None = None
    for f in frames:
        keys = [c for c in f.columns if c not in ("episode", "mean_rate", "sum_rate", "final_distance", "reached")]
        for _, g in f.groupby(keys, sort=False):
            common = set(g["episode"]) if common is None else common & set(g["episode"])
    return np.array(sorted(common or ()), dtype=int)


def outcome_cube(df: pd.DataFrame, by: Sequence[str], settings: Sequence[tuple], episodes: np.ndarray,
                 metric: str = "mean_rate") -> np.ndarray:
    """Outcomes (L, S, E) of one system: the ``settings`` of the columns ``by``, its seeds (sorted), ``episodes``."""
    seeds = np.sort(df["seed"].unique())
    s = df.set_index([*by, "seed", "episode"])[metric]
    full = pd.MultiIndex.from_tuples([(*k, sd, e) for k in settings for sd in seeds for e in episodes])
    v = s.reindex(full).to_numpy(float).reshape(len(settings), seeds.size, episodes.size)
    if np.isnan(v).any():
        raise RisjamError(f"incomplete beyond table: a seed lacks some of the settings {list(settings)} or episodes")
    return v


def episode_term(system: str, values: np.ndarray, counts: np.ndarray, learned: bool) -> Term:
    """A :class:`Term` from per-seed, per-episode values (S, E): point (S,), episode replicates (n_boot, S)."""
    return Term(system, 1.0, values.mean(axis=1), counts @ values.T / values.shape[1], learned)


def difference(a: Term, b: Term | None, key: str) -> tuple[float, float, float]:
    """A - B (or A alone) with its two-stage CI: ``contrast_stats``."""
    st = contrast_stats([a], [b] if b is not None else [], +1, key)
    return st["diff"], st["ci_lo"], st["ci_hi"]


# ------------------------------------------------------------------------------------------------ the verdict rule
#: power the ``seeds_needed`` column asks for (two-sided test at 1 - CI_LEVEL)
POWER_TARGET = 0.8
#: exact permutation distributions are enumerated up to this many relabellings, sampled (fixed seed) beyond
MAX_PERMUTATIONS = 200_000


def _signed(side_a: Sequence[Term], side_b: Sequence[Term]) -> list[Term]:
    return [*side_a, *[Term(t.system, -t.weight, t.point, t.replicates, t.learned) for t in side_b]]


def welch_contrast(terms: Sequence[Term], level: float = CI_LEVEL) -> dict[str, float]:
    """Welch's t on per-seed means for the linear contrast C = sum_k w_k mean_seeds(score_k) of ``terms``.

    Learned terms are independent samples of their seeds: Var(C) = sum_k w_k^2 s_k^2 / n_k, with the
    Welch-Satterthwaite degrees of freedom df = Var(C)^2 / sum_k (w_k^2 s_k^2 / n_k)^2 / (n_k - 1).  A non-learned
    term (a reference flight, a planner) has no training randomness and enters as a constant, so a learned system
    against one is a one-sample t, as is a slope against 0.  A learned term with one seed has an unknown spread: the
    CI is (-inf, inf).  With no learned term there is no seed stage: NaN (the caller falls back on the episode
    bootstrap).  Returns ``t_lo``, ``t_hi``, ``p_value`` (two-sided), ``df``, ``se``.
    """
    nan = float("nan")
    learned = [t for t in terms if t.learned]
    if not learned:
        return {"t_lo": nan, "t_hi": nan, "p_value": nan, "df": nan, "se": nan}
    if any(t.point.size < 2 for t in learned):
        return {"t_lo": -np.inf, "t_hi": np.inf, "p_value": nan, "df": nan, "se": np.inf}
    from scipy import stats as sps

    diff = float(sum(t.weight * np.mean(t.point) for t in terms))
    a = np.array([t.weight ** 2 * np.var(t.point, ddof=1) / t.point.size for t in learned])
    n = np.array([t.point.size for t in learned], float)
    var = float(a.sum())
    if var <= 0.0:  # every seed scored the same: no spread to test against
        return {"t_lo": diff, "t_hi": diff, "p_value": 0.0 if diff != 0 else 1.0, "df": np.inf, "se": 0.0}
    df = var ** 2 / float(np.sum(a ** 2 / (n - 1)))
    se = math.sqrt(var)
    q = float(sps.t.ppf(1.0 - tail_probability(level), df))
    p = float(2.0 * sps.t.sf(abs(diff) / se, df))
    return {"t_lo": diff - q * se, "t_hi": diff + q * se, "p_value": p, "df": df, "se": se}


def permutation_p(terms: Sequence[Term]) -> float:
    """Exact two-sided permutation p of the contrast over seeds, as a dominance check beside Welch's t.

    * One learned term (a slope, or a system against non-learned constants): the sign-flip test of the per-seed
      contrasts d_i = w x_i + c (2^n flips; with 5 seeds the smallest possible p is 2/32 = 0.0625).
    * Two learned terms of opposite weights and no constant (A - B): the two-sample test of the mean difference over
      all C(n_a + n_b, n_a) splits of the pooled seeds (5 vs 5: smallest p 2/252 = 0.008).
    * Anything else (a contrast of four systems): NaN, no exchangeability holds under its null.
    Beyond :data:`MAX_PERMUTATIONS` relabellings, that many are sampled with a fixed seed.
    """
    from itertools import combinations

    learned = [t for t in terms if t.learned]
    const = float(sum(t.weight * np.mean(t.point) for t in terms if not t.learned))
    rng = np.random.default_rng(BOOT_SEED)
    if len(learned) == 1 and learned[0].point.size >= 2:
        d = learned[0].weight * np.asarray(learned[0].point, float) + const
        n = d.size
        if 2 ** n <= MAX_PERMUTATIONS:
            signs = 1.0 - 2.0 * ((np.arange(2 ** n)[:, None] >> np.arange(n)) & 1)
        else:
            signs = rng.choice([-1.0, 1.0], size=(MAX_PERMUTATIONS, n))
        stat = np.abs(signs @ d) / n
        obs = abs(d.mean())
    elif (len(learned) == 2 and not any(not t.learned for t in terms) and learned[0].weight == -learned[1].weight
          and min(t.point.size for t in learned) >= 1 and sum(t.point.size for t in learned) >= 3):
        x, y = (learned[0].weight * np.asarray(t.point, float) for t in learned)  # w x_A and w y_B: C = mean - mean
        pooled, na = np.concatenate([x, y]), x.size
        total = pooled.size
        if math.comb(total, na) <= MAX_PERMUTATIONS:
            idx = np.array(list(combinations(range(total), na)))
            mask = np.zeros((idx.shape[0], total), bool)
            mask[np.arange(idx.shape[0])[:, None], idx] = True
        else:
            mask = np.argsort(rng.random((MAX_PERMUTATIONS, total)), axis=1) < na
        sum_a = mask @ pooled
        stat = np.abs(sum_a / na - (pooled.sum() - sum_a) / (total - na))
        obs = abs(x.mean() - y.mean())
    else:
        return float("nan")
    return float(np.mean(stat >= obs - 1e-12 * max(1.0, obs)))


def seeds_needed(terms: Sequence[Term], effect: float, power: float = POWER_TARGET, level: float = CI_LEVEL,
                 max_seeds: int = 10_000) -> float:
    """Seeds per learned system for which Welch's two-sided test at 1 - ``level`` has ``power`` at ``effect``.

    Every learned term gets n seeds with its observed seed SD s_k: Var(C) = sum_k w_k^2 s_k^2 / n, df by
    Welch-Satterthwaite; power = P(|T| > t_crit) under the noncentral t with noncentrality |effect| / sqrt(Var(C)).
    NaN without a learned term of two or more seeds or with a zero effect; inf beyond ``max_seeds``.
    """
    learned = [t for t in terms if t.learned]
    if not learned or any(t.point.size < 2 for t in learned) or effect == 0 or not np.isfinite(effect):
        return float("nan")
    from scipy import stats as sps

    b = np.array([t.weight ** 2 * np.var(t.point, ddof=1) for t in learned])
    if b.sum() <= 0:
        return 2.0
    def enough(n: int) -> bool:
        df = (n - 1) * b.sum() ** 2 / np.sum(b ** 2)
        ncp = abs(effect) / math.sqrt(b.sum() / n)
        crit = sps.t.ppf(1.0 - tail_probability(level), df)
        pw = sps.nct.sf(crit, df, ncp) + sps.nct.cdf(-crit, df, ncp)
        if not np.isfinite(pw):  # scipy's nct fails at large df and ncp, where it is the normal's to < 1e-3
            pw = sps.norm.sf(crit - ncp) + sps.norm.cdf(-crit - ncp)
        return bool(pw >= power)

    # power grows with n (the noncentrality as sqrt(n), df linearly, the critical value falls): the smallest n with
    # enough power by doubling, then bisection, instead of evaluating every n up to max_seeds
    if not enough(max_seeds):
        return float("inf")
    fail, ok = 1, 2
    while not enough(ok):
        fail, ok = ok, min(2 * ok, max_seeds)
    while ok - fail > 1:
        mid = (fail + ok) // 2
        fail, ok = (fail, mid) if enough(mid) else (mid, ok)
    return float(ok)


def decide(side_a: Sequence[Term], side_b: Sequence[Term], direction: int, key: str,
           words: tuple[str, str, str] = ("Reproduced", "Contradicted", "Inconclusive"),
           n_boot: int | None = None) -> dict[str, float | str]:
    """The verdict of one contrast by the calibrated rule, with everything a reader needs to trace it.

    The rule: Welch's 95 % CI on per-seed means (:func:`welch_contrast`) decides (:func:`verdict`); when no side is
    learned (scripted policies, planners) the episode bootstrap's CI decides, since only episodes vary.  Beside it:
    the exact permutation p over seeds (:func:`permutation_p`), the two-stage bootstrap CI as a description
    (``boot_lo``, ``boot_hi``), the verdict the bootstrap rule gave (``verdict_bootstrap``), and the seeds per system
    needed for 80 % power at the observed effect (:func:`seeds_needed`).  Measured error rates: ``stats.calibration``.
    """
    st = contrast_stats(side_a, side_b, direction, key, n_boot)
    terms = _signed(side_a, side_b)
    w = welch_contrast(terms)
    boot_lo, boot_hi = st.pop("ci_lo"), st.pop("ci_hi")
    lo, hi = (w["t_lo"], w["t_hi"]) if not math.isnan(w["t_lo"]) else (boot_lo, boot_hi)
    return {**st, "ci_lo": lo, "ci_hi": hi, "p_value": w["p_value"], "df": w["df"], "p_perm": permutation_p(terms),
            "boot_lo": boot_lo, "boot_hi": boot_hi, "seeds_needed": seeds_needed(terms, st["diff"]),
            "verdict": verdict(lo, hi, direction, words), "verdict_bootstrap": verdict(boot_lo, boot_hi, direction, words)}
