"""Run a sweep of jobs on a laptop (process pool) or a cluster (Ray) without a home-made scheduler.

Each job owns one run directory and is complete iff its ``DONE`` marker exists (docs/CONTRACTS.md), so a sweep is
resumable: complete jobs are skipped, a finished job is never lost when another one fails, and re-running the same
sweep redoes only the failed or unfinished jobs.  The engine sits behind ``concurrent.futures.Executor``; only
``submit`` and ``as_completed`` are relied on.

* ``"local"``: a ``ProcessPoolExecutor`` ("spawn" context, one worker per core, one torch/BLAS thread per worker).
  A worker that dies (``os._exit``, segfault, OOM kill) breaks the whole pool; the pool is rebuilt and the unfinished
  jobs are resubmitted.  Only the job(s) that were running in the dead worker are charged a crash (workers killed by
  the pool's own clean-up are not); a job charged ``max_crashes`` times is reported failed.
* ``"ray"``: Ray core tasks (``num_cpus=1``, ``max_retries=1``: a task whose worker dies twice fails).  Run
  directories must then be on storage shared by the driver and the workers.

Exceptions raised by a job are caught in the worker and reported as ``"ExceptionType: message"``; they never stop
the other jobs and are not retried (a deterministic bug would fail again).
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
import sys
import tempfile
import threading
import traceback
from collections.abc import Callable, Iterable
from concurrent.futures import Executor, Future, ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from risjam.errors import RisjamError

DONE = "DONE"
EXECUTORS = ("local", "ray")
RAY_MISSING = "the ray executor needs the optional extra: pip install risjam[ray]"
_THREAD_VARS = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMEXPR_NUM_THREADS",
                "VECLIB_MAXIMUM_THREADS")

EventHook = Callable[[str, str, str], None]


@dataclass(frozen=True)
class Job:
    """One unit of work: ``fn(**kwargs)`` must fill ``run_dir`` and write its ``DONE`` marker there last.

    ``run_dir`` is what the runner checks (skip if complete, fail if still incomplete after ``fn`` returns); pass it
    in ``kwargs`` too if ``fn`` needs it.  ``fn`` must be picklable by reference (a top-level function of an
    importable module) for the process pool.
    """

    name: str
    fn: Callable[..., Any]
    kwargs: dict[str, Any]
    run_dir: Path

    def __post_init__(self) -> None:
        object.__setattr__(self, "run_dir", Path(self.run_dir))
        if not callable(self.fn):
            raise RisjamError(f"job {self.name!r}: fn is not callable: {self.fn!r}")


@dataclass
class SweepReport:
    """Outcome of ``run_sweep``; names are in job order.  ``failed`` maps name -> one-line reason."""

    completed: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    failed: dict[str, str] = field(default_factory=dict)
    tracebacks: dict[str, str] = field(default_factory=dict)  # full worker tracebacks of failed jobs, for debugging

    @property
    def ok(self) -> bool:
        return not self.failed


def is_complete(run_dir: str | os.PathLike) -> bool:
    """True iff the run directory holds its ``DONE`` marker (the job finished and wrote everything)."""
    return (Path(run_dir) / DONE).is_file()


# ----------------------------------------------------------------------------------------------------------- workers
_current_lease: Path | None = None  # lease file of the job running in this pool worker, if any


def _on_sigterm(signum: int, frame: Any) -> None:
    """Pool clean-up terminates healthy workers after a crash: drop the lease so the job is not blamed, then exit."""
    if _current_lease is not None:
        _current_lease.unlink(missing_ok=True)
    os._exit(128 + signum)


def _init_worker() -> None:
    """Pool-worker initializer: one compute thread per worker (the pool provides the parallelism), SIGTERM hook."""
    for var in _THREAD_VARS:
        os.environ[var] = "1"
    signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        import torch  # lazily: only the workers pay for it
    except ImportError:  # pragma: no cover - torch is a core dependency
        return
    torch.set_num_threads(1)
    try:
        torch.set_num_interop_threads(1)
    except RuntimeError:  # already set or parallel work already started
        pass


def _noop() -> None:
    """Trailing no-op task, see ``_run_round``."""


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip()
    first = text.splitlines()[0] if text else ""
    return f"{type(exc).__name__}: {first}" if first else type(exc).__name__


def _execute(job: Job, lease: str | None = None) -> tuple[bool, str, str]:
    """Run one job in a worker; return (ok, one-line reason, traceback) instead of raising, so that every engine
    reports job errors the same way and unpicklable exceptions cannot break the result channel."""
    global _current_lease
    if lease is not None:
        _current_lease = Path(lease)
        _current_lease.write_text(str(os.getpid()))
    try:
        job.fn(**job.kwargs)
        if not is_complete(job.run_dir):
            return False, f"job returned without writing its {DONE} marker in {job.run_dir}", ""
        return True, "", ""
    except Exception as exc:  # noqa: BLE001 - reported, never swallowed
        return False, _one_line(exc), traceback.format_exc()
    finally:
        if lease is not None:
            _current_lease = None
            Path(lease).unlink(missing_ok=True)


# --------------------------------------------------------------------------------------------------------- executors
def _import_ray() -> Any:
    try:
        import ray
    except ImportError as exc:
        raise RisjamError(RAY_MISSING) from exc
    return ray


def _ray_call(fn: Callable[..., Any], *args: Any, **kwargs: Any) -> Any:
    return fn(*args, **kwargs)


class RayExecutor(Executor):
    """Thin ``Executor`` over Ray core tasks: ``submit`` returns ``ObjectRef.future()``.

    ``address``: a cluster address (``"auto"``, ``"ray://host:10001"``, ...), else env ``RAY_ADDRESS``, else
    ``"local"`` (a fresh single-machine instance with ``max_workers`` or all cores).  On a cluster the risjam package
    is shipped to the workers (``runtime_env.py_modules``); locally the driver's ``sys.path`` is passed on instead, so
    that whatever the process pool can import, Ray workers can import too.  ``shutdown`` stops Ray only if this
    executor started it.
    """

    def __init__(self, address: str | None = None, max_workers: int | None = None) -> None:
        ray = _import_ray()
        self._ray = ray
        address = address or os.environ.get("RAY_ADDRESS") or "local"
        self._started = not ray.is_initialized()
        if self._started:
            if address == "local":
                paths = os.pathsep.join(p for p in sys.path if p)
                ray.init(address="local", num_cpus=max_workers or os.cpu_count(), include_dashboard=False,
                         log_to_driver=False, ignore_reinit_error=True,
                         runtime_env={"env_vars": {"PYTHONPATH": paths}})
            else:
                ray.init(address=address, ignore_reinit_error=True,
                         runtime_env={"py_modules": [str(Path(__file__).resolve().parents[1])]})
        self._remote = ray.remote(num_cpus=1, max_retries=1)(_ray_call)

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Future:
        return self._remote.remote(fn, *args, **kwargs).future()

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        if self._started and self._ray.is_initialized():
            self._ray.shutdown()
        self._started = False


def make_executor(kind: str, max_workers: int | None = None, address: str | None = None) -> Executor:
    """Build the named engine: ``"local"`` (process pool sized to the cores) or ``"ray"`` (see ``RayExecutor``)."""
    if kind == "local":
        if address is not None:
            raise RisjamError(f"executor 'local' takes no address (got {address!r}); use executor='ray'")
        return ProcessPoolExecutor(max_workers=max_workers or os.cpu_count() or 1,
                                   mp_context=multiprocessing.get_context("spawn"), initializer=_init_worker)
    if kind == "ray":
        return RayExecutor(address=address, max_workers=max_workers)
    raise RisjamError(f"unknown executor {kind!r}: expected one of {', '.join(EXECUTORS)}")


# ------------------------------------------------------------------------------------------------------------ sweep
def _check_jobs(jobs: list[Job]) -> None:
    names: set[str] = set()
    dirs: dict[Path, str] = {}
    for job in jobs:
        if job.name in names:
            raise RisjamError(f"duplicate job name {job.name!r} in sweep")
        names.add(job.name)
        key = job.run_dir.resolve()
        if key in dirs:
            raise RisjamError(f"jobs {dirs[key]!r} and {job.name!r} share the run directory {job.run_dir}")
        dirs[key] = job.name


def run_sweep(jobs: Iterable[Job], executor: str = "local", max_workers: int | None = None,
              address: str | None = None, on_event: EventHook | None = None, max_crashes: int = 2) -> SweepReport:
    """Run every job whose run directory is not complete yet; never raises for a failing job.

    ``on_event(kind, job_name, detail)`` is called in the driver with kind in ``skipped``, ``submitted``,
    ``completed``, ``failed`` (detail = one-line reason) and ``crashed`` (local pool: the job's worker died and the job
    will be resubmitted; detail = reason).  ``max_crashes`` bounds the worker deaths charged to one job (local pool;
    Ray uses ``max_retries=1``, i.e. two).
    """
    jobs = list(jobs)
    _check_jobs(jobs)
    if executor not in EXECUTORS:
        raise RisjamError(f"unknown executor {executor!r}: expected one of {', '.join(EXECUTORS)}")
    if executor == "local" and address is not None:
        raise RisjamError(f"executor 'local' takes no address (got {address!r}); use executor='ray'")
    emit: EventHook = on_event or (lambda kind, name, detail: None)
    report = SweepReport()
    todo: list[Job] = []
    for job in jobs:
        if is_complete(job.run_dir):
            report.skipped.append(job.name)
            emit("skipped", job.name, "")
        else:
            todo.append(job)

    crashes: dict[str, int] = {}
    with _sigterm_as_exit(), tempfile.TemporaryDirectory(prefix="risjam-leases-") as lease_dir:
        while todo:
            todo = _run_round(todo, executor, max_workers, address, Path(lease_dir), crashes, max_crashes,
                              report, emit)

    order = {job.name: i for i, job in enumerate(jobs)}
    report.completed.sort(key=order.__getitem__)
    report.failed = dict(sorted(report.failed.items(), key=lambda kv: order[kv[0]]))
    return report


@contextlib.contextmanager
def _sigterm_as_exit():
    """Turn SIGTERM into SystemExit in the driver, so that a terminated sweep still stops its workers."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        raise SystemExit(128 + signum)

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _terminate_workers(pool: Executor) -> None:
    """Terminate a process pool's workers; ``shutdown`` alone would wait for the running jobs to finish."""
    for proc in list((getattr(pool, "_processes", None) or {}).values()):
        if proc.is_alive():
            proc.terminate()


