"""Touching round cells outside the channels, found as the circles along their outline.

In a chamber the cells lie flat and are seen as discs of about one size. Where
several touch, their traced region is one blob whose outline is a chain of circular
arcs, one per cell, meeting at concave corners; under relief or defocus a cell's
faint side may be missing, so the saddle the split looks for between touching cells
is often not there at all. The arcs are: each boundary point, moved along its
inward normal by a candidate radius, lands on its cell's centre (a Hough transform
over centre and radius in which each point votes once per radius along its normal,
not around a whole circle, so the votes of one arc pile up at one place). The
circles are taken one at a time, the best supported first, each removing the
points it explains (scikit-image's ``hough_circle`` votes around whole circles from
an edge image and has no way to remove what a found circle explains; the outline
here is already traced, sub-pixel, with its normals).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class DiscParams:
    """How circles are read off an outline.

    Attributes
    ----------
    radius_range : tuple of float
        Radii searched, as fractions of the typical cell's radius.
    min_cover : float
        Least share of a circle's circumference its supporting points must cover
        (a cell inside a chain of touching cells shows two quarters of its rim).
    tol_px : float
        A point supports a circle within this distance of it (px) ...
    max_angle_deg : float
        ... with its inward normal within this angle of the direction to the centre.
    min_apart : float
        Two circles' centres are at least this fraction of their radii's sum apart
        (two touching discs: 1; overlapping by half a diameter: 0.75) ...
    max_inside : float
        ... and at most this share of a circle's supporting points lies inside an
        earlier circle (the arcs of two touching cells lie outside each other; two
        circles read off one cell's outline overlap).
    max_circles : int
        Most circles read off one outline (a chamber's cluster of touching cells
        can hold 15 and more: the search stops earlier when no circle is left).
    max_outside : float
        Most of a circle's disc that may lie outside the outline's convex hull (a
        cell of a chain lies inside the chain's hull; a circle read off the straight
        sides of a cell squeezed in a slit bulges out of it: on the real four-slits
        frames one lay 56 % outside, the circles kept lie 0-25 %, median 0).
    """

    radius_range: tuple[float, float] = (0.8, 1.25)
    min_cover: float = 0.25
    tol_px: float = 2.0
    max_angle_deg: float = 35.0
    min_apart: float = 0.5
    max_inside: float = 0.2
    max_circles: int = 40
    max_outside: float = 0.25


def resample(xy: np.ndarray, step: float = 1.0) -> np.ndarray:
    """Points every ``step`` px of arc length along a closed outline ``(K, 2)``."""
    closed = np.vstack([xy, xy[:1]])
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(closed, axis=0).T))])
    n = max(int(arc[-1] / step), 3)
    t = np.arange(n) * (arc[-1] / n)
    return np.column_stack([np.interp(t, arc, closed[:, 0]), np.interp(t, arc, closed[:, 1])])


def inward_normals(pts: np.ndarray) -> np.ndarray:
    """Unit inward normals of a closed, evenly sampled outline ``(K, 2)`` (from the
    chord between the points 2 apart, so one pixel's step does not tilt them)."""
    tangent = np.roll(pts, -2, axis=0) - np.roll(pts, 2, axis=0)
    norm = np.hypot(tangent[:, 0], tangent[:, 1])
    norm[norm == 0] = 1.0
    n = np.column_stack([-tangent[:, 1], tangent[:, 0]]) / norm[:, None]
    x, y = pts[:, 0], pts[:, 1]
    area2 = float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))
    return n if area2 > 0 else -n   # (-ty, tx) points inward on a positive loop


