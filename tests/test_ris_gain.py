"""The RIS gain of the optimal flight (``risjam.stats.ris_gain``, ``ris_gain_optimal.csv``): the gain is the
difference of the two planner rows computed independently from their test episodes, the learners' gains are the
claims' ``ris-rate-*`` contrasts, and a missing N = 0 plan, or a plan made on another model, is a one-line error with
nothing written.  Fast: synthetic run directories, and the committed table read as a file."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from risjam.errors import RisjamError
from risjam.scenario import load_scenario
from risjam.stats import ris_gain as G
from risjam.storage.schema import RIS_GAIN_OPTIMAL, TEST_EPISODES, TEST_STEPS, has_table, read_table, write_table

ROOT = Path(__file__).resolve().parent.parent
DURATIONS = (10.0, 30.0)
EPISODES = 40
PLANNER = {"draws": 16, "ris_standoff_m": 10.0}  # any settings, the same for every plan of a model


def fake_plan(results: Path, model: str, n: int, rng: np.random.Generator, planner=PLANNER, **scenario) -> Path:
    """A planner run directory as ``risjam baseline planner`` leaves it (config.json, test tables), with synthetic
    test episodes: a rate per episode and T, a common final distance (an open-loop flight)."""
    sc = load_scenario({"N": n} if n else {}, path=model)
    sc = (sc if n else sc.replace(ris=False)).replace(**scenario)
    run = results / G.OPTIMAL_DIR / model / f"baseline3-N{n}"
    (run / "test").mkdir(parents=True)
    (run / "config.json").write_text(json.dumps({"algo": "baseline3", "n_elements": n, "scenario": sc.to_dict(),
                                                 "planner": planner}))
    rows, steps = [], []
    for dur in DURATIONS:
        rate = 1.0 + 0.05 * n + rng.normal(0, 0.3, EPISODES)
        dist = float(rng.uniform(0, 20))
        rows.append(pd.DataFrame({"algo": "baseline3", "n_elements": n, "seed": 0, "duration_s": dur,
                                  "jammer_x": sc.q_jammer[0], "jammer_y": sc.q_jammer[1], "nominal": True,
                                  "episode": np.arange(EPISODES), "mean_rate": rate, "sum_rate": 300 * rate,
                                  "final_distance": dist, "reached": int(dist <= sc.goal_radius_m)}))
        steps.append(pd.DataFrame({"algo": "baseline3", "n_elements": n, "seed": 0, "duration_s": dur,
                                   "jammer_x": sc.q_jammer[0], "jammer_y": sc.q_jammer[1], "nominal": True,
                                   "episode": 0, "t": [dur], "x": 0.0, "y": 0.0, "z": 5.0, "rate": 1.0,
                                   "distance_to_goal": dist}))
    write_table(pd.concat(rows, ignore_index=True), run / "test" / "episodes.csv", TEST_EPISODES)
    write_table(pd.concat(steps, ignore_index=True), run / "test" / "steps.csv", TEST_STEPS)
    return run


@pytest.fixture
def results(tmp_path: Path) -> Path:
    rng = np.random.default_rng(7)
    for model in ("paper", "validated"):
        for n in (0, 20, 40):
            fake_plan(tmp_path, model, n, rng)
    return tmp_path


def test_the_gain_is_the_difference_of_the_two_planner_rows(results):
    df = G.compute(results, n_boot=500)
    assert set(df["model"]) == {"paper", "validated"} and (df["algo"] == "baseline3").all()
    assert len(df) == 2 * 3 * len(DURATIONS) and not df["learned"].any()
    for (model, n, dur), r in df.set_index(["model", "n_elements", "duration_s"]).iterrows():
        def episodes(k):  # the plan's test episodes read straight from its file, no risjam statistics
            e = pd.read_csv(results / "optimal" / model / f"baseline3-N{k}" / "test" / "episodes.csv")
            return e[np.isclose(e["duration_s"], dur)].sort_values("episode")
        mine, zero = episodes(n), episodes(0)
        assert r["rate"] == pytest.approx(mine["mean_rate"].mean(), rel=1e-12)
        assert r["final_distance"] == pytest.approx(mine["final_distance"].mean(), rel=1e-12)
        assert r["reached"] == mine["reached"].mean() and r["episodes"] == EPISODES and r["seeds"] == 1
        assert r["rate_ci_lo"] < r["rate"] < r["rate_ci_hi"]
        if n == 0:
            assert r["reference"] == "none" and r["verdict"] == "none" and np.isnan(r["gain"])
            continue
        diff = mine["mean_rate"].to_numpy() - zero["mean_rate"].to_numpy()  # paired: episode e against episode e
        assert r["gain"] == pytest.approx(diff.mean(), rel=1e-12, abs=1e-12)
        assert r["reference"] == "baseline3 N=0" and r["reference_rate"] == pytest.approx(zero["mean_rate"].mean())
        assert r["gain_ci_lo"] < r["gain"] < r["gain_ci_hi"]
        half = 1.96 * diff.std(ddof=1) / np.sqrt(diff.size)  # the paired bootstrap's CI is about the normal one
        assert (r["gain_ci_hi"] - r["gain_ci_lo"]) / 2 == pytest.approx(half, rel=0.25)
        assert np.isnan(r["gain_p"])  # one non-learned run: no seed stage, no Welch p
        assert r["verdict"] == ("Gain" if r["gain_ci_lo"] > 0 else "Loss" if r["gain_ci_hi"] < 0 else "Inconclusive")


def test_the_writer_refuses_a_missing_n0_plan_and_writes_nothing(results):
    import shutil

    shutil.rmtree(results / "optimal" / "validated" / "baseline3-N0")
    with pytest.raises(RisjamError, match="no N = 0 plan") as exc:
        G.write(results, n_boot=200)
    assert "\n" not in str(exc.value) and "'validated'" in str(exc.value)
    assert not has_table(results / G.TABLE)
    proc = subprocess.run([sys.executable, "-m", "risjam.stats.ris_gain", str(results)], capture_output=True,
                          text=True, cwd=ROOT, timeout=120)
    assert proc.returncode == 2 and proc.stdout == ""
    assert len(proc.stderr.strip().splitlines()) == 1 and proc.stderr.startswith("risjam: error: ris gain:")
    assert not has_table(results / G.TABLE)


def test_a_plan_of_another_model_or_other_settings_is_refused(tmp_path: Path):
    rng = np.random.default_rng(1)
    fake_plan(tmp_path, "validated", 0, rng)
    fake_plan(tmp_path, "validated", 20, rng, evm=0.0)  # not the validated preset
    with pytest.raises(RisjamError, match="not planned on the 'validated' preset.*evm"):
        G.compute(tmp_path, n_boot=200)
    other = tmp_path / "other"
    fake_plan(other, "paper", 0, rng)
    fake_plan(other, "paper", 20, rng, planner={**PLANNER, "draws": 8})
    with pytest.raises(RisjamError, match="planner settings differ"):
        G.compute(other, n_boot=200)


def test_the_committed_plan_serves_the_paper_model_at_n20(tmp_path: Path):
    """Without optimal/paper/baseline3-N20 the paper's N = 20 row is the committed Baseline 3 (runs/baseline3-N20)."""
    rng = np.random.default_rng(2)
    fake_plan(tmp_path, "paper", 0, rng)
    committed = fake_plan(tmp_path, "paper", 20, rng)
    (tmp_path / "runs").mkdir()
    committed.rename(tmp_path / "runs" / "baseline3-N20")
    assert G.planner_runs(tmp_path)["paper"][20] == tmp_path / "runs" / "baseline3-N20"
    assert set(G.compute(tmp_path, n_boot=200)["n_elements"]) == {0, 20}


