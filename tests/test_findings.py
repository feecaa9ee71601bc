"""The beyond-the-paper findings on constructed tables whose answers are known in closed form."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from risjam.stats import claims as cl
from risjam.stats import report as rp
from risjam.stats import findings as fd
from risjam.storage.schema import (BEYOND_CSI, BEYOND_JAMMER_MOTION, BEYOND_PHASE_BITS, BEYOND_RIS_SIZE, FINDINGS_TABLES,
                           TEST_EPISODES, read_table, write_table)
from test_figures import make_results

E = 30  # test episodes
FADING = np.random.default_rng(7).normal(0.0, 0.3, E)  # per-episode offset common to every system (same fading)
NMSE = np.arange(-30.0, 1.0, 5.0)
DELAYS = np.arange(0.0, 11.0)


def _outcomes(rate: np.ndarray, distance: np.ndarray | float = 50.0) -> dict:
    distance = np.broadcast_to(distance, rate.shape)
    return {"episode": np.arange(rate.size), "mean_rate": rate, "sum_rate": 300 * rate, "final_distance": distance,
            "reached": (distance <= 10).astype(int)}


def _write(frames: list[dict], path: Path, table) -> pd.DataFrame:
    """Write the rows (dicts of equal-length columns) with the schema and read them back as the module will."""
    write_table(pd.concat([pd.DataFrame(f) for f in frames], ignore_index=True), path, table)
    return read_table(path, table)


def _test_episodes(systems: dict[tuple[str, int], list[np.ndarray]], path: Path) -> pd.DataFrame:
    frames = []
    for (algo, n), per_seed in systems.items():
        for seed, rate in enumerate(per_seed):
            # only the first (T = 30 s, nominal jammer) counts
            for T, jammer, shift in ((30.0, -25.0, 0.0), (20.0, -25.0, 9.0), (30.0, 60.0, 9.0)):
                frames.append({"algo": algo, "n_elements": n, "seed": seed, "duration_s": T, "jammer_x": jammer,
                               "jammer_y": -25.0, "nominal": jammer == -25.0, **_outcomes(rate + shift)})
    return _write(frames, path, TEST_EPISODES)


def _csi(curves: dict[str, tuple[np.ndarray, np.ndarray]], seeds: int, path: Path) -> pd.DataFrame:
    """Baseline 2 N=20 with rate level -> curve(level) + FADING[e], the same for every seed."""
    frames = []
    for imp, (levels, curve) in curves.items():
        for seed in range(seeds):
            for lv, y in zip(levels, curve):
                frames.append({"algo": "baseline2", "n_elements": 20, "seed": seed, "duration_s": 30.0,
                               "impairment": imp, "level": lv, **_outcomes(y + FADING)})
    return _write(frames, path, BEYOND_CSI)


def test_crossovers_exact_zero_width_censored_and_unbounded(tmp_path):
    """Linear curves against constants: the crossover is exact and, with the same fading offset everywhere (paired),
    every replicate finds the same one; a CSI-free system above Baseline 2 at the best CSI, or never reached, is
    censored at the grid end (and written so); a single-seed learner has an unbounded CI; DDPG is not CSI-free."""
    csi = _csi({"nmse_db": (NMSE, 5.0 - 0.1 * (NMSE + 30)), "delay_slots": (DELAYS, 7.0 - 0.1 * DELAYS)}, 3,
               tmp_path / "beyond_csi.csv")
    test = _test_episodes({("straight-cophase", 20): [3.3 + FADING], ("td3", 40): [5.5 + FADING] * 3,
                           ("td3", 20): [3.3 + FADING], ("ddpg", 20): [3.3 + FADING] * 2},
                          tmp_path / "test_episodes.csv")
    out = fd.csi_crossovers(csi, test, n_boot=400).set_index(["impairment", "free_system"])
    assert set(out.index.get_level_values("free_system")) == {"straight-cophase N=20", "td3 N=40", "td3 N=20"}
    row = out.loc[("nmse_db", "straight-cophase N=20")]
    assert row.crossover == pytest.approx(-13.0) and [row.ci_lo, row.ci_hi] == pytest.approx([-13.0, -13.0])
    assert row.free_rate == pytest.approx(3.3 + FADING.mean()) and row.best_rate == pytest.approx(5 + FADING.mean())
    assert not row.below_at_best and row.frac_no_crossover == 0 and row.episodes == E and row.seeds == 3
    above = out.loc[("nmse_db", "td3 N=40")]  # 5.5 > 5.0: Baseline 2 is below at the best CSI already
    assert above.below_at_best and above.crossover == -np.inf and above.frac_below_at_best == 1
    assert above.ci_lo == -np.inf and not above.single_seed
    never = out.loc[("delay_slots", "td3 N=40")]  # 7 - 0.1 k >= 6 > 5.5 on the grid
    assert never.crossover == np.inf and never.frac_no_crossover == 1 and not never.below_at_best
    assert out.loc[("delay_slots", "straight-cophase N=20"), "frac_no_crossover"] == 1
    one = out.loc[("nmse_db", "td3 N=20")]
    assert one.single_seed and (one.ci_lo, one.ci_hi) == (-np.inf, np.inf)
    assert one.crossover == pytest.approx(-13.0)
    write_table(out.reset_index(), tmp_path / "findings_csi.csv", FINDINGS_TABLES["findings_csi"])
    md = fd.tables_markdown({"findings_csi": out.reset_index()})
    assert "≤ -30 dB" in md and "> 10 slots" in md and "[-13.000 dB, -13.000 dB]" in md
    assert "unbounded (1 seed)" in md


def test_crossover_ci_matches_exhaustive_two_stage_enumeration(tmp_path):
    """2 Baseline 2 seeds x 2 TD3 seeds x 2 episodes: 4^3 equally likely two-stage resamples, enumerated by hand;
    the CI (order statistics) is the exact distribution's 2.5 / 97.5 % quantiles."""
    b2 = np.array([[[4.0, 3.0], [4.4, 3.2]], [[3.0, 2.2], [3.5, 2.5]], [[2.0, 1.5], [2.4, 1.9]]])  # (level, seed, ep)
    levels = np.array([0.0, 10.0, 20.0])
    free = np.array([[3.1, 2.6], [2.7, 2.1]])  # (seed, ep)
    csi = _write([{"algo": "baseline2", "n_elements": 20, "seed": s, "duration_s": 30.0, "impairment": "nmse_db",
                   "level": lv, **_outcomes(b2[i, s])} for i, lv in enumerate(levels) for s in range(2)],
                 tmp_path / "csi.csv", BEYOND_CSI)
    test = _test_episodes({("td3", 20): list(free)}, tmp_path / "test.csv")

    def cross(y: np.ndarray, c: float) -> float:
        if y[0] <= c:
            return -np.inf
        for i in range(1, y.size):
            if y[i] <= c:
                return levels[i - 1] + (y[i - 1] - c) / (y[i - 1] - y[i]) * (levels[i] - levels[i - 1])
        return np.inf

    reps = []
    draws = list(itertools.product(range(2), repeat=2))
    for sb, sf, ep in itertools.product(draws, draws, draws):
        y = np.array([np.mean([b2[i, s][list(ep)].mean() for s in sb]) for i in range(3)])
        reps.append(cross(y, np.mean([free[s][list(ep)].mean() for s in sf])))
    reps = np.sort(reps)
    cdf = np.arange(1, reps.size + 1) / reps.size
    want = [reps[np.argmax(cdf >= q - 1e-12)] for q in (0.025, 0.975)]
    row = fd.csi_crossovers(csi, test, n_boot=20000).iloc[0]
    assert [row.ci_lo, row.ci_hi] == pytest.approx(want)
    assert row.crossover == pytest.approx(cross(b2.mean(axis=(1, 2)), free.mean()))
    assert row.frac_no_crossover == pytest.approx(np.mean(reps == np.inf), abs=0.015)


