"""Cluster statistics: occurrence along the channel (Fig. cluster_occ), length and gap
by type (Fig. inter), hydrodynamic vs adhering share and shape-pair classes per
length (Figs. macro_shape_clas, pure_hydro_clas_shape)."""

from __future__ import annotations

import numpy as np
from matplotlib.ticker import MaxNLocator

from ..stats.statistics import PAIR_CLASSES
from .style import (
    CLASS_COLOURS,
    SOLUTION_COLOURS,
    colour,
    dp_label,
    new_figure,
    no_data,
    sol_label,
    styled,
)


def _solutions(df):
    order = ["BS", "BS+Dex70", "BS+Dex150"]
    present = list(dict.fromkeys(df["solution"].astype(str)))
    return [s for s in order if s in present] + [s for s in present if s not in order]


@styled
def cluster_occ_figure(stats):
    """Fig. cluster_occ: cumulative probability of type n, a panel per (dp, solution),
    a line per channel position."""
    occ = stats["cluster_occ"]
    sols = _solutions(occ) or ["BS"]
    dps = sorted(occ["dp_mbar"].dropna().unique()) or [np.nan]
    fig = new_figure(width_in=2.2 * len(sols) + 0.4, height_in=1.7 * len(dps) + 0.5)
    axes = fig.subplots(len(dps), len(sols), sharex=True, sharey=True, squeeze=False)
    for r, dp in enumerate(dps):
        for c, sol in enumerate(sols):
            ax = axes[r, c]
            g = occ[(occ["solution"] == sol) & (occ["dp_mbar"] == dp)]
            if g.empty:
                no_data(ax)
            for i, (pos, gp) in enumerate(g.groupby("position_mm", dropna=False)):
                ax.plot(gp["n"], gp["cumulative"], marker="o", ms=3, color=f"C{i}",
                        label=f"{pos:g} mm" if np.isfinite(pos) else "?")
            ax.set_title(f"{sol_label(sol)}, {dp_label(dp)}", loc="left")
            ax.set_ylim(0, 1.02)
            if not g.empty and r == 0 and c == len(sols) - 1:
                ax.legend(frameon=False, title="position")
            if r == len(dps) - 1:
                ax.set_xlabel("cluster type n")
                ax.xaxis.set_major_locator(MaxNLocator(integer=True))
            if c == 0:
                ax.set_ylabel("cumulative probability")
    return fig


@styled
def inter_figure(stats, *, dp_mbar=100.0):
    """Fig. inter: (a) median cluster length and (b) median gap I per type n, with the
    1st/3rd quartiles as error bars and linear fits, at one pressure drop."""
    fig = new_figure(height_in=4.4)
    axes = fig.subplots(2, 1, sharex=True)
    for ax, name, ylabel in ((axes[0], "inter_length", "median cluster length L̃ (µm)"),
                             (axes[1], "inter_gap", "median gap I (µm)")):
        q = stats[name]
        q = q[q["dp_mbar"] == dp_mbar]
        fits = stats[name + "_fit"]
        if q.empty:
            no_data(ax, f"no clusters at {dp_label(dp_mbar)}")
        for i, sol in enumerate(_solutions(q)):
            g = q[q["solution"] == sol].sort_values("n")
            col = colour(sol, SOLUTION_COLOURS, i)
            yerr = np.vstack([g["median"] - g["q1"], g["q3"] - g["median"]])
            ax.errorbar(g["n"], g["median"], yerr=yerr, fmt="o", ms=3, capsize=2, color=col,
                        label=sol_label(sol))
            f = fits[(fits["solution"] == sol) & (fits["dp_mbar"] == dp_mbar)]
            if len(f) and np.isfinite(f["slope"].iloc[0]):
                n = np.array([g["n"].min(), g["n"].max()], float)
                ax.plot(n, f["slope"].iloc[0] * n + f["intercept"].iloc[0], "-", color=col,
                        lw=0.8)
        ax.set_ylabel(ylabel)
        if not q.empty:
            ax.legend(frameon=False)
    axes[0].set_title(f"(a) {dp_label(dp_mbar)}", loc="left")
    axes[1].set_title("(b)", loc="left")
    axes[1].set_xlabel("cluster type n")
    axes[1].xaxis.set_major_locator(MaxNLocator(integer=True))
    return fig


def _stacked_shares(ax, shares, categories, colours):
    if shares.empty:
        no_data(ax)
        return
    width = float(np.diff(np.unique(shares["length_um"])).min()) if \
        shares["length_um"].nunique() > 1 else 1.0
    bottom = None
    for cat in categories:
        g = shares[shares["category"] == cat].sort_values("length_um")
        y = g["percent"].to_numpy()
        ax.bar(g["length_um"], y, width=0.9 * width, bottom=bottom, color=colours[cat],
               label=cat)
        bottom = y if bottom is None else bottom + y
    ax.set_ylim(0, 100)


@styled
def macro_shape_clas_figure(stats, *, solutions=("BS+Dex70", "BS+Dex150"),
                            dps=(100.0, 1000.0)):
    """Fig. macro_shape_clas: % hydrodynamic vs adhering n = 2 clusters per length."""
    s = stats["macro_shape_clas"]
    fig = new_figure(width_in=2 * 3.4, height_in=1.6 * len(dps) + 0.5)
    axes = fig.subplots(len(dps), len(solutions), sharex=True, sharey=True, squeeze=False)
    colours = {"hydrodynamic": "#1f77b4", "adhering": "#d62728"}
    for r, dp in enumerate(dps):
        for c, sol in enumerate(solutions):
            ax = axes[r, c]
            _stacked_shares(ax, s[(s["solution"] == sol) & (s["dp_mbar"] == dp)],
                            ("hydrodynamic", "adhering"), colours)
            ax.set_title(f"{sol_label(sol)}, {dp_label(dp)}", loc="left")
            if c == 0:
                ax.set_ylabel("percentage (%)")
            if r == len(dps) - 1:
                ax.set_xlabel("cluster length L, n = 2 (µm)")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    if handles:
        fig.legend(handles, labels, loc="outside upper center", ncols=2, frameon=False)
    return fig


@styled
def pure_hydro_clas_shape_figure(stats, *, solution="BS"):
    """Fig. pure_hydro_clas_shape: % of each shape-pair class of hydrodynamic n = 2
    clusters per length, a panel per pressure drop (BS)."""
    s = stats["pure_hydro_clas_shape"]
    s = s[s["solution"] == solution]
    dps = sorted(s["dp_mbar"].dropna().unique()) or [np.nan]
    fig = new_figure(height_in=1.4 * len(dps) + 0.6)
    axes = fig.subplots(len(dps), 1, sharex=True, squeeze=False)[:, 0]
    for ax, dp in zip(axes, dps, strict=True):
        _stacked_shares(ax, s[s["dp_mbar"] == dp], PAIR_CLASSES, CLASS_COLOURS)
        ax.set_title(f"{sol_label(solution)}, {dp_label(dp)}", loc="left")
        ax.set_ylabel("percentage (%)")
    axes[-1].set_xlabel("cluster length L, hydrodynamic n = 2 (µm)")
    handles, labels = axes[0].get_legend_handles_labels()
    if handles:
        fig.legend(handles, labels, loc="outside upper center", ncols=3, frameon=False)
    return fig
