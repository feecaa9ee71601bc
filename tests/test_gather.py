"""Gathering and plotting any run: run directories, directories of runs, gathered reproductions; the `nominal` column
of the test tables; reproduce-all's scratch default, its profile check and its never-replaced tests.

The run directories here are written by hand (config.json and tidy CSVs of plausible shape, no training), so the
tests know independently which rows each table must hold.
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from risjam.cli import app
from risjam.errors import RisjamError
from risjam.storage import gather as G
from risjam.profiles import get_profile
from risjam.storage.schema import TEST_EPISODES, TEST_STEPS, TRAIN, read_table, write_table

runner = CliRunner()
NOMINAL = (-25.0, -25.0)
MOVED = (-60.0, -60.0)


def fake_run(root: Path, algo: str, n: int, seeds=(0,), durations=(5.0, 30.0), jammers=(NOMINAL,), episodes=3,
             test: str | None = "test", nominal_column: bool = True, profile: str = "smoke",
             q_jammer: tuple[float, float] | None = None) -> Path:
    """A run directory with config.json, train.csv and one test directory (``test=None``: untested)."""
    from risjam.scenario import load_scenario

    run = root / f"{algo}-N{n}"
    run.mkdir(parents=True)
    sc = load_scenario({"N": 20} if n == 0 else {"N": n}).to_dict()
    if q_jammer is not None:
        sc["q_jammer"] = [*q_jammer, sc["q_jammer"][2]]
    (run / "config.json").write_text(json.dumps({"algo": algo, "n_elements": n, "scenario": sc,
                                                 "profile": get_profile(profile).to_dict()}, default=str))
    rng = np.random.default_rng(len(algo) + n)
    rows = [(algo, n, s, e, float(rng.normal()), 1.0 + rng.random(), 100.0, 300) for s in seeds for e in (1, 2, 3)]
    base = ["algo", "n_elements", "seed", "episode", "episode_reward", "mean_rate", "final_distance", "steps"]
    write_table(pd.DataFrame(rows, columns=base).reindex(columns=list(TRAIN.columns)), run / "train.csv", TRAIN)
    (run / "DONE").write_text("")
    if test is None:
        return run
    eps, steps = [], []
    for s in seeds:
        for t in durations:
            for j in jammers:
                for e in range(episodes):
                    nominal = j == (NOMINAL if q_jammer is None else tuple(q_jammer))
                    rate = 1.0 + 0.05 * t + (0.0 if nominal else 0.5) + 0.01 * e
                    eps.append((algo, n, s, t, *j, nominal, e, rate, rate * 300, 50.0 - t, 0))
                for k in range(10):
                    steps.append((algo, n, s, t, *j, j == NOMINAL, 0, (k + 1) * t / 10, -200 + 30 * k, -100 + 16 * k,
                                  5 + 4 * k, 1.0, 300 - 30 * k))
    tdir = run / test
    e_df = pd.DataFrame(eps, columns=list(TEST_EPISODES.columns))
    s_df = pd.DataFrame(steps, columns=list(TEST_STEPS.columns))
    if nominal_column:
        write_table(e_df, tdir / "episodes.csv", TEST_EPISODES)
        write_table(s_df, tdir / "steps.csv", TEST_STEPS)
    else:  # a file from before the nominal column
        tdir.mkdir(parents=True)
        e_df.drop(columns="nominal").to_csv(tdir / "episodes.csv", index=False, float_format="%.10g")
        s_df.drop(columns="nominal").to_csv(tdir / "steps.csv", index=False, float_format="%.10g")
    (tdir / "test_config.json").write_text(json.dumps({"durations_s": list(durations), "episodes": episodes,
                                                       "jammers": [list(j) for j in jammers],
                                                       "trajectory_episodes": 1}))
    return run


def invoke(*args: str):
    return runner.invoke(app, list(args))


def one_line_error(result, *needles: str) -> str:
    lines = [ln for ln in result.output.strip().splitlines() if ln.strip()]
    assert result.exit_code == 2 and lines and lines[-1].startswith("risjam: error:"), result.output
    assert not any(ln.startswith("risjam: error:") for ln in lines[:-1]) and "Traceback" not in result.output
    for needle in needles:
        assert needle in lines[-1], lines[-1]
    return lines[-1]


# ------------------------------------------------------------------------------------------------ the nominal column
def test_old_test_tables_get_nominal_derived_from_the_run_or_the_landmarks(tmp_path):
    run = fake_run(tmp_path / "runs", "td3", 20, jammers=(NOMINAL, MOVED), nominal_column=False)
    eps = read_table(run / "test" / "episodes.csv", TEST_EPISODES)  # from ../config.json
    raw = pd.read_csv(run / "test" / "episodes.csv")
    assert "nominal" not in raw.columns
    assert (eps.nominal == ((raw.jammer_x == -25.0) & (raw.jammer_y == -25.0))).all()
    assert eps.nominal.sum() == 2 * 3 and (~eps.nominal).sum() == 2 * 3
    gathered = tmp_path / "gathered"
    gathered.mkdir()
    raw.to_csv(gathered / "test_episodes.csv", index=False)
    pd.DataFrame({"name": ["jammer"], "x": [-60.0], "y": [-60.0], "z": [0.0]}).to_csv(gathered / "landmarks.csv",
                                                                                      index=False)
    moved = read_table(gathered / "test_episodes.csv", TEST_EPISODES)  # from landmarks.csv beside it
    assert (moved.nominal == (raw.jammer_x == -60.0)).all()
    alone = tmp_path / "alone"
    alone.mkdir()
    raw.to_csv(alone / "test_episodes.csv", index=False)
    with pytest.raises(RisjamError, match="no 'nominal' column"):
        read_table(alone / "test_episodes.csv", TEST_EPISODES)


def test_nominal_jammer_is_the_runs_q_jammer_x_then_y(tmp_path):
    """A run's nominal jammer is its scenario's (q_jammer[0], q_jammer[1]) = (x, y): with x != y, the tables
    gathered from runs written before the nominal column mark exactly the episodes at (x, y), not at (y, x)."""
    jam, mirrored = (-25.0, -40.0), (-40.0, -25.0)
    run = fake_run(tmp_path / "runs", "td3", 20, jammers=(jam, mirrored), nominal_column=False, q_jammer=jam)
    eps = G.load([run])["test_episodes"]
    assert eps.nominal.sum() == 2 * 3
    assert (eps.nominal == ((eps.jammer_x == jam[0]) & (eps.jammer_y == jam[1]))).all()


def test_a_nominal_column_that_is_not_boolean_is_a_user_error(tmp_path):
    run = fake_run(tmp_path, "td3", 20)
    df = pd.read_csv(run / "test" / "episodes.csv")
    assert df.nominal.dtype == bool  # written as True/False
    df["nominal"] = df["nominal"].astype(object)
    df.loc[0, "nominal"] = "maybe"
    df.to_csv(run / "test" / "episodes.csv", index=False)
    with pytest.raises(RisjamError, match="wrong type"):
        read_table(run / "test" / "episodes.csv", TEST_EPISODES)
    df.loc[0, "nominal"] = "False"  # text False stays False (astype(bool) would make it True)
    df.to_csv(run / "test" / "episodes.csv", index=False)
    assert not read_table(run / "test" / "episodes.csv", TEST_EPISODES).nominal.iloc[0]


def test_evaluate_marks_the_trained_jammer_nominal(tmp_path):
    from risjam.systems.untrained import reference_run
    from risjam.protocol.evaluate import evaluate
    from risjam.scenario import load_scenario

    run = reference_run("straight", load_scenario(), tmp_path)
    eps_path, steps_path = evaluate(run, [30.0], 2, [NOMINAL, MOVED], 1, tmp_path / "t")
    for path, table in ((eps_path, TEST_EPISODES), (steps_path, TEST_STEPS)):
        df = pd.read_csv(path)
        assert df.nominal.dtype == bool
        assert (df.nominal == (df.jammer_x == NOMINAL[0])).all() and df.nominal.any() and not df.nominal.all()


# --------------------------------------------------------------------------------------------------------- gathering
def test_find_runs_and_pick_test_are_deterministic(tmp_path):
    a = fake_run(tmp_path / "runs", "td3", 20)
    b = fake_run(tmp_path / "runs" / "nested", "baseline1", 0, test=None)
    assert G.find_runs(tmp_path) == sorted([a, b]) and G.find_runs(a) == [a]
    other = G.ProtocolSettings.of((5.0,), 9, [NOMINAL], 1)
    for name in ("test-b", "test-a"):
        (a / name).mkdir()
        for f in ("episodes.csv", "steps.csv"):
            (a / name / f).write_bytes((a / "test" / f).read_bytes())
    (a / "test-a" / "test_config.json").write_text(json.dumps({"durations_s": [5.0], "episodes": 9,
                                                               "jammers": [list(NOMINAL)], "trajectory_episodes": 1}))
    assert G.pick_test(a) == a / "test"  # test/ first
    assert G.pick_test(a, other) == a / "test-a"  # the one with the asked-for settings
    assert G.pick_test(a, G.ProtocolSettings.of((7.0,), 9, [NOMINAL], 1)) is None
    assert G.pick_test(a, complete_only=True) is None  # no DONE anywhere
    # where a new test goes: never over an existing one
    assert G.test_target(a, other) == a / "test-a"
    new = G.ProtocolSettings.of((5.0, 30.0), 100, [NOMINAL, MOVED], 3)
    assert G.test_target(a, new) == a / new.dir_name() and new.dir_name().startswith("test-100ep-2T-2jam-")
    assert G.test_target(b, new) == b / "test"
    import shutil

    shutil.rmtree(a / "test")
    assert G.pick_test(a) == a / "test-a"  # without test/: the first test-* by name


def test_tables_of_runs_concatenate_and_refuse_duplicates(tmp_path):
    fake_run(tmp_path / "runs", "td3", 20, seeds=(0, 1), jammers=(NOMINAL, MOVED))
    fake_run(tmp_path / "runs", "baseline1", 0)
    tabs = G.tables(G.gather([tmp_path / "runs"]))
    assert len(tabs["train"]) == 3 * 3 and len(tabs["test_episodes"]) == (2 * 2 * 2 + 2) * 3
    assert set(tabs["landmarks"].name) >= {"start", "goal", "bs", "jammer", "ris"}
    assert tuple(tabs["landmarks"].set_index("name").loc["jammer", ["x", "y"]]) == NOMINAL
    assert tabs["landmarks"].set_index("name").loc["ground", "z"] == 0.0  # the shipped floor
    legacy = fake_run(tmp_path / "legacy", "td3", 40)
    config = json.loads((legacy / "config.json").read_text())
    del config["scenario"]["z_min_m"]  # recorded before the floor existed: no ground to draw
    (legacy / "config.json").write_text(json.dumps(config))
    assert "ground" not in set(G.tables(G.gather([legacy]))["landmarks"].name)
    fake_run(tmp_path / "again", "td3", 20)
    with pytest.raises(RisjamError, match="both hold .* td3 N=20 seed 0"):
        G.load([tmp_path / "runs", tmp_path / "again"])


# ---------------------------------------------------------------------------------------------------------- plotting
def test_plot_a_run_of_your_own_skips_what_it_lacks(tmp_path):
    """A trained and tested run plots; Fig 11 (no moved jammer) is skipped with a one-line notice."""
    run = fake_run(tmp_path / "runs", "td3", 20)
    result = invoke("plot", "--run", str(run), "--fig", "4,7,11")
    assert result.exit_code == 0, result.output
    assert "fig11 skipped: no test_episodes rows with a jammer position other than the nominal" in result.output
    assert sorted(p.name for p in (run / "figures").iterdir()) == ["fig4.pdf", "fig4.png", "fig7.pdf", "fig7.png"]
    untested = fake_run(tmp_path / "runs", "ddpg", 20, test=None)
    result = invoke("plot", "--run", str(untested), "--fig", "4,7")
    assert result.exit_code == 0, result.output
    assert "fig7 skipped: missing test_episodes.csv" in result.output
    assert sorted(p.name for p in (untested / "figures").iterdir()) == ["fig4.pdf", "fig4.png"]


def test_plot_a_test_directory_a_directory_of_runs_and_a_gathered_copy_alike(tmp_path):
    fake_run(tmp_path / "runs", "td3", 20, jammers=(NOMINAL, MOVED))
    fake_run(tmp_path / "runs", "baseline1", 0)
    result = invoke("plot", "--run", str(tmp_path / "runs"), "--fig", "7,11", "--out", str(tmp_path / "a"))
    assert result.exit_code == 0, result.output
    gathered = tmp_path / "gathered"
    G.write_tables(G.tables(G.gather([tmp_path / "runs"])), gathered)
    result = invoke("plot", "--results", str(gathered), "--fig", "7,11")
    assert result.exit_code == 0, result.output
    for name in ("fig7.pdf", "fig7.png", "fig11.pdf", "fig11.png"):
        assert (tmp_path / "a" / name).read_bytes() == (gathered / "figures" / name).read_bytes(), name
    again = invoke("plot", "--results", str(gathered), "--fig", "7,11")
    assert again.exit_code == 0 and again.output.count("unchanged ") == 4 and "wrote" not in again.output
    # a test directory stands for its run with that test
    result = invoke("plot", "--results", str(tmp_path / "runs" / "td3-N20" / "test"), "--fig", "7")
    assert result.exit_code == 0, result.output
    assert (tmp_path / "runs" / "td3-N20" / "test" / "figures" / "fig7.png").is_file()


@pytest.mark.parametrize("args, needle", [
    (("--run", "{tmp}/runs/td3-N20", "--run", "{tmp}/runs/baseline1-N0"), "needs --out"),
    (("--run", "{tmp}/nothing-here"), "no such directory"),
    (("--run", "{tmp}/empty"), "neither a run directory"),
    (("--run", "{tmp}/runs", "--run", "{tmp}/dup", "--out", "{tmp}/o"), "plot them separately"),
])
def test_plot_user_errors_are_one_line(tmp_path, args, needle):
    fake_run(tmp_path / "runs", "td3", 20)
    fake_run(tmp_path / "runs", "baseline1", 0)
    fake_run(tmp_path / "dup", "td3", 20)
    (tmp_path / "empty").mkdir()
    one_line_error(invoke("plot", *(a.format(tmp=tmp_path) for a in args)), needle)


# ---------------------------------------------------------------------------------------------------- reproduce-all
def test_reproduce_all_writes_to_a_scratch_directory_unless_told(tmp_path, monkeypatch):
    import risjam.orchestration.reproduce as reproduce

    seen: list[Path] = []
    monkeypatch.setattr(reproduce, "reproduce_all", lambda profile, out, **kw: seen.append(Path(out)))
    monkeypatch.chdir(tmp_path)
    assert invoke("reproduce-all", "--profile", "smoke").exit_code == 0
    assert seen == [Path("risjam-runs")] and not (tmp_path / "results").exists()
    assert invoke("reproduce-all", "--profile", "smoke", "--out", "results").exit_code == 0
    assert seen[-1] == Path("results")


def test_reproduce_all_no_beyond_skips_the_extension_experiments(tmp_path):
    out = tmp_path / "out"
    result = invoke("reproduce-all", "--profile", "smoke", "--systems", "straight-cophase-N20", "--no-beyond",
                    "--workers", "1", "--out", str(out))
    assert result.exit_code == 0, result.output
    assert G.gathered_table(out, "test_episodes") is not None and (out / "claims.md").is_file()
    assert not list(out.glob("beyond_*"))


def test_reproduce_all_experiments_runs_only_the_named_beyond_experiments(tmp_path):
    out = tmp_path / "out"
    result = invoke("reproduce-all", "--profile", "smoke", "--systems", "straight-cophase-N20", "--experiments",
                    "ris-size", "--workers", "1", "--out", str(out))
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in out.glob("beyond_*")) == ["beyond_ris_size.csv", "beyond_ris_size.json"]
    assert "beyond-ris-size completed" in result.output


@pytest.mark.parametrize("value, message", [("csi,colour", "colour is not one of csi,"), (" , ", "an empty item"),
                                            ("csi,,ris-size", "an empty item")])
def test_reproduce_all_rejects_a_bad_experiments_list(tmp_path, value, message):
    out = tmp_path / "out"
    result = invoke("reproduce-all", "--profile", "smoke", "--experiments", value, "--out", str(out))
    one_line_error(result, message, "phase-bits")
    assert not out.exists()


def test_reproduce_all_refuses_a_run_made_with_another_profile(tmp_path):
    out = tmp_path / "out"
    fake_run(out / "runs", "td3", 20, profile="paper")
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    result = invoke("reproduce-all", "--profile", "smoke", "--systems", "td3-N20,ddpg-N20", "--out", str(out))
    one_line_error(result, "td3-N20 was trained with profile paper, 3000 episodes", "smoke, 3 episodes")
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
    assert not (out / "runs" / "ddpg-N20").exists()  # refused before any work


def test_reproduce_all_never_replaces_an_existing_test(tmp_path):
    """A user's own test of a run stays; the protocol's test goes into its own directory and is what gets gathered."""
    from risjam.systems.untrained import reference_run
    from risjam.protocol.evaluate import evaluate
    from risjam.orchestration.reproduce import reproduce_all
    from risjam.scenario import load_scenario

    out = tmp_path / "out"
    run = reference_run("straight-cophase", load_scenario(), out / "runs")
    evaluate(run, [10.0], 2, None, 1, run / "test")  # the user's: 2 episodes at T = 10 s
    mine = {p.name: p.read_bytes() for p in (run / "test").iterdir()}
    profile = get_profile("smoke")
    lines: list[str] = []
    reproduce_all(profile, out, max_workers=1, echo=lines.append, systems=(("straight-cophase", 20),), beyond=False)
    assert {p.name: p.read_bytes() for p in (run / "test").iterdir()} == mine
    (named,) = [p for p in run.iterdir() if p.name.startswith("test-")]
    assert (named / "DONE").is_file()
    eps = G.gathered_table(out, "test_episodes")  # gathered from the runs listed in gathered.json
    assert sorted(eps.duration_s.unique()) == list(profile.durations_s)
    assert (eps.groupby("duration_s").size() == profile.test_episodes).all()
    lines.clear()
    reproduce_all(profile, out, max_workers=1, echo=lines.append, systems=(("straight-cophase", 20),), beyond=False)
    assert any("straight-cophase-N20 skipped" in ln for ln in lines), lines
    assert sorted(p.name for p in run.iterdir() if p.name.startswith("test")) == sorted(["test", named.name])


def test_add_nominal_rewrites_old_tables_with_only_the_new_column(tmp_path):
    run = fake_run(tmp_path / "res" / "runs", "td3", 20, jammers=(NOMINAL, MOVED), nominal_column=False)
    new = fake_run(tmp_path / "res" / "runs", "ddpg", 20)
    before = {p: p.read_bytes() for p in (tmp_path / "res").rglob("*.csv")}
    assert sorted(G.add_nominal(tmp_path / "res")) == [run / "test" / "episodes.csv", run / "test" / "steps.csv"]
    for path, old in before.items():
        now = pd.read_csv(path)
        if path.parent.parent == run:
            assert now.nominal.dtype == bool and (now.nominal == (now.jammer_x == NOMINAL[0])).all()
            assert now.drop(columns="nominal").equals(pd.read_csv(io.BytesIO(old)))
        else:
            assert path.read_bytes() == old, path  # tables that have the column are left alone
    assert new.is_dir() and G.add_nominal(tmp_path / "res") == []


# ---------------------------------------------------------------------------------------------------- provenance
def test_git_commit_never_takes_the_index_lock(monkeypatch):
    """Every git call of the provenance runs with GIT_OPTIONAL_LOCKS=0 (a status then never writes the index, so a
    run cannot collide with the user's git work, nor leave index.lock when stopped); the sha is git's own."""
    import subprocess

    from risjam.storage import rundir

    calls = []
    real = subprocess.run

    def spy(cmd, **kw):
        calls.append((cmd, kw.get("env", {}).get("GIT_OPTIONAL_LOCKS")))
        return real(cmd, **kw)

    monkeypatch.setattr(rundir.subprocess, "run", spy)
    got = rundir.git_commit()
    assert calls and all(lock == "0" for _, lock in calls)
    root = Path(rundir.__file__).resolve().parents[2]
    head = real(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True)
    if head.returncode == 0:  # inside a checkout (CI clones it)
        assert got.removesuffix("-dirty") == head.stdout.strip()


# -------------------------------------------------------------------------------------------- more seeds of a system
def _results_with_index(root: Path) -> Path:
    """results/ with td3 N=20 seeds 0-1, baseline1 and "wild" N=20 (listed after td3) seed 0 in runs/, all tested,
    listed in gathered.json."""
    for run, seeds in ((fake_run(root / "runs", "td3", 20, seeds=(0, 1)), [0, 1]),
                       (fake_run(root / "runs", "baseline1", 0), [0]), (fake_run(root / "runs", "wild", 20), [0])):
        config = json.loads((run / "config.json").read_text())
        config["profile"]["seeds"] = seeds
        (run / "config.json").write_text(json.dumps(config))
        (run / "test" / "DONE").write_text("")
    G.write_index(root, G.gather([root / "runs"]))
    return root


def _more(root: Path, seeds, sub: str = "more", **kw) -> Path:
    run = fake_run(root / "runs" / sub, "td3", 20, seeds=seeds, **kw)
    config = json.loads((run / "config.json").read_text())
    config["profile"]["seeds"] = list(seeds)
    config["git_commit"] = "another"  # provenance may differ
    (run / "config.json").write_text(json.dumps(config))
    if (run / "test").is_dir():
        (run / "test" / "DONE").write_text("")
    return run


def test_add_seeds_extends_a_system_and_every_gathered_table_has_them(tmp_path):
    """The reference: the two runs' own tables, concatenated by hand.  Bugs caught: the new run appended at the end
    (after another system), its seeds missing from the gathered tables."""
    root = _results_with_index(tmp_path)
    more = _more(root, (2, 3))
    G.add_seeds(root, [more])
    runs = G.indexed_runs(root)
    names = [r.path.relative_to(root).as_posix() for r in runs]
    assert names.index("runs/more/td3-N20") == names.index("runs/td3-N20") + 1
    eps = G.gathered_table(root, "test_episodes")
    td3 = eps[eps.algo == "td3"].sort_values(["seed", "duration_s", "episode"]).reset_index(drop=True)
    own = pd.concat([read_table(root / "runs" / "td3-N20" / "test" / "episodes.csv", TEST_EPISODES),
                     read_table(more / "test" / "episodes.csv", TEST_EPISODES)])
    own = own.sort_values(["seed", "duration_s", "episode"]).reset_index(drop=True)
    pd.testing.assert_frame_equal(td3[own.columns], own, check_dtype=False)
    assert sorted(G.gathered_table(root, "train").query("algo == 'td3'").seed.unique()) == [0, 1, 2, 3]


@pytest.mark.parametrize("case, needle", [
    ("overlap", "seeds [1] are already in"),
    ("other-hp", "differs from td3-N20 in"),
    ("untested", "no complete test"),
    ("outside", "not inside"),
    ("listed", "already in"),
    ("other-test", "no complete test with the protocol settings"),
])
def test_add_seeds_refuses_what_is_not_more_seeds_and_leaves_the_index_as_it_was(tmp_path, case, needle):
    root = _results_with_index(tmp_path / "results")
    before = (root / G.INDEX).read_bytes()
    if case == "overlap":
        run = _more(root, (1, 2))
    elif case == "other-hp":
        run = _more(root, (2, 3))
        config = json.loads((run / "config.json").read_text())
        config["scenario"]["zeta"] = 0.5
        (run / "config.json").write_text(json.dumps(config))
    elif case == "untested":
        run = _more(root, (2, 3), test=None)
    elif case == "outside":
        run = _more(tmp_path / "elsewhere", (2, 3))
    elif case == "listed":
        run = root / "runs" / "td3-N20"
    else:
        run = _more(root, (2, 3), durations=(30.0,))
    result = invoke("results", "add-seeds", str(root), str(run))
    one_line_error(result, needle)
    assert (root / G.INDEX).read_bytes() == before
    if case == "other-test":  # it names the setting and gives the command that flies the listed run's protocol
        want = G.ProtocolSettings.read(root / "runs" / "td3-N20" / "test")
        assert "its test has durations_s [30] (not [" in result.output
        assert f"run risjam test --run {run} {want.test_options()}" in result.output
    # and two new runs that overlap each other are refused together
    if case == "overlap":
        a, b = _more(root, (4, 5), sub="a"), _more(root, (5, 6), sub="b")
        with pytest.raises(RisjamError, match=r"seeds \[5\]"):
            G.add_seeds(root, [a, b])
        assert (root / G.INDEX).read_bytes() == before


def test_the_suggested_test_command_flies_the_listed_protocol(tmp_path):
    """``ProtocolSettings.test_options``, the fix add-seeds names, given to ``risjam test`` on a real run writes a
    test with exactly those settings (two jammers, one T, a few episodes: every option it spells)."""
    import shlex

    from risjam.systems.training import golden_run

    run = golden_run(tmp_path / "runs")
    want = G.ProtocolSettings.of([30.0], 3, [[-25.0, -25.0], [10.0, -40.0]], 1)
    result = invoke("test", "--run", str(run), *shlex.split(want.test_options()))
    assert result.exit_code == 0, result.output
    assert G.ProtocolSettings.read(G.pick_test(run, want, complete_only=True)) == want


def test_beyond_experiments_other_than_validity_fly_each_systems_first_run(tmp_path):
    """Runs adding seeds are flown by validity only (its claims need them); ``risjam beyond`` on a results directory
    picks what reproduce-all picks.  Bugs caught: the added run in csi's inputs, or missing from validity's."""
    from risjam.cli import _beyond_source
    from risjam.orchestration.reproduce import ALL_SEEDS_BEYOND, beyond_inputs

    root = _results_with_index(tmp_path)
    assert _beyond_source("jammer-motion", root) == root  # nothing added: the results directory as before
    more = _more(root, (2, 3))
    G.add_seeds(root, [more])
    assert G.more_seeds(G.indexed_runs(root)) == {more}
    runs = G.indexed_runs(root)
    for name in ("jammer-motion", "phase-bits", *ALL_SEEDS_BEYOND):
        used = [r.path for r in beyond_inputs(name, runs)]
        assert (more in used) == (name in ALL_SEEDS_BEYOND), name
        assert root / "runs" / "td3-N20" in used
        assert _beyond_source(name, root) == used


def test_first_seeds_verdicts_are_the_verdicts_without_the_added_run(tmp_path):
    """claims.csv's *_first_seeds columns equal the claims of the same results without the added run, and differ
    from the verdict's own columns once the added seeds differ.  Bugs caught: the added rows kept (first == all),
    the wrong rows dropped (first != the results without them)."""
    import shutil

    from risjam.stats.claims import compute
    from risjam.storage.schema import write_table

    root = _results_with_index(tmp_path / "results")
    before = tmp_path / "before"
    shutil.copytree(root, before)
    more = _more(root, (2, 3))
    eps = read_table(more / "test" / "episodes.csv", TEST_EPISODES)
    eps["mean_rate"] += 1.0 + 0.1 * eps.seed  # seeds of their own
    write_table(eps, more / "test" / "episodes.csv", TEST_EPISODES)
    G.add_seeds(root, [more])
    alone = compute(before)["claims"].set_index("claim_id")
    got = compute(root)["claims"].set_index("claim_id")
    assert len(got) and got.index.equals(alone.index)
    assert set(got.seeds_a[got.system_a == "td3 N=20"]) == {4}
    np.testing.assert_array_equal(got.diff_first_seeds, alone["diff"])
    assert (got.verdict_first_seeds == alone.verdict).all()
    assert (alone.diff_first_seeds.equals(alone["diff"]))  # nothing added: the same columns
    rate = (got.system_a.str.contains("td3 N=20") & (got.metric == "mean_rate") & ~got.duration.str.contains("slope"))
    assert rate.any() and (got["diff"][rate] != got.diff_first_seeds[rate]).all()  # the added seeds' rates differ
