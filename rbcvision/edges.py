"""Sub-pixel iso-contours of small image crops (marching squares, compiled).

``skimage.measure.find_contours`` gives the same contours, but assembles them
in Python (~0.2 ms for a 40 x 40 crop); a cell's outline is needed for every
cell of every frame, so this module does the whole job in one numba kernel
(~20 us). Conventions match skimage's: pixel centres at integers, linear
interpolation of the crossing along each pixel-to-pixel edge (the vertices are
the same); saddles are resolved by the mean of the four corners (skimage joins
the high corners always with ``fully_connected="high"``).

Also the optics' model that the segmentation fits outlines through: the kernel
measured on whole cells (:func:`kernel_from_cells`), outline coverage
(:func:`coverage`), predicted images (:func:`blurred`) and the step that moves an
outline until its predicted image's contour lies on the frame's (:func:`fit_step`).
"""

from __future__ import annotations

import functools
import math

import numpy as np
from numba import njit

from .selection import median_inplace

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
    # (filled in a loop: np.full and np.zeros are compilations of their own)
    nxt = np.empty(2 * h * w, np.int64)
    seen = np.empty(2 * h * w, np.bool_)
    for e in range(2 * h * w):
        nxt[e] = -1
        seen[e] = False
    hi = np.empty(4, np.bool_)
    eids = np.empty(4, np.int64)
    enter = np.empty(4, np.bool_)
    leave = np.empty(4, np.bool_)
    for r in range(h - 1):
        for c in range(w - 1):
            tl, tr = img[r, c], img[r, c + 1]
            br, bl = img[r + 1, c + 1], img[r + 1, c]
            hi[0], hi[1], hi[2], hi[3] = tl > level, tr > level, br > level, bl > level
            n_hi = 0   # (a loop: int() of a bool is one more compilation)
            for k in range(4):
                if hi[k]:
                    n_hi += 1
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
    xy = np.empty((2 * h * w, 2))
    starts = np.empty(2 * h * w + 1, np.int64)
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
    area = np.empty(n)
    mean = np.empty((n, 2))   # (every element set below: np.zeros is one more compilation)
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
        else:
            mean[m, 0] = mean[m, 1] = 0.0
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


