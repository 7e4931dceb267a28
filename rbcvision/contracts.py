"""The tables that pass between stages and out of ``rbcvision process``.

Column names are the contract (as in trackpy). Every public column that is not
in pixels or frames carries its unit in its name. An empty result is an empty
DataFrame with the full schema, never ``None``. docs/ARCHITECTURE.md describes
each column; :data:`SCHEMAS` is the machine-readable form and the tests check
that the two agree.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from . import shapes as _shapes
from .errors import RbcVisionError
from .shapes import SHAPES

CLUSTER_KINDS = ("single", "hydrodynamic", "adhering", "mixed")

# name -> (dtype, description). Order is the column order of the written table.
CELLS = {
    "frame": ("int64", "0-based index of the frame in the input"),
    "x_px": ("float64", "centroid column, pixel centres at integers"),
    "y_px": ("float64", "centroid row, pixel centres at integers"),
    "particle": ("int64", "track id, -1 if unlinked"),
    "channel": ("int64", "channel id, -1 if outside every channel"),
    "s_um": ("float64", "centroid along the channel axis, 0 at the upstream edge of the view"),
    "offset_um": ("float64", "signed centroid distance from the axis, + to the left downstream"),
    "length_um": ("float64", "extent along the axis"),
    "width_um": ("float64", "extent across the axis"),
    "area_um2": ("float64", "area inside the outline"),
    "velocity_um_s": ("float64", "the cell's own ds/dt: line fit of s over the frames around "
                      "this one on its track, + downstream"),
    "velocity_err_um_s": ("float64", "standard error of velocity_um_s from the fit's residuals "
                          "(NaN from two frames)"),
    "cluster": ("int64", "cluster id within the frame and channel, -1 if none (outside "
                "every channel, or cut by the image border to under 0.8 of the median cell "
                "length: clusters.edge_member_fraction)"),
    "cluster_n": ("int64", "cells in that cluster; 1 = single, -1 if in none"),
    "shape": ("string", _shapes.describe(SHAPES)),
    # pixel twins: usable without calibration
    "s_px": ("float64", "s_um in pixels"),
    "offset_px": ("float64", "offset_um in pixels"),
    "length_px": ("float64", "length_um in pixels"),
    "width_px": ("float64", "width_um in pixels"),
    "front_px": ("float64", "downstream edge along the axis, on the line through the centroid"),
    "rear_px": ("float64", "upstream edge along the axis, on the line through the centroid"),
    "velocity_px_frame": ("float64", "velocity_um_s in pixels per frame"),
    "velocity_err_px_frame": ("float64", "velocity_err_um_s in pixels per frame"),
    # velocity in the image plane, of every linked cell (chambers and channels)
    "vx_um_s": ("float64", "dx/dt of the cell, from a line fit over up to 5 detections of "
                "its track centred on it, + to the right; NaN if unlinked or seen once"),
    "vy_um_s": ("float64", "dy/dt of the cell, the same fit, + downwards (image rows)"),
    "speed_um_s": ("float64", "norm of (vx_um_s, vy_um_s)"),
    "vx_px_frame": ("float64", "vx_um_s in pixels per frame"),
    "vy_px_frame": ("float64", "vy_um_s in pixels per frame"),
    "speed_px_frame": ("float64", "speed_um_s in pixels per frame"),
}

PAIRS = {
    "frame": ("int64", "frame index"),
    "channel": ("int64", "channel id"),
    "cluster": ("int64", "cluster id within the frame and channel"),
    "front_particle": ("int64", "track id of the downstream cell (-1 if unlinked)"),
    "back_particle": ("int64", "track id of the upstream cell (-1 if unlinked)"),
    "center_distance_um": ("float64", "centroid distance along the axis"),
    "gap_um": ("float64", "surface gap along the axial line through the pair's mean offset "
               "(the paper's I); negative if the outlines overlap"),
    "min_gap_um": ("float64", "smallest outline-to-outline distance"),
    "adhering": ("bool", "gap_um below the adhesion threshold"),
    "center_distance_px": ("float64", "center_distance_um in pixels"),
    "gap_px": ("float64", "gap_um in pixels"),
    "gap_rate_um_s": ("float64", "d gap_um/dt of the two tracks at this frame: the front "
                      "cell's velocity_um_s minus the back cell's; + opening (NaN if either "
                      "has none)"),
    "gap_rate_px_frame": ("float64", "gap_rate_um_s in pixels per frame"),
}

CLUSTERS = {
    "frame": ("int64", "frame index"),
    "channel": ("int64", "channel id"),
    "cluster": ("int64", "cluster id within the frame and channel"),
    "cluster_track": ("int64", "the same cluster followed across frames, -1 if not followed"),
    "n": ("int64", "number of cells"),
    "length_um": ("float64", "centre of the first to the centre of the last cell, along the axis"),
    "kind": ("string", "single, hydrodynamic, adhering or mixed"),
    "mean_offset_um": ("float64", "mean offset of the member cells"),
    "length_px": ("float64", "length_um in pixels"),
}

TRACKS = {
    "particle": ("int64", "track id"),
    "channel": ("int64", "channel id, -1 if none"),
    "first_frame": ("int64", "first frame the cell is seen in"),
    "last_frame": ("int64", "last frame the cell is seen in"),
    "n_frames": ("int64", "number of frames with a detection"),
    "velocity_um_s": ("float64", "mean of its cells' own velocities along the axis, "
                      "+ downstream"),
    "velocity_sd_um_s": ("float64", "spread (SD) of its cells' velocities along the track"),
    "mean_offset_um": ("float64", "mean offset from the axis"),
    "shape": ("string", "most frequent shape label along the track"),
    "velocity_px_frame": ("float64", "velocity_um_s in pixels per frame"),
    "velocity_sd_px_frame": ("float64", "velocity_sd_um_s in pixels per frame"),
    # mean velocity in the image plane (chambers and channels)
    "vx_um_s": ("float64", "dx/dt from a line fit of x(t) over the track, + to the right"),
    "vy_um_s": ("float64", "dy/dt from a line fit of y(t) over the track, + downwards"),
    "speed_um_s": ("float64", "norm of (vx_um_s, vy_um_s): the net speed, below the mean "
                   "speed of a curved track"),
    "vx_px_frame": ("float64", "vx_um_s in pixels per frame"),
    "vy_px_frame": ("float64", "vy_um_s in pixels per frame"),
    "speed_px_frame": ("float64", "speed_um_s in pixels per frame"),
}

SCHEMAS = {"cells": CELLS, "pairs": PAIRS, "clusters": CLUSTERS, "tracks": TRACKS}

#: columns :func:`conform` fills (NaN) even when strict: added after tables were first
#: written (an older run's tables still read), and not in the renderer's truth
OPTIONAL = {
    "cells": {"vx_um_s", "vy_um_s", "speed_um_s", "vx_px_frame", "vy_px_frame",
              "speed_px_frame", "velocity_err_um_s", "velocity_err_px_frame"},
    "pairs": {"gap_rate_um_s", "gap_rate_px_frame"},
    "tracks": {"vx_um_s", "vy_um_s", "speed_um_s", "vx_px_frame", "vy_px_frame",
               "speed_px_frame", "velocity_sd_um_s", "velocity_sd_px_frame"},
}
TABLES = tuple(SCHEMAS)


def empty(name: str) -> pd.DataFrame:
    """Return an empty table with the full schema of ``name``."""
    schema = _schema(name)
    return pd.DataFrame({c: pd.Series(dtype=d) for c, (d, _) in schema.items()})


def conform(df: pd.DataFrame, name: str, *, strict: bool = True) -> pd.DataFrame:
    """Return ``df`` with the schema's columns, in order and with their dtypes.

    Parameters
    ----------
    df : DataFrame
        Table to check. Extra columns are kept after the schema's.
    name : str
        One of :data:`TABLES`.
    strict : bool
        Raise if a schema column is missing (except those of :data:`OPTIONAL`, which
        are filled); otherwise fill it (NaN, -1, "" or False).

    Returns
    -------
    DataFrame
        A new table; ``df`` is not modified. Integer columns with missing values
        are filled with -1.
    """
    schema = _schema(name)
    optional = OPTIONAL.get(name, set())
    missing = [c for c in schema if c not in df.columns and c not in optional]
    if missing and strict:
        raise RbcVisionError(f"table {name!r} lacks columns {missing}")
    out = pd.DataFrame(index=pd.RangeIndex(len(df)))
    for col, (dtype, _) in schema.items():
        if col in df.columns:
            values = df[col].to_numpy()
        else:
            values = np.full(len(df), _fill(dtype))
        if dtype == "int64":
            values = pd.to_numeric(pd.Series(values), errors="coerce").fillna(-1).to_numpy()
        elif dtype == "bool":
            values = pd.Series(values).fillna(False).to_numpy()
        out[col] = pd.Series(values).astype(dtype)
    extras = [c for c in df.columns if c not in schema]
    for col in extras:
        out[col] = df[col].to_numpy()
    return out


def _fill(dtype: str):
    return {"int64": -1, "float64": np.nan, "string": "", "bool": False}[dtype]


def _schema(name: str) -> dict:
    try:
        return SCHEMAS[name]
    except KeyError:
        raise RbcVisionError(f"unknown table {name!r}; expected one of {list(SCHEMAS)}") from None
