"""Probability densities: span-wise position (Fig. dist) and n = 2 cluster length
(Figs. pdf_CT2, pure_hydro) with their fitted bi-Gaussian peaks."""

from __future__ import annotations

import numpy as np

from ..stats.peaks import mixture_pdf
from .style import DP_COLOURS, colour, dp_label, new_figure, no_data, sol_label, styled


@styled
def dist_figure(stats, *, solution="BS"):
    """Fig. dist: density of the cell-centre to axis distance per pressure drop."""
    d = stats["dist"]
    if not (d["solution"] == solution).any() and len(d):
        solution = d["solution"].iloc[0]          # e.g. a manifest without solutions
    d = d[d["solution"] == solution]
    fig = new_figure(height_in=2.4)
    ax = fig.add_subplot()
    if d.empty:
        no_data(ax, f"no {solution} cells")
    for i, (dp, g) in enumerate(d.groupby("dp_mbar")):
        ax.plot(g["offset_um"], g["density"], drawstyle="steps-mid",
                color=colour(dp, DP_COLOURS, i), label=dp_label(dp))
    ax.set_xlabel("distance of cell centre to channel axis (µm)")
    ax.set_ylabel("probability density (1/µm)")
    ax.set_title(f"{sol_label(solution)}, positions 1–10 mm")
    if not d.empty:
        ax.legend(frameon=False)
    return fig


def _fitted_curve(table3, sol, dp, grid):
    row = table3[(table3["solution"] == sol) & (table3["dp_mbar"] == dp)]
    if row.empty or int(row["n_peaks"].iloc[0]) == 0:
        return None
    r = row.iloc[0]
    peaks = [{"center": r[f"L{i}_um"], "w_minus": r[f"w{i}_minus_um"],
              "w_plus": r[f"w{i}_plus_um"], "weight": r[f"weight{i}"]}
             for i in range(1, int(r["n_peaks"]) + 1)]
    return mixture_pdf(grid, peaks)


@styled
def length_pdf_figure(stats, name, *, solutions, title):
    """Figs. pdf_CT2 / pure_hydro: one panel per solution, a line per pressure drop;
    pure_hydro also draws the fitted double bi-Gaussian (dashed)."""
    d = stats[name]
    fig = new_figure(height_in=1.6 * max(1, len(solutions)) + 0.4)
    axes = fig.subplots(len(solutions), 1, sharex=True, squeeze=False)[:, 0]
    grid = np.linspace(0, float(d["length_um"].max()) + 1 if len(d) else 20, 400)
    for ax, sol in zip(axes, solutions, strict=True):
        g_sol = d[d["solution"] == sol]
        if g_sol.empty:
            no_data(ax, f"no {sol} clusters")
        for i, (dp, g) in enumerate(g_sol.groupby("dp_mbar")):
            c = colour(dp, DP_COLOURS, i)
            ax.plot(g["length_um"], g["density"], drawstyle="steps-mid", color=c,
                    label=f"{dp_label(dp)} (N={int(g['count'].sum())})")
            fitted = _fitted_curve(stats["table3"], sol, dp, grid) if name == "pure_hydro" \
                or sol == "BS" else None
            if fitted is not None:
                ax.plot(grid, fitted, "--", color=c, lw=0.8)
        ax.set_ylabel("prob. density (1/µm)")
        ax.set_title(sol_label(sol), loc="left")
        if not g_sol.empty:
            ax.set_ylim(0, 1.5 * float(g_sol["density"].max()) or 1.0)   # room for the legend
            ax.legend(frameon=False, loc="upper right", fontsize=6)
    axes[-1].set_xlabel("cluster length L, n = 2 (µm)")
    fig.suptitle(title)
    return fig
