"""Sweep runner: failures are isolated, finished runs survive and are never recomputed, local pool == Ray."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from risjam.errors import RisjamError
from risjam.orchestration.executors import Job, RAY_MISSING, is_complete, make_executor, run_sweep

sys.path.insert(0, str(Path(__file__).parent))
import sweep_jobs  # noqa: E402  (top-level job functions, picklable by reference)


def _runs(tmp: Path, out: str = "out", crash: bool = True) -> list[Job]:
    modes = {"a": "ok", "b": "ok", "c": "ok", "bad": "raise", "nodone": "nodone"}
    if crash:
        modes["boom"] = "crash"
    (tmp / "logs").mkdir(exist_ok=True)
    return [_job(name, tmp / out / name, seed=i, log=str(tmp / "logs" / f"{out}-{name}"), mode=mode)
            for i, (name, mode) in enumerate(modes.items())]


def _job(name: str, run_dir: Path, **kwargs) -> Job:
    return Job(name, sweep_jobs.write_run, {"run_dir": run_dir, **kwargs}, run_dir)


def _count(job: Job) -> int:
    return sweep_jobs._lines(job.kwargs["log"])


def _tree(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_local_pool_isolates_errors_and_crashes_and_reruns_only_failures(tmp_path):
    jobs = _runs(tmp_path)
    events: list[tuple[str, str, str]] = []
    report = run_sweep(jobs, max_workers=2, on_event=lambda *e: events.append(e))

    assert report.completed == ["a", "b", "c"]
    assert report.skipped == []
    assert list(report.failed) == ["bad", "nodone", "boom"]
    assert report.failed["bad"] == "ValueError: bad seed 3"
    assert "ValueError: bad seed 3" in report.tracebacks["bad"]
    assert "DONE" in report.failed["nodone"]
    assert "worker process died 2 time(s)" in report.failed["boom"]
    assert all("\n" not in reason for reason in report.failed.values())
    by = {j.name: j for j in jobs}
    assert all(is_complete(by[n].run_dir) and (by[n].run_dir / "train.csv").is_file() for n in report.completed)
    assert not any(is_complete(by[n].run_dir) for n in report.failed)
    assert _count(by["bad"]) == 1 and _count(by["boom"]) == 2  # exceptions are not retried, crashes bounded
    assert ("crashed", "boom", report.failed["boom"].replace("2 time", "1 time")) in events
    assert ("failed", "bad", "ValueError: bad seed 3") in events
    before = {n: _count(by[n]) for n in "abc"}

    again = run_sweep(jobs, max_workers=2)
    assert again.skipped == ["a", "b", "c"] and again.completed == []
    assert list(again.failed) == ["bad", "nodone", "boom"]
    assert {n: _count(by[n]) for n in "abc"} == before  # finished runs are never recomputed
    assert _count(by["bad"]) == 2 and _count(by["boom"]) == 4


def test_healthy_job_killed_by_a_crashing_neighbour_is_resubmitted_not_blamed(tmp_path):
    slow_log, boom_log = str(tmp_path / "slow.log"), str(tmp_path / "boom.log")
    slow = _job("slow", tmp_path / "slow", seed=0, log=slow_log, wait_for=boom_log)
    boom = _job("boom", tmp_path / "boom", seed=1, log=boom_log, mode="crash", wait_for=slow_log)
    report = run_sweep([slow, boom], max_workers=2)
    assert report.completed == ["slow"] and list(report.failed) == ["boom"]
    assert _count(slow) == 3  # killed twice by the pool's clean-up, yet never charged a crash


def test_complete_run_dir_is_skipped_not_submitted(tmp_path):
    job = _job("done", tmp_path / "done", seed=0, log=str(tmp_path / "log"), mode="crash")
    job.run_dir.mkdir()
    (job.run_dir / "DONE").write_text("")
    events = []
    report = run_sweep([job], executor="ray", on_event=lambda *e: events.append(e))  # no engine is even started
    assert report.skipped == ["done"] and report.completed == [] and report.failed == {}
    assert events == [("skipped", "done", "")]
    assert _count(job) == 0


def test_unknown_executor_and_bad_jobs_are_clear_errors(tmp_path):
    with pytest.raises(RisjamError, match="'slurm'"):
        run_sweep([], executor="slurm")
    with pytest.raises(RisjamError, match="'slurm'"):
        make_executor("slurm")
    job = _job("x", tmp_path / "x", seed=0, log="l")
    with pytest.raises(RisjamError, match="duplicate job name 'x'"):
        run_sweep([job, job])
    with pytest.raises(RisjamError, match="share the run directory"):
        run_sweep([job, _job("y", tmp_path / "x", seed=1, log="l")])
    with pytest.raises(RisjamError, match="not callable"):
        Job("z", "write_run", {}, tmp_path / "z")
    with pytest.raises(RisjamError, match="takes no address"):
        run_sweep([job], address="auto")


def test_missing_ray_is_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # makes `import ray` raise ImportError
    with pytest.raises(RisjamError) as err:
        run_sweep(_runs(tmp_path, crash=False), executor="ray")
    assert str(err.value) == RAY_MISSING == "the ray executor needs the optional extra: pip install risjam[ray]"


@pytest.mark.ray
def test_ray_sweep_matches_local_pool(tmp_path):
    pytest.importorskip("ray")
    local = run_sweep(_runs(tmp_path, "local"), max_workers=2)
    remote = run_sweep(_runs(tmp_path, "ray"), executor="ray", address="local", max_workers=2)

    assert remote.completed == local.completed == ["a", "b", "c"]
    assert list(remote.failed) == list(local.failed) == ["bad", "nodone", "boom"]
    assert remote.failed["bad"] == local.failed["bad"] == "ValueError: bad seed 3"
    assert remote.failed["boom"].startswith("WorkerCrashedError")
    assert _tree(tmp_path / "ray") == _tree(tmp_path / "local")
    assert _count(_runs(tmp_path, "ray")[-1]) == 2  # max_retries=1: a crashing task runs twice

    import ray

    assert not ray.is_initialized()  # the sweep shut down the instance it started


def _alive(pid: int) -> bool:
    """True if the process exists and is not a zombie (PID 1 in a container may not reap orphans)."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except FileNotFoundError:
        return False
    return "\nState:\tZ" not in status


def test_sigterm_to_the_driver_stops_its_workers(tmp_path):
    """Terminating `reproduce-all` (the driver) must not leave orphaned workers running their jobs."""
    import signal
    import subprocess
    import sys
    import textwrap
    import time

    pid_file = tmp_path / "worker.pid"
    script = textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {str(Path(__file__).parent)!r})
        from pathlib import Path
        from risjam.orchestration.executors import Job, run_sweep
        from sweep_jobs import sleep_with_pid
        if __name__ == "__main__":
            run_sweep([Job("long", sleep_with_pid, {{"pid_file": {str(pid_file)!r}}}, Path({str(tmp_path / "run")!r}))],
                      max_workers=1)
    """)
    driver = subprocess.Popen([sys.executable, "-c", script])
    deadline = time.monotonic() + 60
    while not pid_file.exists() and time.monotonic() < deadline:
        time.sleep(0.1)
    assert pid_file.exists(), "the job never started"
    worker = int(pid_file.read_text())
    driver.send_signal(signal.SIGTERM)
    assert driver.wait(timeout=30) != 0
    deadline = time.monotonic() + 10
    while _alive(worker) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not _alive(worker), "the worker outlived its driver"
