"""Figures of simulated outlines (matplotlib, Agg; no global style changes)."""

from __future__ import annotations

import numpy as np


def _final_outlines(outlines):
    t = outlines["t_s"].max()
    last = outlines[outlines["t_s"] == t]
    return [g[["x_um", "y_um"]].to_numpy() for _, g in last.groupby("vesicle")]


def draw_case(ax, outlines, width_um: float, *, title: str = "", span_um: float | None = None):
    """Draw the last outlines of one run, centred on their mean x, between the walls."""
    shapes = _final_outlines(outlines)
    if not shapes:
        return
    xc = np.mean([s[:, 0].mean() for s in shapes])
    for s in shapes:
        # fold into one box around the cluster centre (x is unwrapped in the output)
        ax.fill(s[:, 0] - xc, s[:, 1], alpha=0.35, color="tab:red")
        ax.plot(np.append(s[:, 0], s[0, 0]) - xc, np.append(s[:, 1], s[0, 1]),
                color="tab:red", lw=1)
    span = span_um or max(20.0, 1.2 * max(np.ptp(np.concatenate([s[:, 0] for s in shapes])), 1))
    for y in (-width_um / 2, width_um / 2):
        ax.axhline(y, color="k", lw=1.5)
    ax.set_xlim(-span / 2, span / 2)
    ax.set_ylim(-width_um / 2 - 0.5, width_um / 2 + 0.5)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    if title:
        ax.set_title(title, fontsize=8)


def plot_final_shapes(result, path) -> None:
    """PNG of the final shapes of one run."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6, 2.2))
    ax = fig.add_subplot(1, 1, 1)
    s = result.summary
    gaps = ", ".join(f"{g:.2f}" for g in s.get("gaps_um", []))
    draw_case(ax, result.outlines, result.config.channel.width_um,
              title=f"t = {s['t_end_s']:.3f} s, gaps {gaps or '-'} um, steady: {s['steady']}")
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def plot_paper_grid(cases, path, *, solutions, velocities, width_um: float) -> None:
    """The paper's 'stationary shapes' figure: solutions in rows, velocities in columns.

    ``cases`` maps ``(solution, vmax_mm_s)`` to a :class:`~rbcvision.sim.run.SimResult`.
    """
    from matplotlib.figure import Figure

    fig = Figure(figsize=(2.0 * len(velocities), 1.3 * len(solutions) + 0.4))
    for r, sol in enumerate(solutions):
        for c, v in enumerate(velocities):
            ax = fig.add_subplot(len(solutions), len(velocities), r * len(velocities) + c + 1)
            res = cases.get((sol, v))
            if res is None:
                ax.set_axis_off()
                continue
            gaps = res.summary.get("gaps_um") or [float("nan")]
            draw_case(ax, res.outlines, width_um, span_um=30.0,
                      title=f"{sol} {v:g} mm/s\ngap {gaps[0]:.2f} um")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
