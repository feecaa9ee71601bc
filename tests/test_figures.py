"""Figures 4-11 render from a small synthetic results directory (valid per risjam.storage.schema) and handle gaps."""

from __future__ import annotations

from risjam.orchestration.plot import render as _render  # reads a results directory, then draws

import os
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pandas as pd
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.container import ErrorbarContainer

from risjam import figures
from risjam.errors import RisjamError
from risjam.figures.data import bootstrap_curve_ci, bootstrap_mean_ci, most_frequent_jammer
from risjam.stats.statistics import convergence_stats, smoothing_window, trailing_mean
from risjam.figures.style import system_style
from risjam.figures.training import running_average
from risjam.storage.schema import LANDMARKS, TEST_EPISODES, TEST_STEPS, TRAIN, write_table

SYSTEMS = [("td3", 20), ("td3", 40), ("baseline2", 20), ("ddpg", 20), ("ddpg", 40), ("baseline1", 0)]
DURATIONS = (5.0, 10.0, 15.0, 20.0, 25.0, 30.0, 35.0, 40.0)
NOMINAL = (-25.0, -25.0)
OTHER = (25.0, -60.0)
START = np.array([-200.0, -100.0, 5.0])
GOAL = np.array([100.0, 60.0, 50.0])


def make_results(
    out: Path, seeds: int = 2, train_episodes: int = 12, test_episodes: int = 4, delta: float = 1.0,
    systems: list[tuple[str, int]] = SYSTEMS,
) -> Path:
    """Write train/test_episodes/test_steps/landmarks CSVs of plausible shape (not physics) to ``out``."""
    rng = np.random.default_rng(0)
    train, eps, steps = [], [], []
    for si, (algo, n) in enumerate(systems):
        skill = {"baseline1": 0.3, "ddpg": 0.6, "td3": 0.8, "baseline2": 0.9}[algo] + n / 400
        for seed in range(seeds):
            ep = np.arange(1, train_episodes + 1)
            reward = 100 * skill * (1 - np.exp(-ep / (train_episodes / 4))) + rng.normal(0, 8, ep.size)
            train += [
                (algo, n, seed, int(e), float(r), 2 + skill + rng.normal(0, 0.1), 50 * (1 - skill), 300)
                for e, r in zip(ep, reward, strict=True)
            ]
            for T in DURATIONS:
                for jam in (NOMINAL, OTHER) if T == 30.0 else (NOMINAL,):
                    penalty = 0.15 if jam == OTHER else 0.0
                    for k in range(test_episodes):
                        rate = 1.5 + 2 * skill + 0.03 * T - penalty + rng.normal(0, 0.15)
                        dist = max(0.0, 300 * (1 - skill * T / 40) + 20 * penalty + rng.normal(0, 10))
                        eps.append((algo, n, seed, T, *jam, jam == NOMINAL, k, rate, rate * T / 0.1, dist,
                                    int(dist <= 5)))
            for k in range(2):
                for T in (30.0, 40.0):
                    t = np.arange(1, int(round(T / delta)) + 1) * delta
                    frac = (t / T)[:, None] * (0.6 + 0.4 * skill)
                    bend = np.sin(np.pi * t / T)[:, None] * np.array([0.0, 40.0 * (si - 2.5), 10.0 * si])
                    pos = START + frac * (GOAL - START) + bend + rng.normal(0, 0.3, (t.size, 3))
                    d = np.linalg.norm(pos - GOAL, axis=1)
                    for ti, (x, y, z), di in zip(t, pos, d, strict=True):
                        steps.append((algo, n, seed, T, *NOMINAL, True, k, ti, x, y, z, 2 + skill, di))
    out.mkdir(parents=True, exist_ok=True)
    base = ["algo", "n_elements", "seed", "episode", "episode_reward", "mean_rate", "final_distance", "steps"]
    train_df = pd.DataFrame(train, columns=base).reindex(columns=list(TRAIN.columns))  # later columns: NaN
    write_table(train_df, out / "train.csv", TRAIN)
    write_table(pd.DataFrame(eps, columns=list(TEST_EPISODES.columns)), out / "test_episodes.csv", TEST_EPISODES)
    write_table(pd.DataFrame(steps, columns=list(TEST_STEPS.columns)), out / "test_steps.csv", TEST_STEPS)
    lm = pd.DataFrame(
        [("start", *START), ("goal", *GOAL), ("bs", 0.0, 0.0, 25.0), ("jammer", *NOMINAL, 0.0), ("ris", 50, 50, 30)],
        columns=list(LANDMARKS.columns),
    )
    write_table(lm, out / "landmarks.csv", LANDMARKS)
    return out


@pytest.fixture(scope="module")
def results(tmp_path_factory) -> Path:
    return make_results(tmp_path_factory.mktemp("results"))


@pytest.fixture(scope="module")
def tables(results) -> dict[str, pd.DataFrame]:
    from risjam.storage.schema import read_table

    return {t.name: read_table(results / f"{t.name}.csv", t) for t in (TRAIN, TEST_EPISODES, TEST_STEPS, LANDMARKS)}


