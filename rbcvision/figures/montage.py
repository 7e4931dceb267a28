"""Photographs of typical clusters cut from the recordings (Figs. geo_clust, shape,
shape_clas).

A typical cluster of a selection (solution, pressure drop, type n, class) is the
passing cluster whose length is nearest the selection's median length, shown in
its representative frame (the frame where its length equals its median). The
crop is the box around its member cells' centroids plus half a cell length,
turned so that the flow runs left to right.
"""

from __future__ import annotations

import logging
import warnings

import numpy as np
import pandas as pd

from ..errors import RbcVisionError
from ..stats.statistics import PAIR_CLASSES
from .style import dp_label, new_figure, no_data, sol_label, styled

log = logging.getLogger(__name__)


def typical_cluster(passing: pd.DataFrame) -> pd.Series | None:
    """Row of ``passing`` whose length_um is nearest the median (None if empty)."""
    finite = passing[np.isfinite(passing["length_um"].to_numpy(dtype=float))]
    if finite.empty:
        return None if passing.empty else passing.iloc[0]
    med = finite["length_um"].median()
    return finite.loc[(finite["length_um"] - med).abs().idxmin()]


class FrameSource:
    """Reads single frames of the manifest's recordings, opening each file once."""

    def __init__(self, manifest: pd.DataFrame):
        self._paths = dict(zip(manifest["key"], manifest["path"], strict=True))
        self._open = {}
        self.notes: list[str] = []

    def frame(self, key, index) -> np.ndarray | None:
        rec = self._recording(key)
        if rec is None:
            return None
        try:
            return np.asarray(rec.read([int(index)])[0], dtype=np.float32)
        except (RbcVisionError, IndexError, ValueError) as exc:
            self._note(f"{key}: cannot read frame {index} ({exc})")
            return None

    def _recording(self, key):
        if key in self._open:
            return self._open[key]
        from ..reading import open_recording

        rec = None
        path = self._paths.get(key)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # colour input etc.: fine for a photograph
                rec = open_recording(path)
        except (RbcVisionError, OSError) as exc:
            self._note(f"{key}: recording not readable for the montage ({exc})")
        self._open[key] = rec
        return rec

    def _note(self, text):
        if text not in self.notes:
            self.notes.append(text)
            log.warning(text)

    def close(self):
        for rec in self._open.values():
            if rec is not None:
                rec.close()
        self._open.clear()


def cut_typical(cells: pd.DataFrame, passing: pd.DataFrame, source: FrameSource, *,
                tries: int = 10, target_um: float | None = None) -> np.ndarray | None:
    """Crop of the typical cluster of ``passing``, preferring one inside the frame.

    See :func:`cut_nearest`; the target length is the median of ``passing`` unless
    ``target_um`` is given.
    """
    found = cut_nearest(cells, passing, source, tries=tries, target_um=target_um)
    return None if found is None else found[1]


def cut_nearest(cells: pd.DataFrame, passing: pd.DataFrame, source: FrameSource, *,
                tries: int = 10, target_um: float | None = None):
    """The cluster of ``passing`` nearest a target length, and its crop.

    Candidates are taken in order of ``|length_um - target_um|`` (default target: the
    median length); the first whose crop is not clipped by the frame border is used,
    else the nearest one that can be cut, clipped.

    Returns
    -------
    (pd.Series, ndarray) or None
        The chosen ``passing`` row and its crop (see :func:`cut_cluster`); None when
        no candidate can be cut (no rows, no cells, unreadable recording).
    """
    finite = passing[np.isfinite(passing["length_um"].to_numpy(dtype=float))]
    if finite.empty:
        finite = passing
    if finite.empty:
        return None
    target = finite["length_um"].median() if target_um is None else target_um
    order = (finite["length_um"] - target).abs().sort_values(kind="stable").index[:tries]
    fallback = None
    for idx in order:
        crop = cut_cluster(cells, finite.loc[idx], source, inside=True)
        if crop is not None:
            return finite.loc[idx], crop
        if fallback is None:
            crop = cut_cluster(cells, finite.loc[idx], source)
            fallback = None if crop is None else (finite.loc[idx], crop)
    return fallback