def _phase_bits(path: Path) -> tuple[pd.DataFrame, np.ndarray]:
    rng = np.random.default_rng(1)
    off = rng.uniform(0.1, 0.5, E)  # the 1-bit quantiser's per-episode loss
    frames = []
    systems = [("td3", 20, 0, 3), ("td3", 40, 0, 1), ("straight-cophase", 20, 0, 1), ("td3-b1", 20, 1, 3)]
    for algo, n, tb, seeds in systems:
        for seed in range(seeds):
            base = 4.0 + 0.3 * seed + FADING + (0.0 if algo != "td3-b1" else -0.05)
            for b, loss in ((0, 0.0), (1, off), (2, 0.1), (3, 0.02)):
                rate = base - loss + (0.25 if algo == "td3-b1" and b == 1 else 0.0)
                frames.append({"algo": algo, "n_elements": n, "seed": seed, "trained_phase_bits": tb,
                               "phase_bits": b, "duration_s": 30.0, **_outcomes(rate)})
    return _write(frames, path, BEYOND_PHASE_BITS), off


def test_phase_bit_losses_are_the_constructed_offsets(tmp_path):
    df, off = _phase_bits(tmp_path / "bits.csv")
    out = fd.phase_bit_losses(df, n_boot=500)
    same = out[out.reference == "same policy, continuous phases"].set_index(["system", "trained_phase_bits",
                                                                            "phase_bits"])
    row = same.loc[("td3 N=20", 0, 1)]
    assert row["diff"] == pytest.approx(-off.mean())
    assert row.ci_lo < -off.mean() < row.ci_hi and row.ci_hi - row.ci_lo > 0.02  # the loss varies over episodes
    assert [same.loc[("td3 N=20", 0, 2), c] for c in ("diff", "ci_lo", "ci_hi")] == pytest.approx([-0.1] * 3)
    assert same.loc[("straight-cophase N=20", 0, 3), ["ci_lo", "ci_hi"]].tolist() == pytest.approx([-0.02] * 2)
    assert np.isinf(same.loc[("td3 N=40", 0, 1), "ci_lo"])  # one learned seed
    # td3-b1 tested at b = 1 recovers 0.25 - 0.05 against the continuous-trained TD3 at b = 1, seeds independent
    rec = out[out.reference.str.contains("trained with continuous")].set_index("system")
    assert list(rec.index) == ["td3-b1 N=20"]
    r = rec.loc["td3-b1 N=20"]
    assert r.phase_bits == 1 and r["diff"] == pytest.approx(0.2) and r.ci_lo < 0.2 < r.ci_hi
    assert r.ci_hi - r.ci_lo > 0.05  # the seeds of the two runs are resampled independently (seed spread 0.3)
    assert same.loc[("td3-b1 N=20", 1, 1), "diff"] == pytest.approx(0.25 - off.mean())
    write_table(out, tmp_path / "f.csv", FINDINGS_TABLES["findings_phase_bits"])
    assert "trained with continuous phases" in fd.tables_markdown({"findings_phase_bits": out})