def _drop(df: pd.DataFrame, key: tuple[str, int]) -> pd.DataFrame:
    return df[~((df["algo"] == key[0]) & (df["n_elements"] == key[1]))]


def _errorbars(fig) -> int:
    return sum(isinstance(c, ErrorbarContainer) for ax in fig.axes for c in ax.containers)


def test_render_all_writes_nonblank_pngs(results, tmp_path):
    paths = _render(results, tmp_path / "figs", "all")
    names = sorted(p.name for p in paths)
    assert names == sorted(f"fig{i}.{ext}" for i in range(4, 12) for ext in ("pdf", "png"))
    for p in paths:
        assert p.stat().st_size > 1000
        if p.suffix == ".png":
            img = mpimg.imread(p)[..., :3]
            non_white = (img.min(axis=-1) < 0.95).mean()
            assert img.std() > 0.05 and 0.01 < non_white < 0.9, p.name
        else:
            assert p.read_bytes().startswith(b"%PDF")
    assert not [f for f in os.listdir(tmp_path / "figs") if f.endswith(".tmp")]


def test_fig4_panels_and_curves(tables):
    fig = figures.fig4(tables["train"])
    assert len(fig.axes) == 6
    for ax in fig.axes:
        # per-episode mean, 2 per-seed running averages, their mean, max marker, per-seed 95 %-rise ticks
        assert len(ax.lines) == 6
        assert len(ax.collections) == 2  # two CI bands (2 seeds)
        assert any(t.get_text().startswith("max reward: ep.") for t in ax.texts)
    assert [ax.get_title()[:3] for ax in fig.axes] == ["(a)", "(b)", "(c)", "(d)", "(e)", "(f)"]


def test_fig4_per_seed_curves_and_convergence_ticks(tables):
    train = tables["train"]
    fig = figures.fig4(train)
    ax = fig.axes[0]  # TD3 N=20
    sub = train[(train.algo == "td3") & (train.n_elements == 20)]
    per_seed = [running_average(g.sort_values("episode").episode_reward.to_numpy()) for _, g in sub.groupby("seed")]
    drawn = [np.asarray(line.get_ydata()) for line in ax.lines[1:3]]
    for want, got in zip(per_seed, drawn, strict=True):
        assert np.allclose(want, got)
    conv = [convergence_stats(g.episode.to_numpy(), g.episode_reward.to_numpy())["conv95_episode"]
            for _, g in sub.sort_values("episode").groupby("seed")]
    ticks = next(line for line in ax.lines if line.get_marker() == "|")
    assert sorted(np.asarray(ticks.get_xdata()).tolist()) == sorted(conv)
    note = next(t.get_text() for t in ax.texts if t.get_text().startswith("max reward: ep."))
    assert f"[{min(conv)}–{max(conv)}]" in note


def test_fig4_missing_system_keeps_empty_panel(tables):
    fig = figures.fig4(_drop(tables["train"], ("ddpg", 40)))
    assert len(fig.axes) == 6
    assert [len(ax.lines) for ax in fig.axes] == [6, 6, 6, 6, 0, 6]


def test_fig4_single_seed_has_no_band(tables):
    one = tables["train"][tables["train"]["seed"] == 0]
    fig = figures.fig4(one)
    assert all(len(ax.collections) == 0 for ax in fig.axes)
    assert all(len(ax.lines) == 4 for ax in fig.axes)  # no per-seed lines: the seed is the mean


def test_convergence_stats_on_constructed_curves():
    ep = np.arange(1, 1001)
    step = np.where(ep <= 500, 0.0, 100.0)
    st = convergence_stats(ep, step)
    assert st["window"] == 100 and st["initial_level"] == 0.0 and st["final_level"] == 100.0
    assert st["conv95_episode"] == 595  # trailing mean of 100 episodes reaches 95 after 95 episodes at 100
    assert st["max_reward_episode"] == 501  # first episode of the maximum
    assert convergence_stats(ep, step - 1000.0)["conv95_episode"] == 595  # offset-free (negative rewards)
    assert convergence_stats(ep, 3.0 * step)["conv95_episode"] == 595  # scale-free
    falling = convergence_stats(ep, -step)  # never rises above its start: converged at w
    assert falling["conv95_episode"] == 100 and falling["max_reward_episode"] == 1
    assert smoothing_window(3000) == 100 and smoothing_window(50) == 5 and smoothing_window(3) == 1
    assert np.allclose(trailing_mean(np.arange(1.0, 6.0), 2), [1.0, 1.5, 2.5, 3.5, 4.5])


REFERENCE_LABELS = {"straight": "Straight, θ=0", "straight-cophase": "Straight + co-phased RIS",
                    "straight-dinkelbach": "Straight + Dinkelbach RIS", "baseline3": "Baseline 3 (planned, full CSI)"}


