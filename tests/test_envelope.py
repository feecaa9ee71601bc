"""The reproduction under envelope_rule = "project" against the committed one (risjam.stats.envelope): both trees on
the same seeds, each contrast checked against scipy's Welch test and against the claims of a tree cut to those seeds
by hand; the committed tables are what the trees give now."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from test_gather import fake_run

from risjam.errors import RisjamError
from risjam.stats import envelope as E
from risjam.storage import gather as G
from risjam.storage.schema import (COLLAPSE, COLLAPSE_DIAGNOSIS, ENVELOPE_CLAIMS, ENVELOPE_SYSTEMS, TEST_EPISODES, TEST_STEPS, TRAIN, has_table, read_table,
                                   write_table)

ROOT = Path(__file__).resolve().parents[1]


def _tree(root: Path, seeds, rule: str, shift: float) -> Path:
    """A results tree of td3 N=20 and baseline1 at ``seeds`` under ``rule``; seed s of td3 rates + shift + 0.1 s, of
    baseline1 + 0.03 s (seed spreads of their own, so Welch has a variance)."""
    for algo, n, per_seed in (("td3", 20, 0.1), ("baseline1", 0, 0.03)):
        run = fake_run(root / "runs", algo, n, seeds=seeds)
        config = json.loads((run / "config.json").read_text())
        config["profile"]["seeds"] = list(seeds)
        config["scenario"]["envelope_rule"] = rule
        (run / "config.json").write_text(json.dumps(config))
        eps = read_table(run / "test" / "episodes.csv", TEST_EPISODES)
        eps["mean_rate"] += per_seed * eps.seed + (shift if algo == "td3" else 0.0)
        eps["final_distance"] += 7.0 * eps.seed * (algo == "td3")
        write_table(eps, run / "test" / "episodes.csv", TEST_EPISODES)
        steps = read_table(run / "test" / "steps.csv", TEST_STEPS)  # the flights behind the returns, likewise
        steps["rate"] += per_seed * steps.seed + (shift if algo == "td3" else 0.0)
        steps["distance_to_goal"] += 3.0 * steps.seed * (algo == "td3")
        write_table(steps, run / "test" / "steps.csv", TEST_STEPS)
        (run / "test" / "DONE").write_text("")
    G.write_index(root, G.gather([root / "runs"]))
    return root


@pytest.fixture()
def trees(tmp_path) -> tuple[Path, Path]:
    results = _tree(tmp_path / "results", (0, 1, 2, 3, 4), "scale", 0.0)
    project = _tree(results / E.PROJECT_DIR, (0, 1, 2), "project", 0.5)
    return results, project


def _seed_means(tree: Path, algo: str, metric: str, seeds) -> np.ndarray:
    eps = G.gathered_table(tree, "test_episodes")
    at = eps[(eps.algo == algo) & np.isclose(eps.duration_s, 30.0) & eps.nominal & eps.seed.isin(list(seeds))]
    return at.groupby("seed")[metric].mean().to_numpy()


def test_systems_compare_the_same_seeds_by_welch(trees):
    """project − scale per system equals scipy's Welch test on the per-seed means of seeds 0-2 of both trees.  Bugs
    caught: the committed tree's seeds 3-4 kept (its mean moves by 0.15), a paired or pooled-variance CI."""
    results, project = trees
    df = E.compute(results)["systems"].set_index(["algo", "metric"])
    assert set(df.index.get_level_values(0)) == {"td3", "baseline1"}
    for algo in ("td3", "baseline1"):
        for metric in ("mean_rate", "final_distance"):
            p, s = _seed_means(project, algo, metric, (0, 1, 2)), _seed_means(results, algo, metric, (0, 1, 2))
            r = df.loc[(algo, metric)]
            assert r.seeds == 3
            np.testing.assert_allclose([r.project, r.scale, r["diff"]], [p.mean(), s.mean(), p.mean() - s.mean()],
                                       rtol=1e-12, atol=1e-12)
            if algo == "td3":  # baseline1: the same per-seed values in both trees, a zero-width CI
                ci = stats.ttest_ind(p, s, equal_var=False).confidence_interval(0.95)
                np.testing.assert_allclose([r.ci_lo, r.ci_hi], [ci.low, ci.high], rtol=1e-9)
    rate = df.loc[("td3", "mean_rate")]
    assert rate["diff"] == pytest.approx(0.5) and rate.verdict == "Higher"
    assert df.loc[("baseline1", "mean_rate")].verdict == "Inconclusive"  # the same rates under both rules


