"""The claims of Sec. V with verdicts a reviewer can check, computed from the tidy CSVs alone.

``python -m risjam.experiments.claims [--results DIR] [--out DIR]`` reads ``DIR/{train,test_episodes,landmarks}.csv``
and writes ``claims.csv``, ``goal_reach.csv``, ``optimality_gap.csv``, ``convergence.csv``, the ``findings_*.csv`` of
the beyond-the-paper experiments that were run (:mod:`risjam.experiments.findings`; schemas in :mod:`risjam.schema`)
and ``claims.md`` (the tables for ``results/REPORT.md``) to ``--out`` (default: the results directory); nothing is
typed by hand.

**The unit of evidence is the training seed.** A learned system's score on a claim is a per-seed number (its policy's
mean test metric over the test episodes at the nominal jammer, the slope of that over T, or a statistic of its training
curve), and every comparison is between systems' per-seed scores:

* **difference** A - B of the means over seeds (a claim may also be a contrast of four systems, e.g. the TD3-DDPG gap at
  N = 40 minus that at N = 20), with a **95 % percentile-bootstrap CI**, two-stage like Figs 7-11: resample each
  learned system's seeds with replacement, then the test episodes of every drawn seed.  Episodes are resampled with
  the same indices for every system and seed (test episode e has the same fading for all of them: common random
  numbers, so the episode stage is paired).  Non-learned systems (reference flights, planners) have no training
  randomness: only their episodes are resampled.  **A learned system with one seed has an unbounded CI** (its
  seed-to-seed spread is unknown, and it is larger than the episode noise, see REPORT "Seed spread"): the CI is
  written as (-inf, inf).
* **probability of improvement** P(A better than B): the chance that a seed of A beats a seed of B in the paper's
  direction, counted over all pairs of seeds (ties count 1/2; for contrasts, over all combinations of one seed per
  system) -- the Mann-Whitney statistic of rliable's ``probability_of_improvement``, on point scores.
* **coverage with few seeds**: the percentile bootstrap over seeds is anti-conservative when there are few of them;
  on normal data with a true difference its nominal 95 % CI covered the truth in 78 % of trials with 3 seeds per
  system, 88 % with 5 and 93 % with 10 (400 trials each).  Verdicts from 3 seeds are therefore provisional; the
  P(A better) column and the per-seed values show how clear-cut they are.
* **interquartile mean** (:func:`iqm`, = ``scipy.stats.trim_mean(x, 0.25)`` over a system's seed scores, as rliable): the same
  contrast with IQMs instead of means; it differs from the mean only with four or more seeds.

**Verdict rule** (:data:`VERDICT_RULE`, written into ``claims.md``): **Reproduced** only when the CI of the
difference excludes 0 in the paper's direction; **Contradicted** when it excludes 0 the other way; **Inconclusive**
otherwise.  Comparisons with the co-phased straight reference use the same rule with "the learned system is better"
as the direction (verdicts *Better* / *Worse* / *Inconclusive*).

**Why not rliable.** ``rliable`` 1.2.0 installs, but ``from rliable import library`` fails: it needs ``arch`` >= 5.3.1,
< 8, and arch 7.0-7.2 call ``pandas.util._decorators.deprecate_kwarg`` with the signature pandas 3 removed, while
arch <= 6.3 are compiled against the numpy 1 ABI and fail to import under numpy 2 ("numpy.dtype size changed");
only arch 8.0 imports, which rliable's pin excludes.  Pinning arch therefore does not fix it without downgrading
numpy and pandas for the whole project.  ``scipy.stats.bootstrap`` resamples independent samples but has no
two-stage (seeds, then paired episodes) scheme, so the bootstrap is written here in numpy (vectorised: episode
resampling is a counts matrix times the episode values); a test checks it against scipy's percentile bootstrap in
the one-stage case, and its coverage on a synthetic problem with a known difference.
"""

from __future__ import annotations

import argparse
import sys
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
import pandas as pd

from risjam.experiments.markdown import markdown_table, table
from risjam.schema import TEST_EPISODES, TRAIN, read_table

PAPER_MAX_EPISODE = {"td3 N=20": 654, "td3 N=40": 477, "ddpg N=20": 1607, "ddpg N=40": 2995,
                     "baseline1 N=0": 280, "baseline2 N=20": 1752}
BOOT_SEED = 20240607
N_BOOT = 2000
CI_LEVEL = 0.95
T_NOMINAL = 30.0
VERDICT_RULE = ("Verdict rule: **Reproduced** only when the 95 % bootstrap CI of the difference (over training "
                "seeds, then test episodes) excludes 0 in the paper's direction; **Contradicted** when it excludes 0 "
                "the other way; **Inconclusive** otherwise -- in particular whenever a learned system has a single "
                "training seed, whose CI over seeds is unbounded.")


def _label(algo: str, n: int) -> str:
    return f"{algo} N={n}"


def _spearman(x: np.ndarray, y: np.ndarray) -> float:
    rx, ry = pd.Series(x).rank().to_numpy(), pd.Series(y).rank().to_numpy()
    if np.std(rx) == 0 or np.std(ry) == 0:
        return float("nan")
    return float(np.corrcoef(rx, ry)[0, 1])


def _is_learned(algo: str) -> bool:
    from risjam.baselines.systems import NON_LEARNED

    return algo not in NON_LEARNED


