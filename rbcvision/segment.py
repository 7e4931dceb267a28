"""Segment every cell with its outline and split adhering cells.

Pipeline per chunk of foreground frames (contrast units, cells positive):

1. crop to the channels, smooth lightly (Gaussian, ``smooth_px``) and skip the
   frames whose maximum stays below the detection threshold;
2. label the connected regions above the threshold (``detect_sigma`` noise
   sigmas), frame by frame (OpenCV);
3. per region, estimate the cell's interior contrast ``C`` (median over the
   pixels at least ``core_px`` inside the region) and trace the sub-pixel
   contour at ``edge_level * C`` (marching squares, :mod:`rbcvision.edges`).
   A straight blurred edge of an absorbing object crosses half its contrast at
   the true edge whatever the blur, and the rim/halo of bright-field optics is
   close to antisymmetric about the edge, so ``edge_level = 0.5`` is unbiased
   there; where a cell is thin or concave it is not (step 6);
4. split touching cells. Adhering cells (gap ~25 nm) leave no intensity dip, so
   the split uses their shape: the union outline narrows where two cells meet
   (the front cell's rear corners), a minimum of the width profile along the
   axis. The cut between the two follows the rear profile of the cluster's
   last cell (whose rear is free): a cell's nose fills the cup ahead of it;
5. measure each outline (:mod:`rbcvision.measure`);
6. measure the optics' kernel on the chunk (a signed sum of Gaussians fitted to
   whole cells' images) and fit the outlines through it: deblend nearly touching
   cells (1-10 px apart: their images add, which moves each one's half-contrast
   edge; each is re-traced without its neighbours' predicted images), and move
   each whole cell's outline until its own predicted image's half-contrast
   contour lies where the frame's does (blur and halo pull that contour into a
   slipper's thin trailing rear or a parachute's cup by up to 0.4 px).

No library splits single-file RBC clusters by their width profile, deblends
neighbouring cells' edges or fits outlines through a measured bright-field
kernel, hence the code here; labelling, distance transforms, smoothing and
transforms are OpenCV.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np
import pandas as pd
from numba import njit
from scipy.ndimage import binary_fill_holes, label, maximum_position

from .edges import (
    blurred,
    cell_contrast,
    contour_arrays,
    contour_loops,
    coverage,
    kernel_from_cells,
    outline_box,
)
from .errors import RbcVisionError
from .geometry import Channel
from .measure import MeasureParams, measure_cell

log = logging.getLogger(__name__)

DETECTION_COLUMNS = ("frame", "x", "y", "channel", "s", "offset", "length", "width", "area",
                     "front", "rear", "shape", "blob", "outline")
_DTYPES = {"frame": "int64", "channel": "int64", "blob": "int64", "shape": "object",
           "outline": "object"}


@dataclass(frozen=True)
class SegmentParams:
    """Parameters of this stage; every field is a TOML key of its table."""

    subpixel: bool = True
    """Refine outlines to sub-pixel edges (False: contours of the pixel mask)."""
    smooth_px: float = 1.0
    """Gaussian smoothing (sigma, px) of the foreground before thresholding."""
    detect_sigma: float = 4.5
    """Detection threshold in noise sigmas of the smoothed foreground. (5.0 until
    2026-12-22, on a noise estimate 11 % low with the default 16 background samples:
    the same threshold.)"""
    min_contrast: float = 0.02
    """Detection threshold floor, contrast units."""
    edge_level: float = 0.5
    """Outline at this fraction of the cell's interior contrast (0.5 = true edge)."""
    core_px: float = 4.0
    """Pixels this far inside a region give its interior contrast."""
    min_area_px: float = 40.0
    """Smaller outlines are noise or dust."""
    min_area_fraction: float = 0.25
    """Outlines of one region smaller than this fraction of its largest cell (a piece,
    once touching cells are split) are dropped."""
    fill_rings: bool = True
    """Outline ring-shaped cells (real bright field: dark rim, pale centre) whole, not
    just the dark crescent of their rim (the ``ring_*`` and ``crescent_*`` keys)."""
    ring_hole_fraction: float = 0.05
    """A region whose closed mask has holes of at least this fraction of its filled
    area may be a ring cell ..."""
    ring_cover: float = 0.7
    """... if its half-contrast outlines cover less than this fraction of that area."""
    ring_cover_alone: float = 0.45
    """Without holes, a region is a ring cell if its outlines cover less than this
    fraction of it (an absorbing cell's cover only its blur fringe: >= 0.5) ..."""
    ring_solidity: float = 0.85
    """... and if that area fills at least this fraction of its convex hull (one cell,
    not touching ones)."""
    crescent_hull_ratio: float = 1.8
    """An outline whose convex hull is this many times its area (and with one pocket) is
    the dark crescent of a ring cell whose pale side stays below the threshold: its
    hull is the cell."""

    split: bool = True
    """Split touching cells at the narrowing of their union outline."""
    split_method: Literal["notch", "watershed"] = "notch"
    """How: ``"notch"``, at the width minima of the outline along its channel, cut along
    the shape of the cluster's free rear placed at the corners of each junction (below);
    ``"watershed"``, the textbook method: a watershed of the distance to the outline's
    edge from its maxima that rise ``notch_depth`` x the widest half-width above their
    saddles (the same dip) and lie ``min_piece_widths`` widths apart, cut along the
    basins' pixel boundaries; it knows nothing of the axis or of how cells nest (what
    that costs: benchmarks/tradeoffs.py, ``watershed split``)."""
    notch_depth: float = 0.1
    """Width dip (fraction of the widest width) that marks a contact between cells."""
    min_piece_widths: float = 0.45
    """A split piece must be at least this many cell widths long."""
    min_border_piece_widths: float = 0.1
    """... or this many at an end cut by the image border (part of a cell shows)."""
    corner_search_widths: float = 0.15
    """How far ahead of a width minimum (in cell widths) the corners of the cell
    ahead are looked for on the union outline."""
    corner_max_skew: float = 0.1
    """Cups whose two corners lie further apart along the axis than this fraction of
    the width (slippers) are not placed at the corners of the cell ahead: the
    template, mirrored or not and moved across, is fitted to the union outline."""
    channel_margin_px: float = 3.0
    """Cells whose centroid lies this far outside a channel's walls still belong to it."""
    crop_to_channels: bool = True
    """Compute the foreground and detect cells only inside the channels (their box,
    and a mask of their inside grown by ``channel_margin_px`` + 2 px); False: over the
    whole frame, cells outside every channel kept with ``channel`` -1 (what the crop
    saves: benchmarks/tradeoffs.py, ``no cropping to the channels``)."""
    correct_neighbours: bool = True
    """Correct the facing ends of nearly touching cells for each other's blur and halo
    (the half-contrast edge of a cell moves when a neighbour is within a few px)."""
    deblend_iterations: int = 2
    """Most re-tracings of nearly touching cells, each with a fit step (a third moves
    close pairs' gaps by ~0.01-0.02 um for ~0.2 ms/frame in a dense 30 fps view)."""
    deblend_tol_px: float = 0.02
    """Re-tracing stops early once no outline of the chain moved an extreme point
    (left, right, top, bottom) by more than this (px): the next one would move it
    by ~10x less (most chains converge at the second)."""
    neighbour_gap_px: tuple[float, float] = (1.0, 10.0)
    """Apparent gaps (px) between which the correction applies; below the lower bound
    the cells touch (cut or merged outlines), above the upper one they are apart."""
    fit_outlines: bool = True
    """Fit outlines to the frame through the measured optics: move each until its
    predicted image's half-contrast contour lies where the frame's does. Blur and
    halo move that contour off the true edge where a cell is thin or concave (a
    slipper's trailing rear, a parachute's cup: 0.2-0.4 px inwards), which biases
    the gaps of close cells; the fit removes that bias. It applies to chains of
    close cells (with their deblending) and to the pieces of a cut cluster; cells on
    the image border and ring cells keep their traced outlines (their image is not
    the model's)."""
    fit_alone: bool | Literal["auto"] = "auto"
    """Fit also cells with no close neighbour (their lengths and ends: a parachute's
    length bias at 0.35 um/px -0.6 -> -0.2 px), for ~0.2 ms per cell (the fit of close
    cells, whose gaps it fixes, comes with their deblending). ``"auto"``: in the
    chunks whose cells' edges are wider than ``fit_alone_edge_um`` (needs the pixel
    size; off without it)."""
    fit_alone_edge_um: float = 0.3
    """The edge width (the 25-75 % rise of a cell's contrast, see
    :func:`edge_width_px`) above which ``fit_alone = "auto"`` fits lone cells. The
    traced length's blur bias grows with it. On the stress sweeps (benchmarks/stress.py)
    the fit lowered length errors wherever edges were wider than ~0.3 um (0.54 um at
    0.25 um/px: 0.31 -> 0.14 um; 0.31 um at 0.15 um/px: 0.09 -> 0.05 um; 0.37 um at
    0.35 um/px: 0.135 -> 0.072 um) and raised them by ~0.01 um at 0.21 um."""
    min_contrast_to_noise: float = 3.5
    """Below this median cell contrast over the background noise (per pixel) the
    summary warns that the accuracy targets may not hold. Measured on the stress
    sweeps (benchmarks/stress.py, 2 seeds; docs/virtual_experiment.md): with less
    contrast adhering cells are mis-split from 3.1 (one seed of two; 3.3-4.5 hold),
    with more noise from 2.4; cells go missing from 1.95. (4.0 until 2026-12-22, on a
    noise estimate 11 % low.)"""
    max_edge_um: float = 0.72
    """Above this edge width (um) the summary warns: defocus biases lengths beyond what
    the outline fit corrects (targets hold up to 0.66 um, fail from 0.79 um in
    0.15-0.35 um/px views)..."""
    max_edge_px: float = 3.0
    """... and above this (px): close cells' images merge and pairs are lost (targets
    hold up to 2.6 px, fail from 3.2 px)."""
    fit_steps: int = 1
    """Fit steps of a cell with no close neighbour (in a chain of close cells, each
    re-tracing is one). The first removes ~3/4 of the bias (0.35 um/px: a slipper's
    rear 0.38 -> 0.11 px), a second ~0.03 px more for ~0.1 ms per cell."""

    def __post_init__(self):
        if not 0 < self.edge_level < 1:
            raise RbcVisionError(f"segment.edge_level must lie in (0, 1), got {self.edge_level}")
        if self.smooth_px < 0 or self.detect_sigma <= 0:
            raise RbcVisionError("segment.smooth_px must be >= 0 and detect_sigma > 0")
        if self.fit_alone not in (True, False, "auto"):
            raise RbcVisionError(f"segment.fit_alone must be true, false or \"auto\", got "
                                 f"{self.fit_alone!r}")
        for name in ("fit_alone_edge_um", "min_contrast_to_noise", "max_edge_um",
                     "max_edge_px"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise RbcVisionError(f"segment.{name} must be a positive number, got {value!r}")
        if self.fit_steps < 1:
            raise RbcVisionError(f"segment.fit_steps must be >= 1, got {self.fit_steps}")
        if self.split_method not in ("notch", "watershed"):
            raise RbcVisionError("segment.split_method must be \"notch\" or \"watershed\", "
                                 f"got {self.split_method!r}")
        if self.deblend_iterations < 1 or not self.deblend_tol_px >= 0:
            raise RbcVisionError("segment.deblend_iterations must be >= 1 and "
                                 f"deblend_tol_px >= 0, got {self.deblend_iterations} and "
                                 f"{self.deblend_tol_px}")


def empty_detections() -> pd.DataFrame:
    """The detections table with no rows (full schema)."""
    return pd.DataFrame({c: pd.Series(dtype=_DTYPES.get(c, "float64"))
                         for c in DETECTION_COLUMNS})


def detect_cells(foreground: np.ndarray, start_index: int, channels, *,
                 segment: SegmentParams | None = None, measure: MeasureParams | None = None,
                 frame_step: int = 1, noise: float | None = None,
                 um_per_px: float | None = None, stats: dict | None = None) -> pd.DataFrame:
    """Cells of a chunk of foreground frames, with outlines.

    Parameters
    ----------
    foreground : (n, H, W) float32
        From :meth:`rbcvision.background.Background.foreground`: contrast, cells > 0.
    start_index : int
        Input frame index of ``foreground[0]``.
    channels : list of Channel
        Channels of the view (may be empty: whole frame, no splitting axis).
    segment, measure : SegmentParams, MeasureParams, optional
    frame_step : int
        Input frames between consecutive rows (``ReadParams.step``).
    noise : float, optional
        Noise of the unsmoothed foreground (``Background.noise``); estimated from
        the chunk if omitted.
    um_per_px : float, optional
        Pixel size, for ``segment.fit_alone = "auto"`` (without it: not fitted).
    stats : dict, optional
        Filled with counters: ``chunks`` (1), ``frames``, ``empty_frames``, ``blobs``,
        ``splits``, ``corrected_pairs``, ``fitted``, ``fitted_alone_chunks``; and the image's
        quality as sums over chunks, for means weighted by cells: ``contrast_cells``
        and ``contrast_sum`` (the chunk's median interior contrast times its cells),
        ``edge_cells`` and ``edge_px_sum`` (the same for :func:`edge_width_px`).

    Returns
    -------
    DataFrame
        One row per cell: ``frame, x, y, channel, s, offset, length, width, area,
        front, rear, shape, blob, outline`` (pixels; see docs/image_stages.md).
    """
    segment = segment or SegmentParams()
    measure = measure or MeasureParams()
    fg = np.asarray(foreground, np.float32)
    if fg.ndim == 2:
        fg = fg[None]
    if fg.ndim != 3:
        raise RbcVisionError(f"foreground must be (n, H, W), got shape {fg.shape}")
    channels = list(channels or [])
    n, h, w = fg.shape
    counts = {"chunks": 1, "frames": n, "empty_frames": 0, "blobs": 0, "splits": 0,
              "corrected_pairs": 0, "fitted": 0, "fitted_alone_chunks": 0}
    (y0, y1, x0, x1), inside = _region(channels if segment.crop_to_channels else [],
                                       (h, w), segment.channel_margin_px)
    work = _smooth(fg[:, y0:y1, x0:x1], segment.smooth_px)
    if inside is not None:
        work *= inside[y0:y1, x0:x1]
    sigma = _smoothed_noise(work, noise, segment.smooth_px)
    if not work.flags.c_contiguous:
        work = np.ascontiguousarray(work)
    thr = max(segment.detect_sigma * sigma, segment.min_contrast)
    peak = work.reshape(n, -1).max(axis=1) if work.size else np.zeros(n)
    active = np.flatnonzero(peak > thr)
    counts["empty_frames"] = int(n - active.size)
    rows = []
    if active.size:
        import cv2

        seg = _Segmenter(segment, measure, channels, (h, w), (y0, x0))
        for k in active:
            img = work[k]
            # 8-connected regions of one frame (OpenCV is ~10x faster than ndimage.label
            # + find_objects here); their boxes and areas in one compiled pass (OpenCV's
            # connectedComponentsWithStats costs 5x the labelling itself)
            mask = (img > thr).view(np.uint8)
            n_lab, labels = cv2.connectedComponents(mask, connectivity=8, ltype=cv2.CV_32S)
            boxes = _label_boxes(labels, n_lab)
            frame = start_index + int(k) * frame_step
            b = 0
            for lab in range(1, n_lab):
                bx, by, bw, bh, area = boxes[lab]
                if area < segment.min_area_px:
                    continue
                cells = seg.cells_of(img, labels, lab, (slice(by, by + bh), slice(bx, bx + bw)))
                if not cells:
                    continue
                counts["blobs"] += 1
                counts["splits"] += len(cells) - 1
                for c in cells:
                    c["frame"] = frame
                    c["blob"] = b
                    c["_k"] = int(k)
                    c["_split"] = c.pop("_cut", False)
                    rows.append(c)
                b += 1
        counts.update(_quality_sums(seg))
        if segment.fit_alone == "auto":
            edge_um = _median_or_nan(seg.edges_seen) * (um_per_px or math.nan)
            segment = replace(segment, fit_alone=bool(edge_um > segment.fit_alone_edge_um))
            counts["fitted_alone_chunks"] = int(segment.fit_alone)
        if (segment.correct_neighbours or segment.fit_outlines) and channels:
            counts["corrected_pairs"], counts["fitted"] = _correct_close_pairs(
                rows, work, (x0, y0), channels, segment, measure, (h, w))
    if stats is not None:
        for key, v in counts.items():
            stats[key] = stats.get(key, 0) + v
    if not rows:
        return empty_detections()
    df = pd.DataFrame(rows)
    df = df[list(DETECTION_COLUMNS)].astype({"frame": "int64", "channel": "int64",
                                             "blob": "int64"})
    return df.sort_values(["frame", "channel", "s"], kind="stable").reset_index(drop=True)


def _median_or_nan(values) -> float:
    return float(np.median(values)) if len(values) else math.nan


def _quality_sums(seg) -> dict:
    """A chunk's image-quality counters (see :func:`detect_cells`'s ``stats``)."""
    contrast, edges = seg.contrast_seen, seg.edges_seen
    return {"contrast_cells": len(contrast),
            "contrast_sum": float(np.median(contrast)) * len(contrast) if contrast else 0.0,
            "edge_cells": len(edges),
            "edge_px_sum": float(np.median(edges)) * len(edges) if edges else 0.0}


def edge_width_px(vals: np.ndarray, contrast: float, outlines) -> float:
    """Mean width (px) over which a cell's image rises from 25 % to 75 % of its contrast.

    The band between the two contours covers ``width * perimeter`` (the perimeter of
    the half-contrast outlines); its area is counted in pixels. For a Gaussian blur
    of sigma ``s`` the width is 1.35 ``s``; bright-field optics add their halo.
    """
    perimeter = sum(float(np.hypot(*np.diff(np.vstack([o, o[:1]]), axis=0).T).sum())
                    for o in outlines)
    if perimeter <= 0:
        return math.nan
    band = np.count_nonzero(vals > 0.25 * contrast) - np.count_nonzero(vals > 0.75 * contrast)
    return band / perimeter


def _correct_close_pairs(rows, work, origin, channels, p: SegmentParams, m: MeasureParams,
                         shape) -> tuple[int, int]:
    """Deblend nearly touching cells and fit outlines to the frame through the optics.

    Two cells' images add. Near a neighbour the half-contrast contour of a cell
    moves (the neighbour's blur raises it, its halo lowers it), so gaps come out
    too wide by up to ~0.5 um. The optics' kernel is measured on this chunk
    (:func:`_chunk_kernel`); each cell of a chain of close cells is re-traced after
    subtracting the others' predicted images (their outlines through the kernel),
    iteratively. With
    ``fit_outlines`` each whole cell's outline is also moved until its own
    predicted image has its half-contrast contour where the frame has
    (:func:`_fit_step`). Returns the numbers of cells re-traced in chains and of
    outlines fitted. Works in place on ``rows``.
    """
    by_id = {c.id: c for c in channels}
    groups: dict = {}
    for c in rows:
        if c["channel"] >= 0:
            groups.setdefault((c["_k"], c["channel"]), []).append(c)
    chains = [(k, by_id[cid], chain) for (k, cid), cells in groups.items()
              for chain in _close_chains(cells, by_id[cid], p.neighbour_gap_px
                                         if p.correct_neighbours else (np.inf, np.inf))]
    if not (p.fit_alone and p.fit_outlines) and all(len(c[2]) == 1 for c in chains):
        return 0, 0  # no close cells in this chunk: no kernel to measure
    kernel = _chunk_kernel(work, origin, chains, p, m)
    if kernel is None:
        return 0, 0
    by_frame: dict = {}
    for c in rows:
        by_frame.setdefault(c["_k"], []).append(c)
    done = fitted = 0
    for k, ch, chain in chains:
        fit = [_fit_this(c, len(chain), p) for c in chain]
        if not (len(chain) > 1 or fit[0]):
            continue
        near = _near_chain(chain, by_frame[k]) if len(chain) > 1 else []
        if _deblend(work[k], origin, chain, ch, kernel, p, m, fit, near):
            done += len(chain) if len(chain) > 1 else 0
            fitted += sum(fit)
    return done, fitted


def _near_chain(chain, frame_cells, margin: float = 8.0) -> list:
    """Outlines of the other cells of the frame within ``margin`` px of the chain's box
    (their images reach into its crop: they are subtracted, not re-traced)."""
    box = np.array([outline_box(c["outline"]) for c in chain])
    x0, x1 = box[:, 0].min() - margin, box[:, 1].max() + margin
    y0, y1 = box[:, 2].min() - margin, box[:, 3].max() + margin
    ids = {id(c) for c in chain}
    out = []
    for c in frame_cells:
        if id(c) in ids:
            continue
        bx0, bx1, by0, by1 = outline_box(c["outline"])
        if bx0 < x1 and bx1 > x0 and by0 < y1 and by1 > y0:
            out.append(c["outline"])
    return out


#: cells per chunk whose edge widths are measured (their median is what is used;
#: measuring every cell costs ~8 % of the detection)
_EDGE_CELLS = 40
#: cells whose fitted outlines give the chunk's kernel its second estimate
_KERNEL_CELLS = 60
#: cells alone in a chunk enough for its kernel without groups of close cells
_KERNEL_MIN_ALONE = 8


def _chunk_kernel(work, origin, chains, p: SegmentParams, m: MeasureParams):
    """The optics' kernel of a chunk (:func:`kernel_from_cells`), or None.

    Estimated from the whole cells' traced outlines first (those alone first: no
    neighbour's image near), whose ends carry the very bias the fit removes, so
    with ``fit_outlines`` the first ``_KERNEL_CELLS`` cells alone are fitted with
    it and the kernel estimated again from their fitted outlines (halves the
    remaining bias of close pairs' gaps: +0.05 -> +0.02 um at 0.35 um/px).
    """
    whole = sorted((c for c in chains if all(map(_fittable, c[2]))), key=lambda c: len(c[2]))
    alone = [c for c in whole if len(c[2]) == 1]
    # close cells' traced outlines carry their neighbours' images: only if few are alone
    whole = alone if len(alone) >= _KERNEL_MIN_ALONE else whole
    kernel = kernel_from_cells(work, [(k, [c["outline"] for c in chain])
                                      for k, _, chain in whole], origin=origin)
    if kernel is None or not p.fit_outlines:
        return kernel
    sample = []
    for k, ch, chain in whole:
        if len(chain) > 1 or len(sample) >= _KERNEL_CELLS:
            break
        c = dict(chain[0])  # (a copy: the cell itself is fitted with the final kernel)
        if _deblend(work[k], origin, [c], ch, kernel, p, m, [True]):
            sample.append((k, [c["outline"]]))
    return kernel_from_cells(work, sample, origin=origin) or kernel


def _fit_this(c, n_chain: int, p: SegmentParams) -> bool:
    """Whether to fit cell ``c`` of a chain of ``n_chain`` close cells: a whole cell
    or (in a chain) a piece of a cut cluster, not on the border, not a ring."""
    if not p.fit_outlines or (n_chain == 1 and not p.fit_alone):
        return False
    return _fittable(c) or (n_chain > 1 and c["_split"] and not (c["_border"] or c["_ring"]))


def _fittable(c) -> bool:
    """Whether a detection's image is one absorbing cell's: whole, alone in its
    region, not a ring."""
    return not (c["_split"] or c["_border"] or c["_ring"])


def _close_chains(cells, ch: Channel, gap_range):
    """``cells`` of one frame and channel in runs whose consecutive facing gaps lie
    in ``gap_range`` (px), in order along the axis."""
    lo_gap, hi_gap = gap_range
    cells = sorted(cells, key=lambda c: c["s"])
    chains, chain = [], [cells[0]]
    frame_of = (float(ch.origin[0]), float(ch.origin[1]),
                float(ch.direction[0]), float(ch.direction[1]))
    for back, ahead in zip(cells[:-1], cells[1:], strict=True):
        at = 0.5 * (back["offset"] + ahead["offset"])
        gap = _facing_gap(back["outline"], ahead["outline"], *frame_of, at)
        # below the lower bound the two touch (pieces of a cut meet at it)
        # pieces cut from one region along a tilted contact line touch there: the cut
        # follows the free rear's template, which fits a slipper's lopsided cup poorly,
        # so deblending moves each piece to its own image's edge (cuts across the axis,
        # nested parachutes', fit well: moved, their cells came out 0.2 px upstream)
        cut = (back["_split"] and ahead["_split"] and back["blob"] == ahead["blob"]
               and back["_tilted"] and ahead["_tilted"]
               and not (back["_border"] or ahead["_border"]))
        if (lo_gap <= gap or cut) and gap <= hi_gap:
            chain.append(ahead)
        else:
            chains.append(chain)
            chain = [ahead]
    chains.append(chain)
    return chains


@njit(cache=True, nogil=True)
def _crossing_range(xy, ox, oy, dx, dy, at):
    """Smallest and largest ``s`` where outline ``xy`` crosses ``offset = at``."""
    lo, hi = np.inf, -np.inf
    k = len(xy)
    for i in range(k):
        j = (i + 1) % k
        o0 = (xy[i, 0] - ox) * dy - (xy[i, 1] - oy) * dx - at
        o1 = (xy[j, 0] - ox) * dy - (xy[j, 1] - oy) * dx - at
        if (o0 <= 0.0) != (o1 <= 0.0):
            s0 = (xy[i, 0] - ox) * dx + (xy[i, 1] - oy) * dy
            s1 = (xy[j, 0] - ox) * dx + (xy[j, 1] - oy) * dy
            sc = s0 + o0 / (o0 - o1) * (s1 - s0)
            lo = min(lo, sc)
            hi = max(hi, sc)
    return lo, hi


@njit(cache=True, nogil=True)
def _facing_gap(back, ahead, ox, oy, dx, dy, at):
    """Gap on the line ``offset = at`` from ``back``'s front-most crossing to
    ``ahead``'s rear-most one (px; inf if the line misses either outline)."""
    _, hi = _crossing_range(back, ox, oy, dx, dy, at)
    lo, _ = _crossing_range(ahead, ox, oy, dx, dy, at)
    if hi == -np.inf or lo == np.inf:
        return np.inf
    return lo - hi


def _deblend(img, origin, chain, ch, kernel, p: SegmentParams, m: MeasureParams,
             fit, near=()) -> bool:
    """Re-trace each outline of ``chain`` without the others' images (and those of the
    cells ``near`` it, outlines), fitting those flagged in ``fit`` to their own image
    (see above). False: left as they were."""

    h, w = img.shape
    pts = np.vstack([c["outline"] for c in chain]) - origin
    x0, y0 = max(int(pts[:, 0].min()) - 8, 0), max(int(pts[:, 1].min()) - 8, 0)
    x1, y1 = min(int(pts[:, 0].max()) + 9, w), min(int(pts[:, 1].max()) + 9, h)
    crop = img[y0:y1, x0:x1]
    shift = np.asarray(origin, float) + (x0, y0)
    local = [c["outline"] - shift for c in chain]
    covs = [coverage(o, crop.shape) for o in local]
    contrast = [cell_contrast(crop, cov) for cov in covs]  # pixels well inside
    if min(contrast) <= 0:
        return False
    weight = np.asarray(contrast, np.float32)
    extent = _extents(local)
    fixed = None  # the predicted image of the cells near the chain (not re-traced)
    for o in near:
        cov = coverage(o - shift, crop.shape)
        c = cell_contrast(crop, cov)
        if c > 0:
            fixed = cov * np.float32(c) + (0 if fixed is None else fixed)
    if fixed is not None:
        fixed = blurred(fixed, *kernel)
    # a cell alone: its own image is the frame, whose contour the detection traced
    alone = local[0] if len(chain) == 1 else None
    steps = p.fit_steps if len(chain) == 1 else p.deblend_iterations
    for it in range(steps):
        # all the chain's cells in one (H, W, n) stack: one blur call per Gaussian
        fields = blurred(np.dstack(covs), *kernel) * weight
        total = (fields[..., 0] if len(covs) == 1 else
                 fields.sum(axis=2) if len(covs) > 2 else fields[..., 0] + fields[..., 1])
        if fixed is not None:
            total = total + fixed
        new, failed = [], 0
        for i, o in enumerate(local):
            # (a cell alone: the level its outline was traced at)
            level = p.edge_level * contrast[i] if alone is None else chain[0]["_level"]
            if len(chain) > 1:
                traced = _retrace_near(crop, total, fields[..., i], level, o, extent[i])
            else:
                traced = alone
            if traced is not None and fit[i]:
                model = _trace_near(fields[..., i], level, o, extent[i])
                traced = None if model is None else _fit_step(o, traced, model)
                if traced is not None and it > 0 and len(chain) > 1:
                    traced = o + _CHAIN_FIT_DAMPING * (traced - o)
            if traced is None:  # (its own image runs into a cell outside the chain)
                failed += 1
                if len(chain) == 1 or failed == len(chain):
                    return False
                traced = o  # it stays; the others are still deblended
            new.append(traced)
        local, before, extent = new, extent, _extents(new)
        if it + 1 == steps or np.abs(extent - before).max() <= p.deblend_tol_px:
            break
        covs = [coverage(o, crop.shape) for o in local]
    for c, o in zip(chain, local, strict=True):
        xy = o + shift
        c.update(measure_cell(xy, ch, params=m))
        c["outline"] = xy
    return True


@njit(cache=True, nogil=True)
def _ray_hit(px, py, nx, ny, poly, reach, lo, hi):
    """Signed distance along ``(nx, ny)`` from ``(px, py)`` to the nearest crossing,
    within ``reach``, of the segments ``lo .. hi - 1`` (indices modulo its length)
    of closed polygon ``poly``, and that segment's index (NaN, -1 if none)."""
    best, at = np.nan, -1
    k = len(poly)
    for n in range(lo, hi):
        i = n % k
        ax, ay = poly[i, 0], poly[i, 1]
        ex, ey = poly[(i + 1) % k, 0] - ax, poly[(i + 1) % k, 1] - ay
        den = nx * ey - ny * ex
        if den == 0.0:
            continue
        qx, qy = ax - px, ay - py
        u = (qx * ny - qy * nx) / den
        if u < 0.0 or u >= 1.0:
            continue
        t = (qx * ey - qy * ex) / den
        if abs(t) <= reach and not abs(t) >= abs(best):
            best, at = t, i
    return best, at


@njit(cache=True, nogil=True)
def _hit_along(px, py, nx, ny, poly, reach, last):
    """:func:`_ray_hit` near segment ``last`` first (consecutive vertices of an
    outline meet a contour that follows it at consecutive segments), then all."""
    if last >= 0:
        t, at = _ray_hit(px, py, nx, ny, poly, reach, last + len(poly) - _FIT_WINDOW,
                         last + len(poly) + _FIT_WINDOW + 1)
        if at >= 0:
            return t, at
    return _ray_hit(px, py, nx, ny, poly, reach, 0, len(poly))


#: share of a fit step taken at the second and later re-tracings of a chain: the
#: junction of two nearly touching cells is poorly fixed by their summed image, and
#: full steps wander along it (two chunkings of one recording differed by up to
#: 0.07 px at the cells' centroids, 0.026 px with half steps; gaps as accurate)
_CHAIN_FIT_DAMPING = 0.5

#: how far (px) from a vertex the outline fit looks for the contours along its normal,
#: and the most it moves a vertex in one step
_FIT_REACH, _FIT_MOST = 3.0, 1.5
#: segments either side of the last hit searched first
_FIT_WINDOW = 6


@njit(cache=True, nogil=True)
def _fit_step(outline, data, model):
    """One step of the outline fit: each vertex moves along its normal by the distance
    from the model's contour to the frame's (both traced at the same level).

    Were the outline the true edge, its predicted image's contour would lie where the
    frame's does; the offset between the two is the half-contrast contour's bias at
    that vertex, so ``outline + (data - model)`` is the next estimate (the bias
    varies slowly with the outline: two steps converge). Offsets are smoothed over
    three vertices, capped at ``_FIT_MOST`` px; a vertex whose normal misses either
    contour within ``_FIT_REACH`` stays. (No default arguments: numba dispatches calls
    that omit them through its slow Python path, ~50 us each.)
    """
    reach, most = _FIT_REACH, _FIT_MOST
    k = len(outline)
    a2 = 0.0
    for i in range(k):
        j = (i + 1) % k
        a2 += outline[i, 0] * outline[j, 1] - outline[j, 0] * outline[i, 1]
    sign = 1.0 if a2 > 0 else -1.0
    nrm = np.empty((k, 2))
    move = np.zeros(k)
    last_d = last_m = -1
    for i in range(k):
        tx = outline[(i + 1) % k, 0] - outline[i - 1, 0]
        ty = outline[(i + 1) % k, 1] - outline[i - 1, 1]
        norm = math.hypot(tx, ty)
        if norm == 0.0:
            nrm[i, 0] = nrm[i, 1] = 0.0
            continue
        nrm[i, 0], nrm[i, 1] = sign * ty / norm, -sign * tx / norm
        d, last_d = _hit_along(outline[i, 0], outline[i, 1], nrm[i, 0], nrm[i, 1], data,
                               reach, last_d)
        md, last_m = _hit_along(outline[i, 0], outline[i, 1], nrm[i, 0], nrm[i, 1], model,
                                reach, last_m)
        if not (math.isnan(d) or math.isnan(md)):
            move[i] = min(max(d - md, -most), most)
    out = np.empty_like(outline)
    for i in range(k):
        dm = 0.25 * move[i - 1] + 0.5 * move[i] + 0.25 * move[(i + 1) % k]
        out[i, 0] = outline[i, 0] + dm * nrm[i, 0]
        out[i, 1] = outline[i, 1] + dm * nrm[i, 1]
    return out


def _extents(outlines) -> np.ndarray:
    """(n, 4) smallest and largest x and y of each outline."""
    return np.array([outline_box(o) for o in outlines])


@njit(cache=True, nogil=True)
def _median32(vals):
    """``np.median`` of a float32 array (same float32 rounding), compiled."""
    v = np.sort(vals)
    n = len(v)
    if n % 2:
        return v[n // 2]
    return (v[n // 2 - 1] + v[n // 2]) * np.float32(0.5)


#: margin (px) of the window around an outline in which it is re-traced (the first
#: re-tracing moves an end by ~0.3 px, rarely 2; one that reaches the margin is
#: re-traced in the whole crop)
_RETRACE_MARGIN = 6


def _retrace_near(crop, total, own_field, level, near, extent):
    """:func:`_retrace` of ``crop - (total - own_field)`` around ``near`` only."""
    return _trace_near(crop, level, near, extent, minus=(total, own_field))


def _trace_near(img, level, near, extent, *, minus=None):
    """:func:`_retrace` of ``img`` (less ``minus[0] - minus[1]``) around ``near``.

    The contours are local: in a window of ``_RETRACE_MARGIN`` px around the
    outline's extent they are those of the whole crop, unless the new outline
    reaches the window's edge (then the whole crop is traced).
    """
    def part(win):
        return img[win] if minus is None else img[win] - (minus[0][win] - minus[1][win])

    h, w = img.shape
    m = _RETRACE_MARGIN
    c0, r0 = max(int(extent[0]) - m, 0), max(int(extent[2]) - m, 0)
    c1, r1 = min(int(extent[1]) + m + 2, w), min(int(extent[3]) + m + 2, h)
    traced = _retrace(part((slice(r0, r1), slice(c0, c1))), level, near - (c0, r0))
    if traced is not None:
        x0, x1, y0, y1 = outline_box(traced)
        if ((x0 > 1 or c0 == 0) and (y0 > 1 or r0 == 0)
                and (x1 < c1 - c0 - 2 or c1 == w) and (y1 < r1 - r0 - 2 or r1 == h)):
            return traced + (c0, r0)
    return _retrace(part((slice(None), slice(None))), level, near)


def _retrace(img, level, near):
    """The contour of ``img`` at ``level`` that matches outline ``near`` (or None)."""
    pad = 2
    vals = np.zeros((img.shape[0] + 2 * pad, img.shape[1] + 2 * pad))
    vals[pad:-pad, pad:-pad] = img
    xy, starts, area, mean = contour_arrays(vals, level)
    best = _pick_loop(starts, area, mean, near, float(pad))
    return None if best < 0 else xy[starts[best]:starts[best + 1]] - pad


@njit(cache=True, nogil=True)
def _pick_loop(starts, area, mean, near, pad):
    """Index of the outer loop nearest ``near`` (vertex means) of 0.6-1.6x its area,
    if nearer than a quarter of its size; else -1."""
    k = len(near)
    cx, cy, a2 = 0.0, 0.0, 0.0
    for i in range(k):
        j = (i + 1) % k
        cx += near[i, 0]
        cy += near[i, 1]
        a2 += near[i, 0] * near[j, 1] - near[j, 0] * near[i, 1]
    cx, cy, a0 = cx / k, cy / k, abs(0.5 * a2)
    best, best_d = -1, np.inf
    for m in range(len(area)):
        if starts[m + 1] - starts[m] < 4 or not 0.6 * a0 <= -area[m] <= 1.6 * a0:
            continue
        d = math.hypot(mean[m, 0] - pad - cx, mean[m, 1] - pad - cy)
        if d < best_d:
            best, best_d = m, d
    return best if best_d < 0.25 * math.sqrt(a0) else -1


def _interior_contrast(vals, core_px):
    """Upper median of a region's pixels at least ``core_px`` inside it (NaN if < 5).

    ``vals`` is the region's crop from :func:`_region_crop` (zero outside it, padded).
    The distance transform of the crop alone equals the whole frame's on the
    region: the nearest pixel outside a region along any chamfer path is
    background, never another region (8-connected regions do not touch), and the
    padding is background as the frame border is.
    """
    import cv2

    dist = cv2.distanceTransform((vals > 0).view(np.uint8), cv2.DIST_L2, 3)
    return _core_median(vals, dist, np.float32(core_px))


@njit(cache=True, nogil=True)
def _label_boxes(labels, n_lab):
    """(n_lab, 5) int32 ``x, y, width, height, area`` of each label (as OpenCV's stats)."""
    h, w = labels.shape
    x0 = np.full(n_lab, w, np.int32)
    y0 = np.full(n_lab, h, np.int32)
    x1 = np.full(n_lab, -1, np.int32)
    y1 = np.full(n_lab, -1, np.int32)
    area = np.zeros(n_lab, np.int32)
    for r in range(h):
        for c in range(w):
            lab = labels[r, c]
            if lab > 0:
                x0[lab] = min(x0[lab], c)
                x1[lab] = max(x1[lab], c)
                y0[lab] = min(y0[lab], r)
                y1[lab] = max(y1[lab], r)
                area[lab] += 1
    out = np.zeros((n_lab, 5), np.int32)
    for i in range(1, n_lab):
        out[i, 0], out[i, 1] = x0[i], y0[i]
        out[i, 2], out[i, 3] = x1[i] - x0[i] + 1, y1[i] - y0[i] + 1
        out[i, 4] = area[i]
    return out


@njit(cache=True, nogil=True)
def _core_median(vals, dist, core_px):
    """Upper median of ``vals`` over pixels with ``dist >= core_px`` (NaN if < 5)."""
    v, d = vals.ravel(), dist.ravel()
    n = 0
    for i in range(len(v)):
        n += d[i] >= core_px
    if n < 5:
        return np.nan
    core = np.empty(n, v.dtype)
    k = 0
    for i in range(len(v)):
        if d[i] >= core_px:
            core[k] = v[i]
            k += 1
    return np.partition(core, n // 2)[n // 2]   # (a selection, not a sort: 2x faster)


def detection_rows(channels, shape, params: SegmentParams | None = None) -> tuple[int, int]:
    """Image rows ``(first, stop)`` that :func:`detect_cells` reads for these channels
    (all rows without a channel): the foreground outside them is never looked at."""
    p = params or SegmentParams()
    if not (channels and p.crop_to_channels):
        return 0, shape[0]
    y0, y1, _, _ = _region(list(channels), shape, p.channel_margin_px)[0]
    return y0, y1


def _region(channels, shape, margin):
    """Bounding box (y0, y1, x0, x1) of the channels and a mask of their inside."""
    h, w = shape
    if not channels:
        return (0, h, 0, w), None
    yy, xx = np.mgrid[0:h, 0:w]
    inside = np.zeros(shape, bool)
    for ch in channels:
        inside |= ch.contains(xx, yy, margin_px=margin + 2.0)
    if not inside.any():
        return (0, 0, 0, 0), inside.astype(np.float32)
    rows, cols = np.flatnonzero(inside.any(1)), np.flatnonzero(inside.any(0))
    return ((int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1),
            inside.astype(np.float32))


def _smooth(fg, sigma):
    """``fg`` (a crop of the chunk: rows strided) blurred frame by frame, a new array."""
    if sigma <= 0 or fg.size == 0 or fg.dtype != np.float32:
        out = np.array(fg, np.float32, copy=True)
        return out if sigma <= 0 or out.size == 0 else _smooth(out, sigma)
    import cv2

    out = np.empty(fg.shape, np.float32)
    for k in range(len(out)):  # OpenCV reads the strided crop: no copy first
        cv2.GaussianBlur(fg[k], (0, 0), sigmaX=sigma, sigmaY=sigma, dst=out[k],
                         borderType=cv2.BORDER_REPLICATE)
    return out


def _smoothed_noise(work, noise, sigma):
    """Noise sigma of the smoothed foreground (``noise`` None: measured on ``work``).

    A measured noise of 0 is kept (the threshold is then ``min_contrast``): frames
    whose empty pixels repeat exactly (rendered without noise; quantised ones read
    ~0.4 grey levels at least, see ``background._robust_std``) have none, and the
    chunk's own spread, cells included, is no better a guess.
    """
    if noise is not None:
        if noise <= 0:
            return 0.0
        # white noise through a Gaussian of sigma s: std / (2 sqrt(pi) s)
        return float(noise) / (2 * math.sqrt(math.pi) * sigma) if sigma >= 0.5 else float(noise)
    v = work[:, ::3, ::3].ravel() if work.size else np.zeros(1, np.float32)
    med = np.median(v)
    return float(1.4826 * np.median(np.abs(v - med)))


class _Segmenter:
    """Outlines of the cells of one labelled region."""

    def __init__(self, params: SegmentParams, measure: MeasureParams, channels, shape, corner):
        self.p = params
        self.m = measure
        self.channels = channels
        self.shape = shape
        self.y0, self.x0 = corner
        self.contrast_seen = []  # interior contrasts of regions with a core
        self.edges_seen = []  # their edge widths (px; whole absorbing cells only)
        self._rears = {}  # channel id -> the last free cup-shaped rear split there

    def cells_of(self, img, lab_img, lab, sl):
        pad = 2
        ys, xs = sl
        hh, ww = ys.stop - ys.start, xs.stop - xs.start
        vals = _region_crop(img, lab_img, lab, ys.start, xs.start, hh, ww, pad)
        interior = _interior_contrast(vals, self.p.core_px)
        if interior > 0:
            c = float(interior)
            self.contrast_seen.append(c)
        elif self.contrast_seen:
            c = float(np.median(self.contrast_seen[-50:]))
        else:  # small and first: its brightest pixels are the closest to the interior
            inner = vals[_region_crop(np.ones_like(img), lab_img, lab, ys.start, xs.start,
                                      hh, ww, pad) > 0]
            c = float(np.partition(inner, int(0.9 * (inner.size - 1)))[int(0.9 * (inner.size - 1))])
        level = self.p.edge_level * c
        ox, oy = xs.start - pad + self.x0, ys.start - pad + self.y0
        # traced with the pixels around the region (below the threshold) as they are:
        # zeros there would pull the contour in where the edge is steep (~0.1 px)
        around = _open_crop(img, lab_img, lab, ys.start, xs.start, hh, ww, pad)
        outlines, areas = _contours(around, level, self.p.min_area_px,
                                    subpixel=self.p.subpixel, areas=True)
        ringlike = bool(self.p.fill_rings and outlines
                        and sum(areas) < self.p.ring_cover * np.count_nonzero(vals))
        if ringlike:
            # (an absorbing cell's outline covers most of its region: no ring check)
            ring = self._ring_core(vals, level, outlines)
            if ring is not None:
                # a ring-shaped cell (dark rim, bright centre: real bright-field cells)
                # is one cell, but its half-contrast outline is only the crescent where
                # the rim is darkest: the region's inside (its closed, filled mask less
                # a rim-wide band) counts as above the level, so the outline follows
                # the rim's outer edge all round
                vals = np.where(ring, np.maximum(vals, np.float32(2 * level)), vals)
                outlines, areas = _contours(vals, level, self.p.min_area_px,
                                            subpixel=self.p.subpixel, areas=True)
            else:  # a rim pale below the threshold: only its crescent shows
                outlines = [self._unwrap(o) for o in outlines]
                areas = [_area(o) for o in outlines]
        h, w = self.shape
        found = []
        placed = [_shift_clip(xy, ox, oy, w, h) for xy in outlines]
        if interior > 0 and not ringlike and outlines and len(self.edges_seen) < _EDGE_CELLS \
                and not any(_on_border(xy, w, h) for xy in placed):
            self.edges_seen.append(edge_width_px(around, c, outlines))
        for xy in placed:
            # a cell cut by the border ends at the image edge, not in the zero padding
            ch = _assign_channel(xy, self.channels, self.p.channel_margin_px,
                                 (ox + 0.5 * (ww + 2 * pad - 1), oy + 0.5 * (hh + 2 * pad - 1)))
            pieces, tilted = [xy], False
            if self.p.split and ch is not None:
                pieces, tilted = self._split(vals, vals if ringlike else around, xy, level,
                                             ch, (ox, oy))
            found.append((ch, pieces, tilted))
        if len(found) > 1:
            # specks beside a cell (a ring cell's dark spot) are not cells; "small"
            # is against the largest cell, not the largest outline: a cell that only
            # touches a rouleau at the detection threshold is a quarter of its area
            big = max(_area(q) for _, pieces, _ in found for q in pieces)
            found = [f for f, a in zip(found, areas, strict=True)
                     if a >= self.p.min_area_fraction * big]
        cells = []
        for ch, pieces, tilted in found:
            for piece in pieces:
                m = measure_cell(piece, ch, params=self.m)
                m["channel"] = -1 if ch is None else ch.id
                m["outline"] = piece
                m["_cut"] = len(pieces) > 1
                m["_tilted"] = tilted  # cut along a tilted contact line (slippers)
                m["_border"] = _on_border(piece, w, h)
                m["_ring"] = ringlike  # not an absorbing cell's image: not fitted
                m["_level"] = level
                cells.append(m)
        return cells

    def _ring_core(self, vals, level, outlines):
        """The inside of a ring cell's region (bool mask), or None if it is not one.

        A ring: the region's mask, closed (gaps in its pale side) and filled, is
        one round blob (``ring_solidity``) that the half-contrast outlines cover
        poorly: it has holes (the bright centre) and they cover less than
        ``ring_cover`` of it, or they cover less than ``ring_cover_alone``. The
        inside is that blob less the band between its edge and the outline on
        the rim's dark side (the blur's fringe): the outline then follows the
        rim's outer edge all round.
        """
        import cv2

        region = (vals > 0).view(np.uint8)
        # the pale side may dip below the threshold: bridge gaps of ~1/6 cell
        r = max(1, int(round(0.08 * math.sqrt(np.count_nonzero(region)))))
        disk = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
        mask = cv2.morphologyEx(np.pad(region, r), cv2.MORPH_CLOSE, disk)[r:-r, r:-r]
        filled = binary_fill_holes(mask.view(bool)).view(np.uint8)
        n_filled = np.count_nonzero(filled)
        holes = n_filled - np.count_nonzero(mask) >= self.p.ring_hole_fraction * n_filled
        cover = sum(_area(o) for o in outlines) / n_filled
        if not (cover < self.p.ring_cover_alone or holes and cover < self.p.ring_cover):
            return None
        hull = cv2.convexHull(cv2.findNonZero(filled))
        if n_filled < self.p.ring_solidity * cv2.contourArea(hull):
            return None  # not one round cell: touching cells, a crowd
        dist = cv2.distanceTransform(filled, cv2.DIST_L2, 3)
        xy = np.vstack(outlines)
        at = dist[np.clip(np.round(xy[:, 1]).astype(int), 0, dist.shape[0] - 1),
                  np.clip(np.round(xy[:, 0]).astype(int), 0, dist.shape[1] - 1)]
        fringe = max(float(np.percentile(at, 25)), 1.0)
        return dist > fringe

    def _unwrap(self, xy):
        """A crescent (an outline much smaller than its convex hull: the dark side of a
        ring cell's rim) becomes its hull, densified to ~1 px edges; others as they are."""
        import cv2

        pts = np.round(xy * 4).astype(np.int32)  # 1/4-px integer points for OpenCV
        idx = cv2.convexHull(pts, returnPoints=False)
        hull = xy[np.sort(idx[:, 0])]
        if _area(hull) < self.p.crescent_hull_ratio * _area(xy):
            return xy
        # one crescent has one deep pocket; touching cells' crescents joined have more
        try:
            defects = cv2.convexityDefects(pts, np.sort(idx, axis=0))
        except cv2.error:  # a degenerate polygon (repeated points after rounding)
            return xy
        depth = np.zeros(0) if defects is None else defects.reshape(-1, 4)[:, 3] / 1024.0
        deep = int(np.count_nonzero(depth >= 0.15 * math.sqrt(_area(hull))))
        if deep != 1:
            return xy
        return _densify(hull, 1.0)

    def _split(self, vals, around, xy, level, ch: Channel, origin):
        """Split an outline at the narrowings of its width profile along ``ch``: the
        pieces, and whether the cuts follow a tilted contact line (a slipper's).

        ``vals`` is the region's crop (zeros outside it), ``around`` the same with the
        pixels around the region as they are (what the outline was traced on).
        """
        if self.p.split_method == "watershed":
            return _watershed_pieces(around, xy, level, origin, self.p), False
        su, ou = _to_axis(xy, *ch.origin, *ch.direction)
        h, w = self.shape
        border = _ends_on_border(xy, su, h, w) if _on_border(xy, w, h) else (False, False)
        cuts = _notches(su, ou, self.p.notch_depth, self.p.min_piece_widths, border,
                        self.p.min_border_piece_widths)
        if not cuts:
            return [xy], False
        # The rear end of the cluster is the end that bulges least (a cup or a flat
        # rear, not a nose): the channel's direction may not be the flow's yet.
        low = _end_profile(su, ou, cuts[0])
        high = _end_profile(-su, ou, -cuts[-1])
        rear_low = low[2] <= high[2]
        if border[0] != border[1]:  # one end cut by the border: the other one decides
            rear_low = high[2] > 0 if border[0] else low[2] <= 0
        mid = 0.5 * (float(ou.max()) + float(ou.min()))
        rear = low if rear_low else high
        if border[0] if rear_low else border[1]:
            # the rear is cut off: the last free rear seen in this channel stands in
            # for its shape (no corner refinement: its corners are not in view)
            known = self._rears.get(ch.id)
            rear = (known[0] + mid, known[1], known[2], np.nan, np.nan) if known else rear
        elif rear[2] < 0:
            self._rears[ch.id] = (rear[0] - mid, rear[1], rear[2])
        hh, ww = vals.shape
        # Channel.to_axis of the crop's pixel grid, by broadcasting (no meshgrid)
        px = (np.arange(ww) + origin[0]) - ch.origin[0]
        py = ((np.arange(hh) + origin[1]) - ch.origin[1])[:, None]
        (dx, dy), (nx, ny) = ch.direction, ch.normal
        ps, po = px * dx + py * dy, px * nx + py * ny
        skew = self.p.corner_max_skew
        tilted = bool(rear[4] > skew and rear[2] < 0)
        # Pieces cut across the axis (nested parachutes) keep their traced contours
        # (adhering ones are not re-traced later): on the pixels around the region as
        # they are, as the outline was; zeros below the threshold moved them with the
        # noise (a parachute in a cluster came out leaning). Tilted cuts are re-traced
        # (deblended) from these contours, which start better from the region alone.
        src = vals if tilted else around
        vals = src * _inside(xy - origin, vals.shape)  # this outline only, not its neighbours
        # junction curve: the free rear of the last cell, placed at each junction's
        # corners (the width minimum lies ~1 px behind them: the nose of the cell
        # behind keeps narrowing past the corners of the cell ahead)
        reach = self.p.corner_search_widths * float(np.ptp(ou))
        # a fitted junction leaves the cell ahead at least a piece's length before
        # the next cut (or the outline's end): the leader's nose can match a rear
        _, wid = _width_profile(su, ou)
        min_piece = self.p.min_piece_widths * float(wid.max()) if len(wid) else 0.0
        if rear_low:
            ahead = [*cuts[1:], float(su.max())]
            junctions = [_junction(su, ou, c, rear, reach, cuts[0], skew, a - min_piece)
                         for c, a in zip(cuts, ahead, strict=True)]
            bound = [c + np.interp(po, offs, depth) for c, offs, depth in junctions]
        else:
            ahead = [-float(su.min()), *(-c for c in cuts[:-1])]
            junctions = [_junction(-su, ou, -c, rear, reach, -cuts[-1], skew, a - min_piece)
                         for c, a in zip(cuts, ahead, strict=True)]
            bound = [-c - np.interp(po, offs, depth) for c, offs, depth in junctions]
        # Where the contact line is tilted (lopsided cups: slippers) each piece fades
        # out across a junction over 2 px (distance normal to the curve): a linear
        # ramp puts the half-contrast contours of both pieces on the curve, where a
        # hard mask left a staircase gap of up to ~0.5 px along the axis. Cuts across
        # the axis (cups, flat rears) keep the hard mask: on nested parachutes the
        # ramp made the gaps 0.07-0.1 um worse.
        if tilted:
            behind = [_ramp(ps - b, po, offs, depth)
                      for b, (_, offs, depth) in zip(bound, junctions, strict=True)]
        else:
            behind = [(ps <= b).astype(np.float64) for b in bound]
        behind = [np.zeros(vals.shape), *behind, np.ones(vals.shape)]
        pieces = []
        for a, b in zip(behind[:-1], behind[1:], strict=True):
            part = (vals * np.maximum(b - a, 0.0)).astype(np.float32)  # curves may cross
            outs = _contours(part, level, self.p.min_area_px, subpixel=self.p.subpixel)
            if outs:
                pieces.append(max(outs, key=lambda o: len(o)) + origin)
        return (pieces, tilted) if len(pieces) > 1 else ([xy], False)


def _watershed_pieces(around, xy, level, origin, p: SegmentParams) -> list:
    """Pieces of an outline split by a distance-transform watershed (``[xy]`` if it
    has one basin): markers are the maxima of the distance to the edge of the
    outline's pixel mask that stand ``notch_depth`` x its largest value above their
    saddles (a width dip of ``notch_depth``, as the notch method asks), and each
    basin's pixels, on the crop as traced, give its piece's contour. (OpenCV's and
    scikit-image's pieces: the method a user would otherwise pick, as they would.)"""
    import cv2
    from skimage.morphology import h_maxima
    from skimage.segmentation import watershed

    mask = _inside(xy - origin, around.shape).astype(np.uint8)
    dist = cv2.distanceTransform(mask, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    inside = mask.view(bool)
    dmax = float(dist.max())
    apart = p.min_piece_widths * 2 * dmax
    # a second marker needs a local maximum that far from the highest one: most
    # outlines (lone cells) have none, and skip the morphological reconstruction
    # (~1 ms per outline, scikit-image's h_maxima)
    local = (dist >= cv2.dilate(dist, np.ones((3, 3), np.uint8))) & inside
    ys, xs = np.nonzero(local)
    y0, x0 = np.unravel_index(int(np.argmax(dist)), dist.shape)
    if not np.any(np.hypot(ys - y0, xs - x0) >= apart):
        return [xy]
    peaks, n = label(h_maxima(dist, p.notch_depth * dmax))
    if n < 2:
        return [xy]
    # markers closer than a piece's shortest length (min_piece_widths x the widest
    # width) are one cell's: the highest of them stands for it
    at = np.array(maximum_position(dist, peaks, np.arange(1, n + 1)))
    keep = []
    for i in np.argsort(-dist[at[:, 0], at[:, 1]], kind="stable"):
        if all(np.hypot(*(at[i] - at[j])) >= apart for j in keep):
            keep.append(i)
    if len(keep) < 2:
        return [xy]
    peaks = np.where(np.isin(peaks, np.array(keep) + 1), peaks, 0)
    basins = watershed(-dist, peaks, mask=inside)
    pieces = []
    for k in np.array(keep) + 1:
        outs = _contours(around * (basins == k), level, p.min_area_px, subpixel=p.subpixel)
        if outs:
            pieces.append(max(outs, key=len) + origin)
    return pieces if len(pieces) > 1 else [xy]


@njit(cache=True, nogil=True)
def _to_axis(xy, ox, oy, dx, dy):
    """:meth:`Channel.to_axis` of an outline in one compiled pass (no temporaries)."""
    s = np.empty(len(xy))
    o = np.empty(len(xy))
    for i in range(len(xy)):
        px, py = xy[i, 0] - ox, xy[i, 1] - oy
        s[i] = px * dx + py * dy
        o[i] = px * dy - py * dx
    return s, o


def _ramp(dist_s, po, offs, depth):
    """1 behind a junction curve ``s = c + depth(offset)`` to 0 ahead of it,
    linear over 2 px across it. ``dist_s`` (2-D) is the axial distance of each
    pixel ahead of the curve, ``po`` its offset; divided by ``sqrt(1 + depth'^2)``
    it is the distance normal to the curve."""
    slope = np.interp(po, offs, np.gradient(depth, offs))
    return np.clip(0.5 - 0.5 * dist_s / np.sqrt(1.0 + slope * slope), 0.0, 1.0)


@njit(cache=True, nogil=True)
def _region_crop(img, labels, lab, y0, x0, hh, ww, pad):
    """Values (float32) of region ``lab`` in its box, zero elsewhere, padded by ``pad``."""
    out = np.zeros((hh + 2 * pad, ww + 2 * pad), np.float32)
    for r in range(hh):
        for c in range(ww):
            if labels[y0 + r, x0 + c] == lab:
                out[r + pad, c + pad] = img[y0 + r, x0 + c]
    return out


@njit(cache=True, nogil=True)
def _open_crop(img, labels, lab, y0, x0, hh, ww, pad):
    """:func:`_region_crop` with the background (label 0) around the region kept, in
    the padding too; other regions' pixels are zero."""
    h, w = img.shape
    out = np.zeros((hh + 2 * pad, ww + 2 * pad), np.float32)
    for r in range(max(y0 - pad, 0), min(y0 + hh + pad, h)):
        for c in range(max(x0 - pad, 0), min(x0 + ww + pad, w)):
            if labels[r, c] == lab or labels[r, c] == 0:
                out[r - y0 + pad, c - x0 + pad] = img[r, c]
    return out


@njit(cache=True, nogil=True)
def _shift_clip(xy, ox, oy, w, h):
    """``xy + (ox, oy)`` clipped to the image's extent (-0.5 .. size - 0.5)."""
    out = np.empty_like(xy)
    for i in range(len(xy)):
        out[i, 0] = min(max(xy[i, 0] + ox, -0.5), w - 0.5)
        out[i, 1] = min(max(xy[i, 1] + oy, -0.5), h - 0.5)
    return out


def _ends_on_border(xy, su, h, w):
    """Whether the low-``s`` and the high-``s`` end of a clipped outline lie on the
    image border (the vertices within 1 px of that end reach the clipping bound)."""
    edge = ((xy[:, 0] <= -0.5 + 1e-6) | (xy[:, 0] >= w - 0.5 - 1e-6)
            | (xy[:, 1] <= -0.5 + 1e-6) | (xy[:, 1] >= h - 0.5 - 1e-6))
    if not edge.any():
        return False, False
    lo, hi = su.min(), su.max()
    return bool(edge[su <= lo + 1.0].any()), bool(edge[su >= hi - 1.0].any())


@njit(cache=True, nogil=True)
def _on_border(xy, w, h):
    """Whether an outline reaches beyond the outermost pixel centres."""
    for i in range(len(xy)):
        if xy[i, 0] < 0 or xy[i, 1] < 0 or xy[i, 0] > w - 1 or xy[i, 1] > h - 1:
            return True
    return False


def _densify(xy, step):
    """Closed polygon ``xy`` with vertices added so that edges are <= ``step`` long."""
    nxt = np.roll(xy, -1, axis=0)
    n = np.maximum(np.ceil(np.hypot(*(nxt - xy).T) / step).astype(int), 1)
    t = np.concatenate([np.arange(k) / k for k in n])
    i = np.repeat(np.arange(len(xy)), n)
    return xy[i] + t[:, None] * (nxt[i] - xy[i])


def _area(xy):
    return abs(_signed_area(xy))


def _signed_area(xy):
    """Shoelace area of a closed polygon (no repeated vertex), without copies."""
    x, y = xy[:, 0], xy[:, 1]
    return 0.5 * float(np.dot(x[:-1], y[1:]) - np.dot(x[1:], y[:-1])
                       + x[-1] * y[0] - x[0] * y[-1])


def _inside(xy, shape):
    """Mask (float32) of the pixels within an outline (crop coordinates), grown by 1 px."""
    import cv2

    mask = np.zeros(shape, np.uint8)
    pts = np.round(xy * 16).astype(np.int32)  # 4 fractional bits
    cv2.fillPoly(mask, [pts], 1, lineType=cv2.LINE_8, shift=4)
    return cv2.dilate(mask, np.ones((3, 3), np.uint8)).astype(np.float32)


def _contours(vals, level, min_area, *, subpixel=True, areas=False):
    """Outer contours ``(K, 2)`` of ``x, y`` (crop coordinates) around values > level
    (and, with ``areas``, the list of their areas).

    Holes (a ring-shaped cell's bright centre) are not cells: they wind the other
    way (positive shoelace area here, outer contours negative) and are dropped.
    """
    img = vals if subpixel else (vals > level).astype(np.float32)
    loops, area, _ = contour_loops(img, level if subpixel else 0.5)
    keep = [(xy, -a) for xy, a in zip(loops, area.tolist(), strict=True)
            if len(xy) >= 4 and -a >= min_area]
    if not areas:
        return [xy for xy, _ in keep]
    return [xy for xy, _ in keep], [a for _, a in keep]


def _assign_channel(xy, channels, margin, centre=None):
    """The channel holding the outline's centre (nearest axis), or None."""
    if not channels:
        return None
    if len(channels) == 1 or centre is None:
        cx, cy = centre if centre is not None else (xy[:, 0].mean(), xy[:, 1].mean())
    else:  # several channels: the box centre of a region may sit between two
        cx, cy = xy[:, 0].mean(), xy[:, 1].mean()
    best, best_d = None, math.inf
    for ch in channels:
        dx, dy = cx - ch.origin[0], cy - ch.origin[1]
        s = dx * ch.direction[0] + dy * ch.direction[1]
        off = abs(dx * ch.direction[1] - dy * ch.direction[0])
        inside = -margin <= s <= ch.length_px + margin and off <= ch.half_width_px + margin
        if inside and off < best_d:
            best, best_d = ch, off
    return best


@njit(cache=True, nogil=True)
def _width_profile(su, ou):
    """Extent across the axis of the outline on lines across it, 1 px apart.

    Returns the line positions ``s0 + 0.5 + k`` and the distance between the
    outermost crossings of each line with the outline.
    """
    s0 = su.min()
    n = int(su.max() - s0) + 1
    hi = np.full(n, -np.inf)
    lo = np.full(n, np.inf)
    k = len(su)
    for i in range(k):
        j = (i + 1) % k
        a, b = su[i], su[j]
        if a == b:
            continue
        first = int(np.ceil(min(a, b) - s0 - 0.5))
        last = int(np.floor(max(a, b) - s0 - 0.5))
        for m in range(max(first, 0), min(last, n - 1) + 1):
            t = (s0 + 0.5 + m - a) / (b - a)
            o = ou[i] + t * (ou[j] - ou[i])
            hi[m] = max(hi[m], o)
            lo[m] = min(lo[m], o)
    wid = np.zeros(n)
    for m in range(n):
        if hi[m] >= lo[m]:
            wid[m] = hi[m] - lo[m]
    centres = s0 + 0.5 + np.arange(n)
    return centres, wid


@njit(cache=True, nogil=True)
def _best_notch(wid, lo, hi, min_lo, min_hi):
    """Deepest width minimum in bins [lo, hi) with >= min_lo bins before it and
    >= min_hi bins after it."""
    best, depth = -1, 0.0
    left = -np.inf
    right = np.empty(hi - lo)
    r = -np.inf
    for i in range(hi - 1, lo - 1, -1):
        r = max(r, wid[i])
        right[i - lo] = r
    for i in range(lo, hi):
        left = max(left, wid[i])
        if i - lo < min_lo or hi - 1 - i < min_hi:
            continue
        d = min(left, right[i - lo]) - wid[i]
        if d > depth:
            best, depth = i, d
    return best, depth


@njit(cache=True, nogil=True)
def _find_cuts(su, ou, depth, min_piece_widths, min_end_lo, min_end_hi):
    """Axial positions (ascending) where touching cells meet: deep width minima.

    Pieces are at least ``min_piece_widths`` cell widths long; the end pieces
    at least ``min_end_lo`` / ``min_end_hi`` widths (less where the outline is
    cut by the image border: only part of that cell shows).
    """
    s, raw = _width_profile(su, ou)
    n = len(s)
    if n < 5:
        return np.empty(0)
    wid = np.empty(n)
    for i in range(n):  # 3-tap mean, edges repeated
        wid[i] = (raw[max(i - 1, 0)] + raw[i] + raw[min(i + 1, n - 1)]) / 3.0
    wmax = wid.max()
    min_piece = int(np.ceil(min_piece_widths * wmax))
    end_lo = int(np.ceil(min_end_lo * wmax))
    end_hi = int(np.ceil(min_end_hi * wmax))
    cuts = []
    todo = [(0, n)]
    while len(todo) > 0:
        lo, hi = todo.pop()
        i, d = _best_notch(wid, lo, hi, end_lo if lo == 0 else min_piece,
                           end_hi if hi == n else min_piece)
        if i < 0 or d < depth * wmax:
            continue
        cuts.append(s[i])
        todo.append((lo, i + 1))
        todo.append((i, hi))
    out = np.array(cuts) if len(cuts) > 0 else np.empty(0)
    return np.sort(out)


def _notches(su, ou, depth, min_piece_widths, border=(False, False), min_border_widths=None):
    """Axial positions (ascending list) where touching cells meet.

    ``border``: whether the low-``s`` / high-``s`` end of the outline lies on the
    image border (its piece may then be as short as ``min_border_widths``).
    """
    short = min_piece_widths if min_border_widths is None else min_border_widths
    lo = short if border[0] else min_piece_widths
    hi = short if border[1] else min_piece_widths
    return [float(c) for c in _find_cuts(su, ou, float(depth), float(min_piece_widths),
                                         float(lo), float(hi))]


@njit(cache=True, nogil=True)
def _rear_crossings(su, ou, levels, limit):
    """Rear-most crossing (s < limit) of each line ``offset = level``; NaN if none."""
    out = np.full(len(levels), np.inf)
    k = len(su)
    for i in range(k):
        j = (i + 1) % k
        for m in range(len(levels)):
            o0, o1 = ou[i] - levels[m], ou[j] - levels[m]
            if (o0 <= 0.0) != (o1 <= 0.0):
                sc = su[i] + o0 / (o0 - o1) * (su[j] - su[i])
                if sc < limit and sc < out[m]:
                    out[m] = sc
    for m in range(len(levels)):
        if out[m] == np.inf:
            out[m] = np.nan
    return out


def _junction(su, ou, cut, profile, reach, end_cut, max_skew, limit=np.inf):
    """The junction curve near the width minimum ``cut``: ``(c, offsets, depth)``,
    the curve being ``s = c + interp(offset, offsets, depth)`` (``su`` grows
    downstream of the rear end here), nowhere beyond ``limit``.

    A symmetric cup (parachutes) is the free rear placed at the corners of the cell
    ahead (:func:`_corner_cut`). A lopsided one (slippers) is the rear of the cell
    ahead as well, but that cell may be the free rear's mirror image, sit at
    another offset (slippers of a rouleau hug either wall) and touch the cell
    behind only over part of its width, so that the width minimum may lie inside
    the cell behind: the template, mirrored or not and moved across, is placed
    where the union outline runs along it best (:func:`_fit_rear`).
    """
    offs, depth, bulge, corners, skew = profile
    if not (np.isfinite(corners) and bulge < 0 and skew > max_skew):
        return _corner_cut(su, ou, cut, profile, reach, end_cut, max_skew), offs, depth
    # the cell ahead starts beyond the last cell's own rear (its leading corner)
    after = corners + float(depth.max()) + 1.0
    fit = _fit_rear(su, ou, cut, after, offs[1:-1], depth[1:-1], limit=limit)
    return (cut, offs, depth) if fit is None else fit


def _fit_rear(su, ou, cut, after, t_off, t_dep, *, limit=np.inf, tol=0.5, step=0.25):
    """Placement ``(c, offsets, depth)`` of a lopsided rear template (``t_off``
    ascending, ``t_dep`` recess behind the trailing corner) on the part of the
    union outline near ``cut`` that is the rear of the cell ahead; None if
    nothing fits.

    Every vertex within the template's span votes for the ``c`` that puts the
    curve through it; the votes are binned (``step`` px, smoothed over ``tol``)
    per mirror and offset shift (1-px steps): the best peak wins. ``c`` lies
    beyond ``after`` (the last cell's rear: its own free rear matches too), at
    most half a template span behind ``cut`` and one ahead of it, with the whole
    curve behind ``limit``.
    """
    span = float(t_off[-1] - t_off[0])
    lo_c = max(cut - 0.5 * span, after)
    hi_c = min(cut + span, limit - float(t_dep.max()))
    win = (su > lo_c - 1.0) & (su < hi_c + float(t_dep.max()) + 1.0)
    s_v = np.ascontiguousarray(su[win], dtype=np.float64)
    o_v = np.ascontiguousarray(ou[win], dtype=np.float64)
    if len(s_v) < 6:
        return None
    n_bins = int((hi_c - lo_c) / step)
    if n_bins < 2:
        return None
    k = max(1, int(round(tol / step)))
    kern = np.exp(-0.5 * (np.arange(-2 * k, 2 * k + 1) / k) ** 2)
    shifts = np.arange(float(ou.min() - t_off[0]) - 2.0, float(ou.max() - t_off[-1]) + 2.5)
    mirrored = (t_off[0] + t_off[-1] - t_off[::-1], t_dep[::-1].copy())
    best = (0.0, None)
    for off, dep in ((np.ascontiguousarray(t_off, dtype=np.float64),
                      np.ascontiguousarray(t_dep, dtype=np.float64)), mirrored):
        score, i, j = _rear_votes(s_v, o_v, off, dep, shifts, lo_c, step, n_bins, kern)
        if score > best[0]:
            best = (score, (lo_c + (i + 0.5) * step, off + shifts[j], dep))
    if best[1] is None:
        return None
    c, off, dep = best[1]
    # flat beyond the template's span (its outer lines' recess)
    return c, np.r_[off[0] - 1e3, off, off[-1] + 1e3], np.r_[dep[0], dep, dep[-1]]


@njit(cache=True, nogil=True)
def _rear_votes(s_v, o_v, off, dep, shifts, lo_c, step, n_bins, kern):
    """Best ``(score, bin, shift index)`` of :func:`_fit_rear`'s votes: each vertex
    within the template's span (moved across by a shift) votes for the bin of the
    ``c`` that puts the curve through it; votes smoothed by ``kern``."""
    best, best_i, best_j = 0.0, -1, -1
    votes = np.zeros(n_bins)
    half = len(kern) // 2
    for j in range(len(shifts)):
        votes[:] = 0.0
        n = 0
        for v in range(len(s_v)):
            o = o_v[v] - shifts[j]
            if o < off[0] or o > off[-1]:
                continue
            m = np.searchsorted(off, o)
            m = min(max(m, 1), len(off) - 1)
            f = (o - off[m - 1]) / (off[m] - off[m - 1])
            b = int(np.floor((s_v[v] - (dep[m - 1] + f * (dep[m] - dep[m - 1])) - lo_c) / step))
            if 0 <= b < n_bins:
                votes[b] += 1.0
                n += 1
        if n < 4:
            continue
        for i in range(n_bins):
            acc = 0.0
            for q in range(len(kern)):
                r = i + q - half
                if 0 <= r < n_bins:
                    acc += kern[q] * votes[r]
            if acc > best:
                best, best_i, best_j = acc, i, j
    return best, best_i, best_j


def _corner_cut(su, ou, cut, profile, reach, end_cut, max_skew):
    """Where the free-rear template sits at the junction whose width minimum is ``cut``.

    The width of the union outline drops abruptly at the rear corners of the
    cell ahead, but its minimum lies ~1 px behind them (the 1-px bins and the
    nose of the cell behind, which keeps narrowing). The corners themselves are
    the rear-most points of the union outline's sides just ahead of ``cut``,
    wider than the notch; the template (the last cell's free rear) is moved by
    the distance between those corner tips and its own. ``cut`` unchanged if
    either side shows no corner, or if the template has no cup.
    """
    bulge, corners, skew = profile[2], profile[3], profile[4]
    if not (np.isfinite(corners) and bulge < 0 and skew <= max_skew):
        # no cup (a flat or round rear: the narrowest point is the contact), a
        # lopsided one (a slipper's: fitted by _fit_rear instead), or no template
        # corners (flat fallback profile)
        return cut
    centres, wid = _width_profile(su, ou)
    half = 0.5 * float(np.interp(cut, centres, wid))
    mid = 0.5 * (float(ou.max()) + float(ou.min()))
    # the same part of the sides (beyond the notch's half-width) at both ends
    here = _side_tips(su, ou, cut, cut + reach, mid, half)
    tips = _side_tips(su, ou, -np.inf, end_cut, mid, half)
    if not (np.isfinite(here) and np.isfinite(tips)):
        return cut
    return corners + (here - tips)


@njit(cache=True, nogil=True)
def _side_tips(su, ou, lo, hi, mid, min_abs):
    """Mean over the two sides (offset above / below ``mid``) of the smallest ``s``
    of the vertices in ``lo < s < hi`` at least ``min_abs`` from ``mid``; NaN if a
    side has none."""
    top, bottom = np.inf, np.inf
    for i in range(len(su)):
        if lo < su[i] < hi:
            d = ou[i] - mid
            if d >= min_abs:
                top = min(top, su[i])
            elif d <= -min_abs:
                bottom = min(bottom, su[i])
    if top == np.inf or bottom == np.inf:
        return np.nan
    return 0.5 * (top + bottom)


def _end_profile(su, ou, first_cut):
    """The low-``s`` end of an outline, behind ``first_cut``.

    Returns
    -------
    offsets, depth : ndarray
        Recess of the end behind its corners (>= 0; a cup's shape) at these
        offsets, padded with 0 far outside.
    bulge : float
        How far the middle of the end sticks out beyond its corners (> 0 for a
        nose, ~0 for a flat rear, < 0 for a cup).
    corners, skew : float
        ``s`` of the corners (the rear-most crossing of the outermost lines) and
        the distance along the axis between the two, / the end's extent across
        (NaN: too few lines).
    """
    su = np.ascontiguousarray(su, dtype=np.float64)
    ou = np.ascontiguousarray(ou, dtype=np.float64)
    offs, depth, bulge, corners, skew = _end_profile_kernel(su, ou, float(first_cut))
    return offs, depth, float(bulge), float(corners), float(skew)


@njit(cache=True, nogil=True)
def _end_profile_kernel(su, ou, first_cut):
    """:func:`_end_profile` compiled (13 lines across the end, as ``np.linspace``)."""
    flat = (np.array([-1e9, 1e9]), np.zeros(2), 0.0, np.nan, np.nan)
    n_end = 0
    lo, hi = np.inf, -np.inf
    for i in range(len(su)):
        if su[i] < first_cut:
            n_end += 1
            lo = min(lo, ou[i])
            hi = max(hi, ou[i])
    if n_end < 6:
        return flat
    step = (hi - lo) / 14.0
    levels = np.empty(13)
    for i in range(13):
        levels[i] = float(i + 1) * step + lo
    r = _rear_crossings(su, ou, levels, first_cut)
    n_good = 0
    for v in r:
        if np.isfinite(v):
            n_good += 1
    if n_good < 3 or not (np.isfinite(r[0]) and np.isfinite(r[-1])):
        return flat
    corners = min(r[0], r[-1])
    bulge = corners - np.nanmin(r[5:8])
    offs = np.empty(n_good + 2)
    depth = np.zeros(n_good + 2)
    offs[0], offs[-1] = lo - 1e3, hi + 1e3
    k = 1
    for i in range(13):
        if np.isfinite(r[i]):
            offs[k] = levels[i]
            depth[k] = max(r[i] - corners, 0.0)
            k += 1
    return offs, depth, bulge, corners, abs(r[0] - r[-1]) / (hi - lo)
