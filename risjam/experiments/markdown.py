"""Markdown tables of tidy frames, for the REPORT (no extra dependency)."""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import pandas as pd


def table(head: Sequence[object], rows: Iterable[Sequence[object]]) -> str:
    """A GitHub markdown table of already formatted cells (``str`` of each)."""
    return "\n".join(["| " + " | ".join(map(str, head)) + " |", "|" + "---|" * len(head),
                      *["| " + " | ".join(map(str, r)) + " |" for r in rows]])


def markdown_table(df: pd.DataFrame, floatfmt: str = ".3f") -> str:
    """A GitHub markdown table of ``df`` (floats formatted with ``floatfmt``, everything else with ``str``)."""
    return table(list(df.columns), ([format(v, floatfmt) if isinstance(v, float) else v for v in r]
                                    for r in df.itertuples(index=False)))