def cut_cluster(cells: pd.DataFrame, cluster: pd.Series, source: FrameSource, *,
                pad_cells: float = 0.6, inside: bool = False) -> np.ndarray | None:
    """Crop of ``cluster`` (a passing-cluster row) from its representative frame.

    Returns a (h, w) float32 image with the flow left to right, scaled to [0, 1] by
    its 1st-99th percentiles, or None when the cells or the frame are unavailable
    (or, with ``inside``, when the frame border clips the crop).
    """
    on = ["key", "frame", "channel", "cluster"]
    m = cells
    for c in on:
        m = m[m[c] == cluster[c]]
    if m.empty:
        return None
    img = source.frame(cluster["key"], cluster["frame"])
    if img is None:
        return None
    x, y = m["x_px"].to_numpy(float), m["y_px"].to_numpy(float)
    size = np.nanmax(np.r_[m["length_px"].to_numpy(float), m["width_px"].to_numpy(float), 8.0])
    pad = pad_cells * size + 2
    h, w = img.shape
    box = (np.floor(y.min() - pad), np.ceil(y.max() + pad) + 1,
           np.floor(x.min() - pad), np.ceil(x.max() + pad) + 1)
    if inside and (box[2] < 0 or box[3] > w):   # along a horizontal channel: cut cells
        return None
    if inside and np.ptp(y) > np.ptp(x) and (box[0] < 0 or box[1] > h):
        return None
    r0, r1 = int(max(0, box[0])), int(min(h, box[1]))
    c0, c1 = int(max(0, box[2])), int(min(w, box[3]))
    crop = img[r0:r1, c0:c1]
    if crop.size == 0:
        return None
    # orientation from the members' axial coordinate: flow runs along the larger spread
    s = m["s_px"].to_numpy(float)
    if len(m) > 1 and np.ptp(y) > np.ptp(x):
        # rot90 (k=1, anticlockwise) sends the bottom rows to the right
        crop = np.rot90(crop, k=1 if np.corrcoef(y, s)[0, 1] > 0 else -1)
    elif len(m) > 1 and np.corrcoef(x, s)[0, 1] < 0:
        crop = crop[:, ::-1]
    lo, hi = np.nanpercentile(crop, [1, 99])
    return np.clip((crop - lo) / (hi - lo if hi > lo else 1.0), 0, 1).astype(np.float32)


def _grid_figure(panels, rows, cols, *, title, row_label, col_label, width_in=6.8):
    fig = new_figure(width_in=width_in, height_in=0.9 * len(rows) + 0.6)
    axes = fig.subplots(len(rows), len(cols), squeeze=False)
    for i, r in enumerate(rows):
        for j, c in enumerate(cols):
            ax = axes[i, j]
            ax.set_xticks([])
            ax.set_yticks([])
            img = panels.get((r, c))
            if img is None:
                no_data(ax, "–")
            else:
                ax.imshow(img, cmap="gray", vmin=0, vmax=1, interpolation="nearest")
            if i == 0:
                ax.set_title(col_label(c))
            if j == 0:
                ax.set_ylabel(row_label(r))
    fig.suptitle(title)
    return fig


def _select(passing, **eq):
    m = passing
    for k, v in eq.items():
        m = m[m[k] == v]
    return m


@styled
def geo_clust_figure(stats, cells, source, *, dp_mbar=100.0, n_max=7):
    """Fig. geo_clust: a typical cluster of each type n per solution at one pressure."""
    passing = stats["passing"]
    sols = [s for s in ("BS", "BS+Dex70", "BS+Dex150") if (passing["solution"] == s).any()] \
        or sorted(passing["solution"].astype(str).unique()) or ["(none)"]
    ns = list(range(1, n_max + 1))
    panels = {}
    for sol in sols:
        for n in ns:
            panels[(sol, n)] = cut_typical(
                cells, _select(passing, solution=sol, dp_mbar=dp_mbar, n=n), source)
    return _grid_figure(panels, sols, ns, title=f"typical clusters at {dp_label(dp_mbar)}",
                        row_label=sol_label, col_label=lambda n: f"n = {n}")


@styled
def shape_figure(stats, cells, source):
    """Fig. shape: the n = 2 cluster at the median length per solution and pressure."""
    passing = stats["passing"]
    two = passing[passing["n"] == 2]
    sols = [s for s in ("BS", "BS+Dex70", "BS+Dex150") if (two["solution"] == s).any()]
    dps = sorted(two["dp_mbar"].dropna().unique())
    panels = {}
    for sol in sols:
        for dp in dps:
            panels[(sol, dp)] = cut_typical(cells, _select(two, solution=sol, dp_mbar=dp),
                                            source)
    return _grid_figure(panels, sols or ["(none)"], dps or [np.nan],
                        title="n = 2 clusters at the median length L̃",
                        row_label=sol_label, col_label=dp_label)


@styled
def shape_clas_figure(stats, cells, source):
    """Fig. shape_clas: one photograph per shape-pair class (hydrodynamic n = 2)."""
    passing = stats["passing"]
    hyd = passing[(passing["n"] == 2) & (passing["kind"] == "hydrodynamic")]
    panels = {}
    for cls in PAIR_CLASSES:
        sel = hyd[hyd["pair_class"] == cls] if "pair_class" in hyd else hyd.iloc[:0]
        panels[("", cls)] = cut_typical(cells, sel, source)
    return _grid_figure(panels, [""], list(PAIR_CLASSES), title="cluster shape classes",
                        row_label=lambda r: "", col_label=str, width_in=6.8)
