"""The figures: Figs 4-10 of the paper (Section V), the jammer-robustness Fig 11, the beyond-the-paper Figs 12-15 and
Fig 16 (which verdicts survive a physically bounded channel model), the sweep (sensitivity) figure and the
actor-saturation diagnostic.

One function per figure, tidy DataFrames (risjam.storage.schema) in, :class:`matplotlib.figure.Figure` out; never
imports the simulator, the systems or the protocol (only the shared estimators of risjam.stats), so every figure can
be redrawn from the CSV files alone.
:func:`draw` draws a selection from tables in memory (the plot glue reads a results directory and calls it).
"""

from risjam.figures.render import FIGURES, draw, figure_ids
from risjam.figures.robustness import fig11
from risjam.figures.testing import fig7, fig8, fig9, fig10
from risjam.figures.training import fig4
from risjam.figures.trajectory import fig5, fig6

__all__ = ["FIGURES", "draw", "fig4", "fig5", "fig6", "fig7", "fig8", "fig9", "fig10", "fig11", "figure_ids"]
