"""The claims table is computed from CSV alone and its numbers are the plain statistics they claim to be."""

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from risjam.stats.measures import measure
from risjam.stats.report import to_markdown
from test_figures import make_results


@pytest.fixture(scope="module")
def results(tmp_path_factory) -> Path:
    return make_results(tmp_path_factory.mktemp("claims"))


def test_training_maxima_and_running_average(results):
    train = pd.read_csv(results / "train.csv")
    got = measure(results)["training"].set_index("system")
    for (algo, n), g in train.groupby(["algo", "n_elements"]):
        curve = g.groupby("episode").episode_reward.mean()
        row = got.loc[f"{algo} N={n}"]
        assert row.max_reward_episode == curve.idxmax()
        assert row.final_running_avg == pytest.approx(curve.mean())


def test_per_duration_uses_only_the_nominal_jammer(results):
    test = pd.read_csv(results / "test_episodes.csv")
    marks = pd.read_csv(results / "landmarks.csv").set_index("name")
    nominal = test[(test.jammer_x == marks.loc["jammer", "x"]) & (test.jammer_y == marks.loc["jammer", "y"])]
    per_t = measure(results)["per_duration"]
    row = per_t[(per_t.algo == "td3") & (per_t.n_elements == 20) & (per_t.duration_s == 30.0)].iloc[0]
    ref = nominal[(nominal.algo == "td3") & (nominal.n_elements == 20) & (nominal.duration_s == 30.0)]
    assert row.mean_rate == pytest.approx(ref.mean_rate.mean())
    assert row.runs == len(ref)


def test_trends_detect_monotone_data(results):
    trends = measure(results)["trends"].set_index("system")
    # the fixture's rate grows with T and distance shrinks with T (plus small noise)
    assert (trends.spearman_rate_vs_T > 0.8).all()
    assert (trends.spearman_distance_vs_T < -0.8).all()


def test_robustness_compares_moved_and_nominal_jammer(results):
    robust = measure(results)["robustness"]
    assert set(robust.nominal) == {True, False}
    moved = robust[~robust.nominal].set_index("system").mean_rate
    nominal = robust[robust.nominal].set_index("system").mean_rate
    assert (moved < nominal).all()  # the fixture penalises the moved jammer
    assert np.isfinite(robust.final_distance).all()
    assert "### robustness" in to_markdown(measure(results))


def test_seed_spread_is_mean_and_sd_over_per_seed_values(results):
    test = pd.read_csv(results / "test_episodes.csv")
    marks = pd.read_csv(results / "landmarks.csv").set_index("name")
    nominal = test[(test.jammer_x == marks.loc["jammer", "x"]) & (test.jammer_y == marks.loc["jammer", "y"])]
    spread = measure(results)["seeds"]
    g = spread[spread.system == "td3 N=20"].set_index("seed")
    ref = nominal[(nominal.algo == "td3") & (nominal.n_elements == 20) & (nominal.duration_s == 30.0)]
    per_seed = ref.groupby("seed").mean_rate.mean()
    assert len(per_seed) == 2  # the fixture trains two seeds
    for seed, val in per_seed.items():
        assert g.loc[str(seed), "mean_rate"] == pytest.approx(val)
    assert g.loc["mean", "mean_rate"] == pytest.approx(per_seed.mean())
    assert g.loc["sd", "mean_rate"] == pytest.approx(per_seed.std(ddof=1))
    single = pd.read_csv(results / "train.csv")
    single = single[single.seed == 0]
    from risjam.stats.measures import seed_spread
    assert seed_spread(single, nominal).empty  # one seed: no spread to report


# ---------------------------------------------------------------------------------------------------------------------
# Statistics of the verdict tables, against brute force / closed forms
# ---------------------------------------------------------------------------------------------------------------------
from scipy import stats as sps  # noqa: E402

from risjam.stats import claims as cl  # noqa: E402
from risjam.stats import measures as ms
from risjam.stats import report as rp
from risjam.stats import statistics as sts
from risjam.storage.schema import (CLAIMS, CONVERGENCE, GOAL_REACH, LANDMARKS, OPTIMALITY_GAP, TEST_EPISODES,  # noqa: E402
                           read_table, write_table)


