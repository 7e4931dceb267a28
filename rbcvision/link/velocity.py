"""Velocities of the cells along their tracks."""

from __future__ import annotations

import numpy as np
import pandas as pd


def track_velocity(linked: pd.DataFrame) -> np.ndarray:
    """Per-row velocity (px/frame) of its track: least-squares slope of ``s`` on ``frame``.

    Rows flagged ``edge`` (outline cut by the image border: centroid biased) are
    left out of a track's fit when it has at least two other rows. NaN for rows
    with ``particle`` -1 and for tracks seen in one frame only.
    """
    p = linked["particle"].to_numpy(np.int64)
    t = linked["frame"].to_numpy(float)
    s = linked["s"].to_numpy(float)
    ok = (p >= 0) & np.isfinite(s)
    out = np.full(len(linked), np.nan)
    if not ok.any():
        return out
    if "edge" in linked:
        inner = ok & ~linked["edge"].to_numpy(bool)
        n_inner = np.bincount(p[inner], minlength=p.max() + 1)
        fit = inner | (ok & (n_inner[np.maximum(p, 0)] < 2))
    else:
        fit = ok
    slope = _slopes(p[fit], t[fit], s[fit])
    out[ok] = slope.reindex(p[ok]).to_numpy()
    return out


def _slopes(p, t, s) -> pd.Series:
    """Least-squares slope of s on t per id (NaN with fewer than two distinct t)."""
    uniq, inv = np.unique(p, return_inverse=True)
    n = np.bincount(inv).astype(float)
    t0 = np.bincount(inv, t) / n        # centre first: sums of squares stay small
    s0 = np.bincount(inv, s) / n
    dt = t - t0[inv]
    ds = s - s0[inv]
    stt = np.bincount(inv, dt * dt)
    sts = np.bincount(inv, dt * ds)
    with np.errstate(invalid="ignore", divide="ignore"):
        slope = np.where(stt > 0, sts / stt, np.nan)
    return pd.Series(slope, index=uniq)


#: ``window=0`` (adaptive): each track's window spans about this many px of its travel
AUTO_SPAN_PX = 150.0
#: ... within these many detections (odd: centred on the row)
AUTO_FRAMES = (5, 21)


def cell_velocities(linked: pd.DataFrame, window: int = 5) -> tuple[np.ndarray, np.ndarray]:
    """Each row's own velocity (px/frame) and its standard error, from its own track.

    Parameters
    ----------
    linked : DataFrame
        ``particle`` (-1: unlinked), ``frame``, ``s`` (px, sub-pixel), optional
        ``edge`` (outline cut by the image border).
    window : int
        Detections of the track in each fit (>= 2): centred on the row, shifted
        to lie inside the track at its ends (one-sided there) and on either side
        of an abrupt change of velocity (:func:`kink_segments`); the whole track
        (segment) if it is shorter. 0: chosen per track by
        :func:`adaptive_windows` from its displacement per frame.

    Returns
    -------
    velocity, error : (n,) ndarray
        ds/dframe at the row's frame of a least-squares fit of ``s`` on ``frame``
        over the row's window (a parabola where its curvature is measured, else a
        line), and
        its standard error from the fit's residuals (NaN without residual degrees
        of freedom); both NaN for unlinked rows and tracks seen once.

    Notes
    -----
    As in :func:`track_velocity`, rows flagged ``edge`` (centroid biased) are left
    out of the fits of a track with at least two other rows; they take the
    velocity of the nearest fitted row of their track. Sums are taken over the
    window's offsets (``window`` vector passes), each centred on the row's own
    detection, so the residuals keep their sub-pixel precision.
    """
    n = len(linked)
    vel, err = np.full(n, np.nan), np.full(n, np.nan)
    if not n:
        return vel, err
    p = linked["particle"].to_numpy(np.int64)
    t = linked["frame"].to_numpy(float)
    s = linked["s"].to_numpy(float)
    ok = (p >= 0) & np.isfinite(s)
    if not ok.any():
        return vel, err
    fit = ok.copy()
    if "edge" in linked:
        inner = ok & ~linked["edge"].to_numpy(bool)
        n_inner = np.bincount(p[inner], minlength=p.max() + 1)
        fit = inner | (ok & (n_inner[np.maximum(p, 0)] < 2))
    rows = np.flatnonzero(fit)
    rows = rows[np.lexsort((t[rows], p[rows]))]
    if int(window) == 0:
        win = adaptive_windows(p[rows], t[rows], s[rows])
    else:
        win = np.full(len(rows), int(window))
    fv, fe, var = _window_fits(p[rows], t[rows], s[rows], win)
    seg = kink_segments(p[rows], t[rows], s[rows], win, var=var)
    if seg[-1] + 1 > len(np.unique(p[rows])):     # cut somewhere: fit the segments
        fv, fe, _ = _window_fits(seg, t[rows], s[rows], win)
    vel[rows], err[rows] = fv, fe
    rest = np.flatnonzero(ok & ~fit)
    if len(rest):
        span = t.max() - t.min() + 2.0
        key = p[rows] * span + (t[rows] - t.min())
        want = p[rest] * span + (t[rest] - t.min())
        j = np.clip(np.searchsorted(key, want), 1, max(len(key) - 1, 1))
        lo = np.clip(j - 1, 0, len(key) - 1)
        hi = np.clip(j, 0, len(key) - 1)
        near = np.where(np.abs(key[lo] - want) <= np.abs(key[hi] - want), lo, hi)
        same = p[rows][near] == p[rest]
        vel[rest[same]] = fv[near[same]]
        err[rest[same]] = fe[near[same]]
    return vel, err


