"""Track starts from chains of detections the linker did not continue.

A new track is predicted at the channel's prior pace until it has a velocity of
its own. A cell far faster (or slower) than the others when its track starts --
a follower closing in on its leader at 60-80 % above the pace -- lies beyond
the search range of that prediction, so each of its detections starts a new
track (or is taken by a track bridging a missed frame), and the track never gets
the two links that would give it a velocity. Its detections still betray it:
in consecutive frames, each one not continued from the frame before, they step
downstream by a nearly constant distance at the cell's offset. Such a chain
gives each of its detections a velocity hint; the channel is then linked again
with the hint as the velocity of a track seen once there
(:class:`rbcvision.link.predict._TrackVelocityPredictor`), and the track
continues with its own fitted velocity from its second link on.

Detections of tracks that were continued are never members past a chain's first
detection, so a chain forms only where the linker broke two or more steps in a
row; and the second look is kept only if it leaves fewer tracks starting or
ending in the middle of the view (:func:`unexplained_ends`), so a chain that joins
different cells lined up by chance is not kept.
"""

from __future__ import annotations

import numpy as np

#: detections a chain needs (two steps that agree)
MIN_CHAIN = 3


def chain_steps(frame: np.ndarray, s: np.ndarray, offset: np.ndarray, continued: np.ndarray,
                *, step_tol_px: float, offset_tol_px: float, max_departure_px: float,
                pace_px: float, margin_px: float, max_gap: int = 1) -> np.ndarray:
    """Velocity hint of each detection from the chain it belongs to.

    Parameters
    ----------
    frame : (n,) int ndarray
        Each detection's frame.
    s, offset : (n,) float ndarray
        Axial (downstream) and cross-axis positions (px).
    continued : (n,) bool ndarray
        True where the linker continued the detection's track from the frame
        before; such a detection may only start a chain, as may one the upstream
        end of the view explains (:func:`entering`).
    step_tol_px : float
        Largest change of the step (px per frame) between a chain's consecutive
        steps, > 0, and the largest distance of a member from where the chain
        predicts it.
    offset_tol_px : float
        Largest change of offset (px) from one member to the next, > 0.
    max_departure_px : float
        Largest departure of a chain's step from ``pace_px`` (px per frame), > 0.
    pace_px : float
        The channel's pace (px per frame, downstream).
    margin_px : float
        Distance (px) within which a cell at the upstream end may go unseen.
    max_gap : int
        Frames a chain may miss between members (the linker's memory), >= 0.

    Returns
    -------
    (n,) float ndarray
        The mean step (px per frame) of the longest chain through each detection
        (at least :data:`MIN_CHAIN` members; the first found wins a tie); NaN for
        detections in no chain.
    """
    n = len(frame)
    hint = np.full(n, np.nan)
    free = ~np.asarray(continued, bool) & ~entering(s, pace_px, margin_px)
    if n == 0 or free.sum() < MIN_CHAIN - 1:
        return hint
    by_frame = {int(t): np.flatnonzero(free & (frame == t)) for t in np.unique(frame[free])}
    chains = []
    # a head needs free detections in the frames just after it
    after = np.zeros(n, bool)
    for gap in range(1, max_gap + 2):
        after |= np.isin(frame + gap, list(by_frame))
    for head in np.flatnonzero(after).tolist():
        chain = _longest_from(head, frame, s, offset, free, by_frame, step_tol_px,
                              offset_tol_px, max_departure_px, pace_px, max_gap)
        if len(chain) >= MIN_CHAIN:
            chains.append(chain)
    used = np.zeros(n, bool)
    for chain in sorted(chains, key=len, reverse=True):   # longest first, then by head
        members = np.array(chain)
        if used[members].any():
            continue
        used[members] = True
        hint[members] = (s[members[-1]] - s[members[0]]) / (frame[members[-1]]
                                                            - frame[members[0]])
    return hint


