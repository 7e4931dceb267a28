"""A quick look at one processed recording: its distributions on one page.

Six panels from the output tables of ``rbcvision process`` (any recording, no
manifest): the cells' velocity distribution (one value per track), the density of
the span-wise offset (the paper's Fig. 2 quantity), the occurrence of cluster sizes
n (the paper's Fig. 3 quantity), the surface gaps of neighbouring cells (adhering and
hydrodynamic, the paper's I), the cells per frame over the recording (a check that
nothing was lost part-way) and the share of each shape among the tracks. Physical
units where the recording is calibrated, pixels and frames otherwise.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import RbcVisionError
from ..files import atomic_path, find_table, read_table
from .style import COLUMN_IN, new_figure, styled

#: Colours of the gap histogram (the cluster kinds of the overlay, matplotlib's cycle).
_GAP_COLOURS = {"adhering": "#d62728", "hydrodynamic": "#1f77b4"}


def _unit(table: pd.DataFrame, name: str, um: str, px: str):
    """(values, axis label): the calibrated column where it has values, else the pixels'."""
    for column, unit in ((um, "µm" if "um_s" not in um else "µm/s"),
                         (px, "px" if "frame" not in px else "px/frame")):
        if column in table and table[column].notna().any():
            return table[column].to_numpy(float), f"{name} ({unit})"
    return np.zeros(0), name


def no_data(ax, text: str):
    ax.set_axis_off()
    ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes, color="0.5")


def _finite(values: np.ndarray) -> np.ndarray:
    return values[np.isfinite(values)]


def _velocity(ax, tracks: pd.DataFrame):
    # Tracks seen in one frame have no velocity of their own.
    long = tracks[tracks["n_frames"] >= 2] if "n_frames" in tracks else tracks
    v, label = _unit(long, "track velocity", "velocity_um_s", "velocity_px_frame")
    v = _finite(v)
    if not len(v):
        return no_data(ax, "no track velocity")
    ax.hist(v, bins=_bins(v), color="0.35")
    ax.axvline(np.median(v), color="#d62728", lw=0.8)
    ax.set_xlabel(label)
    ax.set_ylabel("tracks")
    ax.set_title(f"median {np.median(v):.4g}, {len(v)} tracks")


def _offset(ax, cells: pd.DataFrame):
    inside = cells[cells["channel"] >= 0] if "channel" in cells else cells
    off, label = _unit(inside, "span-wise offset", "offset_um", "offset_px")
    off = _finite(off)
    if not len(off):
        return no_data(ax, "no cell in a channel")
    ax.hist(off, bins=_bins(off), density=True, histtype="step", color="0.2")
    ax.axvline(0.0, color="0.6", lw=0.6, ls=":")
    ax.set_xlabel(label)
    ax.set_ylabel("probability density")
    ax.set_title("cell centre to channel axis")


def _cluster_sizes(ax, clusters: pd.DataFrame):
    if not len(clusters):
        return no_data(ax, "no clusters")
    # One observation per cluster followed over frames (its most frequent size),
    # so a cluster seen in 20 frames does not count 20 times.
    followed = clusters[clusters["cluster_track"] >= 0]
    per = followed.groupby("cluster_track")["n"].agg(lambda n: n.mode().iloc[0])
    n = np.concatenate([per.to_numpy(), clusters.loc[clusters["cluster_track"] < 0, "n"]])
    sizes, counts = np.unique(n.astype(int), return_counts=True)
    ax.bar(sizes, counts / counts.sum(), color="0.35", width=0.7)
    ax.set_xticks(sizes)
    ax.set_xlabel("cluster type n (cells)")
    ax.set_ylabel("occurrence")
    ax.set_title(f"{len(n)} clusters")


def _gaps(ax, pairs: pd.DataFrame):
    gap, label = _unit(pairs, "surface gap I", "gap_um", "gap_px")
    ok = np.isfinite(gap)
    if not ok.any():
        return no_data(ax, "no neighbouring cells")
    adhering = pairs["adhering"].to_numpy(bool)[ok] if "adhering" in pairs else np.zeros(ok.sum(),
                                                                                          bool)
    gap = gap[ok]
    bins = np.histogram_bin_edges(gap, bins=_bins(gap))   # one set of bins for both kinds
    for kind, mask in (("hydrodynamic", ~adhering), ("adhering", adhering)):
        if mask.any():
            ax.hist(gap[mask], bins=bins, color=_GAP_COLOURS[kind], alpha=0.75,
                    label=f"{kind} ({mask.sum()})")
    ax.set_xlabel(label)
    ax.set_ylabel("pairs (frames)")
    ax.legend(frameon=False)


