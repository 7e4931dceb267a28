"""The statistics behind each figure and table of the paper, from the output tables.

Every function takes tables in the public contract (rbcvision/contracts.py) with
the manifest columns of :mod:`rbcvision.stats.results` (``solution, dp_mbar,
position_mm, ...``) and returns a tidy DataFrame, one row per plotted value.
Groups are (solution, dp_mbar). Lengths, gaps and shapes pool positions 1, 2 and
10 mm (the caller selects with :func:`~rbcvision.stats.results.at_positions`);
occurrences keep every position.

Counting: a passing cluster is counted once (``cluster_track``), with its median
length (see :func:`~rbcvision.stats.results.passing_clusters`); ``per_frame=True``
counts every cluster in every frame instead.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from ..errors import RbcVisionError
from ..shapes import LETTERS
from .peaks import PeakFitParams, fit_peaks
from .results import META, group_mode, passing_clusters

GROUP = ["solution", "dp_mbar"]
PAIR_CLASSES = ("PP", "PR", "PS", "SS", "SP", "Other")


@dataclass(frozen=True)
class StatsParams:
    """Settings of the per-figure statistics."""

    per_frame: bool = False
    """Count every cluster in every frame instead of once per passing cluster."""
    length_bin_um: float = 1.0
    """Bin width of the shares per cluster length (Figs. macro_shape_clas,
    pure_hydro_clas_shape) and of the length densities (um)."""
    offset_bin_um: float = 0.25
    """Bin width of the span-wise position density (Fig. dist, um)."""
    n_types: tuple = (2, 3, 4)
    """Cluster types of the paper's Table "median"."""
    peaks: PeakFitParams = field(default_factory=PeakFitParams)
    """Settings of the double bi-Gaussian fits (Table tab:table3)."""


# --- helpers for the CLI ---------------------------------------------------------------

def select_rows(table: pd.DataFrame, where: str) -> pd.DataFrame:
    """Rows of ``table`` where the pandas expression ``where`` is true.

    Raises a one-line :class:`RbcVisionError` when the expression is bad or is not a
    true/false condition per row (``"n"`` alone would otherwise select by label).
    """
    try:
        mask = table.eval(where, engine="python")
    except Exception as exc:  # pandas raises many types for a bad expression
        msg = str(exc).splitlines()[0] if str(exc) else exc.__class__.__name__
        raise RbcVisionError(f"bad --where {where!r} ({msg}); columns are "
                             f"{list(table.columns)}") from None
    if not (isinstance(mask, pd.Series) and len(mask) == len(table)
            and pd.api.types.is_bool_dtype(mask)):
        raise RbcVisionError(f"--where {where!r} is not a true/false condition per row; "
                             "write e.g. \"n == 2 and kind == 'hydrodynamic'\"")
    return table[mask.fillna(False).to_numpy(dtype=bool)]


def numeric_column(table: pd.DataFrame, column: str) -> np.ndarray:
    """Column ``column`` as floats, or a one-line error naming the columns there are."""
    if column not in table.columns:
        raise RbcVisionError(f"no column {column!r}; the table has {list(table.columns)}")
    values = pd.to_numeric(table[column], errors="coerce")
    if values.isna().sum() > table[column].isna().sum():
        raise RbcVisionError(f"column {column!r} is not numeric")
    return values.to_numpy(dtype=float)


def _groups(df: pd.DataFrame, by=GROUP):
    return df.groupby(list(by), sort=True, dropna=False)


# --- span-wise position (Fig. dist) ----------------------------------------------------

def offsets(cells: pd.DataFrame, tracks: pd.DataFrame, *, per_frame: bool = False):
    """Cell-centre to axis distances, one per cell (track mean) or per detection."""
    if per_frame:
        df = cells[[*META, "offset_um"]]
    else:
        df = tracks[[*META, "mean_offset_um"]].rename(columns={"mean_offset_um": "offset_um"})
    return df[np.isfinite(df["offset_um"].to_numpy(dtype=float))]


