"""The rate-aligned reward ablation (issue #32): per point and seed, what a TD3 learner trained on each reward does.

A *point* is one learner configuration of ``risjam sweep`` (``<sweep>/runs/td3-N20/<point>/``), trained on the same
shortened schedule (3 seeds x 1500 episodes).  The paper's point may live in another sweep (the learner ablation's
``default``): :func:`ablation_table` takes (label, run directory) pairs and checks that every run shares the
scenario and every hyperparameter except the learner options, so the points differ only in what is ablated.

Per (point, seed, T), from the run's test tables (nominal jammer): the mean rate, the share of test episodes that end
within the goal radius, the median final distance; from its trajectory episodes, the closest approach to the BS and to
the RIS and the frozen share (``measures.frozen_flights``: the test-time collapse rule); from the last 100 training
episodes, the saturation of all action components and of the accelerations; and the run's wall time where the sweep
recorded it (``timing.json``: training and test seconds of the whole ensemble, so equal for its seeds).
:func:`ablation_summary` gives per (point, T) the mean over seeds with a Welch 95 % t CI and the contrast with the
paper's point decided by the verdict rule (Welch's 95 % t CI on per-seed means, ``statistics.welch_contrast``).
The same tables compare each committed pair of :data:`PAIRS` (a point and one change of it, on its own schedule:
the envelope pair and the DDPG remedy at 3 x 1500, the remedy again on the paper's 5 x 3000).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Sequence

import numpy as np
import pandas as pd

from risjam.errors import RisjamError
from risjam.stats.measures import frozen_flights
from risjam.stats.statistics import Term, verdict, welch_contrast
from risjam.storage.rundir import read_config
from risjam.storage.schema import (ABLATION, ABLATION_SUMMARY, TEST_EPISODES, TEST_STEPS, TRAIN, has_table,
                                   read_table, write_table)
from risjam.systems.td3 import LEARNER_OPTIONS

LAST_EPISODES = 100  # training episodes the saturation is averaged over


def _comparable(config: dict, ablated_keys: Sequence[str] = ()) -> tuple[str, str]:
    """The resolved scenario (keys a record predates take their legacy values) without ``ablated_keys`` and the
    hyperparameters other than the learner options and γ (the ablation varies it with the potential), as canonical
    JSON."""
    from risjam.scenario import scenario_from_record

    sc = {k: v for k, v in scenario_from_record(config["scenario"]).to_dict().items() if k not in ablated_keys}
    hp = {k: v for k, v in config["hyperparameters"].items() if k not in LEARNER_OPTIONS and k != "gamma"}  # ablated
    return json.dumps(sc, sort_keys=True, default=lambda x: np.asarray(x).tolist()), json.dumps(hp, sort_keys=True)


def _options(config: dict) -> dict:
    hp = config["hyperparameters"]
    return {k: hp.get(k, default) for k, default in LEARNER_OPTIONS.items()} | {"gamma": float(hp["gamma"])}


def _wall(run: Path) -> tuple[float, float, float]:
    """(train_s, test_s, job_s) of ``timing.json``; NaN where not recorded, and for the training of a resumed run
    (its file holds the last part only)."""
    nan = float("nan")
    path = run / "timing.json"
    if not path.is_file():
        return nan, nan, nan
    t = json.loads(path.read_text())
    train_s = nan if t.get("resumed") else float(t.get("train_s", nan))
    test_s = float(t.get("test_s", nan))
    return train_s, test_s, float(t.get("job_s", train_s + test_s))


def point_rows(label: str, run: Path) -> list[dict]:
    """The :data:`ABLATION` rows of one complete run directory."""
    run = Path(run)
    if not (run / "test" / "DONE").is_file():
        raise RisjamError(f"{run} has no complete test (test/DONE)")
    config = read_config(run)
    sc = config["scenario"]
    q_bs, q_ris = np.asarray(sc["q_bs"], float), np.asarray(sc["q_ris"], float)
    episodes = read_table(run / "test" / "episodes.csv", TEST_EPISODES)
    episodes = episodes[episodes.nominal]
    steps = read_table(run / "test" / "steps.csv", TEST_STEPS)
    steps = steps[steps.nominal]
    train = read_table(run / "train.csv", TRAIN)
    opts, (train_s, test_s, job_s) = _options(config), _wall(run)
    rows = []
    for T in sorted(episodes.duration_s.unique()):
        frozen = frozen_flights(steps, duration_s=T).set_index("seed")
        for seed, g in episodes[episodes.duration_s == T].groupby("seed", sort=True):
            traj = steps[(steps.duration_s == T) & (steps.seed == seed)]
            pos = traj[["x", "y", "z"]].to_numpy(float)
            last = train[train.seed == seed].sort_values("episode").tail(LAST_EPISODES)
            rows.append({"point": label, **opts, "seed": int(seed), "duration_s": float(T),
                         "episodes": len(g), "rate": float(g.mean_rate.mean()), "reached": float(g.reached.mean()),
                         "median_distance_m": float(g.final_distance.median()),
                         "closest_bs_m": float(np.linalg.norm(pos - q_bs, axis=1).min()),
                         "closest_ris_m": float(np.linalg.norm(pos - q_ris, axis=1).min()),
                         "min_altitude_m": float(pos[:, 2].min()),
                         "frozen_share": float(frozen.frozen_share.get(seed, np.nan)),
                         "saturation_last100": float(last.saturation.mean()),
                         "accel_saturation_last100": float(last.accel_saturation.mean()),
                         "train_episodes": int(train[train.seed == seed].episode.max()),
                         "train_s": train_s, "test_s": test_s, "job_s": job_s})
    return rows


def ablation_table(points: Sequence[tuple[str, Path]], ablated_keys: Sequence[str] = ()) -> pd.DataFrame:
    """The :data:`ABLATION` table of ``points`` (label, run directory); the first is the reference (the paper's).
    The runs may differ in the learner options and γ, and in the scenario keys ``ablated_keys``."""
    if not points:
        raise RisjamError("the ablation needs at least one point")
    ref = _comparable(read_config(Path(points[0][1])), ablated_keys)
    for label, run in points[1:]:
        if _comparable(read_config(Path(run)), ablated_keys) != ref:
            raise RisjamError(f"point {label!r} ({run}) differs from {points[0][0]!r} in more than the learner options"
                              + (f" and {', '.join(ablated_keys)}" if ablated_keys else ""))
    rows = [r for label, run in points for r in point_rows(label, Path(run))]
    return pd.DataFrame(rows, columns=list(ABLATION.columns))


def _term(name: str, weight: float, x: np.ndarray) -> Term:
    return Term(name, weight, x, x[None, :], True)


def ablation_summary(df: pd.DataFrame) -> pd.DataFrame:
    """Per (point, T): the mean rate over seeds with its Welch 95 % t CI, and the rate contrast with the first point
    (the paper's) decided by the verdict rule ("higher" / "lower" / "inconclusive"); goal reach, closest approaches
    and collapsed seeds (frozen share >= 0.5) beside."""
    ref_label = df.point.iloc[0]
    rows = []
    for (label, T), g in df.groupby(["point", "duration_s"], sort=False):
        x = g.sort_values("seed").rate.to_numpy(float)
        own = welch_contrast([_term(label, 1.0, x)])
        row = {"point": label, "duration_s": float(T), "seeds": len(g), "rate": float(x.mean()),
               "rate_lo": own["t_lo"], "rate_hi": own["t_hi"], "reached": float(g.reached.mean()),
               "seeds_reaching": int((g.reached >= 0.5).sum()), "closest_bs_m": float(g.closest_bs_m.mean()),
               "closest_ris_m": float(g.closest_ris_m.mean()), "collapsed_seeds": int((g.frozen_share >= 0.5).sum()),
               "vs_paper": float("nan"), "vs_paper_lo": float("nan"), "vs_paper_hi": float("nan"),
               "vs_paper_p": float("nan"), "verdict": "reference"}
        if label != ref_label:
            ref = df[(df.point == ref_label) & (df.duration_s == T)].sort_values("seed").rate.to_numpy(float)
            w = welch_contrast([_term(label, 1.0, x), _term(ref_label, -1.0, ref)])
            row.update(vs_paper=float(x.mean() - ref.mean()), vs_paper_lo=w["t_lo"], vs_paper_hi=w["t_hi"],
                       vs_paper_p=w["p_value"], verdict=verdict(w["t_lo"], w["t_hi"], 1, ("higher", "lower", "inconclusive")))
        rows.append(row)
    return pd.DataFrame(rows, columns=list(ABLATION_SUMMARY.columns))


def write(points: Sequence[tuple[str, Path]], out_dir: str | Path, ablated_keys: Sequence[str] = ()
          ) -> tuple[Path, Path]:
    """``out_dir/ablation.csv`` and ``out_dir/ablation_summary.csv`` (atomic)."""
    df = ablation_table(points, ablated_keys)
    out = Path(out_dir)
    return (write_table(df, out / "ablation.csv", ABLATION),
            write_table(ablation_summary(df), out / "ablation_summary.csv", ABLATION_SUMMARY))


#: the committed ablation (issue #32): (label, run directory under results/); the paper's point is the learner
#: ablation's ``default`` (the same schedule, seeds and scenario; checked by :func:`ablation_table`)
_ALIGNED = "sensitivity/aligned/runs/td3-N20"
_TERMINAL = "clock=true,shaping=potential,terminal=true,terminal_penalty=30"
COMMITTED_POINTS = (
    ("paper", "sensitivity/learner/runs/td3-N20/default"),
    ("potential", f"{_ALIGNED}/shaping=potential"),
    ("potential+clock+terminal", f"{_ALIGNED}/{_TERMINAL}"),
    ("… +reward scaling", f"{_ALIGNED}/clock=true,reward_scale=0.01,shaping=potential,terminal=true,terminal_penalty=30"),
    ("… +γ 0.997", f"{_ALIGNED}/clock=true,gamma=0.997,reward_scale=0.01,shaping=potential,terminal=true,"
                   "terminal_penalty=30"),
)


#: the γ = 0.997 point again under ``envelope_rule = "project"`` (the same seeds and schedule; its scenario differs
#: in that key only): does the mobility rule end the collapse of the aligned learner?
ENVELOPE_DIR = "sensitivity/aligned-project"
ENVELOPE_POINTS = (("… +γ 0.997, scale", COMMITTED_POINTS[-1][1]),
                   ("… +γ 0.997, project", f"{ENVELOPE_DIR}/td3-aligned-project-N20"))


#: DDPG N=40 under "project" (the envelope pair's, which saturates and flies away) and the same with the actor's
#: pre-activation penalty (rlkit's ``policy_pre_activation_weight``), a learner option: does it end the saturation?
REMEDY_DIR = "sensitivity/ddpg-remedy"
REMEDY_POINTS = (("DDPG N=40, project", "sensitivity/envelope-pair/runs/ddpg-N40/envelope_rule=project"),
                 ("… + pre-activation penalty 1.0", f"{REMEDY_DIR}/runs/ddpg-N40/pre_activation_weight=1.0"))
#: the remedy on the paper schedule (5 seeds x 3000, seeds 0-4): each DDPG of the project tree (the paper learner
#: under "project") and the same system trained with the penalty, tested at the tree's durations
REMEDY_PAPER_DIR = "sensitivity/ddpg-remedy-paper"
REMEDY_PAPER_PAIRS = tuple(
    (f"{REMEDY_PAPER_DIR}/{system}", ((f"{label}, project (paper learner)", f"project/runs/{system}"),
                                      ("… + pre-activation penalty 1.0",
                                       f"{REMEDY_PAPER_DIR}/runs/{system}/pre_activation_weight=1.0")), ())
    for system, label in (("ddpg-N20", "DDPG N=20"), ("ddpg-N40", "DDPG N=40")))
#: the committed pairs: (directory of their tables, points, scenario keys they may differ in)
PAIRS = ((ENVELOPE_DIR, ENVELOPE_POINTS, ("envelope_rule",)), (REMEDY_DIR, REMEDY_POINTS, ()), *REMEDY_PAPER_PAIRS)


def write_committed(results: str | Path) -> list[Path]:
    """The committed ablation's tables into ``results/sensitivity/aligned/`` from the points whose runs are complete,
    and each pair's of :data:`PAIRS` into its directory when both its runs are."""
    results = Path(results)
    points = [(label, results / rel) for label, rel in COMMITTED_POINTS if (results / rel / "test" / "DONE").is_file()]
    if not points or points[0][0] != "paper":
        raise RisjamError(f"{results}: the ablation needs the paper point's complete run ({COMMITTED_POINTS[0][1]})")
    out = list(write(points, results / "sensitivity" / "aligned"))
    for where, points, keys in PAIRS:
        pair = [(label, results / rel) for label, rel in points]
        if all((run / "test" / "DONE").is_file() for _, run in pair):
            out += write(pair, results / where, ablated_keys=keys)
    return out


if __name__ == "__main__":  # python -m risjam.stats.ablation [results]
    import sys

    for path in write_committed(sys.argv[1] if len(sys.argv) > 1 else "results"):
        print(f"wrote {path}")
