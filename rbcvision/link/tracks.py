"""The tracks table: one row per track."""

from __future__ import annotations

import numpy as np
import pandas as pd

from .velocity import track_velocity


def summarize_tracks(linked: pd.DataFrame) -> pd.DataFrame:
    """One row per track, in pixels and frames.

    Returns
    -------
    DataFrame
        ``particle``, ``channel``, ``first_frame``, ``last_frame``, ``n_frames``,
        ``velocity`` (px/frame: the track's mean velocity, the slope of a line fit of
        ``s`` on ``frame`` over the whole track (without ``s``: the mean of its rows'
        ``velocity``), rows cut by the border left out: a
        better estimate of the mean than the mean of the rows' local fits, whose
        noise does not average out over their overlapping windows; NaN outside
        every channel, where rows have no ``velocity``), ``velocity_sd`` (the
        standard deviation of its rows' own ``velocity`` along the track; NaN from
        one row),
        ``mean_offset`` (px), ``shape`` (most frequent label).
    """
    cols = {"particle": "int64", "channel": "int64", "first_frame": "int64",
            "last_frame": "int64", "n_frames": "int64", "velocity": "float64",
            "velocity_sd": "float64", "mean_offset": "float64", "shape": "string"}
    tracked = linked[linked["particle"] >= 0]
    if len(tracked) == 0:
        return pd.DataFrame({c: pd.Series(dtype=d) for c, d in cols.items()})
    g = tracked.groupby("particle", sort=True)
    if "s" in tracked:
        axial = np.isfinite(tracked["velocity"].to_numpy(float))
        slope = np.where(axial, track_velocity(tracked), np.nan)
        velocity = pd.Series(slope, index=tracked.index).groupby(tracked["particle"]).first()
    else:   # no positions: the rows' velocities are all there is
        velocity = g["velocity"].mean()
    shape = (tracked.groupby(["particle", "shape"]).size().rename("k").reset_index()
             .sort_values(["particle", "k", "shape"], ascending=[True, False, True])
             .drop_duplicates("particle").set_index("particle")["shape"]
             if "shape" in tracked else None)
    table = pd.DataFrame({
        "channel": g["channel"].first(),   # linked per channel: one per track
        "first_frame": g["frame"].min(), "last_frame": g["frame"].max(),
        "n_frames": g["frame"].nunique(), "velocity": velocity,
        "velocity_sd": g["velocity"].std(),
        "mean_offset": g["offset"].mean(),
    })
    table["shape"] = shape.reindex(table.index) if shape is not None else ""
    return table.reset_index()[list(cols)].astype(cols)