def offset_density(off: pd.DataFrame, *, bin_um: float = 0.25,
                   half_range_um: float = 6.0) -> pd.DataFrame:
    """Probability density of the signed offset per group (Fig. dist).

    Returns solution, dp_mbar, offset_um (bin centre), density (1/um), count.
    """
    edges = np.arange(-half_range_um, half_range_um + bin_um / 2, bin_um)
    rows = []
    for (sol, dp), g in _groups(off):
        x = g["offset_um"].to_numpy(dtype=float)
        counts, _ = np.histogram(x, edges)
        dens = counts / (max(x.size, 1) * bin_um)
        rows.append(pd.DataFrame({"solution": sol, "dp_mbar": dp,
                                  "offset_um": (edges[:-1] + edges[1:]) / 2,
                                  "density": dens, "count": counts}))
    return _concat(rows, ["solution", "dp_mbar", "offset_um", "density", "count"])


def offset_summary(off: pd.DataFrame, *, resolution_um: float = 0.02) -> pd.DataFrame:
    """Per group: n, mean and sd of |offset|, and the most probable |offset| (um).

    The most probable distance is the maximum over d >= 0 of a Gaussian kernel
    density of the symmetrised sample {offset, -offset} (Scott's bandwidth): 0 for an
    axial distribution, the off-centre ridge (paper: 1.45 +- 0.35 um at 1000 mbar)
    otherwise. The density is a histogram of ``resolution_um`` bins smoothed by the
    kernel, O(n) for the millions of detections of a per-frame count.
    """
    from scipy.ndimage import gaussian_filter1d

    rows = []
    for (sol, dp), g in _groups(off):
        x = g["offset_um"].to_numpy(dtype=float)
        a = np.abs(x)
        peak = np.nan
        if x.size >= 5 and np.ptp(a) > 0:
            sym = np.concatenate([x, -x])
            bw = sym.std() * sym.size ** (-1 / 5)
            top = a.max() + 4 * bw
            edges = np.arange(-top, top + resolution_um, resolution_um)
            hist, _ = np.histogram(sym, edges)
            dens = gaussian_filter1d(hist.astype(float), bw / resolution_um, mode="constant")
            centres = (edges[:-1] + edges[1:]) / 2
            right = centres >= 0
            peak = float(max(0.0, centres[right][np.argmax(dens[right])]))
        rows.append({"solution": sol, "dp_mbar": dp, "n": x.size,
                     "mean_abs_offset_um": a.mean() if x.size else np.nan,
                     "sd_abs_offset_um": a.std(ddof=1) if x.size > 1 else np.nan,
                     "peak_abs_offset_um": peak})
    return pd.DataFrame(rows, columns=["solution", "dp_mbar", "n", "mean_abs_offset_um",
                                       "sd_abs_offset_um", "peak_abs_offset_um"])


# --- occurrence (Fig. cluster_occ) -----------------------------------------------------

def cluster_occurrence(passing: pd.DataFrame) -> pd.DataFrame:
    """Probability and cumulative probability of cluster type n per group and position.

    ``passing`` must include singles (n = 1). Returns solution, dp_mbar, position_mm,
    n, count, probability, cumulative (P(type <= n)).
    """
    by = [*GROUP, "position_mm"]
    counts = passing.groupby([*by, "n"], dropna=False).size().rename("count").reset_index()
    counts = counts.sort_values([*by, "n"], kind="stable")
    total = counts.groupby(by, dropna=False)["count"].transform("sum")
    counts["probability"] = counts["count"] / total
    counts["cumulative"] = counts.groupby(by, dropna=False)["probability"].cumsum()
    return counts.reset_index(drop=True)


# --- lengths and gaps by type (Fig. inter, Table "median") -----------------------------

def quartiles_by_type(df: pd.DataFrame, value: str) -> pd.DataFrame:
    """Median and quartiles of ``value`` per group and cluster type n (n >= 2).

    Returns solution, dp_mbar, n, count, median, q1, q3 (unit of ``value``).
    """
    df = df[(df["n"] >= 2) & np.isfinite(df[value].to_numpy(dtype=float))]
    g = df.groupby([*GROUP, "n"], dropna=False)[value]
    out = pd.DataFrame({"count": g.size(), "median": g.median(),
                        "q1": g.quantile(0.25), "q3": g.quantile(0.75)})
    return out.reset_index()