def _term(name, values, learned=True, weight=1.0, n_boot=2000):
    v = np.asarray(values, float)
    return sts.Term(name, weight, v, np.broadcast_to(v, (n_boot, v.size)), learned)


def test_probability_of_improvement_is_pair_counting():
    a, b = [1.0, 2.0, 3.0, 3.0], [0.5, 3.0, 4.0]
    count = 0.0
    for x in a:
        for y in b:
            count += 1.0 if x > y else 0.5 if x == y else 0.0
    assert sts.prob_improvement(a, b) == pytest.approx(count / (len(a) * len(b)))
    # the contrast version with two terms and direction +-1
    p = sts.p_contrast([_term("a", a), _term("b", b, weight=-1.0)], +1)
    assert p == pytest.approx(count / 12)
    assert sts.p_contrast([_term("a", a), _term("b", b, weight=-1.0)], -1) == pytest.approx(1 - count / 12)
    # four-term contrast: explicit enumeration of one seed per system
    w, x, y, z = [3.0, 1.0], [0.0, 2.0, 1.0], [1.0], [0.5, 0.0]
    tot = 0.0
    for i in w:
        for j in x:
            for k in y:
                for m in z:
                    d = (i - j) - (k - m)
                    tot += 1.0 if d > 0 else 0.5 if d == 0 else 0.0
    terms = [_term("w", w), _term("x", x, weight=-1.0), _term("y", y, weight=-1.0), _term("z", z)]
    assert sts.p_contrast(terms, +1) == pytest.approx(tot / 12)


def test_iqm_is_the_mean_of_the_middle_half():
    x = np.array([10.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, -40.0])
    assert sts.iqm(x) == pytest.approx(np.mean(np.sort(x)[2:6]))
    assert sts.iqm([1.0, 2.0, 9.0]) == pytest.approx(4.0)  # three seeds: nothing trimmed, IQM = mean
    for n in range(1, 12):
        v = np.random.default_rng(n).normal(size=n)
        assert sts.iqm(v) == pytest.approx(sps.trim_mean(v, 0.25))


def test_bootstrap_matches_scipy_percentile_one_stage():
    rng = np.random.default_rng(11)
    a, b = rng.normal(1.0, 1.0, 12), rng.normal(0.0, 2.0, 9)
    got = sts.contrast_stats([_term("a", a, n_boot=20000)], [_term("b", b, n_boot=20000)], +1, "scipy")
    ref = sps.bootstrap((a, b), lambda x, y, axis=-1: x.mean(axis) - y.mean(axis), n_resamples=20000,
                        method="percentile", random_state=np.random.default_rng(0)).confidence_interval
    assert got["diff"] == pytest.approx(a.mean() - b.mean())
    assert got["ci_lo"] == pytest.approx(ref.low, abs=0.06) and got["ci_hi"] == pytest.approx(ref.high, abs=0.06)


def test_bootstrap_ci_coverage_on_a_known_difference():
    """10 seeds per system, true difference 1: the nominal 95 % percentile CI covers it in >= 88 % of 200 trials
    (with 3 seeds the percentile bootstrap covers only ~78 %, 5 seeds ~88 %: documented in the module)."""
    rng = np.random.default_rng(5)
    hits = 0
    for r in range(200):
        a, b = rng.normal(1.0, 1.0, 10), rng.normal(0.0, 1.0, 10)
        st = sts.contrast_stats([_term("a", a, n_boot=500)], [_term("b", b, n_boot=500)], +1, f"cov{r}")
        hits += st["ci_lo"] <= 1.0 <= st["ci_hi"]
    assert 0.88 <= hits / 200 <= 0.99