# =====================================================================================================================
# Statistics
# =====================================================================================================================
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
    terms = [*side_a, *[Term(t.system, -t.weight, t.point, t.replicates, t.learned) for t in side_b]]
    n_boot = n_boot or min(t.replicates.shape[0] for t in terms)
    rng = np.random.default_rng([BOOT_SEED, zlib.crc32(key.encode())])
    boot = bootstrap_side(terms, n_boot, rng)
    lo, hi = (-np.inf, np.inf) if boot is None else percentile_ci(boot)
    value = lambda side, f: float(sum(t.weight * f(t.point) for t in side))  # noqa: E731
    mean_a, mean_b = value(side_a, np.mean), value(side_b, np.mean)
    iqm_a, iqm_b = value(side_a, iqm), value(side_b, iqm)
    return {"mean_a": mean_a, "mean_b": mean_b, "diff": mean_a - mean_b, "ci_lo": lo, "ci_hi": hi,
            "iqm_a": iqm_a, "iqm_b": iqm_b, "iqm_diff": iqm_a - iqm_b,
            "p_improve": _p_contrast(terms, direction)}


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


def _p_contrast(terms: Sequence[Term], direction: int, max_combos: int = 200_000) -> float:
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


# =====================================================================================================================
# Per-seed scores from the tables
# =====================================================================================================================
METRICS = ("mean_rate", "final_distance", "reached")


@dataclass
class SystemScores:
    """Test metrics of one system at the nominal jammer: per seed and T, point means and episode replicates."""

    algo: str
    n_elements: int
    learned: bool
    seeds: np.ndarray  # (S,)
    durations: np.ndarray  # (D,)
    point: dict[str, np.ndarray]  # metric -> (S, D)
    replicates: dict[str, np.ndarray]  # metric -> (n_boot, S, D)
    episodes: np.ndarray  # (S, D) test episodes behind each mean

    @property
    def system(self) -> str:
        return _label(self.algo, self.n_elements)


def _episode_counts(duration: float, n_episodes: int, n_boot: int) -> np.ndarray:
    """Resampling counts (n_boot, E) of the test episodes at T; shared by every system and seed (paired bootstrap)."""
    rng = np.random.default_rng([BOOT_SEED, int(round(duration * 1e6)), n_episodes])
    idx = rng.integers(0, n_episodes, size=(n_boot, n_episodes))
    counts = np.zeros((n_boot, n_episodes))
    np.add.at(counts, (np.arange(n_boot)[:, None], idx), 1.0)
    return counts


def system_scores(nominal: pd.DataFrame, n_boot: int = N_BOOT) -> dict[str, SystemScores]:
    """:class:`SystemScores` of every system in ``nominal`` (test episodes at the nominal jammer)."""
    out: dict[str, SystemScores] = {}
    counts_cache: dict[tuple[float, int], np.ndarray] = {}
    for (algo, n), g in nominal.groupby(["algo", "n_elements"], sort=False):
        seeds = np.sort(g.seed.unique())
        durations = np.sort(g.duration_s.unique())
        point = {m: np.full((seeds.size, durations.size), np.nan) for m in METRICS}
        reps = {m: np.full((n_boot, seeds.size, durations.size), np.nan) for m in METRICS}
        n_eps = np.zeros((seeds.size, durations.size), dtype=int)
        for (seed, dur), cell in g.groupby(["seed", "duration_s"]):
            i, j = int(np.searchsorted(seeds, seed)), int(np.searchsorted(durations, dur))
            cell = cell.sort_values("episode")
            e = len(cell)
            key = (float(dur), e)
            if key not in counts_cache:
                counts_cache[key] = _episode_counts(float(dur), e, n_boot)
            x = cell[list(METRICS)].to_numpy(float)  # (E, 3)
            means = counts_cache[key] @ x / e  # (n_boot, 3)
            for k, m in enumerate(METRICS):
                point[m][i, j] = x[:, k].mean()
                reps[m][:, i, j] = means[:, k]
            n_eps[i, j] = e
        out[_label(algo, n)] = SystemScores(str(algo), int(n), _is_learned(str(algo)), seeds, durations, point, reps,
                                            n_eps)
    return out


def _columns(sc: SystemScores, durations: Sequence[float]) -> np.ndarray:
    idx = [int(np.nonzero(np.isclose(sc.durations, d))[0][0]) for d in durations]
    return np.asarray(idx)


def _slope(y: np.ndarray, t: np.ndarray) -> np.ndarray:
    """OLS slope of y (..., D) on t (D,)."""
    tc = t - t.mean()
    return np.sum((y - y.mean(axis=-1, keepdims=True)) * tc, axis=-1) / np.sum(tc * tc)


def test_term(sc: SystemScores, metric: str, how: str | float, durations: Sequence[float], weight: float = 1.0) -> Term:
    """A system's per-seed score: the metric at one T (``how`` a duration), its mean over ``durations`` (``"mean"``)
    or its OLS slope over them (``"slope"``, per second)."""
    if how == "mean" or how == "slope":
        cols = _columns(sc, durations)
        p, r = sc.point[metric][:, cols], sc.replicates[metric][:, :, cols]
        if how == "mean":
            p, r = p.mean(axis=-1), r.mean(axis=-1)
        else:
            t = np.asarray(durations, float)
            p, r = _slope(p, t), _slope(r, t)
    else:
        col = _columns(sc, [float(how)])[0]
        p, r = sc.point[metric][:, col], sc.replicates[metric][:, :, col]
    return Term(sc.system, weight, p, r, sc.learned)


def convergence_table(train: pd.DataFrame) -> pd.DataFrame:
    """One row per (system, seed): the statistics of ``risjam.figures.data.convergence_stats``."""
    from risjam.figures.data import convergence_stats

    rows = []
    for (algo, n, seed), g in train.groupby(["algo", "n_elements", "seed"], sort=False):
        g = g.sort_values("episode")
        rows.append({"algo": algo, "n_elements": n, "seed": seed,
                     **convergence_stats(g.episode.to_numpy(), g.episode_reward.to_numpy())})
    cols = ["algo", "n_elements", "seed", "episodes", "window", "max_reward_episode", "max_reward", "conv95_episode",
            "initial_level", "final_level"]
    return pd.DataFrame(rows, columns=cols)


