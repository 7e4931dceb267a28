"""Per-cell geometry and shape labels from outlines.

Every number is measured on the sub-pixel outline, never on pixel counts, with
the conventions of :mod:`rbcvision.geometry` (the renderer's truth uses the
same): centroid = area centroid; ``length``/``width`` = extent along/across the
channel axis; ``front``/``rear`` = where the axis-parallel line through the
centroid crosses the outline.

Shape labels (the paper sorted them by eye) come from three descriptors of the
outline in the channel frame:

- elongation ``length / width``;
- rear concavity: how far the middle of the rear is pushed forward between its
  corners (a parachute's cup), as a fraction of the length;
- asymmetry: how much longer one side of the rear trails than the other, and
  how far the front tip sits from the centre line (slippers lean), as
  fractions of the length.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from .geometry import Channel
from .shapes import BULLET, OTHER, PARACHUTE, ROUND, SLIPPER


@dataclass(frozen=True)
class MeasureParams:
    """Parameters of this stage; every field is a TOML key of its table."""

    classify_shapes: bool = True
    """Assign parachute/slipper/bullet/round/other labels."""
    cup_min: float = 0.06
    """Rear concavity (fraction of the length) above which the rear is a cup."""
    asym_min: float = 0.07
    """Rear/front asymmetry (fraction of the length) above which a cell is a slipper."""
    round_max_elongation: float = 1.2
    """Cells with ``length / width`` below this and no cup are round."""
    bullet_min_elongation: float = 1.45
    """Cells with a flat or convex rear and at least this elongation are bullets."""


_DESC_LEVELS = np.array([0.2, 0.35, 0.5, 0.65, 0.8])
#: depth of the chords whose middles locate the ends across the axis (fraction of
#: the length): deep enough to average the outline's noise over several pixels of a
#: blunt nose, shallow enough to stay at a slipper's leaning tip
_TIP_DEPTH = 0.06


@njit(cache=True, nogil=True)
def _outline_stats(x, y, ox, oy, dx, dy, fracs):
    """Area centroid, channel coordinates, extents and axis-parallel crossings.

    Returns (cx, cy, area, s, off, length, width, front, rear, (tip_off, tail_off), rears,
    fronts): offsets from the centroid's of the middles of the chords
    ``_TIP_DEPTH * length`` behind the front-most / in front of the rear-most point
    (where the ends sit across the axis: a blunt end's extreme vertex wanders along
    it with the noise); ``rears``/``fronts`` are the rear-most / front-most crossings
    of the lines at offsets ``min + fracs * width`` (relative to the centroid's s),
    NaN if missed.
    """
    k = len(x)
    if k == 0:   # (as numpy's min of no values did here)
        raise ValueError("an outline without vertices has no extent")
    a2 = 0.0
    sx = 0.0
    sy = 0.0
    for i in range(k):
        j = (i + 1) % k
        cr = x[i] * y[j] - x[j] * y[i]
        a2 += cr
        sx += (x[i] + x[j]) * cr
        sy += (y[i] + y[j]) * cr
    # (element loops, not array methods and expressions: numba compiles each of
    # those array functions as a kernel of its own on a fresh install's first run)
    if a2 != 0.0:
        cx, cy = sx / (3.0 * a2), sy / (3.0 * a2)
    else:   # the vertex mean, summed in order as numba's ``mean``
        mx, my = 0.0, 0.0
        for i in range(k):
            mx += x[i]
            my += y[i]
        cx, cy = mx / k, my / k
    nx, ny = dy, -dx
    su = np.empty(k)
    ou = np.empty(k)
    for i in range(k):
        su[i] = (x[i] - ox) * dx + (y[i] - oy) * dy
        ou[i] = (x[i] - ox) * nx + (y[i] - oy) * ny
    s = (cx - ox) * dx + (cy - oy) * dy
    off = (cx - ox) * nx + (cy - oy) * ny
    smin, smax = _extent(su)
    omin, omax = _extent(ou)
    width = omax - omin
    depth = _TIP_DEPTH * (smax - smin)
    tip_lo, tip_hi, tail_lo, tail_hi = np.inf, -np.inf, np.inf, -np.inf
    for i in range(k):
        j = (i + 1) % k
        for end in range(2):
            at = smax - depth if end == 0 else smin + depth
            s0, s1 = su[i] - at, su[j] - at
            if (s0 <= 0.0) != (s1 <= 0.0):
                oc = ou[i] + s0 / (s0 - s1) * (ou[j] - ou[i])
                if end == 0:
                    tip_lo, tip_hi = min(tip_lo, oc), max(tip_hi, oc)
                else:
                    tail_lo, tail_hi = min(tail_lo, oc), max(tail_hi, oc)
    tip_off = 0.5 * (tip_lo + tip_hi) - off
    tail_off = 0.5 * (tail_lo + tail_hi) - off
    n_lv = len(fracs) + 1
    lv = np.empty(n_lv)
    lv[0] = off
    for m in range(1, n_lv):
        lv[m] = omin + fracs[m - 1] * width
    lo = np.empty(n_lv)   # (filled in a loop: np.full is one more compilation)
    hi = np.empty(n_lv)
    for m in range(n_lv):
        lo[m], hi[m] = np.inf, -np.inf
    for i in range(k):
        j = (i + 1) % k
        for m in range(n_lv):
            o0, o1 = ou[i] - lv[m], ou[j] - lv[m]
            if (o0 <= 0.0) != (o1 <= 0.0):
                t = o0 / (o0 - o1)
                sc = su[i] + t * (su[j] - su[i])
                lo[m] = min(lo[m], sc)
                hi[m] = max(hi[m], sc)
    for m in range(n_lv):
        if lo[m] == np.inf:
            lo[m] = np.nan
            hi[m] = np.nan
    rears = np.empty(n_lv - 1)
    fronts = np.empty(n_lv - 1)
    for m in range(1, n_lv):
        rears[m - 1] = lo[m] - s
        fronts[m - 1] = hi[m] - s
    return (cx, cy, abs(a2) * 0.5, s, off, smax - smin, width, hi[0], lo[0], (tip_off, tail_off),
            rears, fronts)


@njit(cache=True, nogil=True)
def _extent(v):
    """Smallest and largest of a non-empty 1-D array, NaN if it holds one (as numpy's
    ``min`` and ``max``)."""
    lo, hi = v[0], v[0]
    for i in range(v.shape[0]):
        if v[i] != v[i]:
            return v[i], v[i]
        if v[i] < lo:
            lo = v[i]
        if v[i] > hi:
            hi = v[i]
    return lo, hi


def _frame(xy, channel):
    """(origin, direction) of the measuring frame: the channel, or the principal axis."""
    if channel is not None:
        return channel.origin, channel.direction
    c = xy.mean(axis=0)
    d = xy - c
    _, evecs = np.linalg.eigh(d.T @ d)
    return (float(c[0]), float(c[1])), (float(evecs[0, 1]), float(evecs[1, 1]))


def measure_cell(xy: np.ndarray, channel: Channel | None, *,
                 params: MeasureParams | None = None) -> dict:
    """Geometry and shape label of one outline, in pixels.

    Parameters
    ----------
    xy : (K, 2) float64
        Closed outline ``(x, y)``, no repeated last vertex.
    channel : Channel or None
        Frame of reference; None: the outline's principal axis gives length and
        width, ``s``, ``offset``, ``front``, ``rear`` are NaN and the shape is
        ``other`` (front and rear are unknown without the flow's axis).
    params : MeasureParams, optional

    Returns
    -------
    dict
        ``x, y, s, offset, length, width, area, front, rear`` (px, px^2) and
        ``shape`` (str).
    """
    params = params or MeasureParams()
    xy = np.ascontiguousarray(xy, dtype=np.float64)
    (ox, oy), (dx, dy) = _frame(xy, channel)
    (cx, cy, area, s, off, length, width, front, rear, tip, rears, fronts) = _outline_stats(
        xy[:, 0], xy[:, 1], ox, oy, dx, dy, _DESC_LEVELS)
    out = {"x": cx, "y": cy, "s": s, "offset": off, "length": length, "width": width,
           "area": area, "front": front, "rear": rear}
    if channel is None:
        out.update(s=math.nan, offset=math.nan, front=math.nan, rear=math.nan)
    if params.classify_shapes and channel is not None:  # labels need the flow's axis
        desc = _descriptors(length, width, tip, rears, fronts)
        out["shape"] = classify_shape(desc, params=params)
    else:
        out["shape"] = OTHER
    return out


def measure_outline(xy: np.ndarray, channel: Channel | None) -> dict:
    """:func:`measure_cell` without the shape label."""
    out = measure_cell(xy, channel, params=MeasureParams(classify_shapes=False))
    del out["shape"]
    return out


def shape_descriptors(xy: np.ndarray, channel: Channel | None) -> dict:
    """Elongation, rear concavity and asymmetry of an outline (see the module notes).

    Returns
    -------
    dict
        ``elongation``, ``cup``, ``asymmetry`` (dimensionless; NaN if degenerate).
    """
    xy = np.ascontiguousarray(xy, dtype=np.float64)
    (ox, oy), (dx, dy) = _frame(xy, channel)
    (_, _, _, _, _, length, width, _, _, tip, rears, fronts) = _outline_stats(
        xy[:, 0], xy[:, 1], ox, oy, dx, dy, _DESC_LEVELS)
    return _descriptors(length, width, tip, rears, fronts)


def _descriptors(length, width, tips, rear, front):
    if not (length > 0 and width > 0):
        return {"elongation": math.nan, "cup": math.nan, "asymmetry": math.nan}
    tip = tips[0]
    # The rear is the end whose middle sticks out least (a cup or a flat rear, not a
    # nose), whichever way the channel's direction points: the labels do not depend
    # on the channel being oriented with the flow yet.
    bulge_front = front[2] - 0.5 * (front[0] + front[-1])
    bulge_rear = 0.5 * (rear[0] + rear[-1]) - rear[2]
    if bulge_rear > bulge_front + 0.02 * length:
        rear, front, tip = -front, -rear, tips[1]
    corners = 0.5 * (rear[0] + rear[-1])
    cup = (rear[2] - corners) / length
    # slippers: one side of the rear trails longer, and the outline leans (one side
    # longer than the other, on two pairs of lines: over their mean, 99 % of the
    # parachutes in clusters at 3x read noise lean by < 0.05, on one pair < 0.08)
    rear_asym = abs(rear[0] - rear[-1]) / length
    lean = abs(0.5 * ((front[1] - rear[1]) - (front[3] - rear[3])
                      + (front[0] - rear[0]) - (front[4] - rear[4]))) / length
    asym = max(rear_asym, lean, 0.5 * abs(tip) / width)
    return {"elongation": float(length / width), "cup": float(cup),
            "asymmetry": float(asym)}


def classify_shape(desc: dict, *, params: MeasureParams | None = None) -> str:
    """Shape label from :func:`shape_descriptors`.

    Returns
    -------
    str
        ``parachute`` (symmetric, cupped rear), ``slipper`` (asymmetric),
        ``bullet`` (elongated, flat/convex rear), ``round`` (not elongated, no
        cup) or ``other``.
    """
    p = params or MeasureParams()
    e, cup, asym = desc["elongation"], desc["cup"], desc["asymmetry"]
    # tried in shapes.CLASSIFICATION_ORDER: the first test that passes labels the cell
    if not all(math.isfinite(v) for v in (e, cup, asym)):
        return OTHER
    if asym > p.asym_min:
        return SLIPPER
    if cup > p.cup_min:
        return PARACHUTE
    if e < p.round_max_elongation:
        return ROUND
    if e >= p.bullet_min_elongation:
        return BULLET
    return OTHER

