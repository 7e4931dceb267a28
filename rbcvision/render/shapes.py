"""Parametric outlines of red blood cells in flow, and clusters of them.

Every outline is a closed polygon ``(K, 2)`` of ``(x, y)`` in micrometres, no
repeated last vertex, counter-clockwise in x-y axes, with its area centroid at
the origin and its long axis along ``+x`` = downstream. ``+y`` is the side of
positive channel offset (left of downstream), so the scene maps shape ``y`` onto
:attr:`rbcvision.geometry.Channel.normal`.

Construction
------------
A cell is two profiles over ``y = b sin(theta)``, ``theta`` in ``[-pi/2, pi/2]``:
a front ``x_f = a_f c**(2/p_f)`` and a rear ``x_r = -a_r c**(2/p_r) (1 + asym s) +
cup a_r c**2`` with ``c = cos(theta)``, ``s = sin(theta)``. ``p`` is a
superellipse exponent (2 = ellipse, larger = flatter), ``cup`` pushes the middle
of the rear forward (a concave rear when ``cup > 1/p_r``), ``asym`` makes one
side of the rear longer; a shear ``x += tan(tilt) y`` tilts it. The front stays
ahead of the rear for every ``theta`` when ``cup < 1 + a_f/a_r``, so the polygon
never crosses itself. The result is scaled to the exact axial ``length_um`` and
transverse ``width_um``, resampled evenly along its perimeter and centred.

No library draws RBC-like parachutes and slippers, hence this module. The
defaults give areas near a 2D vesicle of effective radius ``R0 = 3 um``
(``pi R0**2 = 28.3 um**2``) and lengths of 6-9 um, as in the paper's channels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ..errors import RbcVisionError
from ..geometry import polygon_area, polygon_centroid
from ..shapes import KINDS, PARACHUTE, RENDER_DEFAULTS


@dataclass(frozen=True)
class CellShape:
    """One cell's outline parameters (build with :func:`default_shape` for RBC defaults).

    Parameters
    ----------
    kind : str
        Truth label: ``parachute``, ``slipper``, ``bullet`` or ``round``.
    """

    kind: str = PARACHUTE
    length_um: float = 7.0
    """Extent along the axis (flow direction)."""
    width_um: float = 5.6
    """Extent across the axis."""
    front_flatness: float = 2.0
    """Superellipse exponent of the front (2 = elliptic nose, larger = blunter)."""
    rear_flatness: float = 2.6
    """Superellipse exponent of the rear (2 = round, 6 = nearly flat)."""
    cup: float = 0.85
    """Rear concavity: 0 = convex rear, above 1/rear_flatness = concave cup."""
    asymmetry: float = 0.0
    """-0.9..0.9: one side of the rear trails longer (slippers); + = +offset side."""
    tilt_deg: float = 0.0
    """Lean of the outline by a shear ``x += tan(tilt) y`` (slippers), degrees; + moves
    the +y side forward. Applied before the final scaling to ``length_um``."""
    front_fraction: float = 0.5
    """Share of the length ahead of the widest line, before scaling (0.2-0.8)."""

    def __post_init__(self):
        if self.kind not in KINDS:
            raise RbcVisionError(f"shape kind must be one of {list(KINDS)}, got {self.kind!r}")
        for name in ("length_um", "width_um"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise RbcVisionError(f"{name} must be a positive number of um, got {v!r}")
        if self.front_flatness < 1 or self.rear_flatness < 1:
            raise RbcVisionError("front_flatness and rear_flatness must be >= 1 "
                                 f"(2 = ellipse), got {self.front_flatness}, "
                                 f"{self.rear_flatness}")
        if not 0.2 <= self.front_fraction <= 0.8:
            raise RbcVisionError(f"front_fraction must lie in [0.2, 0.8], got "
                                 f"{self.front_fraction}")
        a_f, a_r = self.front_fraction, 1 - self.front_fraction
        if not 0 <= self.cup < 1 + a_f / a_r:
            raise RbcVisionError(f"cup must lie in [0, {1 + a_f / a_r:.2f}) so the rear stays "
                                 f"behind the front, got {self.cup}")
        if not -0.9 <= self.asymmetry <= 0.9:
            raise RbcVisionError(f"asymmetry must lie in [-0.9, 0.9], got {self.asymmetry}")
        if not -60 <= self.tilt_deg <= 60:
            raise RbcVisionError(f"tilt_deg must lie in [-60, 60], got {self.tilt_deg}")

    def outline(self, n_points: int = 96) -> np.ndarray:
        """The closed outline, ``(n_points, 2)`` float64 in um, centred, front at +x."""
        return outline(self, n_points=n_points)

    def scaled(self, factor: float) -> CellShape:
        """The same shape with length and width times ``factor``."""
        return replace(self, length_um=self.length_um * factor,
                       width_um=self.width_um * factor)


#: RBC-like fields of each kind: the renderer's defaults in the shape vocabulary.
_DEFAULTS = RENDER_DEFAULTS


def default_shape(kind: str = PARACHUTE, **overrides) -> CellShape:
    """RBC-like :class:`CellShape` of ``kind`` with any field overridden."""
    if kind not in _DEFAULTS:
        raise RbcVisionError(f"shape kind must be one of {list(_DEFAULTS)}, got {kind!r}")
    return CellShape(kind=kind, **{**_DEFAULTS[kind], **overrides})


def outline(shape: CellShape, *, n_points: int = 96) -> np.ndarray:
    """Closed outline of ``shape``: ``(n_points, 2)`` float64, um, centroid at 0.

    Parameters
    ----------
    shape : CellShape
    n_points : int
        Vertices, spaced evenly along the perimeter (>= 16).
    """
    if n_points < 16:
        raise RbcVisionError(f"n_points must be >= 16, got {n_points}")
    m = 4 * n_points
    theta = np.linspace(-np.pi / 2, np.pi / 2, m)
    c = np.clip(np.cos(theta), 0.0, 1.0)
    s = np.sin(theta)
    a_f, a_r = shape.front_fraction, 1.0 - shape.front_fraction
    xf = a_f * c ** (2.0 / shape.front_flatness)
    xr = -a_r * c ** (2.0 / shape.rear_flatness) * (1.0 + shape.asymmetry * s) \
        + shape.cup * a_r * c**2
    y = s
    # front from y = -1 to 1 (counter-clockwise), then rear back down; tips shared once
    xy = np.concatenate([np.stack([xf, y], 1), np.stack([xr, y], 1)[-2:0:-1]])
    xy[:, 0] *= shape.length_um / np.ptp(xy[:, 0])
    xy[:, 1] *= shape.width_um / np.ptp(xy[:, 1])
    xy[:, 0] += math.tan(math.radians(shape.tilt_deg)) * xy[:, 1]
    xy[:, 0] *= shape.length_um / np.ptp(xy[:, 0])  # the lean widened the axial extent
    xy = resample_closed(xy, n_points)
    cx, cy = polygon_centroid(xy)
    return xy - (cx, cy)


def resample_closed(xy: np.ndarray, n_points: int) -> np.ndarray:
    """``n_points`` vertices evenly spaced along the perimeter of closed polygon ``xy``."""
    closed = np.vstack([xy, xy[:1]])
    seg = np.hypot(*np.diff(closed, axis=0).T)
    t = np.concatenate([[0.0], np.cumsum(seg)])
    u = np.linspace(0.0, t[-1], n_points, endpoint=False)
    return np.stack([np.interp(u, t, closed[:, 0]), np.interp(u, t, closed[:, 1])], 1)


def area_um2(xy: np.ndarray) -> float:
    """Area inside a closed outline (absolute value)."""
    return abs(polygon_area(xy))


# ---------------------------------------------------------------------------
# clusters
# ---------------------------------------------------------------------------
def profiles(xy: np.ndarray):
    """Front and rear profiles ``x(y)`` of an outline that is two chains monotone in y.

    Returns
    -------
    (yf, xf), (yr, xr) : tuples of (M,) ndarrays
        Each sorted by increasing ``y``; the front chain is the one holding the
        vertex of largest ``x``.
    """
    k = len(xy)
    i0, i1 = int(np.argmin(xy[:, 1])), int(np.argmax(xy[:, 1]))
    a = np.arange(i0, i0 + ((i1 - i0) % k) + 1) % k
    b = np.arange(i1, i1 + ((i0 - i1) % k) + 1) % k
    ca, cb = xy[a], xy[b]
    front, rear = (ca, cb) if ca[:, 0].max() >= cb[:, 0].max() else (cb, ca)
    front = front[np.argsort(front[:, 1], kind="stable")]
    rear = rear[np.argsort(rear[:, 1], kind="stable")]
    return (front[:, 1], front[:, 0]), (rear[:, 1], rear[:, 0])


def _clearance(ahead: np.ndarray, behind: np.ndarray, n: int = 256):
    """Axial clearance ``rear_ahead(y) - front_behind(y)`` over the shared y range.

    Returns ``(y, clearance)`` or ``(None, None)`` when the y ranges do not overlap.
    """
    (_, _), (yr, xr) = profiles(ahead)
    (yf, xf), (_, _) = profiles(behind)
    lo, hi = max(yr[0], yf[0]), min(yr[-1], yf[-1])
    if hi <= lo:
        return None, None
    y = np.linspace(lo, hi, n)
    return y, np.interp(y, yr, xr) - np.interp(y, yf, xf)


def place_cluster(shapes, gaps_um, *, offsets_um=None, nest_um: float = 0.0,
                  n_points: int = 96) -> list[np.ndarray]:
    """Outlines of a single-file cluster, front (downstream) cell first.

    Parameters
    ----------
    shapes : sequence of CellShape or (K, 2) ndarray
        1-5 cells, front first; arrays are taken as centred outlines in um.
    gaps_um : sequence of float
        ``len(shapes) - 1`` surface gaps: the smallest axial clearance between
        each cell's rear and the next cell's front (the outlines never overlap).
        Adhering cells: 0.025-0.3 um; hydrodynamic pairs: a few um.
    offsets_um : sequence of float, optional
        Offset (``y``) of each cell's centroid; default all 0.
    nest_um : float
        Adhering cells nest: where a cell's front is within ``nest_um`` of the
        rear ahead, it is pushed forward to follow that rear at the gap (its
        nose fills the cup). 0 leaves the shapes rigid.
    n_points : int
        Vertices of outlines built from :class:`CellShape`.

    Returns
    -------
    list of (K, 2) ndarray
        Outlines in um in the cluster frame: the front cell's centroid at
        ``(0, offsets_um[0])``, the others behind it (negative ``x``).
    """
    shapes = list(shapes)
    if not 1 <= len(shapes) <= 8:
        raise RbcVisionError(f"a cluster holds 1-8 cells, got {len(shapes)}")
    gaps = np.atleast_1d(np.asarray(gaps_um, dtype=float)) if len(shapes) > 1 else np.empty(0)
    if len(gaps) != len(shapes) - 1:
        raise RbcVisionError(f"{len(shapes)} cells need {len(shapes) - 1} gaps, got {len(gaps)}")
    if np.any(gaps < 0) or not np.all(np.isfinite(gaps)):
        raise RbcVisionError(f"gaps_um must be finite and >= 0, got {gaps.tolist()}")
    offsets = np.zeros(len(shapes)) if offsets_um is None else np.asarray(offsets_um, float)
    if len(offsets) != len(shapes):
        raise RbcVisionError(f"offsets_um needs {len(shapes)} values, got {len(offsets)}")
    outs = []
    for i, sh in enumerate(shapes):
        xy = sh.outline(n_points) if isinstance(sh, CellShape) else np.asarray(sh, float).copy()
        xy = xy + (0.0, offsets[i])
        if i:
            xy = _behind(outs[-1], xy, gaps[i - 1], nest_um)
        outs.append(xy)
    return outs


def _behind(ahead: np.ndarray, xy: np.ndarray, gap: float, nest_um: float) -> np.ndarray:
    """Shift ``xy`` along x so its clearance to ``ahead`` is ``gap``; optionally nest it."""
    y, clear = _clearance(ahead, xy)
    if y is None:  # side by side in y: keep them apart along x by the gap
        return xy + (ahead[:, 0].min() - xy[:, 0].max() - gap, 0.0)
    xy = xy + (clear.min() - gap, 0.0)
    if nest_um <= 0:
        return xy
    (_, _), (yr, xr) = profiles(ahead)
    (yf, xf), _ = profiles(xy)
    lo, hi = max(yr[0], yf[0]), min(yr[-1], yf[-1])
    front = _front_mask(xy)
    inside = front & (xy[:, 1] > lo) & (xy[:, 1] < hi)
    c = np.interp(xy[inside, 1], yr, xr) - xy[inside, 0] - gap  # >= 0 up to sampling
    w = np.clip(1.0 - c / nest_um, 0.0, 1.0)
    xy = xy.copy()
    xy[inside, 0] += w * np.maximum(c, 0.0)
    return xy


def _front_mask(xy: np.ndarray) -> np.ndarray:
    """Vertices on the front chain (between the y extremes through the largest x)."""
    k = len(xy)
    i0, i1 = int(np.argmin(xy[:, 1])), int(np.argmax(xy[:, 1]))
    a = np.arange(i0, i0 + ((i1 - i0) % k) + 1) % k
    b = np.arange(i1, i1 + ((i0 - i1) % k) + 1) % k
    chain = a if xy[a, 0].max() >= xy[b, 0].max() else b
    mask = np.zeros(k, bool)
    mask[chain[1:-1]] = True  # the two tips stay put
    return mask