def train_term(conv: pd.DataFrame, system: str, stat: str, weight: float = 1.0) -> Term:
    """A system's per-seed training statistic (no episode stage: the training curve is the seed's one draw)."""
    g = conv[[_label(a, n) == system for a, n in zip(conv.algo, conv.n_elements)]]
    p = g[stat].to_numpy(float)
    return Term(system, weight, p, np.broadcast_to(p, (N_BOOT, p.size)), True)


# =====================================================================================================================
# The claims
# =====================================================================================================================
@dataclass(frozen=True)
class Claim:
    """A pairwise claim: side A vs side B (each a list of (system, weight)), the paper's direction of A - B."""

    claim_id: str
    figure: str
    statement: str
    metric: str  # mean_rate | final_distance | reached | final_level | conv95_episode
    how: str  # a duration "30", "mean" (over the common T grid), "slope" (over T) or "training"
    side_a: tuple[tuple[str, float], ...]
    side_b: tuple[tuple[str, float], ...]
    direction: int  # +1: the paper says A > B; -1: A < B
    group: str = "paper"


SYSTEM_NAMES = {"td3-20": "td3 N=20", "td3-40": "td3 N=40", "ddpg-20": "ddpg N=20", "ddpg-40": "ddpg N=40",
     "baseline1": "baseline1 N=0", "baseline2": "baseline2 N=20", "cophase": "straight-cophase N=20"}
_RIS = ("td3-20", "td3-40", "ddpg-20", "ddpg-40", "baseline2")
_TRAINED = ("td3-20", "td3-40", "baseline2", "ddpg-20", "ddpg-40", "baseline1")


def paper_claims() -> list[Claim]:
    """Every pairwise claim of Sec. V (and the abstract's "suits better for larger RISs"), as contrasts."""
    out: list[Claim] = []
    one = lambda k: ((SYSTEM_NAMES[k], 1.0),)  # noqa: E731
    for how in ("30", "mean"):
        for k in _RIS:
            out.append(Claim(f"ris-rate-{k}-{how}", "Fig 7", "the use of an RIS improves the received data rate",
                             "mean_rate", how, one(k), one("baseline1"), +1))
        for n in ("20", "40"):
            out.append(Claim(f"td3-ddpg-rate-N{n}-{how}", "Fig 7",
                             "TD3 achieves a substantially higher data rate than DDPG", "mean_rate", how,
                             one(f"td3-{n}"), one(f"ddpg-{n}"), +1))
        out.append(Claim(f"td3-ddpg-gap-N40-N20-{how}", "Fig 7 / abstract",
                         "TD3 beats DDPG particularly for larger numbers of RIS elements (suits larger RISs)",
                         "mean_rate", how, ((SYSTEM_NAMES["td3-40"], 1.0), (SYSTEM_NAMES["ddpg-40"], -1.0)),
                         ((SYSTEM_NAMES["td3-20"], 1.0), (SYSTEM_NAMES["ddpg-20"], -1.0)), +1))
        for k in ("td3-20", "ddpg-20"):
            out.append(Claim(f"baseline2-rate-{k}-{how}", "Fig 7", "TD3 and DDPG give (slightly) lower data rates than "
                             "Baseline 2", "mean_rate", how, one("baseline2"), one(k), +1))
    for how in ("30", "40"):
        for k in ("td3-20", "td3-40"):
            out.append(Claim(f"ris-distance-{k}-{how}", "Figs 8-9", "without the RIS the UAV cannot reach q_F; TD3 "
                             "gets closer (significantly better than without RIS)", "final_distance", how, one(k),
                             one("baseline1"), -1))
        out.append(Claim(f"n40-distance-td3-{how}", "Fig 9", "as N increases, TD3 gets closer to the destination",
                         "final_distance", how, one("td3-40"), one("td3-20"), -1))
        out.append(Claim(f"n40-reached-td3-{how}", "Fig 9", "as N increases, TD3 reaches the destination more "
                         "frequently", "reached", how, one("td3-40"), one("td3-20"), +1))
    for k in _TRAINED:
        out.append(Claim(f"trend-rate-{k}", "Fig 7", "the data rate increases with the mission duration under all "
                         "algorithms", "mean_rate", "slope", one(k), (), +1))
        out.append(Claim(f"trend-distance-{k}", "Fig 8", "as the mission duration increases, the distance decreases "
                         "for all algorithms", "final_distance", "slope", one(k), (), -1))
    for n in ("20", "40"):
        out.append(Claim(f"trend-ddpg-approaches-td3-N{n}", "Fig 7", "as T increases, DDPG increasingly approaches "
                         "TD3 in the data rate", "mean_rate", "slope", one(f"ddpg-{n}"), one(f"td3-{n}"), +1))
        out.append(Claim(f"convergence-td3-ddpg-N{n}", "Fig 4", "TD3 converges faster than DDPG (episode reaching "
                         "95 % of the rise)", "conv95_episode", "training", one(f"td3-{n}"), one(f"ddpg-{n}"), -1))
    for k in ("baseline1", "baseline2"):
        out.append(Claim(f"training-td3-{k}", "Fig 4", "the proposed TD3 outperforms the baselines (final training "
                         "reward)", "final_level", "training", one("td3-20"), one(k), +1))
    return out