def test_single_learned_seed_is_unbounded_and_references_are_constants():
    st = sts.contrast_stats([_term("a", [2.0])], [_term("b", [0.0, 0.1, 0.2])], +1, "one")
    assert st["ci_lo"] == -np.inf and st["ci_hi"] == np.inf and st["p_improve"] == 1.0
    assert sts.verdict(st["ci_lo"], st["ci_hi"], +1) == "Inconclusive"
    ref = sts.contrast_stats([_term("a", [0.0, 0.1, 0.2])], [_term("ref", [0.5], learned=False)], +1, "ref")
    assert ref["ci_hi"] < 0  # the non-learned system is a constant; only the learned seeds vary
    assert sts.verdict(ref["ci_lo"], ref["ci_hi"], +1) == "Contradicted"


@pytest.mark.parametrize("lo, hi, direction, want", [
    (0.1, 0.5, +1, "Reproduced"), (-0.5, -0.1, +1, "Contradicted"), (-0.1, 0.5, +1, "Inconclusive"),
    (-0.5, -0.1, -1, "Reproduced"), (0.1, 0.5, -1, "Contradicted"), (0.0, 0.5, +1, "Inconclusive"),
    (-np.inf, np.inf, +1, "Inconclusive"), (-np.inf, -1.0, -1, "Inconclusive"),
])
def test_verdict_rule(lo, hi, direction, want):
    assert sts.verdict(lo, hi, direction) == want
    assert "excludes 0 in the paper's direction" in cl.VERDICT_RULE


def _synthetic(tmp_path, seed_means: dict[tuple[str, int], list[float]], episodes=20, noise=0.05,
               durations=(5.0, 30.0, 40.0)):
    """A results directory whose per-seed test means are ``seed_means`` (rate, T-independent) + episode noise."""
    rng = np.random.default_rng(0)
    common = np.tile(rng.normal(0, noise, episodes), (len(durations), 1))  # the same fading per episode and T
    rows = []
    for (algo, n), means in seed_means.items():
        for seed, m in enumerate(means):
            for j, T in enumerate(durations):
                for e in range(episodes):
                    rate = m + 0.01 * T + common[j, e]
                    dist = max(0.0, 100 - m * 10 + common[j, e])
                    rows.append((algo, n, seed, T, -25.0, -25.0, True, e, rate, rate * 300, dist, int(dist <= 10)))
    tmp_path.mkdir(parents=True, exist_ok=True)
    write_table(pd.DataFrame(rows, columns=list(TEST_EPISODES.columns)), tmp_path / "test_episodes.csv",
                TEST_EPISODES)
    lm = pd.DataFrame([("start", -200, -100, 5), ("goal", 100, 60, 50), ("bs", 0, 0, 0), ("jammer", -25, -25, 0),
                       ("ris", 50, 50, 30)], columns=list(LANDMARKS.columns))
    write_table(lm, tmp_path / "landmarks.csv", LANDMARKS)
    return tmp_path