def outline_circles(xy: np.ndarray, radius_px: float, params: DiscParams = DiscParams(),
                    image_shape: tuple[int, int] | None = None
                    ) -> list[tuple[float, float, float]]:
    """The circles ``(cx, cy, r)`` (px) whose arcs make up a closed outline.

    Parameters
    ----------
    xy : (K, 2) ndarray
        A closed outline (px).
    radius_px : float
        The typical cell's radius (px); radii in ``params.radius_range`` of it are
        searched.
    params : DiscParams
    image_shape : (h, w), optional
        The image's size: the parts of a circle beyond its border (a cell cut by
        it) do not count as outside the outline.

    Returns
    -------
    list of tuple
        Circles, the best supported first; empty if none covers ``params.min_cover``
        of its circumference with points of the outline.
    """
    if not (radius_px > 0 and len(xy) >= 8):
        return []
    pts = resample(np.asarray(xy, np.float64))
    normals = inward_normals(pts)
    lo, hi = (f * radius_px for f in params.radius_range)
    radii = np.arange(max(math.floor(lo), 2), math.ceil(hi) + 1, dtype=np.float64)
    origin = pts.min(axis=0) - hi - 2
    shape = tuple(int(v) for v in np.ceil(pts.max(axis=0) + hi + 2 - origin)[::-1] + 1)
    cos_min = math.cos(math.radians(params.max_angle_deg))
    hull = _HullMask(pts, hi, image_shape)
    free = np.ones(len(pts), bool)
    circles: list[tuple[float, float, float]] = []
    for _ in range(3 * params.max_circles):   # (rejected circles spend points too)
        if len(circles) >= params.max_circles:
            break
        circle = _next_circle(pts, normals, free, radii, (lo, hi), origin, shape, params,
                              cos_min)
        if circle is None:
            break
        (cx, cy, r), support = circle
        free &= ~support
        # (a fit's radius is in [lo, hi]: _supported_fit refits it there)
        if hull.outside(cx, cy, r) > params.max_outside or any(
                math.hypot(cx - x, cy - y) < params.min_apart * (r + q)
                or _share_inside(pts[support], (x, y, q), params.tol_px) > params.max_inside
                for x, y, q in circles):
            continue   # its points are spent either way: the next circle is another's
        circles.append((cx, cy, r))
        if free.sum() < params.min_cover * 2 * math.pi * lo:
            break
    return circles


class _HullMask:
    """The convex hull of outline points ``(K, 2)`` as a mask reaching ``pad`` px
    beyond them, and the image's extent (``image_shape`` (h, w), or unbounded)."""

    def __init__(self, pts: np.ndarray, pad: float, image_shape=None):
        import cv2

        self.origin = np.floor(pts.min(axis=0) - 2 * pad - 2)
        w, h = (int(v) for v in np.ceil(pts.max(axis=0) + 2 * pad + 2 - self.origin) + 1)
        hull = cv2.convexHull(np.rint(pts - self.origin).astype(np.int32))
        self.mask = np.zeros((h, w), np.uint8)
        cv2.fillConvexPoly(self.mask, hull, 1)
        self.image_shape = image_shape

    def outside(self, cx: float, cy: float, r: float) -> float:
        """Share of the disc ``(cx, cy, r)`` within the image that is outside the
        hull (1 for a disc beyond the mask: its centre far from the outline)."""
        x, y = cx - self.origin[0], cy - self.origin[1]
        i0, j0 = max(math.floor(y - r), 0), max(math.floor(x - r), 0)
        mask = self.mask[i0:math.ceil(y + r) + 1, j0:math.ceil(x + r) + 1]
        yy, xx = np.ogrid[i0:i0 + mask.shape[0], j0:j0 + mask.shape[1]]
        yy, xx = yy + self.origin[1], xx + self.origin[0]   # image px
        disc = (xx - cx) ** 2 + (yy - cy) ** 2 <= r * r
        if self.image_shape is not None:
            h, w = self.image_shape
            disc &= (xx >= 0) & (xx <= w - 1) & (yy >= 0) & (yy <= h - 1)
        n = int(disc.sum())
        if n == 0:
            return 1.0
        return 1.0 - float(mask[disc].sum()) / n


def _next_circle(pts, normals, free, radii, r_range, origin, shape, params, cos_min):
    """The best supported circle of the ``free`` points and its support mask, or
    None: the best voted guess may have too few points facing it (the votes of
    concave stretches pile up too), so the next guesses are tried before giving up."""
    for guess in _best_centres(pts[free], normals[free], radii, origin, shape):
        fit = _supported_fit(pts, normals, free, guess, params.tol_px, cos_min, r_range)
        if fit is not None and arc_cover(pts[fit[1]], fit[0]) >= params.min_cover:
            return fit
    return None


def arc_cover(pts: np.ndarray, circle) -> float:
    """Share of ``circle``'s ``(cx, cy, r)`` circumference that points ``(K, 2)``
    cover, in steps of 1 px of arc (a count of points would also count a straight
    stretch running along the circle, as an elongated cell's side does)."""
    cx, cy, r = circle
    n = max(int(round(2 * math.pi * r)), 1)
    theta = np.arctan2(pts[:, 1] - cy, pts[:, 0] - cx)
    bins = np.floor((theta + math.pi) / (2 * math.pi) * n).astype(np.int64) % n
    return float(np.unique(bins).size) / n


def _share_inside(pts: np.ndarray, circle, tol: float) -> float:
    """Share of ``pts`` further than ``tol`` inside ``circle`` ``(cx, cy, r)``."""
    cx, cy, r = circle
    return float(np.mean(np.hypot(pts[:, 0] - cx, pts[:, 1] - cy) < r - tol))


