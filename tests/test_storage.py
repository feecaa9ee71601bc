"""Storage: a test is never replaced unasked (and replaced atomically when asked), large tables are deterministic
.csv.gz that every reader accepts, each table is stored once (gathered from the runs on the fly), `results compact`
converts an old results directory without changing a number, and policies / checkpoints load with weights_only."""

from __future__ import annotations

import gzip
import os
import pickle
import subprocess
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch
from typer.testing import CliRunner

import risjam.protocol.evaluate as ev
import risjam.systems.training as tr
import risjam.storage.schema as schema
from risjam.cli import app
from risjam.errors import RisjamError
from risjam.storage import gather as G
from risjam.storage.blobs import blob_bytes, load_blob
from risjam.profiles import get_profile
from risjam.scenario import load_scenario
from risjam.storage.schema import TEST_EPISODES, TEST_STEPS, TRAIN, read_table, write_table

ROOT = Path(__file__).resolve().parent.parent
SC = load_scenario({"n_x": 2, "n_y": 2}).replace(horizon_s=2.0)  # N = 4, 20 slots per episode
runner = CliRunner()


def cli(*args: str):
    return runner.invoke(app, [str(a) for a in args])


def snapshot(path: Path) -> dict[str, bytes]:
    return {str(p.relative_to(path)): p.read_bytes() for p in sorted(path.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> Path:
    """A tiny TD3 run (smoke profile, 2 episodes, one seed) with a complete test/ as reproduce-all leaves it."""
    out = tmp_path_factory.mktemp("runs")
    prof = get_profile("smoke").replace(episodes=2, seeds=(0,), checkpoint_every=1, warmup_steps=10)
    run = tr.train("td3", SC, prof, out, hp_overrides={"batch_size": "8"}, progress=False)
    ev.evaluate(run, [2.0], 3, None, 1, run / "test")
    return run


@pytest.fixture
def run(trained, tmp_path) -> Path:
    """A private copy of :func:`trained` (tests change it)."""
    import shutil

    return Path(shutil.copytree(trained, tmp_path / trained.name))


# ------------------------------------------------------------------------------------------- no test is replaced
def test_a_test_with_other_settings_goes_beside_and_leaves_the_committed_bytes(run):
    before = snapshot(run / "test")
    assert "DONE" in before and "test_config.json" in before
    r = cli("test", "--run", run, "--durations", "1", "--episodes", "2")
    assert r.exit_code == 0, r.output
    assert snapshot(run / "test") == before  # the existing test, DONE included, byte for byte
    settings = G.ProtocolSettings.of([1.0], 2, [tuple(SC.q_jammer[:2])], 3)
    beside = run / settings.dir_name()
    assert (beside / "DONE").is_file() and G.ProtocolSettings.read(beside) == settings
    assert len(read_table(beside / "episodes.csv", TEST_EPISODES)) == 2
    assert sorted(p.name for p in run.iterdir() if p.name.startswith(("test", "."))) == ["test", beside.name]
    # and gathering with the protocol's settings takes that one, by default still test/
    assert G.pick_test(run, settings) == beside and G.pick_test(run) == run / "test"


def test_the_same_settings_again_is_a_one_line_no_op(run):
    before = {p: (p.stat().st_mtime_ns, p.read_bytes()) for p in run.rglob("*") if p.is_file()}
    r = cli("test", "--run", run, "--durations", "2", "--episodes", "3", "--trajectories", "1")
    assert r.exit_code == 0, r.output
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and "already holds this test" in lines[0] and "--replace" in lines[0], r.output
    assert {p: (p.stat().st_mtime_ns, p.read_bytes()) for p in run.rglob("*") if p.is_file()} == before


def test_replace_replaces_atomically_and_leaves_nothing_stale(run, monkeypatch):
    (run / "test" / "stale-note.txt").write_text("from the old test")
    before = snapshot(run / "test")
    # interrupted while writing the second table: the old test is intact, no half-written directory is left
    real = ev.write_table

    def dies_on_steps(df, path, table, *a, **kw):
        if table is TEST_STEPS:
            raise KeyboardInterrupt
        return real(df, path, table, *a, **kw)

    monkeypatch.setattr(ev, "write_table", dies_on_steps)
    with pytest.raises(KeyboardInterrupt):
        ev.run_test(run, [1.0], 2, replace=True)
    assert snapshot(run / "test") == before
    assert not [p for p in run.iterdir() if p.name.startswith(".")]
    monkeypatch.setattr(ev, "write_table", real)
    r = cli("test", "--run", run, "--durations", "1", "--episodes", "2", "--replace")
    assert r.exit_code == 0, r.output
    assert r.output.startswith("replaced ")
    after = snapshot(run / "test")
    assert sorted(after) == ["DONE", "episodes.csv", "steps.csv", "test_config.json"]  # no stale file of the old
    assert G.ProtocolSettings.read(run / "test").durations_s == (1.0,)
    assert not [p for p in run.iterdir() if p.name.startswith((".", "test-"))]


def test_an_out_holding_another_test_is_refused_unless_replace(run, tmp_path):
    r = cli("test", "--run", run, "--durations", "1", "--episodes", "2", "--out", run / "test")
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert r.exit_code == 2 and len(lines) == 1 and "--replace" in lines[0], r.output
    before = snapshot(run / "test")
    assert cli("test", "--run", run, "--durations", "2", "--episodes", "3", "--trajectories", "1", "--out",
               run / "test").exit_code == 0
    assert snapshot(run / "test") == before  # same settings: kept


# ------------------------------------------------------------------------------------------------ compressed tables
def _steps(n: int) -> pd.DataFrame:
    rng = np.random.default_rng(0)
    return pd.DataFrame({"algo": "td3", "n_elements": 4, "seed": 0, "duration_s": 2.0, "jammer_x": -25.0,
                         "jammer_y": -25.0, "nominal": True, "episode": np.arange(n) // 50, "t": np.arange(n) % 50 + 1.0,
                         "x": rng.normal(size=n), "y": rng.normal(size=n), "z": rng.normal(size=n),
                         "rate": rng.random(n), "distance_to_goal": rng.random(n)})


def test_a_large_table_is_deterministic_gzip_and_replaces_its_plain_form(tmp_path):
    big = _steps(4000)
    (tmp_path / "a").mkdir()
    (tmp_path / "a" / "steps.csv").write_text("an older plain copy")
    a = write_table(big, tmp_path / "a" / "steps.csv", TEST_STEPS)
    b = write_table(big, tmp_path / "b" / "steps.csv", TEST_STEPS)
    assert a.name == "steps.csv.gz" and not (tmp_path / "a" / "steps.csv").exists()  # one form only
    data = a.read_bytes()
    assert data == b.read_bytes()
    assert data[:2] == b"\x1f\x8b" and data[3] & 0x08 == 0 and data[4:8] == b"\0\0\0\0"  # RFC 1952: no FNAME, MTIME 0
    text = gzip.decompress(data).decode()
    assert text == schema.validate(big, TEST_STEPS).to_csv(index=False, float_format="%.10g")
    pd.testing.assert_frame_equal(read_table(tmp_path / "a" / "steps.csv", TEST_STEPS),
                                  read_table(a, TEST_STEPS), check_exact=True)
    small = write_table(big.head(10), tmp_path / "a" / "steps.csv", TEST_STEPS)  # and back: the .gz goes
    assert small.name == "steps.csv" and not a.exists() and len(text) > schema.COMPRESS_ABOVE > len(small.read_text())


def test_runs_with_compressed_tables_gather_and_test(run, monkeypatch):
    monkeypatch.setattr(schema, "COMPRESS_ABOVE", 0)  # every table compressed
    ev.run_test(run, [1.0, 2.0], 2, replace=True)
    assert {p.name for p in (run / "test").iterdir()} >= {"episodes.csv.gz", "steps.csv.gz"}
    for name in ("episodes.csv", "steps.csv"):
        assert not (run / "test" / name).exists()
    train = run / "train.csv"
    write_table(read_table(train, TRAIN), train, TRAIN)
    assert (run / "train.csv.gz").is_file() and not train.exists()
    (g,) = G.gather([run])
    assert g.test_dir == run / "test"
    tabs = G.tables([g])
    assert len(tabs["test_episodes"]) == 4 and len(tabs["train"]) == 2 and len(tabs["test_steps"]) == 2 * 2 * SC.n_steps
    assert "1" in ev.summary_text(run / "test" / "episodes.csv")


# ------------------------------------------------------------------------------------ one copy: results compact
def _old_layout(root: Path, run: Path) -> dict[str, pd.DataFrame]:
    """An old-layout results directory: runs/<run> with plain CSVs and the gathered copies at the top."""
    import shutil

    shutil.copytree(run, root / "runs" / run.name)
    tabs = G.tables(G.gather([root / "runs"]))
    G.write_tables(tabs, root)
    return {n: read_table(root / f"{n}.csv", G.RUN_TABLES[n]) for n in G.RUN_TABLES}


def test_compact_converts_in_place_without_changing_a_number(run, tmp_path, monkeypatch):
    root = tmp_path / "results"
    old = _old_layout(root, run)
    (root / "beyond_x.csv").write_text("a,b\n1,0.1234567891\n" * 10)
    assert G.is_gathered(root)
    monkeypatch.setattr(schema, "COMPRESS_ABOVE", 100)
    done = G.compact(root)
    names = {str(p.relative_to(root)) for p in done.compressed}
    assert f"runs/{run.name}/test/steps.csv.gz" in names and "beyond_x.csv.gz" in names
    assert not list(root.rglob("*.csv")) or all(p.stat().st_size <= 100 for p in root.rglob("*.csv"))
    assert sorted(p.name for p in done.removed) == ["test_episodes.csv", "test_steps.csv", "train.csv"]
    assert (root / G.INDEX).is_file() and not done.kept
    got = G.gathered_tables(root)
    for name, df in old.items():  # what readers see is exactly the old gathered table
        pd.testing.assert_frame_equal(got[name], df, check_exact=True)
    from risjam.storage.gather import read_results

    assert set(read_results(root)) >= {"train", "test_episodes", "test_steps"}
    assert gzip.decompress((root / "beyond_x.csv.gz").read_bytes()) == b"a,b\n1,0.1234567891\n" * 10
    again = snapshot(root)
    assert G.compact(root) == G.Compacted([], [], {}) and snapshot(root) == again


def test_compact_keeps_gathered_tables_that_differ_from_the_runs(run, tmp_path):
    root = tmp_path / "results"
    _old_layout(root, run)
    eps = pd.read_csv(root / "test_episodes.csv")
    eps.loc[0, "mean_rate"] += 1e-9  # one number off: not a duplicate of the runs' tables
    eps.to_csv(root / "test_episodes.csv", index=False, float_format="%.10g")
    before = snapshot(root)
    done = G.compact(root)
    assert not done.removed and root / "test_episodes.csv" in done.kept
    assert snapshot(root) == before and not (root / G.INDEX).exists()


def test_results_compact_cli(run, tmp_path):
    root = tmp_path / "results"
    _old_layout(root, run)
    r = cli("results", "compact", root)
    assert r.exit_code == 0, r.output
    assert "3 gathered duplicates removed" in r.output.splitlines()[-1]
    r = cli("results", "compact", tmp_path / "nowhere")
    assert r.exit_code == 2 and "no such directory" in r.output


def _tracked_results_sizes() -> dict[str, int]:
    try:
        listed = subprocess.run(["git", "ls-files", "-z", "results"], cwd=ROOT, capture_output=True, check=True,
                                timeout=60).stdout.decode().split("\0")
    except (OSError, subprocess.SubprocessError):
        pytest.skip("not a git checkout")
    sizes = {f: (ROOT / f).stat().st_size for f in listed if f and (ROOT / f).is_file()}
    assert sizes, "no tracked results"
    return sizes


def test_no_committed_result_file_over_20_mb():
    """GitHub warns above 50 MB per file and refuses above 100 MB; 20 MB leaves room for a regeneration."""
    big = {f: s for f, s in _tracked_results_sizes().items() if s > 20e6}
    assert not big, f"tracked files over 20 MB: {big}"


def test_committed_records_hold_no_machine_path():
    """Run records (config, test_config, the beyond tables' json) and the Markdown name runs relative to the results
    directory, never by an absolute path of the machine they were made on."""
    import re

    absolute = re.compile(r'"(/|[A-Za-z]:\\\\)[^"]*"|(?<![\w.])/(home|root|tmp|work|Users)/')
    bad = [f for f in _tracked_results_sizes() if f.endswith((".json", ".md"))
           and absolute.search((ROOT / f).read_text(encoding="utf-8"))]
    assert not bad, f"absolute paths in {bad[:5]}"


#: results/ budget.  A 5-seed learned system costs 4-6 MB (policy, train and test tables), a planner run ~1 MB, an
#: ablation point of 3 seeds ~0.6 MB.  60 MB held the first reproduction; 100 MB holds the open issues' runs on top
#: (seeds 5-9 of four systems, the rate-aligned systems, the optimum at N = 0/20/40 under two models, the ablations).
#: 170 MB adds results/project, the learned systems retrained under envelope_rule = "project" (issue #30 item 5):
#: seven systems at 5 seeds, four of them at 10, the references and the planner, ≈ 60-65 MB.  A clone stays small
#: (the pack grows by the compressed changes only).
RESULTS_BUDGET_MB = 170


def test_committed_results_are_light():
    """results/ under :data:`RESULTS_BUDGET_MB` in all, the next regeneration included (it rewrites the same files)."""
    sizes = _tracked_results_sizes()
    assert sum(sizes.values()) < RESULTS_BUDGET_MB * 1e6, f"results/ holds {sum(sizes.values()) / 1e6:.1f} MB"


# ------------------------------------------------------------------------------------------------- safe loading
class _Payload:
    def __init__(self, marker: str):
        self.marker = marker

    def __reduce__(self):
        return (Path.touch, (Path(self.marker),))


@pytest.mark.parametrize("form", ["torch.save", "pickle"])
def test_a_policy_whose_unpickling_runs_code_is_refused_and_runs_nothing(run, tmp_path, form):
    marker = tmp_path / "pwned"
    blob = {"actor": _Payload(str(marker)), "seeds": [0]}
    with open(run / "policy.pt", "wb") as fh:
        torch.save(blob, fh) if form == "torch.save" else pickle.dump(blob, fh, protocol=2)
    assert not marker.exists()
    with pytest.raises(RisjamError) as err:
        tr.load_policy(run)
    assert "\n" not in str(err.value) and "policy file" in str(err.value) and not marker.exists()
    r = cli("test", "--run", run, "--durations", "1", "--episodes", "2")
    assert r.exit_code == 2 and r.output.startswith("risjam: error:") and not marker.exists(), r.output
    assert len(r.output.strip().splitlines()) == 1


def test_a_crafted_checkpoint_is_refused_on_resume(tmp_path):
    marker = tmp_path / "pwned"
    prof = get_profile("smoke").replace(episodes=2, seeds=(0,), checkpoint_every=1, warmup_steps=10)
    run = tr.train("td3", SC, prof, tmp_path, hp_overrides={"batch_size": "8"}, progress=False)
    (run / "DONE").unlink()
    torch.save({"agent": _Payload(str(marker)), "episode": 1, "global_step": 1, "rows": []}, run / tr.CHECKPOINT)
    with pytest.raises(RisjamError, match="refusing to load checkpoint"):
        tr.train("td3", SC, prof.replace(episodes=3), tmp_path, hp_overrides={"batch_size": "8"}, resume=True,
                 progress=False)
    assert not marker.exists()


def test_only_plain_data_is_written():
    assert torch.load(__import__("io").BytesIO(blob_bytes({"a": torch.ones(2), "b": [1, 2.0, "x", None]})),
                      weights_only=True)["b"] == [1, 2.0, "x", None]
    for bad in ({"a": np.float64(1.0)}, {"a": {1: 2}}, {"a": _Payload("x")}):
        with pytest.raises(ValueError, match="not tensors and plain data"):
            blob_bytes(bad)


def test_committed_policies_load_with_weights_only():
    paths = sorted((ROOT / "results").rglob("policy.pt"))
    if not paths:
        pytest.skip("no committed policies")
    for path in paths:
        blob = load_blob(path, "policy file")
        assert isinstance(blob["actor"], torch.Tensor) and blob["seeds"]
    assert os.access(paths[0], os.R_OK)


def test_read_optional_is_none_when_absent_and_still_refuses_a_corrupt_table(tmp_path):
    assert schema.read_optional(tmp_path / "steps.csv", TEST_STEPS) is None
    write_table(_steps(5), tmp_path / "steps.csv", TEST_STEPS)
    pd.testing.assert_frame_equal(schema.read_optional(tmp_path / "steps.csv", TEST_STEPS),
                                  read_table(tmp_path / "steps.csv", TEST_STEPS))
    (tmp_path / "steps.csv").write_text("algo,seed\nx,not-a-number\n")
    with pytest.raises(RisjamError):
        schema.read_optional(tmp_path / "steps.csv", TEST_STEPS)
