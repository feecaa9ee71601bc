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
    assert_user_error(run("train", "--algo", "td3", "--N", "40", *fast), "not empty", "--resume")
    assert (run_dir / "train.csv").read_bytes() == before
    r = run("test", "--run", str(run_dir), "--episodes", "4", "--durations", "5,10", "--jammer", "0,0")
    assert r.exit_code == 0, r.output
    import pandas as pd

    eps = pd.read_csv(run_dir / "test" / "episodes.csv")
    assert len(eps) == 8 and set(eps.jammer_x) == {0.0}
    # the closing summary: one row per T with the mean rate, mean final distance and reached fraction of episodes.csv
    rows = [ln.split() for ln in r.output.splitlines() if re.match(r"^\s+(5|10)\s", ln)]
    assert [float(row[0]) for row in rows] == [5.0, 10.0]
    for row in rows:
        e = eps[eps.duration_s == float(row[0])]
        assert row[1:] == [f"{e.mean_rate.mean():.3f}", f"{e.final_distance.mean():.1f}", f"{e.reached.mean():.2f}"]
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


# ----------------------------------------------------------------------------------------------- output and defaults
def _walk(cmd, path=()):
    yield path, cmd
    for name, sub in getattr(cmd, "commands", {}).items():
        yield from _walk(sub, (*path, name))


def test_every_option_of_every_command_has_help():
    import typer.main

    missing = [f"{' '.join(path)} {p.opts[0] if getattr(p, 'opts', None) else p.name}"
               for path, cmd in _walk(typer.main.get_command(app)) for p in cmd.params
               if not (getattr(p, "help", None) or "").strip()]
    assert missing == []


@pytest.mark.parametrize("command", ["train", "baseline", "reproduce-all", "sweep"])
def test_one_default_profile_stated_in_the_help(command):
    import typer.main

    from risjam.profiles import DEFAULT_PROFILE

    cmd = typer.main.get_command(app).commands[command]
    (param,) = [p for p in cmd.params if p.name == "profile"]
    assert param.default == DEFAULT_PROFILE == "smoke"
    assert f"default: {DEFAULT_PROFILE}" in param.help.lower() or param.show_default


@pytest.mark.parametrize("args, message", [
    (("test", "--run", "x", "--durations", "5,-10"), "--durations 5,-10: -10 is not a positive duration"),
    (("test", "--run", "x", "--durations", "5,,10"), "--durations 5,,10: an empty item"),
    (("test", "--run", "x", "--durations", "5,ten"), "--durations 5,ten: ten is not a positive duration"),
    (("test", "--run", "x", "--jammer", "1,y"), "--jammer 1,y: y is not a number"),
    (("test", "--run", "x", "--jammer", "1,2,3"), "--jammer 1,2,3: expected x,y"),
    (("test", "--run", "x", "--episodes", "0"), "--episodes 0: 0 is not a positive number"),
    (("train", "--seeds", "0,-1"), "--seeds 0,-1: -1 is not a seed"),
    (("train", "--seeds", "0,1,0"), "--seeds 0,1,0: 0 is given twice"),
    (("train", "--seeds", "0,,1"), "--seeds 0,,1: an empty item"),
    (("train", "--episodes", "-3"), "--episodes -3: -3 is not a positive number"),
    (("train", "--profile", "quik"), "did you mean 'quick'"),
    (("train", "--algo", "td4"), "did you mean 'td3'"),
    (("train", "--hp", "critc_lr=1e-4"), "unknown hyperparameter 'critc_lr' for TD3Config (did you mean 'critic_lr'?)"),
    (("scenario", "show", "--set", "zetta=2"), "unknown scenario key 'zetta' (did you mean 'zeta'?)"),
    (("baseline", "dinkelbch"), "did you mean 'dinkelbach'"),
    (("baseline", "planner", "--hp", "draw=8"), "unknown planner setting 'draw' (did you mean 'draws'?)"),
    (("baseline", "planner", "--durations", "5,0"), "--durations 5,0: 0 is not a positive duration"),
    (("sweep", "--systems", "td3-N20", "--out", "x", "--vary", "zetaa=1,2"), "(did you mean 'zeta'?)"),
    (("beyond", "csi", "--delays", "1,-2"), "--delays 1,-2: -2 is not a delay"),
    (("beyond", "csi", "--nmse-db", "-10,inf"), "--nmse-db -10,inf: inf is not an NMSE in dB"),
    (("beyond", "phase-bits", "--bits", "1,1.5"), "--bits 1,1.5: 1.5 is not a number of bits"),
    (("beyond", "ris-size", "--shapes", "5x4,7"), "--shapes 5x4,7: 7 is not a shape"),
])
def test_error_texts_name_the_offending_value(tmp_path: Path, monkeypatch, args, message):
    monkeypatch.chdir(tmp_path)  # nothing may be written, and if it were, not into the checkout
    assert_user_error(run(*args, *(("--out", "out") if args[0] in ("train",) else ())), message)
    assert list(tmp_path.iterdir()) == []