def reference_claims(systems: Sequence[str], duration: float = T_NOMINAL) -> list[Claim]:
    """Each learned system vs the co-phased straight reference at T: rate, finishing distance, goal reached."""
    out = []
    how = f"{duration:g}"
    for system in systems:
        for metric, direction in (("mean_rate", +1), ("final_distance", -1), ("reached", +1)):
            out.append(Claim(f"vs-cophase-{system.replace(' ', '').replace('=', '')}-{metric}-{how}", "reference",
                             "a learned system beats flying straight with a co-phased RIS", metric, how,
                             ((system, 1.0),), ((SYSTEM_NAMES["cophase"], 1.0),), direction, group="reference"))
    return out


CLAIM_COLUMNS = ["claim_id", "group", "figure", "statement", "metric", "duration", "system_a", "system_b",
                 "paper_direction", "seeds_a", "seeds_b", "mean_a", "mean_b", "diff", "ci_lo", "ci_hi", "iqm_a",
                 "iqm_b", "iqm_diff", "p_improve", "verdict"]


def _side_name(side: Sequence[tuple[str, float]]) -> str:
    if not side:
        return "0"
    parts = []
    for i, (system, w) in enumerate(side):
        sign = "" if i == 0 and w > 0 else (" + " if w > 0 else (" - " if i else "-"))
        parts.append(f"{sign}{system}")
    return "".join(parts)


def evaluate_claims(claims: Sequence[Claim], scores: dict[str, SystemScores], conv: pd.DataFrame
                    ) -> tuple[pd.DataFrame, list[tuple[Claim, str]]]:
    """The claims table (one row per claim whose systems have data) and the skipped claims with the reason."""
    rows, skipped = [], []
    trained = {_label(a, n) for a, n in zip(conv.algo, conv.n_elements)}
    for c in claims:
        systems = [s for s, _ in (*c.side_a, *c.side_b)]
        if c.how == "training":
            missing = [s for s in systems if s not in trained]
        else:
            missing = [s for s in systems if s not in scores]
        if missing:
            skipped.append((c, f"no data for {', '.join(missing)}"))
            continue
        if c.how == "training":
            make = lambda s, w: train_term(conv, s, c.metric, w)  # noqa: E731
            duration = "training"
        else:
            grids = [set(np.round(scores[s].durations, 9)) for s in systems]
            common = sorted(set.intersection(*grids))
            if c.how in ("mean", "slope"):
                if len(common) < 2:
                    skipped.append((c, "fewer than two common durations"))
                    continue
                duration = f"{'mean' if c.how == 'mean' else 'slope'} over T={common[0]:g}-{common[-1]:g} s"
            else:
                if float(c.how) not in common:
                    skipped.append((c, f"T = {c.how} s not tested for every system"))
                    continue
                duration = f"T={c.how} s"
            how = c.how if c.how in ("mean", "slope") else float(c.how)
            make = lambda s, w: test_term(scores[s], c.metric, how, common, w)  # noqa: E731
        side_a = [make(s, w) for s, w in c.side_a]
        side_b = [make(s, w) for s, w in c.side_b]
        stats = contrast_stats(side_a, side_b, c.direction, c.claim_id)
        words = ("Reproduced", "Contradicted", "Inconclusive") if c.group == "paper" else (
            "Better", "Worse", "Inconclusive")
        rows.append({"claim_id": c.claim_id, "group": c.group, "figure": c.figure, "statement": c.statement,
                     "metric": c.metric, "duration": duration, "system_a": _side_name(c.side_a),
                     "system_b": _side_name(c.side_b), "paper_direction": ">" if c.direction > 0 else "<",
                     "seeds_a": min(t.point.size for t in side_a),
                     "seeds_b": min((t.point.size for t in side_b), default=0), **stats,
                     "verdict": verdict(stats["ci_lo"], stats["ci_hi"], c.direction, words)})
    return pd.DataFrame(rows, columns=CLAIM_COLUMNS), skipped


GOAL_REACH_COLUMNS = ["system", "algo", "n_elements", "duration_s", "seeds", "episodes", "reached", "ci_lo", "ci_hi",
                      "seed_min", "seed_max"]


def goal_reach(scores: dict[str, SystemScores], duration: float = T_NOMINAL) -> pd.DataFrame:
    """Which systems respect (1b): per system, the fraction of test episodes at T ending within the goal radius
    (mean over seeds of the per-seed fractions), its two-stage CI over seeds (unbounded for a single learned seed),
    and the smallest and largest per-seed fraction."""
    rows = []
    for name, sc in scores.items():
        hit = np.isclose(sc.durations, duration)
        if not hit.any():
            continue
        term = test_term(sc, "reached", float(duration), [float(duration)])
        stats = contrast_stats([term], [], +1, f"reach-{name}")
        rows.append({"system": name, "algo": sc.algo, "n_elements": sc.n_elements, "duration_s": float(duration),
                     "seeds": int(term.point.size), "episodes": int(sc.episodes[:, np.nonzero(hit)[0][0]].min()),
                     "reached": stats["mean_a"], "ci_lo": max(0.0, stats["ci_lo"]), "ci_hi": min(1.0, stats["ci_hi"]),
                     "seed_min": float(term.point.min()), "seed_max": float(term.point.max())})
    return pd.DataFrame(rows, columns=GOAL_REACH_COLUMNS)


OPTIMALITY_GAP_COLUMNS = ["system", "algo", "n_elements", "duration_s", "seeds", "rate", "planner_rate", "fraction",
                          "ci_lo", "ci_hi", "seed_min", "seed_max", "reached"]
#: the planner every system is measured against (Baseline 3: planned with the model known, full CSI for its phases)
PLANNER_SYSTEM = "baseline3 N=20"


