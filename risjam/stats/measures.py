"""The measured tables, from the tidy test and training tables: per-seed test scores with their episode replicates
(:class:`SystemScores`, :func:`test_term`), the convergence table, which systems respect (1b) (:func:`goal_reach`),
the optimality gap to the planner, the descriptive tables of the REPORT (:func:`measure`), the spread over seeds,
and the collapse rules (:func:`collapsed_seeds` on the training table, :func:`frozen_flights` on the test flights).  Estimators: :mod:`risjam.stats.statistics`.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
import pandas as pd

from risjam.stats.statistics import (BOOT_SEED, COLLAPSE_COLUMN, COLLAPSE_SATURATION, COLLAPSE_WINDOW, FROZEN_ACCEL_MPS2,
                                     FROZEN_SHARE, IDENTICAL_M, N_BOOT, Term, at_duration,
                                     bootstrap_side, contrast_stats, convergence_stats, episode_counts, is_learned,
                                     ols_slope, percentile_ci, spearman, system_label)
from risjam.storage.schema import COLLAPSE, TRAIN

PAPER_MAX_EPISODE = {"td3 N=20": 654, "td3 N=40": 477, "ddpg N=20": 1607, "ddpg N=40": 2995,
                     "baseline1 N=0": 280, "baseline2 N=20": 1752}
T_NOMINAL = 30.0


METRICS = ("mean_rate", "final_distance", "reached")
SEED_KEY = ("algo", "n_elements", "seed")


def of_seeds(df: pd.DataFrame, keys) -> np.ndarray:
    """Whether each row's (algo, n_elements, seed) is among ``keys``: a frame with those columns, or (algo, n,
    seed) tuples.  Selects one tree's runs on another's seeds, or a system's first run apart from added seeds."""
    cols = list(SEED_KEY)
    if isinstance(keys, pd.DataFrame):
        keys = keys[cols].astype({"n_elements": int, "seed": int}).drop_duplicates().itertuples(index=False)
    want = {(str(a), int(n), int(s)) for a, n, s in keys}
    have = pd.MultiIndex.from_frame(df[cols].astype({"n_elements": int, "seed": int}))
    return np.asarray(have.isin(list(want)), dtype=bool)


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
        return system_label(self.algo, self.n_elements)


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
                counts_cache[key] = episode_counts(float(dur), e, n_boot)
            x = cell[list(METRICS)].to_numpy(float)  # (E, 3)
            means = counts_cache[key] @ x / e  # (n_boot, 3)
            for k, m in enumerate(METRICS):
                point[m][i, j] = x[:, k].mean()
                reps[m][:, i, j] = means[:, k]
            n_eps[i, j] = e
        out[system_label(algo, n)] = SystemScores(str(algo), int(n), is_learned(str(algo)), seeds, durations, point, reps,
                                            n_eps)
    return out


def duration_columns(sc: SystemScores, durations: Sequence[float]) -> np.ndarray:
    idx = [int(np.nonzero(np.isclose(sc.durations, d))[0][0]) for d in durations]
    return np.asarray(idx)


def test_term(sc: SystemScores, metric: str, how: str | float, durations: Sequence[float], weight: float = 1.0) -> Term:
    """A system's per-seed score: the metric at one T (``how`` a duration), its mean over ``durations`` (``"mean"``)
    or its OLS slope over them (``"slope"``, per second)."""
    if how == "mean" or how == "slope":
        cols = duration_columns(sc, durations)
        p, r = sc.point[metric][:, cols], sc.replicates[metric][:, :, cols]
        if how == "mean":
            p, r = p.mean(axis=-1), r.mean(axis=-1)
        else:
            t = np.asarray(durations, float)
            p, r = ols_slope(p, t), ols_slope(r, t)
    else:
        col = duration_columns(sc, [float(how)])[0]
        p, r = sc.point[metric][:, col], sc.replicates[metric][:, :, col]
    return Term(sc.system, weight, p, r, sc.learned)


