"""``risjam reference-check``: our TD3 / DDPG beside Stable-Baselines3's on Gymnasium tasks (issue #30 item 3).

Runs every (task, algo, impl) of the selection into its run directory (:func:`risjam.protocol.reference_tasks.
run_reference`; a complete one is skipped, so re-running resumes), then, from the CSVs of every complete run under
``out``, writes ``reference_eval.csv`` (the curves), ``reference_final.csv`` and ``reference_diff.csv``
(:mod:`risjam.stats.reference`) and ``figures/fig_reference.{pdf,png}`` (:func:`risjam.figures.reference.
fig_reference`).  Runs one after another in this process, one torch thread.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

from risjam.errors import RisjamError
from risjam.figures.reference import fig_reference
from risjam.figures.style import close, to_bytes
from risjam.protocol import reference_tasks as rt
from risjam.stats.reference import diff_table, final_table
from risjam.storage.atomic import atomic_write_bytes
from risjam.storage.rundir import is_complete
from risjam.storage.schema import REFERENCE_DIFF, REFERENCE_EVAL, REFERENCE_FINAL, write_table

FIGURE = "fig_reference"


def plan(tasks: Sequence[str], algos: Sequence[str], impls: Sequence[str], seeds: Sequence[int],
         steps: int | None = None, warmup: int | None = None, eval_every: int | None = None,
         eval_episodes: int | None = None, hp: Mapping[str, Any] | None = None) -> list[rt.Settings]:
    """The runs of a selection, validated (an unknown task, algorithm, implementation or hyperparameter, a bad
    budget: one RisjamError before any work)."""
    return [rt.settings_for(impl, algo, task, seeds, steps, warmup, eval_every, eval_episodes, hp)
            for task in tasks for algo in algos for impl in impls]


def reference_check(tasks: Sequence[str], algos: Sequence[str], impls: Sequence[str], seeds: Sequence[int],
                    out: str | Path, steps: int | None = None, warmup: int | None = None,
                    eval_every: int | None = None, eval_episodes: int | None = None,
                    hp: Mapping[str, Any] | None = None, echo: Callable[[str], None] = print) -> dict[str, Path]:
    """Run the selection (skipping complete runs), then write the gathered tables and the figure; returns their
    paths."""
    out = Path(out)
    runs = plan(tasks, algos, impls, seeds, steps, warmup, eval_every, eval_episodes, hp)
    for settings in runs:  # every refusal before any work
        rt.check_settings(out / settings.name, settings)
        why = None if is_complete(out / settings.name) else rt.available(settings.impl)
        if why:
            raise RisjamError(f"{settings.name}: {why}")
    for task in dict.fromkeys(s.task for s in runs if not is_complete(out / s.name)):
        rt.make_env(task).close()  # a simulator that is not installed (MuJoCo): one line, before any work
    for settings in runs:
        rt.run_reference(settings, out, echo)
    return summarise(out, echo)


def summarise(out: str | Path, echo: Callable[[str], None] = print) -> dict[str, Path]:
    """The tables and the figure from every complete run under ``out`` (CSV in, CSV and figure out)."""
    out = Path(out)
    evals = rt.gather(out)
    fin, dif = final_table(evals), diff_table(evals)
    paths = {"reference_eval": write_table(evals, out / "reference_eval.csv", REFERENCE_EVAL),
             "reference_final": write_table(fin, out / "reference_final.csv", REFERENCE_FINAL),
             "reference_diff": write_table(dif, out / "reference_diff.csv", REFERENCE_DIFF)}
    fig = fig_reference(evals)
    try:
        for fmt in ("pdf", "png"):
            path = out / "figures" / f"{FIGURE}.{fmt}"
            data = to_bytes(fig, fmt)
            if not (path.is_file() and path.read_bytes() == data):
                atomic_write_bytes(path, data)
            paths[f"figure_{fmt}"] = path
    finally:
        close(fig)
    final = fin[fin["metric"] == "final"]
    for r in final.itertuples(index=False):
        echo(f"{r.task:22s} {r.algo:5s} {r.impl:5s} final return {r.mean:9.1f} [{r.ci_lo:9.1f}, {r.ci_hi:9.1f}] "
             f"({r.seeds} seeds, {r.steps} steps)")
    for r in dif.itertuples(index=False):
        echo(f"{r.task:22s} {r.algo:5s} ours - sb3 ({r.metric}) {r.diff:9.1f} [{r.ci_lo:9.1f}, {r.ci_hi:9.1f}], "
             f"p {r.p_value:.3f}: {r.verdict}")
    return paths


__all__ = ["FIGURE", "plan", "reference_check", "summarise"]
