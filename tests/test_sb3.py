"""`risjam test --sb3`: a Stable-Baselines3 zip is scored without unpickling it; SB3's own load only on --sb3-trust."""

from __future__ import annotations

import base64
import hashlib
import io
import json
import pickle
import zipfile
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from risjam.cli import app

sb3 = pytest.importorskip("stable_baselines3")
runner = CliRunner()
N = 5  # a 5 x 1 RIS: 8 actions
FAST = ["--N", str(N), "--durations", "5", "--episodes", "4", "--trajectories", "1"]


@pytest.fixture(scope="module")
def zips(tmp_path_factory) -> dict[str, Path]:
    """A TD3 and a SAC agent trained for 300 steps on the env (a second each): real zips, not hand-made ones."""
    import gymnasium as gym
    import torch

    torch.set_num_threads(1)
    root = tmp_path_factory.mktemp("sb3")
    env = gym.make("risjam/RisUav-v0", N=N)
    out = {}
    for algo in ("TD3", "SAC"):
        model = getattr(sb3, algo)("MlpPolicy", env, seed=0, device="cpu", learning_starts=100, batch_size=32,
                                   policy_kwargs={"net_arch": [32, 32]})
        model.learn(300)
        out[algo] = root / f"my_{algo.lower()}.zip"
        model.save(out[algo])
    return out


def _episodes(run: Path) -> pd.DataFrame:
    return pd.read_csv(next(iter(sorted(run.glob("test/episodes.csv*")))))


@pytest.mark.parametrize("algo", ["TD3", "SAC"])
def test_weights_only_and_trusted_load_score_identically(zips, tmp_path: Path, algo):
    """The actor rebuilt from policy.pth + plain JSON flies every test episode exactly as SB3's own model does (same
    machine: bit-identical); the trusted route warns, both record the zip's sha256 and how it was loaded."""
    zp = zips[algo]
    safe = runner.invoke(app, ["test", "--sb3", str(zp), *FAST, "--out", str(tmp_path / "safe")])
    assert safe.exit_code == 0, safe.output
    assert "warning" not in safe.output and "runs/" not in safe.output
    trusted = runner.invoke(app, ["test", "--sb3", str(zp), "--sb3-trust", *FAST, "--out", str(tmp_path / "full")])
    assert trusted.exit_code == 0, trusted.output
    assert "risjam: warning: --sb3-trust" in trusted.output and "unpickles" in trusted.output
    a, b = _episodes(tmp_path / "safe"), _episodes(tmp_path / "full")
    assert set(a.algo) == {f"sb3-my-{algo.lower()}"}  # the default label: sb3-<zip stem>, _ as -
    for col in ("mean_rate", "final_distance", "reached"):
        np.testing.assert_array_equal(a[col].to_numpy(), b[col].to_numpy())
    want = hashlib.sha256(zp.read_bytes()).hexdigest()
    for run, loader in ((tmp_path / "safe", "weights only"), (tmp_path / "full", "stable-baselines3 load")):
        cfg = json.loads((run / "config.json").read_text())
        (o,) = cfg["policy_origin"]
        assert o["sha256"] == want and o["file"] == zp.name and o["algo"] == algo and o["loader"].startswith(loader)
        assert {"risjam", "numpy", "torch", "stable-baselines3"} <= set(cfg["versions"])
        meta = json.loads((run / "test" / "test_config.json").read_text())
        assert meta["policy_origin"] == cfg["policy_origin"] and meta["versions"] == cfg["versions"]
    # and directly: the rebuilt actor is SB3's predict on observations far outside the training range too
    from risjam.protocol.byo import load_sb3

    obs = (5 * np.random.default_rng(0).standard_normal((256, 7))).astype(np.float32)
    model = getattr(sb3, algo).load(zp, device="cpu")
    np.testing.assert_array_equal(load_sb3(zp).predict(obs)[0], model.predict(obs, deterministic=True)[0])