def linear_fits(q: pd.DataFrame) -> pd.DataFrame:
    """Straight line median = slope * n + intercept per group (the lines of Fig. inter)."""
    rows = []
    for (sol, dp), g in _groups(q):
        if len(g) >= 2:
            slope, intercept = np.polyfit(g["n"].to_numpy(float), g["median"].to_numpy(float), 1)
        else:
            slope = intercept = np.nan
        rows.append({"solution": sol, "dp_mbar": dp, "slope": slope, "intercept": intercept,
                     "n_points": len(g)})
    return pd.DataFrame(rows, columns=["solution", "dp_mbar", "slope", "intercept", "n_points"])


def median_table(lengths: pd.DataFrame, *, n_types=(2, 3, 4)) -> pd.DataFrame:
    """The paper's Table "median": median L with +(q3 - median) and -(median - q1).

    ``lengths`` is :func:`quartiles_by_type` of ``length_um``. Returns solution,
    dp_mbar, n, count, median_um, plus_um, minus_um.
    """
    t = lengths[lengths["n"].isin(n_types)].copy()
    t["median_um"] = t["median"]
    t["plus_um"] = t["q3"] - t["median"]
    t["minus_um"] = t["median"] - t["q1"]
    return t[["solution", "dp_mbar", "n", "count", "median_um", "plus_um", "minus_um"]] \
        .reset_index(drop=True)


def pair_gaps(pairs: pd.DataFrame, clusters: pd.DataFrame, *,
              per_frame: bool = False) -> pd.DataFrame:
    """Surface gaps I with their cluster's type, one per pair of a passing cluster.

    A pair is identified within its cluster by its rank in the pairs table (pairs are
    written in axial order); a followed cluster's pair gets its median gap over frames.
    Returns META, n, kind, gap_um.
    """
    on = ["key", "frame", "channel", "cluster"]
    p = pairs.copy()
    p["_rank"] = p.groupby(on, sort=False).cumcount()
    p = p.merge(clusters[[*on, "cluster_track", "n", "kind"]], on=on, how="inner")
    cols = [*META, "n", "kind", "gap_um"]
    if per_frame:
        return p[cols].reset_index(drop=True)
    followed = p["cluster_track"] >= 0
    by = ["key", "channel", "cluster_track", "_rank"]
    g = p[followed].groupby(by, sort=False)
    agg = g.agg(gap_um=("gap_um", "median"))
    for col in ("n", "kind"):
        agg[col] = group_mode(p[followed], by, col)
    meta = g[[c for c in META if c != "key"]].first()
    tracked = agg.join(meta).reset_index()[cols]
    return pd.concat([tracked, p.loc[~followed, cols]], ignore_index=True)


# --- hydrodynamic vs adhering, shape pairs (Figs. macro_shape_clas, ..._clas_shape) ----

def pair_shape_classes(cells: pd.DataFrame, clusters: pd.DataFrame) -> pd.DataFrame:
    """Add ``pair_class`` (PP, PR, PS, SS, SP, Other) to the n = 2 rows of ``clusters``.

    Front and back are the member cells (same key, frame, channel, cluster) with the
    larger and smaller ``s_px``; the class is the front's letter then the back's
    (P parachute, S slipper, R round). Other rows get "".
    """
    on = ["key", "frame", "channel", "cluster"]
    out = clusters.copy()
    out["pair_class"] = ""
    two = out["n"] == 2
    if not two.any():
        return out
    members = cells.merge(out.loc[two, on], on=on, how="inner")
    members = members.sort_values([*on, "s_px"], ascending=[True] * 4 + [False], kind="stable")
    g = members.groupby(on, sort=False)["shape"]
    front, back, size = g.nth(0), g.nth(1), g.size()
    keys = members.loc[front.index, on]
    classes = [_pair_class(f, b) for f, b in zip(front.to_numpy(), back.to_numpy(),
                                                 strict=True)]
    cls = pd.DataFrame({**{c: keys[c].to_numpy() for c in on}, "_cls": classes})
    cls = cls[size.to_numpy() == 2]
    merged = out.merge(cls, on=on, how="left")
    out["pair_class"] = merged["_cls"].fillna("Other").where(two.to_numpy(), "").to_numpy()
    return out


def _pair_class(front, back) -> str:
    cls = LETTERS.get(str(front), "?") + LETTERS.get(str(back), "?")
    return cls if cls in PAIR_CLASSES else "Other"


