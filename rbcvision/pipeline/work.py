"""The work on one chunk of frames: foreground, empty-frame test, detections.

:func:`chunk_work` reads only a frozen :class:`ChunkContext` fixed before the
frames stream (background, channels as found, settings), so any thread or a
forked process may run it on any chunk; the results are collected in order by
:mod:`rbcvision.pipeline.run`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from ..segment.empty import EmptyFrameTest

if TYPE_CHECKING:
    from ..background import Background
    from ..geometry import Channel
    from ..measure import MeasureParams
    from ..segment import SegmentParams
    from ..segment.optics import CellOptics


@dataclass(frozen=True)
class ChunkContext:
    """What the chunk work reads, fixed before the frames stream.

    Attributes
    ----------
    background : Background
        The recording's background (its ``foreground`` and ``noise``).
    channels : list of Channel
        The channels as found (before the flow orients them).
    segment : SegmentParams
        Segmentation settings.
    measure : MeasureParams
        Measurement settings.
    um_per_px : float or None
        Pixel size (for the segmenter's choices in micrometres).
    empty : EmptyFrameTest
        The cheap empty-frame test.
    mask : (H, W) bool ndarray or None
        Pixels measured (``[view] mask``); the foreground elsewhere is 0.
    optics : CellOptics or None
        The recording's optics as the segmenter uses them (None: dark cells).
    """

    background: Background
    channels: list[Channel]
    segment: SegmentParams
    measure: MeasureParams
    um_per_px: float | None
    empty: EmptyFrameTest
    mask: np.ndarray | None = None
    optics: CellOptics | None = None


@dataclass
class ChunkResult:
    """What the work on one chunk hands back to the collecting thread.

    Attributes
    ----------
    index : (n,) int64 ndarray
        Input frame index of each frame of the chunk.
    keep : (n,) bool ndarray
        Frames that passed the cheap empty test.
    det : DataFrame
        Their detections, ``frame`` = row among the kept frames.
    stats : dict
        ``detect_cells``' counters.
    fg : (n, H, W) float32 ndarray or None
        The foreground, while the flow may need it.
    work_s : dict
        Seconds per step (``foreground``, ``empty_test``, ``detect``).
    """

    index: np.ndarray
    keep: np.ndarray
    det: pd.DataFrame
    stats: dict
    fg: np.ndarray | None
    work_s: dict


def chunk_work(ctx: ChunkContext, frames: np.ndarray, index: np.ndarray,
               keep_fg: bool) -> ChunkResult:
    """Foreground, cheap empty test and detections of one chunk (thread-safe).

    Parameters
    ----------
    ctx : ChunkContext
        What is fixed before streaming.
    frames : (n, H, W) ndarray
        The chunk's frames as read.
    index : (n,) int ndarray
        Their input frame indices.
    keep_fg : bool
        Keep the whole foreground for the flow (else only the rows detection reads
        are computed, and none is returned).

    Returns
    -------
    ChunkResult
        With its timings, for the caller to keep.
    """
    from .. import segment

    t0 = time.perf_counter()
    # Once the flow is final only the band of rows the detection reads is needed.
    fg = ctx.background.foreground(frames, int(index[0]),
                                   rows=None if keep_fg else ctx.empty.fg_rows)
    if ctx.mask is not None:
        fg *= ctx.mask
    t1 = time.perf_counter()
    keep = ctx.empty.non_empty(fg)
    t2 = time.perf_counter()
    stats: dict = {}
    # Rows are numbered 0.. and mapped back: skipped frames leave holes.
    det = segment.detect_cells(fg if keep.all() else fg[keep], 0, ctx.channels,
                               segment=ctx.segment, measure=ctx.measure, frame_step=1,
                               noise=ctx.background.noise, um_per_px=ctx.um_per_px,
                               stats=stats, optics=ctx.optics)
    t3 = time.perf_counter()
    return ChunkResult(index, keep, det, stats, fg if keep_fg else None,
                       {"foreground": t1 - t0, "empty_test": t2 - t1, "detect": t3 - t2})


#: How close (px) to the image's extent an outline may come and still be a whole cell.
#: A cell cut by the border is traced to within 0.1 px of the extent (the frame ends
#: where its image goes on); a whole cell whose outline ends 0.7 px or more inside it is
#: traced 0.3 px or more inside (rendered parachutes, blur 0.9-3 px, with and without
#: the halo: tests/test_pipeline_border.py). The old margin of 1 px called cells cut
#: whose outline ended up to 1.2 px inside, and their clusters got no n.
BORDER_MARGIN_PX = 0.2


def touches_border(det: pd.DataFrame, shape, margin_px: float = BORDER_MARGIN_PX) -> np.ndarray:
    """True for detections whose outline reaches the image border (cut by it).

    Parameters
    ----------
    det : DataFrame
        Detections with ``outline`` ((K, 2) x, y in px).
    shape : tuple of int
        ``(H, W)`` of the frames.
    margin_px : float
        Distance from the image's extent (px; the outer edge of the outermost
        pixels) that counts as touching.

    Returns
    -------
    (len(det),) bool ndarray
    """
    h, w = shape
    if len(det) == 0:
        return np.zeros(0, bool)
    outlines = [np.asarray(o, np.float64) for o in det["outline"].to_numpy()]
    sizes = np.array([len(o) for o in outlines])
    xy = np.concatenate(outlines)
    start = np.r_[0, np.cumsum(sizes)[:-1]]
    lo = np.minimum.reduceat(xy, start, axis=0)
    hi = np.maximum.reduceat(xy, start, axis=0)
    return ((lo[:, 0] < margin_px - 0.5) | (lo[:, 1] < margin_px - 0.5)
            | (hi[:, 0] > w - 0.5 - margin_px) | (hi[:, 1] > h - 0.5 - margin_px))
