"""Every confidence interval the package reports is 95 % two-sided (2.5 % / 97.5 %), checked against quantiles and
t quantiles written out here (np.quantile, scipy.stats.t), at the functions and at the call sites that feed tables
and figures.  ``figures/data.py``'s bootstrap bands: tests/test_figures.py::test_bootstrap_bands_and_cis_are_95_percent.
"""

from __future__ import annotations

import zlib

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from risjam.stats import measures as ms
from risjam.stats import statistics as sts
from risjam.stats import findings as fd
from risjam.orchestration import sweep as sw
from risjam.storage.schema import BEYOND_CSI, TEST_EPISODES
from test_findings import _outcomes, _write
from test_sweep import _synthetic

LEVELS = [0.025, 0.975]


# --------------------------------------------------------------------------------------- claims: percentile bootstrap
def test_percentile_ci_is_the_2_5_and_97_5_percent_quantiles():
    x = np.random.default_rng(0).normal(size=4001)
    assert sts.percentile_ci(x) == pytest.approx(tuple(np.quantile(x, LEVELS)), rel=0, abs=0)
    assert sts.CI_LEVEL == 0.95


@pytest.fixture
def recorded_cis(monkeypatch):
    """Every call of statistics.percentile_ci: (replicates, level passed or None, result)."""
    calls = []
    original = sts.percentile_ci

    def recorder(replicates, *args, **kwargs):
        out = original(replicates, *args, **kwargs)
        calls.append((np.array(replicates, copy=True), out))
        return out

    monkeypatch.setattr(sts, "percentile_ci", recorder)  # contrast_stats
    monkeypatch.setattr(ms, "percentile_ci", recorder)  # optimality_gap
    return calls


def _episodes(systems: dict[tuple[str, int], np.ndarray]) -> pd.DataFrame:
    """Nominal test episodes at T = 30 s: systems (algo, N) -> rates (seeds, episodes)."""
    rows = []
    for (algo, n), rates in systems.items():
        for seed, per_ep in enumerate(rates):
            for e, r in enumerate(per_ep):
                rows.append((algo, n, seed, 30.0, -25.0, -25.0, True, e, r, 300 * r, 5.0 if r > 3 else 50.0,
                             int(r > 3)))
    return pd.DataFrame(rows, columns=list(TEST_EPISODES.columns))


def test_contrast_goal_reach_and_optimality_gap_cis_are_95_percent(recorded_cis):
    """contrast_stats (claims, compare, findings' differences), goal_reach and optimality_gap: each table's CI is
    the 2.5 / 97.5 % quantiles of its bootstrap replicates, recomputed here from the replicates each call received."""
    rng = np.random.default_rng(4)
    planner = rng.uniform(4.0, 8.0, 25)
    scores = ms.system_scores(_episodes({
        ("baseline3", 20): planner[None, :],
        ("td3", 20): planner * rng.uniform(0.3, 0.7, (4, 1)) + rng.normal(0, 0.3, (4, 25)),
        ("ddpg", 20): planner * rng.uniform(0.2, 0.6, (3, 1)) + rng.normal(0, 0.3, (3, 25)),
    }), n_boot=500)
    # contrast_stats, checked also against its replicates rebuilt with the documented generator
    a, b = (ms.test_term(scores[k], "mean_rate", 30.0, [30.0]) for k in ("td3 N=20", "ddpg N=20"))
    st = sts.contrast_stats([a], [b], +1, "levels")
    boot = sts.bootstrap_side([a, sts.Term(b.system, -b.weight, b.point, b.replicates, b.learned)], 500,
                             np.random.default_rng([sts.BOOT_SEED, zlib.crc32(b"levels")]))
    assert (st["ci_lo"], st["ci_hi"]) == pytest.approx(tuple(np.quantile(boot, LEVELS)), rel=1e-12)
    reach = ms.goal_reach(scores).set_index("system")
    gap = ms.optimality_gap(scores).set_index("system")
    assert len(recorded_cis) == 1 + 3 + 2  # the contrast, goal_reach of 3 systems, the gap of 2
    for replicates, (lo, hi) in recorded_cis:
        assert (lo, hi) == pytest.approx(tuple(np.quantile(replicates, LEVELS)), rel=1e-12)
        # the level matters here: a 90 % interval would be visibly narrower
        assert np.quantile(replicates, 0.05) > lo or np.ptp(replicates) == 0
    fed = [r for _, r in recorded_cis]
    assert (st["ci_lo"], st["ci_hi"]) == pytest.approx(fed[0])
    for name, (lo, hi) in zip(reach.index, fed[1:4]):
        assert reach.loc[name, "ci_lo"] == pytest.approx(max(0.0, lo)) and reach.loc[name, "ci_hi"] == pytest.approx(
            min(1.0, hi))
    for name, (lo, hi) in zip(gap.index, fed[4:]):
        assert (gap.loc[name, "ci_lo"], gap.loc[name, "ci_hi"]) == pytest.approx((lo, hi))


