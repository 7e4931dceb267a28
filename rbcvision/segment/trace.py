"""Tracing a labelled region: its cells' sub-pixel outlines at half their contrast.

Per region: the interior contrast (median over the pixels ``core_px`` inside it), the
outline at ``edge_level`` of it (marching squares, :mod:`rbcvision.edges`), ring-shaped
cells filled, the outline split into touching cells (:mod:`rbcvision.segment.split`)
and each piece measured (:func:`rbcvision.measure.measure_cell`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from scipy.ndimage import binary_fill_holes

from ..edges import outer_contours
from ..geometry import densify, on_border, outline_area, shift_clip
from ..measure import MeasureParams, measure_cell
from ..selection import select_kth
from .candidate import Candidate
from .settings import SegmentParams
from .split import Splitter, watershed_pieces

#: cells per chunk whose edge widths are measured (their median is what is used;
#: measuring every cell costs ~8 % of the detection)
_EDGE_CELLS = 40
#: outside the channels, a saddle of the distance to the edge this fraction of its
#: largest value below both maxima separates two cells (a crescent's bumps are
#: shallower; two touching discs' saddle lies >= 0.3 radius lower unless they overlap
#: by over a third of their diameter)
_FREE_SPLIT_DEPTH = 0.14
#: ... and only an outline whose convex hull is less than this many times its area
#: (two touching discs: 1.14; a ring cell's dark crescent: more)
_SOLID_HULL = 1.25


class RegionTracer:
    """Outlines of the cells of each labelled region of a chunk, in turn.

    Parameters
    ----------
    params, measure : SegmentParams, MeasureParams
        The segmentation's and the measurement's settings.
    channels : list of Channel
        Channels of the view (may be empty).
    shape : (H, W)
        The frame's shape.
    corner : (y0, x0)
        Image position of the crop's first pixel.
    split_free : bool
        Split touching cells outside every channel here (False: the caller does, as
        the phase optics' path does once its outlines are moved inward).

    Attributes
    ----------
    contrast_seen : list of float
        Interior contrasts of the regions with a core, in order.
    edges_seen : list of float
        Edge widths (px, :func:`edge_width_px`) of the first ``_EDGE_CELLS`` whole
        absorbing cells.
    """

    def __init__(self, params: SegmentParams, measure: MeasureParams, channels, shape, corner,
                 *, split_free: bool = True):
        self.p = params
        self.split_free = split_free
        self.m = measure
        self.channels = channels
        self.shape = shape
        self.y0, self.x0 = corner
        self.contrast_seen = []  # interior contrasts of regions with a core
        self.edges_seen = []  # their edge widths (px; whole absorbing cells only)
        self.splitter = Splitter(params, shape)

    def cells_of(self, img, lab_img, lab, sl, *, row: int, frame: int,
                 blob: int) -> list[Candidate]:
        """The cells (split, measured) of region ``lab`` of ``lab_img`` in box ``sl``
        of frame ``img`` (the chunk's row ``row``, input frame ``frame``), as
        :class:`Candidate` of region number ``blob``."""
        pad = 2
        ys, xs = sl
        hh, ww = ys.stop - ys.start, xs.stop - xs.start
        vals = _region_crop(img, lab_img, lab, ys.start, xs.start, hh, ww, pad)
        interior, c = self._contrast(vals, img, lab_img, lab, ys.start, xs.start, pad)
        level = self.p.edge_level * c
        ox, oy = xs.start - pad + self.x0, ys.start - pad + self.y0
        # traced with the pixels around the region (below the threshold) as they are:
        # zeros there would pull the contour in where the edge is steep (~0.1 px)
        around = _open_crop(img, lab_img, lab, ys.start, xs.start, hh, ww, pad)
        vals, outlines, areas, ringlike = self._outlines(vals, around, level)
        h, w = self.shape
        found = []
        placed = [shift_clip(xy, ox, oy, w, h) for xy in outlines]
        if interior > 0 and not ringlike and outlines and len(self.edges_seen) < _EDGE_CELLS \
                and not any(on_border(xy, w, h) for xy in placed):
            self.edges_seen.append(edge_width_px(around, c, outlines))
        for xy in placed:
            # a cell cut by the border ends at the image edge, not in the zero padding
            ch = _assign_channel(xy, self.channels, self.p.channel_margin_px,
                                 (ox + 0.5 * (ww + 2 * pad - 1), oy + 0.5 * (hh + 2 * pad - 1)))
            pieces, tilted = [xy], False
            if self.p.split and ch is not None:
                pieces, tilted = self.splitter.pieces(vals, vals if ringlike else around, xy,
                                                      level, ch, (ox, oy))
            elif self.p.split and self.split_free and not ringlike and _solid(xy):
                # outside every channel no axis orders the cells: touching ones are
                # split where the distance to their union's edge has a saddle (not a
                # crescent, whose bumps would cut one cell into pieces)
                pieces = watershed_pieces(vals if ringlike else around, xy, level, (ox, oy),
                                          self.p, depth=_FREE_SPLIT_DEPTH)
            found.append((ch, pieces, tilted))
        if len(found) > 1:
            # specks beside a cell (a ring cell's dark spot) are not cells; "small"
            # is against the largest cell, not the largest outline: a cell that only
            # touches a rouleau at the detection threshold is a quarter of its area
            big = max(outline_area(q) for _, pieces, _ in found for q in pieces)
            found = [f for f, a in zip(found, areas, strict=True)
                     if a >= self.p.min_area_fraction * big]
        return [Candidate(outline=piece, measures=measure_cell(piece, ch, params=self.m),
                          channel=-1 if ch is None else ch.id, row=row, frame=frame,
                          blob=blob, cut=len(pieces) > 1, tilted=tilted,
                          border=bool(on_border(piece, w, h)), ring=ringlike, level=level)
                for ch, pieces, tilted in found for piece in pieces]

    def _contrast(self, vals, img, lab_img, lab, y0, x0, pad):
        """The region's interior contrast (:func:`_interior_contrast`, NaN or <= 0 if it
        has no core) and the contrast its outline is traced at."""
        interior = _interior_contrast(vals, self.p.core_px)
        if interior > 0:
            c = float(interior)
            self.contrast_seen.append(c)
        elif self.contrast_seen:
            c = float(np.median(self.contrast_seen[-50:]))
        else:  # small and first: its brightest pixels are the closest to the interior
            hh, ww = vals.shape[0] - 2 * pad, vals.shape[1] - 2 * pad
            inner = vals[_region_crop(np.ones_like(img), lab_img, lab, y0, x0, hh, ww,
                                      pad) > 0]
            c = float(np.partition(inner, int(0.9 * (inner.size - 1)))[int(0.9 * (inner.size - 1))])
        return interior, c

    def _outlines(self, vals, around, level):
        """The region's outer outlines at ``level`` (crop px) and their areas, ring cells
        filled: ``(vals, outlines, areas, ringlike)``, ``vals`` with a ring's inside
        raised above the level."""
        outlines, areas = outer_contours(around, level, self.p.min_area_px,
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
                outlines, areas = outer_contours(vals, level, self.p.min_area_px,
                                                 subpixel=self.p.subpixel, areas=True)
            else:  # a rim pale below the threshold: only its crescent shows
                outlines = [self._unwrap(o) for o in outlines]
                areas = [outline_area(o) for o in outlines]
        return vals, outlines, areas, ringlike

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
        cover = sum(outline_area(o) for o in outlines) / n_filled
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
        if outline_area(hull) < self.p.crescent_hull_ratio * outline_area(xy):
            return xy
        # one crescent has one deep pocket; touching cells' crescents joined have more
        try:
            defects = cv2.convexityDefects(pts, np.sort(idx, axis=0))
        except cv2.error:  # a degenerate polygon (repeated points after rounding)
            return xy
        depth = np.zeros(0) if defects is None else defects.reshape(-1, 4)[:, 3] / 1024.0
        deep = int(np.count_nonzero(depth >= 0.15 * math.sqrt(outline_area(hull))))
        if deep != 1:
            return xy
        return densify(hull, 1.0)


def _solid(xy: np.ndarray) -> bool:
    """Whether an outline's convex hull is under ``_SOLID_HULL`` times its area."""
    import cv2

    area = outline_area(xy)
    hull = cv2.convexHull(xy.astype(np.float32))
    return area > 0 and cv2.contourArea(hull) < _SOLID_HULL * area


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
def _core_median(vals, dist, core_px):
    """Upper median of ``vals`` over pixels with ``dist >= core_px`` (NaN if < 5)."""
    v, d = vals.ravel(), dist.ravel()
    n = np.int64(0)   # (a literal 0 would compile select_kth once more, for it)
    for i in range(len(v)):
        n += d[i] >= core_px
    if n < 5:
        return np.nan
    core = np.empty(n)   # (float64: the one buffer dtype the selection kernels are compiled for)
    k = 0
    for i in range(len(v)):
        if d[i] >= core_px:
            core[k] = v[i]
            k += 1
    return select_kth(core, n, n // 2)   # (a selection, not a sort: 2x faster)


@njit(cache=True, nogil=True)
def _region_crop(img, labels, lab, y0, x0, hh, ww, pad):
    """Values (float32) of region ``lab`` in its box, zero elsewhere, padded by ``pad``."""
    out = np.empty((hh + 2 * pad, ww + 2 * pad), np.float32)
    for r in range(out.shape[0]):   # (zeroed in a loop: np.zeros is one more compilation)
        for c in range(out.shape[1]):
            out[r, c] = 0.0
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
    out = np.empty((hh + 2 * pad, ww + 2 * pad), np.float32)
    for r in range(out.shape[0]):   # (as in _region_crop)
        for c in range(out.shape[1]):
            out[r, c] = 0.0
    for r in range(max(y0 - pad, 0), min(y0 + hh + pad, h)):
        for c in range(max(x0 - pad, 0), min(x0 + ww + pad, w)):
            if labels[r, c] == lab or labels[r, c] == 0:
                out[r - y0 + pad, c - x0 + pad] = img[r, c]
    return out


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