def _with_references(df: pd.DataFrame) -> pd.DataFrame:
    base = df[(df["algo"] == "td3") & (df["n_elements"] == 20) & (df["seed"] == 0)]
    extra = []
    for i, algo in enumerate(REFERENCE_LABELS):
        ref = base.copy()
        ref["algo"] = algo
        if "mean_rate" in ref:
            ref["mean_rate"] = ref["mean_rate"] - 0.2 * (i + 1)
        if "y" in ref:
            ref["y"] = ref["y"] + 5.0 * (i + 1)
        extra.append(ref)
    return pd.concat([df, *extra], ignore_index=True)


def test_references_are_their_own_labelled_systems(tables):
    ep = _with_references(tables["test_episodes"])
    for fn in (figures.fig7, figures.fig8, figures.fig10):
        fig = fn(ep)
        labels = [t.get_text() for t in fig.legends[0].get_texts()]
        assert labels[-4:] == list(REFERENCE_LABELS.values()), fn.__name__
    f7 = figures.fig7(ep)  # Baseline 3 present: (a) without it, (b) all systems
    assert len(f7.axes) == 2 and [len(ax.containers) for ax in f7.axes] == [9, 10]
    assert len(figures.fig8(ep).axes) == 1
    f9 = figures.fig9(ep)
    assert all(len(ax.lines) == 10 for ax in f9.axes)
    steps = _with_references(tables["test_steps"])
    f6 = figures.fig6(steps, tables["landmarks"])
    labels = [t.get_text() for t in f6.legends[0].get_texts()]
    assert set(REFERENCE_LABELS.values()) <= set(labels)
    # one line per system and seed (each seed's first episode at T = 30 s and the nominal jammer), plain pandas
    jam = tables["landmarks"].set_index("name").loc["jammer"]
    t = 30.0 if (steps.duration_s == 30.0).any() else steps.duration_s.max()
    at = steps[(steps.duration_s == t) & (steps.jammer_x == jam.x) & (steps.jammer_y == jam.y)]
    lines = at.groupby(["algo", "n_elements", "seed"]).ngroups
    assert lines > at.groupby(["algo", "n_elements"]).ngroups  # the fixture has several seeds
    assert len(f6.axes[1].lines) == lines
    assert len(figures.fig5(steps, tables["landmarks"]).axes[0].lines) == lines + 5
    assert any("more seed" in lab for lab in labels)
    # a reference on another RIS size keeps its look and says its N
    s40, s20 = system_style("straight-cophase", 40), system_style("straight-cophase", 20)
    assert s40.label == "Straight + co-phased RIS, N=40" and s40.color == s20.color
    styles = {system_style(*k).color for k in [*SYSTEMS, *[(a, 20) for a in REFERENCE_LABELS]]}
    assert len(styles) == len(SYSTEMS) + len(REFERENCE_LABELS)  # every system its own colour


def test_trajectory_figures(tables):
    f5 = figures.fig5(tables["test_steps"], tables["landmarks"])
    assert len(f5.axes) == 1 and f5.axes[0].name == "3d"
    seeds = tables["test_steps"].groupby(["algo", "n_elements"]).seed.nunique()
    n_lines = int(seeds.sum())  # the first test episode of every seed of every system
    assert len(seeds) == 6 and n_lines > 6
    assert len(f5.axes[0].lines) == n_lines + 5  # + 5 landmarks
    f6 = figures.fig6(tables["test_steps"], tables["landmarks"])
    assert len(f6.axes) == 2
    assert len(f6.axes[0].lines) == n_lines + 5 and len(f6.axes[1].lines) == n_lines
    # T = 30 s, episode 0 of each seed -> 30 slots of 1 s; the first seed drawn full, the others light
    assert all(len(line.get_xdata()) == 30 for line in f6.axes[1].lines)
    widths = sorted({line.get_linewidth() for line in f6.axes[1].lines})
    assert len(widths) == 2 and sum(line.get_linewidth() == widths[-1] for line in f6.axes[1].lines) == 6


def test_metric_figures_one_errorbar_per_system(tables):
    ep = tables["test_episodes"]
    for fn in (figures.fig7, figures.fig8):
        fig = fn(ep)
        assert len(fig.axes) == 1 and _errorbars(fig) == 6
        assert "95% bootstrap CI" in fig.axes[0].get_ylabel()
        assert _errorbars(fn(_drop(ep, ("td3", 40)))) == 5
    assert "std" in figures.fig7(ep, spread="std").axes[0].get_ylabel()
    f9 = figures.fig9(ep)
    assert len(f9.axes) == 2 and all(len(ax.lines) == 6 for ax in f9.axes)
    f10 = figures.fig10(ep)
    assert len(f10.axes[0].lines) == 6
    assert all(len(line.get_xdata()) == len(DURATIONS) for line in f10.axes[0].lines)


