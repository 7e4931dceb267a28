"""Our numbers beside the paper's: Tables 1 (velocity), 3 (peaks), "median", Ca, vmax.

:func:`comparison_tables` returns one tidy table per paper table with ``ours``,
``paper`` and ``diff`` columns; :func:`write_report` writes them as a Markdown
report with links to the figures. ``pipelines/paper/run.py`` calls these.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from . import paper


def _key(sol, dp):
    return str(sol), int(round(float(dp))) if np.isfinite(float(dp)) else None


def _diff(ours, theirs):
    return 100 * (ours - theirs) / theirs if theirs else np.nan


def velocity_comparison(table1: pd.DataFrame) -> pd.DataFrame:
    """Table 1: mean RBC velocity, ours (mm/s) beside the paper's."""
    rows = []
    for r in table1.itertuples(index=False):
        sol, dp = _key(r.solution, r.dp_mbar)
        v, e = paper.PAPER_VMEAN_MM_S.get((dp, sol), (np.nan, np.nan))
        rows.append({"solution": r.solution, "dp_mbar": r.dp_mbar, "ours_mm_s": r.v_mean_mm_s,
                     "ours_err_mm_s": r.v_err_mm_s, "paper_mm_s": v, "paper_err_mm_s": e,
                     "diff_percent": _diff(r.v_mean_mm_s, v)})
    return pd.DataFrame(rows, columns=["solution", "dp_mbar", "ours_mm_s", "ours_err_mm_s",
                                       "paper_mm_s", "paper_err_mm_s", "diff_percent"])


def median_comparison(median: pd.DataFrame) -> pd.DataFrame:
    """Table "median": median cluster length with quartile offsets, ours beside the paper's."""
    rows = []
    for r in median.itertuples(index=False):
        sol, dp = _key(r.solution, r.dp_mbar)
        m, p, q = paper.MEDIAN.get((sol, dp, int(r.n)), (np.nan,) * 3)
        rows.append({"solution": r.solution, "dp_mbar": r.dp_mbar, "n": r.n, "count": r.count,
                     "ours_um": r.median_um, "ours_plus_um": r.plus_um,
                     "ours_minus_um": r.minus_um, "paper_um": m, "paper_plus_um": p,
                     "paper_minus_um": q, "diff_um": r.median_um - m})
    return pd.DataFrame(rows, columns=["solution", "dp_mbar", "n", "count", "ours_um",
                                       "ours_plus_um", "ours_minus_um", "paper_um",
                                       "paper_plus_um", "paper_minus_um", "diff_um"])


def peaks_comparison(table3: pd.DataFrame) -> pd.DataFrame:
    """Table 3: one row per (solution, dp, peak) with our L, w-, w+ beside the paper's."""
    rows = []
    for r in table3.to_dict("records"):
        theirs = paper.TABLE3.get(_key(r["solution"], r["dp_mbar"]), [])
        n_ours = int(r["n_peaks"]) if np.isfinite(r["n_peaks"]) else 0
        for i in range(1, max(n_ours, len(theirs)) + 1):
            ours = [r.get(f"L{i}_um", np.nan), r.get(f"w{i}_minus_um", np.nan),
                    r.get(f"w{i}_plus_um", np.nan)] if i <= n_ours else [np.nan] * 3
            ref = theirs[i - 1] if i <= len(theirs) else (np.nan,) * 3
            rows.append({"solution": r["solution"], "dp_mbar": r["dp_mbar"], "peak": i,
                         "n": r["n"], "ours_L_um": ours[0],
                         "ours_L_se_um": r.get(f"L{i}_um_se", np.nan) if i <= n_ours
                         else np.nan, "ours_w_minus_um": ours[1], "ours_w_plus_um": ours[2],
                         "paper_L_um": ref[0], "paper_w_minus_um": ref[1],
                         "paper_w_plus_um": ref[2], "diff_L_um": ours[0] - ref[0]})
    return pd.DataFrame(rows, columns=["solution", "dp_mbar", "peak", "n", "ours_L_um",
                                       "ours_L_se_um", "ours_w_minus_um", "ours_w_plus_um",
                                       "paper_L_um", "paper_w_minus_um", "paper_w_plus_um",
                                       "diff_L_um"])


def capillary_comparison(tableca: pd.DataFrame) -> pd.DataFrame:
    """Table Ca: ours (from our velocities) beside the paper's."""
    cols = ["solution", "dp_mbar", "ca", "ca_err", "paper_ca", "paper_ca_err", "diff_percent"]
    return tableca.reindex(columns=cols).rename(columns={"ca": "ours_ca",
                                                         "ca_err": "ours_ca_err"})


