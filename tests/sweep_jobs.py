"""Tiny top-level sweep jobs for tests/test_executors.py (importable by spawned pool workers and Ray workers)."""

from __future__ import annotations

import os
import random
import time
from pathlib import Path

from risjam.storage.atomic import atomic_write_text


def _count(log: str) -> int:
    """Append one line to ``log`` (one file per job: no concurrent writers) and return how often the job has run."""
    with open(log, "a") as fh:
        fh.write(f"{os.getpid()}\n")
    return len(Path(log).read_text().splitlines())


def _lines(path: str) -> int:
    return len(Path(path).read_text().splitlines()) if os.path.exists(path) else 0


def _wait_until(path: str, lines: int) -> None:
    deadline = time.monotonic() + 30
    while _lines(path) < lines and time.monotonic() < deadline:
        time.sleep(0.02)


def write_run(run_dir: Path, seed: int, log: str, mode: str = "ok", wait_for: str | None = None) -> None:
    """Write a deterministic train.csv then DONE; ``mode`` = ok | raise | crash | nodone.

    ``wait_for`` pairs a healthy job with a crashing one (each gets the other's log): in their first two runs both
    wait until the other one has started, so the crash always happens while the healthy job is running.
    """
    runs = _count(log)
    if wait_for is not None and runs <= 2:
        _wait_until(wait_for, runs)
    if mode == "raise":
        raise ValueError(f"bad seed {seed}")
    if mode == "crash":
        os._exit(1)
    if wait_for is not None and runs <= 2:
        time.sleep(5)  # the crash of the other worker makes the pool terminate this one during the sleep
    rng = random.Random(seed)
    rows = "".join(f"{ep},{rng.random():.12f}\n" for ep in range(5))
    atomic_write_text(Path(run_dir) / "train.csv", "episode,reward\n" + rows)
    if mode != "nodone":
        atomic_write_text(Path(run_dir) / "DONE", "")


def sleep_with_pid(pid_file: str, seconds: float = 120.0) -> None:
    """Record the worker's PID, then run long (a job to be interrupted by a SIGTERM to the driver)."""
    atomic_write_text(pid_file, str(os.getpid()))
    time.sleep(seconds)
