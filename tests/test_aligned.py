"""The rate-aligned verdict block (``risjam.stats.aligned``): which claims it judges (enumerated here from the paper's
list), that it decides them by Welch's t on per-seed means (against scipy on synthetic episodes), and, when the
aligned systems are committed, that its tables are recomputed from the run files."""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import stats as sps

from risjam.stats import aligned
from risjam.stats.claims import evaluate_claims, paper_claims
from risjam.stats.measures import convergence_table, system_scores
from risjam.storage.schema import TRAIN

RESULTS = Path(__file__).resolve().parents[1] / "results"
TWINS = {"td3 N=20": "td3-aligned N=20", "td3 N=40": "td3-aligned N=40", "baseline1 N=0": "baseline1-aligned N=0",
         "baseline2 N=20": "baseline2-aligned N=20", "ddpg N=20": "ddpg-aligned N=20",
         "ddpg N=40": "ddpg-aligned N=40"}


def test_twins_are_the_learned_systems_with_the_suffix():
    assert aligned.TWINS == TWINS


@pytest.mark.parametrize("available", [("td3-aligned N=20", "baseline1-aligned N=0"),
                                       ("td3-aligned N=20", "td3-aligned N=40", "baseline1-aligned N=0"),
                                       tuple(TWINS.values())])
def test_every_paper_claim_whose_systems_have_trained_twins_is_judged(available):
    want = set()
    for c in paper_claims():
        systems = [s for s, _ in (*c.side_a, *c.side_b)]
        if all(s in TWINS and TWINS[s] in available for s in systems):
            want.add(f"aligned-{c.claim_id}")
    extra = {"aligned-n40-rate-td3-30", "aligned-n40-rate-td3-mean"}  # not a claim of the paper block
    if not {"td3-aligned N=20", "td3-aligned N=40"} <= set(available):
        extra = set()
    claims = aligned.aligned_claims(list(available))
    got = {c.claim_id for c in claims if c.group == "aligned"}
    assert got == want | extra and want
    paper = {f"aligned-{c.claim_id}": c for c in paper_claims()}
    for c in claims:  # the same claim: metric, T, direction and weights, on the twins
        if c.group == "aligned" and c.claim_id not in extra:
            p = paper[c.claim_id]
            assert (c.metric, c.how, c.direction) == (p.metric, p.how, p.direction)
            assert c.side_a == tuple((TWINS[s], w) for s, w in p.side_a)
            assert c.side_b == tuple((TWINS[s], w) for s, w in p.side_b)
    vs = [c for c in claims if c.group == "aligned-vs-paper"]
    assert len(vs) == len(available) * len(aligned.VS_PAPER)
    for c in vs:  # the twin against its own paper system
        (a, _), (b, _) = c.side_a[0], c.side_b[0]
        assert TWINS[b] == a


def _episodes(rng, systems, seeds=5, durations=(30.0, 40.0), episodes=6):
    rows = []
    for (name, shift) in systems.items():
        algo, n = name.split(" N=")
        for seed, T in itertools.product(range(seeds), durations):
            level = 1.0 + shift + 0.2 * rng.standard_normal() + 0.01 * T
            for e in range(episodes):
                rows.append({"algo": algo, "n_elements": int(n), "seed": seed, "duration_s": T, "episode": e,
                             "mean_rate": level + 0.05 * rng.standard_normal(),
                             "final_distance": 50 - 20 * shift + 5 * rng.standard_normal(),
                             "reached": bool(rng.random() < 0.3)})
    return pd.DataFrame(rows)


def test_verdicts_are_welch_on_per_seed_means():
    rng = np.random.default_rng(3)
    systems = {"td3-aligned N=20": 0.4, "baseline1-aligned N=0": 0.0, "td3 N=20": 0.35, "baseline1 N=0": 0.1}
    nominal = _episodes(rng, systems)
    scores = system_scores(nominal, n_boot=200)
    conv = convergence_table(pd.DataFrame({c: pd.Series(dtype=d) for c, d in TRAIN.columns.items()}))
    table, _ = evaluate_claims(aligned.aligned_claims(["td3-aligned N=20", "baseline1-aligned N=0"]), scores, conv)
    per_seed = nominal.groupby(["algo", "n_elements", "seed", "duration_s"]).mean_rate.mean()
    checked = 0
    for r in table[(table.metric == "mean_rate") & (table.duration == "T=30 s")].itertuples(index=False):
        a_algo, a_n = r.system_a.split(" N=")
        b_algo, b_n = r.system_b.split(" N=")
        a = per_seed.loc[(a_algo, int(a_n), slice(None), 30.0)].to_numpy()
        b = per_seed.loc[(b_algo, int(b_n), slice(None), 30.0)].to_numpy()
        ci = sps.ttest_ind(a, b, equal_var=False).confidence_interval(0.95)
        assert (r.ci_lo, r.ci_hi) == pytest.approx((ci.low, ci.high), rel=1e-9)
        sign = 1 if r.paper_direction == ">" else -1
        good, bad = ("Reproduced", "Contradicted") if r.group == "aligned" else ("Better", "Worse")
        want = good if sign * ci.low > 0 and sign * ci.high > 0 else (
            bad if sign * ci.low < 0 and sign * ci.high < 0 else "Inconclusive")
        assert r.verdict == want
        checked += 1
    assert checked >= 3
    assert set(table.group) == {"aligned", "aligned-vs-paper"}


