"""The claims table is computed from CSV alone and its numbers are the plain statistics they claim to be."""

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from risjam.experiments.claims import measure, to_markdown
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
    from risjam.experiments.claims import seed_spread
    assert seed_spread(single, nominal).empty  # one seed: no spread to report
