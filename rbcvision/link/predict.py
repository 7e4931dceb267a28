"""The per-track predictor trackpy calls to place each track in the next frame."""

from __future__ import annotations

import numpy as np
from numba import njit

from ..selection import median_inplace


class _TrackVelocityPredictor:
    """trackpy predictor: each track continues along a line fitted to its latest positions.

    The line is a least-squares fit of position on frame over the track's last
    ``window`` detections. Extrapolating from the last position at the last
    step's velocity (trackpy's :class:`~trackpy.predict.NearestVelocityPredict`)
    doubles a misplaced detection's error in the prediction, and a split line
    that flips the other way the frame after triples it (inside a rouleau a
    wrong split puts a centroid 5-6 px off: 17 px, beyond the 14-px search
    range). With ``pool`` the slope is the median of the fitted slopes of the
    tracks within ``neighbour_px`` (itself included): a rouleau's cells move
    together, and a young track's own slope carries its misplaced detection in
    full. ``neighbour_px`` is about one cell length: only touching cells (one
    rouleau, one pace) are pooled, never a follower that closes in on its leader
    at its own pace. A track seen once takes that median (without ``pool``: the
    nearest fitted track's slope), else the prior :attr:`prior`: zero (the flow,
    in de-flowed coordinates) without ``pool``; with it, the running median of the
    established tracks' slopes over the latest ``HISTORY`` calls (weighted by their
    tracks) -- the pace of the channel's cells over a stretch of the recording, not
    of whichever group fills the view now, and right where the flow estimate is
    not (a train's spacing can alias its cross-correlation by one spacing). Only
    the tracks trackpy passes in (alive, or within memory) are kept, so the state
    does not grow with the recording. With ``pool`` (channels: single file) a follower touching its
    leader is also predicted no nearer to it than it is now
    (:func:`_hold_behind_leaders`): once caught up it moves at the leader's pace,
    which its own fit, still carrying the faster steps, does not know yet.

    With ``pace`` (a callable: frame -> axial slope) the prior is ``pace(t1)`` at
    every call instead: a second look at a channel knows the pace its tracks
    measured around each frame (:mod:`rbcvision.link.relink`). :attr:`priors`
    keeps each call's frame and prior.

    After each call :attr:`spread` holds the robust spread (px per frame: 1.4826
    times the median absolute deviation) of the established tracks' axial slopes,
    over the latest calls: the spread of velocities between tracks, which sets the
    search range of the tracks that have no velocity of their own yet.
    """

    #: calls whose spreads are pooled into :attr:`spread`
    HISTORY = 50

    def __init__(self, ndim: int, neighbour_px: float, window: int, pool: bool, *,
                 pace=None, hints=None):
        self.ndim, self.neighbour_px, self.window, self.pool = ndim, neighbour_px, window, pool
        self.pace = pace
        #: (frame, *position) of a detection -> the axial slope a track seen only there
        #: takes (:mod:`rbcvision.link.chains`)
        self.hints = hints or {}
        #: per call: the frame predicted and the prior's axial slope (px per frame)
        self.priors: list[tuple[int, float]] = []
        self.index: dict[int, int] = {}                 # track id -> row of the arrays
        self.t = np.empty((0, window))                  # frames, oldest first, NaN-padded
        self.pos = np.empty((0, window, ndim))
        self._spreads: list[tuple[float, int]] = []     # (spread, tracks) of latest calls
        self.spread = np.nan
        self._medians: list[tuple[float, int]] = []     # (median slope, tracks) likewise
        self.prior = np.zeros(ndim)

    def __call__(self, t1, points):
        points = list(points)
        n = len(points)
        tid = [p.track.id for p in points]
        pos = np.array([p.pos for p in points], dtype=float).reshape(n, self.ndim)
        t = np.array([p.t for p in points], dtype=float)
        row = np.array([self.index.get(i, -1) for i in tid], dtype=np.int64)
        if self.pace is not None:
            self.prior[0] = self.pace(t1)
        self.priors.append((int(t1), float(self.prior[0])))
        self.t, self.pos, out, vel, cnt = _line_predict(self.t, self.pos, row, pos, t,
                                                        float(t1), self.neighbour_px**2,
                                                        self.pool, self.prior)
        self.index = dict(zip(tid, range(n), strict=True))
        self._observe(vel[cnt >= 3, 0])
        if self.hints:
            self._hinted(out, pos, t, float(t1), vel[:, 0], cnt)
        return out

    def _hinted(self, out, pos, t, t1, vel, cnt) -> None:
        """Predictions of tracks seen once moved to their chain's slope (in place).

        A track seen once at a hinted detection takes its hint; one seen once
        elsewhere, with no fitted track but hinted ones within ``neighbour_px``,
        takes their median (a rouleau moves together)."""
        hint = np.array([self.hints.get((int(tt), *map(float, p)), np.nan)
                         for tt, p in zip(t, pos, strict=True)])
        once = cnt == 1
        hinted = once & np.isfinite(hint)
        if not hinted.any():
            return
        near = ((pos[:, None, :] - pos[None, :, :]) ** 2).sum(-1) <= self.neighbour_px**2
        same = t[:, None] == t[None, :]
        for i in np.flatnonzero(once):
            if hinted[i]:
                v = hint[i]
            else:
                reach = near[i] & same[i]
                if (reach & np.isfinite(vel)).any() or not (reach & hinted).any():
                    continue
                v = float(np.median(hint[reach & hinted]))
            out[i, 0] = pos[i, 0] + v * (t1 - t[i])

    def _observe(self, slopes: np.ndarray) -> None:
        """Add this call's spread of established slopes to :attr:`spread`."""
        slopes = slopes[np.isfinite(slopes)]
        if slopes.size >= 3:
            spread = (spread_between(slopes), slopes.size)
            self._spreads = (self._spreads + [spread])[-self.HISTORY:]
            self.spread = _weighted_median(self._spreads)
            if self.pool and self.pace is None:
                self._medians = (self._medians
                                 + [(small_median(slopes), slopes.size)])[-self.HISTORY:]
                self.prior[0] = _weighted_median(self._medians)