def outer_contours(vals, level, min_area, *, subpixel=True, areas=False):
    """Outer contours ``(K, 2)`` of ``x, y`` (crop coordinates) around values > level,
    of at least ``min_area`` px^2 (and, with ``areas``, the list of their areas).

    ``subpixel`` False: the contours of the pixel mask ``vals > level`` instead.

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


# ---------------------------------------------------------------------------
# The optics' kernel and predicted images of outlines (deblending, the outline fit)
# ---------------------------------------------------------------------------
#: widths (px) of the Gaussians whose signed sum is the optics' kernel
KERNEL_SIGMAS = (0.6, 1.0, 1.6, 2.6, 4.0)


def kernel_from_cells(image: np.ndarray, groups, *, origin=(0, 0), margin: int = 8,
                      max_cells: int = 40, sigmas=KERNEL_SIGMAS):
    """The optics' 2D point spread (halo included) fitted to whole cells.

    Each cell's image is modelled as its contrast times its outline's coverage
    through a sum of Gaussians of fixed widths; the signed weights (the halo is a
    negative lobe) solve one linear least-squares problem over the pixels around
    the cells (a group of close cells is fitted as the sum of its cells' images).
    Fitting whole cells, not an edge profile, makes the model right where it
    matters: at the ends, curved and thin parts included (the predicted contour
    within ~0.02 px of the frame's on synthetic cells; a side profile's fit is off
    by ~0.1 px at the front).

    Parameters
    ----------
    image : (H, W) or (n, H, W) float32
        The (smoothed) foreground the outlines were traced on.
    groups : sequence of (frame_row, list of (K, 2) outlines)
        Whole cells (not cut, not on the border), image coordinates, alone or with
        their close neighbours (``frame_row`` indexes ``image``).
    origin : (x0, y0)
        Position of ``image[..., 0, 0]`` in image coordinates (a crop).
    margin : int
        Pixels around each group's box that take part (the halo's reach).
    max_cells : int
        Groups are used until they hold this many cells.

    Returns
    -------
    sigmas, weights : (m,) ndarray, or None without usable cells
        The kernel in units of each cell's interior contrast (the median of its
        coverage core, :func:`cell_contrast`).
    """
    img = image if image.ndim == 3 else image[None]
    sig = np.asarray(sigmas, float)
    # normal equations, summed group by group: 5 x 5, whatever the number of pixels
    ata, atb, used = np.zeros((len(sig), len(sig))), np.zeros(len(sig)), 0
    for k, outlines in groups:
        if used >= max_cells:
            break
        xy = [np.asarray(o, float) - origin for o in outlines]
        corner, crop = _group_crop(img[k], xy, margin)
        if crop is None:
            continue
        covs = [coverage(o - corner, crop.shape) for o in xy]
        contrast = [cell_contrast(crop, cov) for cov in covs]
        if not min(contrast) > 0:
            continue
        cov = covs[0] * np.float32(contrast[0])
        for c, more in zip(contrast[1:], covs[1:], strict=True):
            cov += more * np.float32(c)  # (the blur is linear: one basis per group)
        basis = np.stack([_gauss(cov, sg).ravel() for sg in sig], 1).astype(np.float64)
        ata += basis.T @ basis
        atb += basis.T @ crop.ravel().astype(np.float64)
        used += len(xy)
    if used < 2:
        return None
    return sig, np.linalg.lstsq(ata, atb, rcond=None)[0]


def _group_crop(img, outlines, margin):
    """The corner ``(x0, y0)`` and the crop of ``img`` round the outlines' joint box
    plus ``margin``; crop None where that box leaves the image."""
    boxes = np.array([outline_box(o) for o in outlines])
    c0 = int(math.floor(boxes[:, 0].min())) - margin
    r0 = int(math.floor(boxes[:, 2].min())) - margin
    c1 = int(math.ceil(boxes[:, 1].max())) + margin + 1
    r1 = int(math.ceil(boxes[:, 3].max())) + margin + 1
    if c0 < 0 or r0 < 0 or c1 > img.shape[1] or r1 > img.shape[0]:
        return (c0, r0), None
    return (c0, r0), img[r0:r1, c0:c1]


@njit(cache=True, nogil=True)
def cell_contrast(crop: np.ndarray, cov: np.ndarray) -> float:
    """Median of ``crop`` over the pixels 3 px or more (chessboard) inside coverage
    ``cov`` (0 if none), or over the fully covered ones for cells too thin for that
    core. Compiled: a 7 x 7 erosion and a median per cell of every frame."""
    h, w = cov.shape
    # (element tests and a filling loop, not an array expression and np.zeros:
    # each of those is compiled as a kernel of its own on a first run)
    rows = np.empty((h, w), np.bool_)
    for r in range(h):
        run = 0
        for c in range(w):
            rows[r, c] = False
        for c in range(w):  # rows[r, c]: the 7 pixels centred on c are all full
            run = run + 1 if cov[r, c] > 0.99 else 0
            if run >= 7:
                rows[r, c - 3] = True
    # (float64 scratch: the selection kernels are compiled for float64 buffers only;
    # the float32 median rounded back below is the same value)
    vals = np.empty(h * w)
    # (counts start as np.int64: from a literal 0 numba would type the median's call
    # with that constant first and compile it once more)
    n = np.int64(0)
    for c in range(w):
        run = 0
        for r in range(h):
            run = run + 1 if rows[r, c] else 0
            if run >= 7:
                vals[n] = np.float32(crop[r - 3, c])
                n += 1
    if n < 5:
        n = np.int64(0)
        for r in range(h):
            for c in range(w):
                if cov[r, c] > 0.99:
                    vals[n] = np.float32(crop[r, c])
                    n += 1
    return float(np.float32(median_inplace(vals, n))) if n else 0.0


def _gauss(img, sigma):
    import cv2

    return cv2.GaussianBlur(img, (0, 0), sigmaX=float(sigma), borderType=cv2.BORDER_CONSTANT)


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
    outline in OpenCV's 4-bit fixed point on the box's ``ss``-times finer grid.

    ``cv2.fillPoly`` fills every sub-pixel its edges touch, which grows a shape by
    about half a sub-pixel, so each vertex is moved that far inwards along its
    normal first (as the renderer does: :func:`rbcvision.render.optics.rasterise`).
    """
    x0, x1, y0, y1 = outline_box(xy)
    # (math.floor and math.ceil give ints in numba; np.rint below is np.round of a
    # float, without the compilation of np.round's own code)
    c0, r0 = max(math.floor(x0) - 1, 0), max(math.floor(y0) - 1, 0)
    c1, r1 = min(math.ceil(x1) + 2, w), min(math.ceil(y1) + 2, h)
    k = len(xy)
    a2 = 0.0
    for i in range(k):
        a2 += xy[i - 1, 0] * xy[i, 1] - xy[i, 0] * xy[i - 1, 1]
    inset = (0.5 / ss) if a2 > 0 else (-0.5 / ss)
    pts = np.empty((k, 2), np.int32)
    for i in range(k):
        tx, ty = xy[(i + 1) % k, 0] - xy[i - 1, 0], xy[(i + 1) % k, 1] - xy[i - 1, 1]
        norm = max(math.hypot(tx, ty), 1e-12)
        # (-ty, tx) is the left of the walking direction: inside when counter-clockwise
        x = xy[i, 0] - inset * ty / norm
        y = xy[i, 1] + inset * tx / norm
        pts[i, 0] = np.rint(((x - c0 + 0.5) * ss - 0.5) * 16)
        pts[i, 1] = np.rint(((y - r0 + 0.5) * ss - 0.5) * 16)
    return c0, c1, r0, r1, pts