def convergence_table(train: pd.DataFrame) -> pd.DataFrame:
    """One row per (system, seed): the statistics of :func:`~risjam.stats.statistics.convergence_stats`."""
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
    g = conv[[system_label(a, n) == system for a, n in zip(conv.algo, conv.n_elements)]]
    p = g[stat].to_numpy(float)
    return Term(system, weight, p, np.broadcast_to(p, (N_BOOT, p.size)), True)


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



def read_results(results: Path) -> tuple[pd.DataFrame | None, pd.DataFrame, pd.DataFrame]:
    """train (None if absent: a results directory of references only), test episodes at the nominal jammer, all."""
    from risjam.storage.gather import gathered_tables

    tabs = gathered_tables(results, ("train", "test_episodes"))  # from the runs of gathered.json, or the old files
    train = tabs.get("train")
    test = tabs.get("test_episodes")  # nominal: derived from landmarks / run config for old files
    if test is None:
        from risjam.errors import RisjamError

        raise RisjamError(f"missing test_episodes CSV: {results / 'test_episodes.csv'}")
    return train, test[test.nominal], test


def measure(results: str | Path) -> dict[str, pd.DataFrame]:
    """Tables of measured values: training maxima, test metrics vs T, robustness to the jammer position."""
    results = Path(results)
    train, nominal, test = read_results(results)
    moved = test[~test.nominal]
    if train is None:
        train = TRAIN.empty()

    rows = []
    for (algo, n), g in train.groupby(["algo", "n_elements"], sort=False):
        curve = g.groupby("episode").episode_reward.mean()
        running = curve.cumsum() / np.arange(1, len(curve) + 1)
        label = system_label(algo, n)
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
    per_t.insert(0, "system", [system_label(a, n) for a, n in zip(per_t.algo, per_t.n_elements)])
    trend_rows = []
    for system, g in per_t.groupby("system", sort=False):
        trend_rows.append({"system": system,
                           "spearman_rate_vs_T": spearman(g.duration_s.to_numpy(), g.mean_rate.to_numpy()),
                           "spearman_distance_vs_T": spearman(g.duration_s.to_numpy(), g.final_distance.to_numpy())})
    trends = pd.DataFrame(trend_rows)

    robust = pd.DataFrame()
    if not moved.empty:
        t_ref = moved.duration_s.max() if 30.0 not in set(moved.duration_s) else 30.0
        both = test[test.duration_s == t_ref]
        robust = (both.groupby(["algo", "n_elements", "jammer_x", "jammer_y"])
                  .agg(mean_rate=("mean_rate", "mean"), final_distance=("final_distance", "mean"),
                       reached=("reached", "mean"), nominal=("nominal", "all")).reset_index())
        robust.insert(0, "system", [system_label(a, n) for a, n in zip(robust.algo, robust.n_elements)])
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
            per.append({"system": system_label(algo, n), "seed": str(seed), "last100_reward": float(last.episode_reward.mean()),
                        "mean_rate": float(ts.mean_rate.mean()), "final_distance": float(ts.final_distance.mean())})
        df = pd.DataFrame(per)
        num = ["last100_reward", "mean_rate", "final_distance"]
        rows += per + [{"system": system_label(algo, n), "seed": "mean", **df[num].mean().to_dict()},
                       {"system": system_label(algo, n), "seed": "sd", **df[num].std(ddof=1).to_dict()}]
    out = pd.DataFrame(rows, columns=["system", "seed", "last100_reward", "mean_rate", "final_distance"])
    out["duration_s"] = duration_s
    return out