def small_median(x: np.ndarray) -> float:
    """Median of a few finite values ((n,) float, n >= 1), equal to ``np.median``'s.

    A sort and the mean of the middle two: ``np.median``'s generic path costs
    ten times as much on the ~10 slopes the predictor sees at every frame."""
    x = np.sort(x)
    h = x.size // 2
    return float(x[h]) if x.size % 2 else float((x[h - 1] + x[h]) / 2)


#: MAD to standard deviation for Gaussian scatter
_MAD = 1.4826


def spread_between(slopes: np.ndarray) -> float:
    """Robust spread of velocities between tracks: 1.4826 times the median absolute
    deviation of ``slopes`` ((n,) float, px per frame, all finite); NaN with fewer than
    three (no spread to measure)."""
    if slopes.size < 3:
        return np.nan
    return _MAD * small_median(np.abs(slopes - small_median(slopes)))


def _weighted_median(pairs) -> float:
    """Median of the values of ``(value, weight)`` pairs, weighted."""
    value = np.array([a for a, _ in pairs])
    weight = np.array([b for _, b in pairs], float)
    order = np.argsort(value)
    cum = np.cumsum(weight[order])
    return float(value[order][np.searchsorted(cum, 0.5 * cum[-1])])


@njit(cache=True, nogil=True)
def _line_predict(old_t, old_p, row, pos, t, t1, near2, pool, prior):
    """Histories joined by the new detections, and each row's position at ``t1``.

    ``old_t`` (m, k) frames (NaN: none, oldest first) and ``old_p`` (m, k, d)
    positions of the tracks of the last call; ``row`` (n,) each point's row in
    them (-1: new track), ``pos`` (n, d) and ``t`` (n,) its last detection.
    Returns the new ``(n, k)`` and ``(n, k, d)`` histories, the ``(n, d)``
    predictions, the ``(n, d)`` fitted slopes and ``(n,)`` detections in each fit.
    A kernel: ~10 small tracks a frame, where numpy's per-call
    overhead would cost ten times the arithmetic.
    """
    n, k = row.shape[0], old_t.shape[1]
    d = pos.shape[1]
    # Element loops and no np.full/np.median: numba compiles those generic array
    # functions (their shape checks format error strings) in seconds on a first run.
    hist_t = np.empty((n, k))
    hist_p = np.empty((n, k, d))
    vel = np.empty((n, d))
    base = np.empty((n, d))      # the fitted line's mean position, at frame tm
    tm = np.empty(n)
    count = np.empty(n, np.int64)   # (each set below)
    for i in range(n):
        tm[i] = t[i]
        for c in range(d):
            vel[i, c] = np.nan
        j = row[i]
        for q in range(k):
            hist_t[i, q] = old_t[j, q] if j >= 0 else np.nan
            for c in range(d):
                hist_p[i, q, c] = old_p[j, q, c] if j >= 0 else np.nan
        if not (j >= 0 and t[i] <= hist_t[i, k - 1]):   # a new detection (not memory)
            for q in range(k - 1):
                hist_t[i, q] = hist_t[i, q + 1]
                for c in range(d):
                    hist_p[i, q, c] = hist_p[i, q + 1, c]
            hist_t[i, k - 1] = t[i]
            for c in range(d):
                hist_p[i, k - 1, c] = pos[i, c]
        cnt, st = 0, 0.0
        for q in range(k):
            if hist_t[i, q] == hist_t[i, q]:
                cnt += 1
                st += hist_t[i, q]
        tm[i] = st / cnt
        count[i] = cnt
        stt = 0.0
        for q in range(k):
            if hist_t[i, q] == hist_t[i, q]:
                stt += (hist_t[i, q] - tm[i]) ** 2
        for c in range(d):
            sp = 0.0
            for q in range(k):
                if hist_t[i, q] == hist_t[i, q]:
                    sp += hist_p[i, q, c]
            base[i, c] = sp / cnt
            if stt > 0:
                sv = 0.0
                for q in range(k):
                    if hist_t[i, q] == hist_t[i, q]:
                        sv += (hist_t[i, q] - tm[i]) * (hist_p[i, q, c] - base[i, c])
                vel[i, c] = sv / stt
        if stt == 0:         # seen once: extrapolate from the detection itself
            tm[i] = t[i]
            for c in range(d):
                base[i, c] = pos[i, c]
    buf = np.empty(n)
    out = np.empty((n, d))
    for i in range(n):
        for c in range(d):
            v = vel[i, c]
            if pool or v != v:
                # the median over fitted tracks within reach (pool), or the nearest one's
                # (m starts as np.int64: from a literal 0 numba would type the
                # median's call with that constant first and compile it once more)
                m, best, vbest = np.int64(0), np.inf, np.nan
                for j in range(n):
                    if vel[j, 0] != vel[j, 0]:
                        continue
                    if pool and _closing_in(i, j, vel, pos, t, near2):
                        continue
                    r2 = 0.0
                    for e in range(d):
                        r2 += (pos[j, e] - pos[i, e]) ** 2
                    if r2 <= near2:
                        buf[m] = vel[j, c]
                        m += 1
                        if r2 < best:
                            best, vbest = r2, vel[j, c]
                if pool:
                    v = median_inplace(buf, m) if m else prior[c]
                else:
                    v = vbest if m else prior[c]
            out[i, c] = base[i, c] + v * (t1 - tm[i])
    if pool:
        _hold_behind_leaders(out, pos, t, near2)
    return hist_t, hist_p, out, vel, count