def _run_round(todo: list[Job], kind: str, max_workers: int | None, address: str | None, lease_dir: Path,
               crashes: dict[str, int], max_crashes: int, report: SweepReport, emit: EventHook) -> list[Job]:
    """Submit ``todo`` to a fresh engine, record outcomes; return the jobs to resubmit after a pool crash."""
    local = kind == "local"
    workers = min(max_workers or os.cpu_count() or 1, len(todo)) if local else max_workers
    pool = make_executor(kind, workers, address)
    leases = {job.name: lease_dir / f"{i}.lease" for i, job in enumerate(todo)}
    broken: list[Job] = []
    try:
        futures: dict[Future, Job] = {}
        for job in todo:
            futures[pool.submit(_execute, job, str(leases[job.name]) if local else None)] = job
            emit("submitted", job.name, "")
        if local:
            # CPython race (seen on 3.11): submit() wakes the pool's manager thread *before* spawning the new
            # worker, so the manager may watch the older workers only and notice the last one's death late (when
            # another job ends).  One more submit, which spawns nothing, wakes it with the full set of workers.
            pool.submit(_noop)
        for fut in as_completed(futures):
            job = futures[fut]
            try:
                ok, reason, tb = fut.result()
            except BrokenProcessPool:
                broken.append(job)
                continue
            except Exception as exc:  # engine-level failure (e.g. Ray WorkerCrashedError after its retry)
                ok, reason, tb = False, _one_line(exc), ""
            if ok:
                report.completed.append(job.name)
                emit("completed", job.name, "")
            else:
                report.failed[job.name] = reason
                report.tracebacks[job.name] = tb
                emit("failed", job.name, reason)
    except BaseException:  # SIGTERM (see _sigterm_as_exit), Ctrl-C, a driver bug: do not leave workers running
        if local:
            _terminate_workers(pool)
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)

    if not broken:
        return []
    # A lease left behind marks a job whose worker died without the pool's SIGTERM; blame only those.  If none is
    # left (e.g. the initializer failed), blame every unfinished job so that the loop stays bounded.
    suspects = {job.name for job in broken if leases[job.name].exists()}
    for path in lease_dir.iterdir():
        path.unlink(missing_ok=True)
    if not suspects:
        suspects = {job.name for job in broken}
    resubmit: list[Job] = []
    for job in broken:
        if is_complete(job.run_dir):  # finished just before the pool broke
            report.completed.append(job.name)
            emit("completed", job.name, "")
        elif job.name in suspects:
            crashes[job.name] = crashes.get(job.name, 0) + 1
            n = crashes[job.name]
            reason = f"worker process died {n} time(s) while running this job (os._exit, segfault or OOM kill?)"
            if n >= max_crashes:
                report.failed[job.name] = reason
                report.tracebacks[job.name] = ""
                emit("failed", job.name, reason)
            else:
                emit("crashed", job.name, reason)
                resubmit.append(job)
        else:
            resubmit.append(job)
    return resubmit
