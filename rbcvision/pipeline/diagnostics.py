"""What ``summary.json`` says about a run: counts, settings, timings and notes.

The image-quality, flow and track checks and their limits are
:mod:`rbcvision.quality`; this module adds the notes about the recording itself
(damaged file, missing calibration, no channel, crowded frames) and assembles the
summary.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from pathlib import Path

from ..calibration import Calibration
from ..errors import RecordingNote
from ..outputs import versions


@dataclass(frozen=True)
class RecordingInfo:
    """What the reader told about the recording.

    Attributes
    ----------
    path : Path
        The recording.
    n_input : int
        Frames in the input.
    shape : tuple of int
        ``(H, W)`` of a frame.
    bit_depth : int
        Bits per pixel of the data.
    truncated_at : int or None
        First unreadable frame of a damaged file (None: read to the end).
    """

    path: Path
    n_input: int
    shape: tuple[int, int]
    bit_depth: int
    truncated_at: int | None


def warn_truncation(info: RecordingInfo, frames_read: int) -> None:
    """Warn (a :class:`~rbcvision.errors.RecordingNote`) when the file is damaged."""
    if info.truncated_at is not None:
        warnings.warn(f"{info.path}: the video is damaged from frame {info.truncated_at}; "
                      f"processed the {frames_read} readable frames before it",
                      RecordingNote, stacklevel=3)


def warn_calibration(cal: Calibration) -> None:
    """Warn (:class:`~rbcvision.errors.RecordingNote`) of a missing pixel size or frame
    rate, and of a frame rate taken from the file's metadata."""
    if not cal.spatial:
        warnings.warn("no pixel size (give --um-per-px or a sidecar <stem>.json): _um "
                      "columns are NaN; use the _px columns", RecordingNote, stacklevel=3)
    if not cal.temporal:
        warnings.warn("no frame rate (give --fps or a sidecar): velocities in um/s are NaN",
                      RecordingNote, stacklevel=3)
    elif cal.source.split("+")[-1] == "metadata":
        # the last source named is the frame rate's (resolve_calibration names the
        # pixel size's first)
        warnings.warn(f"frame rate {cal.fps:g} fps taken from the file's metadata: for a "
                      "high-speed camera this is often the playback rate, not the "
                      "acquisition rate; give --fps (or a sidecar) if it differs",
                      RecordingNote, stacklevel=3)


def no_channel_note() -> str:
    """The note of a view without a single-file channel."""
    return ("no single-file channel found (wide chamber?): cells detected "
            "and linked in image coordinates; cluster stage skipped")


def dense_frames_note(dense_frames: int) -> list[str]:
    """The note about frames too crowded to link (none if there are none)."""
    if not dense_frames:
        return []
    return [f"{dense_frames} frames too crowded to link (more cells "
            "within one search range of each other than can be solved): tracks "
            "restart there"]


def velocity_distribution(tracks) -> dict:
    """The recording's velocities over its moving tracks (in channels, seen twice or more).

    Returns
    -------
    dict
        ``n_tracks``; ``median``, ``q1``, ``q3`` (quartiles) and ``sd`` (spread
        between the tracks' mean velocities) in ``_um_s`` and ``_px_frame``;
        ``relative_sd`` = sd / median; NaN without moving tracks.
    """
    import numpy as np

    moving = tracks[(tracks["n_frames"] >= 2) & (tracks["channel"] >= 0)]
    out = {"n_tracks": 0}
    for unit in ("um_s", "px_frame"):
        v = moving[f"velocity_{unit}"].to_numpy(float)
        v = v[np.isfinite(v)]
        out["n_tracks"] = max(out["n_tracks"], int(v.size))
        q1, med, q3 = (np.percentile(v, [25, 50, 75]) if v.size else (math.nan,) * 3)
        out.update({f"median_{unit}": float(med), f"q1_{unit}": float(q1),
                    f"q3_{unit}": float(q3),
                    f"sd_{unit}": float(np.std(v, ddof=1)) if v.size > 1 else math.nan})
    med = out["median_px_frame"]
    out["relative_sd"] = out["sd_px_frame"] / med if med and math.isfinite(med) else math.nan
    return out


