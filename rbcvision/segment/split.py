"""Splitting an outline of touching cells into one outline per cell.

Adhering cells leave no intensity dip, so the split uses their shape: the union
outline narrows where two cells meet (:mod:`rbcvision.segment.junction` finds where
and the curve of contact), and each piece is traced on the region's crop masked to
its side of the junction curves. The alternative, ``split_method = "watershed"``, is
the textbook distance-transform watershed.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import label, maximum_position

from ..edges import outer_contours
from ..geometry import Channel, edge_distance, on_border, outline_mask, to_axis_nb
from .junction import end_profile, junction, notches, width_profile
from .settings import SegmentParams


class Splitter:
    """Splits outlines of touching cells into one outline per cell, region by region.

    Parameters
    ----------
    params : SegmentParams
        The ``split_*``, ``notch_depth``, ``*_piece_widths`` and ``corner_*`` settings.
    shape : (H, W)
        The frame's shape (outlines cut by its border).

    Notes
    -----
    The notch split remembers, per channel, the last free cup-shaped rear it saw: a
    cluster whose rear is cut off by the border borrows its shape.
    """

    def __init__(self, params: SegmentParams, shape):
        self.p = params
        self.shape = shape
        self._rears = {}  # channel id -> the last free cup-shaped rear split there

    def pieces(self, vals, around, xy, level, ch: Channel, origin):
        """Split an outline at the narrowings of its width profile along ``ch``: the
        pieces, and whether the cuts follow a tilted contact line (a slipper's).

        ``vals`` is the region's crop (zeros outside it), ``around`` the same with the
        pixels around the region as they are (what the outline was traced on).
        """
        if self.p.split_method == "watershed":
            return watershed_pieces(around, xy, level, origin, self.p), False
        su, ou = to_axis_nb(xy, *ch.origin, *ch.direction)
        h, w = self.shape
        border = _ends_on_border(xy, su, h, w) if on_border(xy, w, h) else (False, False)
        cuts = notches(su, ou, self.p.notch_depth, self.p.min_piece_widths, border,
                       self.p.min_border_piece_widths)
        if not cuts:
            return [xy], False
        rear, rear_low = self._rear(su, ou, cuts, border, ch.id)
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
        vals = src * outline_mask(xy - origin, vals.shape)  # this outline only, not its neighbours
        # junction curve: the free rear of the last cell, placed at each junction's
        # corners (the width minimum lies ~1 px behind them: the nose of the cell
        # behind keeps narrowing past the corners of the cell ahead)
        reach = self.p.corner_search_widths * float(np.ptp(ou))
        # a fitted junction leaves the cell ahead at least a piece's length before
        # the next cut (or the outline's end): the leader's nose can match a rear
        _, wid = width_profile(su, ou)
        min_piece = self.p.min_piece_widths * float(wid.max()) if len(wid) else 0.0
        if rear_low:
            ahead = [*cuts[1:], float(su.max())]
            junctions = [junction(su, ou, c, rear, reach, cuts[0], skew, a - min_piece)
                         for c, a in zip(cuts, ahead, strict=True)]
            bound = [c + np.interp(po, offs, depth) for c, offs, depth in junctions]
        else:
            ahead = [-float(su.min()), *(-c for c in cuts[:-1])]
            junctions = [junction(-su, ou, -c, rear, reach, -cuts[-1], skew, a - min_piece)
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
            outs = outer_contours(part, level, self.p.min_area_px, subpixel=self.p.subpixel)
            if outs:
                pieces.append(max(outs, key=lambda o: len(o)) + origin)
        return (pieces, tilted) if len(pieces) > 1 else ([xy], False)


    def _rear(self, su, ou, cuts, border, channel_id):
        """The cluster's rear end profile (:func:`end_profile`) and whether it is the
        low-``s`` end; a free cup-shaped rear is kept for the channel's next clusters.

        The rear end of the cluster is the end that bulges least (a cup or a flat
        rear, not a nose): the channel's direction may not be the flow's yet.
        """
        low = end_profile(su, ou, cuts[0])
        high = end_profile(-su, ou, -cuts[-1])
        rear_low = low[2] <= high[2]
        if border[0] != border[1]:  # one end cut by the border: the other one decides
            rear_low = high[2] > 0 if border[0] else low[2] <= 0
        mid = 0.5 * (float(ou.max()) + float(ou.min()))
        rear = low if rear_low else high
        if border[0] if rear_low else border[1]:
            # the rear is cut off: the last free rear seen in this channel stands in
            # for its shape (no corner refinement: its corners are not in view)
            known = self._rears.get(channel_id)
            rear = (known[0] + mid, known[1], known[2], np.nan, np.nan) if known else rear
        elif rear[2] < 0:
            self._rears[channel_id] = (rear[0] - mid, rear[1], rear[2])
        return rear, rear_low


def watershed_pieces(around, xy, level, origin, p: SegmentParams, *,
                     depth: float | None = None) -> list:
    """Pieces of outline ``xy`` (image px; ``origin`` the crop's corner, ``around`` the
    crop as traced at ``level``) split by a distance-transform watershed (``[xy]`` if it
    has one basin): markers are the maxima of the distance to the edge of the
    outline's pixel mask that stand ``depth`` (default ``notch_depth``: a width dip
    of that much, as the notch method asks) x its largest value above their
    saddles, and each
    basin's pixels, on the crop as traced, give its piece's contour. (OpenCV's and
    scikit-image's pieces: the method a user would otherwise pick, as they would.)"""
    import cv2
    from skimage.morphology import h_maxima
    from skimage.segmentation import watershed

    mask = outline_mask(xy - origin, around.shape).astype(np.uint8)
    dist = edge_distance(mask)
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
    peaks, n = label(h_maxima(dist, (p.notch_depth if depth is None else depth) * dmax))
    if n < 2:
        return [xy]
    # markers closer than a piece's shortest length (min_piece_widths x the widest
    # width) are one cell's: the highest of them stands for it
    spaced = spaced_markers(dist, peaks, n, apart)
    if spaced is None:
        return [xy]
    basins = watershed(-dist, spaced[0], mask=inside)
    pieces = []
    for k in spaced[1]:
        outs = outer_contours(around * (basins == k), level, p.min_area_px, subpixel=p.subpixel)
        if outs:
            pieces.append(max(outs, key=len) + origin)
    return pieces if len(pieces) > 1 else [xy]


def spaced_markers(dist, peaks, n: int, apart: float):
    """The labelled maxima ``peaks`` (1..n) of the distance map ``dist`` at least
    ``apart`` px from every higher one kept (the highest of a close group stands for
    it): the markers with the others set to 0, and the kept labels, highest first;
    None if fewer than two are kept."""
    at = np.array(maximum_position(dist, peaks, np.arange(1, n + 1)))
    keep = []
    for i in np.argsort(-dist[at[:, 0], at[:, 1]], kind="stable"):
        if all(np.hypot(*(at[i] - at[j])) >= apart for j in keep):
            keep.append(i)
    if len(keep) < 2:
        return None
    labels = np.array(keep) + 1
    return np.where(np.isin(peaks, labels), peaks, 0), labels


def _ramp(dist_s, po, offs, depth):
    """1 behind a junction curve ``s = c + depth(offset)`` to 0 ahead of it,
    linear over 2 px across it. ``dist_s`` (2-D) is the axial distance of each
    pixel ahead of the curve, ``po`` its offset; divided by ``sqrt(1 + depth'^2)``
    it is the distance normal to the curve."""
    slope = np.interp(po, offs, np.gradient(depth, offs))
    return np.clip(0.5 - 0.5 * dist_s / np.sqrt(1.0 + slope * slope), 0.0, 1.0)


def _ends_on_border(xy, su, h, w):
    """Whether the low-``s`` and the high-``s`` end of a clipped outline lie on the
    image border (the vertices within 1 px of that end reach the clipping bound)."""
    edge = ((xy[:, 0] <= -0.5 + 1e-6) | (xy[:, 0] >= w - 0.5 - 1e-6)
            | (xy[:, 1] <= -0.5 + 1e-6) | (xy[:, 1] >= h - 0.5 - 1e-6))
    if not edge.any():
        return False, False
    lo, hi = su.min(), su.max()
    return bool(edge[su <= lo + 1.0].any()), bool(edge[su >= hi - 1.0].any())