def test_verdicts_on_constructed_results(tmp_path):
    means = {("td3", 20): [3.0, 3.2, 3.1, 2.9, 3.3], ("baseline1", 0): [2.0, 2.1, 1.9, 2.2, 2.0],
             ("ddpg", 20): [3.5, 3.6, 3.4, 3.7, 3.5], ("baseline2", 20): [3.0, 2.0, 4.0, 2.5, 3.5],
             ("td3", 40): [5.0], ("straight-cophase", 20): [2.5]}
    out = cl.compute(_synthetic(tmp_path / "r", means), n_boot=1000)
    table = out["claims"].set_index("claim_id")
    write_table(out["claims"], tmp_path / "claims.csv", CLAIMS)  # the schema accepts it (inf CIs included)
    assert table.loc["ris-rate-td3-20-30", "verdict"] == "Reproduced"  # 3.1 vs 2.04, seeds well apart
    assert table.loc["ris-rate-td3-20-30", "p_improve"] == 1.0
    assert table.loc["ris-rate-td3-20-30", "diff"] == pytest.approx(np.mean(means["td3", 20]) -
                                                                    np.mean(means["baseline1", 0]), abs=1e-9)
    assert table.loc["td3-ddpg-rate-N20-30", "verdict"] == "Contradicted"  # DDPG is ahead here
    assert table.loc["baseline2-rate-td3-20-30", "verdict"] == "Inconclusive"  # Baseline 2's seeds straddle TD3's
    assert table.loc["ris-rate-td3-40-30", "verdict"] == "Inconclusive"  # one seed
    assert np.isinf(table.loc["ris-rate-td3-40-30", "ci_hi"])
    assert table.loc["ris-distance-td3-20-30", "verdict"] == "Reproduced"  # closer than Baseline 1
    assert table.loc["ris-distance-td3-20-30", "paper_direction"] == "<"
    # the slope of a T-independent mean + 0.01 T is 0.01 for every seed: the rate "increases with T"
    assert table.loc["trend-rate-td3-20", "diff"] == pytest.approx(0.01, abs=1e-9)
    assert table.loc["trend-rate-td3-20", "verdict"] == "Reproduced"
    # claims without data are listed, not silently dropped
    skipped = {c.claim_id for c, _ in out["skipped"]}
    assert "td3-ddpg-rate-N40-30" in skipped and "training-td3-baseline1" in skipped
    # reference comparisons: every learned system against the co-phased straight flight
    ref = out["claims"][out["claims"].group == "reference"]
    assert set(ref.system_b) == {"straight-cophase N=20"}
    assert set(ref.verdict) <= {"Better", "Worse", "Inconclusive"}
    assert ref.set_index("claim_id").loc["vs-cophase-td3N20-mean_rate-30", "verdict"] == "Better"
    md = rp.claims_markdown(out)
    assert cl.VERDICT_RULE in md and "unbounded (1 seed)" in md and "Not evaluated" in md


def test_episode_stage_is_paired_across_systems(tmp_path):
    """Two non-learned systems flying the same episodes with a constant offset: paired resampling gives a zero-width
    CI of the difference (independent resampling would not)."""
    scores = ms.system_scores(pd.concat([
        pd.DataFrame({"algo": algo, "n_elements": 20, "seed": 0, "duration_s": 30.0, "jammer_x": -25.0,
                      "jammer_y": -25.0, "episode": np.arange(50),
                      "mean_rate": np.random.default_rng(1).normal(0, 1, 50) + off, "sum_rate": 0.0,
                      "final_distance": 1.0, "reached": 1})
        for algo, off in (("straight", 0.0), ("straight-cophase", 0.3))]), n_boot=500)
    a = ms.test_term(scores["straight-cophase N=20"], "mean_rate", 30.0, [30.0])
    b = ms.test_term(scores["straight N=20"], "mean_rate", 30.0, [30.0])
    st = sts.contrast_stats([a], [b], +1, "paired")
    assert st["ci_lo"] == pytest.approx(0.3) and st["ci_hi"] == pytest.approx(0.3)
    assert np.std(a.replicates) > 0.05  # each system alone does vary over the resampled episodes


def test_goal_reach_and_convergence_tables(results, tmp_path):
    out = cl.compute(results, n_boot=500)
    reach = out["goal_reach"].set_index("system")
    test = pd.read_csv(results / "test_episodes.csv")
    t30 = test[(test.duration_s == 30.0) & (test.jammer_x == -25.0)]
    for (algo, n), g in t30.groupby(["algo", "n_elements"]):
        per_seed = g.groupby("seed").reached.mean()
        row = reach.loc[f"{algo} N={n}"]
        assert row.reached == pytest.approx(per_seed.mean()) and row.seeds == 2
        assert row.seed_min == pytest.approx(per_seed.min()) and 0 <= row.ci_lo <= row.reached <= row.ci_hi <= 1
    from risjam.stats.statistics import convergence_stats

    conv = out["convergence"]
    train = pd.read_csv(results / "train.csv")
    g = train[(train.algo == "td3") & (train.n_elements == 20) & (train.seed == 1)].sort_values("episode")
    row = conv[(conv.algo == "td3") & (conv.n_elements == 20) & (conv.seed == 1)].iloc[0]
    want = convergence_stats(g.episode.to_numpy(), g.episode_reward.to_numpy())
    assert {k: row[k] for k in want} == pytest.approx(want)


