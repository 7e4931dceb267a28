"""The cheap empty-frame test: frames with nothing the segmenter would keep are skipped.

A 4x4 block mean cuts white noise 4-fold while a cell (>= ~20 px across) keeps
its contrast, so a frame whose every block over the channels' box stays below
the threshold has no cell. The threshold is the segmenter's contrast floor, or
``_EMPTY_SIGMA`` block-noise sigmas if higher, with the block noise measured
per chunk (robust spread of the block means: the noise of real and rendered
frames is not white, so ``noise / 4`` would be too optimistic).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

# Side of the blocks averaged (px), and the threshold in block-noise sigmas (the
# max of ~10^4 noise blocks stays below 4.5).
_EMPTY_BLOCK = 4
_EMPTY_SIGMA = 7.0


@dataclass(frozen=True)
class EmptyTest:
    """Where and against what the blocks are tested; :meth:`of` builds it.

    Attributes
    ----------
    box : tuple of int
        ``(y0, y1, x0, x1)`` pixel box of whole blocks over the channels.
    fg_rows : tuple of int
        ``(r0, r1)`` rows of the foreground the detection and this test read.
    threshold : float
        The segmenter's contrast floor (contrast units).
    """

    box: tuple[int, int, int, int]
    fg_rows: tuple[int, int]
    threshold: float

    @classmethod
    def of(cls, channels, shape: tuple[int, int], segment) -> EmptyTest:
        """The test for frames of ``shape`` with these channels and segmentation settings.

        Parameters
        ----------
        channels : sequence of Channel
            The channels as found (the box holds their walls when
            ``segment.crop_to_channels``).
        shape : tuple of int
            ``(H, W)`` of the frames.
        segment : SegmentParams
            ``crop_to_channels`` and ``min_contrast``; the rows the detection reads.

        Returns
        -------
        EmptyTest
        """
        from ..segment import detection_rows

        h, w = shape
        b = _EMPTY_BLOCK
        y0, y1, x0, x1 = 0, h, 0, w
        if channels and segment.crop_to_channels:
            boxes = [_channel_box(c, shape, margin=4.0) for c in channels]
            y0, x0 = min(bx[0] for bx in boxes), min(bx[2] for bx in boxes)
            y1, x1 = max(bx[1] for bx in boxes), max(bx[3] for bx in boxes)
        ny, nx = max((y1 - y0) // b, 1), max((x1 - x0) // b, 1)
        box = (y0, min(y0 + ny * b, h), x0, min(x0 + nx * b, w))
        r0, r1 = detection_rows(channels, shape, segment)
        return cls(box, (min(r0, box[0]), max(r1, box[1])),
                   float(getattr(segment, "min_contrast", 0.02)))

    def non_empty(self, fg: np.ndarray) -> np.ndarray:
        """``(n,)`` bool: which frames of the ``(n, H, W)`` foreground may hold a cell."""
        y0, y1, x0, x1 = self.box
        peak, means = _block_means(fg, y0, y1, x0, x1, _EMPTY_BLOCK)
        # Block noise from every 4th frame (the median is the costly part).
        sample = means[::4].ravel()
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
