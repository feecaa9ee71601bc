"""Fig 16 (which verdicts survive a physically bounded model) from a small synthetic beyond_validity + test_episodes."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from matplotlib.container import ErrorbarContainer

from risjam.errors import RisjamError
from risjam.figures.data import bootstrap_mean_ci
from risjam.figures.render import FIGURES, OPTIONAL_FIGS, draw
from risjam.figures.style import close
from risjam.figures.validity import fig16
from risjam.storage.schema import BEYOND_VALIDITY, TEST_EPISODES, validate

EPISODES = 20
BOUNDS = {"distance": (10.0, 0.0, -169.0), "evm": (0.0, 0.08, -169.0), "noise": (0.0, 0.0, -109.0),
          "all": (10.0, 0.08, -109.0)}
#: (algo, n, plan, seeds) -> base rate; each model scales it, so every (system, model) mean differs
SYSTEMS = {("td3", 20, "committed", (0, 1)): 3.0, ("baseline1", 0, "committed", (0, 1)): 2.0,
           ("baseline3", 20, "committed", (0,)): 4.0, ("baseline3", 20, "replanned", (0,)): 4.6}
SCALE = {"distance": 0.9, "evm": 0.7, "noise": 0.8, "all": 0.5}
NOMINAL, OTHER = (-25.0, -25.0), (25.0, -60.0)


def _frames() -> tuple[pd.DataFrame, pd.DataFrame]:
    rng = np.random.default_rng(1)
    bv, te = [], []
    for (algo, n, plan, seeds), base in SYSTEMS.items():
        for seed in seeds:
            for e in range(EPISODES):
                noise = rng.normal(0, 0.2)
                for model, (dmin, evm, noise_dbm) in BOUNDS.items():
                    for t in (30.0, 40.0) if model == "all" else (30.0,):
                        rate = base * SCALE[model] + 0.3 * seed + noise + (0.5 if t == 40.0 else 0.0)
                        bv.append((algo, n, plan, model, dmin, evm, noise_dbm, seed, t, e, rate, 5.0, 1))
                if plan == "committed":  # the paper's model: test_episodes (nominal jammer), and rows to be ignored
                    rate = base + 0.3 * seed + noise
                    te.append((algo, n, seed, 30.0, *NOMINAL, True, e, rate, rate * 300, 5.0, 1))
                    te.append((algo, n, seed, 30.0, *OTHER, False, e, rate - 1.0, 0.0, 9.0, 0))
                    te.append((algo, n, seed, 40.0, *NOMINAL, True, e, rate + 2.0, 0.0, 9.0, 0))
    bv = validate(pd.DataFrame(bv, columns=list(BEYOND_VALIDITY.columns)), BEYOND_VALIDITY)
    te = validate(pd.DataFrame(te, columns=list(TEST_EPISODES.columns)), TEST_EPISODES)
    return bv, te


@pytest.fixture(scope="module")
def frames() -> tuple[pd.DataFrame, pd.DataFrame]:
    return _frames()


@pytest.fixture(scope="module")
def fig(frames):
    f = fig16(*frames)
    yield f
    close(f)


def _heights(ax) -> dict[tuple[str, int, str, str], float]:
    """Bar height by (algo, n, plan, model), from the bars' gids."""
    out = {}
    for p in ax.patches:
        if p.get_gid():
            algo, n, plan, model = p.get_gid().split("|")
            out[algo, int(n), plan, model] = p.get_height()
    return out


def _expected_rates(bv: pd.DataFrame, te: pd.DataFrame) -> dict[tuple[str, int, str, str], float]:
    """Naive means: bounded models from beyond_validity at T = 30 s, the paper's model from the nominal
    test_episodes at T = 30 s (Baseline 3 re-planned: its committed plan's)."""
    b30 = bv[bv["duration_s"] == 30.0]
    out = {(a, int(n), p, m): v for (a, n, p, m), v in b30.groupby(["algo", "n_elements", "plan", "model"])
           ["mean_rate"].mean().items()}
    paper = te[(te["duration_s"] == 30.0) & te["nominal"]].groupby(["algo", "n_elements"])["mean_rate"].mean()
    for (a, n), v in paper.items():
        out[a, int(n), "committed", "paper"] = v
        if a == "baseline3":
            out[a, int(n), "replanned", "paper"] = v
    return out


