"""Render-all entry point: tidy tables (a results directory's CSVs, or frames gathered elsewhere) in, ``figN.pdf`` /
``figN.png`` out.

Every requested figure is built and rendered to bytes first; only then are files written, each atomically, so a
failing figure (missing table, no data) leaves no partial or half-written output.  A file whose bytes are already on
disk is not rewritten (figures carry no dates: :data:`risjam.figures.style.METADATA`), so re-plotting unchanged data
changes nothing.  With a ``notice`` callback, a figure whose inputs are missing is skipped with a one-line notice
instead of failing the whole selection.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd
from matplotlib.figure import Figure

from risjam.storage.atomic import atomic_write_bytes
from risjam.errors import RisjamError
from risjam.figures.beyond import fig12, fig13, fig14, fig15
from risjam.figures.data import landmark_jammer
from risjam.figures.gap import fig17
from risjam.figures.robustness import fig11
from risjam.figures.style import close, is_user_system, system_style, to_bytes, user_systems
from risjam.figures.testing import fig7, fig8, fig9, fig10
from risjam.figures.training import fig4, fig_saturation
from risjam.figures.trajectory import fig5, fig6
from risjam.figures.validity import fig16
from risjam.storage.schema import (BEYOND_CSI, BEYOND_JAMMER_MOTION, BEYOND_PHASE_BITS, BEYOND_RIS_SIZE,
                                   BEYOND_VALIDITY, GAP_FLIGHTS, LANDMARKS, TEST_EPISODES, TEST_STEPS, TRAIN, Table)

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
    "16": (fig16, (BEYOND_VALIDITY, TEST_EPISODES)),
    "17": (fig17, (GAP_FLIGHTS, LANDMARKS)),
    "saturation": (fig_saturation, (TRAIN,)),
}
#: diagnostic figures (not the paper's) -> (table, column): "all" draws them only where that column is recorded
DIAGNOSTIC_FIGS = {"saturation": ("train", "accel_saturation")}  # the collapse rule's column
#: figures of the beyond-the-paper experiments (``risjam beyond ...``): "all" draws them only where their own table
#: (the first they read) exists in the results directory
OPTIONAL_FIGS = ("12", "13", "14", "15", "16", "17")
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


SWEEP = "sweep"  # the key of a sweep.csv in a tables mapping
#: figures that draw only some systems: why a user system (a --label, a scored policy) is not among them
LEAVES_OUT = {
    "4": "Fig 4 draws the training curves of the paper's six systems only",
    "11": "Fig 11 compares the paper's TD3 and DDPG systems only",
    **{f: "not in {table}.csv: its experiment (risjam beyond) was not run on it" for f in OPTIONAL_FIGS},
}
#: tables whose systems a figure may draw (the rest of the user systems present are left out, and said so)
_SHOWN_FROM = {"12": "beyond_csi", "13": "beyond_phase_bits", "14": "beyond_jammer_motion", "15": "beyond_ris_size",
               "16": "beyond_validity"}


def _keys(df: pd.DataFrame | None) -> set[tuple[str, int]]:
    if df is None or not {"algo", "n_elements"} <= set(df.columns):
        return set()
    return {(str(a), int(n)) for a, n in df[["algo", "n_elements"]].drop_duplicates().itertuples(index=False)}


def left_out(fid: str, tables: Mapping[str, pd.DataFrame]) -> tuple[list[tuple[str, int]], str]:
    """The user systems of ``tables`` (test, steps, train) that figure ``fid`` does not draw, and why."""
    if fid not in LEAVES_OUT:
        return [], ""
    present = {k for t in (TEST_EPISODES, TEST_STEPS, TRAIN) for k in _keys(tables.get(t.name))
               if is_user_system(*k)}
    shown = _keys(tables.get(_SHOWN_FROM[fid])) if fid in _SHOWN_FROM else set()
    return sorted(present - shown), LEAVES_OUT[fid].format(table=_SHOWN_FROM.get(fid, ""))


def _footnote(fig: Figure, text: str) -> None:
    """A small note under the figure (wrapped to its width)."""
    import textwrap

    width = int(fig.get_figwidth() * 24)  # characters of ~5.5 pt per line across the figure
    fig.text(0.0, 0.0, "\n".join(textwrap.wrap(text, width)), fontsize=5.5, color="0.3", ha="left", va="top")


@dataclass
class Drawn:
    """What :func:`draw` did: every figure file of the selection, the ones already identical on disk (not
    rewritten), and the figures skipped with the reason."""

    paths: list[Path] = field(default_factory=list)
    unchanged: list[Path] = field(default_factory=list)
    skipped: dict[str, str] = field(default_factory=dict)


def inputs(figs: str | int | Iterable[str | int] = "all") -> set[str]:
    """Names of the tables a figure selection reads (landmarks.csv too where it names the nominal jammer)."""
    ids = figure_ids(figs)
    extra = {LANDMARKS.name} if set(ids) & set(NOMINAL_JAMMER_FIGS) else set()
    return {t for fid in ids for t in _inputs(fid)} | extra


def _inputs(fid: str) -> tuple[str, ...]:
    """Names of the tables figure ``fid`` needs."""
    return (SWEEP,) if fid in SWEEP_FIGURES else tuple(t.name for t in FIGURES[fid][1])


def draw(tables: Mapping[str, pd.DataFrame], out_dir: str | os.PathLike,
         figs: str | int | Iterable[str | int] = "all", notice: Callable[[str], None] | None = None) -> Drawn:
    """Draw the requested figures from ``tables`` (table name -> frame) into ``out_dir/figN.{pdf,png}``.

    Without ``notice`` a figure lacking a table or data raises :class:`RisjamError` and nothing is written; with it,
    such a figure is skipped and ``notice`` gets one line saying why.  "all" draws the beyond-the-paper figures only
    where their own table is present.
    """
    ids = figure_ids(figs)
    out_dir = Path(out_dir)
    if isinstance(figs, str) and figs.strip().lower() == "all":
        ids = [f for f in ids if f not in OPTIONAL_FIGS or FIGURES[f][1][0].name in tables]
        ids = [f for f in ids if f not in DIAGNOSTIC_FIGS or _recorded(tables, *DIAGNOSTIC_FIGS[f])]
    drawn = Drawn()
    rendered: list[tuple[Path, bytes]] = []
    with user_systems(set().union(*(_keys(tables.get(t.name)) for t in (TEST_EPISODES, TEST_STEPS, TRAIN)))):
        _draw_each(ids, tables, out_dir, drawn, rendered, notice)
    for path, data in rendered:
        if path.is_file() and path.read_bytes() == data:
            drawn.unchanged.append(path)
        else:
            atomic_write_bytes(path, data)
        drawn.paths.append(path)
    return drawn


def _draw_each(ids, tables, out_dir: Path, drawn: Drawn, rendered: list, notice) -> None:
    for fid in ids:
        name = f"fig{fid}" if fid.isdigit() else fid  # sensitivity.png, saturation.png
        try:
            missing = [t for t in _inputs(fid) if t not in tables]
            if missing:
                what = "sweep.csv" if missing == [SWEEP] else ", ".join(f"{t}.csv" for t in missing)
                raise RisjamError(f"{name}: missing {what}")
            rendered += _render_one(fid, name, tables, out_dir)
        except RisjamError as exc:
            if notice is None:
                raise
            drawn.skipped[fid] = str(exc).removeprefix(f"{name}: ")
            notice(f"{name} skipped: {drawn.skipped[fid]}")
            continue
        out, why = left_out(fid, tables)
        if out and notice is not None:
            notice(f"{name} leaves out {', '.join(system_style(*k).label for k in out)}: {why}")


def _recorded(tables: Mapping[str, pd.DataFrame], table: str, column: str) -> bool:
    """Whether ``tables[table]`` has ``column`` with at least one value (files written before it lack it)."""
    df = tables.get(table)
    return df is not None and column in df.columns and bool(df[column].notna().any())


def _render_one(fid: str, name: str, tables: Mapping[str, pd.DataFrame], out_dir: Path) -> list[tuple[Path, bytes]]:
    if fid in SWEEP_FIGURES:
        from risjam.figures.sensitivity import sensitivity

        try:
            fig = sensitivity(tables[SWEEP])
        except RisjamError as exc:
            raise RisjamError(f"{name}: {exc}") from None
    else:
        func, needs = FIGURES[fid]
        kwargs = {}
        if fid in NOMINAL_JAMMER_FIGS and LANDMARKS.name in tables:
            kwargs["jammer"] = landmark_jammer(tables[LANDMARKS.name])
        try:
            fig = func(*(tables[t.name] for t in needs), **kwargs)
        except RisjamError as exc:
            msg = str(exc)
            raise RisjamError(msg if msg.startswith(f"{name}:") else f"{name}: {msg}") from None
    out, why = left_out(fid, tables)
    if out:  # said in the figure too, not only on the terminal
        _footnote(fig, f"Not shown: {', '.join(system_style(*k).label for k in out)} ({why}).")
    try:
        return [(out_dir / f"{name}.{fmt}", to_bytes(fig, fmt)) for fmt in FORMATS]
    finally:
        close(fig)


