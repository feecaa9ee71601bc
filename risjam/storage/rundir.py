"""Run directories: the unit of work (config.json, train.csv, checkpoints/, policy.pt, test/, DONE).

A run directory is complete iff its ``DONE`` marker exists; it is written last, atomically, so a sweep can
"skip what is complete" and an interrupted run is never mistaken for a finished one.
"""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path
from typing import Any

from risjam.version import __version__
from risjam.storage.atomic import atomic_write_text
from risjam.errors import RisjamError

DONE = "DONE"


def git_commit() -> str | None:
    """The source tree's commit (with ``-dirty`` if modified), or None outside a git checkout.

    ``git status`` runs with ``GIT_OPTIONAL_LOCKS=0``: it then never writes the index, so a run started next to the
    user's own git work cannot collide with it, and a status stopped by the timeout leaves no ``index.lock``."""
    root = Path(__file__).resolve().parents[2]
    env = {**os.environ, "GIT_OPTIONAL_LOCKS": "0"}
    try:
        sha = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=30,
                             env=env)
        if sha.returncode != 0:
            return None
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
                               capture_output=True, text=True, timeout=30, env=env).stdout.strip()
        return sha.stdout.strip() + ("-dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return None


def provenance() -> dict[str, Any]:
    return {"risjam_version": __version__, "git_commit": git_commit()}


def write_config(run_dir: Path, config: dict[str, Any]) -> None:
    atomic_write_text(Path(run_dir) / "config.json", json.dumps({**config, **provenance()}, indent=2, default=str))


def read_config(run_dir: str | Path) -> dict[str, Any]:
    path = Path(run_dir) / "config.json"
    if not path.is_file():
        raise RisjamError(f"not a run directory (no config.json): {run_dir}")
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise RisjamError(f"corrupt {path}: {exc}") from None


def system_of(config: dict[str, Any]) -> tuple[str, int]:
    """(algo, n_elements) of a run: n_elements is 0 for Baseline 1 (no RIS)."""
    algo = config["algo"]
    sc = config["scenario"]
    n = 0 if algo == "baseline1" or not sc.get("ris", True) else int(sc["n_x"]) * int(sc["n_y"])
    return algo, n


def is_complete(run_dir: str | Path) -> bool:
    return (Path(run_dir) / DONE).is_file()


def mark_complete(run_dir: str | Path) -> None:
    atomic_write_text(Path(run_dir) / DONE, "")
