"""Sub-pixel iso-contours of small image crops (marching squares, compiled).

``skimage.measure.find_contours`` gives the same contours, but assembles them
in Python (~0.2 ms for a 40 x 40 crop); a cell's outline is needed for every
cell of every frame, so this module does the whole job in one numba kernel
(~20 us). Conventions match skimage's: pixel centres at integers, linear
interpolation of the crossing along each pixel-to-pixel edge (the vertices are
the same); saddles are resolved by the mean of the four corners (skimage joins
the high corners always with ``fully_connected="high"``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# Clockwise order of a square's corners on screen (y down): tl, tr, br, bl; its edges
# top (tl-tr), right (tr-br), bottom (br-bl), left (bl-tl).


@njit(cache=True, nogil=True)
def _edge_point(img, eid, h, w, level):
    if eid < h * w:  # horizontal edge (r, c) - (r, c + 1)
        r, c = eid // w, eid % w
        v0, v1 = img[r, c], img[r, c + 1]
        return c + (level - v0) / (v1 - v0), float(r)
    eid -= h * w  # vertical edge (r, c) - (r + 1, c)
    r, c = eid // w, eid % w
    v0, v1 = img[r, c], img[r + 1, c]
    return float(c), r + (level - v0) / (v1 - v0)


@njit(cache=True, nogil=True)
def _march(img, level):
    """Closed contours of ``img > level``: (n, 2) vertices (x, y) and loop start offsets."""
    h, w = img.shape
    nxt = np.full(2 * h * w, -1, np.int64)
    hi = np.empty(4, np.bool_)
    eids = np.empty(4, np.int64)
    enter = np.empty(4, np.bool_)
    leave = np.empty(4, np.bool_)
    for r in range(h - 1):
        for c in range(w - 1):
            tl, tr = img[r, c], img[r, c + 1]
            br, bl = img[r + 1, c + 1], img[r + 1, c]
            hi[0], hi[1], hi[2], hi[3] = tl > level, tr > level, br > level, bl > level
            n_hi = int(hi[0]) + int(hi[1]) + int(hi[2]) + int(hi[3])
            if n_hi == 0 or n_hi == 4:
                continue
            eids[0] = r * w + c  # top
            eids[1] = h * w + r * w + c + 1  # right
            eids[2] = (r + 1) * w + c  # bottom
            eids[3] = h * w + r * w + c  # left
            for k in range(4):
                a, b = hi[k], hi[(k + 1) % 4]
                enter[k] = (not a) and b
                leave[k] = a and (not b)
            saddle = n_hi == 2 and hi[0] == hi[2]
            centre_hi = saddle and (tl + tr + br + bl) * 0.25 > level
            for k in range(4):
                if not enter[k]:
                    continue
                # the leave that follows clockwise (separate highs), or that precedes
                # it (high corners joined through a high centre)
                for step in range(1, 4):
                    j = (k - step) % 4 if centre_hi else (k + step) % 4
                    if leave[j]:
                        nxt[eids[k]] = eids[j]
                        break
    xy = np.empty((2 * h * w, 2), np.float64)
    starts = np.empty(2 * h * w + 1, np.int64)
    seen = np.zeros(2 * h * w, np.bool_)
    n_pts = 0
    n_loops = 0
    for e0 in range(2 * h * w):
        if nxt[e0] < 0 or seen[e0]:
            continue
        starts[n_loops] = n_pts
        e = e0
        closed = False
        while not seen[e]:
            seen[e] = True
            x, y = _edge_point(img, e, h, w, level)
            xy[n_pts, 0] = x
            xy[n_pts, 1] = y
            n_pts += 1
            e = nxt[e]
            if e < 0:
                break
            if e == e0:
                closed = True
        if closed:
            n_loops += 1
        else:  # open chain (touches the crop border): drop it
            n_pts = starts[n_loops]
    starts[n_loops] = n_pts
    return xy[:n_pts], starts[:n_loops + 1]


@njit(cache=True, nogil=True)
def _loop_stats(xy, starts):
    """Signed shoelace area and vertex mean (x, y) of each loop of :func:`_march`."""
    n = len(starts) - 1
    area = np.zeros(n)
    mean = np.zeros((n, 2))
    for m in range(n):
        a, b = starts[m], starts[m + 1]
        acc = 0.0
        sx = 0.0
        sy = 0.0
        for i in range(a, b):
            j = i + 1 if i + 1 < b else a
            acc += xy[i, 0] * xy[j, 1] - xy[j, 0] * xy[i, 1]
            sx += xy[i, 0]
            sy += xy[i, 1]
        area[m] = 0.5 * acc
        if b > a:
            mean[m, 0] = sx / (b - a)
            mean[m, 1] = sy / (b - a)
    return area, mean


def contour_arrays(img: np.ndarray, level: float):
    """Closed iso-contours of a crop as flat arrays (no per-loop Python objects).

    Returns
    -------
    xy : (N, 2) float64
        Vertices of all loops, one after the other.
    starts : (n + 1,) int64
        Loop ``m`` is ``xy[starts[m]:starts[m + 1]]``.
    area, mean
        As :func:`contour_loops`.
    """
    xy, starts = _march(np.ascontiguousarray(img, dtype=np.float64), float(level))
    area, mean = _loop_stats(xy, starts)
    return xy, starts, area, mean


def contour_loops(img: np.ndarray, level: float):
    """Closed iso-contours of a crop at ``level`` with their areas and vertex means.

    Returns
    -------
    loops : list of (K, 2) float64
        As :func:`find_closed_contours`.
    area : (n,) float64
        Signed shoelace area of each loop (px^2; outer contours are negative: the
        high side is on the left of the walk, y down).
    mean : (n, 2) float64
        Mean vertex ``(x, y)`` of each loop.
    """
    xy, starts, area, mean = contour_arrays(img, level)
    bounds = starts.tolist()
    return [xy[a:b] for a, b in zip(bounds[:-1], bounds[1:], strict=True)], area, mean


def find_closed_contours(img: np.ndarray, level: float) -> list[np.ndarray]:
    """Closed iso-contours of a crop at ``level``.

    Parameters
    ----------
    img : (H, W) ndarray
        Values; pad with a border below ``level`` so that every contour closes
        (open ones are dropped).
    level : float

    Returns
    -------
    list of (K, 2) float64
        ``(x, y)`` (x = column, y = row), no repeated last vertex; the high
        side of each contour is on its left when walked on screen.
    """
    return contour_loops(img, level)[0]


# ---------------------------------------------------------------------------
# Nearly touching cells: the neighbour's blur and halo move the half-contrast edge
# ---------------------------------------------------------------------------
#: signed distances (px) from an edge at which the edge response is tabulated; > 0 inside
EDGE_GRID = np.arange(-8.0, 8.0 + 1e-9, 0.25)


def edge_response(image: np.ndarray, outlines, channels, *, origin=(0, 0),
                  max_cells: int = 40) -> np.ndarray | None:
    """Mean profile across the side edges of isolated cells, in units of their contrast.

    Parameters
    ----------
    image : (H, W) or (n, H, W) float32
        The (smoothed) foreground the outlines were traced on.
    outlines : sequence of (frame_row, (K, 2) outline, Channel)
        Isolated cells (not split, not on the border), image coordinates.
    origin : (x0, y0)
        Position of ``image[..., 0, 0]`` in image coordinates (a crop).

    Returns
    -------
    (len(EDGE_GRID),) float64 or None
        ``E(d)``: 0.5 at the edge (by construction of the outline), ~1 deep
        inside, the halo's dip outside; None without usable cells. The sides of
        a cell (at its centroid, across the axis) are the straightest edges, so
        their profile is the optics' own edge response.
    """
    from scipy.ndimage import map_coordinates

    from .geometry import line_crossings, polygon_centroid

    img = image if image.ndim == 3 else image[None]
    acc = np.zeros_like(EDGE_GRID)
    n = 0
    for row, xy, ch in list(outlines)[:max_cells]:
        cx, cy = polygon_centroid(xy)
        s_c, _ = ch.to_axis(cx, cy)
        su, ou = ch.to_axis(xy[:, 0], xy[:, 1])
        cross = line_crossings(ou, su, float(s_c))  # offsets where the outline meets s = s_c
        if cross.size < 2:
            continue
        for edge, sign in ((cross.max(), 1.0), (cross.min(), -1.0)):
            off = edge - sign * EDGE_GRID
            x, y = ch.from_axis(np.full_like(off, s_c), off)
            v = map_coordinates(img[row], [y - origin[1], x - origin[0]], order=1,
                                mode="nearest")
            inside = v[EDGE_GRID >= 4.0]
            c = float(np.median(inside)) if inside.size else 0.0
            if c > 0:
                acc += v / c
                n += 1
    return acc / n if n >= 4 else None


def kernel_from_response(response: np.ndarray, *, inside_max: float = 8.0):
    """The optics' 2D point spread (halo included) as a sum of Gaussians.

    The derivative of the edge response is the line spread function; fitted by
    Gaussians of fixed widths (least squares, signed weights: the halo is a
    negative lobe), it gives the 2D kernel with the same weights, since a 2D
    Gaussian projects onto a line as the 1D Gaussian of the same width.

    Parameters
    ----------
    response : (len(EDGE_GRID),) ndarray
        From :func:`edge_response`.
    inside_max : float
        Distance inside the edge (px) up to which the measured response is used.

    Returns
    -------
    sigmas, weights : (m,) ndarray
    """
    lsf = np.gradient(response, EDGE_GRID)
    # Deeper than ``inside_max`` (about half a cell's width) the profile meets the
    # cell's other side: there the kernel's symmetry gives it from the outside.
    deep = inside_max < EDGE_GRID
    lsf[deep] = np.interp(-EDGE_GRID[deep], EDGE_GRID, lsf)
    sigmas = np.array([0.6, 1.0, 1.6, 2.6, 4.0])
    basis = np.exp(-0.5 * (EDGE_GRID[:, None] / sigmas[None]) ** 2) / (
        np.sqrt(2 * np.pi) * sigmas[None])
    weights, *_ = np.linalg.lstsq(basis, lsf, rcond=None)
    return sigmas, weights


def coverage(xy: np.ndarray, shape, *, supersample: int = 4) -> np.ndarray:
    """Area fraction (float32) of each pixel of a crop inside the outline ``xy`` (crop px)."""
    import cv2

    ss = supersample
    out = np.zeros(shape, np.float32)
    # only the outline's box is rasterised: with an integer factor INTER_AREA is the
    # mean of each pixel's ss x ss block, and a shift by whole pixels moves the
    # fixed-point polygon exactly, so the box gives the whole crop's values
    c0, c1, r0, r1, pts = _fixed_point(xy, shape[0], shape[1], ss)
    if c1 <= c0 or r1 <= r0:
        return out
    big = np.zeros(((r1 - r0) * ss, (c1 - c0) * ss), np.uint8)
    cv2.fillPoly(big, [pts], 255, lineType=cv2.LINE_8, shift=4)
    small = cv2.resize(big, (c1 - c0, r1 - r0), interpolation=cv2.INTER_AREA)
    out[r0:r1, c0:c1] = small * np.float32(1 / 255)
    return out


@njit(cache=True, nogil=True)
def outline_box(xy):
    """Smallest and largest x and y of an outline: ``(x_min, x_max, y_min, y_max)``."""
    x0, x1, y0, y1 = np.inf, -np.inf, np.inf, -np.inf
    for i in range(len(xy)):
        x0, x1 = min(x0, xy[i, 0]), max(x1, xy[i, 0])
        y0, y1 = min(y0, xy[i, 1]), max(y1, xy[i, 1])
    return x0, x1, y0, y1


@njit(cache=True, nogil=True)
def _fixed_point(xy, h, w, ss):
    """The pixel box of ``xy`` in an (h, w) crop (a pixel's margin; clipped) and the
    outline in OpenCV's 4-bit fixed point on the box's ``ss``-times finer grid."""
    x0, x1, y0, y1 = outline_box(xy)
    c0, r0 = max(int(math.floor(x0)) - 1, 0), max(int(math.floor(y0)) - 1, 0)
    c1, r1 = min(int(math.ceil(x1)) + 2, w), min(int(math.ceil(y1)) + 2, h)
    pts = np.empty((len(xy), 2), np.int32)
    for i in range(len(xy)):
        pts[i, 0] = np.round(((xy[i, 0] - c0 + 0.5) * ss - 0.5) * 16)
        pts[i, 1] = np.round(((xy[i, 1] - r0 + 0.5) * ss - 0.5) * 16)
    return c0, c1, r0, r1, pts


def blurred(cov: np.ndarray, sigmas, weights) -> np.ndarray:
    """``cov`` seen through the kernel of :func:`kernel_from_response`.

    ``cov`` is ``(H, W)`` float32, or an ``(H, W, n)`` stack of ``n`` images
    blurred channel by channel in one OpenCV call per Gaussian.
    """
    import cv2

    out = np.zeros_like(cov)
    tmp = np.empty_like(cov)
    for sg, wt in zip(sigmas, weights, strict=True):
        if abs(wt) > 1e-4:   # (OpenCV's in-place scaleAdd: no numpy temporaries)
            cv2.GaussianBlur(cov, (0, 0), sigmaX=float(sg), dst=tmp,
                             borderType=cv2.BORDER_CONSTANT)
            cv2.scaleAdd(tmp, float(wt), out, dst=out)
    return out