def _best_centres(pts, normals, radii, origin, shape, k: int = 4) -> list:
    """Up to ``k`` guesses ``(cx, cy, r)``, the most votes per unit of circumference
    first, each at least 3 px from the ones before (any radius)."""
    if len(pts) < 3:
        return []
    import cv2

    h, w = shape
    c = pts[None] + radii[:, None, None] * normals[None] - origin   # (R, P, 2)
    ix = np.clip(np.rint(c[..., 0]).astype(np.int64), 0, w - 1)
    iy = np.clip(np.rint(c[..., 1]).astype(np.int64), 0, h - 1)
    flat = (np.arange(len(radii))[:, None] * h + iy) * w + ix
    votes = np.bincount(flat.ravel(), minlength=len(radii) * h * w).astype(np.float32)
    votes = votes.reshape(len(radii), h, w)
    # a point's normal is good to a few degrees: its vote lands within ~1 px (a
    # Gaussian per radius, then [1, 2, 1] / 4 across neighbouring radii)
    for i in range(len(radii)):
        votes[i] = cv2.GaussianBlur(votes[i], (0, 0), 1.2, borderType=cv2.BORDER_CONSTANT)
    padded = np.pad(votes, ((1, 1), (0, 0), (0, 0)))   # zeros beyond the radii searched
    votes = 0.5 * votes + 0.25 * (padded[:-2] + padded[2:])
    votes /= radii[:, None, None]
    best = votes.max(axis=0)   # over the radii
    out = []
    for _ in range(k):
        yi, xi = np.unravel_index(int(np.argmax(best)), best.shape)
        if not best[yi, xi] > 0:
            break
        out.append((xi + origin[0], yi + origin[1], radii[int(np.argmax(votes[:, yi, xi]))]))
        best[max(yi - 3, 0):yi + 4, max(xi - 3, 0):xi + 4] = 0
    return out


def _supported_fit(pts, normals, free, guess, tol, cos_min, radius_range):
    """The circle fitted to the free points that support ``guess`` and the mask of
    all free points that support the fit (or None). A fit outside ``radius_range``
    (px) is refitted with its radius at the nearer end of the range: a third of a
    rim (a cell's part of a chain) defines its centre better than its radius (on a
    real frame a 14-px guess fitted 11 px, and its points were then spent on a
    circle too small to keep). The end of a cell squeezed in a slit fits such a
    circle too; :attr:`DiscParams.max_outside` is what rejects most of those."""
    def support(cx, cy, r):
        d = np.array([cx, cy]) - pts
        dist = np.hypot(d[:, 0], d[:, 1])
        facing = (d * normals).sum(axis=1) >= cos_min * np.maximum(dist, 1e-9)
        return free & facing & (np.abs(dist - r) <= tol)

    on = support(*guess)
    if on.sum() < 6:
        return None
    fit = circle_fit(pts[on])
    if not all(math.isfinite(v) for v in fit):
        return None
    if not radius_range[0] <= fit[2] <= radius_range[1]:
        r = min(max(fit[2], radius_range[0]), radius_range[1])
        fit = (*centre_fit(pts[on], r, guess[:2]), r)
    return fit, support(*fit)


def circle_fit(xy: np.ndarray) -> tuple[float, float, float]:
    """Least-squares (algebraic) circle through points ``(K, 2)``: centre and radius
    (px; NaN if degenerate)."""
    mx, my = xy.mean(axis=0)
    x, y = xy[:, 0] - mx, xy[:, 1] - my
    m = np.column_stack([x, y, np.ones_like(x)])
    try:
        (p, q, c), *_ = np.linalg.lstsq(m, x * x + y * y, rcond=None)
    except np.linalg.LinAlgError:
        return math.nan, math.nan, math.nan
    r2 = c + 0.25 * (p * p + q * q)
    if not r2 > 0:
        return math.nan, math.nan, math.nan
    return float(0.5 * p + mx), float(0.5 * q + my), float(math.sqrt(r2))


def centre_fit(xy: np.ndarray, r: float, start, iters: int = 20) -> tuple[float, float]:
    """The centre of the circle of radius ``r`` nearest (least squares of the
    distances) to points ``(K, 2)``, by Gauss-Newton from ``start``."""
    c = np.asarray(start, np.float64)
    for _ in range(iters):
        d = c - xy
        dist = np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-9)
        jac = d / dist[:, None]   # d dist / d centre
        step, *_ = np.linalg.lstsq(jac, r - dist, rcond=None)
        c = c + step
        if np.hypot(*step) < 1e-3:
            break
    return float(c[0]), float(c[1])


def circle_outline(cx: float, cy: float, r: float) -> np.ndarray:
    """A circle as a closed outline ``(K, 2)``, about 1 px between vertices."""
    k = max(16, int(2 * math.pi * r))
    t = np.linspace(0, 2 * math.pi, k, endpoint=False)
    return np.column_stack([cx + r * np.cos(t), cy + r * np.sin(t)])