def blurred(cov: np.ndarray, sigmas, weights) -> np.ndarray:
    """``cov`` seen through the kernel of :func:`kernel_from_cells` (zero outside).

    ``cov`` is ``(H, W)`` float32, or an ``(H, W, n)`` stack of ``n`` images
    blurred one by one. The kernel's Gaussians are summed in Fourier space (one
    transform pair whatever their number: ~2.5x faster than one blur per
    Gaussian on a cell's crop); the crop is zero-padded so nothing wraps round.
    """
    import cv2

    if cov.ndim == 3:
        out = np.empty_like(cov)
        for i in range(cov.shape[2]):
            out[..., i] = blurred(np.ascontiguousarray(cov[..., i]), sigmas, weights)
        return out
    h, w = cov.shape
    ph, pw = cv2.getOptimalDFTSize(h + _WRAP_PAD), cv2.getOptimalDFTSize(w + _WRAP_PAD)
    pad = np.zeros((ph, pw), np.float32)
    pad[:h, :w] = cov
    spec = _spectrum((ph, pw), tuple(map(float, sigmas)), tuple(map(float, weights)))
    out = cv2.idft(cv2.mulSpectrums(cv2.dft(pad, nonzeroRows=h), spec, 0),
                   flags=cv2.DFT_SCALE | cv2.DFT_REAL_OUTPUT)
    return out[:h, :w]


#: zeros added to a crop's sides before its transform (the crops of cells already
#: hold >= 8 px of zeros round the outline; the kernel's widest Gaussian is 4 px)
_WRAP_PAD = 8


@functools.lru_cache(maxsize=256)
def _spectrum(shape, sigmas, weights):
    """The kernel on a periodic grid of ``shape`` (each Gaussian sampled and summed
    to 1, as OpenCV's are), transformed (OpenCV's packed real layout)."""
    import cv2

    ph, pw = shape
    yy = np.fft.fftfreq(ph) * ph
    xx = np.fft.fftfreq(pw) * pw
    ker = np.zeros(shape)
    for sg, wt in zip(sigmas, weights, strict=True):
        gy, gx = np.exp(-0.5 * (yy / sg) ** 2), np.exp(-0.5 * (xx / sg) ** 2)
        ker += wt * np.outer(gy / gy.sum(), gx / gx.sum())
    return cv2.dft(ker.astype(np.float32))


# ---------------------------------------------------------------------------
# The outline fit: move an outline until its predicted image's contour is the frame's
# ---------------------------------------------------------------------------
#: how far (px) from a vertex the outline fit looks for the contours along its normal,
#: and the most it moves a vertex in one step
_FIT_REACH, _FIT_MOST = 3.0, 1.5
#: segments either side of the last hit searched first
_FIT_WINDOW = 6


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
    # (np.int64: a literal 0 would compile _ray_hit once more, for the constant)
    return _ray_hit(px, py, nx, ny, poly, reach, np.int64(0), len(poly))


@njit(cache=True, nogil=True)
def fit_step(outline, data, model):
    """One step of the outline fit: each vertex moves along its normal by the distance
    from the model's contour to the frame's (both traced at the same level).

    ``outline``, ``data`` and ``model`` are closed ``(K, 2)`` float64 polygons in one
    crop's px: the current outline, the frame's contour and its predicted image's.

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
    move = np.empty(k)   # (each set in the loop: np.zeros is one more compilation)
    last_d = last_m = np.int64(-1)   # (not a literal: see _hit_along)
    for i in range(k):
        move[i] = 0.0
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
    out = np.empty((k, 2))
    for i in range(k):
        dm = 0.25 * move[i - 1] + 0.5 * move[i] + 0.25 * move[(i + 1) % k]
        out[i, 0] = outline[i, 0] + dm * nrm[i, 0]
        out[i, 1] = outline[i, 1] + dm * nrm[i, 1]
    return out
