"""The CLI: user errors are one line on stderr with exit status 2, and never touch earlier results."""

from __future__ import annotations

import os
import re
from pathlib import Path

import pytest
from typer.testing import CliRunner

from risjam.cli import app

runner = CliRunner()


def run(*args: str):
    return runner.invoke(app, list(args))


def assert_user_error(result, *needles: str) -> None:
    assert result.exit_code == 2, result.output
    lines = [ln for ln in result.output.strip().splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("risjam: error:"), result.output
    for needle in needles:
        assert needle in lines[0]


def test_help_lists_every_command():
    out = run("--help").output
    for cmd in ("train", "test", "baseline", "plot", "reproduce-all", "scenario"):
        assert cmd in out


def test_scenario_show_applies_overrides():
    result = run("scenario", "show", "--N", "40", "--set", "p_jam_dbm=20")
    assert result.exit_code == 0, result.output
    values = dict(re.split(r"\s{2,}", ln.strip(), maxsplit=1) for ln in result.output.splitlines() if ln.strip())
    assert values["n_y"] == "8" and values["p_jam_dbm"] == "20.0"
    assert float(values["p_jam_w (derived)"]) == pytest.approx(0.1)


@pytest.mark.parametrize("args, needles", [
    (("scenario", "show", "--set", "v_min=80"), ("v_min",)),
    (("scenario", "show", "--set", "zeta=abc"), ("zeta",)),
    (("scenario", "show", "--set", "warp_drive=1"), ("warp_drive",)),
    (("scenario", "show", "--set", "novalue"), ("novalue",)),
    (("scenario", "show", "--N", "0"), ("N",)),
    (("train", "--algo", "ppo"), ("ppo",)),
    (("train", "--profile", "huge"), ("huge",)),
    (("train", "--seeds", "0,x"), ("--seeds",)),
    (("baseline", "magic"), ("magic",)),
])
def test_bad_input_is_one_line_exit_2(args, needles):
    assert_user_error(run(*args), *needles)


def test_missing_run_directory(tmp_path: Path):
    assert_user_error(run("test", "--run", str(tmp_path / "nope")), "nope")


def test_corrupt_csv_for_plot_leaves_outputs_alone(tmp_path: Path):
    (tmp_path / "train.csv").write_text("algo,seed\n\x00garbage,\n")
    out = tmp_path / "figs"
    out.mkdir()
    keep = out / "fig4.png"
    keep.write_bytes(b"earlier result")
    result = run("plot", "--fig", "4", "--results", str(tmp_path), "--out", str(out))
    assert_user_error(result)
    assert keep.read_bytes() == b"earlier result"


def test_train_test_and_baselines_from_the_cli(tmp_path: Path):
    """`risjam train/baseline/test` end to end on a tiny schedule; a repeated train refuses to overwrite."""
    out = tmp_path / "runs"
    fast = ["--profile", "smoke", "--episodes", "2", "--set", "horizon_s=3", "--out", str(out)]
    r = run("train", "--algo", "td3", "--N", "40", *fast)
    assert r.exit_code == 0, r.output
    run_dir = out / "td3-N40"
    assert (run_dir / "DONE").is_file() and (run_dir / "policy.pt").is_file()
    before = (run_dir / "train.csv").read_bytes()
    assert_user_error(run("train", "--algo", "td3", "--N", "40", *fast), "not empty")
    assert (run_dir / "train.csv").read_bytes() == before
    r = run("test", "--run", str(run_dir), "--episodes", "4", "--durations", "5,10", "--jammer", "0,0")
    assert r.exit_code == 0, r.output
    import pandas as pd

    eps = pd.read_csv(run_dir / "test" / "episodes.csv")
    assert len(eps) == 8 and set(eps.jammer_x) == {0.0}
    for kind, name in (("no-ris", "baseline1-N0"), ("dinkelbach", "baseline2-N20")):
        r = run("baseline", kind, "--N", "20", *fast)
        assert r.exit_code == 0, r.output
        assert (out / name / "DONE").is_file()
    assert_user_error(run("test", "--run", str(run_dir), "--jammer", "1,2,3"), "--jammer")


def test_corrupt_run_config_is_a_user_error(tmp_path: Path):
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    (run_dir / "config.json").write_text('{"algo": "td3", "scenario": {"n_x": 5, "n_y": 4}}')
    assert_user_error(run("test", "--run", str(run_dir), "--episodes", "2"), "config.json")
    (run_dir / "config.json").write_text("{not json")
    assert_user_error(run("test", "--run", str(run_dir)), "corrupt")


def test_resume_without_readable_checkpoint_is_a_user_error(tmp_path: Path):
    """A run with train.csv but a missing or corrupt checkpoint: resume is one line, exit 2, run dir untouched."""
    args = ["train", "--N", "20", "--profile", "smoke", "--episodes", "2", "--set", "horizon_s=1", "--out",
            str(tmp_path)]
    assert run(*args).exit_code == 0
    run_dir = tmp_path / "td3-N20"
    (run_dir / "DONE").unlink()  # as if interrupted after its last checkpoint
    ck = run_dir / "checkpoints" / "latest.pt"
    for damage in (b"\x00garbage", None):
        if damage is None:
            ck.unlink()
        else:
            ck.write_bytes(damage)
        before = {p: p.read_bytes() for p in run_dir.rglob("*") if p.is_file()}
        assert_user_error(run(*args, "--resume"), "checkpoint")
        assert {p: p.read_bytes() for p in run_dir.rglob("*") if p.is_file()} == before


UNWRITABLE_OUT_COMMANDS = [
    ("train", "--profile", "smoke", "--episodes", "1"),
    ("baseline", "no-ris", "--profile", "smoke", "--episodes", "1"),
    ("test", "--run", "{tmp}/run"),  # the output is checked before the run dir
    ("plot", "--results", "{tmp}"),
    ("reproduce-all", "--profile", "smoke", "--episodes", "1"),
]


@pytest.mark.parametrize("cmd", UNWRITABLE_OUT_COMMANDS, ids=lambda c: c[0])
@pytest.mark.parametrize("where", ["file", "under-file"])
def test_out_under_a_regular_file_is_a_user_error(tmp_path: Path, cmd, where):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    out = blocker if where == "file" else blocker / "sub"
    result = run(*(a.format(tmp=tmp_path) for a in cmd), "--out", str(out))
    assert_user_error(result, f"cannot write to {out}", "Not a directory")
    assert blocker.read_text() == "x" and sorted(p.name for p in tmp_path.iterdir()) == ["file"]


@pytest.mark.skipif(not hasattr(os, "geteuid") or os.geteuid() == 0, reason="root may write to read-only directories")
@pytest.mark.parametrize("cmd", UNWRITABLE_OUT_COMMANDS, ids=lambda c: c[0])
@pytest.mark.parametrize("sub", ["", "sub"])
def test_out_in_a_read_only_directory_is_a_user_error(tmp_path: Path, cmd, sub):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        out = ro / sub if sub else ro
        result = run(*(a.format(tmp=tmp_path) for a in cmd), "--out", str(out))
        assert_user_error(result, f"cannot write to {out}", "Permission denied")
        assert list(ro.iterdir()) == []
    finally:
        ro.chmod(0o755)
