"""The paper's claims decided on learners *trained* on the physically bounded model: TD3 N=20 and Baseline 1 with
reward scaling (c = 0.01, the ablation's best variant), 3 seeds x 1500 episodes, under all three bounds of Fig 16
(``ris_min_distance_m = 10``, ``evm = 0.08``, ``noise_dbm = -109``), tested on the protocol's 500 episodes at
T = 30 and 40 s.  Same estimator and verdict rule as ``claims.csv`` (``risjam.stats.claims``); claims whose systems
were not trained here, and the mean / slope over T (the paper's grid is 5-40 s), are left out.  Also the per-seed reach, rate and median distance.

    python examples/bounded_learners_claims.py results
    # reads results/sensitivity/bounded/runs/*/*; writes results/sensitivity/bounded/{claims.csv,per_seed.csv}
"""

from __future__ import annotations

import sys
from pathlib import Path

import pandas as pd

from risjam.stats.claims import evaluate_claims, paper_claims
from risjam.stats.measures import convergence_table, system_scores
from risjam.storage.schema import CLAIMS, TEST_EPISODES, TRAIN, read_table, write_table

SWEEP = Path("sensitivity") / "bounded"


def _runs(results: Path) -> list[Path]:
    return sorted(p.parent for p in (results / SWEEP / "runs").glob("*/*/DONE"))


def main(results: Path) -> tuple[pd.DataFrame, pd.DataFrame]:
    runs = _runs(results)
    if not runs:
        raise SystemExit(f"no complete run under {results / SWEEP / 'runs'}")
    test = pd.concat([read_table(r / "test" / "episodes.csv", TEST_EPISODES) for r in runs], ignore_index=True)
    train = pd.concat([read_table(r / "train.csv", TRAIN) for r in runs], ignore_index=True)
    nominal = test[test.nominal]
    at_one_t = [c for c in paper_claims() if c.how not in ("mean", "slope")]  # tested at T = 30 and 40 s only
    claims, _ = evaluate_claims(at_one_t, system_scores(nominal), convergence_table(train))
    write_table(claims, results / SWEEP / "claims.csv", CLAIMS)
    rows = []
    for (algo, n, seed), g in nominal.groupby(["algo", "n_elements", "seed"]):
        r: dict = {"system": f"{algo} N={n}", "seed": int(seed)}
        for t in (30, 40):
            x = g[g.duration_s == t]
            r[f"rate_T{t}"] = round(x.mean_rate.mean(), 3)
            r[f"reached_T{t}"] = round(x.reached.mean(), 3)
            r[f"median_distance_T{t}"] = round(x.final_distance.median(), 1)
        rows.append(r)
    per_seed = pd.DataFrame(rows)
    per_seed.to_csv(results / SWEEP / "per_seed.csv", index=False)
    return claims, per_seed


if __name__ == "__main__":
    c, s = main(Path(sys.argv[1] if len(sys.argv) > 1 else "results"))
    print(c[["claim_id", "duration", "mean_a", "mean_b", "diff", "ci_lo", "ci_hi", "p_improve", "verdict"]].to_string())
    print(s.to_string(index=False))
