"""A second look at a channel's links, with the pace its tracks measured.

A track without a velocity of its own yet is predicted at a prior pace: the flow
estimate while the channel has no established tracks (its first frames), then
the running median of the established tracks' velocities. Where the cells move
at another pace than that prior -- the first frames' cells at another pace than
the later ones, whose pace the flow estimate (a median over frame pairs) gives;
a train entering at its own pace after a faster one -- new tracks restart or take
a neighbour's detection. Once the whole channel is linked, its tracks know the
pace of every stretch of the recording, looking ahead as well as back; where the
first pass's prior missed that pace, the channel is linked again with it from the
start, up to a few frames past the last miss, and the new links are joined to the
first pass's there.
"""

from __future__ import annotations

import numpy as np

from .predict import small_median

#: detections a track needs before its slope counts for the pace (the predictor
#: calls a fit of three detections established)
ESTABLISHED = 3
#: established tracks needed for a pace (as the predictor needs for its running median)
MIN_TRACKS = 3


def track_pace(frame: np.ndarray, particle: np.ndarray, slope: np.ndarray,
               frames: np.ndarray, reach: int) -> np.ndarray:
    """The pace of the tracks around each of ``frames``: a median of track slopes.

    Parameters
    ----------
    frame, particle : (n,) int ndarray
        Each detection's frame and track id (-1: unlinked).
    slope : (n,) float ndarray
        Each detection's track slope (px per frame, NaN for tracks seen once).
    frames : (m,) int ndarray
        Frames to give the pace of.
    reach : int
        Detections within this many frames of a frame count for its pace, >= 0.

    Returns
    -------
    (m,) float ndarray
        Median slope over the detections of established tracks (at least
        :data:`ESTABLISHED` detections) within ``reach`` frames (each track counts
        by its detections there); NaN where fewer than :data:`MIN_TRACKS` tracks
        are.
    """
    ok = (particle >= 0) & np.isfinite(slope)
    if ok.any():
        n = np.bincount(particle[ok])
        ok &= n[np.where(ok, particle, 0)] >= ESTABLISHED
    f, v, p = frame[ok], slope[ok], particle[ok]
    order = np.argsort(f, kind="stable")
    f, v, p = f[order], v[order], p[order]
    lo = np.searchsorted(f, frames - reach, side="left")
    hi = np.searchsorted(f, frames + reach, side="right")
    return np.array([small_median(v[a:b]) if len(set(p[a:b].tolist())) >= MIN_TRACKS else np.nan
                     for a, b in zip(lo, hi, strict=True)])


def relink_end(priors, pace_at, tol_px: float, margin: int) -> int | None:
    """Last frame to link again, or None: ``margin`` frames past the last missed prior.

    Parameters
    ----------
    priors : sequence of (frame, prior)
        The first pass's prior slope for new tracks at each predicted frame
        (:attr:`rbcvision.link.predict._TrackVelocityPredictor.priors`).
    pace_at : callable
        ``(m,) frames -> (m,)`` the tracks' pace there (:func:`track_pace`).
    tol_px : float
        A prior further than this from the pace (px per frame) missed it, > 0.
    margin : int
        Frames linked again past the last miss (the new tracks' fits then hold at
        the seam), >= 0.

    Returns
    -------
    int or None
        The frame of the last miss plus ``margin`` (it may lie past the last
        frame: all of it is linked again); None when no prior missed the pace.
    """
    if not len(priors):
        return None
    t = np.array([p[0] for p in priors], np.int64)
    prior = np.array([p[1] for p in priors])
    miss = np.abs(prior - pace_at(t)) > tol_px          # NaN pace: no miss
    if not miss.any():
        return None
    return int(t[miss][-1]) + margin


def splice(first: np.ndarray, second: np.ndarray, frame: np.ndarray, end: int,
           memory: int) -> np.ndarray:
    """Track ids: the second pass's up to frame ``end``, the first pass's after it.

    A second-pass track continues the first-pass track of its latest detection
    within ``memory`` frames of ``end`` whose first-pass track goes on after
    ``end`` (the latest such detection wins); any other second-pass track takes a
    new id.

    Parameters
    ----------
    first, second : (n,) int ndarray
        The two passes' ids (-1: unlinked; ``second`` is ignored after ``end``).
    frame : (n,) int ndarray
        Each row's frame.
    end : int
        Last frame linked again.
    memory : int
        Frames a track may miss (the linker's ``memory``).

    Returns
    -------
    (n,) int64 ndarray
    """
    out = first.astype(np.int64).copy()
    early = frame <= end
    goes_on = np.unique(first[(frame > end) & (first >= 0)])
    # anchors: rows near the seam of a first-pass track that goes on, latest first
    anchor = np.flatnonzero(early & (frame >= end - memory) & (second >= 0)
                            & np.isin(first, goes_on))
    anchor = anchor[np.argsort(-frame[anchor], kind="stable")]
    adopt: dict[int, int] = {}
    taken: set[int] = set()
    for r in anchor:
        b, a = int(second[r]), int(first[r])
        if b not in adopt and a not in taken:
            adopt[b] = a
            taken.add(a)
    fresh = int(max(first.max(initial=-1), second.max(initial=-1))) + 1
    ids = np.unique(second[early & (second >= 0)])
    new = {}
    for b in ids.tolist():
        if b in adopt:
            new[b] = adopt[b]
        else:
            new[b] = fresh
            fresh += 1
    rows = np.flatnonzero(early)
    out[rows] = [new.get(int(b), -1) if b >= 0 else -1 for b in second[rows]]
    # a first-pass track that lost its early rows to another id keeps its later ones
    return out