def test_fig16_draws_two_panels_in_a_stable_order(fig):
    assert len(fig.axes) == 2
    ticks = [t.get_text().split("\n")[0] for t in fig.axes[0].get_xticklabels()]
    assert ticks == ["TD3, N=20", "Baseline 1 (w/o RIS)", "Baseline 3, committed plan", "Baseline 3, re-planned"]
    legend = [t.get_text() for t in fig.legends[0].get_texts()]
    assert legend == ["paper's model (unbounded)", "R-U distance ≥ 10 m", "EVM 8 %", "σ² = -109 dBm", "all bounds"]


def test_fig16_panel_a_heights_are_the_naive_means(fig, frames):
    got = _heights(fig.axes[0])
    want = _expected_rates(*frames)
    assert set(got) == set(want) and len(got) == 4 * 5
    for key, value in want.items():
        assert got[key] == pytest.approx(value, rel=1e-12), key


def test_fig16_panel_b_divides_by_the_planner_of_the_same_model(fig, frames):
    got = _heights(fig.axes[1])
    rates = _expected_rates(*frames)
    assert {k[0] for k in got} == {"td3", "baseline1"} and len(got) == 2 * 5
    for (algo, n, plan, model), value in got.items():
        planner = rates["baseline3", 20, "committed" if model == "paper" else "replanned", model]
        assert value == pytest.approx(rates[algo, n, plan, model] / planner, rel=1e-12), (algo, model)
    # the error bar is the system's two-stage CI over the planner's mean (taken as fixed)
    bv = frames[0][frames[0]["duration_s"] == 30.0]
    for model in ("evm", "all"):
        td3 = bv[(bv["algo"] == "td3") & (bv["model"] == model)]
        _, lo, hi = bootstrap_mean_ci(td3["mean_rate"].to_numpy(), groups=td3["seed"].to_numpy())
        planner = rates["baseline3", 20, "replanned", model]
        assert _errorbar_at(fig.axes[1], ("td3", 20, "committed", model)) == pytest.approx((lo / planner,
                                                                                           hi / planner))


def _errorbar_at(ax, key) -> tuple[float, float]:
    """(lo, hi) of the error bar drawn over the bar of ``key``."""
    rect = next(p for p in ax.patches if p.get_gid() == "|".join(map(str, key)))
    x = rect.get_x() + rect.get_width() / 2
    segs = [s for c in ax.containers if isinstance(c, ErrorbarContainer) for s in c.lines[2][0].get_segments()]
    seg = next(s for s in segs if np.isclose(s[0, 0], x))
    return (float(min(seg[:, 1])), float(max(seg[:, 1])))


def test_fig16_without_baseline3_notes_it_in_panel_b(frames):
    bv, te = (f[f["algo"] != "baseline3"] for f in frames)
    f = fig16(bv, te)
    try:
        assert len(f.axes) == 2
        assert not _heights(f.axes[1])
        assert any("no Baseline 3" in t.get_text() for t in f.axes[1].texts)
        assert set(_heights(f.axes[0])) == {k for k in _expected_rates(bv, te) if k[0] != "baseline3"}
    finally:
        close(f)


def test_fig16_takes_the_better_plan_and_notes_a_model_without_one(frames):
    """Without re-plans the committed plan is the reference under every bound; a model without any Baseline 3 row
    gets no bar and a note."""
    bv, te = frames
    rates = _expected_rates(bv, te)
    no_replan = bv[bv["plan"] != "replanned"]
    f = fig16(no_replan[~((no_replan["algo"] == "baseline3") & (no_replan["model"] == "noise"))], te)
    try:
        got = _heights(f.axes[1])
        assert got["td3", 20, "committed", "evm"] == pytest.approx(
            rates["td3", 20, "committed", "evm"] / rates["baseline3", 20, "committed", "evm"], rel=1e-12)
        assert np.isnan(got["td3", 20, "committed", "noise"])
        assert any("no Baseline 3 rate under" in t.get_text() for t in f.axes[1].texts)
    finally:
        close(f)


def test_fig16_missing_or_empty_input_raises(frames):
    bv, te = frames
    with pytest.raises(RisjamError, match="fig16.*beyond_validity"):
        fig16(bv.iloc[:0], te)
    with pytest.raises(RisjamError, match="fig16.*beyond_validity"):
        fig16(None, te)
    with pytest.raises(RisjamError, match="T = 50"):
        fig16(bv, te, duration_s=50.0)


def test_fig16_is_registered_and_optional(frames, tmp_path):
    assert FIGURES["16"][0] is fig16 and [t.name for t in FIGURES["16"][1]] == ["beyond_validity", "test_episodes"]
    assert "16" in OPTIONAL_FIGS
    bv, te = frames
    d = draw({"beyond_validity": bv, "test_episodes": te}, tmp_path, "16")
    assert sorted(p.name for p in d.paths) == ["fig16.pdf", "fig16.png"]