def adaptive_windows(p, t, s) -> np.ndarray:
    """Each row's window (detections) from its track's displacement per frame.

    Rows sorted by track ``p``, then frame ``t``; ``s`` in px. The window is the
    odd number of detections over which the track travels ``AUTO_SPAN_PX``, within
    ``AUTO_FRAMES``.

    Notes
    -----
    Two errors pull the window apart. The detections' scatter (a fraction of a
    pixel, whatever the flow) gives the fitted slope a relative error that falls
    as the distance travelled over the window grows; changes of the velocity the
    fit's parabola does not follow (a follower held at its leader's gap) are
    averaged in over a longer time. At ~100 px per frame (30 fps) five detections
    already span 500 px and more only average changes in; at ~10 px per frame
    (300 fps) the scatter dominates up to ~20 detections. A span in pixels sets
    the first without knowing the frame rate; the upper bound limits the second.
    """
    n = len(p)
    if not n:
        return np.zeros(0, np.int64)
    start = np.flatnonzero(np.r_[True, p[1:] != p[:-1]])
    track = np.repeat(np.arange(len(start)), np.diff(np.r_[start, n]))
    with np.errstate(invalid="ignore", divide="ignore"):
        step = np.abs(np.diff(s) / np.diff(t))
    step = np.where(np.diff(track) == 0, step, np.nan)
    per_track = pd.Series(step).groupby(track[:-1]).median().reindex(range(len(start)))
    lo, hi = AUTO_FRAMES
    with np.errstate(invalid="ignore", divide="ignore"):
        k = np.ceil(AUTO_SPAN_PX / per_track.to_numpy(float))
    k = np.clip(np.nan_to_num(k, nan=lo, posinf=hi), lo, hi).astype(np.int64)
    k += 1 - k % 2                                       # odd: centred on the row
    return np.minimum(k, hi)[track]


#: A track's local fit crosses a kink where its residual variance is more than this many
#: times the typical one (the median over all rows of all tracks, or over the track's
#: own rows where that is larger and it has three windows of them). With the detections'
#: scatter alone a fit of 2 degrees of freedom (5 points, a parabola) exceeds it in ~1e-3
#: of rows, 3 or more in fewer (a cut there only makes the fits beside it one-sided:
#: noisier, not biased); a follower stopped at its leader's gap within the window puts
#: it at 30-1000 times (0.6 um/frame of velocity change against ~0.05 um of scatter at
#: 300 fps).
KINK_RATIO = 10.0
#: ... and the typical variance is at least this scatter squared (px): residuals of
#: exact data (rounding only) are not kinks
MIN_SCATTER_PX = 0.01
#: rows a cut leaves on either side at least: a line through two rows fits any outlier
#: exactly, so a cut beside one would be "the best fit" of a track without a kink
MIN_SIDE = 3