def test_metric_figures_use_nominal_jammer_only(tables):
    ep = tables["test_episodes"]
    fig = figures.fig7(ep)
    # the off-nominal rows at T=30 lower the rate by 0.15; the plotted mean must equal the nominal-only mean
    nominal = ep[(ep["jammer_x"] == NOMINAL[0]) & (ep["algo"] == "td3") & (ep["n_elements"] == 20)]
    want = nominal[nominal["duration_s"] == 30.0]["mean_rate"].mean()
    line = fig.axes[0].containers[0].lines[0]
    got = np.asarray(line.get_ydata())[DURATIONS.index(30.0)]
    assert got == pytest.approx(want)


def test_fig11_robustness(tables):
    fig = figures.fig11(tables["test_episodes"], tables["landmarks"])
    assert len(fig.axes) == 2
    for ax in fig.axes:
        assert len(ax.patches) == 4 * 2  # 4 TD3/DDPG systems x (nominal, other jammer)
        assert sum(isinstance(c, ErrorbarContainer) for c in ax.containers) == 4
        assert "nominal" in ax.get_xticklabels()[0].get_text()
    only_nominal = tables["test_episodes"][tables["test_episodes"]["jammer_y"] == NOMINAL[1]]
    with pytest.raises(RisjamError, match="fig11"):
        figures.fig11(only_nominal, tables["landmarks"])


def test_empty_data_raises_naming_figure_and_table(tables):
    with pytest.raises(RisjamError, match="fig4.*train"):
        figures.fig4(tables["train"].iloc[:0])
    with pytest.raises(RisjamError, match="fig7.*test_episodes"):
        figures.fig7(tables["test_episodes"].iloc[:0])
    with pytest.raises(RisjamError, match="fig5.*landmarks"):
        figures.fig5(tables["test_steps"], tables["landmarks"].iloc[:0])


def test_render_subset_and_missing_table(results, tmp_path):
    out = tmp_path / "figs"
    paths = _render(results, out, ("7", "fig10", 7))
    assert sorted(p.name for p in paths) == ["fig10.pdf", "fig10.png", "fig7.pdf", "fig7.png"]
    assert sorted(os.listdir(out)) == ["fig10.pdf", "fig10.png", "fig7.pdf", "fig7.png"]

    partial = tmp_path / "partial"
    partial.mkdir()
    (partial / "test_episodes.csv").write_bytes((results / "test_episodes.csv").read_bytes())
    out2 = tmp_path / "figs2"
    with pytest.raises(RisjamError, match="fig4.*train"):
        _render(partial, out2, ("7", "4"))  # fig7 is fine, fig4 lacks train.csv
    assert not out2.exists() or os.listdir(out2) == []  # nothing written, not even fig7
    assert [p.name for p in _render(partial, out2, "8")] == ["fig8.pdf", "fig8.png"]


def test_unknown_figure_id(results, tmp_path):
    with pytest.raises(RisjamError, match="'99'"):
        _render(results, tmp_path, ("7", "99"))
    assert os.listdir(tmp_path) == []


def test_figures_are_deterministic(tables):
    from risjam.figures.style import close, to_bytes

    a, b = figures.fig7(tables["test_episodes"]), figures.fig7(tables["test_episodes"])
    try:
        assert to_bytes(a, "png") == to_bytes(b, "png")
    finally:
        close(a)
        close(b)


def test_statistics_helpers():
    assert running_average(np.array([1.0, 3.0, 5.0])).tolist() == [1.0, 2.0, 3.0]
    m, lo, hi = bootstrap_mean_ci(np.arange(100.0))
    assert m == pytest.approx(49.5) and lo < m < hi and hi - lo < 15
    assert bootstrap_mean_ci(np.array([2.0])) == (2.0, 2.0, 2.0)
    curves = np.array([[0.0, 1.0], [2.0, np.nan], [4.0, 3.0]])
    mean, lo, hi = bootstrap_curve_ci(curves)
    assert mean.tolist() == [2.0, 2.0] and np.all(lo <= mean) and np.all(mean <= hi)
    df = pd.DataFrame({"jammer_x": [1.0, 1.0, 2.0, 2.0, 2.0], "jammer_y": [0.0] * 5,
                       "duration_s": [5.0, 10.0, 30.0, 30.0, 30.0]})
    assert most_frequent_jammer(df) == (1.0, 0.0)  # more durations beats more rows


def test_missing_and_extra_systems(tables):
    steps = _drop(tables["test_steps"], ("baseline2", 20))
    f6 = figures.fig6(steps, tables["landmarks"])
    assert len(f6.axes[1].lines) == steps.groupby(["algo", "n_elements", "seed"]).ngroups  # a line per system, seed
    assert steps.groupby(["algo", "n_elements"]).ngroups == 5
    assert "Baseline 2 (N=20, full CSI)" not in [t.get_text() for t in f6.legends[0].get_texts()]
    extra = tables["test_episodes"][tables["test_episodes"]["algo"] == "td3"].copy()
    extra["n_elements"] = extra["n_elements"] + 60  # N=80 / N=100: not a paper system, still plotted
    fig = figures.fig7(pd.concat([tables["test_episodes"], extra]))
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert _errorbars(fig) == 8 and labels[-2:] == ["TD3, N=80", "TD3, N=100"]
    only30 = tables["test_episodes"][tables["test_episodes"]["duration_s"] == 30.0]
    f9 = figures.fig9(only30)
    assert [len(ax.lines) for ax in f9.axes] == [6, 0]
    with pytest.raises(RisjamError, match="fig9"):
        figures.fig9(tables["test_episodes"][tables["test_episodes"]["duration_s"] == 5.0])