def test_write_and_command_line(results, tmp_path, capsys):
    paths = rp.write(results, tmp_path / "a", n_boot=300)
    read_table(paths["claims"], CLAIMS)
    read_table(paths["goal_reach"], GOAL_REACH)
    read_table(paths["convergence"], CONVERGENCE)
    rp.main(["--results", str(results), "--out", str(tmp_path / "b")])
    printed = capsys.readouterr().out
    assert "Verdict rule" in printed and (tmp_path / "b" / "claims.md").read_text() in printed
    a = pd.read_csv(tmp_path / "b" / "claims.csv")
    assert len(a) == len(pd.read_csv(paths["claims"]))
    with pytest.raises(SystemExit):
        rp.main(["--results", str(tmp_path / "nowhere")])


def test_optimality_gap_is_the_ratio_to_the_planner(tmp_path):
    """The fraction is the ratio of plain means; a non-learned system flying the planner's episodes at exactly half
    its rate has the zero-width CI [0.5, 0.5] (the episode stage is paired with the planner's); one learned seed is
    unbounded; without the planner the table is empty."""
    rng = np.random.default_rng(3)
    planner = rng.uniform(4.0, 8.0, 40)
    rows = []
    for algo, n, seed, rate in [("baseline3", 20, 0, planner), ("straight-cophase", 20, 0, 0.5 * planner),
                                *[("td3", 20, s, planner * f) for s, f in enumerate([0.2, 0.3, 0.25, 0.4, 0.35])],
                                ("td3", 40, 0, 0.3 * planner)]:
        for e, r in enumerate(rate):
            rows.append((algo, n, seed, 30.0, -25.0, -25.0, True, e, r, r * 300, 5.0 if seed else 50.0,
                         int(seed > 0)))
    df = pd.DataFrame(rows, columns=list(TEST_EPISODES.columns))
    gap = ms.optimality_gap(ms.system_scores(df, n_boot=1000)).set_index("system")
    assert "baseline3 N=20" not in gap.index
    assert gap.loc["straight-cophase N=20", "fraction"] == pytest.approx(0.5)
    assert gap.loc["straight-cophase N=20", ["ci_lo", "ci_hi"]].tolist() == pytest.approx([0.5, 0.5])
    td3 = df[(df.algo == "td3") & (df.n_elements == 20)]
    want = td3.mean_rate.mean() / planner.mean()
    row = gap.loc["td3 N=20"]
    assert row.fraction == pytest.approx(want) and row.seeds == 5
    assert row.seed_min == pytest.approx(0.2) and row.seed_max == pytest.approx(0.4)
    assert 0.2 < row.ci_lo < want < row.ci_hi < 0.4
    assert row.reached == pytest.approx(td3.reached.mean())
    assert np.isinf(gap.loc["td3 N=40", "ci_lo"]) and gap.loc["td3 N=40", "fraction"] == pytest.approx(0.3)
    assert ms.optimality_gap(ms.system_scores(df[df.algo != "baseline3"], n_boot=100)).empty
    md = rp.claims_markdown({"claims": pd.DataFrame(columns=cl.CLAIM_COLUMNS), "goal_reach": pd.DataFrame(),
                             "optimality_gap": gap.reset_index(), "convergence": pd.DataFrame()})
    assert "Optimality gap" in md and "| td3 N=20 | 5 |" in md
    read_table(write_table(gap.reset_index(), tmp_path / "gap.csv", OPTIMALITY_GAP), OPTIMALITY_GAP)