# --- the committed table ---------------------------------------------------------------------------------------------
COMMITTED = ROOT / "results" / G.TABLE


@pytest.mark.skipif(not has_table(COMMITTED), reason="no committed ris_gain_optimal.csv")
def test_the_committed_table_is_consistent_and_its_learner_gains_are_the_claims():
    df = read_table(COMMITTED, RIS_GAIN_OPTIMAL)
    assert {"paper", "validated"} <= set(df["model"])
    gains = df[df["reference"] != "none"]
    np.testing.assert_allclose(gains["gain"], gains["rate"] - gains["reference_rate"], rtol=0, atol=1e-9)
    zero = df[(df["algo"] == "baseline3") & (df["n_elements"] == 0)].set_index(["model", "duration_s"])["rate"]
    planned = gains[gains["algo"] == "baseline3"]
    np.testing.assert_allclose(planned["reference_rate"],
                               zero.reindex(pd.MultiIndex.from_frame(planned[["model", "duration_s"]])), rtol=1e-12)
    claims = pd.read_csv(ROOT / "results" / "claims.csv").set_index("claim_id")
    for key, (algo, n) in {"td3-20": ("td3", 20), "td3-40": ("td3", 40), "baseline2": ("baseline2", 20)}.items():
        c = claims.loc[f"ris-rate-{key}-30"]
        r = gains[(gains["algo"] == algo) & (gains["n_elements"] == n) & np.isclose(gains["duration_s"], 30.0)]
        assert len(r) == 1 and r["reference"].iloc[0] == "baseline1 N=0"
        for mine, theirs in (("gain", "diff"), ("gain_ci_lo", "ci_lo"), ("gain_ci_hi", "ci_hi"), ("gain_p", "p_value")):
            assert r[mine].iloc[0] == pytest.approx(c[theirs], rel=1e-9), (key, mine)


def test_the_report_section_is_built_from_the_table(results):
    from risjam.stats.report import ris_gain_markdown

    assert ris_gain_markdown(results) == ""  # no table, no section
    G.write(results, n_boot=200)
    df = read_table(results / G.TABLE, RIS_GAIN_OPTIMAL)
    text = ris_gain_markdown(results)
    assert text.startswith("\n### The RIS gain of the optimal flight (ris_gain_optimal.csv)")
    r = df[(df.model == "validated") & (df.n_elements == 40) & np.isclose(df.duration_s, 30.0)].iloc[0]
    assert f"| validated | baseline3 N=40 | 1 | {r.rate:.3f} [" in text and f"{r.gain:.3f} [" in text
    assert "| T (s) | baseline3 N=20 (paper) | baseline3 N=40 (paper) |" in text and "\n| 10 | " in text
