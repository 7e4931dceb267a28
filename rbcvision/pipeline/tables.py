"""The public output tables from the stages' tables, and back.

Inside the pipeline the columns are in pixels and frames with bare names (``x``,
``s``, ``length``, ``velocity``); the public tables (:mod:`rbcvision.contracts`)
spell every unit out and add the physical twins through the one
:class:`~rbcvision.calibration.Calibration`. :func:`internal_cells` goes the
other way, for code that reads written tables and calls the stages' functions
again (the batch runner's stitching of chunks).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from .. import contracts
from ..calibration import Calibration
from ..clusters import gap_rates

#: public ``cells`` column (pixels, frames) -> the stages' name for it
_INTERNAL_CELLS = {
    "x_px": "x", "y_px": "y", "s_px": "s", "offset_px": "offset", "length_px": "length",
    "width_px": "width", "front_px": "front", "rear_px": "rear", "area_px2": "area",
    "velocity_px_frame": "velocity", "velocity_err_px_frame": "velocity_err",
    "vx_px_frame": "vx", "vy_px_frame": "vy", "speed_px_frame": "speed",
}


def public_cells(linked: pd.DataFrame, cal: Calibration) -> pd.DataFrame:
    """The ``cells`` table from linked, clustered detections (pixels).

    Parameters
    ----------
    linked : DataFrame
        Detections in pixels and frames with ``particle``, ``velocity``, ``cluster``
        and ``cluster_n`` (the stages' column names).
    cal : Calibration
        Pixel size and frame rate for the physical twins.

    Returns
    -------
    DataFrame
        The ``cells`` contract, sorted by frame, channel and ``s_px``.
    """
    if len(linked) == 0 or "s" not in linked:
        return contracts.empty("cells")
    g = linked
    df = pd.DataFrame({
        "frame": g["frame"].to_numpy(), "x_px": g["x"].to_numpy(), "y_px": g["y"].to_numpy(),
        "particle": g["particle"].to_numpy(), "channel": g["channel"].to_numpy(),
        "s_um": cal.um(g["s"].to_numpy(float)), "offset_um": cal.um(g["offset"].to_numpy(float)),
        "length_um": cal.um(g["length"].to_numpy(float)),
        "width_um": cal.um(g["width"].to_numpy(float)),
        "area_um2": cal.um2(g["area"].to_numpy(float)),
        "velocity_um_s": cal.um_per_s(g["velocity"].to_numpy(float)),
        "velocity_err_um_s": cal.um_per_s(_column(g, "velocity_err")),
        "cluster": g["cluster"].to_numpy(), "cluster_n": g["cluster_n"].to_numpy(),
        "shape": g["shape"].astype(str).to_numpy(),
        "s_px": g["s"].to_numpy(float), "offset_px": g["offset"].to_numpy(float),
        "length_px": g["length"].to_numpy(float), "width_px": g["width"].to_numpy(float),
        "front_px": g["front"].to_numpy(float), "rear_px": g["rear"].to_numpy(float),
        "velocity_px_frame": g["velocity"].to_numpy(float),
        "velocity_err_px_frame": _column(g, "velocity_err"),
        "area_px2": g["area"].to_numpy(float), "blob": g["blob"].to_numpy(),
        "edge": (g["edge"].to_numpy(bool) if "edge" in g else np.zeros(len(g), bool)),
    })
    df = df.assign(**_planar(g, cal))
    df = df.sort_values(["frame", "channel", "s_px"], kind="stable")
    return contracts.conform(df.reset_index(drop=True), "cells")


def public_pairs(p: pd.DataFrame, cal: Calibration, cells: pd.DataFrame) -> pd.DataFrame:
    """The ``pairs`` table from the clusters stage's pairs (pixels, particles attached).

    Parameters
    ----------
    p : DataFrame
        From :func:`rbcvision.clusters.track_clusters`.
    cal : Calibration
        Pixel size for the ``_um`` twins.
    cells : DataFrame
        The linked cells (``frame``, ``particle``, ``velocity`` px/frame): the
        gap rates come from their velocities
        (:func:`rbcvision.clusters.gap_rates`).

    Returns
    -------
    DataFrame
        The ``pairs`` contract (:mod:`rbcvision.contracts`).
    """
    if len(p) == 0:
        return contracts.conform(contracts.empty("pairs").assign(min_gap_px=[]), "pairs")
    df = pd.DataFrame({
        "frame": p["frame"].to_numpy(), "channel": p["channel"].to_numpy(),
        "cluster": p["cluster"].to_numpy(),
        "front_particle": p["front_particle"].to_numpy(),
        "back_particle": p["back_particle"].to_numpy(),
        "center_distance_um": cal.um(p["center_distance_px"].to_numpy(float)),
        "gap_um": cal.um(p["gap_px"].to_numpy(float)),
        "min_gap_um": cal.um(p["min_gap_px"].to_numpy(float)),
        "adhering": p["adhering"].to_numpy(bool),
        "center_distance_px": p["center_distance_px"].to_numpy(float),
        "gap_px": p["gap_px"].to_numpy(float), "min_gap_px": p["min_gap_px"].to_numpy(float),
    })
    rate = gap_rates(p, cells)
    df["gap_rate_um_s"] = cal.um_per_s(rate)
    df["gap_rate_px_frame"] = rate
    return contracts.conform(df, "pairs")


def public_clusters(c: pd.DataFrame, cal: Calibration) -> pd.DataFrame:
    """The ``clusters`` table from the clusters stage's clusters (pixels).

    Parameters
    ----------
    c : DataFrame
        From :func:`rbcvision.clusters.track_clusters` (with ``cluster_track``).
    cal : Calibration
        Pixel size for the ``_um`` twins.

    Returns
    -------
    DataFrame
        The ``clusters`` contract.
    """
    if len(c) == 0:
        return contracts.conform(contracts.empty("clusters").assign(mean_offset_px=[]),
                                 "clusters")
    df = pd.DataFrame({
        "frame": c["frame"].to_numpy(), "channel": c["channel"].to_numpy(),
        "cluster": c["cluster"].to_numpy(), "cluster_track": c["cluster_track"].to_numpy(),
        "n": c["n"].to_numpy(), "length_um": cal.um(c["length_px"].to_numpy(float)),
        "kind": c["kind"].astype(str).to_numpy(),
        "mean_offset_um": cal.um(c["mean_offset_px"].to_numpy(float)),
        "length_px": c["length_px"].to_numpy(float),
        "mean_offset_px": c["mean_offset_px"].to_numpy(float),
    })
    return contracts.conform(df, "clusters")


def public_tracks(t: pd.DataFrame, cal: Calibration) -> pd.DataFrame:
    """The ``tracks`` table from :func:`rbcvision.link.summarize_tracks` (pixels, frames).

    Parameters
    ----------
    t : DataFrame
        One row per track.
    cal : Calibration
        Pixel size and frame rate for the physical twins.

    Returns
    -------
    DataFrame
        The ``tracks`` contract.
    """
    if len(t) == 0:
        return contracts.conform(contracts.empty("tracks").assign(mean_offset_px=[]), "tracks")
    df = pd.DataFrame({
        "particle": t["particle"].to_numpy(), "channel": t["channel"].to_numpy(),
        "first_frame": t["first_frame"].to_numpy(), "last_frame": t["last_frame"].to_numpy(),
        "n_frames": t["n_frames"].to_numpy(),
        "velocity_um_s": cal.um_per_s(t["velocity"].to_numpy(float)),
        "velocity_sd_um_s": cal.um_per_s(_column(t, "velocity_sd")),
        "mean_offset_um": cal.um(t["mean_offset"].to_numpy(float)),
        "shape": t["shape"].astype(str).to_numpy(),
        "velocity_px_frame": t["velocity"].to_numpy(float),
        "velocity_sd_px_frame": _column(t, "velocity_sd"),
        "mean_offset_px": t["mean_offset"].to_numpy(float),
    })
    df = df.assign(**_planar(t, cal))
    return contracts.conform(df, "tracks")


def _planar(t: pd.DataFrame, cal: Calibration) -> dict:
    """The image-plane velocity columns (``vx``, ``vy``, ``speed`` px/frame; NaN if absent)."""
    out = {}
    for name in ("vx", "vy", "speed"):
        v = t[name].to_numpy(float) if name in t else np.full(len(t), np.nan)
        out[f"{name}_um_s"] = cal.um_per_s(v)
        out[f"{name}_px_frame"] = v
    return out


def _column(df: pd.DataFrame, name: str) -> np.ndarray:
    """``df[name]`` as float64, NaN where the stage did not give it."""
    return df[name].to_numpy(float) if name in df else np.full(len(df), np.nan)


def internal_cells(cells: pd.DataFrame) -> pd.DataFrame:
    """The stages' columns of a public ``cells`` table (the inverse of :func:`public_cells`).

    Parameters
    ----------
    cells : DataFrame
        A ``cells`` table as written (:mod:`rbcvision.contracts`).

    Returns
    -------
    DataFrame
        Same rows and index: ``frame``, ``particle``, ``channel``, ``cluster``,
        ``cluster_n``, ``shape``, ``blob``, ``edge`` and the pixel columns under the
        stages' names (``x``, ``y``, ``s``, ``offset``, ``length``, ``width``,
        ``front``, ``rear``, ``area``, ``velocity``, ``velocity_err``); the physical
        twins are dropped.
    """
    keep = ["frame", "particle", "channel", "cluster", "cluster_n", "shape", "blob", "edge"]
    out = cells[[c for c in keep if c in cells]].copy()
    for public, name in _INTERNAL_CELLS.items():
        if public in cells:
            out[name] = cells[public].to_numpy()
    return out