def shares_by_length(passing: pd.DataFrame, column: str, categories, *,
                     bin_um: float = 1.0) -> pd.DataFrame:
    """Percentage of each category of ``column`` per cluster-length bin and group.

    Returns solution, dp_mbar, length_um (bin centre), category, count, percent
    (of the bin's clusters), bin_count.
    """
    df = passing[np.isfinite(passing["length_um"].to_numpy(dtype=float))].copy()
    df["length_um"] = (np.floor(df["length_um"] / bin_um) + 0.5) * bin_um
    rows = []
    for (sol, dp, centre), g in _groups(df, [*GROUP, "length_um"]):
        counts = g[column].value_counts()
        for cat in categories:
            c = int(counts.get(cat, 0))
            rows.append({"solution": sol, "dp_mbar": dp, "length_um": centre, "category": cat,
                         "count": c, "percent": 100 * c / len(g), "bin_count": len(g)})
    return pd.DataFrame(rows, columns=["solution", "dp_mbar", "length_um", "category",
                                       "count", "percent", "bin_count"])


def shares(passing: pd.DataFrame, column: str, categories) -> pd.DataFrame:
    """Percentage of each category of ``column`` per group (all lengths)."""
    rows = []
    for (sol, dp), g in _groups(passing):
        counts = g[column].value_counts()
        for cat in categories:
            c = int(counts.get(cat, 0))
            rows.append({"solution": sol, "dp_mbar": dp, "category": cat, "count": c,
                         "percent": 100 * c / len(g)})
    return pd.DataFrame(rows, columns=["solution", "dp_mbar", "category", "count", "percent"])


# --- densities of the n = 2 length and the double-peak fits (Figs. pdf_CT2, pure_hydro) --

def length_density(passing: pd.DataFrame, *, bin_um: float = 1.0,
                   max_um: float | None = None) -> pd.DataFrame:
    """Histogram probability density of ``length_um`` per group.

    Returns solution, dp_mbar, length_um (bin centre), density (1/um), count.
    """
    x_all = passing["length_um"].to_numpy(dtype=float)
    x_all = x_all[np.isfinite(x_all)]
    top = max_um if max_um is not None else (x_all.max() if x_all.size else bin_um)
    edges = np.arange(0, top + bin_um, bin_um)
    rows = []
    for (sol, dp), g in _groups(passing):
        x = g["length_um"].to_numpy(dtype=float)
        x = x[np.isfinite(x)]
        counts, _ = np.histogram(x, edges)
        rows.append(pd.DataFrame({"solution": sol, "dp_mbar": dp,
                                  "length_um": (edges[:-1] + edges[1:]) / 2,
                                  "density": counts / (max(x.size, 1) * bin_um),
                                  "count": counts}))
    return _concat(rows, ["solution", "dp_mbar", "length_um", "density", "count"])


def peak_table(passing: pd.DataFrame, *, n_peaks="auto",
               params: PeakFitParams | None = None) -> pd.DataFrame:
    """Table ``tab:table3``: one or two bi-Gaussian peaks of ``length_um`` per group.

    Groups whose samples cannot be fitted (too few, all equal) get a row with
    ``n_peaks = 0`` and ``note`` saying why, instead of failing the whole table.
    Returns solution, dp_mbar, n, n_peaks, bic, L1_um, w1_minus_um, w1_plus_um, weight1
    (and their ``_se``), the same for peak 2 (NaN with one peak), note.
    """
    params = params if params is not None else PeakFitParams()
    rows = []
    for (sol, dp), g in _groups(passing):
        x = g["length_um"].to_numpy(dtype=float)
        x = x[np.isfinite(x)]
        row = {"solution": sol, "dp_mbar": dp, "n": x.size, "n_peaks": 0, "bic": np.nan,
               "note": ""}
        try:
            fit = fit_peaks(x, n_peaks, params=params)
        except RbcVisionError as exc:
            row["note"] = str(exc)
        else:
            row.update(n_peaks=len(fit.peaks), bic=fit.bic)
            for i, p in enumerate(fit.peaks, start=1):
                for k in ("center", "w_minus", "w_plus", "weight"):
                    name = {"center": f"L{i}_um", "w_minus": f"w{i}_minus_um",
                            "w_plus": f"w{i}_plus_um", "weight": f"weight{i}"}[k]
                    row[name] = p[k]
                    row[name + "_se"] = p[k + "_se"]
        rows.append(row)
    cols = ["solution", "dp_mbar", "n", "n_peaks", "bic"]
    for i in (1, 2):
        for name in (f"L{i}_um", f"w{i}_minus_um", f"w{i}_plus_um", f"weight{i}"):
            cols += [name, name + "_se"]
    return pd.DataFrame(rows).reindex(columns=cols + ["note"])


