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


def _snapshot_targets(stats, name, sol, dp):
    """Lengths (um) to photograph on the (sol, dp) curve: the two fitted peak centres
    of table3, else the mode of the plotted density (one peak or no fit)."""
    row = stats["table3"][(stats["table3"]["solution"] == sol)
                          & (stats["table3"]["dp_mbar"] == dp)]
    if not row.empty and int(row["n_peaks"].iloc[0]) == 2:
        return [float(row["L1_um"].iloc[0]), float(row["L2_um"].iloc[0])]
    d = stats[name]
    g = d[(d["solution"] == sol) & (d["dp_mbar"] == dp)]
    if g.empty or not (g["count"] > 0).any():
        return []
    return [float(g["length_um"].iloc[int(np.argmax(g["density"].to_numpy()))])]


def pdf_snapshots(stats, cells, source, *, solutions, name="pdf_CT2", dp_mbar=None):
    """Photographs of n = 2 clusters at the characteristic lengths of each solution.

    For each solution, on the curve of ``dp_mbar`` (default: the pressure drop with the
    most n = 2 clusters), the passing n = 2 cluster nearest each target length
    (fitted peak centres, else the density's mode) is cut from its recording with
    :func:`rbcvision.figures.montage.cut_nearest`.

    Returns
    -------
    list of dict
        solution, dp_mbar, target_um, length_um (of the chosen cluster), key, frame,
        cluster, crop ((h, w) float32 in [0, 1]); targets that cannot be cut are left out.
    """
    from .montage import cut_nearest

    passing = stats["passing"]
    two = passing[passing["n"] == 2]
    if name == "pure_hydro":
        two = two[two["kind"] == "hydrodynamic"]
    out = []
    for sol in solutions:
        sel = two[two["solution"] == sol]
        if sel.empty:
            continue
        dp = dp_mbar if dp_mbar is not None else sel["dp_mbar"].value_counts().idxmax()
        sel = sel[sel["dp_mbar"] == dp]
        for target in _snapshot_targets(stats, name, sol, dp):
            found = cut_nearest(cells, sel, source, target_um=target)
            if found is None:
                continue
            row, crop = found
            out.append({"solution": sol, "dp_mbar": dp, "target_um": target,
                        "length_um": float(row["length_um"]), "key": row["key"],
                        "frame": int(row["frame"]), "cluster": int(row["cluster"]),
                        "crop": crop})
    return out


def _draw_snapshots(ax, shots, curve, color):
    """Crops as insets along the top of ``ax``, an arrow (in the line's ``color``) from
    each to its length on ``curve`` (length_um, density of the plotted line)."""
    shots = sorted(shots, key=lambda s: s["target_um"])
    width = min(0.22, 0.6 / max(1, len(shots)))
    for i, shot in enumerate(shots):
        x0 = 0.03 + i * (width + 0.04)
        inset = ax.inset_axes([x0, 0.58, width, 0.38])
        inset.imshow(shot["crop"], cmap="gray", vmin=0, vmax=1, interpolation="nearest",
                     aspect="auto")
        inset.set_xticks([])
        inset.set_yticks([])
        near = int(np.argmin(np.abs(curve[0] - shot["target_um"])))
        ax.annotate("", xy=(shot["target_um"], curve[1][near]), xycoords="data",
                    xytext=(x0 + width / 2, 0.58), textcoords="axes fraction",
                    arrowprops={"arrowstyle": "->", "lw": 0.7, "color": color})


@styled
def length_pdf_figure(stats, name, *, solutions, title, cells=None, source=None):
    """Figs. pdf_CT2 / pure_hydro: one panel per solution, a line per pressure drop;
    pure_hydro also draws the fitted double bi-Gaussian (dashed).

    pdf_CT2 also shows photographs of n = 2 clusters at the characteristic lengths
    (:func:`pdf_snapshots`) with arrows to the curve, when ``cells`` and a frame
    ``source`` (:class:`rbcvision.figures.montage.FrameSource`) are given and the
    recordings can be read; otherwise a note says why there are none.
    """
    d = stats[name]
    shots = []
    if name == "pdf_CT2" and cells is not None and source is not None:
        shots = pdf_snapshots(stats, cells, source, solutions=solutions, name=name)
    fig = new_figure(height_in=1.6 * max(1, len(solutions)) + 0.4)
    axes = fig.subplots(len(solutions), 1, sharex=True, squeeze=False)[:, 0]
    grid = np.linspace(0, float(d["length_um"].max()) + 1 if len(d) else 20, 400)
    for ax, sol in zip(axes, solutions, strict=True):
        g_sol = d[d["solution"] == sol]
        mine = [s for s in shots if s["solution"] == sol]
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
            # room for the legend (and the photographs above the curves)
            top = float(g_sol["density"].max()) * (2.4 if mine else 1.5)
            ax.set_ylim(0, top or 1.0)
            ax.legend(frameon=False, loc="upper right", fontsize=6)
        if mine:
            dps = list(g_sol.groupby("dp_mbar").groups)
            dp = mine[0]["dp_mbar"]
            g = g_sol[g_sol["dp_mbar"] == dp]
            _draw_snapshots(ax, mine, (g["length_um"].to_numpy(float),
                                       g["density"].to_numpy(float)),
                            colour(dp, DP_COLOURS, dps.index(dp)))
    axes[-1].set_xlabel("cluster length L, n = 2 (µm)")
    fig.suptitle(title)
    if name == "pdf_CT2" and not shots and len(d):
        why = "recordings not given" if source is None else "recordings not readable"
        fig.text(0.99, 0.995, f"no photographs: {why}", ha="right", va="top",
                 fontsize=6, color="0.4")
    return fig
