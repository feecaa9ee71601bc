"""`risjam plot`: the figures of any runs (a run directory, a directory of runs, a gathered reproduction), from CSV.

The glue between storage (reading a results directory) and the figures (tables in, figures out)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Callable, Iterable, Sequence

from risjam.errors import RisjamError


def default_out(sources: Sequence[str | os.PathLike]) -> Path:
    """``SOURCE/figures`` for a single source; several sources need an explicit output directory."""
    if len(sources) != 1:
        raise RisjamError("plotting several sources needs --out DIR for the figures")
    return Path(sources[0]) / "figures"


def plot(sources: Sequence[str | os.PathLike], out_dir: str | os.PathLike | None = None,
         figs: str | Iterable[str] = "all", echo: Callable[[str], None] = print) -> list[Path]:
    """Gather ``sources`` (:func:`risjam.storage.gather.load`) and draw ``figs`` into ``out_dir`` (default
    :func:`default_out`); a figure lacking its inputs is skipped with a one-line notice, and files whose bytes are
    unchanged are left alone.  Returns the figure files; raises RisjamError when no figure could be drawn."""
    from risjam.storage.gather import load
    from risjam.figures.render import draw, figure_ids

    figure_ids(figs)  # an unknown figure id fails before anything is read
    out = Path(out_dir) if out_dir is not None else default_out(sources)
    drawn = draw(load(sources, echo), out, figs, notice=echo)
    if not drawn.paths:
        raise RisjamError(f"no figure could be drawn from {', '.join(map(str, sources))}")
    unchanged = set(drawn.unchanged)
    for path in drawn.paths:
        echo(f"{'unchanged' if path in unchanged else 'wrote'} {path}")
    return drawn.paths


def render(results_dir: str | os.PathLike, out_dir: str | os.PathLike, figs: str | int | Iterable[str | int] = "all",
           notice: Callable[[str], None] | None = None) -> list[Path]:
    """Draw the requested figures from the tidy CSVs of ``results_dir`` into ``out_dir/figN.{pdf,png}`` (see
    :func:`risjam.figures.render.draw`); returns the figure files (written, or already identical)."""
    from risjam.storage.gather import read_results
    from risjam.figures.render import draw, figure_ids, inputs

    results_dir = Path(results_dir)
    figure_ids(figs)  # an unknown id fails before any file is read
    tables = read_results(results_dir, inputs(figs)) if results_dir.is_dir() else {}
    return draw(tables, out_dir, figs, notice).paths
