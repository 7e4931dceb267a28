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


def min_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Smallest distance between two closed outlines ``(K, 2)`` and ``(L, 2)``.

    Vertex-to-edge distances both ways (exact for polygons that do not cross);
    0 if they intersect.
    """
    if _polygons_intersect(a, b):
        return 0.0
    return min(_vertex_edge_distance(a, b), _vertex_edge_distance(b, a))


def _vertex_edge_distance(points: np.ndarray, poly: np.ndarray) -> float:
    p0 = poly
    p1 = np.roll(poly, -1, axis=0)
    e = p1 - p0
    len2 = np.maximum((e**2).sum(1), 1e-300)
    d = points[:, None, :] - p0[None, :, :]
    t = np.clip((d * e[None]).sum(2) / len2[None], 0.0, 1.0)
    closest = p0[None] + t[..., None] * e[None]
    return float(np.sqrt(((points[:, None, :] - closest) ** 2).sum(2)).min())


def _polygons_intersect(a: np.ndarray, b: np.ndarray) -> bool:
    from matplotlib.path import Path as MplPath

    if MplPath(a).contains_points(b[:1]).any() or MplPath(b).contains_points(a[:1]).any():
        return True
    a0, a1 = a, np.roll(a, -1, axis=0)
    b0, b1 = b, np.roll(b, -1, axis=0)

    def orient(p, q, r):
        return np.sign((q[..., 0] - p[..., 0]) * (r[..., 1] - p[..., 1])
                       - (q[..., 1] - p[..., 1]) * (r[..., 0] - p[..., 0]))

    A0, A1 = a0[:, None], a1[:, None]
    B0, B1 = b0[None], b1[None]
    o1 = orient(A0, A1, B0)
    o2 = orient(A0, A1, B1)
    o3 = orient(B0, B1, A0)
    o4 = orient(B0, B1, A1)
    return bool(((o1 != o2) & (o3 != o4)).any())


def axial_extent(su: np.ndarray) -> tuple[float, float]:
    """Rear and front ``s`` of an outline (min and max along the axis)."""
    return float(su.min()), float(su.max())