class _Payload:
    """Unpickled, it creates ``path`` (open(path, "w")): the proof that code in the zip ran."""

    def __init__(self, path: Path):
        self.path = str(path)

    def __reduce__(self):
        return (open, (self.path, "w"))


def _with_entry(src: Path, dst: Path, name: str, data: bytes) -> Path:
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            zout.writestr(item, data if item.filename == name else zin.read(item.filename))
    return dst


def test_a_payload_in_the_zip_runs_nothing_without_the_flag(zips, tmp_path: Path):
    """A pickle in data's learning_rate (the issue's attack): scoring runs, the payload does not; with --sb3-trust
    SB3's load runs it (so this test would see a loader that unpickles)."""
    marker = tmp_path / "payload-ran"
    data = json.loads(zipfile.ZipFile(zips["TD3"]).read("data"))
    data["learning_rate"] = {":type:": "<class 'function'>",
                             ":serialized:": base64.b64encode(pickle.dumps(_Payload(marker))).decode()}
    bad = _with_entry(zips["TD3"], tmp_path / "evil.zip", "data", json.dumps(data).encode())
    r = runner.invoke(app, ["test", "--sb3", str(bad), *FAST, "--out", str(tmp_path / "scored")])
    assert r.exit_code == 0, r.output
    assert not marker.exists()
    runner.invoke(app, ["test", "--sb3", str(bad), "--sb3-trust", *FAST, "--out", str(tmp_path / "trusted")])
    assert marker.exists()


def test_a_payload_in_policy_pth_is_refused_and_runs_nothing(zips, tmp_path: Path):
    marker = tmp_path / "payload-ran"
    buf = io.BytesIO()
    import torch

    torch.save({"actor.mu.0.weight": _Payload(marker)}, buf)
    bad = _with_entry(zips["TD3"], tmp_path / "evil.zip", "policy.pth", buf.getvalue())
    r = runner.invoke(app, ["test", "--sb3", str(bad), *FAST, "--out", str(tmp_path / "x")])
    assert r.exit_code == 2 and r.output.startswith("risjam: error: ") and len(r.output.strip().splitlines()) == 1
    assert "not a plain state dict" in r.output
    assert not marker.exists() and not (tmp_path / "x").exists()


def test_algorithm_mismatches_and_foreign_zips_are_one_line(zips, tmp_path: Path):
    foreign = tmp_path / "other.zip"
    with zipfile.ZipFile(foreign, "w") as zf:
        zf.writestr("readme.txt", "not a model")
    not_zip = tmp_path / "notes.zip"
    not_zip.write_text("plain text")
    cases = [
        ([str(zips["TD3"]), "--sb3-algo", "SAC"], "holds a TD3 / DDPG model"),
        ([str(zips["SAC"]), "--sb3-algo", "TD3", "--sb3-trust"], "holds a SAC model"),
        ([str(foreign), "--sb3-algo", "TD3"], "not a Stable-Baselines3 zip"),
        ([str(not_zip)], "not a zip file"),
        ([str(zips["TD3"]), "--sb3-algo", "DQN"], "choose one of"),
    ]
    for args, needle in cases:
        r = runner.invoke(app, ["test", "--sb3", *args, *FAST, "--out", str(tmp_path / "never")])
        assert r.exit_code == 2, (args, r.output)
        assert r.output.startswith("risjam: error: ") and len(r.output.strip().splitlines()) == 1, r.output
        assert needle in r.output, (needle, r.output)
    # an agent trained for N = 5 scored on N = 20: one line naming the shapes
    r = runner.invoke(app, ["test", "--sb3", str(zips["TD3"]), "--N", "20", "--durations", "5", "--episodes", "2",
                            "--out", str(tmp_path / "never")])
    assert r.exit_code == 2 and len(r.output.strip().splitlines()) == 1 and "shape" in r.output, r.output
    assert not (tmp_path / "never").exists()
