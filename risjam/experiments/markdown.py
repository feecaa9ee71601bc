"""Markdown tables of tidy frames, for the REPORT (no extra dependency)."""

from __future__ import annotations

import pandas as pd


def markdown_table(df: pd.DataFrame, floatfmt: str = ".3f") -> str:
    """A GitHub markdown table of ``df`` (floats formatted with ``floatfmt``, everything else with ``str``)."""
    cols = list(df.columns)
    head = "| " + " | ".join(map(str, cols)) + " |\n|" + "---|" * len(cols)
    lines = ["| " + " | ".join(format(v, floatfmt) if isinstance(v, float) else str(v) for v in r) + " |"
             for r in df.itertuples(index=False)]
    return head + "\n" + "\n".join(lines)
