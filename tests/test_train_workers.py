"""Training split over worker processes (``train(..., workers=K)``, ``risjam train --workers K``): one run directory
whose tables hold all seeds, per seed bit-identical to one stack of all seeds (same machine), resumable."""

from __future__ import annotations

import json

import pytest
import torch

import risjam.systems.training as tr
from risjam.cli import _seeds
from risjam.errors import RisjamError
from risjam.profiles import get_profile
from risjam.scenario import load_scenario

SC = load_scenario({"n_x": 2, "n_y": 2}).replace(horizon_s=2.0)  # N = 4, 20 slots per episode
HP = {"batch_size": "16"}
PROF = get_profile("smoke").replace(episodes=4, seeds=(0, 1, 2), checkpoint_every=2, warmup_steps=25)


def _train(out, workers, **kw):
    return tr.train("td3", SC, kw.pop("profile", PROF), out, hp_overrides=HP, progress=False, workers=workers, **kw)


def _actors(run):
    blob = torch.load(run / "policy.pt", weights_only=True)
    return blob["seeds"], blob["actor"]


def test_seed_stacks():
    assert tr.seed_stacks(tuple(range(10)), 2) == [(0, 1, 2, 3, 4), (5, 6, 7, 8, 9)]
    assert tr.seed_stacks(tuple(range(10)), 3) == [(0, 1, 2, 3), (4, 5, 6), (7, 8, 9)]
    assert tr.seed_stacks((4, 2), 5) == [(4,), (2,)] and tr.seed_stacks((1, 2, 3), 1) == [(1, 2, 3)]


def test_seeds_option_takes_ranges_and_lists():
    assert _seeds("0-9") == tuple(range(10)) and _seeds("0,1,2") == (0, 1, 2) and _seeds("3,5-7") == (3, 5, 6, 7)
    with pytest.raises(RisjamError, match="3-1 is not"):
        _seeds("3-1")
    with pytest.raises(RisjamError, match="twice"):
        _seeds("0-3,2")


def test_two_workers_equal_one_stack_bit_for_bit(tmp_path):
    one = _train(tmp_path / "one", 1)
    two = _train(tmp_path / "two", 2)
    assert (two / "DONE").is_file() and not (two / tr.PARTS).exists()  # merged, the parts removed
    assert (one / "train.csv").read_bytes() == (two / "train.csv").read_bytes()
    (s1, a1), (s2, a2) = _actors(one), _actors(two)
    assert s1 == s2 == [0, 1, 2] and torch.equal(a1, a2)
    cfg = json.loads((two / "config.json").read_text())
    assert cfg["seed_stacks"] == [[0, 1], [2]] and cfg["profile"]["seeds"] == [0, 1, 2]
    loaded = tr.load_policy(two)
    assert loaded.seeds == (0, 1, 2)


def test_split_run_interrupted_then_resumed_equals_uninterrupted(tmp_path):
    one = _train(tmp_path / "one", 1)
    stop = tr.StopRequest(signum=15)  # as if SIGTERM had come at once: each worker stops after its first episode
    with pytest.raises(tr.TrainingInterrupted) as exc:
        _train(tmp_path / "two", 2, stop=stop)
    assert exc.value.checkpoint == exc.value.episode == 1 and exc.value.exit_code == 143
    run = exc.value.run_dir
    assert not (run / "DONE").exists() and not (run / "train.csv").exists()
    with pytest.raises(RisjamError, match="not empty"):
        _train(tmp_path / "two", 2)
    with pytest.raises(RisjamError, match="split into seed stacks"):
        _train(tmp_path / "two", 1, resume=True)
    with pytest.raises(RisjamError, match="seed stacks"):
        _train(tmp_path / "two", 3, resume=True)
    two = _train(tmp_path / "two", 2, resume=True)
    assert (one / "train.csv").read_bytes() == (two / "train.csv").read_bytes()
    assert torch.equal(_actors(one)[1], _actors(two)[1])


def test_one_stack_run_is_not_resumed_split(tmp_path, monkeypatch):
    def boom(episode):
        if episode == 2:
            raise KeyboardInterrupt

    monkeypatch.setattr(tr, "_after_episode", boom)
    with pytest.raises(tr.TrainingInterrupted):
        _train(tmp_path, 1)
    with pytest.raises(RisjamError, match="as one stack"):
        _train(tmp_path, 2, resume=True)