def optimality_gap(scores: dict[str, SystemScores], duration: float = T_NOMINAL,
                   planner: str = PLANNER_SYSTEM) -> pd.DataFrame:
    """Each system's mean rate at T as a fraction of the planner's: the ratio of the means (over seeds, then test
    episodes), its two-stage bootstrap CI (seeds, then the test episodes, paired with the planner's: the same
    fading draws) and the smallest / largest per-seed fraction; plus its goal-reached fraction (1b).  Empty when the
    planner was not tested at T."""
    if planner not in scores or not np.isclose(scores[planner].durations, duration).any():
        return pd.DataFrame(columns=OPTIMALITY_GAP_COLUMNS)
    p = test_term(scores[planner], "mean_rate", float(duration), [float(duration)])
    p_boot = p.replicates.mean(axis=1)  # the planner has no training randomness: only its episodes are resampled
    p_rate = float(p.point.mean())
    rows = []
    for name, sc in scores.items():
        if name == planner or not np.isclose(sc.durations, duration).any():
            continue
        t = test_term(sc, "mean_rate", float(duration), [float(duration)])
        n_boot = min(t.replicates.shape[0], p_boot.size)
        boot = bootstrap_side([t], n_boot, np.random.default_rng([BOOT_SEED, zlib.crc32(f"gap-{name}".encode())]))
        lo, hi = (-np.inf, np.inf) if boot is None else percentile_ci(boot / p_boot[:n_boot])
        reached = test_term(sc, "reached", float(duration), [float(duration)]).point.mean()
        rows.append({"system": name, "algo": sc.algo, "n_elements": sc.n_elements, "duration_s": float(duration),
                     "seeds": int(t.point.size), "rate": float(t.point.mean()), "planner_rate": p_rate,
                     "fraction": float(t.point.mean()) / p_rate, "ci_lo": lo, "ci_hi": hi,
                     "seed_min": float(t.point.min()) / p_rate, "seed_max": float(t.point.max()) / p_rate,
                     "reached": float(reached)})
    return pd.DataFrame(rows, columns=OPTIMALITY_GAP_COLUMNS)


def _read(results: Path) -> tuple[pd.DataFrame | None, pd.DataFrame, pd.DataFrame]:
    """train (None if absent: a results directory of references only), test episodes at the nominal jammer, all."""
    from risjam.experiments.gather import gathered_tables

    tabs = gathered_tables(results, ("train", "test_episodes"))  # from the runs of gathered.json, or the old files
    train = tabs.get("train")
    test = tabs.get("test_episodes")  # nominal: derived from landmarks / run config for old files
    if test is None:
        from risjam.errors import RisjamError

        raise RisjamError(f"missing test_episodes CSV: {results / 'test_episodes.csv'}")
    return train, test[test.nominal], test


def compute(results: str | Path, n_boot: int = N_BOOT) -> dict[str, object]:
    """Every verdict table of a results directory: ``claims``, ``goal_reach``, ``convergence`` (DataFrames) and
    ``skipped`` (claims without data, with the reason)."""
    train, nominal, _ = _read(Path(results))
    empty_train = pd.DataFrame({c: pd.Series(dtype=d) for c, d in TRAIN.columns.items()})
    conv = convergence_table(train if train is not None else empty_train)
    scores = system_scores(nominal, n_boot)
    learned = [name for name, s in scores.items() if s.learned]
    claims = paper_claims() + (reference_claims(learned) if SYSTEM_NAMES["cophase"] in scores else [])
    table, skipped = evaluate_claims(claims, scores, conv)
    return {"claims": table, "goal_reach": goal_reach(scores), "optimality_gap": optimality_gap(scores),
            "convergence": conv, "skipped": skipped}


# =====================================================================================================================
# Descriptive tables (REPORT appendix and the reproduce-all summary)
# =====================================================================================================================
def measure(results: str | Path) -> dict[str, pd.DataFrame]:
    """Tables of measured values: training maxima, test metrics vs T, robustness to the jammer position."""
    results = Path(results)
    train, nominal, test = _read(results)
    moved = test[~test.nominal]
    if train is None:
        train = pd.DataFrame({c: pd.Series(dtype=d) for c, d in TRAIN.columns.items()})

    rows = []
    for (algo, n), g in train.groupby(["algo", "n_elements"], sort=False):
        curve = g.groupby("episode").episode_reward.mean()
        running = curve.cumsum() / np.arange(1, len(curve) + 1)
        label = _label(algo, n)
        last = g[g.episode > g.episode.max() - 100]
        rows.append({"system": label, "episodes": int(curve.index.max()), "seeds": int(g.seed.nunique()),
                     "max_reward_episode": int(curve.idxmax()), "paper_max_reward_episode": PAPER_MAX_EPISODE.get(label),
                     "max_reward": float(curve.max()), "final_running_avg": float(running.iloc[-1]),
                     "last100_reward": float(last.episode_reward.mean()),
                     "last100_final_distance": float(last.final_distance.mean())})
    training = pd.DataFrame(rows, columns=["system", "episodes", "seeds", "max_reward_episode",
                                           "paper_max_reward_episode", "max_reward", "final_running_avg",
                                           "last100_reward", "last100_final_distance"])

    per_t = (nominal.groupby(["algo", "n_elements", "duration_s"])
             .agg(mean_rate=("mean_rate", "mean"), rate_std=("mean_rate", "std"),
                  final_distance=("final_distance", "mean"), distance_std=("final_distance", "std"),
                  median_distance=("final_distance", "median"), reached=("reached", "mean"), runs=("episode", "size"))
             .reset_index())
    per_t.insert(0, "system", [_label(a, n) for a, n in zip(per_t.algo, per_t.n_elements)])
    trend_rows = []
    for system, g in per_t.groupby("system", sort=False):
        trend_rows.append({"system": system,
                           "spearman_rate_vs_T": _spearman(g.duration_s.to_numpy(), g.mean_rate.to_numpy()),
                           "spearman_distance_vs_T": _spearman(g.duration_s.to_numpy(), g.final_distance.to_numpy())})
    trends = pd.DataFrame(trend_rows)

    robust = pd.DataFrame()
    if not moved.empty:
        t_ref = moved.duration_s.max() if 30.0 not in set(moved.duration_s) else 30.0
        both = test[test.duration_s == t_ref]
        robust = (both.groupby(["algo", "n_elements", "jammer_x", "jammer_y"])
                  .agg(mean_rate=("mean_rate", "mean"), final_distance=("final_distance", "mean"),
                       reached=("reached", "mean"), nominal=("nominal", "all")).reset_index())
        robust.insert(0, "system", [_label(a, n) for a, n in zip(robust.algo, robust.n_elements)])
        robust["nominal"] = robust.pop("nominal")  # last column, as before
        robust["duration_s"] = t_ref
    return {"training": training, "per_duration": per_t, "trends": trends, "robustness": robust,
            "seeds": seed_spread(train, nominal)}


