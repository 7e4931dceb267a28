"""Grey-level morphology of the phase path, compiled.

scikit-image gives both (``reconstruction``, ``h_maxima``), and the tests compare
these with it pixel for pixel; they are written here because its versions sort every
pixel (``reconstruction``) or pay ~1 ms of set-up per call (``h_maxima``, called
once per outline the phase path splits), which was half of that path's time
(``benchmarks/phase_morphology_speed.py``).
"""

from __future__ import annotations

import numpy as np
from numba import njit


def fill_basins(img: np.ndarray) -> np.ndarray:
    """Each pixel raised to the lowest level at which it drains to the image border.

    The same result as scikit-image's ``reconstruction(seed, img, method="erosion")``
    with the border's values as the seed, the maximum elsewhere and a 4-connected
    footprint (the tests compare them), by priority flood from the border
    (Barnes, Lehman & Mulla, Comput. Geosci. 62, 117 (2014)), compiled, where
    reconstruction sorts every pixel (with :func:`h_maxima` the phase path runs
    1.4-1.5x faster: ``benchmarks/phase_morphology_speed.py``).

    Parameters
    ----------
    img : (H, W) float ndarray

    Returns
    -------
    (H, W) ndarray of ``img``'s dtype
    """
    img = np.ascontiguousarray(img)
    if img.size == 0:
        return img.copy()
    return _priority_flood(img)


@njit(cache=True, nogil=True)
def _priority_flood(img):
    """:func:`fill_basins` on a non-empty (H, W) array: a min-heap of the open front
    (value, pixel) from the border inwards; a pixel at or below the level it is
    reached from is a pit, filled to that level and taken next from a plain queue."""
    h, w = img.shape
    n = h * w
    flat = img.ravel()
    out = flat.copy()
    closed = np.zeros(n, np.bool_)
    heap_v = np.empty(n, img.dtype)
    heap_i = np.empty(n, np.int64)
    pit = np.empty(n, np.int64)
    size = 0
    for p in range(n):
        r, c = p // w, p % w
        if r == 0 or r == h - 1 or c == 0 or c == w - 1:
            closed[p] = True
            size = _heap_push(heap_v, heap_i, size, flat[p], p)
    head = tail = 0
    while size > 0 or head < tail:
        if head < tail:
            p = pit[head]
            head += 1
        else:
            p = heap_i[0]
            size = _heap_pop(heap_v, heap_i, size)
        level = out[p]
        r, c = p // w, p % w
        for k in range(4):
            if k == 0:
                if r == 0:
                    continue
                q = p - w
            elif k == 1:
                if r == h - 1:
                    continue
                q = p + w
            elif k == 2:
                if c == 0:
                    continue
                q = p - 1
            else:
                if c == w - 1:
                    continue
                q = p + 1
            if closed[q]:
                continue
            closed[q] = True
            if flat[q] <= level:
                out[q] = level
                pit[tail] = q
                tail += 1
            else:
                size = _heap_push(heap_v, heap_i, size, flat[q], q)
    return out.reshape(h, w)


def h_maxima(img: np.ndarray, h: float) -> np.ndarray:
    """The regional maxima of ``img`` that stand at least ``h`` above their saddles.

    scikit-image's ``h_maxima`` on a float image (8-connected), with its
    reconstruction by dilation of ``img - h`` under ``img`` done by a compiled
    priority flood: the same uint8 mask (the tests compare them), without its
    ~1 ms of set-up per call, which the phase path pays per outline it splits
    (a fifth of its time on the four-slits frames).

    Parameters
    ----------
    img : (H, W) float ndarray
    h : float
        > 0.

    Returns
    -------
    (H, W) uint8 ndarray
    """
    img = np.ascontiguousarray(img)
    if img.size == 0 or h > np.ptp(img):
        return np.zeros(img.shape, np.uint8)
    # (as scikit-image: the shift is at least h despite rounding)
    shifted = img - h - 2 * np.finfo(img.dtype).resolution * np.abs(img)
    rec = _reconstruct_by_dilation(shifted.astype(img.dtype), img)
    return ((img - rec) >= h).astype(np.uint8)


