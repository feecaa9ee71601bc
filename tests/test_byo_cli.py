"""Small frictions a new user met: --version, an empty grid item, an empty --out left behind, beyond's default out."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

import risjam
from risjam.cli import app
from risjam.errors import RisjamError

runner = CliRunner()


def test_version():
    r = runner.invoke(app, ["--version"])
    assert r.exit_code == 0 and r.output.strip() == f"risjam {risjam.__version__}"


@pytest.mark.parametrize("item", ["zeta=1,,3", "zeta=1,3,", "zeta=,1"])
def test_sweep_grid_with_an_empty_item_is_an_error(item):
    from risjam.orchestration.sweep import parse_axes

    with pytest.raises(RisjamError, match="empty item"):
        parse_axes([item], "--grid")
    assert parse_axes(["zeta=1,3"], "--grid") == {"zeta": ["1", "3"]}


@pytest.mark.parametrize("fig", ["16", "7"])
def test_plot_that_draws_nothing_leaves_no_empty_out_dir(tmp_path: Path, fig):
    """--fig 16 (unknown) and --fig 7 of a directory without tables: exit 2, and no X/ (nor its new parent)."""
    src = tmp_path / "src"
    src.mkdir()
    out = tmp_path / "new" / "X"
    r = runner.invoke(app, ["plot", "--results", str(src), "--fig", fig, "--out", str(out)])
    assert r.exit_code == 2, r.output
    assert not out.exists() and not out.parent.exists()
    kept = tmp_path / "kept"
    kept.mkdir()
    r = runner.invoke(app, ["plot", "--results", str(src), "--fig", fig, "--out", str(kept)])
    assert r.exit_code == 2 and kept.is_dir()  # a directory that was there stays


def test_beyond_never_writes_into_a_committed_reproduction_by_default(tmp_path: Path):
    """A results directory with REPORT.md is written only when --out names it; the error comes before any work."""
    res = tmp_path / "results"
    res.mkdir()
    (res / "REPORT.md").write_text("committed")
    r = runner.invoke(app, ["beyond", "phase-bits", "--results", str(res), "--episodes", "2"])
    assert r.exit_code == 2 and "--out" in r.output, r.output
    assert sorted(p.name for p in res.iterdir()) == ["REPORT.md"]
    from risjam.protocol.beyond import default_out

    assert default_out(res, res) == res and default_out(tmp_path, None) == tmp_path


def test_two_runs_of_one_algorithm_overlay_with_a_label(tmp_path: Path):
    """train --label: its train.csv and test rows carry the label, so plot --run A --run B no longer collides."""
    import pandas as pd

    fast = ["--algo", "td3", "--N", "5", "--profile", "smoke", "--episodes", "2", "--set", "horizon_s=3"]
    r = runner.invoke(app, ["train", *fast, "--out", str(tmp_path / "a")])
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["train", *fast, "--out", str(tmp_path / "b"), "--label", "td3-again"])
    assert r.exit_code == 0, r.output
    a, b = tmp_path / "a" / "td3-N5", tmp_path / "b" / "td3-again-N5"
    for run in (a, b):
        r = runner.invoke(app, ["test", "--run", str(run), "--durations", "3", "--episodes", "2"])
        assert r.exit_code == 0, r.output
    assert set(pd.read_csv(b / "train.csv").algo) == {"td3-again"}
    assert set(pd.read_csv(next(iter(b.glob("test/episodes.csv*")))).algo) == {"td3-again"}
    assert set(pd.read_csv(a / "train.csv").algo) == {"td3"}  # no label: the committed naming, unchanged
    r = runner.invoke(app, ["plot", "--run", str(a), "--run", str(b), "--fig", "7", "--out", str(tmp_path / "f")])
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["train", *fast, "--out", str(tmp_path / "c"), "--label", "td3"])
    assert r.exit_code == 2 and "built-in" in r.output and not (tmp_path / "c").exists()


# ------------------------------------------------------------------------- bring your own agent: errors and re-scoring
import hashlib  # noqa: E402
import sys  # noqa: E402
import json  # noqa: E402
import textwrap  # noqa: E402
import warnings  # noqa: E402

import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

N5 = ["--N", "5", "--durations", "5", "--episodes", "3", "--trajectories", "1"]


def _one_line_error(r, needle: str) -> None:
    assert r.exit_code == 2, r.output
    lines = r.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("risjam: error: ") and needle in lines[0], r.output


@pytest.fixture
def policies(tmp_path: Path, monkeypatch) -> Path:
    (tmp_path / "pols.py").write_text(textwrap.dedent("""
        import numpy as np
        def hover(obs):
            return np.zeros((len(obs), 8))
        def forward(obs):
            a = np.zeros((len(obs), 8)); a[:, 5] = 1.0
            return a
        def loud(obs):  # entries 5 and 6 of 8 outside [-1, 1]: 25 % of the entries
            a = np.zeros((len(obs), 8)); a[:, 5] = 5.0; a[:, 6] = -1.5
            return a
        def loud_clipped(obs):
            a = np.zeros((len(obs), 8)); a[:, 5] = 1.0; a[:, 6] = -1.0
            return a
        def broken(obs):
            raise ValueError("my bug\\nsecond line")
    """))
    monkeypatch.chdir(tmp_path)
    monkeypatch.delitem(sys.modules, "pols", raising=False)  # this test's pols.py, not an earlier test's
    return tmp_path


def test_bring_your_own_errors_are_one_line(policies: Path):
    """A policy that raises, --label "", --sb3-algo without --sb3, re-testing a scored run, compare with two runs of
    one label: one line each, exit 2, nothing written."""
    _one_line_error(runner.invoke(app, ["test", "--policy", "pols:broken", *N5, "--out", "b"]),
                    "policy of seed 0 raised ValueError: my bug")
    assert not (policies / "b").exists()
    _one_line_error(runner.invoke(app, ["test", "--policy", "pols:hover", "--label", "", *N5, "--out", "e"]),
                    "label ''")
    assert not (policies / "e").exists()
    _one_line_error(runner.invoke(app, ["test", "--policy", "pols:hover", "--sb3-algo", "TD3", *N5]), "--sb3")
    r = runner.invoke(app, ["test", "--policy", "pols:hover", *N5, "--out", "h1"])
    assert r.exit_code == 0, r.output
    assert "--run results" in r.output  # the next: hint plots beside the committed systems
    before = sorted(p.name for p in (policies / "h1").rglob("*"))
    _one_line_error(runner.invoke(app, ["test", "--run", "h1", "--durations", "10", "--episodes", "2"]),
                    "scored policy run")
    assert sorted(p.name for p in (policies / "h1").rglob("*")) == before
    assert runner.invoke(app, ["test", "--policy", "pols:hover", *N5, "--out", "h2"]).exit_code == 0
    from risjam.systems.untrained import reference_run
    from risjam.protocol.evaluate import evaluate as protocol
    from risjam.scenario import load_scenario

    protocol(reference_run("straight", load_scenario({"N": 5}), policies / "res" / "runs"), [5.0], 3)
    _one_line_error(runner.invoke(app, ["compare", "--run", "h1", "--run", "h2", "--results", "res"]),
                    "both hold system hover N=5")
    assert not (policies / "h1" / "compare.csv").exists()


def test_out_of_bound_actions_warn_once_with_the_fraction(policies: Path):
    """Actions of 5.0 and -1.5 are clipped by the simulator: the score equals the clipped policy's, and one warning
    says 25 % of the entries were clipped (also recorded in test_config.json)."""
    r = runner.invoke(app, ["test", "--policy", "pols:loud", *N5, "--out", "loud"])
    assert r.exit_code == 0, r.output
    assert r.output.count("risjam: warning:") == 1 and "25 % of the action entries" in r.output, r.output
    assert json.loads((policies / "loud" / "test" / "test_config.json").read_text())["actions_clipped_fraction"] == 0.25
    r = runner.invoke(app, ["test", "--policy", "pols:loud_clipped", *N5, "--out", "clipped"])
    assert r.exit_code == 0 and "warning" not in r.output, r.output
    a, b = (pd.read_csv(next((policies / d).glob("test/episodes.csv*"))) for d in ("loud", "clipped"))
    np.testing.assert_array_equal(a.final_distance, b.final_distance)
    np.testing.assert_array_equal(a.mean_rate, b.mean_rate)
    import risjam

    with warnings.catch_warnings(record=True) as got:
        warnings.simplefilter("always")
        import pols

        risjam.evaluate(pols.loud, N=5, label="api", out="api", durations=[5], episodes=2)
    assert len([w for w in got if "clipped" in str(w.message)]) == 1


def test_replace_rescores_a_policy_run_in_place_atomically(policies: Path, monkeypatch):
    """--replace re-scores the policy run at --out (new rows, new config); a non-policy directory is refused; an
    interrupted re-score leaves the earlier run byte for byte."""
    assert runner.invoke(app, ["test", "--policy", "pols:hover", "--label", "mine", *N5, "--out", "mine"]).exit_code == 0
    _one_line_error(runner.invoke(app, ["test", "--policy", "pols:forward", "--label", "mine", *N5, "--out", "mine"]),
                    "--replace")
    snapshot = {p.relative_to(policies): p.read_bytes() for p in (policies / "mine").rglob("*") if p.is_file()}
    import risjam.protocol.evaluate as protocol_module

    real = protocol_module.rollout

    def interrupted(*args, **kwargs):
        real(*args, **kwargs)
        raise KeyboardInterrupt

    monkeypatch.setattr(protocol_module, "rollout", interrupted)
    r = runner.invoke(app, ["test", "--policy", "pols:forward", "--label", "mine", *N5, "--out", "mine", "--replace"])
    assert r.exit_code != 0
    monkeypatch.setattr(protocol_module, "rollout", real)
    assert {p.relative_to(policies): p.read_bytes() for p in (policies / "mine").rglob("*") if p.is_file()} == snapshot
    assert [p.name for p in policies.iterdir() if p.name.startswith(".")] == []  # no staging left behind
    r = runner.invoke(app, ["test", "--policy", "pols:forward", "--label", "mine", *N5, "--out", "mine", "--replace"])
    assert r.exit_code == 0 and "re-scored" in r.output, r.output
    cfg = json.loads((policies / "mine" / "config.json").read_text())
    assert cfg["policy"] == "--policy pols:forward"
    (o,) = cfg["policy_origin"]
    assert o["object"] == "pols:forward" and o["source_file"] == "pols.py"
    assert o["source_sha256"] == hashlib.sha256((policies / "pols.py").read_bytes()).hexdigest()
    assert {"risjam", "numpy", "torch"} <= set(cfg["versions"])
    (policies / "plain").mkdir()
    (policies / "plain" / "notes.txt").write_text("mine")
    _one_line_error(runner.invoke(app, ["test", "--policy", "pols:hover", *N5, "--out", "plain", "--replace"]),
                    "not a scored policy run")
    assert (policies / "plain" / "notes.txt").read_text() == "mine"


def test_compare_of_one_learned_seed_gives_the_within_seed_ci(policies: Path):
    """One learned seed: the CI over seeds is unbounded and the verdict Inconclusive, and the CI within that seed is
    given, labelled; scripted (--scripted) the same policy gets a bounded CI of its own.  P(A better) counts ties half:
    hovering never reaches q_F, nor does the reference in 5 s, so "reached" is 0.50."""
    from risjam.systems.untrained import reference_run
    from risjam.protocol.evaluate import evaluate as protocol
    from risjam.scenario import load_scenario

    protocol(reference_run("straight", load_scenario({"N": 5}), policies / "res" / "runs"), [5.0], 6)
    for flag, out in (("--learned", "one"), ("--scripted", "fixed")):
        r = runner.invoke(app, ["test", "--policy", "pols:hover", flag, "--label", out, "--N", "5", "--durations", "5",
                                "--episodes", "6", "--out", out])
        assert r.exit_code == 0, r.output
        r = runner.invoke(app, ["compare", "--run", out, "--results", "res"])
        assert r.exit_code == 0, r.output
        df = pd.read_csv(policies / out / "compare.csv")
        md = (policies / out / "compare.md").read_text()
        assert "ties counting half" in md
        reached = df[df.metric == "reached"].iloc[0]
        assert reached.p_better == 0.5
        dist = df[df.metric == "final_distance"].iloc[0]
        if out == "one":
            assert dist.ci_lo == -np.inf and dist.ci_hi == np.inf and dist.verdict == "Inconclusive"
            assert np.isfinite([dist.ci_lo_within_seed, dist.ci_hi_within_seed]).all()
            assert dist.ci_lo_within_seed > 0  # hovering ends farther from q_F in every resample
            assert "within A's seed [" in md and "single training seed" in md and "within A's seed" in r.output
        else:
            assert np.isfinite([dist.ci_lo, dist.ci_hi]).all() and dist.verdict == "Worse"
            assert "ci_lo_within_seed" not in df.columns and "within A's seed" not in md