def test_jammer_motion_effects_are_paired_differences(tmp_path):
    frames = []
    motions = [("static", 5.0, 0.9, 30.0, 0.0, 0.0), ("gauss_markov", 5.0, 0.9, 30.0, -0.5, 10.0),
               ("patrol", 5.0, 0.9, 30.0, -0.2, 3.0)]
    for algo, n, seeds in (("td3", 20, 3), ("ddpg", 40, 1)):
        for seed in range(seeds):
            for m, v, a, r, d_rate, d_dist in motions:
                frames.append({"algo": algo, "n_elements": n, "seed": seed, "duration_s": 30.0, "jammer_motion": m,
                               "jammer_speed_mps": v, "jammer_memory": a, "jammer_patrol_radius_m": r,
                               **_outcomes(3.0 + seed + FADING + d_rate, 40.0 + 20 * seed + 5 * FADING + d_dist)})
    df = _write(frames, tmp_path / "motion.csv", BEYOND_JAMMER_MOTION)
    out = fd.jammer_motion_effects(df, n_boot=300).set_index(["system", "jammer_motion", "metric"])
    assert len(out) == 8  # 2 systems x 2 moving settings x 2 metrics
    for (system, motion, metric), r in out.iterrows():
        want = {("gauss_markov", "mean_rate"): -0.5, ("gauss_markov", "final_distance"): 10.0,
                ("patrol", "mean_rate"): -0.2, ("patrol", "final_distance"): 3.0}[motion, metric]
        assert r["diff"] == pytest.approx(want)
        if system == "td3 N=20":
            assert [r.ci_lo, r.ci_hi] == pytest.approx([want, want])  # paired: seed and fading offsets cancel
        else:
            assert (r.ci_lo, r.ci_hi) == (-np.inf, np.inf)
    assert out.loc[("td3 N=20", "gauss_markov", "mean_rate"), "static"] == pytest.approx(4.0 + FADING.mean())
    write_table(out.reset_index(), tmp_path / "f.csv", FINDINGS_TABLES["findings_jammer_motion"])