@njit(cache=True, nogil=True)
def _reconstruct_by_dilation(marker, mask):
    """Grey-level reconstruction by dilation (8-connected) of ``marker`` under
    ``mask``: Vincent's hybrid algorithm (IEEE Trans. Image Process. 2, 176 (1993)),
    a raster and an anti-raster pass, then a queue of the pixels that can still
    raise a neighbour."""
    h, w = mask.shape
    out = np.minimum(marker, mask)
    for r in range(h):                      # raster: the neighbours before
        for c in range(w):
            v = out[r, c]
            for dr, dc in ((-1, -1), (-1, 0), (-1, 1), (0, -1)):
                rr, cc = r + dr, c + dc
                if 0 <= rr < h and 0 <= cc < w and out[rr, cc] > v:
                    v = out[rr, cc]
            out[r, c] = min(v, mask[r, c])
    n = h * w
    queue = np.empty(n, np.int64)       # a ring: each pixel in it at most once
    queued = np.zeros(n, np.bool_)
    head = count = 0
    for r in range(h - 1, -1, -1):          # anti-raster: the neighbours after
        for c in range(w - 1, -1, -1):
            v = out[r, c]
            for dr, dc in ((1, 1), (1, 0), (1, -1), (0, 1)):
                rr, cc = r + dr, c + dc
                if 0 <= rr < h and 0 <= cc < w and out[rr, cc] > v:
                    v = out[rr, cc]
            v = min(v, mask[r, c])
            out[r, c] = v
            for dr, dc in ((1, 1), (1, 0), (1, -1), (0, 1)):
                rr, cc = r + dr, c + dc
                if (0 <= rr < h and 0 <= cc < w and out[rr, cc] < v
                        and out[rr, cc] < mask[rr, cc]):
                    queue[(head + count) % n] = r * w + c
                    queued[r * w + c] = True
                    count += 1
                    break
    while count > 0:                        # what the passes left: breadth first
        p = queue[head]
        head = (head + 1) % n
        count -= 1
        queued[p] = False
        r, c = p // w, p % w
        v = out[r, c]
        for dr in range(-1, 2):
            for dc in range(-1, 2):
                rr, cc = r + dr, c + dc
                if (dr == 0 and dc == 0) or not (0 <= rr < h and 0 <= cc < w):
                    continue
                if out[rr, cc] < v and mask[rr, cc] != out[rr, cc]:
                    out[rr, cc] = min(v, mask[rr, cc])
                    q = rr * w + cc
                    if not queued[q]:
                        queue[(head + count) % n] = q
                        queued[q] = True
                        count += 1
    return out


@njit(cache=True, nogil=True)
def _heap_push(heap_v, heap_i, size, v, i):
    """Push (v, i) on the binary min-heap of the first ``size`` entries; new size."""
    k = size
    while k > 0:
        parent = (k - 1) // 2
        if heap_v[parent] <= v:
            break
        heap_v[k] = heap_v[parent]
        heap_i[k] = heap_i[parent]
        k = parent
    heap_v[k] = v
    heap_i[k] = i
    return size + 1


@njit(cache=True, nogil=True)
def _heap_pop(heap_v, heap_i, size):
    """Remove the smallest entry (at 0) of the heap of ``size`` entries; new size."""
    size -= 1
    v, i = heap_v[size], heap_i[size]
    k = 0
    while True:
        child = 2 * k + 1
        if child >= size:
            break
        if child + 1 < size and heap_v[child + 1] < heap_v[child]:
            child += 1
        if v <= heap_v[child]:
            break
        heap_v[k] = heap_v[child]
        heap_i[k] = heap_i[child]
        k = child
    heap_v[k] = v
    heap_i[k] = i
    return size
