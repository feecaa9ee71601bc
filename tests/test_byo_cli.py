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
