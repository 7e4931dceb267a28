"""Where two touching cells of a channel meet: the width minima of their union
outline along the axis, and the curve of contact (the free rear's template placed at
the corners of the cell ahead, or fitted where the cup is lopsided).

All in channel coordinates ``su, ou`` (px) of one outline's vertices.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def width_profile(su, ou):
    """Extent across the axis of the outline on lines across it, 1 px apart.

    Returns the line positions ``s0 + 0.5 + k`` and the distance between the
    outermost crossings of each line with the outline.
    """
    # (loops rather than array methods and np.full/np.arange: less code to compile)
    k = len(su)
    s0, s1 = su[0], su[0]
    for i in range(1, k):
        s0, s1 = min(s0, su[i]), max(s1, su[i])
    # (math.floor and math.ceil: ints in numba; int() of a float is one more compilation)
    n = math.floor(s1 - s0) + 1
    hi = np.empty(n)
    lo = np.empty(n)
    for m in range(n):
        hi[m], lo[m] = -np.inf, np.inf
    for i in range(k):
        j = (i + 1) % k
        a, b = su[i], su[j]
        if a == b:
            continue
        first = math.ceil(min(a, b) - s0 - 0.5)
        last = math.floor(max(a, b) - s0 - 0.5)
        for m in range(max(first, 0), min(last, n - 1) + 1):
            t = (s0 + 0.5 + m - a) / (b - a)
            o = ou[i] + t * (ou[j] - ou[i])
            hi[m] = max(hi[m], o)
            lo[m] = min(lo[m], o)
    wid = np.empty(n)   # (every element set: np.zeros is one more compilation)
    for m in range(n):
        wid[m] = hi[m] - lo[m] if hi[m] >= lo[m] else 0.0
    centres = np.empty(n)
    for m in range(n):
        centres[m] = s0 + 0.5 + m
    return centres, wid


@njit(cache=True, nogil=True)
def _best_notch(wid, lo, hi, min_lo, min_hi):
    """Deepest width minimum in bins [lo, hi) with >= min_lo bins before it and
    >= min_hi bins after it."""
    best, depth = -1, 0.0
    left = -np.inf
    right = np.empty(hi - lo)
    r = -np.inf
    for i in range(hi - 1, lo - 1, -1):
        r = max(r, wid[i])
        right[i - lo] = r
    for i in range(lo, hi):
        left = max(left, wid[i])
        if i - lo < min_lo or hi - 1 - i < min_hi:
            continue
        d = min(left, right[i - lo]) - wid[i]
        if d > depth:
            best, depth = i, d
    return best, depth


@njit(cache=True, nogil=True)
def _find_cuts(su, ou, depth, min_piece_widths, min_end_lo, min_end_hi):
    """Axial positions (in the order found) where touching cells meet: deep width minima.

    Pieces are at least ``min_piece_widths`` cell widths long; the end pieces
    at least ``min_end_lo`` / ``min_end_hi`` widths (less where the outline is
    cut by the image border: only part of that cell shows).
    """
    s, raw = width_profile(su, ou)
    n = len(s)
    if n < 5:
        return np.empty(0)
    wid = np.empty(n)
    for i in range(n):  # 3-tap mean, edges repeated
        wid[i] = (raw[max(i - 1, 0)] + raw[i] + raw[min(i + 1, n - 1)]) / 3.0
    wmax = wid[0]
    for i in range(1, n):
        wmax = max(wmax, wid[i])
    min_piece = math.ceil(min_piece_widths * wmax)
    end_lo = math.ceil(min_end_lo * wmax)
    end_hi = math.ceil(min_end_hi * wmax)
    # (arrays, not lists, and no sort here: numba's list and sort code cost more to
    # compile than the rest of the segmentation's kernels; every cut is strictly
    # inside its piece, so there are fewer than n, each splitting one piece in two)
    cuts = np.empty(n)
    n_cuts = 0
    todo = np.empty((2 * n + 1, 2), np.int64)
    todo[0, 0], todo[0, 1] = 0, n
    n_todo = 1
    while n_todo > 0:
        n_todo -= 1
        lo, hi = todo[n_todo, 0], todo[n_todo, 1]
        i, d = _best_notch(wid, lo, hi, end_lo if lo == 0 else min_piece,
                           end_hi if hi == n else min_piece)
        if i < 0 or d < depth * wmax:
            continue
        cuts[n_cuts] = s[i]
        n_cuts += 1
        todo[n_todo, 0], todo[n_todo, 1] = lo, i + 1
        todo[n_todo + 1, 0], todo[n_todo + 1, 1] = i, hi
        n_todo += 2
    return cuts[:n_cuts]


def notches(su, ou, depth, min_piece_widths, border=(False, False), min_border_widths=None):
    """Axial positions (ascending list) where touching cells meet.

    ``border``: whether the low-``s`` / high-``s`` end of the outline lies on the
    image border (its piece may then be as short as ``min_border_widths``).
    """
    short = min_piece_widths if min_border_widths is None else min_border_widths
    lo = short if border[0] else min_piece_widths
    hi = short if border[1] else min_piece_widths
    return sorted(float(c) for c in _find_cuts(su, ou, float(depth),
                                               float(min_piece_widths), float(lo), float(hi)))


def junction(su, ou, cut, profile, reach, end_cut, max_skew, limit=np.inf):
    """The junction curve near the width minimum ``cut``: ``(c, offsets, depth)``,
    the curve being ``s = c + interp(offset, offsets, depth)`` (``su`` grows
    downstream of the rear end here), nowhere beyond ``limit``.

    A symmetric cup (parachutes) is the free rear placed at the corners of the cell
    ahead (:func:`_corner_cut`). A lopsided one (slippers) is the rear of the cell
    ahead as well, but that cell may be the free rear's mirror image, sit at
    another offset (slippers of a rouleau hug either wall) and touch the cell
    behind only over part of its width, so that the width minimum may lie inside
    the cell behind: the template, mirrored or not and moved across, is placed
    where the union outline runs along it best (:func:`_fit_rear`).
    """
    offs, depth, bulge, corners, skew = profile
    if not (np.isfinite(corners) and bulge < 0 and skew > max_skew):
        return _corner_cut(su, ou, cut, profile, reach, end_cut, max_skew), offs, depth
    # the cell ahead starts beyond the last cell's own rear (its leading corner)
    after = corners + float(depth.max()) + 1.0
    fit = _fit_rear(su, ou, cut, after, offs[1:-1], depth[1:-1], limit=limit)
    return (cut, offs, depth) if fit is None else fit


def _fit_rear(su, ou, cut, after, t_off, t_dep, *, limit=np.inf, tol=0.5, step=0.25):
    """Placement ``(c, offsets, depth)`` of a lopsided rear template (``t_off``
    ascending, ``t_dep`` recess behind the trailing corner) on the part of the
    union outline near ``cut`` that is the rear of the cell ahead; None if
    nothing fits.

    Every vertex within the template's span votes for the ``c`` that puts the
    curve through it; the votes are binned (``step`` px, smoothed over ``tol``)
    per mirror and offset shift (1-px steps): the best peak wins. ``c`` lies
    beyond ``after`` (the last cell's rear: its own free rear matches too), at
    most half a template span behind ``cut`` and one ahead of it, with the whole
    curve behind ``limit``.
    """
    span = float(t_off[-1] - t_off[0])
    lo_c = max(cut - 0.5 * span, after)
    hi_c = min(cut + span, limit - float(t_dep.max()))
    win = (su > lo_c - 1.0) & (su < hi_c + float(t_dep.max()) + 1.0)
    s_v = np.ascontiguousarray(su[win], dtype=np.float64)
    o_v = np.ascontiguousarray(ou[win], dtype=np.float64)
    if len(s_v) < 6:
        return None
    n_bins = int((hi_c - lo_c) / step)
    if n_bins < 2:
        return None
    k = max(1, int(round(tol / step)))
    kern = np.exp(-0.5 * (np.arange(-2 * k, 2 * k + 1) / k) ** 2)
    shifts = np.arange(float(ou.min() - t_off[0]) - 2.0, float(ou.max() - t_off[-1]) + 2.5)
    mirrored = (t_off[0] + t_off[-1] - t_off[::-1], t_dep[::-1].copy())
    best = (0.0, None)
    for off, dep in ((np.ascontiguousarray(t_off, dtype=np.float64),
                      np.ascontiguousarray(t_dep, dtype=np.float64)), mirrored):
        score, i, j = _rear_votes(s_v, o_v, off, dep, shifts, lo_c, step, n_bins, kern)
        if score > best[0]:
            best = (score, (lo_c + (i + 0.5) * step, off + shifts[j], dep))
    if best[1] is None:
        return None
    c, off, dep = best[1]
    # flat beyond the template's span (its outer lines' recess)
    return c, np.r_[off[0] - 1e3, off, off[-1] + 1e3], np.r_[dep[0], dep, dep[-1]]


@njit(cache=True, nogil=True)
def _rear_votes(s_v, o_v, off, dep, shifts, lo_c, step, n_bins, kern):
    """Best ``(score, bin, shift index)`` of :func:`_fit_rear`'s votes: each vertex
    within the template's span (moved across by a shift) votes for the bin of the
    ``c`` that puts the curve through it; votes smoothed by ``kern``."""
    best, best_i, best_j = 0.0, -1, -1
    votes = np.empty(n_bins)   # (zeroed for each shift below)
    half = len(kern) // 2
    for j in range(len(shifts)):
        votes[:] = 0.0
        n = 0
        for v in range(len(s_v)):
            o = o_v[v] - shifts[j]
            if o < off[0] or o > off[-1]:
                continue
            m = np.searchsorted(off, o)
            m = min(max(m, 1), len(off) - 1)
            f = (o - off[m - 1]) / (off[m] - off[m - 1])
            b = math.floor((s_v[v] - (dep[m - 1] + f * (dep[m] - dep[m - 1])) - lo_c) / step)
            if 0 <= b < n_bins:
                votes[b] += 1.0
                n += 1
        if n < 4:
            continue
        for i in range(n_bins):
            acc = 0.0
            for q in range(len(kern)):
                r = i + q - half
                if 0 <= r < n_bins:
                    acc += kern[q] * votes[r]
            if acc > best:
                best, best_i, best_j = acc, i, j
    return best, best_i, best_j


def _corner_cut(su, ou, cut, profile, reach, end_cut, max_skew):
    """Where the free-rear template sits at the junction whose width minimum is ``cut``.

    The width of the union outline drops abruptly at the rear corners of the
    cell ahead, but its minimum lies ~1 px behind them (the 1-px bins and the
    nose of the cell behind, which keeps narrowing). The corners themselves are
    the rear-most points of the union outline's sides just ahead of ``cut``,
    wider than the notch; the template (the last cell's free rear) is moved by
    the distance between those corner tips and its own. ``cut`` unchanged if
    either side shows no corner, or if the template has no cup.
    """
    bulge, corners, skew = profile[2], profile[3], profile[4]
    if not (np.isfinite(corners) and bulge < 0 and skew <= max_skew):
        # no cup (a flat or round rear: the narrowest point is the contact), a
        # lopsided one (a slipper's: fitted by _fit_rear instead), or no template
        # corners (flat fallback profile)
        return cut
    centres, wid = width_profile(su, ou)
    half = 0.5 * float(np.interp(cut, centres, wid))
    mid = 0.5 * (float(ou.max()) + float(ou.min()))
    # the same part of the sides (beyond the notch's half-width) at both ends
    here = _side_tips(su, ou, cut, cut + reach, mid, half)
    tips = _side_tips(su, ou, -np.inf, end_cut, mid, half)
    if not (np.isfinite(here) and np.isfinite(tips)):
        return cut
    return corners + (here - tips)


@njit(cache=True, nogil=True)
def _side_tips(su, ou, lo, hi, mid, min_abs):
    """Mean over the two sides (offset above / below ``mid``) of the smallest ``s``
    of the vertices in ``lo < s < hi`` at least ``min_abs`` from ``mid``; NaN if a
    side has none."""
    top, bottom = np.inf, np.inf
    for i in range(len(su)):
        if lo < su[i] < hi:
            d = ou[i] - mid
            if d >= min_abs:
                top = min(top, su[i])
            elif d <= -min_abs:
                bottom = min(bottom, su[i])
    if top == np.inf or bottom == np.inf:
        return np.nan
    return 0.5 * (top + bottom)


@njit(cache=True, nogil=True)
def _rear_crossings(su, ou, levels, limit):
    """Rear-most crossing (s < limit) of each line ``offset = level``; NaN if none."""
    out = np.empty(len(levels))
    for m in range(len(levels)):
        out[m] = np.inf
    k = len(su)
    for i in range(k):
        j = (i + 1) % k
        for m in range(len(levels)):
            o0, o1 = ou[i] - levels[m], ou[j] - levels[m]
            if (o0 <= 0.0) != (o1 <= 0.0):
                sc = su[i] + o0 / (o0 - o1) * (su[j] - su[i])
                if sc < limit and sc < out[m]:
                    out[m] = sc
    for m in range(len(levels)):
        if out[m] == np.inf:
            out[m] = np.nan
    return out


def end_profile(su, ou, first_cut):
    """The low-``s`` end of an outline, behind ``first_cut``.

    Returns
    -------
    offsets, depth : ndarray
        Recess of the end behind its corners (>= 0; a cup's shape) at these
        offsets, padded with 0 far outside.
    bulge : float
        How far the middle of the end sticks out beyond its corners (> 0 for a
        nose, ~0 for a flat rear, < 0 for a cup).
    corners, skew : float
        ``s`` of the corners (the rear-most crossing of the outermost lines) and
        the distance along the axis between the two, / the end's extent across
        (NaN: too few lines).
    """
    su = np.ascontiguousarray(su, dtype=np.float64)
    ou = np.ascontiguousarray(ou, dtype=np.float64)
    offs, depth, bulge, corners, skew = _end_profile_kernel(su, ou, float(first_cut))
    return offs, depth, float(bulge), float(corners), float(skew)


@njit(cache=True, nogil=True)
def _end_profile_kernel(su, ou, first_cut):
    """:func:`end_profile` compiled (13 lines across the end, as ``np.linspace``)."""
    # (np.empty and element assignments: np.array of a list and np.zeros are
    # compilations of their own)
    far = np.empty(2)
    far[0], far[1] = -1e9, 1e9
    none = np.empty(2)
    none[0], none[1] = 0.0, 0.0
    flat = (far, none, 0.0, np.nan, np.nan)
    n_end = 0
    lo, hi = np.inf, -np.inf
    for i in range(len(su)):
        if su[i] < first_cut:
            n_end += 1
            lo = min(lo, ou[i])
            hi = max(hi, ou[i])
    if n_end < 6:
        return flat
    step = (hi - lo) / 14.0
    levels = np.empty(13)
    for i in range(13):
        levels[i] = float(i + 1) * step + lo
    r = _rear_crossings(su, ou, levels, first_cut)
    n_good = 0
    for v in r:
        if np.isfinite(v):
            n_good += 1
    if n_good < 3 or not (np.isfinite(r[0]) and np.isfinite(r[-1])):
        return flat
    corners = min(r[0], r[-1])
    middle = np.inf   # np.nanmin(r[5:8]), in a loop (cheaper to compile)
    for i in range(5, 8):
        if r[i] < middle:
            middle = r[i]
    bulge = corners - (middle if middle < np.inf else np.nan)
    offs = np.empty(n_good + 2)
    depth = np.empty(n_good + 2)
    offs[0], offs[-1] = lo - 1e3, hi + 1e3
    depth[0], depth[-1] = 0.0, 0.0
    k = 1
    for i in range(13):
        if np.isfinite(r[i]):
            offs[k] = levels[i]
            depth[k] = max(r[i] - corners, 0.0)
            k += 1
    return offs, depth, bulge, corners, abs(r[0] - r[-1]) / (hi - lo)