def test_figures_never_import_the_computing_layers():
    src = Path(figures.__file__).parent
    for path in src.glob("*.py"):
        text = path.read_text()
        for layer in ("risjam.sim", "risjam.systems", "risjam.protocol", "risjam.orchestration"):
            assert layer not in text, f"{path.name} imports {layer}"


def test_render_uses_the_landmark_jammer_as_nominal(tmp_path, monkeypatch):
    """With robustness tests at every T, all jammer positions have equal row counts: the landmark decides."""
    import sys

    render_mod = sys.modules["risjam.figures.render"]

    results = make_results(tmp_path / "res")
    eps = pd.read_csv(results / "test_episodes.csv")
    moved = eps[(eps.jammer_x == NOMINAL[0]) & (eps.jammer_y == NOMINAL[1])].copy()
    moved["jammer_x"], moved["jammer_y"] = -60.0, -60.0  # same count as the nominal rows, sorts first
    moved = moved.drop(columns="nominal")  # a file from before the nominal column: derived from landmarks.csv
    pd.concat([eps[(eps.jammer_x == NOMINAL[0]) & (eps.jammer_y == NOMINAL[1])].drop(columns="nominal"), moved]
              ).to_csv(results / "test_episodes.csv", index=False)
    seen = {}

    def spy(df, jammer=None, **kw):
        seen["jammer"] = jammer
        return render_mod.fig7(df, jammer=jammer)

    monkeypatch.setitem(render_mod.FIGURES, "7", (spy, render_mod.FIGURES["7"][1]))
    __import__("risjam.orchestration.plot", fromlist=["render"]).render(results, tmp_path / "out", "7")
    assert tuple(seen["jammer"]) == NOMINAL


def test_test_metric_ci_is_two_stage_over_seeds():
    """With several training seeds the CI must reflect seed-to-seed spread (not only the pooled episodes), and match a
    brute-force two-stage bootstrap written as a loop."""
    rng = np.random.default_rng(5)
    seeds = np.repeat([0, 1, 2], 200)
    values = np.array([1.0, 4.0, 1.5])[seeds] + rng.normal(0, 0.05, seeds.size)
    m, lo, hi = bootstrap_mean_ci(values, groups=seeds)
    _, plo, phi = bootstrap_mean_ci(values)  # pooled seed-episodes: narrow
    assert m == pytest.approx(values.mean())
    assert hi - lo > 1.5 and phi - plo < 0.4
    # brute force: draw 3 seeds, then each seed's 200 episodes, 2000 times
    b = np.random.default_rng(0)
    reps = []
    for _ in range(2000):
        drawn = b.integers(0, 3, 3)
        reps.append(np.concatenate([b.choice(values[seeds == k], 200) for k in drawn]).mean())
    blo, bhi = np.quantile(reps, [0.025, 0.975])
    assert lo == pytest.approx(blo, abs=0.15) and hi == pytest.approx(bhi, abs=0.15)
    assert bootstrap_mean_ci(values[seeds == 0], groups=seeds[seeds == 0]) == bootstrap_mean_ci(values[seeds == 0])


def test_identical_paths_are_labelled(tables):
    steps = tables["test_steps"]
    base = steps[(steps["algo"] == "td3") & (steps["n_elements"] == 20)]
    same = [base[base.seed == base.seed.min()].assign(algo=a) for a in ("straight", "straight-cophase")]
    f6 = figures.fig6(pd.concat([steps, *same], ignore_index=True), tables["landmarks"])
    labels = [t.get_text() for t in f6.legends[0].get_texts()]
    assert "Straight, θ=0 (same path as TD3, N=20, seed 0)" in labels  # names the system (and seed) it hides under
    assert "Straight + co-phased RIS (same path as TD3, N=20, seed 0)" in labels
    # the first of the identical paths keeps its plain label (plus which of its seeds is the full line)
    assert "TD3, N=20 (seed 0; light: 1 more seed)" in labels