def _ris_size(path: Path) -> pd.DataFrame:
    z = np.where(np.arange(E) % 2, 1.0, -1.0)  # mean 0, sd 1 over the episodes
    gains = {(5, 4): 0.0, (5, 8): 0.05, (10, 10): 1.0, (10, 20): 2.0}
    frames = []
    for (nx, ny), g in gains.items():
        straight = 1.0 + FADING
        for algo, rate in (("straight", straight), ("straight-cophase", straight + g + z),
                           ("straight-dinkelbach", straight + z)):
            frames.append({"algo": algo, "n_elements": nx * ny, "n_x": nx, "n_y": ny, "flight": "straight",
                           "seed": 0, "duration_s": 30.0, **_outcomes(rate)})
        for seed in range(2):
            frames.append({"algo": "baseline2", "n_elements": nx * ny, "n_x": nx, "n_y": ny, "flight": "baseline2-N20",
                           "seed": seed, "duration_s": 30.0, **_outcomes(2.0 + seed + FADING)})
    return _write(frames, path, BEYOND_RIS_SIZE)


def test_ris_size_gains_and_the_smallest_n_rule(tmp_path):
    out = fd.ris_size_gains(_ris_size(tmp_path / "size.csv"), n_boot=1000)
    gain = out[out.quantity == "gain over straight"].set_index(["algo", "n_elements"])
    assert gain.loc[("straight-cophase", 100), "value"] == pytest.approx(1.0)
    assert list(gain.loc["straight-cophase"].excludes_zero) == [False, False, True, True]
    assert not gain.loc["straight-dinkelbach"].excludes_zero.any()
    assert fd.smallest_gain_n(out) == {"straight-cophase": 100, "straight-dinkelbach": None}
    rate = out[out.quantity == "rate"].set_index(["algo", "n_elements"])
    assert rate.loc[("baseline2", 20), "value"] == pytest.approx(2.5 + FADING.mean())
    assert rate.loc[("baseline2", 20), "seeds"] == 2 and np.isfinite(rate.loc[("baseline2", 20), "ci_lo"])
    assert rate.loc[("straight", 40), ["ci_lo", "ci_hi"]].tolist() == pytest.approx(
        [1.0 + FADING.mean()] * 2, abs=0.2)
    md = fd.tables_markdown({"findings_ris_size": out})
    assert "straight-cophase: N = 100" in md and "straight-dinkelbach: none in the grid" in md
    write_table(out, tmp_path / "f.csv", FINDINGS_TABLES["findings_ris_size"])


def test_report_block_with_and_without_beyond_tables(tmp_path):
    results = make_results(tmp_path / "r", test_episodes=6)
    bare = rp.report_block(results, n_boot=100)
    assert "## Beyond the paper" in bare and "Not run: beyond_csi.csv absent." in bare
    assert bare.index(cl.VERDICT_RULE) < bare.index("## Beyond the paper") < bare.index("## Measured tables")
    assert not any(p.name.startswith("findings_") for p in rp.write(results, n_boot=100).values())
    e = 6
    frames = [{"algo": "baseline2", "n_elements": 20, "seed": s, "duration_s": 30.0, "impairment": "nmse_db",
               "level": lv, **_outcomes(np.full(e, 5.0 - 0.1 * (lv + 30)))} for s in range(2) for lv in NMSE]
    write_table(pd.concat(map(pd.DataFrame, frames)), results / "beyond_csi.csv", BEYOND_CSI)
    _phase_bits(results / "beyond_phase_bits.csv")
    _ris_size(results / "beyond_ris_size.csv")
    block = rp.report_block(results, n_boot=100)
    for title in ("What CSI is worth", "Discrete RIS phases", "The RIS size"):
        assert f"### {title}" in block
    assert "Not run: beyond_jammer_motion.csv absent." in block and "Not run: beyond_csi" not in block
    paths = rp.write(results, n_boot=100)
    for name in ("findings_csi", "findings_phase_bits", "findings_ris_size"):
        assert len(read_table(paths[name], FINDINGS_TABLES[name])) > 0
    assert "findings_jammer_motion" not in paths