def _longest_from(head, frame, s, offset, free, by_frame, step_tol, offset_tol, departure,
                  pace, max_gap) -> list[int]:
    """The longest chain starting at ``head`` (its members, in frame order)."""
    best = [head]
    for gap in range(1, max_gap + 2):
        for nxt in by_frame.get(int(frame[head]) + gap, ()):
            step = (s[nxt] - s[head]) / gap
            if (step <= 0 or abs(step - pace) > departure
                    or abs(offset[nxt] - offset[head]) > offset_tol):
                continue
            chain = _extend([head, nxt], step, frame, s, offset, by_frame, step_tol,
                            offset_tol, max_gap)
            if len(chain) > len(best):
                best = chain
    return best


def _extend(chain, step, frame, s, offset, by_frame, step_tol, offset_tol, max_gap):
    """``chain`` continued by the nearest free detections where it predicts them."""
    while True:
        last = chain[-1]
        found = None
        for gap in range(1, max_gap + 2):
            cand = by_frame.get(int(frame[last]) + gap)
            if cand is None or not len(cand):
                continue
            miss = np.abs(s[cand] - (s[last] + step * gap))
            ok = (miss <= step_tol) & (np.abs(offset[cand] - offset[last]) <= offset_tol)
            if ok.any():
                j = int(cand[ok][np.argmin(miss[ok])])
                found = (j, (s[j] - s[last]) / gap)
                break
        if found is None or abs(found[1] - step) > step_tol:
            return chain
        chain.append(found[0])
        step = found[1]


def entering(s: np.ndarray, v, margin_px: float) -> np.ndarray:
    """(n,) bool: a cell at ``s`` (px) moving at ``v`` (px per frame) was not in view
    the frame before (less than ``margin_px`` past the upstream end): the view
    explains a track starting there."""
    return s - v <= margin_px


def continued_from_before(frame: np.ndarray, particle: np.ndarray) -> np.ndarray:
    """(n,) bool: the detection's track has a detection in the frame before."""
    ok = particle >= 0
    key = particle.astype(np.int64) * (int(frame.max(initial=0)) + 2) + frame
    before = np.isin(key - 1, key[ok])
    return ok & before


def unexplained_ends(frame: np.ndarray, s: np.ndarray, particle: np.ndarray,
                     slope: np.ndarray, *, pace_px: float, view_px: float,
                     margin_px: float, frames: tuple[int, int]) -> int:
    """Tracks starting or ending where their cell was, or would be, in view.

    A track that starts at frame ``t`` (after the first of ``frames``) whose cell
    was in view at ``t - 1`` (its ``s`` minus its velocity more than
    ``margin_px`` past the upstream end), or that ends before the last of
    ``frames`` where its cell stays in view, was broken by the linker.

    Parameters
    ----------
    frame, s, particle : (n,) ndarray
        Each detection's frame, axial position (px) and track id (-1: unlinked,
        each such row a track of its own).
    slope : (n,) float ndarray
        Each detection's track velocity (px per frame; NaN: ``pace_px``).
    pace_px, view_px, margin_px : float
        The channel's pace (px per frame), the length of its axis in view (px)
        and the distance (px) within which a cell at an end may go unseen.
    frames : (int, int)
        First and last frame counted.

    Returns
    -------
    int
        Starts plus ends in the middle of the view.
    """
    ids = np.where(particle >= 0, particle, -1 - np.arange(len(particle)))
    v = np.where(np.isfinite(slope), slope, pace_px)
    order = np.lexsort((frame, ids))
    ids, f, x, v = ids[order], frame[order], s[order], v[order]
    first = np.r_[True, ids[1:] != ids[:-1]]
    last = np.r_[ids[1:] != ids[:-1], True]
    starts = first & (f > frames[0]) & ~entering(x, v, margin_px)
    ends = last & (f < frames[1]) & (x + v < view_px - margin_px)
    return int(starts.sum() + ends.sum())