def test_trajectory_figures_draw_the_ground(tables):
    """With a ``ground`` landmark (z_min), Fig 5 draws a plane at z_min and Fig 6(b) a line at z_min; without it
    (results made before the floor existed) neither is drawn."""
    lm = pd.concat([tables["landmarks"], pd.DataFrame([{"name": "ground", "x": 0.0, "y": 0.0, "z": -3.0}])],
                   ignore_index=True)
    f5 = figures.fig5(tables["test_steps"], lm)
    assert len(f5.axes[0].collections) >= 1
    planes = [c for c in f5.axes[0].collections if c.__class__.__name__ == "Poly3DCollection"]
    assert len(planes) == 1
    f6 = figures.fig6(tables["test_steps"], lm)
    ax_z = f6.axes[1]
    assert any(np.allclose(line.get_ydata(), -3.0) for line in ax_z.lines)
    f6_old = figures.fig6(tables["test_steps"], tables["landmarks"])
    assert not any(np.allclose(line.get_ydata(), -3.0) for line in f6_old.axes[1].lines)
    assert not [c for c in figures.fig5(tables["test_steps"], tables["landmarks"]).axes[0].collections
                if c.__class__.__name__ == "Poly3DCollection"]


def test_replot_of_unchanged_data_is_byte_identical_and_not_rewritten(results, tmp_path, monkeypatch):
    """Figures carry no dates: a re-plot at another time gives the same bytes and leaves the files untouched."""
    out = tmp_path / "figs"
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "1000000000")  # matplotlib's clock for the PDF CreationDate
    first = _render(results, out, ("4", "7"))
    before = {p: (p.read_bytes(), p.stat().st_ino, p.stat().st_mtime_ns) for p in first}
    for p in first:
        os.utime(p, ns=(1, 1))  # a re-write would move the mtime
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "1700000000")
    again = _render(results, out, ("4", "7"))
    assert again == first
    for p in again:
        data, ino, _ = before[p]
        assert p.read_bytes() == data, p.name
        assert p.stat().st_ino == ino and p.stat().st_mtime_ns == 1, f"{p.name} was rewritten"
    pdf = (out / "fig7.pdf").read_bytes()
    assert b"/CreationDate" not in pdf and b"/ModDate" not in pdf
    assert b"Software" not in (out / "fig7.png").read_bytes()[:4096]


def test_a_changed_figure_is_rewritten(results, tmp_path):
    out = tmp_path / "figs"
    _render(results, out, "7")
    (out / "fig7.png").write_bytes(b"stale")
    from risjam.storage.gather import read_results
    from risjam.figures.render import draw

    d = draw(read_results(results), out, "7")
    assert (out / "fig7.png").read_bytes().startswith(b"\x89PNG")
    assert d.unchanged == [out / "fig7.pdf"]


def test_figures_lacking_inputs_are_skipped_with_a_notice(results, tmp_path):
    from risjam.storage.gather import read_results
    from risjam.figures.render import draw

    tables = read_results(results)
    del tables["train"]
    notes: list[str] = []
    d = draw(tables, tmp_path / "figs", "all", notice=notes.append)
    assert set(d.skipped) == {"4"} and notes == ["fig4 skipped: missing train.csv"]
    assert sorted(p.name for p in d.paths) == sorted(f"fig{i}.{e}" for i in range(5, 12) for e in ("pdf", "png"))
    only_nominal = {**tables, "test_episodes": tables["test_episodes"][tables["test_episodes"].nominal]}
    d = draw(only_nominal, tmp_path / "figs2", ("11", "7"), notice=notes.append)
    assert list(d.skipped) == ["11"] and notes[-1].startswith("fig11 skipped: no test_episodes rows with a jammer")
    with pytest.raises(RisjamError, match="fig4: missing train.csv"):
        draw(tables, tmp_path / "figs3", ("4", "7"))  # strict without a notice callback
    assert not (tmp_path / "figs3").exists()


def test_bootstrap_bands_and_cis_are_95_percent():
    """Fig. 4's band (bootstrap_curve_ci) and the error bars (bootstrap_mean_ci) are the 2.5 % and 97.5 % quantiles of
    the bootstrap means, recomputed here replicate by replicate from the same documented generator."""
    from risjam.figures.data import BOOT_SEED, bootstrap_curve_ci, bootstrap_mean_ci

    rng = np.random.default_rng(1)
    curves = rng.normal(size=(5, 7)) * np.arange(1, 6)[:, None]
    mean, lo, hi = bootstrap_curve_ci(curves, n_boot=400)
    idx = np.random.default_rng(BOOT_SEED).integers(0, 5, size=(400, 5))
    means = np.array([[np.mean([curves[s, e] for s in draw]) for e in range(7)] for draw in idx])
    np.testing.assert_allclose(mean, curves.mean(0), rtol=1e-12)
    np.testing.assert_allclose(lo, np.quantile(means, 0.025, axis=0), rtol=1e-12)
    np.testing.assert_allclose(hi, np.quantile(means, 0.975, axis=0), rtol=1e-12)
    x = rng.normal(size=30)
    m, lo, hi = bootstrap_mean_ci(x, n_boot=400)
    draws = np.random.default_rng(BOOT_SEED).integers(0, 30, size=(400, 30))
    means = np.array([np.mean([x[i] for i in d]) for d in draws])
    assert (m, lo, hi) == pytest.approx((x.mean(), np.quantile(means, 0.025), np.quantile(means, 0.975)), rel=1e-12)


