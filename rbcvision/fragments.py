"""Signs that detections are parts of cells, not whole cells.

On optics the segmentation does not handle (relief, defocus rings, a dark crescent
beside a bright half), a cell comes out as two or more pieces: the detections then
have a second, small mode of sizes, and the small pieces sit beside another piece
of the same cell and move with it from frame to frame. Neither happens with whole
cells: touching or adhering cells are each about one cell size, and their centres
are about one cell length apart. :func:`check_fragments` measures both signs; the
pipeline reports them in ``summary.json`` (``fragments``) and warns when they are
strong, because a measurement that silently outlines half cells is worse than none.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy.spatial import cKDTree

#: a detection under this fraction of the typical cell area is "small"
SMALL_FRACTION = 0.5
#: the typical cell area: this percentile of the detections' areas (robust while
#: fewer than this share of the detections are fragments)
TYPICAL_PERCENTILE = 80.0
#: warn when more than this share of the detections are small ...
MAX_SMALL_SHARE = 0.15
#: ... or when more than this share sit beside a piece they move with
MAX_COMOVING_SHARE = 0.05
#: frames a pair of pieces must stay side by side to be "moving together"
MIN_PAIR_FRAMES = 3


@dataclass(frozen=True)
class FragmentReport:
    """What :func:`check_fragments` measured (``summary.json``'s ``fragments``).

    Attributes
    ----------
    typical_area_px2 : float
        The typical area of a detection (``TYPICAL_PERCENTILE``-th percentile), px².
    small_share : float
        Share of the detections smaller than ``SMALL_FRACTION`` of it.
    beside_share : float
        Share of the detections that are small and have another detection within one
        typical cell diameter in the same frame.
    comoving_share : float
        Share of the detections that are small and stay within one cell diameter of
        the same other track for at least ``MIN_PAIR_FRAMES`` frames.
    n_detections : int
        Detections looked at (not cut by the image border).
    """

    typical_area_px2: float
    small_share: float
    beside_share: float
    comoving_share: float
    n_detections: int

    @property
    def warning(self) -> str | None:
        """One line for the user, or None when the detections look like whole cells."""
        if self.n_detections < 20 or not (self.small_share > MAX_SMALL_SHARE
                                          or self.comoving_share > MAX_COMOVING_SHARE):
            return None
        return (f"detections look like parts of cells: {self.small_share:.0%} are under "
                f"half the typical cell area ({self.typical_area_px2:.0f} px2), "
                f"{self.comoving_share:.0%} move beside another piece; cells may be "
                "outlined in parts (look at the overlay; the optics may need "
                "[segment] settings)")

    def to_dict(self) -> dict:
        return {**asdict(self), "warning": self.warning}


def check_fragments(frame, x, y, area, particle, *, edge=None) -> FragmentReport:
    """Measure the signs of cells detected in parts.

    Parameters
    ----------
    frame, x, y, area, particle : (N,) array_like
        Frame index, centroid (px), outline area (px²) and track id (-1 unlinked)
        of every detection.
    edge : (N,) array_like of bool, optional
        Detections cut by the image border (left out: a cut cell is small).

    Returns
    -------
    FragmentReport
    """
    frame = np.asarray(frame, np.int64)
    keep = ~np.asarray(edge, bool) if edge is not None else np.ones(len(frame), bool)
    frame, particle = frame[keep], np.asarray(particle, np.int64)[keep]
    xy = np.column_stack([np.asarray(x, float)[keep], np.asarray(y, float)[keep]])
    area = np.asarray(area, float)[keep]
    n = len(frame)
    if n == 0:
        return FragmentReport(float("nan"), 0.0, 0.0, 0.0, 0)
    typical = float(np.percentile(area, TYPICAL_PERCENTILE))
    small = area < SMALL_FRACTION * typical
    reach = 2.0 * np.sqrt(typical / np.pi)   # one cell diameter
    beside, partner = _neighbours_within(frame, xy, reach)
    beside &= small
    return FragmentReport(typical, float(small.mean()), float(beside.mean()),
                          float(_comoving(beside, particle, partner).mean()), n)


def _neighbours_within(frame, xy, reach):
    """Per detection: whether another one of its frame lies within ``reach``, and the
    row of the nearest one (-1 if none)."""
    order = np.argsort(frame, kind="stable")
    bounds = np.flatnonzero(np.diff(frame[order])) + 1
    has = np.zeros(len(frame), bool)
    partner = np.full(len(frame), -1, np.int64)
    for rows in np.split(order, bounds):
        if len(rows) < 2:
            continue
        d, j = cKDTree(xy[rows]).query(xy[rows], k=2)
        near = d[:, 1] <= reach
        has[rows[near]] = True
        partner[rows[near]] = rows[j[near, 1]]
    return has, partner


def _comoving(beside, particle, partner):
    """Small detections beside the same other track in >= MIN_PAIR_FRAMES frames."""
    ok = beside & (particle >= 0) & (partner >= 0)
    ok[ok] &= particle[partner[ok]] >= 0
    if not ok.any():
        return np.zeros(len(beside), bool)
    rows = np.flatnonzero(ok)
    pairs = np.column_stack([particle[rows], particle[partner[rows]]])
    _, inverse, counts = np.unique(pairs, axis=0, return_inverse=True, return_counts=True)
    out = np.zeros(len(beside), bool)
    out[rows] = counts[inverse.ravel()] >= MIN_PAIR_FRAMES
    return out
