"""Render-all entry point: tidy CSVs of a results directory in, ``figN.pdf`` / ``figN.png`` out.

Every requested figure is built and rendered to bytes first; only then are files written, each atomically, so a
failing figure (missing table, no data) leaves no partial or half-written output.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable
from pathlib import Path

import pandas as pd
from matplotlib.figure import Figure

from risjam.atomic import atomic_write_bytes
from risjam.errors import RisjamError
from risjam.figures.beyond import fig12, fig13, fig14, fig15
from risjam.figures.data import landmark_jammer
from risjam.figures.robustness import fig11
from risjam.figures.style import close, to_bytes
from risjam.figures.testing import fig7, fig8, fig9, fig10
from risjam.figures.training import fig4
from risjam.figures.trajectory import fig5, fig6
from risjam.schema import (BEYOND_CSI, BEYOND_JAMMER_MOTION, BEYOND_PHASE_BITS, BEYOND_RIS_SIZE, LANDMARKS,
                           TEST_EPISODES, TEST_STEPS, TRAIN, Table, read_sweep, read_table)

#: figure id -> (function, tables it reads, in argument order).
#: Figs 7-10 also take the landmarks' jammer, when landmarks.csv exists, as the nominal position: with robustness
#: tests at every T each position has as many rows as the trained one, so "most frequent" cannot tell them apart.
NOMINAL_JAMMER_FIGS = ("7", "8", "9", "10")
FIGURES: dict[str, tuple[Callable[..., Figure], tuple[Table, ...]]] = {
    "4": (fig4, (TRAIN,)),
    "5": (fig5, (TEST_STEPS, LANDMARKS)),
    "6": (fig6, (TEST_STEPS, LANDMARKS)),
    "7": (fig7, (TEST_EPISODES,)),
    "8": (fig8, (TEST_EPISODES,)),
    "9": (fig9, (TEST_EPISODES,)),
    "10": (fig10, (TEST_EPISODES,)),
    "11": (fig11, (TEST_EPISODES, LANDMARKS)),
    "12": (fig12, (BEYOND_CSI, TEST_EPISODES)),
    "13": (fig13, (BEYOND_PHASE_BITS,)),
    "14": (fig14, (BEYOND_JAMMER_MOTION,)),
    "15": (fig15, (BEYOND_RIS_SIZE, TEST_EPISODES)),
}
#: figures of the beyond-the-paper experiments (``risjam beyond ...``): "all" draws them only where their own table
#: (the first they read) exists in the results directory
OPTIONAL_FIGS = ("12", "13", "14", "15")
FORMATS = ("pdf", "png")
#: figures of a sweep directory (``sweep.csv``), not part of "all"
SWEEP_FIGURES = ("sensitivity",)


def figure_ids(figs: str | int | Iterable[str | int] = "all") -> list[str]:
    """Normalise a figure selection ("all", "7", 7, "fig7" or a sequence of them); unknown ids raise RisjamError."""
    if isinstance(figs, (str, int)):
        figs = list(FIGURES) if str(figs).strip().lower() == "all" else [figs]
    out: list[str] = []
    for f in figs:
        fid = str(f).strip().lower().removeprefix("fig")
        if fid not in FIGURES and fid not in SWEEP_FIGURES:
            raise RisjamError(f"unknown figure id {f!r} (known: {', '.join([*FIGURES, *SWEEP_FIGURES])})")
        if fid not in out:
            out.append(fid)
    return out


def render(
    results_dir: str | os.PathLike, out_dir: str | os.PathLike, figs: str | int | Iterable[str | int] = "all"
) -> list[Path]:
    """Draw the requested figures from ``results_dir/{train,test_episodes,test_steps,landmarks}.csv`` (only the
    tables they need) into ``out_dir/figN.{pdf,png}``; returns the written paths."""
    ids = figure_ids(figs)
    results_dir, out_dir = Path(results_dir), Path(out_dir)
    if isinstance(figs, str) and figs.strip().lower() == "all":
        ids = [f for f in ids if f not in OPTIONAL_FIGS or (results_dir / f"{FIGURES[f][1][0].name}.csv").is_file()]
    cache: dict[str, pd.DataFrame] = {}
    rendered: list[tuple[Path, bytes]] = []
    for fid in ids:
        if fid == "sensitivity":
            from risjam.figures.sensitivity import sensitivity

            try:
                fig = sensitivity(read_sweep(results_dir / "sweep.csv"))
            except RisjamError as exc:
                raise RisjamError(f"sensitivity: {exc}") from None
            try:
                rendered += [(out_dir / f"sensitivity.{fmt}", to_bytes(fig, fmt)) for fmt in FORMATS]
            finally:
                close(fig)
            continue
        func, tables = FIGURES[fid]
        args = []
        for table in tables:
            if table.name not in cache:
                try:
                    cache[table.name] = read_table(results_dir / f"{table.name}.csv", table)
                except RisjamError as exc:
                    raise RisjamError(f"fig{fid}: {exc}") from None
            args.append(cache[table.name])
        kwargs = {}
        if fid in NOMINAL_JAMMER_FIGS and (results_dir / "landmarks.csv").is_file():
            kwargs["jammer"] = landmark_jammer(read_table(results_dir / "landmarks.csv", LANDMARKS))
        fig = func(*args, **kwargs)
        try:
            rendered += [(out_dir / f"fig{fid}.{fmt}", to_bytes(fig, fmt)) for fmt in FORMATS]
        finally:
            close(fig)
    for path, data in rendered:
        atomic_write_bytes(path, data)
    return [p for p, _ in rendered]
