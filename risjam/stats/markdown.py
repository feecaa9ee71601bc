"""Markdown tables of tidy frames, for the REPORT (no extra dependency)."""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np
import pandas as pd


def table(head: Sequence[object], rows: Iterable[Sequence[object]]) -> str:
    """A GitHub markdown table of already formatted cells (``str`` of each)."""
    return "\n".join(["| " + " | ".join(map(str, head)) + " |", "|" + "---|" * len(head),
                      *["| " + " | ".join(map(str, r)) + " |" for r in rows]])


def markdown_table(df: pd.DataFrame, floatfmt: str = ".3f") -> str:
    """A GitHub markdown table of ``df`` (floats formatted with ``floatfmt``, everything else with ``str``)."""
    return table(list(df.columns), ([format(v, floatfmt) if isinstance(v, float) else v for v in r]
                                    for r in df.itertuples(index=False)))


def number(v: float, digits: int = 3) -> str:
    """A cell: 3 decimals, or 3 significant digits from 1000 up; signed infinities as symbols."""
    if not np.isfinite(v):
        return "∞" if v > 0 else "−∞"
    return f"{v:.{digits}g}" if abs(v) >= 1000 else f"{v:.{digits}f}"


def interval(lo: float, hi: float) -> str:
    """A CI cell ``[lo, hi]``; an unbounded CI (a learned system with one seed) in words."""
    if not (np.isfinite(lo) and np.isfinite(hi)):
        return "unbounded (1 seed)"
    return f"[{number(lo)}, {number(hi)}]"