# ------------------------------------------------------------------------------- bring your own agent: labels, counts
def _labelled(tables, label: str = "my-agent", seeds: int = 1, episodes: int = 3) -> pd.DataFrame:
    """The committed-like test episodes plus a labelled 1-seed system (a user's agent, or a second TD3 N=20 run)."""
    ep = tables["test_episodes"]
    mine = ep[(ep.algo == "td3") & (ep.n_elements == 20) & (ep.seed < seeds) & (ep.episode < episodes)]
    return pd.concat([ep, mine.assign(algo=label)], ignore_index=True)


def test_caption_states_seeds_and_episodes_per_system(tables):
    """Figs 7-9: a 1-seed, 3-episode agent beside 2-seed, 4-episode systems is named with its own counts."""
    ep = _labelled(tables)
    for fn in (figures.fig7, figures.fig8, figures.fig9):
        title = fn(ep).legends[0].get_title().get_text()
        assert "2 seeds × 4 test episodes per point (6 systems)" in title, fn.__name__
        assert "my-agent, N=20: 1 seed × 3 test episodes" in title, fn.__name__
    assert figures.fig7(tables["test_episodes"]).legends[0].get_title().get_text() == (
        "2 seeds × 4 test episodes per system and point")


def test_two_runs_of_one_algorithm_are_two_legend_entries(tables):
    ep = _labelled(tables, label="td3-lr3e-4")
    labels = [t.get_text() for t in figures.fig7(ep).legends[0].get_texts()]
    assert "TD3, N=20" in labels and "td3-lr3e-4, N=20" in labels and _errorbars(figures.fig7(ep)) == 7


def test_b_bit_system_has_its_own_marker():
    """Figs 7-8 show markers: TD3 N=20 trained at b = 1 must not share TD3 N=20's colour *and* marker."""
    for algo, n in SYSTEMS:
        plain, bits = system_style(algo, n), system_style(f"{algo}-b1", n)
        assert (plain.color, plain.marker) != (bits.color, bits.marker), algo
        assert bits.label.endswith("trained at b=1")


def test_fig10_point_labels_do_not_overlap(tables):
    """Two systems with nearly the same points: every drawn T label's box is clear of the others."""
    ep = _labelled(tables, label="td3-copy", seeds=2, episodes=4)
    fig = figures.fig10(ep)
    fig.canvas.draw()
    boxes = [t.get_window_extent() for t in fig.axes[0].texts]
    assert len(boxes) >= 8
    for i, a in enumerate(boxes):
        for b in boxes[i + 1:]:
            assert not a.overlaps(b), (a, b)


def test_fig4_short_run_has_whole_episode_ticks(tables):
    tr = tables["train"]
    fig = figures.fig4(tr[tr.episode <= 2])
    fig.canvas.draw()
    for ax in fig.axes:
        ticks = [t for t in ax.get_xticks() if ax.get_xlim()[0] <= t <= ax.get_xlim()[1]]
        assert ticks and all(float(t).is_integer() for t in ticks), ticks


# ------------------------------------------------------------------ Fig 7 beside Baseline 3; captions within the figure
def _with_planner(tables) -> pd.DataFrame:
    """The six systems (~2-5 bit/s/Hz here) and the references, Baseline 3 rising to ~17 bit/s/Hz."""
    ep = _with_references(tables["test_episodes"])
    planner = ep["algo"] == "baseline3"
    return ep.assign(mean_rate=ep["mean_rate"].where(~planner, 5.0 + 0.3 * ep["duration_s"]))


def _y_span(ax, labels: set[str]) -> tuple[float, float]:
    """(min, max) over the error-bar ends of the containers labelled ``labels`` in ``ax``."""
    ends = [seg[:, 1] for c in ax.containers if c.get_label() in labels
            for coll in c.lines[2] for seg in coll.get_segments()]
    return float(np.min(ends)), float(np.max(ends))


def test_fig7_learned_systems_fill_their_panel_beside_the_planner(tables):
    """With Baseline 3 at ~5x their rates, the paper's six systems still span most of their panel's y-limits
    (a single shared axis squeezes them into ~1/5 of it)."""
    fig = figures.fig7(_with_planner(tables))
    learned = {system_style(*k).label for k in SYSTEMS}
    ax = min((a for a in fig.axes if learned <= {c.get_label() for c in a.containers}), key=lambda a: len(a.containers))
    lo, hi = _y_span(ax, learned)
    y0, y1 = ax.get_ylim()
    assert (hi - lo) / (y1 - y0) > 0.6, ((lo, hi), (y0, y1))
    # and the planner is drawn, on one scale with everything else
    whole = [a for a in fig.axes if len(a.containers) == len(systems_of(_with_planner(tables)))]
    assert len(whole) == 1 and whole[0].get_ylim()[1] > 17
    from risjam.figures.style import to_bytes

    assert to_bytes(fig, "png") == to_bytes(figures.fig7(_with_planner(tables)), "png")  # a re-plot: same bytes