def test_unknown_key_without_a_close_match_has_no_suggestion():
    result = run("scenario", "show", "--set", "warp_drive=1")
    assert_user_error(result, "unknown scenario key 'warp_drive'; known keys:")
    assert "did you mean" not in result.output


FAST = ["--N", "5", "--profile", "smoke", "--set", "horizon_s=1"]


def test_progress_lines_when_stdout_is_not_a_terminal(tmp_path: Path):
    r = run("train", *FAST, "--episodes", "2", "--seeds", "0,1", "--out", str(tmp_path))
    assert r.exit_code == 0, r.output
    import pandas as pd

    df = pd.read_csv(tmp_path / "td3-N5" / "train.csv")
    lines = [ln for ln in r.output.splitlines() if ln.startswith("td3-N5 episode ")]
    assert len(lines) == 2
    for e, line in enumerate(lines, start=1):
        m = re.match(r"td3-N5 episode (\d)/2  reward (\S+)  rate (\S+)  distance (\S+) m  elapsed (\S+)  ETA (\S+)$",
                     line)
        assert m and int(m.group(1)) == e, line
        ep = df[df.episode == e]
        assert m.group(2) == f"{ep.episode_reward.mean():.1f}" and m.group(3) == f"{ep.mean_rate.mean():.3f}"
        assert re.match(r"\d+:\d\d:\d\d$", m.group(5)) and re.match(r"\d+:\d\d:\d\d$", m.group(6))


def test_interrupted_training_prints_the_resume_command_and_it_resumes_exactly(tmp_path: Path, monkeypatch):
    """SIGTERM during episode 2 of 3: exit 143 after a checkpoint at episode 2, with the command that continues; that
    command finishes the run with the train.csv of an uninterrupted one."""
    import shlex
    import signal

    import risjam.systems.training as tr

    full = ["train", *FAST, "--episodes", "3"]
    assert run(*full, "--out", str(tmp_path / "full")).exit_code == 0
    monkeypatch.setattr(tr, "_after_episode",
                        lambda e: os.kill(os.getpid(), signal.SIGTERM) if e == 2 else None)
    out = tmp_path / "cut"
    r = run(*full, "--out", str(out))
    assert r.exit_code == 143, r.output
    # the options as typed, in the command's own order
    expect = shlex.join(["risjam", "train", "--N", "5", "--profile", "smoke", "--episodes", "3", "--out", str(out),
                         "--set", "horizon_s=1", "--resume"])
    assert (f"risjam: interrupted at episode 2 of 3; last checkpoint: episode 2; continue with `{expect}`"
            in r.output.splitlines())
    monkeypatch.setattr(tr, "_after_episode", lambda e: None)
    again = run(*shlex.split(expect)[1:])
    assert again.exit_code == 0, again.output
    assert (out / "td3-N5" / "train.csv").read_bytes() == (tmp_path / "full" / "td3-N5" / "train.csv").read_bytes()


@pytest.mark.slow
@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
def test_signal_to_a_training_process(tmp_path: Path, sig):
    """A real process (stdout a pipe) gets Ctrl-C / SIGTERM: plain progress lines, then exit 128 + signal number,
    the checkpoint named in the message on disk and the resume command in the message."""
    import shlex
    import signal
    import subprocess
    import sys

    import torch

    root = Path(__file__).resolve().parent.parent
    args = ["train", *FAST, "--episodes", "1000", "--out", str(tmp_path)]
    proc = subprocess.Popen([sys.executable, "-m", "risjam.cli", *args], cwd=root, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        first = proc.stdout.readline()
        assert first.startswith("td3-N5: starting of 1000 x 1 seed"), first + proc.stderr.read()
        assert proc.stdout.readline().startswith("td3-N5 episode 1/1000  reward ")
        proc.send_signal(getattr(signal, sig))
        _, err = proc.communicate(timeout=600)
    finally:
        proc.kill()
    assert proc.returncode == 128 + getattr(signal, sig), err
    m = re.search(r"risjam: interrupted at episode (\d+) of 1000; last checkpoint: episode (\d+); "
                  r"continue with `(.*)`$", err.strip().splitlines()[-1])
    assert m and m.group(1) == m.group(2), err
    assert m.group(3) == shlex.join(["risjam", "train", "--N", "5", "--profile", "smoke", "--episodes", "1000",
                                     "--out", str(tmp_path), "--set", "horizon_s=1", "--resume"])
    ck = torch.load(tmp_path / "td3-N5" / "checkpoints" / "latest.pt", weights_only=False)
    assert ck["episode"] == int(m.group(2)) and len(ck["rows"]) == ck["episode"]