def test_claims_are_those_of_the_committed_tree_cut_to_the_project_seeds(trees, tmp_path):
    """diff_scale equals the claims of a copy of the committed tree whose runs hold seeds 0-2 only (test and training
    tables cut by hand); diff_project equals the project tree's own claims.  Bug caught: the training claims
    decided on all five committed seeds."""
    from risjam.stats.claims import compute as claims

    results, project = trees
    got = E.compute(results, n_boot=200)["claims"].set_index("claim_id")  # n_boot: the bootstrap columns only
    cut = tmp_path / "cut"
    shutil.copytree(results, cut, ignore=shutil.ignore_patterns(E.PROJECT_DIR))
    for run in (cut / "runs").iterdir():
        eps = read_table(run / "test" / "episodes.csv", TEST_EPISODES)
        write_table(eps[eps.seed <= 2], run / "test" / "episodes.csv", TEST_EPISODES)
        train = read_table(run / "train.csv", TRAIN)
        write_table(train[train.seed <= 2], run / "train.csv", TRAIN)
    want_s, want_p = (claims(d, n_boot=200)["claims"].set_index("claim_id") for d in (cut, project))
    assert len(got) and got.index.isin(want_s.index).all() and set(got.index) == set(want_p.index)
    np.testing.assert_allclose(got.diff_scale, want_s.loc[got.index, "diff"], rtol=1e-12)
    np.testing.assert_allclose(got.diff_project, want_p.loc[got.index, "diff"], rtol=1e-12)
    assert (got.verdict_project == want_p.loc[got.index, "verdict"]).all()
    assert (got.moved == (got.verdict_scale != got.verdict_project)).all()
    assert got.loc["ris-rate-td3-20-30", "diff_project"] - got.loc["ris-rate-td3-20-30", "diff_scale"] == \
        pytest.approx(0.5)


def _loop_return(tree: Path, algo: str, seed: int, gamma: float, run_dir: Path | None = None) -> float:
    """Σ_t γ^(t-1) (R_t + ζ (d_(t-1) - d_t)) from q_0 by a plain loop over one seed's nominal flights at T = 30 s,
    averaged over its episodes (eq-reward; d_0 and ζ from the run's scenario); ``run_dir``: a run outside the index."""
    from risjam.scenario import scenario_from_record

    if run_dir is None:
        config = next(r for r in G.indexed_runs(tree) if r.config["algo"] == algo).config
        steps = G.gathered_table(tree, "test_steps")
    else:
        config = json.loads((run_dir / "config.json").read_text())
        steps = read_table(run_dir / "test" / "steps.csv", TEST_STEPS)
    sc = scenario_from_record(config["scenario"])
    at = steps[(steps.algo == algo) & (steps.seed == seed) & np.isclose(steps.duration_s, 30.0) & steps.nominal]
    out = []
    for _, flight in at.groupby("episode"):
        d_prev, total = float(np.linalg.norm(sc.q_start - sc.q_goal)), 0.0
        for k, row in enumerate(flight.sort_values("t").itertuples()):
            total += gamma ** k * (row.rate + sc.zeta * (d_prev - row.distance_to_goal))
            d_prev = row.distance_to_goal
        out.append(total)
    return float(np.mean(out))