def class_share_at_peaks(hyd: pd.DataFrame, table3: pd.DataFrame) -> pd.DataFrame:
    """Shape-pair classes of the clusters under each fitted peak (the paper's "52 % PP
    at peak 1").

    A cluster is under peak i when its length lies in [L_i - w_i-, L_i + w_i+].
    Returns solution, dp_mbar, peak, category, count, percent, peak_count.
    """
    rows = []
    for r in table3.to_dict("records"):
        g = hyd[(hyd["solution"] == r["solution"]) & (hyd["dp_mbar"] == r["dp_mbar"])]
        for i in range(1, int(r["n_peaks"]) + 1 if np.isfinite(r["n_peaks"]) else 1):
            lo = r[f"L{i}_um"] - r[f"w{i}_minus_um"]
            hi = r[f"L{i}_um"] + r[f"w{i}_plus_um"]
            under = g[g["length_um"].between(lo, hi)]
            counts = under["pair_class"].value_counts()
            for cat in PAIR_CLASSES:
                c = int(counts.get(cat, 0))
                rows.append({"solution": r["solution"], "dp_mbar": r["dp_mbar"], "peak": i,
                             "category": cat, "count": c,
                             "percent": 100 * c / len(under) if len(under) else np.nan,
                             "peak_count": len(under)})
    return pd.DataFrame(rows, columns=["solution", "dp_mbar", "peak", "category", "count",
                                       "percent", "peak_count"])


# --- velocities (Table tab:table1) -----------------------------------------------------

def mean_velocity(tracks: pd.DataFrame) -> pd.DataFrame:
    """Mean RBC velocity per group in mm/s (Table ``tab:table1``).

    The mean is over tracks; the uncertainty is the standard deviation of the
    per-recording means when a group has several recordings, else the standard
    error of the mean over tracks. Returns solution, dp_mbar, v_mean_mm_s,
    v_err_mm_s, n_tracks, n_recordings, viscosity_mPas.
    """
    t = tracks[np.isfinite(tracks["velocity_um_s"].to_numpy(dtype=float))]
    rows = []
    for (sol, dp), g in _groups(t):
        v = g["velocity_um_s"].to_numpy(dtype=float) / 1e3
        per_rec = g.groupby("key")["velocity_um_s"].mean() / 1e3
        if len(per_rec) > 1:
            err = float(per_rec.std(ddof=1))
        else:
            err = float(v.std(ddof=1) / np.sqrt(v.size)) if v.size > 1 else np.nan
        visc = pd.to_numeric(g["viscosity_mPas"], errors="coerce")
        rows.append({"solution": sol, "dp_mbar": dp, "v_mean_mm_s": float(v.mean()),
                     "v_err_mm_s": err, "n_tracks": v.size, "n_recordings": len(per_rec),
                     "viscosity_mPas": float(visc.median()) if visc.notna().any() else np.nan})
    return pd.DataFrame(rows, columns=["solution", "dp_mbar", "v_mean_mm_s", "v_err_mm_s",
                                       "n_tracks", "n_recordings", "viscosity_mPas"])


# --- everything at once ------------------------------------------------------------------

