"""The stand-off table (risjam.stats.standoff): on small synthetic test tables against a naive loop, and the
committed results/sensitivity/standoff/standoff.csv against its regeneration from the committed CSVs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from risjam.errors import RisjamError
from risjam.stats.measures import optimality_gap, system_scores
from risjam.stats.standoff import STANDOFF_CSV, STANDOFF_DIR, build, standoff_table
from risjam.stats.statistics import episode_counts
from risjam.storage.schema import STANDOFF, read_table, validate, write_table

ROOT = Path(__file__).resolve().parents[1]
Q_RIS = (50.0, 50.0, 30.0)
E = 40  # test episodes per (seed, T)
DURS = (30.0, 40.0)
PLANS = (("sweep", 1.0), ("sweep", 10.0), ("committed", 1.0))  # (plan, stand-off): two plans at 1 m


def _episodes(algo, n, seeds, rng, level, nominal=True, **extra):
    rows = []
    for seed in seeds:
        for dur in DURS:
            rate = rng.gamma(4.0, level * (1 + dur / 100) / 4.0, E)
            dist = rng.uniform(0, 30, E)
            rows.append(pd.DataFrame({"algo": algo, "n_elements": n, "seed": seed, "duration_s": dur,
                                      "jammer_x": -25.0, "jammer_y": -25.0, "nominal": nominal,
                                      "episode": np.arange(E), "mean_rate": rate, "sum_rate": 300 * rate,
                                      "final_distance": dist, "reached": (dist <= 10).astype(np.int64), **extra}))
    return pd.concat(rows, ignore_index=True)


def _steps(plan, standoff, rng, shift=0.0):
    """3 trajectory episodes of 12 slots per T; the flight passes ``standoff`` + 0..3 m from q_R (same positions in
    every episode, other rates), plus a non-nominal episode right on q_R that must not count."""
    rows = []
    for dur in DURS:
        offset = standoff + shift + rng.uniform(0, 3) + np.abs(np.linspace(-25, 25, 12))
        pos = np.asarray(Q_RIS) + offset[:, None] * np.array([1.0, 0.0, 0.0])
        for ep, nominal in ((0, True), (1, True), (2, True), (0, False)):
            p = pos if nominal else np.tile(Q_RIS, (12, 1))
            rows.append(pd.DataFrame({"algo": "baseline3", "n_elements": 20, "seed": 0, "duration_s": dur,
                                      "jammer_x": -25.0 if nominal else 20.0, "jammer_y": -25.0, "nominal": nominal,
                                      "episode": ep, "t": np.arange(1, 13) * dur / 12, "x": p[:, 0], "y": p[:, 1],
                                      "z": p[:, 2], "rate": rng.gamma(2.0, 2.0, 12),
                                      "distance_to_goal": 1.0, "plan": plan,
                                      "standoff_m": standoff}))
    return pd.concat(rows, ignore_index=True)


@pytest.fixture(scope="module")
def synthetic():
    rng = np.random.default_rng(7)
    planner = pd.concat([_episodes("baseline3", 20, [0], rng, 8.0 - 0.3 * s, plan=p, standoff_m=s)
                         for p, s in PLANS]
                        + [_episodes("baseline3", 20, [0], rng, 50.0, nominal=False, plan="sweep", standoff_m=1.0)],
                        ignore_index=True)
    steps = pd.concat([_steps(p, s, rng, shift=float(p == "committed")) for p, s in PLANS], ignore_index=True)
    learned = pd.concat([_episodes("td3", 20, [0, 1, 2], rng, 1.4), _episodes("ddpg", 40, [0, 1], rng, 0.9),
                         _episodes("td3", 20, [0, 1, 2], rng, 9.0, nominal=False),  # another jammer: ignored
                         _episodes("straight", 20, [0], rng, 1.2)],  # not learned: ignored
                        ignore_index=True)
    return planner, steps, learned, standoff_table(planner, steps, learned, Q_RIS, DURS)


def test_standoff_table_against_a_naive_loop(synthetic):
    planner, steps, learned, got = synthetic
    assert list(got.columns) == list(STANDOFF.columns)
    validate(got, STANDOFF)  # types, no NaN, unique key
    assert len(got) == 3 * 2 * 2  # plans x T x learned systems (straight and the other jammer left out)
    assert set(got.system) == {"td3 N=20", "ddpg N=40"}
    for p, s in PLANS:
        for dur in DURS:
            # the planner: plain loops over its nominal episodes and trajectory slots
            rates = [r.mean_rate for r in planner.itertuples()
                     if r.plan == p and r.standoff_m == s and r.duration_s == dur and r.nominal]
            p_rate = sum(rates) / len(rates)
            closest, near, total = np.inf, 0.0, 0.0
            for r in steps.itertuples():
                if r.plan == p and r.standoff_m == s and r.duration_s == dur and r.nominal:
                    d = ((r.x - Q_RIS[0]) ** 2 + (r.y - Q_RIS[1]) ** 2 + (r.z - Q_RIS[2]) ** 2) ** 0.5
                    closest = min(closest, d)
                    total += r.rate
                    near += r.rate if d <= 10.0 else 0.0
            # its CI: percentile of the episode bootstrap with the shared counts (resampled means, one by one)
            counts = episode_counts(dur, len(rates), 2000)
            boot = [sum(c * x for c, x in zip(row, rates)) / len(rates) for row in counts]
            lo, hi = np.quantile(boot, [0.025, 0.975])
            for system, algo, n in (("td3 N=20", "td3", 20), ("ddpg N=40", "ddpg", 40)):
                row = got[(got.plan == p) & (got.standoff_m == s) & (got.duration_s == dur) & (got.system == system)]
                assert len(row) == 1
                row = row.iloc[0]
                seed_means = []
                for seed in sorted({r.seed for r in learned.itertuples() if r.algo == algo}):
                    x = [r.mean_rate for r in learned.itertuples() if r.algo == algo and r.seed == seed
                         and r.duration_s == dur and r.nominal]
                    seed_means.append(sum(x) / len(x))
                rate = sum(seed_means) / len(seed_means)
                assert np.isclose(row.planner_rate, p_rate) and np.isclose(row.rate, rate)
                assert np.isclose(row.fraction, rate / p_rate)
                assert np.isclose(row.planner_ci_lo, lo) and np.isclose(row.planner_ci_hi, hi)
                assert row.planner_ci_lo < row.planner_rate < row.planner_ci_hi and row.planner_episodes == E
                assert np.isclose(row.closest_m, closest) and np.isclose(row.share_within_10m, near / total)
                assert row.seeds == len(seed_means) and row.ci_lo < row.fraction < row.ci_hi
                assert row.n_elements == n and row.algo == algo


def test_gap_cis_are_optimality_gaps_against_each_plan(synthetic):
    """The CIs are optimality_gap's, with this stand-off's plan as the planner (filtered here by hand)."""
    planner, steps, learned, got = synthetic
    ok = learned[learned.nominal & learned.algo.isin(["td3", "ddpg"])]
    for p, s in PLANS:
        plan = planner[(planner.plan == p) & (planner.standoff_m == s) & planner.nominal].drop(
            columns=["plan", "standoff_m"])
        for dur in DURS:
            ref = optimality_gap(system_scores(pd.concat([ok, plan], ignore_index=True)), dur).set_index("system")
            mine = got[(got.plan == p) & (got.standoff_m == s) & (got.duration_s == dur)].set_index("system")
            for col in ("fraction", "ci_lo", "ci_hi", "reached"):
                assert np.allclose(mine.loc[ref.index, col], ref[col]), (s, dur, col)
    # a larger stand-off lowers the synthetic plan's rate, so every fraction rises
    one, ten = (got[(got.plan == "sweep") & (got.standoff_m == s)].set_index(["duration_s", "system"]).fraction
                for s in (1.0, 10.0))
    assert (ten > one.loc[ten.index]).all()


def test_standoff_table_errors(synthetic):
    planner, steps, learned, _ = synthetic
    with pytest.raises(RisjamError, match="plan"):
        standoff_table(planner.drop(columns="standoff_m"), steps, learned, Q_RIS)
    with pytest.raises(RisjamError, match="T = 20"):
        standoff_table(planner, steps, learned, Q_RIS, (20.0,))


COMMITTED = ROOT / "results" / STANDOFF_DIR / STANDOFF_CSV


@pytest.mark.skipif(not COMMITTED.is_file(), reason="no committed stand-off table")
def test_committed_standoff_table_regenerates(tmp_path):
    """The committed table is what ``python -m risjam.stats.standoff results`` writes from the committed CSVs."""
    committed = read_table(COMMITTED, STANDOFF)
    written = write_table(build(ROOT / "results"), tmp_path / STANDOFF_CSV, STANDOFF, compress=False)
    fresh = read_table(written, STANDOFF)
    pd.testing.assert_frame_equal(fresh, committed)