def summary(*, info: RecordingInfo, calibration: Calibration, cells, clusters, tracks,
            viscosity_mPas: float | None, frames_read: int, skipped: dict, channels: list,
            flipped: set, flow: dict, timings: dict, work_s: dict, parallel: dict,
            quality: dict, notes: list, config) -> dict:
    """The content of ``summary.json``.

    Parameters
    ----------
    info : RecordingInfo
        The recording.
    calibration : Calibration
        The calibration used.
    cells, clusters, tracks : DataFrame
        The public tables.
    viscosity_mPas : float or None
        Medium viscosity, for the capillary number (a note is added to ``notes``
        when it cannot be computed).
    frames_read : int
        Frames processed.
    skipped : dict
        ``empty_frames``, ``cheap_test`` and ``single_cell_pairs`` counts.
    channels : list of Channel
        The oriented channels.
    flipped : set of int
        Ids of the channels the flow reversed.
    flow : dict
        Channel id -> :class:`~rbcvision.flow.ChannelFlow`.
    timings : dict
        Seconds per stage on the collecting thread.
    work_s : dict
        Seconds of per-chunk work, on whichever thread or process.
    parallel : dict
        How the chunks were computed.
    quality : dict
        From :func:`rbcvision.quality.image_quality`.
    notes : list of str
        The notes so far (appended to).
    config : PipelineConfig
        The settings.

    Returns
    -------
    dict
    """
    cal = calibration
    moving = tracks[(tracks["n_frames"] >= 2) & (tracks["channel"] >= 0)]
    v_px = float(moving["velocity_px_frame"].mean()) if len(moving) else math.nan
    v_um = float(cal.um_per_s(v_px))
    ca = None
    if viscosity_mPas is not None:
        from ..stats.physics import capillary_number

        ca = float(capillary_number(viscosity_mPas, v_um / 1000.0))
        if not math.isfinite(ca):
            notes.append("capillary number needs the pixel size and the frame rate")
    multi = clusters[clusters["n"] >= 2]
    total = sum(timings.values())
    return {
        "input": str(info.path.resolve()),
        "calibration": cal.to_dict(),
        "frames_in_input": int(info.n_input),
        "frames_read": int(frames_read),
        "frames_skipped": int(skipped["empty_frames"]),
        "skipped": {"empty_frames": int(skipped["empty_frames"]),
                    "empty_frames_cheap_test": int(skipped["cheap_test"]),
                    "pair_measurements_for_single_cells": int(skipped["single_cell_pairs"]),
                    "cluster_stage": not bool(channels)},
        "truncated_at": info.truncated_at,
        "frame_shape": list(info.shape),
        "bit_depth": int(info.bit_depth),
        "n_cells": int(len(cells)),
        "n_tracks": int(len(tracks)),
        "n_clusters": int(len(multi)),
        "n_cluster_tracks": int(multi.loc[multi["cluster_track"] >= 0,
                                          "cluster_track"].nunique()),
        "mean_velocity_um_s": v_um,
        "mean_velocity_px_frame": v_px,
        "velocity_distribution": velocity_distribution(tracks),
        "viscosity_mPas": viscosity_mPas,
        "capillary_number": ca,
        "channels": [dict(c.to_dict(), flipped=c.id in flipped) for c in channels],
        "flow": {str(k): f.to_dict() for k, f in flow.items()},
        "timings_s": dict(timings, total=total),
        "chunk_work_s": dict(work_s),
        "parallel": dict(parallel),
        "frames_per_s": frames_read / total if total > 0 else None,
        "image_quality": dict(quality),
        "notes": list(notes),
        "config": config.to_dict(),
        "versions": versions(),
    }