def seed_spread(train: pd.DataFrame, nominal: pd.DataFrame, duration_s: float = 30.0) -> pd.DataFrame:
    """Spread over training seeds, for systems trained with more than one: one row per seed (its last-100-episode
    training reward and its policy's mean test rate / finishing distance at T = duration_s), then a "mean" and an
    "sd" row across the seeds (sample standard deviation). Empty if every system has a single seed."""
    rows = []
    test_t = nominal[np.isclose(nominal.duration_s, duration_s)]
    for (algo, n), g in train.groupby(["algo", "n_elements"], sort=False):
        if g.seed.nunique() < 2:
            continue
        per = []
        for seed, gs in g.groupby("seed"):
            last = gs[gs.episode > gs.episode.max() - 100]
            ts = test_t[(test_t.algo == algo) & (test_t.n_elements == n) & (test_t.seed == seed)]
            per.append({"system": _label(algo, n), "seed": str(seed), "last100_reward": float(last.episode_reward.mean()),
                        "mean_rate": float(ts.mean_rate.mean()), "final_distance": float(ts.final_distance.mean())})
        df = pd.DataFrame(per)
        num = ["last100_reward", "mean_rate", "final_distance"]
        rows += per + [{"system": _label(algo, n), "seed": "mean", **df[num].mean().to_dict()},
                       {"system": _label(algo, n), "seed": "sd", **df[num].std(ddof=1).to_dict()}]
    out = pd.DataFrame(rows, columns=["system", "seed", "last100_reward", "mean_rate", "final_distance"])
    out["duration_s"] = duration_s
    return out


#: the collapse rule of :func:`collapsed_seeds`: mean ``saturation`` over a seed's last 100 training episodes >= 0.5
COLLAPSE_WINDOW, COLLAPSE_SATURATION = 100, 0.5


def collapsed_seeds(train: pd.DataFrame, window: int = COLLAPSE_WINDOW,
                    threshold: float = COLLAPSE_SATURATION) -> pd.DataFrame:
    """Name the training seeds whose actor collapsed onto a saturated (bang-bang) policy.

    Rule: a seed is *collapsed* when the mean of train.csv's ``saturation`` (the fraction of (slot, action component)
    with |mu(s)| >= 0.99) over its last ``window`` episodes is >= ``threshold``: then most of its actions sit at the
    bounds, where tanh' <= 0.02 and the actor barely learns (the committed runs' creeping seeds fly one identical
    flight at V_min).  One row per (system, seed): ``last_saturation`` (NaN when train.csv predates the column) and
    ``collapsed`` (False when undetermined)."""
    rows = []
    for (algo, n, seed), g in train.groupby(["algo", "n_elements", "seed"], sort=True):
        last = g[g.episode > g.episode.max() - window]
        sat = last["saturation"] if "saturation" in last else pd.Series(dtype=float)
        value = float(sat.mean()) if sat.notna().all() and len(sat) else float("nan")
        rows.append({"algo": algo, "n_elements": int(n), "seed": int(seed), "episodes": len(last),
                     "last_saturation": value, "collapsed": bool(value >= threshold)})
    return pd.DataFrame(rows, columns=["algo", "n_elements", "seed", "episodes", "last_saturation", "collapsed"])


# =====================================================================================================================
# Markdown
# =====================================================================================================================
def to_markdown(tables: dict[str, pd.DataFrame]) -> str:
    parts = []
    for name, df in tables.items():
        if df.empty:
            continue
        cols = [c for c in df.columns if c not in ("algo", "n_elements")]
        parts.append(f"### {name}\n\n" + markdown_table(df[cols]))
    return "\n\n".join(parts) + "\n"


def _num(v: float, digits: int = 3) -> str:
    if not np.isfinite(v):
        return "∞" if v > 0 else "−∞"
    return f"{v:.{digits}g}" if abs(v) >= 1000 else f"{v:.{digits}f}"


def _ci(lo: float, hi: float) -> str:
    if not (np.isfinite(lo) and np.isfinite(hi)):
        return "unbounded (1 seed)"
    return f"[{_num(lo)}, {_num(hi)}]"


def _iqm_note(r) -> str:
    same = abs(r.iqm_diff - r["diff"]) <= 1e-9 * max(1.0, abs(r["diff"]))
    return "= mean" if same else _num(r.iqm_diff)