def test_a_learners_return_compares_the_same_seeds_by_welch(trees):
    """The return rows equal scipy's Welch test on per-seed returns that a plain loop over the test steps of seeds
    0-2 computes, at γ = 0.99 and 1.  Bugs caught: the committed tree's seeds 3-4 kept, the undiscounted return for
    the discounted one."""
    results, project = trees
    df = E.compute(results)["systems"].set_index(["algo", "metric"])
    for algo in ("td3", "baseline1"):
        for metric, gamma in (("return", 0.99), ("return_undiscounted", 1.0)):
            p, s = ([_loop_return(t, algo, k, gamma) for k in (0, 1, 2)] for t in (project, results))
            r = df.loc[(algo, metric)]
            np.testing.assert_allclose([r.project, r.scale], [np.mean(p), np.mean(s)], rtol=1e-9)
            ci = stats.ttest_ind(p, s, equal_var=False).confidence_interval(0.95)
            np.testing.assert_allclose([r.ci_lo, r.ci_hi], [ci.low, ci.high], rtol=1e-9, atol=1e-9)
    assert df.loc[("td3", "return"), "diff"] != pytest.approx(df.loc[("td3", "return_undiscounted"), "diff"])
    assert df.loc[("baseline1", "return"), "diff"] == pytest.approx(0.0, abs=1e-9)  # the same flights in both trees


def test_the_learner_gap_divides_by_the_committed_plans(trees, tmp_path):
    """rate_gap / return_gap are the per-seed rate and return (plain loop) over the return-optimal plan's, on seeds
    0-2 of each tree, with Welch's CI scaled alike; reward_share is log(reward gap) / log(reward gap x rate gap).
    No plan run: no gap rows.  Bugs caught: the rate-optimal plan's rate as the divisor, the learner's
    share reported as the reward's."""
    from risjam.stats.gap_split import RATE_PLAN, RETURN_PLAN

    results, project = trees
    assert E.gap_plans(results) is None
    assert not E.compute(results)["systems"].metric.isin(["rate_gap", "return_gap", "reward_share"]).any()
    plans = {}
    for where, rate in ((RATE_PLAN, 3.0), (RETURN_PLAN, 1.5)):
        run = fake_run(tmp_path / where, "baseline3", 20)
        eps = read_table(run / "test" / "episodes.csv", TEST_EPISODES)
        write_table(eps.assign(mean_rate=rate), run / "test" / "episodes.csv", TEST_EPISODES)
        shutil.move(run, results / where)
        plans[where] = results / where
    ret_plan = _loop_return(results, "baseline3", 0, 0.99, plans[RETURN_PLAN])
    df = E.compute(results)["systems"].set_index(["algo", "metric"])
    for algo in ("td3", "baseline1"):
        rate = {t: _seed_means(t, algo, "mean_rate", (0, 1, 2)) / 1.5 for t in (results, project)}
        ret = {t: np.array([_loop_return(t, algo, k, 0.99) for k in (0, 1, 2)]) / ret_plan for t in (results, project)}
        for metric, v in (("rate_gap", rate), ("return_gap", ret)):
            r = df.loc[(algo, metric)]
            np.testing.assert_allclose([r.scale, r.project], [v[results].mean(), v[project].mean()], rtol=1e-9)
            ci = stats.ttest_ind(v[project], v[results], equal_var=False).confidence_interval(0.95)
            np.testing.assert_allclose([r.ci_lo, r.ci_hi], [ci.low, ci.high], rtol=1e-9, atol=1e-12)
        share = df.loc[(algo, "reward_share")]
        for col, t in (("scale", results), ("project", project)):
            assert share[col] == pytest.approx(np.log(0.5) / np.log(0.5 * rate[t].mean()), rel=1e-12)
    assert ("baseline3", "rate_gap") not in df.index  # a plan has no learner gap
    assert "The learner gap under each rule" in (E.write(results), E.envelope_markdown(results))[1]


