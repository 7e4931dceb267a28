"""The cheap empty-frame test: frames of a chunk the segmenter would find empty.

A 4x4 block mean cuts white noise 4-fold while a cell (>= ~20 px across) keeps its
contrast, so a frame whose every block over the channels' box stays below the
threshold has nothing the segmenter would keep, and is not segmented at all.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .detect import detection_rows
from .settings import SegmentParams

#: side of the blocks averaged (px)
_EMPTY_BLOCK = 4
#: threshold in block-noise sigmas (the max of ~10^4 noise blocks stays below 4.5)
_EMPTY_SIGMA = 7.0


class EmptyFrameTest:
    """Which frames of a chunk's foreground hold something to segment.

    Parameters
    ----------
    channels : list of Channel or None
        The view's channels (None or empty: the whole frame).
    shape : (H, W)
        The frame's shape.
    params : SegmentParams, optional
        ``crop_to_channels``, ``channel_margin_px`` and ``min_contrast`` are read.

    Attributes
    ----------
    box : (y0, y1, x0, x1)
        Pixel box tested: the channels' walls + 4 px (whole blocks; the whole frame
        without channels or with ``crop_to_channels`` off).
    fg_rows : (first, stop)
        Rows of the foreground that the test and :func:`detect_cells` read (the
        foreground of the other rows need not be computed).
    threshold : float
        The contrast floor (``min_contrast``); the test's threshold is the higher of
        it and ``_EMPTY_SIGMA`` block-noise sigmas, measured per chunk.
    """

    def __init__(self, channels, shape, params: SegmentParams | None = None):
        p = params or SegmentParams()
        h, w = shape
        b = _EMPTY_BLOCK
        y0, y1, x0, x1 = 0, h, 0, w
        if channels and p.crop_to_channels:
            boxes = [_channel_box(c, shape, margin=4.0) for c in channels]
            y0, x0 = min(bx[0] for bx in boxes), min(bx[2] for bx in boxes)
            y1, x1 = max(bx[1] for bx in boxes), max(bx[3] for bx in boxes)
        ny, nx = max((y1 - y0) // b, 1), max((x1 - x0) // b, 1)
        self.box = (y0, min(y0 + ny * b, h), x0, min(x0 + nx * b, w))
        r0, r1 = detection_rows(channels or [], shape, p)
        self.fg_rows = (min(r0, self.box[0]), max(r1, self.box[1]))
        self.threshold = float(p.min_contrast)

    def non_empty(self, fg: np.ndarray) -> np.ndarray:
        """(n,) bool: the frames of ``fg`` with a block above the threshold.

        ``fg`` is a chunk's (n, H, W) float32 foreground (only the rows ``fg_rows``
        are read: the others may be 0).

        The block noise is the robust spread of the block means of every 4th frame
        (the noise of real and rendered frames is not white, so ``noise / 4`` would be
        too optimistic).
        """
        y0, y1, x0, x1 = self.box
        peak, means = _block_means(fg, y0, y1, x0, x1, _EMPTY_BLOCK)
        sample = means[::4].ravel()  # (the median is the costly part)
        centre = np.median(sample)
        spread = 1.4826 * float(np.median(np.abs(sample - centre)))
        return peak > max(self.threshold, _EMPTY_SIGMA * spread)


@njit(cache=True, nogil=True)
def _block_means(fg, y0, y1, x0, x1, b):
    """Per frame: the largest ``b`` x ``b`` block mean in the box, and all block means.

    One pass over the pixels; numpy's reshape-mean over strided axes is ~10x slower.
    """
    n = fg.shape[0]
    ny, nx = max((y1 - y0) // b, 1), max((x1 - x0) // b, 1)
    xe = min(x0 + nx * b, x1)
    peak = np.empty(n, np.float32)
    means = np.empty((n, ny * nx), np.float32)
    rows = np.empty(xe - x0, np.float32)
    scale = np.float32(1.0 / (b * b))
    for i in range(n):
        best = -np.inf
        for by in range(ny):
            rows[:] = 0.0
            for y in range(y0 + by * b, min(y0 + (by + 1) * b, y1)):
                rows += fg[i, y, x0:xe]      # contiguous: vectorised
            for bx in range(nx):
                v = rows[bx * b:(bx + 1) * b].sum() * scale
                means[i, by * nx + bx] = v
                best = max(best, v)
        peak[i] = best
    return peak, means


def _channel_box(ch, shape, margin: float):
    """(y0, y1, x0, x1) pixel box holding a channel's walls, clipped to the frame."""
    h, w = shape
    s = np.array([0.0, ch.length_px, 0.0, ch.length_px])
    o = np.array([-1.0, -1.0, 1.0, 1.0]) * (ch.half_width_px + margin)
    x, y = ch.from_axis(s, o)
    return (int(max(0, np.floor(y.min()))), int(min(h, np.ceil(y.max()) + 1)),
            int(max(0, np.floor(x.min()))), int(min(w, np.ceil(x.max()) + 1)))