def claims_markdown(out: dict[str, object]) -> str:
    """The verdict tables as Markdown (rule first), from :func:`compute`'s output."""
    claims: pd.DataFrame = out["claims"]  # type: ignore[assignment]
    parts = [VERDICT_RULE, "Scores are per training seed: the mean over the test episodes at the nominal jammer (or "
             "its OLS slope over T, per second; or a training-curve statistic); A − B is the difference of the means "
             "over seeds; P(A better) counts seed pairs in the paper's direction (ties ½); the IQM column shows the "
             "interquartile-mean difference where it differs from the mean's."]
    head = ["claim", "paper says", "A", "B", "metric", "seeds A/B", "A − B", "95 % CI", "P(A better)", "IQM A − B",
            "verdict"]
    for group, title in (("paper", "### Claims of Sec. V"), ("reference", "### Learned systems vs the co-phased "
                                                                         "straight reference")):
        sub = claims[claims.group == group]
        if sub.empty:
            continue
        rows = [[r.claim_id, f"{r.statement} ({r.figure})", r.system_a, r.system_b,
                 f"{r.metric}, {r.duration} (A {r.paper_direction} B)", f"{r.seeds_a}/{r.seeds_b}", _num(r["diff"]),
                 _ci(r.ci_lo, r.ci_hi), f"{r.p_improve:.2f}", _iqm_note(r), f"**{r.verdict}**"]
                for _, r in sub.iterrows()]
        if group == "reference":  # one statement for all: drop the column
            rows = [r[:1] + r[2:] for r in rows]
        counts = sub.verdict.value_counts().to_dict()
        cols = head if group == "paper" else head[:1] + head[2:]
        parts.append(f"{title}\n\n" + table(cols, rows) + "\n\nCounts: " +
                     ", ".join(f"{k} {v}" for k, v in sorted(counts.items())))
    skipped = out.get("skipped") or []
    if skipped:
        missing = sorted({s for _, why in skipped if why.startswith("no data for ")
                          for s in why.removeprefix("no data for ").split(", ")})
        other = [f"`{c.claim_id}` ({why})" for c, why in skipped if not why.startswith("no data for ")]
        parts.append(f"Not evaluated: {len(skipped)} claims"
                     + (f"; systems without data: {', '.join(missing)}" if missing else "")
                     + (f"; {'; '.join(other)}" if other else "") + ".")
    reach: pd.DataFrame = out["goal_reach"]  # type: ignore[assignment]
    if not reach.empty:
        rows = [[r.system, r.seeds, r.episodes, f"{r.reached:.3f}", _ci(r.ci_lo, r.ci_hi) if r.seeds > 1 or
                 not _is_learned(r.algo) else "unbounded (1 seed)", f"{r.seed_min:.3f}–{r.seed_max:.3f}"]
                for r in reach.itertuples(index=False)]
        t = reach.duration_s.iloc[0]
        parts.append(f"### Which systems respect (1b): test episodes ending within the goal radius at T = {t:g} s\n\n"
                     + table(["system", "seeds", "episodes/seed", "fraction reached", "95 % CI", "per-seed range"],
                              rows))
    gap: pd.DataFrame = out.get("optimality_gap", pd.DataFrame())  # type: ignore[assignment]
    if not gap.empty:
        rows = [[r.system, r.seeds, f"{r.rate:.3f}", f"{r.fraction:.3f}", _ci(r.ci_lo, r.ci_hi),
                 f"{r.seed_min:.3f}–{r.seed_max:.3f}", f"{r.reached:.3f}"] for r in gap.itertuples(index=False)]
        t, ref = gap.duration_s.iloc[0], gap.planner_rate.iloc[0]
        parts.append(f"### Optimality gap: rate at T = {t:g} s as a fraction of Baseline 3's ({PLANNER_SYSTEM}, "
                     f"{ref:.3f} bit/s/Hz)\n\nfraction: ratio of the means over seeds and test episodes; 95 % CI: "
                     "two-stage bootstrap (seeds, then the test episodes paired with the planner's); per-seed range: "
                     "each seed's rate over the planner's; reached: the fraction of test episodes ending within the "
                     "goal radius (1b).\n\n"
                     + table(["system", "seeds", "rate", "fraction of Baseline 3", "95 % CI", "per-seed range",
                              "reached (1b)"], rows))
    conv: pd.DataFrame = out["convergence"]  # type: ignore[assignment]
    if not conv.empty:
        rows = []
        for (algo, n), g in conv.groupby(["algo", "n_elements"], sort=False):
            label = _label(algo, n)
            mx, c95 = g.max_reward_episode, g.conv95_episode
            sd = lambda x: f" ± {x.std(ddof=1):.0f}" if len(x) > 1 else ""  # noqa: E731
            rows.append([label, len(g), int(g.episodes.iloc[0]), int(g.window.iloc[0]),
                         f"{mx.median():.0f} [{mx.min()}–{mx.max()}]", PAPER_MAX_EPISODE.get(label, "–"),
                         f"{c95.median():.0f} [{c95.min()}–{c95.max()}]; {c95.mean():.0f}{sd(c95)}",
                         f"{g.final_level.mean():.1f}{sd(g.final_level)}",
                         int((g.final_level <= g.initial_level).sum())])
        parts.append("### Convergence per seed (Fig 4)\n\nmax-reward episode: the paper's statistic (episode of the "
                     "largest per-episode reward), median [range] over seeds; 95 %-rise episode: first episode at which "
                     "the trailing mean over w episodes has covered 95 % of the rise from its first-w to its last-w "
                     "level, median [range]; mean ± sd over seeds (Fig 4's panels give the medians); "
                     "final level: mean reward of the last w episodes; "
                     "no rise: seeds whose last-w level is not above their first-w level (their 95 %-rise episode "
                     "is w by definition). A curve that peaks and collapses reaches 95 % of its (low) final level "
                     "early: read the 95 %-rise episode together with the final level.\n\n" +
                     table(["system", "seeds", "episodes", "w", "max-reward episode", "paper", "95 %-rise episode",
                             "final level", "no rise"], rows))
    return "\n\n".join(parts) + "\n"


