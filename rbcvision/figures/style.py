"""Matplotlib figures sized for print, written as PNG and PDF.

Figures are built on :class:`matplotlib.figure.Figure` with the Agg canvas, never
through pyplot, so making them changes no global matplotlib state.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from ..files import atomic_path

#: Single-column width of the paper's journal, inches.
COLUMN_IN = 3.4
RC = {"font.size": 8, "axes.labelsize": 8, "axes.titlesize": 8, "legend.fontsize": 7,
      "xtick.labelsize": 7, "ytick.labelsize": 7, "lines.linewidth": 1.2}
SOLUTION_COLOURS = {"BS": "#1f77b4", "BS+Dex70": "#2ca02c", "BS+Dex150": "#d62728"}
DP_COLOURS = {20.0: "#9467bd", 50.0: "#1f77b4", 100.0: "#2ca02c", 1000.0: "#d62728"}
CLASS_COLOURS = {"PP": "#1f77b4", "PR": "#9467bd", "PS": "#2ca02c", "SS": "#d62728",
                 "SP": "#ff7f0e", "Other": "#7f7f7f"}


def new_figure(width_in: float = COLUMN_IN, height_in: float = 2.6) -> Figure:
    """A figure with the print style (applied to this figure only)."""
    import matplotlib as mpl

    with mpl.rc_context(RC):
        fig = Figure(figsize=(width_in, height_in), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def styled(func):
    """Run a plotting function under the print rc parameters (locally)."""
    import functools

    import matplotlib as mpl

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        with mpl.rc_context(RC):
            return func(*args, **kwargs)
    return wrapper


def save(fig: Figure, folder, label: str, *, dpi: int = 300) -> list[Path]:
    """Write ``folder/label.png`` and ``folder/label.pdf`` atomically; return the paths."""
    folder = Path(folder)
    paths = []
    for ext in ("png", "pdf"):
        path = folder / f"{label}.{ext}"
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format=ext, dpi=dpi)
        paths.append(path)
        # the layout is solved by the first save; keep it for the second (half the cost)
        fig.set_layout_engine("none")
    return paths


def colour(key, table, i=0):
    """Colour of a solution/pressure (falls back on the default cycle)."""
    if key in table:
        return table[key]
    try:
        f = float(key)
        if f in table:
            return table[f]
    except (TypeError, ValueError):
        pass
    return f"C{i % 10}"


def dp_label(dp) -> str:
    return "?" if not np.isfinite(float(dp)) else f"{float(dp):g} mbar"


def sol_label(sol) -> str:
    return str(sol) if str(sol) else "(no solution)"


def no_data(ax, text="no data"):
    ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes, color="0.5")
