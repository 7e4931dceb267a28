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
