"""The claims of Sec. V with verdicts a reviewer can check, computed from the tidy CSVs alone.

``python -m risjam.stats.report [--results DIR] [--out DIR]`` reads ``DIR/{train,test_episodes,landmarks}.csv``
and writes ``claims.csv``, ``goal_reach.csv``, ``optimality_gap.csv``, ``convergence.csv``, the ``findings_*.csv`` of
the beyond-the-paper experiments that were run (:mod:`risjam.stats.findings`; schemas in :mod:`risjam.storage.schema`)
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
  system, 88 % with 5 and 93 % with 10 (400 trials each).  That is why the bootstrap no longer decides (below).
* **interquartile mean** (:func:`iqm`, = ``scipy.stats.trim_mean(x, 0.25)`` over a system's seed scores, as rliable): the same
  contrast with IQMs instead of means; it differs from the mean only with four or more seeds.

**Verdict rule** (:data:`VERDICT_RULE`, written into ``claims.md``; :func:`risjam.stats.statistics.decide`):
**Reproduced** only when the 95 % Welch t CI of the difference over per-seed means excludes 0 in the paper's
direction; **Contradicted** when it excludes 0 the other way; **Inconclusive** otherwise.  Welch and not the
bootstrap: on A/A nulls fitted to the committed episodes (:mod:`risjam.stats.calibration`, ``calibration.csv``) the
two-stage percentile bootstrap declared a difference in 12-17 % of trials at 5 seeds and 8-11 % at 10, Welch in
0.9-5.1 % (Colas, Sigaud & Oudeyer 2019 find the bootstrap anti-conservative at small samples and recommend Welch).
The bootstrap CI stays as a description (``boot_lo``, ``boot_hi``) with its verdict (``verdict_bootstrap``).  Comparisons with the co-phased straight reference use the same rule with "the learned system is better"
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

from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
import pandas as pd

from risjam.stats.measures import (SystemScores, convergence_table, goal_reach, of_seeds, optimality_gap, read_results,
                                   system_scores, test_term, train_term)
from risjam.stats.statistics import N_BOOT, decide, system_label
from risjam.storage.schema import TRAIN

T_NOMINAL = 30.0
VERDICT_RULE = ("Verdict rule: **Reproduced** only when the 95 % Welch t CI of the difference of the means over "
                "training seeds (per-seed scores; a one-sample t against a non-learning run or for a slope) excludes 0 "
                "in the paper's direction; **Contradicted** when it excludes 0 the other way; **Inconclusive** "
                "otherwise -- in particular whenever a learned system has a single training seed, whose spread is "
                "unknown. Beside it: Welch's p, the exact permutation p over seeds (a dominance check), the seeds per "
                "system Welch needs for 80 % power at the observed effect, and the two-stage bootstrap CI of the "
                "earlier rule with that rule's verdict, so that every change of verdict can be traced.")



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


#: groups of claims the paper makes (verdicts Reproduced / Contradicted); the others compare with a reference
PAPER_GROUPS = ("paper", "aligned")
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
                 "paper_direction", "seeds_a", "seeds_b", "mean_a", "mean_b", "diff", "ci_lo", "ci_hi", "p_value",
                 "df", "p_perm", "seeds_needed", "boot_lo", "boot_hi", "iqm_a", "iqm_b", "iqm_diff", "p_improve",
                 "verdict", "verdict_bootstrap", "diff_first_seeds", "p_first_seeds", "verdict_first_seeds"]
#: the columns of the verdict on each system's first run alone (:func:`with_first_seeds`), beside the verdict
FIRST_SEEDS_COLUMNS = {"diff": "diff_first_seeds", "p_value": "p_first_seeds", "verdict": "verdict_first_seeds"}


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
    trained = {system_label(a, n) for a, n in zip(conv.algo, conv.n_elements)}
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
        words = ("Reproduced", "Contradicted", "Inconclusive") if c.group in PAPER_GROUPS else (
            "Better", "Worse", "Inconclusive")
        rows.append({"claim_id": c.claim_id, "group": c.group, "figure": c.figure, "statement": c.statement,
                     "metric": c.metric, "duration": duration, "system_a": _side_name(c.side_a),
                     "system_b": _side_name(c.side_b), "paper_direction": ">" if c.direction > 0 else "<",
                     "seeds_a": min(t.point.size for t in side_a),
                     "seeds_b": min((t.point.size for t in side_b), default=0),
                     **decide(side_a, side_b, c.direction, c.claim_id, words)})
    table = pd.DataFrame(rows, columns=CLAIM_COLUMNS)
    for col, first in FIRST_SEEDS_COLUMNS.items():  # no run adds seeds here (see with_first_seeds)
        table[first] = table[col]
    return table, skipped


def claims_for(scores: dict[str, SystemScores]) -> list[Claim]:
    """The claims a results directory is judged on: the paper's, and each learned system against the co-phased
    straight flight when that reference was tested."""
    learned = [name for name, s in scores.items() if s.learned]
    return paper_claims() + (reference_claims(learned) if SYSTEM_NAMES["cophase"] in scores else [])


def compute(results: str | Path, n_boot: int = N_BOOT) -> dict[str, object]:
    """Every verdict table of a results directory: ``claims``, ``goal_reach``, ``convergence``, ``calibration`` (the
    rule's false-positive rate on nulls fitted to these results; empty below 3 seeds) (DataFrames) and ``skipped``
    (claims without data, with the reason)."""
    from risjam.stats.calibration import calibration_table

    train, nominal, _ = read_results(Path(results))
    conv = convergence_table(train if train is not None else TRAIN.empty())
    scores = system_scores(nominal, n_boot)
    table, skipped = evaluate_claims(claims_for(scores), scores, conv)
    table = with_first_seeds(table, Path(results), train, nominal, n_boot)
    return {"claims": table, "goal_reach": goal_reach(scores), "optimality_gap": optimality_gap(scores),
            "convergence": conv, "calibration": calibration_table(nominal), "skipped": skipped}



def added_seed_rows(results: Path) -> set[tuple[str, int, int]]:
    """(algo, n_elements, seed) of the rows that runs adding seeds to a system bring (``risjam results add-seeds``;
    :func:`risjam.storage.gather.more_seeds`); empty without an index."""
    from risjam.storage.gather import indexed_runs, more_seeds, rows_system

    runs = indexed_runs(results) or []
    extra = more_seeds(runs)
    return {(*rows_system(r), int(s)) for r in runs if r.path in extra for s in r.config["profile"]["seeds"]}


def with_first_seeds(table: pd.DataFrame, results: Path, train: pd.DataFrame | None, nominal: pd.DataFrame,
                     n_boot: int = N_BOOT) -> pd.DataFrame:
    """``table`` with :data:`FIRST_SEEDS_COLUMNS`: each claim decided by the same rule on each system's first run
    alone (seeds 0-4 in ``results/``), so that the verdicts the added seeds moved can be traced.  Without runs
    adding seeds they equal ``diff``, ``p_value`` and ``verdict``."""
    added = added_seed_rows(results)
    if not added:
        return table
    table = table.copy()

    def first(df: pd.DataFrame) -> pd.DataFrame:
        return df[~of_seeds(df, added)]

    conv = convergence_table(first(train) if train is not None else TRAIN.empty())
    scores = system_scores(first(nominal), n_boot)
    before, _ = evaluate_claims(claims_for(scores), scores, conv)
    before = before.set_index("claim_id")
    for col, name in FIRST_SEEDS_COLUMNS.items():
        table[name] = table.claim_id.map(before[col])
    return table
