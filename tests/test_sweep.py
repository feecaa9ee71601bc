"""`risjam sweep`: grid parsing, the points it spans, an end-to-end resumable sweep, and its sensitivity figure."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from risjam.cli import app
from risjam.errors import RisjamError
from risjam.orchestration.sweep import parse_axes, parse_systems, point_name, points
from risjam.storage.schema import TEST_EPISODES, TEST_STEPS, read_sweep, read_table

runner = CliRunner()


def user_error(*args: str) -> str:
    res = runner.invoke(app, list(args))
    lines = [ln for ln in res.output.strip().splitlines() if ln.strip()]
    assert res.exit_code == 2 and len(lines) == 1 and lines[0].startswith("risjam: error:"), res.output
    return lines[0]


@pytest.mark.parametrize("grid,needle", [
    ("zeta=1,x", "zeta"),  # non-numeric value for a float key
    ("nosuchkey=1,2", "nosuchkey"),  # unknown key
    ("zeta=", "empty grid"),  # empty grid
    ("zeta", "key=v1,v2"),  # no '='
    ("zeta=1,1", "repeats"),
    ("ris_fading=episode,hourly", "ris_fading"),  # not one of the choices
    ("batch_size=12.5", "batch_size"),  # hyperparameter of the wrong type
])
def test_bad_grid_values_are_one_line_errors(tmp_path: Path, grid: str, needle: str):
    line = user_error("sweep", "--systems", "td3-N20", "--grid", grid, "--out", str(tmp_path / "s"))
    assert needle in line
    assert not (tmp_path / "s" / "runs").exists()


def test_bad_systems_and_missing_axes(tmp_path: Path):
    assert "td3-N21" not in user_error("sweep", "--systems", "td3-N21", "--grid", "zeta=1", "--out", str(tmp_path))
    assert "sac-N20" in user_error("sweep", "--systems", "sac-N20", "--grid", "zeta=1", "--out", str(tmp_path))
    assert "baseline1-N20" in user_error("sweep", "--systems", "baseline1-N20", "--grid", "zeta=1", "--out",
                                         str(tmp_path))
    assert "--grid" in user_error("sweep", "--systems", "td3-N20", "--out", str(tmp_path))
    assert "both" in user_error("sweep", "--systems", "td3-N20", "--grid", "zeta=1,2", "--vary", "zeta=3",
                                "--out", str(tmp_path))


def test_points_product_and_one_at_a_time():
    grid = parse_axes(["zeta=1,3", "N=20,40"], "--grid")
    assert [point_name(p) for p in points(grid, {})] == ["N=20,zeta=1", "N=40,zeta=1", "N=20,zeta=3", "N=40,zeta=3"]
    vary = parse_axes(["ris_fading=slot", "p_jam_dbm=20,40"], "--vary")
    names = [point_name(p) for p in points({}, vary)]
    assert names == ["default", "ris_fading=slot", "p_jam_dbm=20", "p_jam_dbm=40"]
    both = points(parse_axes(["zeta=3,10"], "--grid"), parse_axes(["aoa_sign=consistent"], "--vary"))
    assert [point_name(p) for p in both] == ["zeta=3", "aoa_sign=consistent,zeta=3", "zeta=10",
                                            "aoa_sign=consistent,zeta=10"]
    assert parse_systems("td3-N20, baseline1-N0") == [("td3", 20), ("baseline1", 0)]


def test_sweep_end_to_end_is_resumable_and_tidy(tmp_path: Path):
    out = tmp_path / "sw"
    args = ["sweep", "--systems", "td3-N20,baseline1-N0", "--grid", "zeta=2,5", "--vary", "ju_rician=jammer",
            "--vary", "aoa_sign=consistent",
            "--profile", "smoke", "--episodes", "2", "--seeds", "0,1", "--test-episodes", "3", "--durations", "2",
            "--set", "horizon_s=2", "--workers", "2", "--out", str(out)]
    res = runner.invoke(app, args)
    assert res.exit_code == 0, res.output
    df = read_sweep(out / "sweep.csv")
    # 6 points x 2 systems x 2 seeds x 1 T, less Baseline 1 at the RIS-only aoa_sign points
    assert len(df) == 24 - 4
    assert set(df.point) == {"zeta=2", "zeta=5", "ju_rician=jammer,zeta=2", "ju_rician=jammer,zeta=5",
                             "aoa_sign=consistent,zeta=2", "aoa_sign=consistent,zeta=5"}
    assert set(df[df.algo == "baseline1"].aoa_sign) == {"paper"}
    assert set(df.zeta) == {"2.0", "5.0"} and set(df.ju_rician) == {"bs", "jammer"}
    assert set(df.varied) == {"none", "ju_rician", "aoa_sign"}
    # each row is the run's own test table, summarised (recomputed here from episodes.csv)
    run = out / "runs" / "td3-N20" / "ju_rician=jammer,zeta=5"
    eps = read_table(run / "test" / "episodes.csv", TEST_EPISODES)
    row = df[(df.point == run.name) & (df.algo == "td3") & (df.seed == 1)].iloc[0]
    e1 = eps[eps.seed == 1]
    assert np.isclose(row.mean_rate, e1.mean_rate.mean())
    assert np.isclose(row.final_distance, np.median(e1.final_distance))
    assert row.episodes == 3 and row.train_episodes == 2
    import json

    sc = json.loads((run / "config.json").read_text())["scenario"]
    assert sc["zeta"] == 5.0 and sc["ju_rician"] == "jammer" and sc["horizon_s"] == 2.0
    # a second invocation skips every point and leaves the runs untouched
    before = {p: p.stat().st_mtime_ns for p in (out / "runs").rglob("*") if p.is_file()}
    res = runner.invoke(app, args)
    assert res.exit_code == 0 and res.output.count("skipped") == 10, res.output
    assert {p: p.stat().st_mtime_ns for p in (out / "runs").rglob("*") if p.is_file()} == before
    # the sensitivity figure from the CSV alone
    res = runner.invoke(app, ["plot", "--fig", "sensitivity", "--results", str(out)])
    assert res.exit_code == 0, res.output
    assert (out / "figures" / "sensitivity.png").stat().st_size > 5000


def test_planner_sweep_over_its_settings(tmp_path: Path):
    """``--systems baseline3-N20 --grid ris_standoff_m=...``: a planner run per point (plans, no checkpoints), the
    stand-off held by every flown slot, the settings recorded, sweep.csv, timing.json; a re-run skips; a TD3 key is
    not applied to the planner nor a planner key to a learner."""
    import json

    out = tmp_path / "sw"
    # a 4 s mission whose RIS lies 1-3 m off the direct line to q_F (tests/test_planner.py's SMALL)
    args = ["sweep", "--systems", "baseline3-N20", "--grid", "ris_standoff_m=0,4", "--test-episodes", "2",
            "--durations", "4", "--set", "horizon_s=4", "--set", "q_goal=[-180,-90,8]", "--set", "q_ris=[-189,-93,8]",
            "--hp", "draws=2", "--hp", "starts=straight,via-ris", "--hp", "max_iter=30", "--hp", "rounds=3",
            "--out", str(out)]
    res = runner.invoke(app, args)
    assert res.exit_code == 0, res.output
    df = read_sweep(out / "sweep.csv")
    assert sorted(df.point) == ["ris_standoff_m=0", "ris_standoff_m=4"] and set(df.algo) == {"baseline3"}
    assert sorted(df.ris_standoff_m) == ["0.0", "4.0"] and set(df.train_episodes) == {0}
    q_ris = np.array([-189.0, -93.0, 8.0])
    closest = {}
    for name in ("ris_standoff_m=0", "ris_standoff_m=4"):
        run = out / "runs" / "baseline3-N20" / name
        assert (run / "plans" / "T4.npz").is_file() and not (run / "checkpoints").exists()
        config = json.loads((run / "config.json").read_text())
        assert config["planner"]["draws"] == 2 and config["planner"]["max_iter"] == 30
        steps = read_table(run / "test" / "steps.csv", TEST_STEPS)
        closest[name] = float(np.linalg.norm(steps[["x", "y", "z"]].to_numpy() - q_ris, axis=1).min())
        eps = read_table(run / "test" / "episodes.csv", TEST_EPISODES)
        row = df[df.point == name].iloc[0]
        assert np.isclose(row.mean_rate, eps.mean_rate.mean()) and row.episodes == 2
        timing = json.loads((run / "timing.json").read_text())
        assert set(timing["plan_s"]) == {"4"} and timing["test_s"] > 0
    assert json.loads((out / "runs" / "baseline3-N20" / "ris_standoff_m=0" / "config.json").read_text()
                      )["planner"].get("ris_standoff_m", 0.0) == 0.0
    # a few AL rounds: the stand-off holds to a few cm; without it the plan visits the RIS
    assert closest["ris_standoff_m=4"] >= 3.95 and closest["ris_standoff_m=0"] < 3.0, closest
    res = runner.invoke(app, args)
    assert res.exit_code == 0 and res.output.count("skipped") == 2, res.output
    # a planner key is no learner's setting, a TD3 key no planner's: those (system, point) are not run
    from risjam.orchestration.sweep import run_sweep_grid
    from risjam.profiles import get_profile

    table = run_sweep_grid(parse_systems("td3-N20"), parse_axes(["ris_standoff_m=4"], "--grid"), {},
                           get_profile("smoke"), out, durations_s=[4.0], echo=lambda s: None)
    assert not (out / "runs" / "td3-N20").exists() and len(table) == 2
    assert "ris_standoff_m" in user_error("sweep", "--systems", "baseline3-N20", "--grid", "ris_standoff_m=-1",
                                          "--out", str(tmp_path / "bad"))
    assert parse_systems("baseline3-N20") == [("baseline3", 20)]


def test_sensitivity_needs_a_sweep_table(tmp_path: Path):
    (tmp_path / "sweep.csv").write_text("a,b\n1,2\n")
    assert "sweep" in user_error("plot", "--fig", "sensitivity", "--results", str(tmp_path))
    with pytest.raises(RisjamError, match="missing sweep CSV"):
        read_sweep(tmp_path / "nothing.csv")


def test_seed_interval_against_closed_form():
    from scipy import stats

    from risjam.figures.sensitivity import seed_ci

    v = np.array([1.0, 2.0, 4.0])
    m, lo, hi = seed_ci(v)
    half = stats.t.ppf(0.975, 2) * np.std(v, ddof=1) / np.sqrt(3)
    assert np.isclose(m, 7 / 3) and np.isclose(hi - m, half) and np.isclose(m - lo, half)
    assert seed_ci(np.array([5.0])) == (5.0, 5.0, 5.0)
    # coverage of the t interval on normal data is 95 % (Monte Carlo, 2000 draws of 3 seeds)
    rng = np.random.default_rng(0)
    hits = sum(lo <= 0 <= hi for _, lo, hi in (seed_ci(rng.standard_normal(3)) for _ in range(2000)))
    assert abs(hits / 2000 - 0.95) < 0.02


def _synthetic(values, dists, rates=None, key="zeta"):
    rows = []
    for v, ds in zip(values, dists):
        for seed, d in enumerate(ds):
            rows.append({key: v, "point": f"{key}={v}", "varied": "none", "algo": "td3", "n_elements": 20,
                         "seed": seed, "duration_s": 30.0, "episodes": 10, "mean_rate": 1.0 if rates is None else
                         rates[seed], "final_distance": d, "mean_final_distance": d, "reached": 0.0,
                         "train_episodes": 5, "goal_radius_m": 10.0})
    return pd.DataFrame(rows)


def test_calibration_rule_picks_the_smallest_value_meeting_two_of_three():
    from risjam.orchestration.sweep import calibrate

    df = _synthetic(["1", "3", "10", "30"], [[80, 90, 85], [5, 30, 40], [4, 9, 40], [2, 3, 4]])
    value, table = calibrate(df, "zeta")
    assert value == "10"  # "3" has one seed within 10 m, "10" has two
    assert table.seeds_within_radius.tolist() == [0, 1, 2, 3]
    value, table = calibrate(_synthetic(["1", "3", "10"], [[80, 90, 85], [50, 12, 40], [11, 200, 300]]), "zeta")
    assert value is None
    # the fallback: median over seeds 85 / 40 / 200 m -> "3", although "10" has the single closest seed
    assert table.median_over_seeds_m.tolist() == [85.0, 40.0, 200.0]
    from risjam.orchestration.sweep import closest

    assert closest(table, "zeta") == "3"


def test_choice_effect_is_welch_difference_of_seed_means():
    from scipy import stats

    from risjam.orchestration.sweep import choice_effects

    base = _synthetic(["bs"], [[10, 20, 30]], rates=[1.0, 2.0, 3.0], key="ju_rician")
    alt = _synthetic(["jammer"], [[40, 50, 90]], rates=[2.0, 2.5, 4.5], key="ju_rician").assign(varied="ju_rician")
    eff = choice_effects(pd.concat([base, alt], ignore_index=True)).iloc[0]
    x, y = np.array([2.0, 2.5, 4.5]), np.array([1.0, 2.0, 3.0])
    ref = stats.ttest_ind(x, y, equal_var=False)
    ci = ref.confidence_interval(0.95)
    assert np.isclose(eff.d_rate, x.mean() - y.mean())
    assert np.isclose(eff.d_rate_lo, ci.low) and np.isclose(eff.d_rate_hi, ci.high)
    assert eff.key == "ju_rician" and eff.value == "jammer" and eff.default == "bs"
