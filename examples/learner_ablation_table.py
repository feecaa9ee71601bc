"""The learner-ablation table of the REPORT: per system and seed, goal reach, rate and median final distance at
T = 30 and 40 s (nominal jammer), and the collapse diagnostics over the last 100 training episodes.

    python examples/learner_ablation_table.py results   # writes results/sensitivity/learner/ablation_per_seed.csv
"""

from __future__ import annotations

import sys
from pathlib import Path

import pandas as pd

from risjam.storage.schema import TEST_EPISODES, read_table

POINTS = [("default", "paper"), ("clock=true", "+clock"), ("clock=true,terminal=true", "+clock+terminal"),
          ("reward_scale=0.01", "+reward scaling"),
          ("clock=true,reward_scale=0.01,terminal=true", "+clock+terminal+reward scaling")]
#: DDPG N=20 with the best TD3 variant (reward scaling alone: 2 of 3 seeds reach q_F at T = 30 s)
DDPG_POINTS = [("reward_scale=0.01", "+reward scaling")]


def per_seed(system: str, run: Path) -> list[dict]:
    e = read_table(run / "test" / "episodes.csv", TEST_EPISODES)  # .csv or .csv.gz; derives `nominal` for old files
    e = e[e.nominal]
    trains = list(run.glob("train.csv*"))
    tr = pd.read_csv(trains[0]) if trains else None
    rows = []
    for s, g in e.groupby("seed"):
        r: dict = {"system": system, "seed": int(s)}
        for T in (30, 40):
            x = g[g.duration_s == T]
            r[f"rate_T{T}"] = round(x.mean_rate.mean(), 3)
            r[f"reached_T{T}"] = round(x.reached.mean(), 3)
            r[f"median_distance_T{T}"] = round(x.final_distance.median(), 1)
        if tr is not None and "saturation" in tr:
            last = tr[tr.seed == s].sort_values("episode").tail(100)
            r["saturation_last100"] = round(last.saturation.mean(), 3)
            if "accel_saturation" in tr:  # recorded from the DDPG point on
                r["accel_saturation_last100"] = round(last.accel_saturation.mean(), 3)
            r["closest_ris_m_last100"] = round(last.closest_ris_m.mean(), 1)
        rows.append(r)
    return rows


def main(results: Path) -> pd.DataFrame:
    learner = results / "sensitivity/learner/runs/td3-N20"
    rows = [r for p, name in POINTS for r in per_seed(f"td3 N=20 {name} (1500 ep)", learner / p)]
    ddpg = results / "sensitivity/learner-ddpg/runs/ddpg-N20"
    rows += [r for p, name in DDPG_POINTS if (ddpg / p / "DONE").exists()
             for r in per_seed(f"ddpg N=20 {name} (1500 ep)", ddpg / p)]
    rows += per_seed("td3 N=20 paper (3000 ep, committed)", results / "runs/td3-N20")
    rows += per_seed("sb3-td3 N=20 (200 ep)", results / "peers/sb3-td3-N20")
    df = pd.DataFrame(rows)
    df.to_csv(results / "sensitivity/learner/ablation_per_seed.csv", index=False)
    return df


if __name__ == "__main__":
    print(main(Path(sys.argv[1] if len(sys.argv) > 1 else "results")).to_string(index=False))