def write(results: str | Path, out_dir: str | Path | None = None, n_boot: int = N_BOOT,
          report: str | Path | None = None) -> dict[str, Path]:
    """Compute every verdict of ``results`` and write claims.csv, goal_reach.csv, optimality_gap.csv, convergence.csv,
    the findings_*.csv of the beyond experiments that were run (``risjam.experiments.findings``) and claims.md; with
    ``report``, also rewrite that report's generated section (:func:`splice_report`) from the same tables."""
    from risjam.atomic import atomic_write_text
    from risjam.schema import CLAIMS, CONVERGENCE, GOAL_REACH, OPTIMALITY_GAP, write_table

    results = Path(results)
    out_dir = Path(out_dir) if out_dir is not None else results
    tables = compute(results, n_boot)
    paths = {
        "claims": write_table(tables["claims"], out_dir / "claims.csv", CLAIMS),
        "goal_reach": write_table(tables["goal_reach"], out_dir / "goal_reach.csv", GOAL_REACH),
        "optimality_gap": write_table(tables["optimality_gap"], out_dir / "optimality_gap.csv", OPTIMALITY_GAP),
        "convergence": write_table(tables["convergence"], out_dir / "convergence.csv", CONVERGENCE),
    }
    from risjam.experiments.findings import compute as compute_findings
    from risjam.schema import FINDINGS_TABLES

    findings = compute_findings(results, n_boot)
    for name, df in findings.items():  # only for the beyond experiments that were run
        if df is not None:
            paths[name] = write_table(df, out_dir / f"{name}.csv", FINDINGS_TABLES[name])
    md = out_dir / "claims.md"
    atomic_write_text(md, claims_markdown(tables))
    paths["markdown"] = md
    if report is not None:
        paths["report"] = splice_report(report, report_block(results, n_boot, tables, findings))
    return paths


#: the generated part of a report: everything between these two lines is :func:`report_block`'s output
REPORT_BEGIN = "<!-- generated from the CSVs by `python -m risjam.experiments.claims --report`: do not edit below -->"
REPORT_END = "<!-- end of the generated tables -->"


def report_block(results: str | Path, n_boot: int = N_BOOT, tables: dict[str, object] | None = None,
                 findings: dict[str, pd.DataFrame | None] | None = None) -> str:
    """The generated part of ``REPORT.md``: the verdict tables (:func:`claims_markdown`), the beyond-the-paper
    findings (``findings.tables_markdown``; a "not run" line per absent ``beyond_*.csv``) and the measured tables
    (:func:`to_markdown`), computed from the CSVs of ``results`` (``tables`` / ``findings``: :func:`compute`'s and
    ``findings.compute``'s output, if done already)."""
    from risjam.experiments import findings as fd

    verdicts = claims_markdown(tables if tables is not None else compute(results, n_boot))
    beyond = fd.tables_markdown(findings if findings is not None else fd.compute(results, n_boot))
    return (verdicts + "\n## Beyond the paper\n\n" + beyond
            + "\n## Measured tables\n\n" + to_markdown(measure(results)))


def splice_report(report: str | Path, block: str) -> Path:
    """Replace the text between :data:`REPORT_BEGIN` and :data:`REPORT_END` in ``report`` by ``block`` (atomic; the
    hand-written rest is kept).  A report without both markers, in that order, is a RisjamError and is not touched."""
    from risjam.atomic import atomic_write_text
    from risjam.errors import RisjamError

    report = Path(report)
    try:
        text = report.read_text(encoding="utf-8")
    except OSError as exc:
        raise RisjamError(f"cannot read report {report}: {exc.strerror or exc}") from None
    head, sep, rest = text.partition(REPORT_BEGIN + "\n")
    _, sep2, tail = rest.partition(REPORT_END)
    if not sep or not sep2:
        raise RisjamError(f"{report} has no generated section: it needs the line {REPORT_BEGIN!r} and, after it, "
                          f"{REPORT_END!r}")
    atomic_write_text(report, head + sep + "\n" + block.strip("\n") + "\n\n" + REPORT_END + tail)
    return report


def generated_section(report: str | Path) -> str:
    """The generated text of a report as :func:`splice_report` wrote it (for checking it against the CSVs)."""
    text = Path(report).read_text(encoding="utf-8")
    return text.partition(REPORT_BEGIN + "\n")[2].partition(REPORT_END)[0].strip("\n")


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m risjam.experiments.claims", description=__doc__.split("\n")[0])
    parser.add_argument("results_pos", nargs="?", default=None, help=argparse.SUPPRESS)
    parser.add_argument("--results", default=None, help="results directory with the tidy CSVs (default: results)")
    parser.add_argument("--out", default=None, help="where to write claims.csv, goal_reach.csv, optimality_gap.csv, "
                        "convergence.csv, findings_*.csv, claims.md (default: the results directory)")
    parser.add_argument("--tables", action="store_true", help="also print the descriptive tables (per T, trends...)")
    parser.add_argument("--report", default=None, help="also rewrite the generated section of this report (e.g. "
                        "results/REPORT.md) with the verdict and measured tables")
    args = parser.parse_args(argv)
    results = Path(args.results or args.results_pos or "results")
    from risjam.errors import RisjamError

    try:
        paths = write(results, args.out, report=args.report)
    except RisjamError as exc:
        print(f"risjam: error: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
    print(paths["markdown"].read_text())
    if args.tables:
        print(to_markdown(measure(results)))


if __name__ == "__main__":  # pragma: no cover
    main()