def kink_segments(p, t, s, window: np.ndarray, *, var=None) -> np.ndarray:
    """Tracks cut where their velocity changes abruptly: a segment id per row.

    Rows sorted by track ``p``, then frame ``t``; ``window`` as for
    :func:`_window_fits`. A local fit across an abrupt change (a follower held at
    its leader's gap, a pair's gap that stops closing) averages the velocities
    before and after it over the window, so the rows next to it get velocities
    between the two. Where consecutive rows' centred fits have ``KINK_RATIO``
    times the typical residual variance (the median over all rows, or over the
    track's own where larger and it has three windows of rows), the track is cut
    between the two rows of that stretch where two lines, over up to a window of
    rows on either side, fit best; the fits then stay on their side, one-sided at
    the cut as at a track's end (the essentially non-oscillatory choice of
    numerical schemes for piecewise smooth data). Each side keeps at least
    ``MIN_SIDE`` rows. ``var``: the centred fits' residual variances, where the
    caller has them (:func:`_window_fits`).
    """
    n = len(p)
    if n == 0:
        return np.zeros(0, np.int64)
    if var is None:
        var = _window_fits(p, t, s, window)[2]
    new_track = np.r_[True, p[1:] != p[:-1]]
    if not np.isfinite(var).any():
        return np.cumsum(new_track) - 1
    # the scatter: the recording's, pooled over all tracks, or a track's own (the
    # median over its rows) where that is larger and the track has rows enough for a
    # kink's few to be outvoted (the scatter differs between tracks: cells entering
    # the view, shapes); a short track's own median would hold its kink
    pooled = max(float(np.nanmedian(var)), MIN_SCATTER_PX ** 2)
    rows = pd.Series(var).groupby(p)
    own = rows.transform("median").to_numpy()
    long = rows.transform("size").to_numpy() >= 3 * window
    typical = np.where(long & (own > pooled), own, pooled)
    with np.errstate(invalid="ignore"):
        high = var > KINK_RATIO * typical
    cut = new_track.copy()
    if high.any():
        track_of = np.cumsum(new_track) - 1
        starts = np.flatnonzero(new_track)
        ends = np.r_[starts[1:], n]
        run_start = np.flatnonzero(high & ~np.r_[False, high[:-1] & ~new_track[1:]])
        for r0 in run_start:      # per stretch of kinked fits: rare, a loop is fine
            r1 = r0
            while r1 + 1 < n and high[r1 + 1] and not new_track[r1 + 1]:
                r1 += 1
            k = track_of[r0]
            b = _best_cut(t, s, starts[k], ends[k], r0, r1 + 1, int(window[r0]))
            if b is not None:
                cut[b] = True
    return np.cumsum(cut) - 1


def _best_cut(t, s, lo, hi, r0, r1, m):
    """The row ``b`` in ``r0..r1`` (of a track's rows ``lo..hi-1``) before which two
    lines over up to ``m`` rows on either side fit with the least summed residuals;
    None where a side would keep fewer than ``MIN_SIDE`` rows."""
    best, best_rss = None, np.inf
    for b in range(max(r0, lo + MIN_SIDE), min(r1, hi - MIN_SIDE) + 1):
        rss = _line_rss(t[max(lo, b - m):b], s[max(lo, b - m):b]) \
            + _line_rss(t[b:min(hi, b + m)], s[b:min(hi, b + m)])
        if rss < best_rss:
            best, best_rss = b, rss
    return best


def _line_rss(t, s) -> float:
    """Residual sum of squares of the least-squares line through ``(t, s)``."""
    dt, ds = t - t.mean(), s - s.mean()
    ctt = float(dt @ dt)
    return float(ds @ ds - (dt @ ds) ** 2 / ctt) if ctt > 0 else 0.0