def paper_statistics(results: dict, *, params: StatsParams | None = None) -> dict:
    """Every statistic of the paper's figures and tables from pooled result tables.

    Parameters
    ----------
    results : dict
        ``cells, pairs, clusters, tracks`` as returned by
        :func:`~rbcvision.stats.results.load_results`.
    params : StatsParams

    Returns
    -------
    dict of str -> DataFrame
        dist, dist_summary (Fig. dist); cluster_occ; inter_length, inter_length_fit,
        inter_gap, inter_gap_fit (Fig. inter); median (Table "median");
        macro_shape_clas, hydro_share; pure_hydro_clas_shape, shape_class_share;
        pdf_CT2 (all n = 2), pure_hydro (hydrodynamic n = 2); table3 (peaks),
        class_at_peaks (shape-pair classes under each peak);
        table1 (mean velocity), tableca (capillary number), vmax (Eq. 1);
        passing (the pooled passing clusters, with pair_class).
    """
    from .physics import capillary_table, vmax_table
    from .results import OCCURRENCE_POSITIONS_MM, at_positions

    params = params if params is not None else StatsParams()
    pf = params.per_frame
    clusters = pair_shape_classes(results["cells"], results["clusters"])
    occ_clusters = at_positions(clusters, OCCURRENCE_POSITIONS_MM)
    pooled_clusters = at_positions(clusters)
    passing_all = passing_clusters(occ_clusters, per_frame=pf)
    passing = passing_clusters(pooled_clusters, per_frame=pf)
    two = passing[passing["n"] == 2]
    hyd = two[two["kind"] == "hydrodynamic"]
    cells, tracks = at_positions(results["cells"]), at_positions(results["tracks"])
    off = offsets(cells, tracks, per_frame=pf)
    lengths = quartiles_by_type(passing, "length_um")
    gaps = quartiles_by_type(pair_gaps(at_positions(results["pairs"]), pooled_clusters,
                                       per_frame=pf), "gap_um")
    finite = two["length_um"].to_numpy(dtype=float)
    finite = finite[np.isfinite(finite)]
    if len(two) and not finite.size:
        warnings.warn("no n = 2 cluster has a length in um (uncalibrated recordings?); "
                      "give um_per_px in the manifest", stacklevel=2)
    top = float(finite.max()) if finite.size else params.length_bin_um
    out = {
        "dist": offset_density(off, bin_um=params.offset_bin_um),
        "dist_summary": offset_summary(off),
        "cluster_occ": cluster_occurrence(passing_all),
        "inter_length": lengths, "inter_length_fit": linear_fits(lengths),
        "inter_gap": gaps, "inter_gap_fit": linear_fits(gaps),
        "median": median_table(lengths, n_types=params.n_types),
        "macro_shape_clas": shares_by_length(two, "kind", ("hydrodynamic", "adhering"),
                                             bin_um=params.length_bin_um),
        "hydro_share": shares(two, "kind", ("hydrodynamic", "adhering")),
        "pure_hydro_clas_shape": shares_by_length(hyd, "pair_class", PAIR_CLASSES,
                                                  bin_um=params.length_bin_um),
        "shape_class_share": shares(hyd, "pair_class", PAIR_CLASSES),
        "pdf_CT2": length_density(two, bin_um=params.length_bin_um, max_um=top),
        "pure_hydro": length_density(hyd, bin_um=params.length_bin_um, max_um=top),
        "table3": peak_table(hyd, params=params.peaks),
        "table1": mean_velocity(tracks),
        "vmax": vmax_table(),
        "passing": passing,
    }
    out["class_at_peaks"] = class_share_at_peaks(hyd, out["table3"])
    vel = out["table1"].dropna(subset=["v_mean_mm_s"])
    vel = vel[vel["solution"].astype(str) != ""]
    if vel["viscosity_mPas"].isna().all():
        vel = vel.drop(columns="viscosity_mPas")
    else:
        vel = vel.copy()
        from .physics import VISCOSITY_MPAS
        vel["viscosity_mPas"] = vel["viscosity_mPas"].fillna(vel["solution"].map(VISCOSITY_MPAS))
    out["tableca"] = capillary_table(vel) if len(vel) else capillary_table(
        pd.DataFrame(columns=["dp_mbar", "solution", "v_mean_mm_s"]))
    return out


def _concat(parts, columns):
    return pd.concat(parts, ignore_index=True) if parts else pd.DataFrame(columns=columns)


__all__ = ["GROUP", "PAIR_CLASSES", "StatsParams", "class_share_at_peaks",
           "cluster_occurrence", "length_density", "linear_fits", "mean_velocity",
           "median_table", "numeric_column", "offset_density", "offset_summary", "offsets",
           "pair_gaps", "pair_shape_classes", "paper_statistics", "passing_clusters",
           "peak_table", "quartiles_by_type", "select_rows", "shares", "shares_by_length"]