def systems_of(df: pd.DataFrame) -> set:
    return set(map(tuple, df[["algo", "n_elements"]].drop_duplicates().to_numpy()))


def test_captions_are_no_wider_than_the_figure(tables):
    """A long legend title (systems with other seed counts) is wrapped, so the axes keep the figure's width."""
    ep = _labelled(tables.copy() | {"test_episodes": _with_planner(tables)}, label="my-agent")
    assert len(figures.fig7(ep).legends[0].get_title().get_text().replace("\n", " ")) > 150  # needs wrapping
    for fn in (figures.fig7, figures.fig8, figures.fig9, figures.fig10):
        fig = fn(ep)
        canvas = FigureCanvasAgg(fig)
        canvas.draw()
        r = canvas.get_renderer()
        width = fig.bbox.width
        title = fig.legends[0].get_title()
        assert title.get_window_extent(r).width <= width, fn.__name__
        for line in title.get_text().split("\n"):
            assert 0 < len(line) < 90, (fn.__name__, line)
        assert all(ax.get_window_extent(r).width > 0.6 * width for ax in fig.axes), fn.__name__


def test_fig4_note_covers_no_tick_label(results):
    """The per-panel note (max reward, 95 % of rise) lies inside its axes and over no tick label, in the committed
    data's Fig 4 (whose long episode numbers once pushed it over the -5000 label)."""
    from risjam.storage.gather import read_results

    fig = figures.fig4(read_results(results, {"train"})["train"])
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    r = canvas.get_renderer()
    for ax in fig.axes:
        (note,) = [t for t in ax.texts if t.get_text().startswith("max reward: ep.")]
        box = note.get_bbox_patch().get_window_extent(r)
        assert ax.get_window_extent(r).contains(box.x0, box.y0) and ax.get_window_extent(r).contains(box.x1, box.y1)
        labels = [t for t in ax.get_yticklabels() + ax.get_xticklabels() if t.get_visible() and t.get_text()]
        assert labels and not any(box.overlaps(t.get_window_extent(r)) for t in labels), ax.get_title()


def test_user_systems_get_distinct_styles_apart_from_the_committed_ones():
    """Every user system of a figure its own colour and marker, from a palette at least 0.2 (RGB distance) from every
    committed system's colour; outside a figure the style is still a user one."""
    from matplotlib.colors import to_rgb

    from risjam.figures.style import REFERENCES, SYSTEMS, USER_COLORS, user_systems

    committed = [s.color for s in (*SYSTEMS, *REFERENCES)]
    for u in USER_COLORS:
        assert min(np.linalg.norm(np.subtract(to_rgb(u), to_rgb(c))) for c in committed) >= 0.2, u
    users = [("my-policy", 20), ("sb3-td3", 20), ("sb3-sac", 20), ("hover", 5), ("td3-again", 20)]
    with user_systems([*users, ("td3", 20), ("straight", 20)]) as order:
        assert order == sorted(users)
        styles = [system_style(*k) for k in users]
    assert len({s.color for s in styles}) == len(users) and len({s.marker for s in styles}) == len(users)
    assert not {s.color for s in styles} & set(committed)
    assert not {s.marker for s in styles} & {s.marker for s in (*SYSTEMS, *REFERENCES)}
    assert system_style("my-policy", 20).color in USER_COLORS and system_style("td3", 40).color == "#6a3d9a"


def test_figures_that_leave_a_user_system_out_say_so(results, tmp_path):
    """Plotting the committed results with a user's run: Fig 4 and Fig 11 (and 12-16) name the user system they do
    not draw, with the reason, on the terminal and under the figure; Fig 7 draws it and says nothing."""
    from risjam.figures.render import draw, left_out
    from risjam.storage.gather import read_results

    tabs = read_results(results, {"train", "test_episodes", "test_steps", "landmarks", "beyond_phase_bits"})
    ep = tabs["test_episodes"]
    mine = ep[(ep.algo == "td3") & (ep.n_elements == 20)].assign(algo="my-agent")
    tabs = {**tabs, "test_episodes": pd.concat([ep, mine], ignore_index=True)}
    out, why = left_out("4", tabs)
    assert out == [("my-agent", 20)] and "six systems" in why
    assert left_out("13", tabs)[0] == [("my-agent", 20)] and "beyond_phase_bits.csv" in left_out("13", tabs)[1]
    assert left_out("7", tabs) == ([], "")
    notes: list[str] = []
    draw(tabs, tmp_path, ["4", "7", "11"], notice=notes.append)
    assert any(n.startswith("fig4 leaves out my-agent, N=20: Fig 4 draws") for n in notes), notes
    assert any(n.startswith("fig11 leaves out my-agent, N=20") for n in notes), notes
    assert not any(n.startswith("fig7") for n in notes)
    fig = figures.fig4(tabs["train"])
    from risjam.figures.render import _footnote

    _footnote(fig, "Not shown: x")
    assert fig.texts[-1].get_text() == "Not shown: x"