HAVE = (RESULTS / "aligned" / "claims.csv").is_file() and (RESULTS / "aligned" / "optimum.csv").is_file()


@pytest.mark.skipif(not HAVE, reason="the rate-aligned systems are not committed")
def test_committed_tables_are_recomputed_from_the_runs():
    claims = pd.read_csv(RESULTS / "aligned" / "claims.csv")
    again, _ = aligned.claims_table(RESULTS)
    assert list(again.claim_id) == list(claims.claim_id)
    assert list(again.verdict) == list(claims.verdict)
    np.testing.assert_allclose(again[["diff", "ci_lo", "ci_hi"]].to_numpy(float),
                               claims[["diff", "ci_lo", "ci_hi"]].to_numpy(float), rtol=1e-6, atol=1e-9)
    seeds = pd.read_csv(RESULTS / "aligned" / "seeds.csv")
    for (system, seed, T), r in seeds.set_index(["point", "seed", "duration_s"]).iterrows():
        algo, n = system.split(" N=")
        ep = pd.read_csv(next((RESULTS / "aligned" / f"{algo}-N{n}" / "test").glob("episodes.csv*")))
        sc = json.loads((RESULTS / "aligned" / f"{algo}-N{n}" / "config.json").read_text())["scenario"]
        ep = ep[np.isclose(ep.jammer_x, sc["q_jammer"][0]) & np.isclose(ep.jammer_y, sc["q_jammer"][1])
                & (ep.seed == seed) & np.isclose(ep.duration_s, T)]
        assert r.rate == pytest.approx(ep.mean_rate.mean(), rel=1e-9)
        assert r.reached == pytest.approx((ep.final_distance <= sc["goal_radius_m"]).mean())
    optimum = pd.read_csv(RESULTS / "aligned" / "optimum.csv")
    for r in optimum.itertuples(index=False):
        run = RESULTS / "aligned" / f"{r.algo}-N{r.n_elements}"
        ep = pd.read_csv(next((run / "test").glob("episodes.csv*")))
        jam = np.asarray(json.loads((run / "config.json").read_text())["scenario"]["q_jammer"], float)[:2]
        ep = ep[np.isclose(ep.jammer_x, jam[0]) & np.isclose(ep.jammer_y, jam[1]) & np.isclose(ep.duration_s, r.duration_s)]
        x = ep.groupby("seed").mean_rate.mean().to_numpy()
        ci = sps.ttest_1samp(x, 0.0).confidence_interval(0.95)
        assert r.seeds == x.size and r.rate == pytest.approx(x.mean(), rel=1e-9)
        assert (r.rate_lo, r.rate_hi) == pytest.approx((ci.low, ci.high), rel=1e-9)
        plan = pd.read_csv(next((RESULTS / r.rate_plan / "test").glob("episodes.csv*")))
        plan = plan[np.isclose(plan.jammer_x, jam[0]) & np.isclose(plan.jammer_y, jam[1])
                    & np.isclose(plan.duration_s, r.duration_s)]
        assert r.of_rate_plan == pytest.approx(x.mean() / plan.mean_rate.mean(), rel=1e-9)
        if isinstance(r.return_plan, str) and r.return_plan:
            ret = pd.read_csv(next((RESULTS / r.return_plan / "test").glob("episodes.csv*")))
            ret = ret[np.isclose(ret.jammer_x, jam[0]) & np.isclose(ret.jammer_y, jam[1])
                      & np.isclose(ret.duration_s, r.duration_s)]
            assert r.rate_of_return_plan == pytest.approx(x.mean() / ret.mean_rate.mean(), rel=1e-9)
            assert r.reward_gap == pytest.approx(ret.mean_rate.mean() / plan.mean_rate.mean(), rel=1e-9)


def test_a_run_trained_without_the_aligned_options_is_refused(tmp_path, monkeypatch):
    class Run:
        path = tmp_path / "td3-aligned-N20"
        test_dir = tmp_path
        config = {"hyperparameters": {**aligned.ALIGNED_HP, "gamma": 0.99}}
    (tmp_path / "aligned").mkdir()
    monkeypatch.setattr(aligned, "gather", lambda sources: [Run()])
    with pytest.raises(aligned.RisjamError, match="gamma"):
        aligned.aligned_runs(tmp_path)
    Run.config = {"hyperparameters": dict(aligned.ALIGNED_HP)}
    assert aligned.aligned_runs(tmp_path)[0].path == Run.path