def _window_fits(p, t, s, window: np.ndarray):
    """Local fits over each row's window of its track (rows sorted by track, frame).

    The model is ``s = b0 + b1 dt + b2 dt^2`` with ``dt`` from the row's own frame,
    so ``b1`` is the velocity at the row itself: at the ends of a track, where the
    window is one-sided, a velocity that changes along the track does not bias it
    as a line's slope would. Where the curvature ``b2`` is not measured (within two
    standard errors of zero, or fewer than four points) the line's slope is
    taken: it is the less noisy. Returns the velocity, its standard error and the
    fit's residual variance (NaN without residual degrees of freedom).
    """
    n = len(p)
    start = np.flatnonzero(np.r_[True, p[1:] != p[:-1]])
    length = np.diff(np.r_[start, n])
    track = np.repeat(np.arange(len(start)), length)
    first, size = start[track], length[track]
    m = np.minimum(window, size)                          # points in each window
    i = np.arange(n) - first                              # position in the track
    a = first + np.clip(i - (m - 1) // 2, 0, size - m)    # window start (shifted at ends)
    sums = np.zeros((n, 5))                               # sum of dt^k, k = 0..4
    mom = np.zeros((n, 3))                                # sum of dt^k ds, k = 0..2
    sss = np.zeros(n)
    for j in range(min(int(window.max()), int(size.max()))):
        use = j < m
        k = np.where(use, a + j, 0)
        dt = np.where(use, t[k] - t, 0.0)
        ds = np.where(use, s[k] - s, 0.0)
        powers = use[:, None] * dt[:, None] ** np.arange(5)
        sums += powers
        mom += powers[:, :3] * ds[:, None]
        sss += ds * ds
    quad = m >= 4
    deg = np.where(quad, 3, 2)                            # coefficients fitted
    a_mat = sums[:, [[0, 1, 2], [1, 2, 3], [2, 3, 4]]]    # normal equations (n, 3, 3)
    a_mat[~quad, 2, :] = a_mat[~quad, :, 2] = 0.0
    a_mat[~quad, 2, 2] = 1.0
    rhs = np.where(quad[:, None], mom, mom * [1.0, 1.0, 0.0])
    ok = (m >= 2) & (np.abs(np.linalg.det(a_mat)) > 1e-12)
    a_mat[~ok] = np.eye(3)
    coef = np.linalg.solve(a_mat, rhs[..., None])[..., 0]
    inv11 = np.linalg.inv(a_mat)[:, 1, 1]
    inv22 = np.linalg.inv(a_mat)[:, 2, 2]
    dof = m - deg
    with np.errstate(invalid="ignore", divide="ignore"):
        rss = np.maximum(sss - (coef * rhs).sum(1), 0.0)
        var = rss / np.maximum(dof, 1)
        # the parabola only where its curvature is measured (> 2 standard errors): a
        # line's slope is the less noisy where the velocity does not change
        curved = quad & (dof > 0) & (coef[:, 2] ** 2 > 4.0 * var * inv22)
        ctt = sums[:, 2] - sums[:, 1] ** 2 / m
        line = (mom[:, 1] - sums[:, 1] * mom[:, 0] / m) / ctt
        line_rss = np.maximum(sss - mom[:, 0] ** 2 / m - line * (mom[:, 1] - sums[:, 1]
                                                                  * mom[:, 0] / m), 0.0)
        line_se = np.where(m > 2, np.sqrt(line_rss / np.maximum(m - 2, 1) / ctt), np.nan)
        se = np.where(curved, np.sqrt(var * inv11), line_se)
        slope = np.where(curved, coef[:, 1], line)
        fit_var = np.where(curved, var, line_rss / np.maximum(m - 2, 1))
        fit_var = np.where(np.where(curved, dof, m - 2) > 0, fit_var, np.nan)
    return (np.where(ok, slope, np.nan), np.where(ok, se, np.nan),
            np.where(ok, fit_var, np.nan))