def _per_frame(ax, cells: pd.DataFrame, n_frames: int | None):
    frames = cells["frame"].to_numpy(np.int64)
    last = int(frames.max()) + 1 if len(frames) else 0
    n = max(last, n_frames or 0)
    if n == 0:
        return no_data(ax, "no frames")
    counts = np.bincount(frames, minlength=n)
    ax.plot(np.arange(n), counts, color="0.2", lw=0.7, drawstyle="steps-mid")
    ax.set_ylim(bottom=0)
    ax.set_xlabel("frame")
    ax.set_ylabel("cells")
    ax.set_title(f"{len(frames)} cells in {n} frames")


def _shapes(ax, tracks: pd.DataFrame):
    from ..contracts import SHAPES

    long = tracks[tracks["n_frames"] >= 2] if "n_frames" in tracks else tracks
    counts = long["shape"].astype(str).value_counts() if len(long) else pd.Series(dtype=int)
    counts = counts.reindex([s for s in SHAPES if s in counts.index]
                            + [s for s in counts.index if s not in SHAPES])
    if not len(counts):
        return no_data(ax, "no tracks")
    ax.barh(np.arange(len(counts)), counts.to_numpy() / counts.sum(), color="0.35")
    ax.set_yticks(np.arange(len(counts)), [s or "(none)" for s in counts.index])
    ax.invert_yaxis()
    ax.set_xlabel("share of tracks")
    ax.set_title("shapes (per track)")


def _bins(values: np.ndarray) -> int:
    """Freedman-Diaconis bins, 10 to 60 (few values or a long tail stay readable)."""
    return int(np.clip(len(np.histogram_bin_edges(values, bins="fd")) - 1, 10, 60))


@styled
def quicklook_figure(cells: pd.DataFrame, pairs: pd.DataFrame, clusters: pd.DataFrame,
                     tracks: pd.DataFrame, *, n_frames: int | None = None, title: str = ""):
    """The quick-look figure of one recording's output tables.

    Parameters
    ----------
    cells, pairs, clusters, tracks : DataFrame
        The output tables of ``rbcvision process`` (:mod:`rbcvision.contracts`).
    n_frames : int, optional
        Frames read (``summary["frames_read"]``), so that empty frames at the end
        show as zeros in the cells-per-frame panel.
    title : str
        Text above the panels (e.g. the recording's name).

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig = new_figure(width_in=2 * COLUMN_IN, height_in=4.6)
    axes = fig.subplots(2, 3)
    _velocity(axes[0, 0], tracks)
    _offset(axes[0, 1], cells)
    _cluster_sizes(axes[0, 2], clusters)
    _gaps(axes[1, 0], pairs)
    _per_frame(axes[1, 1], cells, n_frames)
    _shapes(axes[1, 2], tracks)
    if title:
        fig.suptitle(title)
    return fig


def write_quicklook(source, path=None, *, dpi: int = 150) -> Path:
    """Write the quick-look PNG of a processed recording.

    Parameters
    ----------
    source : ProcessResult or path
        A result of :func:`rbcvision.process_video`, or a folder written by
        ``rbcvision process`` (tables in Parquet or CSV, and ``summary.json``).
    path : str or Path, optional
        The PNG to write; default ``quicklook.png`` in the folder ``source``.
    dpi : int
        Resolution of the PNG.

    Returns
    -------
    Path
        The file written (atomically).
    """
    if isinstance(source, (str, Path)):
        folder = Path(source)
        if not folder.is_dir():
            raise RbcVisionError(f"no result folder {folder}: give the --out folder of "
                                 "`rbcvision process`")
        tables = {name: read_table(find_table(folder, name), name)
                  for name in ("cells", "pairs", "clusters", "tracks")}
        summary = _summary(folder / "summary.json")
        path = Path(path) if path is not None else folder / "quicklook.png"
    else:
        if path is None:
            raise RbcVisionError("write_quicklook of a result needs the path of the PNG")
        tables = {name: getattr(source, name) for name in ("cells", "pairs", "clusters",
                                                           "tracks")}
        summary, path = source.summary, Path(path)
    fig = quicklook_figure(**tables, n_frames=summary.get("frames_read"),
                           title=Path(str(summary.get("input", ""))).name)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=dpi)
    return path


def _summary(path: Path) -> dict:
    import json

    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