@njit(cache=True, nogil=True)
def _closing_in(i, j, vel, pos, t, near2):
    """Track ``j`` is a follower closing in on track ``i``, its leader: seen with it,
    in its file, behind it within ``sqrt(near2)``, and faster along the axis by more
    than half that distance per frame (it will touch the leader within a frame).

    Such a follower does not move with its leader: pooled into the leader's slope it
    would throw the leader's prediction ahead by a fraction of their difference, times
    the frames since the middle of the fit (a follower 40 px per frame faster that
    stops behind its leader: 50 px, beyond the search), while the follower itself is
    held behind the leader (:func:`_hold_behind_leaders`). Slopes that differ by a
    misplaced split's few px per frame stay pooled."""
    if j == i or vel[i, 0] != vel[i, 0] or t[j] != t[i]:
        return False
    near = np.sqrt(near2)
    gap = pos[i, 0] - pos[j, 0]
    return (0 < gap < near and abs(pos[j, 1] - pos[i, 1]) < 0.4 * near
            and vel[j, 0] - vel[i, 0] > 0.5 * near)


@njit(cache=True, nogil=True)
def _hold_behind_leaders(out, pos, t, near2):
    """A follower touching its leader is predicted no nearer to it than it is now,
    one further back no nearer than a cell length behind the leader's prediction.

    In single file a cell cannot pass through the one ahead: a follower that
    caught up is held at its leader's pace, and its own line fit, still carrying
    the faster steps before the contact, would throw its prediction a spacing
    or more ahead. ``out`` (n, d) predictions are capped in place, downstream
    first (a held cell holds the one behind it), for pairs seen in the same
    frame less than 0.4 ``sqrt(near2)`` apart across the axis: by the gap between
    them where it is less than ``sqrt(near2)``, else by ``0.8 sqrt(near2)`` (a
    cell length at the default pool reach) behind the leader's prediction: a
    follower closing in from further back (a pair at 100 px per frame reaching a
    train at 69) stops there, and its fit alone would throw it onto the leader.
    """
    n = out.shape[0]
    near = np.sqrt(near2)
    # downstream first (ties in any order: a leader lies strictly ahead); an insertion
    # sort, as np.argsort's numba overload alone costs ~4 s of a first run's compile
    order = np.empty(n, np.int64)
    for a in range(n):
        b = a
        while b > 0 and pos[order[b - 1], 0] < pos[a, 0]:
            order[b] = order[b - 1]
            b -= 1
        order[b] = a
    for a in range(n):
        i = order[a]
        best, lead = np.inf, -1
        for b in range(a):
            j = order[b]
            gap = pos[j, 0] - pos[i, 0]
            if (t[j] == t[i] and 0 < gap < best
                    and abs(pos[j, 1] - pos[i, 1]) < 0.4 * near):
                best, lead = gap, j
        if lead >= 0 and best < near:
            out[i, 0] = min(out[i, 0], out[lead, 0] - best)
        elif lead >= 0:
            # further back: it may close in, but not pass into its leader (one cell
            # length, near / 1.25 at the default pool reach, behind its prediction)
            out[i, 0] = min(out[i, 0], out[lead, 0] - 0.8 * near)