def collapsed_seeds(train: pd.DataFrame, window: int = COLLAPSE_WINDOW,
                    threshold: float = COLLAPSE_SATURATION) -> pd.DataFrame:
    """Name the training seeds whose actor collapsed onto a saturated (bang-bang) flight.

    Rule: a seed is *collapsed* when the mean of train.csv's ``accel_saturation`` (the fraction of (slot, acceleration
    component) with |mu(s)| >= 0.99) over its last ``window`` episodes is >= ``threshold``: then most of its
    accelerations sit at the bounds, where tanh' <= 0.02 and the actor barely learns (the committed runs' creeping
    seeds fly one identical flight at V_min).  The phases are left out: a phase at ±π is one phase, and every seed of
    the TD3 ablation saturates its phases (mean ``saturation`` 0.81-0.96), arriving or not.  One row per (system,
    seed): ``last_saturation`` (NaN when train.csv predates the column) and ``collapsed`` (False when undetermined)."""
    rows = []
    for (algo, n, seed), g in train.groupby(["algo", "n_elements", "seed"], sort=True):
        last = g[g.episode > g.episode.max() - window]
        sat = last[COLLAPSE_COLUMN] if COLLAPSE_COLUMN in last else pd.Series(dtype=float)
        value = float(sat.mean()) if sat.notna().all() and len(sat) else float("nan")
        rows.append({"algo": algo, "n_elements": int(n), "seed": int(seed), "episodes": len(last),
                     "last_saturation": value, "collapsed": bool(value >= threshold)})
    return pd.DataFrame(rows, columns=["algo", "n_elements", "seed", "episodes", "last_saturation", "collapsed"])


def frozen_flights(steps: pd.DataFrame, duration_s: float = T_NOMINAL) -> pd.DataFrame:
    """Name the learned seeds whose policy no longer steers: the test-time collapse rule (``collapse.csv``).

    A collapsed actor asks for saturated accelerations that (1e) V_min <= ||V|| or (1f) the pitch bound would break;
    the mobility model then scales the request to s = 0 (``sim.mobility``), so the UAV flies on at constant velocity
    and the policy's output has no effect on the flight.  Such flights are read off the trajectory alone: a slot is
    frozen when the applied acceleration, the second difference of the positions over delta^2, is below
    :data:`FROZEN_ACCEL_MPS2` on every axis; ``frozen_share`` is the fraction of frozen slots over the trajectory
    episodes at T (nominal jammer), and a seed is ``collapsed`` when it is >= :data:`FROZEN_SHARE`.  Seeds frozen
    into the same state fly the same flight: ``identical_to`` lists the other (system, seed) whose first trajectory
    episode agrees with this one's to :data:`IDENTICAL_M` at every slot.  Non-learned systems are left out.
    """
    at = at_duration(steps[steps["nominal"].to_numpy(bool)], duration_s)
    flights, rows = {}, []
    for (algo, n, seed), g in at.groupby(["algo", "n_elements", "seed"], sort=True):
        if not is_learned(str(algo)):
            continue
        shares, first = [], None
        for _, h in g.groupby("episode", sort=True):
            h = h.sort_values("t")
            t = h["t"].to_numpy(float)
            q = h[["x", "y", "z"]].to_numpy(float)
            delta = float(np.median(np.diff(t)))
            acc = np.diff(q, n=2, axis=0) / delta ** 2
            shares.append(float(np.mean(np.abs(acc).max(axis=1) < FROZEN_ACCEL_MPS2)))
            first = q if first is None else first
        key = (str(algo), int(n), int(seed))
        flights[key] = first
        rows.append({"algo": key[0], "n_elements": key[1], "seed": key[2], "duration_s": float(duration_s),
                     "episodes": len(shares), "frozen_share": float(np.mean(shares)),
                     "collapsed": bool(np.mean(shares) >= FROZEN_SHARE)})
    for r in rows:
        me = flights[(r["algo"], r["n_elements"], r["seed"])]
        same = [f"{system_label(a, n)} seed {s}" for (a, n, s), q in flights.items()
                if (a, n, s) != (r["algo"], r["n_elements"], r["seed"]) and q.shape == me.shape
                and float(np.abs(q - me).max()) < IDENTICAL_M]
        r["identical_to"] = "; ".join(same)
    return pd.DataFrame(rows, columns=list(COLLAPSE.columns))
