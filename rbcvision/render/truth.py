"""Truth tables of a synthetic recording, measured on the outlines.

The same geometry as the measurement stages (:mod:`rbcvision.geometry`) is
applied to the *true* outlines, so truth and measurement share one convention:
centroid = area centroid of the outline, ``length`` = its axial extent,
``width`` = its extent across the axis, ``front``/``rear`` = where the line
parallel to the axis through the centroid crosses it. Clusters and pairs come
from :func:`rbcvision.clusters.find_clusters` run on the true outlines.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from .. import contracts
from ..calibration import Calibration
from ..files import table_path, write_json, write_table
from ..geometry import Channel, line_crossings, polygon_area, polygon_centroid

#: columns of the internal (pixel) truth detections, as the segment/measure stages give
DETECTION_COLUMNS = ("frame", "x", "y", "channel", "s", "offset", "length", "width", "area",
                     "front", "rear", "shape", "blob", "outline", "particle", "velocity",
                     "group", "edge")


def measure_outline(xy: np.ndarray, channel: Channel) -> dict:
    """Geometry of one outline (pixels) in ``channel``'s frame.

    Returns
    -------
    dict
        ``x, y, s, offset, length, width, area, front, rear`` in pixels / px^2.
    """
    x, y = polygon_centroid(xy)
    s, off = channel.to_axis(x, y)
    su, ou = channel.to_axis(xy[:, 0], xy[:, 1])
    cross = line_crossings(su, ou, float(off))
    front, rear = (float(cross.max()), float(cross.min())) if cross.size else (np.nan, np.nan)
    return {"x": x, "y": y, "s": float(s), "offset": float(off),
            "length": float(np.ptp(su)), "width": float(np.ptp(ou)),
            "area": abs(polygon_area(xy)), "front": front, "rear": rear}


def measure_outlines(xy: np.ndarray, channel: Channel) -> dict:
    """:func:`measure_outline` for ``N`` outlines of ``K`` vertices at once.

    Parameters
    ----------
    xy : (N, K, 2) ndarray
        Outlines in pixels.

    Returns
    -------
    dict of (N,) ndarray
        The same keys as :func:`measure_outline`, the same numbers.
    """
    x, y = xy[..., 0], xy[..., 1]
    x1, y1 = np.roll(x, -1, axis=1), np.roll(y, -1, axis=1)
    cross = x * y1 - x1 * y
    a = cross.sum(1) / 2.0
    with np.errstate(divide="ignore", invalid="ignore"):
        cx = np.where(a != 0, ((x + x1) * cross).sum(1) / (6 * a), x.mean(1))
        cy = np.where(a != 0, ((y + y1) * cross).sum(1) / (6 * a), y.mean(1))
    s, off = channel.to_axis(cx, cy)
    su, ou = channel.to_axis(x, y)
    o0 = ou - off[:, None]
    o1 = np.roll(o0, -1, axis=1)
    s1 = np.roll(su, -1, axis=1)
    hit = (o0 <= 0) != (o1 <= 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        sc = su + o0 / (o0 - o1) * (s1 - su)
    front = np.where(hit, sc, -np.inf).max(1)
    rear = np.where(hit, sc, np.inf).min(1)
    none = ~hit.any(1)
    front[none] = rear[none] = np.nan
    return {"x": cx, "y": cy, "s": s, "offset": off, "length": np.ptp(su, axis=1),
            "width": np.ptp(ou, axis=1), "area": np.abs(a), "front": front, "rear": rear}


def empty_detections() -> pd.DataFrame:
    dtypes = {"frame": "int64", "channel": "int64", "blob": "int64", "particle": "int64",
              "group": "int64", "shape": "object", "outline": "object", "edge": "bool"}
    return pd.DataFrame({c: pd.Series(dtype=dtypes.get(c, "float64"))
                         for c in DETECTION_COLUMNS})


def truth_tables(det: pd.DataFrame, channels, calibration: Calibration, *,
                 cluster_params=None) -> dict:
    """Public truth tables from the pixel truth detections.

    Parameters
    ----------
    det : DataFrame
        Columns :data:`DETECTION_COLUMNS` (one row per visible true cell and frame;
        ``particle`` = true cell id, ``velocity``: instantaneous, px/frame along
        the axis).
    channels : list of Channel
    calibration : Calibration
    cluster_params : rbcvision.clusters.ClusterParams, optional
        Criterion and adhesion threshold of the truth's clusters (default: the
        pipeline's defaults; e.g. a threshold from the simulator's potential).

    Returns
    -------
    dict of DataFrame
        ``cells``, ``pairs``, ``clusters`` and ``tracks`` in the public contract
        columns (velocities instantaneous, their errors 0; pairs' ``gap_rate`` the
        instantaneous d gap/dt). ``cells`` keeps the extra columns ``edge`` (the outline leaves the
        image: scored as "don't care") and ``group`` (the group the scene placed).
    """
    from ..clusters import ClusterParams, find_clusters

    det = det.reset_index(drop=True)
    edge = det["edge"] if "edge" in det else pd.Series(False, index=det.index)
    if len(det):
        # true outlines are whole where the image cuts them: all of them cluster
        # (find_clusters leaves cells flagged ``edge`` out, for detections)
        det, pairs_px, clusters_px = find_clusters(
            det.drop(columns="edge", errors="ignore"), channels,
            params=cluster_params or ClusterParams(), calibration=calibration)
        det["edge"] = edge
        pairs = _pairs(_with_gap_rates(pairs_px, det), calibration)
        clusters = _clusters(clusters_px, calibration)
    else:
        pairs, clusters = contracts.empty("pairs"), contracts.empty("clusters")
    return {"cells": _cells(det, calibration), "pairs": pairs, "clusters": clusters,
            "tracks": _tracks(det, calibration)}


def _cells(det: pd.DataFrame, cal: Calibration) -> pd.DataFrame:
    if not len(det):
        cells = contracts.empty("cells")
        cells["edge"] = pd.Series(dtype=bool)
        cells["group"] = pd.Series(dtype="int64")
        return cells
    df = pd.DataFrame({
        "frame": det["frame"], "x_px": det["x"], "y_px": det["y"],
        "particle": det["particle"], "channel": det["channel"],
        "s_um": cal.um(det["s"]), "offset_um": cal.um(det["offset"]),
        "length_um": cal.um(det["length"]), "width_um": cal.um(det["width"]),
        "area_um2": cal.um2(det["area"]),
        "velocity_um_s": cal.um_per_s(det["velocity"]),
        "velocity_err_um_s": 0.0,    # the truth's velocity is exact
        "cluster": det.get("cluster", -1),
        "cluster_n": det.get("cluster_n", -1),
        "shape": det["shape"],
        "s_px": det["s"], "offset_px": det["offset"], "length_px": det["length"],
        "width_px": det["width"], "front_px": det["front"], "rear_px": det["rear"],
        "velocity_px_frame": det["velocity"], "velocity_err_px_frame": 0.0,
        "edge": det["edge"], "group": det["group"],
    })
    return contracts.conform(df, "cells")


def _tracks(det: pd.DataFrame, cal: Calibration) -> pd.DataFrame:
    if not len(det):
        return contracts.empty("tracks")
    g = det.groupby("particle", sort=True)
    df = pd.DataFrame({
        "particle": g["particle"].first(), "channel": g["channel"].first(),
        "first_frame": g["frame"].min(), "last_frame": g["frame"].max(),
        "n_frames": g["frame"].count(), "velocity_px_frame": g["velocity"].mean(),
        "velocity_sd_px_frame": g["velocity"].std(),
        "mean_offset_px": g["offset"].mean(), "shape": g["shape"].first(),
    }).reset_index(drop=True)
    df["velocity_um_s"] = cal.um_per_s(df["velocity_px_frame"])
    df["velocity_sd_um_s"] = cal.um_per_s(df["velocity_sd_px_frame"])
    df["mean_offset_um"] = cal.um(df.pop("mean_offset_px"))
    return contracts.conform(df, "tracks")


def _to_um(df: pd.DataFrame, cal: Calibration, names) -> pd.DataFrame:
    """Add ``<name>_um`` from ``<name>_px`` (the cluster stage works in pixels)."""
    df = df.copy()
    for name in names:
        if f"{name}_um" not in df and f"{name}_px" in df:
            df[f"{name}_um"] = cal.um(df[f"{name}_px"])
    return df


def _with_gap_rates(p: pd.DataFrame, det: pd.DataFrame) -> pd.DataFrame:
    """``p`` with ``gap_rate_px_frame``: the instantaneous d gap/dt, the front cell's
    velocity minus the back cell's (true outlines move rigidly along the axis)."""
    from ..clusters import gap_rates

    return p.assign(gap_rate_px_frame=gap_rates(p, det))


def _pairs(p: pd.DataFrame, cal: Calibration) -> pd.DataFrame:
    # the adhesion threshold per pair is the pipeline's working column, not truth
    p = _to_um(p.drop(columns=["adhering_gap_px"]), cal, ("center_distance", "gap", "min_gap"))
    if "gap_rate_px_frame" in p:
        p["gap_rate_um_s"] = cal.um_per_s(p["gap_rate_px_frame"])
    return contracts.conform(p, "pairs", strict=False)


def _clusters(c: pd.DataFrame, cal: Calibration) -> pd.DataFrame:
    c = _to_um(c, cal, ("length", "mean_offset"))
    return contracts.conform(c, "clusters", strict=False)


def write_truth(truth: dict, folder, *, fmt: str = "parquet", meta: dict | None = None) -> Path:
    """Write the truth tables (and ``truth.json`` with ``meta``) into ``folder``.

    ``truth`` maps table names to DataFrames (a ``detections`` entry, with its
    outline arrays, is skipped: it has no file form).
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    for name, df in truth.items():
        if name != "detections":
            write_table(df, table_path(folder, name, fmt))
    if meta is not None:
        write_json(meta, folder / "truth.json")
    return folder
