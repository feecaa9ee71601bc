"""Measured counterparts of the quantitative and qualitative claims of Sec. V, computed from the tidy CSVs alone.

`python -m risjam.experiments.claims results` prints them as Markdown; ``results/REPORT.md`` quotes these numbers
next to the paper's statements.  Nothing here is tuned toward the paper: every number is a plain mean, ordering or
rank correlation of the committed data at the nominal jammer position (unless the claim is about moving the jammer).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pandas as pd

from risjam.schema import LANDMARKS, TEST_EPISODES, TRAIN, read_table

PAPER_MAX_EPISODE = {"td3 N=20": 654, "td3 N=40": 477, "ddpg N=20": 1607, "ddpg N=40": 2995,
                     "baseline1 N=0": 280, "baseline2 N=20": 1752}


def _label(algo: str, n: int) -> str:
    return f"{algo} N={n}"


def _spearman(x: np.ndarray, y: np.ndarray) -> float:
    rx, ry = pd.Series(x).rank().to_numpy(), pd.Series(y).rank().to_numpy()
    if np.std(rx) == 0 or np.std(ry) == 0:
        return float("nan")
    return float(np.corrcoef(rx, ry)[0, 1])


def measure(results: str | Path) -> dict[str, pd.DataFrame]:
    """Tables of measured values: training maxima, test metrics vs T, robustness to the jammer position."""
    results = Path(results)
    train = read_table(results / "train.csv", TRAIN)
    test = read_table(results / "test_episodes.csv", TEST_EPISODES)
    marks = read_table(results / "landmarks.csv", LANDMARKS).set_index("name")
    jx, jy = marks.loc["jammer", "x"], marks.loc["jammer", "y"]
    nominal_mask = np.isclose(test.jammer_x, jx) & np.isclose(test.jammer_y, jy)
    nominal, moved = test[nominal_mask], test[~nominal_mask]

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
    training = pd.DataFrame(rows)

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
                       reached=("reached", "mean")).reset_index())
        robust.insert(0, "system", [_label(a, n) for a, n in zip(robust.algo, robust.n_elements)])
        robust["nominal"] = np.isclose(robust.jammer_x, jx) & np.isclose(robust.jammer_y, jy)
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


def to_markdown(tables: dict[str, pd.DataFrame]) -> str:
    parts = []
    for name, df in tables.items():
        if df.empty:
            continue
        cols = [c for c in df.columns if c not in ("algo", "n_elements")]
        body = df[cols]
        head = "| " + " | ".join(cols) + " |\n|" + "---|" * len(cols)
        lines = ["| " + " | ".join(f"{v:.3f}" if isinstance(v, float) else str(v) for v in r) + " |"
                 for r in body.itertuples(index=False)]
        parts.append(f"### {name}\n\n{head}\n" + "\n".join(lines))
    return "\n\n".join(parts) + "\n"


if __name__ == "__main__":  # pragma: no cover
    print(to_markdown(measure(sys.argv[1] if len(sys.argv) > 1 else "results")))
