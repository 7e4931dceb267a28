"""Channel frames of reference and outline geometry shared by every stage.

The measurement stages and the renderer of synthetic frames both describe
cells by closed outlines in image coordinates and measure them in a channel's
frame of reference; sharing this module keeps the truth and the measurement
on one convention.

Conventions
-----------
Image coordinates: ``x`` = column, ``y`` = row, pixel centres at integers, so
the image spans ``[-0.5, W - 0.5] x [-0.5, H - 0.5]``.
Channel coordinates: ``s`` along the axis, increasing downstream, 0 where the
axis enters the view at its upstream border; ``offset`` across it, positive to
the left of an observer looking downstream *on screen* (image y points down, so
for flow to the right, positive offset is up, towards smaller y).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numba import njit


@dataclass(frozen=True)
class Channel:
    """A straight channel in the view.

    Parameters
    ----------
    id : int
        Channel number, 0-based, in order across the view.
    origin : tuple of float
        ``(x, y)`` in pixels of the axis point where ``s = 0``.
    direction : tuple of float
        Unit vector ``(dx, dy)`` pointing downstream.
    half_width_px : float
        Half the distance between the walls (inner edges).
    length_px : float
        Length of the axis inside the view.
    """

    id: int
    origin: tuple[float, float]
    direction: tuple[float, float]
    half_width_px: float
    length_px: float

    def __post_init__(self):
        dx, dy = self.direction
        norm = math.hypot(dx, dy)
        if norm == 0:
            raise ValueError("channel direction must be non-zero")
        object.__setattr__(self, "direction", (dx / norm, dy / norm))
        object.__setattr__(self, "origin", (float(self.origin[0]), float(self.origin[1])))

    @property
    def normal(self) -> tuple[float, float]:
        """Unit vector of positive offset (left of downstream, on screen)."""
        dx, dy = self.direction
        return (dy, -dx)

    @property
    def angle_deg(self) -> float:
        """Direction of flow in image coordinates, degrees from +x (clockwise on screen)."""
        return math.degrees(math.atan2(self.direction[1], self.direction[0]))

    def to_axis(self, x, y):
        """Image ``(x, y)`` in pixels to channel ``(s, offset)`` in pixels."""
        px = np.asarray(x, dtype=float) - self.origin[0]
        py = np.asarray(y, dtype=float) - self.origin[1]
        dx, dy = self.direction
        nx, ny = self.normal
        return px * dx + py * dy, px * nx + py * ny

    def from_axis(self, s, offset):
        """Channel ``(s, offset)`` in pixels to image ``(x, y)``."""
        s = np.asarray(s, dtype=float)
        offset = np.asarray(offset, dtype=float)
        dx, dy = self.direction
        nx, ny = self.normal
        return self.origin[0] + s * dx + offset * nx, self.origin[1] + s * dy + offset * ny

    def reversed(self) -> Channel:
        """The same channel with the flow the other way (``s`` from the other border)."""
        end = self.from_axis(self.length_px, 0.0)
        dx, dy = self.direction
        return replace(self, origin=(float(end[0]), float(end[1])), direction=(-dx, -dy))

    def contains(self, x, y, margin_px: float = 0.0):
        """Boolean mask of points inside the walls (widened by ``margin_px``)."""
        s, off = self.to_axis(x, y)
        return ((np.abs(off) <= self.half_width_px + margin_px)
                & (s >= -margin_px) & (s <= self.length_px + margin_px))

    def to_dict(self) -> dict:
        return {"id": self.id, "origin_x_px": self.origin[0], "origin_y_px": self.origin[1],
                "direction_x": self.direction[0], "direction_y": self.direction[1],
                "half_width_px": self.half_width_px, "length_px": self.length_px,
                "angle_deg": self.angle_deg}


def horizontal_channel(id: int, y_axis: float, half_width_px: float, width_px: int,
                       *, flow: int = +1) -> Channel:
    """A channel along the image rows; ``flow=+1`` runs left to right."""
    if flow > 0:
        return Channel(id, (-0.5, y_axis), (1.0, 0.0), half_width_px, float(width_px))
    return Channel(id, (width_px - 0.5, y_axis), (-1.0, 0.0), half_width_px, float(width_px))


def polygon_area(xy: np.ndarray) -> float:
    """Signed area of a closed polygon ``(K, 2)``; positive counter-clockwise in x-y axes."""
    x, y = xy[:, 0], xy[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def polygon_centroid(xy: np.ndarray) -> tuple[float, float]:
    """Area centroid ``(x, y)`` of a closed polygon ``(K, 2)``."""
    x, y = xy[:, 0], xy[:, 1]
    x1, y1 = np.roll(x, -1), np.roll(y, -1)
    cross = x * y1 - x1 * y
    a = cross.sum() / 2.0
    if a == 0:
        return float(x.mean()), float(y.mean())
    return float(((x + x1) * cross).sum() / (6 * a)), float(((y + y1) * cross).sum() / (6 * a))


def line_crossings(su: np.ndarray, off: np.ndarray, at: float) -> np.ndarray:
    """Axial positions where a closed outline crosses the line ``offset = at``.

    Parameters
    ----------
    su, off : (K,) ndarray
        Outline vertices in channel coordinates (pixels).
    at : float
        Offset of the line parallel to the axis.

    Returns
    -------
    (M,) ndarray
        Sorted ``s`` of the crossings (linear interpolation on each edge); empty
        if the line misses the outline.
    """
    o0, o1 = off - at, np.roll(off, -1) - at
    s0, s1 = su, np.roll(su, -1)
    hit = (o0 <= 0) != (o1 <= 0)
    t = o0[hit] / (o0[hit] - o1[hit])
    return np.sort(s0[hit] + t * (s1[hit] - s0[hit]))


def outline_area(xy: np.ndarray) -> float:
    """Unsigned shoelace area (px^2) of a closed outline ``(K, 2)``, no repeated vertex.

    :func:`polygon_area`'s magnitude without its rolled copies (the segmentation
    measures every traced outline); the two may differ in the last bits.
    """
    x, y = xy[:, 0], xy[:, 1]
    return abs(0.5 * float(np.dot(x[:-1], y[1:]) - np.dot(x[1:], y[:-1])
                           + x[-1] * y[0] - x[0] * y[-1]))


def densify(xy: np.ndarray, step: float) -> np.ndarray:
    """Closed polygon ``xy`` ``(K, 2)`` with vertices added so that edges are <= ``step`` long."""
    nxt = np.roll(xy, -1, axis=0)
    n = np.maximum(np.ceil(np.hypot(*(nxt - xy).T) / step).astype(int), 1)
    t = np.concatenate([np.arange(k) / k for k in n])
    i = np.repeat(np.arange(len(xy)), n)
    return xy[i] + t[:, None] * (nxt[i] - xy[i])


def edge_distance(mask: np.ndarray) -> np.ndarray:
    """Euclidean distance (px, float32) of each pixel of a uint8 ``mask`` to the
    nearest zero pixel, exactly and the same on every call.

    OpenCV's precise transform (Felzenszwalb's algorithm) is exact up to ~1e-6 but
    that last digit changes from call to call on one input (opencv-python-headless
    5.1; scipy's ``distance_transform_edt`` is exact and 4x slower here): the maxima
    and saddles read off it then tie differently, and the four-slits frames' splits
    changed from run to run. Squared distances are integers: rounding them restores
    the exact value.
    """
    import cv2

    d = cv2.distanceTransform(mask, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    return np.sqrt(np.rint(d * d))


def outline_mask(xy: np.ndarray, shape) -> np.ndarray:
    """Mask (float32, ``shape``) of the pixels within outline ``xy`` (crop px), grown by 1 px."""
    import cv2

    mask = np.zeros(shape, np.uint8)
    pts = np.round(xy * 16).astype(np.int32)  # OpenCV's fixed point: 4 fractional bits
    cv2.fillPoly(mask, [pts], 1, lineType=cv2.LINE_8, shift=4)
    return cv2.dilate(mask, np.ones((3, 3), np.uint8)).astype(np.float32)


def min_distance(a: np.ndarray, b: np.ndarray, ub: float = math.inf) -> float:
    """Smallest distance between two closed outlines ``(K, 2)`` and ``(L, 2)``.

    Vertex-to-edge distances both ways (exact for polygons that do not cross);
    0 if they cross or one holds the other. Only proper crossings count, so
    disjoint outlines with collinear edges are not mistaken for crossing.

    Parameters
    ----------
    a, b : ndarray
        Outlines, x, y in any one unit.
    ub : float
        A known upper bound of the distance (speeds up the search; inf if unknown).
    """
    return float(min_distance_nb(np.ascontiguousarray(a, dtype=np.float64),
                               np.ascontiguousarray(b, dtype=np.float64), float(ub)))


def axial_extent(su: np.ndarray) -> tuple[float, float]:
    """Rear and front ``s`` of an outline (min and max along the axis)."""
    return float(su.min()), float(su.max())


# --- compiled kernels (numba: pairs of cells are measured in every frame) ---


@njit(cache=True, nogil=True)
def min_distance_nb(a, b, ub):
    """:func:`min_distance` for numba callers (float64 C arrays), bounded by ``ub``.

    Only vertices within ``ub`` of the other outline's bounding box, and edges
    that can come within ``ub`` of the other's, can hold the minimum: culling
    the rest makes this ~10x cheaper for cells a gap apart, and exact.
    """
    abox = _bbox(a)
    bbox = _bbox(b)
    overlap = (abox[0] <= bbox[2] and bbox[0] <= abox[2] and abox[1] <= bbox[3]
               and bbox[1] <= abox[3])
    if overlap and _intersect(a, b):
        return 0.0
    return min(_vertex_edge(a, b, bbox, abox, ub), _vertex_edge(b, a, abox, bbox, ub))


@njit(cache=True, nogil=True)
def _bbox(p):
    """``(x_min, y_min, x_max, y_max)`` of a (K, 2) array (loops: cheap to compile)."""
    x0, y0 = p[0, 0], p[0, 1]
    x1, y1 = x0, y0
    for i in range(1, p.shape[0]):
        x0, x1 = min(x0, p[i, 0]), max(x1, p[i, 0])
        y0, y1 = min(y0, p[i, 1]), max(y1, p[i, 1])
    return x0, y0, x1, y1


@njit(cache=True, nogil=True)
def _near_box(x, y, box, r):
    return box[0] - r <= x <= box[2] + r and box[1] - r <= y <= box[3] + r


@njit(cache=True, nogil=True)
def _vertex_edge(points, poly, pbox, qbox, ub):
    """Min distance from ``points`` (box ``qbox``) to the edges of ``poly`` (box ``pbox``)."""
    m = poly.shape[0]
    longest = 0.0
    for j in range(m):
        ex, ey = poly[(j + 1) % m, 0] - poly[j, 0], poly[(j + 1) % m, 1] - poly[j, 1]
        longest = max(longest, np.sqrt(ex * ex + ey * ey))
    cand = np.empty(points.shape[0], np.int64)
    nc = 0
    for i in range(points.shape[0]):
        if _near_box(points[i, 0], points[i, 1], pbox, ub):
            cand[nc] = i
            nc += 1
    best = np.inf
    reach = ub + longest
    for j in range(m):
        x0, y0 = poly[j, 0], poly[j, 1]
        if not _near_box(x0, y0, qbox, reach):
            continue
        ex, ey = poly[(j + 1) % m, 0] - x0, poly[(j + 1) % m, 1] - y0
        len2 = max(ex * ex + ey * ey, 1e-300)
        for c in range(nc):
            i = cand[c]
            px, py = points[i, 0] - x0, points[i, 1] - y0
            t = min(max((px * ex + py * ey) / len2, 0.0), 1.0)
            qx, qy = px - t * ex, py - t * ey
            d = qx * qx + qy * qy
            if d < best:
                best = d
    return np.sqrt(best) if np.isfinite(best) else ub


@njit(cache=True, nogil=True)
def _inside(x, y, poly):
    # Even-odd rule, as matplotlib's Path.contains_points for a simple polygon.
    m = poly.shape[0]
    c = False
    for i in range(m):
        j = (i + 1) % m
        yi, yj = poly[i, 1], poly[j, 1]
        if (yi > y) != (yj > y):
            xc = poly[i, 0] + (y - yi) * (poly[j, 0] - poly[i, 0]) / (yj - yi)
            if x < xc:
                c = not c
    return c


@njit(cache=True, nogil=True)
def _side(ax, ay, ex, ey, px, py):
    # Orientation of p about the edge a + t e; 0 within rounding of collinear.
    c = ex * (py - ay) - ey * (px - ax)
    tol = 1e-9 * (ex * ex + ey * ey + (px - ax) ** 2 + (py - ay) ** 2)
    return 0.0 if abs(c) <= tol else (1.0 if c > 0 else -1.0)


@njit(cache=True, nogil=True)
def _intersect(a, b):
    """True if the outlines cross or one holds the other.

    Only proper crossings count (strict sign changes, with a rounding
    tolerance): outlines that merely touch have a vertex-edge distance of ~0
    anyway, and collinear edges of disjoint outlines must not count as crossing.
    """
    if _inside(b[0, 0], b[0, 1], a) or _inside(a[0, 0], a[0, 1], b):
        return True
    na, nb = a.shape[0], b.shape[0]
    for i in range(na):
        ax0, ay0 = a[i, 0], a[i, 1]
        ex, ey = a[(i + 1) % na, 0] - ax0, a[(i + 1) % na, 1] - ay0
        for j in range(nb):
            bx0, by0 = b[j, 0], b[j, 1]
            fx, fy = b[(j + 1) % nb, 0] - bx0, b[(j + 1) % nb, 1] - by0
            o1 = _side(ax0, ay0, ex, ey, bx0, by0)
            o2 = _side(ax0, ay0, ex, ey, bx0 + fx, by0 + fy)
            if o1 * o2 >= 0:
                continue
            o3 = _side(bx0, by0, fx, fy, ax0, ay0)
            o4 = _side(bx0, by0, fx, fy, ax0 + ex, ay0 + ey)
            if o3 * o4 < 0:
                return True
    return False


@njit(cache=True, nogil=True)
def shift_clip(xy, ox, oy, w, h):
    """``xy + (ox, oy)`` clipped to the extent of a ``(h, w)`` image (-0.5 .. size - 0.5)."""
    out = np.empty((len(xy), 2))   # (float64, as xy; np.empty_like is one more compilation)
    for i in range(len(xy)):
        out[i, 0] = min(max(xy[i, 0] + ox, -0.5), w - 0.5)
        out[i, 1] = min(max(xy[i, 1] + oy, -0.5), h - 0.5)
    return out


@njit(cache=True, nogil=True)
def on_border(xy, w, h):
    """Whether an outline reaches beyond the outermost pixel centres of a ``(h, w)`` image."""
    for i in range(len(xy)):
        if xy[i, 0] < 0 or xy[i, 1] < 0 or xy[i, 0] > w - 1 or xy[i, 1] > h - 1:
            return True
    return False


@njit(cache=True, nogil=True)
def to_axis_nb(xy, ox, oy, dx, dy):
    """:meth:`Channel.to_axis` of an outline ``(K, 2)`` in one compiled pass (no
    temporaries): ``(s, offset)`` for the axis through ``(ox, oy)`` along ``(dx, dy)``."""
    s = np.empty(len(xy))
    o = np.empty(len(xy))
    for i in range(len(xy)):
        px, py = xy[i, 0] - ox, xy[i, 1] - oy
        s[i] = px * dx + py * dy
        o[i] = px * dy - py * dx
    return s, o
