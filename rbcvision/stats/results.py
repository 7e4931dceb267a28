"""Gather the public tables of many recordings, labelled by their manifest row.

The figures pool recordings by solution and pressure drop; every table read here
gains the manifest's ``key, solution, dp_mbar, position_mm, viscosity_mPas``
columns so a statistic can group on them.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pandas as pd

from .. import contracts
from ..errors import RbcVisionError
from ..files import find_table, read_table

META = ("key", "solution", "dp_mbar", "position_mm", "viscosity_mPas")
#: Positions (mm from the entrance) pooled for lengths, gaps and shapes, as in the paper.
POOLED_POSITIONS_MM = (1.0, 2.0, 10.0)
#: Positions of the occurrence figure.
OCCURRENCE_POSITIONS_MM = (0.0, 1.0, 2.0, 10.0)
#: Optional per-frame labels a passing cluster takes the most frequent value of.
MODE_COLUMNS = ("pair_class",)


def load_results(manifest: pd.DataFrame, results_dir, *,
                 tables=contracts.TABLES) -> dict[str, pd.DataFrame]:
    """Read and concatenate the result tables of every recording of a manifest.

    Parameters
    ----------
    manifest : DataFrame
        As returned by :func:`rbcvision.manifest.read_manifest` (needs ``key``).
    results_dir : str or Path
        Folder with one sub-folder per ``key`` (as written by ``rbcvision batch``).
    tables : sequence of str
        Which of ``cells, pairs, clusters, tracks`` to read.

    Returns
    -------
    dict
        Table name -> DataFrame in the contract schema plus the :data:`META` columns.

    Raises
    ------
    RbcVisionError
        Missing results folder, recording folder or table.
    """
    results_dir = Path(results_dir)
    if not results_dir.is_dir():
        raise RbcVisionError(f"no results folder {results_dir}; run 'rbcvision batch' on the "
                             "manifest first or give --results the folder it wrote")
    parts = {name: [] for name in tables}
    for row in manifest.itertuples(index=False):
        folder = results_dir / row.key
        if not folder.is_dir():
            raise RbcVisionError(f"no results for recording {row.key!r} (expected folder "
                                 f"{folder}); rerun 'rbcvision batch' or drop it from the "
                                 "manifest")
        for name in tables:
            df = read_table(find_table(folder, name), name)
            for col in META:
                df[col] = getattr(row, col, np.nan)
            parts[name].append(df)
    out = {}
    for name, dfs in parts.items():
        dfs = [d for d in dfs if len(d)]
        out[name] = (pd.concat(dfs, ignore_index=True) if dfs else
                     _with_meta(contracts.empty(name)))
    return out


def _with_meta(df):
    for col in META:
        df[col] = pd.Series(dtype="string" if col in ("key", "solution") else "float64")
    return df


def at_positions(df: pd.DataFrame, positions=POOLED_POSITIONS_MM) -> pd.DataFrame:
    """Rows recorded at one of ``positions`` (mm); rows without a position are kept.

    A manifest without ``position_mm`` cannot say where a recording was taken; its
    rows are kept (with a warning) rather than silently dropped.
    """
    pos = pd.to_numeric(df["position_mm"], errors="coerce")
    if pos.isna().any() and len(df):
        warnings.warn("some recordings have no position_mm; they are pooled with every "
                      "position", stacklevel=2)
    return df[pos.isna() | pos.isin(positions)]


def passing_clusters(clusters: pd.DataFrame, *, per_frame: bool = False) -> pd.DataFrame:
    """One row per passing cluster (or per cluster per frame with ``per_frame``).

    A cluster followed across frames (``cluster_track >= 0``) is counted once: its
    ``n`` is the most frequent over its frames (ties: the larger, which is what a
    cluster entering or leaving the view shows in full), its ``length_um`` and
    ``mean_offset_um`` the medians over the frames with that ``n``, and its ``kind``
    (and ``pair_class``, when present) the most frequent there. A long rouleau
    sliding into view, seen as 2, 7, 12, ... cells, so gets the length of its
    largest count, not the median of all of them.
    ``frame`` and ``cluster`` name the frame whose length is nearest that median
    (a representative snapshot for the montages).
    Rows with ``cluster_track == -1`` (not followed) count once per frame.

    Parameters
    ----------
    clusters : DataFrame
        Clusters table (contract columns) with the :data:`META` columns.
    per_frame : bool
        Count every cluster in every frame instead.

    Returns
    -------
    DataFrame
        META columns, channel, cluster_track, n, kind, length_um, mean_offset_um,
        frame, cluster, n_frames.
    """
    cols = [*META, "channel", "cluster_track", "n", "kind", "length_um", "mean_offset_um",
            "frame", "cluster", *(c for c in MODE_COLUMNS if c in clusters)]
    if per_frame or clusters.empty:
        out = clusters[cols].copy()
        out["n_frames"] = np.ones(len(out), dtype="int64")
        return out.reset_index(drop=True)
    followed = clusters["cluster_track"] >= 0
    single = clusters.loc[~followed, cols].copy()
    single["n_frames"] = 1
    tracked = clusters[followed]
    if tracked.empty:
        return single.reset_index(drop=True)
    by = ["key", "channel", "cluster_track"]
    n_frames = tracked.groupby(by, sort=False, dropna=False)["frame"].size()
    modal_n = group_mode(tracked, by, "n", largest=True)
    tracked = tracked[tracked["n"].to_numpy()
                      == modal_n.reindex(pd.MultiIndex.from_frame(tracked[by])).to_numpy()]
    g = tracked.groupby(by, sort=False, dropna=False)
    agg = g.agg(length_um=("length_um", "median"), mean_offset_um=("mean_offset_um", "median"))
    agg["n_frames"] = n_frames
    agg["n"] = modal_n
    for col in ("kind", *(c for c in MODE_COLUMNS if c in tracked)):
        agg[col] = group_mode(tracked, by, col)
    meta = g[[c for c in META if c != "key"]].first()
    # representative frame: length nearest the median
    med = tracked.join(agg["length_um"].rename("_med"), on=by)
    dist = (med["length_um"] - med["_med"]).abs().fillna(np.inf)
    rep = tracked.loc[dist.groupby([med[c] for c in by], sort=False).idxmin().to_numpy(),
                      [*by, "frame", "cluster"]].set_index(by)
    out = agg.join(meta).join(rep).reset_index()
    out = pd.concat([out[cols + ["n_frames"]], single], ignore_index=True)
    return out


def group_mode(df: pd.DataFrame, by: list, col: str, *, largest: bool = False) -> pd.Series:
    """Most frequent value of ``col`` per group of ``by`` (ties: the smallest value,
    or the largest with ``largest``).

    Vectorised (one groupby of counts) rather than a Python call per group.
    """
    counts = df.groupby([*by, col], sort=True, dropna=False).size().rename("_count")
    counts = counts.reset_index()
    if largest:
        counts = counts.iloc[::-1]
    counts = counts.sort_values("_count", ascending=False, kind="stable")
    return counts.drop_duplicates(by).set_index(by)[col]