def hydro_share_comparison(hydro_share: pd.DataFrame) -> pd.DataFrame:
    """Share of hydrodynamic n = 2 clusters (%), ours beside the paper's text."""
    h = hydro_share[hydro_share["category"] == "hydrodynamic"]
    rows = [{"solution": r.solution, "dp_mbar": r.dp_mbar, "ours_percent": r.percent,
             "paper_percent": paper.HYDRO_SHARE_PERCENT.get(_key(r.solution, r.dp_mbar),
                                                            np.nan)}
            for r in h.itertuples(index=False)]
    out = pd.DataFrame(rows, columns=["solution", "dp_mbar", "ours_percent", "paper_percent"])
    out["diff_points"] = out["ours_percent"] - out["paper_percent"]
    return out


def text_comparison(stats: dict) -> pd.DataFrame:
    """Numbers quoted in the paper's text: off-centre distance, gaps, classes at peaks."""
    rows = []
    s = stats.get("dist_summary", pd.DataFrame())
    bs = s[(s["solution"] == "BS") & (s["dp_mbar"] == 1000)] if len(s) else s
    ref, err = paper.OFFSET_PEAK_1000MBAR_BS
    rows.append({"quantity": "most probable |offset|, BS 1000 mbar (um)",
                 "ours": bs["peak_abs_offset_um"].iloc[0] if len(bs) else np.nan,
                 "paper": ref, "paper_note": f"+- {err}"})
    g = stats.get("inter_gap", pd.DataFrame())
    for sol, (m, p, q) in paper.GAP_100MBAR_N2.items():
        row = g[(g["solution"] == sol) & (g["dp_mbar"] == 100) & (g["n"] == 2)] if len(g) \
            else g
        rows.append({"quantity": f"median gap I, n = 2, {sol} 100 mbar (um)",
                     "ours": row["median"].iloc[0] if len(row) else np.nan, "paper": m,
                     "paper_note": f"+{p} -{q}"})
    c = stats.get("class_at_peaks", pd.DataFrame())
    for (sol, dp, peak, cat), v in paper.CLASS_AT_PEAKS.items():
        row = c[(c["solution"] == sol) & (c["dp_mbar"] == dp) & (c["peak"] == peak)
                & (c["category"] == cat)] if len(c) else c
        rows.append({"quantity": f"% {cat} under peak {peak}, {sol} {dp} mbar",
                     "ours": row["percent"].iloc[0] if len(row) else np.nan, "paper": v,
                     "paper_note": ""})
    out = pd.DataFrame(rows, columns=["quantity", "ours", "paper", "paper_note"])
    out["diff"] = out["ours"] - out["paper"]
    return out


def comparison_tables(stats: dict) -> dict[str, pd.DataFrame]:
    """Every comparison table from :func:`~rbcvision.stats.statistics.paper_statistics`."""
    return {
        "table0": stats["vmax"],
        "table1": velocity_comparison(stats["table1"]),
        "tableca": capillary_comparison(stats["tableca"]),
        "tablemedian": median_comparison(stats["median"]),
        "table3": peaks_comparison(stats["table3"]),
        "hydro_share": hydro_share_comparison(stats["hydro_share"]),
        "text": text_comparison(stats),
    }


_TITLES = {
    "table0": "Maximum flow velocity, Eq. 1 (tab:table0)",
    "table1": "Mean RBC velocity (tab:table1)",
    "tableca": "Capillary number (tab:tableca)",
    "tablemedian": "Median cluster length, n = 2, 3, 4 (tab:tablemedian)",
    "table3": "Double bi-Gaussian peaks of hydrodynamic n = 2 clusters (tab:table3)",
    "hydro_share": "Hydrodynamic share of n = 2 clusters (text)",
    "text": "Other numbers quoted in the text",
}


def write_report(stats: dict, path, *, title: str = "rbcvision beside Claveria et al. 2016",
                 figures_dir=None, notes=()) -> Path:
    """Write a Markdown report of :func:`comparison_tables` (and figure links).

    Parameters
    ----------
    stats : dict
        From :func:`~rbcvision.stats.statistics.paper_statistics`.
    path : str or Path
        The Markdown file to write (atomically).
    figures_dir : str or Path, optional
        Folder with the figure PNGs, linked relative to the report.
    notes : sequence of str
        Lines added under "Notes" (run time, what was skipped...).
    """
    from ..files import markdown_table, write_markdown

    path = Path(path)
    parts = [f"# {title}\n"]
    for name, df in comparison_tables(stats).items():
        parts.append(f"## {_TITLES[name]}\n\n{markdown_table(df)}")
    if figures_dir is not None:
        figs = sorted(Path(figures_dir).glob("*.png"))
        if figs:
            parts.append("## Figures\n\n" + "\n".join(
                f"![{p.stem}]({_relative(p, path.parent)})" for p in figs) + "\n")
    if notes:
        parts.append("## Notes\n\n" + "\n".join(f"- {n}" for n in notes) + "\n")
    return write_markdown("\n".join(parts), path)


def _relative(p: Path, base: Path) -> str:
    import os

    return Path(os.path.relpath(p.resolve(), base.resolve())).as_posix()
