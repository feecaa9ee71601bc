"""Small frictions: what a test directory records about its run (no machine paths)."""

from __future__ import annotations

import json
from pathlib import Path

from risjam.protocol.evaluate import evaluate, run_test
from risjam.scenario import load_scenario
from risjam.storage.gather import ProtocolSettings
from risjam.systems.untrained import reference_run


def _strings(obj):
    if isinstance(obj, str):
        yield obj
    elif isinstance(obj, dict):
        for k, v in obj.items():
            yield k
            yield from _strings(v)
    elif isinstance(obj, list):
        for v in obj:
            yield from _strings(v)


def test_test_config_records_no_machine_path(tmp_path: Path, monkeypatch):
    """test_config.json names its run (the directory's name), never its absolute path, however the run is given;
    an old file holding an absolute path still reads (its settings) and counts as the same test."""
    run = reference_run("straight-cophase", load_scenario({"N": 10}), tmp_path / "runs")
    monkeypatch.chdir(tmp_path)
    for given in (run, Path("runs") / run.name, Path(f"runs/../runs/{run.name}")):
        evaluate(given, [5.0], 2, trajectory_episodes=1)
        text = (run / "test" / "test_config.json").read_text()
        meta = json.loads(text)
        assert meta["run"] == run.name == "straight-cophase-N10"
        assert str(tmp_path) not in text and not any(s.startswith(("/", "~")) or ":\\" in s for s in _strings(meta))
    settings = ProtocolSettings.read(run / "test")
    assert settings == ProtocolSettings.of([5.0], 2, [(-25.0, -25.0)], 1)
    old = {**meta, "run": str(run.resolve())}  # as written before: the absolute path
    (run / "test" / "test_config.json").write_text(json.dumps(old, indent=2))
    assert ProtocolSettings.read(run / "test") == settings
    assert run_test(run, [5.0], 2, trajectory_episodes=1) == (run / "test", "kept")