def test_report_splice_replaces_only_the_generated_section(results, tmp_path, capsys):
    from risjam.errors import RisjamError

    report = tmp_path / "REPORT.md"
    hand = "# Report\n\nprose before\n\n"
    report.write_text(hand + rp.REPORT_BEGIN + "\nstale table\n" + rp.REPORT_END + "\n\nprose after\n")
    block = rp.report_block(results, n_boot=200)
    assert cl.VERDICT_RULE in block and "### per_duration" in block
    rp.splice_report(report, block)
    text = report.read_text()
    assert text.startswith(hand + rp.REPORT_BEGIN) and text.endswith(rp.REPORT_END + "\n\nprose after\n")
    assert "stale" not in text and rp.generated_section(report) == block.strip("\n")
    rp.splice_report(report, block)
    assert report.read_text() == text  # idempotent
    bare = tmp_path / "bare.md"
    bare.write_text("no markers\n")
    with pytest.raises(RisjamError, match="has no generated section"):
        rp.splice_report(bare, block)
    assert bare.read_text() == "no markers\n"
    rp.main(["--results", str(results), "--out", str(tmp_path / "c"), "--report", str(report)])
    assert rp.generated_section(report) == rp.report_block(results).strip("\n")
    with pytest.raises(SystemExit):
        rp.main(["--results", str(results), "--out", str(tmp_path / "c"), "--report", str(bare)])
    assert "has no generated section" in capsys.readouterr().err


@pytest.fixture(scope="module")
def long_results(tmp_path_factory) -> Path:
    return make_results(tmp_path_factory.mktemp("claims_long"), train_episodes=250)


def test_last_100_episodes_are_exactly_the_last_100(long_results):
    """"last 100" (the training table and the seed spread) averages episodes E-99..E: 100 of them, not 101."""
    from risjam.storage.schema import TRAIN, read_table

    train = read_table(long_results / "train.csv", TRAIN)
    assert train.episode.max() == 250
    m = measure(long_results)
    got, spread = m["training"].set_index("system"), m["seeds"]
    for (algo, n), g in train.groupby(["algo", "n_elements"]):
        last = g[g.episode.isin(range(151, 251))]
        assert last.episode.nunique() == 100
        row = got.loc[f"{algo} N={n}"]
        assert row.last100_reward == pytest.approx(last.episode_reward.mean(), rel=1e-12)
        assert row.last100_final_distance == pytest.approx(last.final_distance.mean(), rel=1e-12)
        per_seed = spread[spread.system == f"{algo} N={n}"].set_index("seed")
        for seed, gs in last.groupby("seed"):
            assert per_seed.loc[str(seed), "last100_reward"] == pytest.approx(gs.episode_reward.mean(), rel=1e-12)


def test_far_field_distance_closed_form():
    """2D²/λ with D the diagonal of an (n_x λ/2) × (n_y λ/2) aperture: 5 × 4 -> (2.5² + 2²) · 2 = 20.5 λ, 5 × 8 ->
    44.5 λ; λ from (λ/4π)² = ρ = 1e-3 -> 0.3974 m, i.e. c / 754.4 MHz."""
    wl, m = rp.far_field_distance_m(5, 4, 0.5, -30.0)
    assert wl == pytest.approx(20.5, rel=1e-12) and m == pytest.approx(20.5 * 299.792458e6 / 754.4e6, rel=1e-4)
    assert rp.far_field_distance_m(5, 8, 0.5, -30.0)[0] == pytest.approx(44.5, rel=1e-12)
    assert "20.5 λ = 8.1 m for N = 20" in rp.far_field_text() and "44.5 λ = 17.7 m for N = 40" in rp.far_field_text()


def test_of_seeds_selects_rows_by_system_and_seed_like_a_loop():
    from risjam.stats.measures import of_seeds

    rng = np.random.default_rng(3)
    df = pd.DataFrame({"algo": rng.choice(["td3", "ddpg"], 200), "n_elements": rng.choice([20, 40], 200),
                       "seed": rng.integers(0, 6, 200)})
    keys = pd.DataFrame({"algo": ["td3", "td3", "ddpg"], "n_elements": [20, 20, 40], "seed": [1, 1, 4]})
    want = {("td3", 20, 1), ("ddpg", 40, 4)}
    loop = np.array([(r.algo, r.n_elements, r.seed) in want for r in df.itertuples()])
    assert loop.any() and not loop.all()
    np.testing.assert_array_equal(of_seeds(df, keys), loop)
    np.testing.assert_array_equal(of_seeds(df, want), loop)  # tuples serve as well as a frame
    np.testing.assert_array_equal(of_seeds(df.astype({"n_elements": float}), want), loop)  # a float-read column too
