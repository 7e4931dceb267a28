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

import numpy as np
from numba import njit

# Clockwise order of a square's corners on screen (y down): tl, tr, br, bl; its edges
# top (tl-tr), right (tr-br), bottom (br-bl), left (bl-tl).


@njit(cache=True)
def _edge_point(img, eid, h, w, level):
    if eid < h * w:  # horizontal edge (r, c) - (r, c + 1)
        r, c = eid // w, eid % w
        v0, v1 = img[r, c], img[r, c + 1]
        return c + (level - v0) / (v1 - v0), float(r)
    eid -= h * w  # vertical edge (r, c) - (r + 1, c)
    r, c = eid // w, eid % w
    v0, v1 = img[r, c], img[r + 1, c]
    return float(c), r + (level - v0) / (v1 - v0)


@njit(cache=True)
def _march(img, level):
    """Closed contours of ``img > level``: flat (x, y) arrays and loop start offsets."""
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
    xs = np.empty(2 * h * w, np.float64)
    ys = np.empty(2 * h * w, np.float64)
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
            xs[n_pts] = x
            ys[n_pts] = y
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
    return xs[:n_pts], ys[:n_pts], starts[:n_loops + 1]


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
    xs, ys, starts = _march(np.ascontiguousarray(img, dtype=np.float64), float(level))
    xy = np.stack([xs, ys], axis=1)
    return [xy[a:b] for a, b in zip(starts[:-1], starts[1:], strict=True)]
