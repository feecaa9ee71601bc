"""The reward ablation's tables (``risjam.stats.ablation``), on the committed learner-ablation runs: every column
recomputed here from the run's own files, the summary's CIs against scipy."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import stats as sps

from risjam.errors import RisjamError
from risjam.stats import ablation

RUNS = Path(__file__).resolve().parents[1] / "results" / "sensitivity" / "learner" / "runs" / "td3-N20"
POINTS = [("paper", RUNS / "default"), ("clock", RUNS / "clock=true"), ("scaled", RUNS / "reward_scale=0.01")]
pytestmark = pytest.mark.skipif(not all((p / "test" / "DONE").is_file() for _, p in POINTS),
                                reason="the committed learner ablation is absent")


@pytest.fixture(scope="module")
def table() -> pd.DataFrame:
    return ablation.ablation_table(POINTS)


def test_rows_recomputed_from_the_run_files(table):
    for label, run in POINTS:
        ep = pd.read_csv(next((run / "test").glob("episodes.csv*")))
        st = pd.read_csv(next((run / "test").glob("steps.csv*")))
        sc = json.loads((run / "config.json").read_text())["scenario"]
        jam = np.asarray(sc["q_jammer"], float)[:2]
        ep = ep[np.isclose(ep.jammer_x, jam[0]) & np.isclose(ep.jammer_y, jam[1])]
        st = st[np.isclose(st.jammer_x, jam[0]) & np.isclose(st.jammer_y, jam[1])]
        mine = table[table.point == label]
        assert len(mine) == ep.groupby(["seed", "duration_s"]).ngroups
        for r in mine.itertuples(index=False):
            e = ep[(ep.seed == r.seed) & (ep.duration_s == r.duration_s)]
            assert r.rate == pytest.approx(e.mean_rate.mean(), rel=1e-12)
            assert r.reached == pytest.approx((e.final_distance <= sc["goal_radius_m"]).mean())
            assert r.median_distance_m == pytest.approx(np.median(e.final_distance), rel=1e-12)
            s = st[(st.seed == r.seed) & (st.duration_s == r.duration_s)]
            closest_bs = min(np.sqrt((x - sc["q_bs"][0]) ** 2 + (y - sc["q_bs"][1]) ** 2 + (z - sc["q_bs"][2]) ** 2)
                             for x, y, z in zip(s.x, s.y, s.z))
            assert r.closest_bs_m == pytest.approx(closest_bs, rel=1e-12)
            assert r.min_altitude_m == pytest.approx(s.z.min())


def test_summary_cis_are_welch_and_one_sample_t(table):
    summary = ablation.ablation_summary(table)
    for r in summary.itertuples(index=False):
        x = table[(table.point == r.point) & (table.duration_s == r.duration_s)].sort_values("seed").rate.to_numpy()
        ci = sps.ttest_1samp(x, 0.0).confidence_interval(0.95)
        assert (r.rate_lo, r.rate_hi) == pytest.approx((ci.low, ci.high), rel=1e-9)
        if r.point == "paper":
            assert r.verdict == "reference" and np.isnan(r.vs_paper)
            continue
        ref = table[(table.point == "paper") & (table.duration_s == r.duration_s)].sort_values("seed").rate.to_numpy()
        w = sps.ttest_ind(x, ref, equal_var=False)
        wci = w.confidence_interval(0.95)
        assert r.vs_paper == pytest.approx(x.mean() - ref.mean(), rel=1e-12)
        assert (r.vs_paper_lo, r.vs_paper_hi, r.vs_paper_p) == pytest.approx((wci.low, wci.high, w.pvalue), rel=1e-9)
        assert r.verdict == ("higher" if wci.low > 0 else "lower" if wci.high < 0 else "inconclusive")


def test_a_point_that_differs_in_more_than_the_options_is_refused(tmp_path):
    other = tmp_path / "other"
    shutil.copytree(RUNS / "clock=true", other)
    cfg = json.loads((other / "config.json").read_text())
    cfg["scenario"]["zeta"] = 10.0
    (other / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(RisjamError, match="more than the learner options"):
        ablation.ablation_table([POINTS[0], ("other", other)])
    shutil.rmtree(other / "test")
    with pytest.raises(RisjamError, match="no complete test"):
        ablation.point_rows("other", other)


def test_summary_verdicts_on_constructed_points():
    """A point clearly above the paper's is "higher", one clearly below "lower", one on top of it "inconclusive"."""
    rows = []
    for label, shift in (("paper", 0.0), ("up", 0.5), ("down", -0.5), ("same", 0.001)):
        for seed, noise in enumerate((-0.02, 0.0, 0.03)):
            rows.append({"point": label, "seed": seed, "duration_s": 30.0, "rate": 1.5 + shift + noise,
                         "reached": 1.0, "closest_bs_m": 20.0, "closest_ris_m": 10.0, "frozen_share": 0.0})
    summary = ablation.ablation_summary(pd.DataFrame(rows)).set_index("point")
    assert summary.verdict.to_dict() == {"paper": "reference", "up": "higher", "down": "lower",
                                         "same": "inconclusive"}
    assert summary.vs_paper["up"] == pytest.approx(0.5) and summary.seeds_reaching["up"] == 3


def test_only_the_ablated_scenario_keys_may_differ():
    """The envelope pair may differ in envelope_rule and nothing else of the scenario."""
    config = json.loads((POINTS[0][1] / "config.json").read_text())
    project = json.loads(json.dumps(config))
    project["scenario"]["envelope_rule"] = "project"
    assert ablation._comparable(project) != ablation._comparable(config)
    assert ablation._comparable(project, ("envelope_rule",)) == ablation._comparable(config, ("envelope_rule",))
    other = json.loads(json.dumps(project))
    other["scenario"]["zeta"] = 2 * float(config["scenario"]["zeta"])
    assert ablation._comparable(other, ("envelope_rule",)) != ablation._comparable(config, ("envelope_rule",))


@pytest.mark.parametrize("where, points, keys", ablation.PAIRS, ids=[p[0] for p in ablation.PAIRS])
def test_each_committed_pair_is_its_runs_tables(where, points, keys):
    """A committed pair's ablation tables are what its two runs give now (stale tables fail), and the runs differ
    only in the learner options and the named scenario keys (ablation_table refuses anything else)."""
    from risjam.storage.schema import ABLATION, ABLATION_SUMMARY, read_table

    results = RUNS.parents[3]
    runs = [(label, results / rel) for label, rel in points]
    if not all((run / "test" / "DONE").is_file() for _, run in runs):
        pytest.skip(f"{where}: its runs are not committed")
    table = ablation.ablation_table(runs, keys)
    committed = read_table(results / where / "ablation.csv", ABLATION)
    pd.testing.assert_frame_equal(committed.reset_index(drop=True), table.reset_index(drop=True), check_dtype=False,
                                  rtol=1e-9)
    summary = read_table(results / where / "ablation_summary.csv", ABLATION_SUMMARY)
    pd.testing.assert_frame_equal(summary.reset_index(drop=True), ablation.ablation_summary(table), check_dtype=False,
                                  rtol=1e-9)
