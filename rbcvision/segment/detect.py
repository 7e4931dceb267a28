"""The segmentation's entry point: a chunk of foreground frames in, its detections out.

:func:`detect_cells` crops and smooths the chunk, thresholds it, labels each frame's
regions, has :class:`~rbcvision.segment.trace.RegionTracer` outline (and split) the
cells of each region, and :func:`~rbcvision.segment.refine.refine_outlines` deblend
and fit them; the steps are in :mod:`rbcvision.segment`'s docstring.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pandas as pd
from numba import njit

from ..errors import RbcVisionError
from ..measure import MeasureParams
from .optics import CellOptics, phase_cells
from .refine import RefineSettings, refine_outlines
from .settings import SegmentParams
from .trace import RegionTracer

DETECTION_COLUMNS = ("frame", "x", "y", "channel", "s", "offset", "length", "width", "area",
                     "front", "rear", "shape", "blob", "outline")
_DTYPES = {"frame": "int64", "channel": "int64", "blob": "int64", "shape": "object",
           "outline": "object"}


def empty_detections() -> pd.DataFrame:
    """The detections table with no rows (full schema)."""
    return pd.DataFrame({c: pd.Series(dtype=_DTYPES.get(c, "float64"))
                         for c in DETECTION_COLUMNS})


def detect_cells(foreground: np.ndarray, start_index: int, channels, *,
                 segment: SegmentParams | None = None, measure: MeasureParams | None = None,
                 frame_step: int = 1, noise: float | None = None,
                 um_per_px: float | None = None, stats: dict | None = None,
                 optics: CellOptics | None = None) -> pd.DataFrame:
    """Cells of a chunk of foreground frames, with outlines.

    Parameters
    ----------
    foreground : (n, H, W) or (H, W) float32
        From :meth:`rbcvision.background.Background.foreground`: contrast, cells > 0.
    start_index : int
        Input frame index of ``foreground[0]``.
    channels : list of Channel
        Channels of the view (may be empty: whole frame, no splitting axis).
    segment : SegmentParams, optional
        This stage's settings (defaults if omitted).
    measure : MeasureParams, optional
        The measurement's settings (defaults if omitted).
    frame_step : int
        Input frames between consecutive rows (``ReadParams.step``, >= 1).
    noise : float, optional
        Noise of the unsmoothed foreground (``Background.noise``, contrast units);
        estimated from the chunk if omitted.
    um_per_px : float, optional
        Pixel size (um), for ``segment.fit_alone = "auto"`` (without it: not fitted)
        and the phase optics' inset (a physical length with it).
    stats : dict, optional
        Filled with counters: ``chunks`` (1), ``frames``, ``empty_frames``, ``blobs``,
        ``splits``, ``corrected_pairs``, ``fitted``, ``fitted_alone_chunks``; and the image's
        quality as sums over chunks, for means weighted by cells: ``contrast_cells``
        and ``contrast_sum`` (the chunk's median interior contrast times its cells),
        ``edge_cells`` and ``edge_px_sum`` (the same for :func:`edge_width_px`).
    optics : CellOptics, optional
        The recording's optics (:func:`rbcvision.segment.optics.recognise_optics`);
        default dark cells. Phase optics (relief, defocus) trace
        :meth:`CellOptics.transform`'s image, unrefined, outlines moved inward to
        the physical boundary (:meth:`CellOptics.inset`).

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
    phase = optics is not None and optics.phase
    if phase and um_per_px and optics.um_per_px != um_per_px:
        optics = replace(optics, um_per_px=float(um_per_px))   # the inset in um
    if phase:
        # every cell one positive blob; its noise is measured on it, and the dark-cell
        # rules (rings, the optics' kernel fit) do not apply to it
        work = optics.transform(fg[:, y0:y1, x0:x1])
        noise = None
        segment = replace(segment, fill_rings=False, correct_neighbours=False,
                          fit_outlines=False)
    else:
        work = _smooth(fg[:, y0:y1, x0:x1], segment.smooth_px)
    if inside is not None:
        work *= inside[y0:y1, x0:x1]
    sigma = _smoothed_noise(work, noise, segment.smooth_px)
    if not work.flags.c_contiguous:
        work = np.ascontiguousarray(work)
    thr = max(segment.detect_sigma * sigma, segment.min_contrast)
    if phase:
        # closed, filled and saturated: the tracer's interior contrast is then the
        # saturation and the outline lies at the threshold, around the whole cell,
        # however strong its darkest part (a dark crescent beside a faint bright side)
        optics.saturate(work, thr, in_channels=bool(channels))
    peak = work.reshape(n, -1).max(axis=1) if work.size else np.zeros(n)
    active = np.flatnonzero(peak > thr)
    counts["empty_frames"] = int(n - active.size)
    cells: list = []
    if active.size:
        tracer = RegionTracer(segment, measure, channels, (h, w), (y0, x0), split_free=not phase)
        cells = _trace_frames(tracer, work, active, thr, start_index, frame_step,
                              segment.min_area_px, counts)
        if phase:
            cells = phase_cells(cells, optics, channels, measure, segment, (h, w))
        counts.update(_quality_sums(tracer))
        # lone cells are fitted or not by the chunk's edge width ("auto"): known only
        # now that its cells are traced, so the refinement's settings are resolved here
        refine = RefineSettings.resolve(segment, _median_or_nan(tracer.edges_seen) * (
            um_per_px or math.nan))
        if segment.fit_alone == "auto":
            counts["fitted_alone_chunks"] = int(refine.fit_alone)
        if (segment.correct_neighbours or segment.fit_outlines) and channels:
            cells, counts["corrected_pairs"], counts["fitted"] = refine_outlines(
                cells, work, (x0, y0), channels, refine, measure)
    if stats is not None:
        for key, v in counts.items():
            stats[key] = stats.get(key, 0) + v
    if not cells:
        return empty_detections()
    df = pd.DataFrame([c.table_row() for c in cells])
    df = df[list(DETECTION_COLUMNS)].astype({"frame": "int64", "channel": "int64",
                                             "blob": "int64"})
    return df.sort_values(["frame", "channel", "s"], kind="stable").reset_index(drop=True)


def _trace_frames(tracer, work, active, thr, start_index, frame_step, min_area,
                  counts) -> list:
    """The cells (:class:`Candidate`) of the chunk's rows ``active``, region by region;
    counts ``blobs`` and ``splits`` into ``counts``."""
    import cv2

    cells = []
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
            if area < min_area:
                continue
            found = tracer.cells_of(img, labels, lab, (slice(by, by + bh), slice(bx, bx + bw)),
                                    row=int(k), frame=frame, blob=b)
            if not found:
                continue
            counts["blobs"] += 1
            counts["splits"] += len(found) - 1
            cells.extend(found)
            b += 1
    return cells


def _median_or_nan(values) -> float:
    return float(np.median(values)) if len(values) else math.nan


def _quality_sums(tracer) -> dict:
    """A chunk's image-quality counters (see :func:`detect_cells`'s ``stats``)."""
    contrast, edges = tracer.contrast_seen, tracer.edges_seen
    return {"contrast_cells": len(contrast),
            "contrast_sum": float(np.median(contrast)) * len(contrast) if contrast else 0.0,
            "edge_cells": len(edges),
            "edge_px_sum": float(np.median(edges)) * len(edges) if edges else 0.0}


@njit(cache=True, nogil=True)
def _label_boxes(labels, n_lab):
    """(n_lab, 5) int32 ``x, y, width, height, area`` of each label (as OpenCV's stats)."""
    h, w = labels.shape
    x0 = np.empty(n_lab, np.int32)   # (filled in a loop: np.full is one more compilation)
    y0 = np.empty(n_lab, np.int32)
    x1 = np.empty(n_lab, np.int32)
    y1 = np.empty(n_lab, np.int32)
    area = np.empty(n_lab, np.int32)   # (zeroed here: np.zeros is one more compilation)
    for lab in range(n_lab):
        x0[lab], y0[lab], x1[lab], y1[lab] = w, h, -1, -1
        area[lab] = 0
    for r in range(h):
        for c in range(w):
            lab = labels[r, c]
            if lab > 0:
                x0[lab] = min(x0[lab], c)
                x1[lab] = max(x1[lab], c)
                y0[lab] = min(y0[lab], r)
                y1[lab] = max(y1[lab], r)
                area[lab] += 1
    out = np.empty((n_lab, 5), np.int32)
    for j in range(5):   # (the background's row, unused)
        out[0, j] = 0
    for i in range(1, n_lab):
        out[i, 0], out[i, 1] = x0[i], y0[i]
        out[i, 2], out[i, 3] = x1[i] - x0[i] + 1, y1[i] - y0[i] + 1
        out[i, 4] = area[i]
    return out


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