def test_collapsed_seeds_are_counted_on_the_same_seeds(trees):
    """frozen_seeds counts collapse.csv's flags of seeds 0-2 only, saturated_seeds collapse_diagnosis.csv's
    accel_saturation >= 0.5 of those seeds; a tree without the table gives NaN, not 0."""
    results, project = trees
    rows = [("td3", 20, s, 30.0, 3, 0.9 if s in (1, 3, 4) else 0.1, s in (1, 3, 4), "") for s in range(5)]
    write_table(pd.DataFrame(rows, columns=list(COLLAPSE.columns)), results / "collapse.csv", COLLAPSE)
    df = E.compute(results)["systems"].set_index(["algo", "metric"])
    frozen = df.loc[("td3", "frozen_seeds")]
    assert frozen.scale == 1 and np.isnan(frozen.project) and frozen.verdict == "none"
    assert np.isnan(df.loc[("baseline1", "frozen_seeds")].scale)  # no baseline1 rows: not counted as none
    for tree, sat in ((results, (0.2, 0.5, 0.6, 0.9, 0.9)), (project, (0.99, 0.1, 0.49))):
        diag = pd.DataFrame({"run": "runs/td3-N20", "algo": "td3", "n_elements": 20, "seed": range(len(sat)),
                             "duration_s": 30.0, "envelope_rule": "x", "accel_saturation": sat,
                             "phase_saturation": 0.0, "dead_share": 0.0, "lock": "none", "live_noise": 1.0,
                             "live_noise_project": 1.0, "noise_kept": 1.0, "mean_speed": 20.0, "min_altitude_m": 5.0})
        write_table(diag, tree / "collapse_diagnosis.csv", COLLAPSE_DIAGNOSIS)
    sat = E.compute(results)["systems"].set_index(["algo", "metric"]).loc[("td3", "saturated_seeds")]
    assert (sat.scale, sat.project, sat["diff"]) == (2, 1, -1)  # >= 0.5 counts; seeds 3-4 of the scale tree do not


def test_a_wrong_or_empty_project_tree_is_a_one_line_error(trees, tmp_path):
    results, project = trees
    config = json.loads((project / "runs" / "td3-N20" / "config.json").read_text())
    config["scenario"]["envelope_rule"] = "scale"
    (project / "runs" / "td3-N20" / "config.json").write_text(json.dumps(config))
    with pytest.raises(RisjamError, match="envelope_rule"):
        E.compute(results)
    with pytest.raises(RisjamError, match="no gathered runs"):
        E.compute(results, tmp_path / "nothing")
    with pytest.raises(SystemExit) as exc:
        E._main([str(results)])
    assert exc.value.code == 2
    assert not has_table(results / "envelope_systems.csv")  # nothing half-written


def test_report_tables_show_the_written_tables(trees):
    """The REPORT's section renders envelope_*.csv as written: a planted verdict and a planted moved claim show."""
    results, _ = trees
    assert E.envelope_markdown(results) == ""  # nothing written yet: no section
    E.write(results)
    claims = read_table(results / "envelope_claims.csv", ENVELOPE_CLAIMS)
    claims.loc[0, ["verdict_project", "moved"]] = ["Planted", 1]
    write_table(claims, results / "envelope_claims.csv", ENVELOPE_CLAIMS)
    text = E.envelope_markdown(results)
    assert f"{int(claims.moved.sum())} of {len(claims)} verdicts moved" in text and "**Planted**" in text
    rate = read_table(results / "envelope_systems.csv", ENVELOPE_SYSTEMS).set_index(["algo", "metric"])
    assert f"{rate.loc[('td3', 'mean_rate'), 'scale']:.3f} → {rate.loc[('td3', 'mean_rate'), 'project']:.3f}" in text


@pytest.mark.skipif(not (ROOT / "results" / E.PROJECT_DIR / "gathered.json").is_file(), reason="no results/project")
def test_committed_envelope_tables_are_what_the_trees_give_now():
    """results/envelope_*.csv equal a recomputation from results/ and results/project (a stale table fails)."""
    got = E.compute(ROOT / "results")
    for name, table in (("systems", ENVELOPE_SYSTEMS), ("claims", ENVELOPE_CLAIMS)):
        path = ROOT / "results" / f"envelope_{name}.csv"
        assert has_table(path), f"{path.name} not written: python -m risjam.stats.envelope results"
        committed = read_table(path, table)
        now = got[name].reindex(columns=committed.columns)
        pd.testing.assert_frame_equal(committed.reset_index(drop=True), now.reset_index(drop=True),
                                      check_dtype=False, rtol=1e-9)