# ------------------------------------------------------------------------------------ findings: crossover order stats
def test_csi_crossover_ci_is_the_2_5_and_97_5_percent_order_statistics(tmp_path, monkeypatch):
    """The crossover CI is the inverted-CDF 2.5 / 97.5 % quantile of the crossover replicates, each replicate
    recorded here as ``_crossing`` computes it (n_boot replicates, then the point estimate)."""
    rng = np.random.default_rng(2)
    levels, episodes = np.arange(-30.0, 1.0, 5.0), 20
    b2 = [5.0 - 0.1 * (levels[:, None] + 30) + rng.normal(0, 0.3) + rng.normal(0, 0.6, (levels.size, episodes))
          for _ in range(3)]
    csi = _write([{"algo": "baseline2", "n_elements": 20, "seed": s, "duration_s": 30.0, "impairment": "nmse_db",
                   "level": lv, **_outcomes(b2[s][i])} for s in range(3) for i, lv in enumerate(levels)],
                 tmp_path / "csi.csv", BEYOND_CSI)
    free = 3.6 + rng.normal(0, 0.3, (3, 1)) + rng.normal(0, 0.6, (3, episodes))
    test = _episodes({("td3", 20): free})
    seen = []
    original = fd._crossing

    def recorder(x, y, level):
        out = original(x, y, level)
        seen.append(out)
        return out

    monkeypatch.setattr(fd, "_crossing", recorder)
    n_boot = 2000  # the committed findings' n_boot: 0.025 x 2000 = 50 lies on a step of the empirical CDF, where
    # (1 - 0.95) / 2 = 0.025000000000000022 would take the 51st order statistic instead of the 50th
    row = fd.csi_crossovers(csi, test, n_boot=n_boot).iloc[0]
    assert len(seen) == n_boot + 1 and row.crossover == seen[-1]
    boot = np.array(seen[:n_boot])
    want = np.quantile(boot, LEVELS, method="inverted_cdf")
    assert [row.ci_lo, row.ci_hi] == pytest.approx(list(want), rel=1e-12)
    assert np.isfinite(want).all() and np.quantile(boot, 0.05, method="inverted_cdf") > want[0]
    srt = np.sort(boot)
    assert row.ci_lo == srt[49] and row.ci_hi == srt[1949]  # the 50th and 1950th of 2000, by hand


def test_tail_probability_is_exact():
    """0.025 and 0.975 exactly (not 0.025000000000000022), so inverted_cdf quantiles of 2000 replicates take the 50th
    order statistic."""
    from risjam.stats.statistics import tail_probability

    assert tail_probability(0.95) == 0.025 and 1 - tail_probability(0.95) == 0.975 and tail_probability(0.9) == 0.05
    x = np.arange(1.0, 2001.0)
    assert np.quantile(x, tail_probability(), method="inverted_cdf") == 50.0


# ---------------------------------------------------------------------------- sweep: Student-t and Welch t intervals
def test_seed_ci_is_the_95_percent_t_interval():
    from risjam.figures.sensitivity import seed_ci

    v = np.array([3.0, 1.0, 4.5, 2.0])
    m, lo, hi = seed_ci(v)
    want = stats.t.interval(0.95, v.size - 1, loc=v.mean(), scale=stats.sem(v))
    assert m == pytest.approx(v.mean()) and (lo, hi) == pytest.approx(want, rel=1e-12)


def test_sensitivity_figure_draws_95_percent_t_intervals():
    """The error bars drawn (the figure's own segments) are mean ± t_{0.975, S-1} s / sqrt(S) over seeds."""
    from risjam.figures.sensitivity import sensitivity

    rates = [1.0, 2.5, 1.5]
    df = _synthetic(["1", "3"], [[5.0, 9.0, 30.0], [2.0, 4.0, 3.0]], rates=rates)
    fig = sensitivity(df)
    bars = fig.axes[0].containers[0]
    segments = bars.lines[2][0].get_segments()
    v = np.array(rates)
    half = stats.t.ppf(0.975, v.size - 1) * v.std(ddof=1) / np.sqrt(v.size)
    for seg in segments:
        assert seg[0][1] == pytest.approx(v.mean() - half) and seg[1][1] == pytest.approx(v.mean() + half)
    dist = fig.axes[1].containers[0].lines[2][0].get_segments()[0]
    d = np.array([5.0, 9.0, 30.0])
    half_d = stats.t.ppf(0.975, 2) * d.std(ddof=1) / np.sqrt(3)
    assert [dist[0][1], dist[1][1]] == pytest.approx([d.mean() - half_d, d.mean() + half_d])


def test_choice_effects_are_95_percent_welch_intervals_also_in_the_printed_table(monkeypatch, capsys):
    """choice_effects' default and the table ``python -m risjam.orchestration.sweep`` prints (its call site)."""
    base = _synthetic(["bs"], [[10, 20, 30]], rates=[1.0, 2.0, 3.0], key="ju_rician")
    alt = _synthetic(["jammer"], [[40, 50, 90]], rates=[2.0, 2.5, 4.5], key="ju_rician").assign(varied="ju_rician")
    df = pd.concat([base, alt], ignore_index=True)
    x, y = np.array([2.0, 2.5, 4.5]), np.array([1.0, 2.0, 3.0])
    vx, vy = x.var(ddof=1) / 3, y.var(ddof=1) / 3
    dof = (vx + vy) ** 2 / (vx**2 / 2 + vy**2 / 2)
    half = stats.t.ppf(0.975, dof) * np.sqrt(vx + vy)
    want = (x.mean() - y.mean() - half, x.mean() - y.mean() + half)
    eff = sw.choice_effects(df).iloc[0]
    assert (eff.d_rate_lo, eff.d_rate_hi) == pytest.approx(want, rel=1e-12)
    printed = []
    original = sw.choice_effects
    monkeypatch.setattr(sw, "read_sweep", lambda path: df)
    monkeypatch.setattr(sw, "choice_effects", lambda *a, **k: printed.append(original(*a, **k)) or printed[-1])
    sw._main(["unused-dir"])
    assert len(printed) == 1
    row = printed[0].iloc[0]
    assert (row.d_rate_lo, row.d_rate_hi) == pytest.approx(want, rel=1e-12)
    assert f"{want[0]:.2f}" in capsys.readouterr().out
