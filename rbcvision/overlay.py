"""Annotated frames of what ``rbcvision process`` measured.

A PNG strip of processed frames, one under the other: each cell's outline
coloured by the kind of its cluster, its track id, the channel axes with an
arrow downstream, and the frame index. Meant for a user to check a result by
eye, not for measurement.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from .errors import RbcVisionError

# BGR colours by cluster kind (OpenCV order).
KIND_COLOURS = {"single": (80, 200, 80), "hydrodynamic": (0, 200, 255),
                "adhering": (60, 60, 255), "mixed": (255, 80, 255), "": (200, 200, 200)}
_AXIS_COLOUR = (255, 160, 60)


def pick_frames(detections: pd.DataFrame, n: int = 6) -> np.ndarray:
    """Up to ``n`` frames to show: those with the largest clusters first, then most cells."""
    if len(detections) == 0:
        return np.zeros(0, np.int64)
    g = detections.groupby("frame")
    score = pd.DataFrame({"big": g["cluster_n"].max(), "cells": g.size()})
    score = score.sort_values(["big", "cells"], ascending=False, kind="stable")
    return np.sort(score.index.to_numpy(np.int64)[:n])


def annotate(frame: np.ndarray, detections: pd.DataFrame, channels, *, kinds=None,
             scale: int = 2, label: str = "") -> np.ndarray:
    """Draw one frame's detections on a grey frame.

    Parameters
    ----------
    frame : (H, W) ndarray
        Grey frame, any dtype (stretched to 8 bits between its 1st and 99.9th percentiles).
    detections : DataFrame
        That frame's rows with ``outline``, ``x``, ``y``, ``particle`` and
        optionally ``channel``, ``cluster``.
    channels : sequence of Channel
    kinds : dict, optional
        ``(channel, cluster) -> kind`` for the colours.
    scale : int
        Integer upscaling, so that labels are readable on small frames.
    label : str
        Text in the top-left corner.

    Returns
    -------
    (H*scale, W*scale, 3) uint8 ndarray
        BGR image.
    """
    import cv2

    f = np.asarray(frame, np.float32)
    lo, hi = np.percentile(f, [1, 99.9])
    grey = np.clip((f - lo) / max(hi - lo, 1e-6) * 255, 0, 255).astype(np.uint8)
    img = cv2.cvtColor(cv2.resize(grey, None, fx=scale, fy=scale,
                                  interpolation=cv2.INTER_NEAREST), cv2.COLOR_GRAY2BGR)

    def px(xy):  # pixel centres at integers -> scaled drawing coordinates
        return np.round((np.asarray(xy, float) + 0.5) * scale - 0.5).astype(np.int32)

    for ch in channels:
        a = px(np.column_stack(ch.from_axis([0.0, ch.length_px], [0.0, 0.0])))
        cv2.line(img, tuple(a[0]), tuple(a[1]), _AXIS_COLOUR, 1, cv2.LINE_AA)
        arrow = min(0.05 * ch.length_px, 3.0 * ch.half_width_px)
        tip = px(np.column_stack(ch.from_axis([ch.length_px - 1.5 * arrow,
                                               ch.length_px - 0.5 * arrow], [0.0, 0.0])))
        cv2.arrowedLine(img, tuple(tip[0]), tuple(tip[1]), _AXIS_COLOUR, 1, cv2.LINE_AA,
                        tipLength=0.4)
    kinds = kinds or {}
    for row in detections.itertuples(index=False):
        kind = kinds.get((getattr(row, "channel", -1), getattr(row, "cluster", -1)), "")
        colour = KIND_COLOURS.get(kind, KIND_COLOURS[""])
        cv2.polylines(img, [px(row.outline).reshape(-1, 1, 2)], True, colour, 1, cv2.LINE_AA)
        pid = int(getattr(row, "particle", -1))
        if pid >= 0:
            c = px([[row.x, row.y]])[0]
            cv2.putText(img, str(pid), (int(c[0]) - 6, int(c[1]) + 4),
                        cv2.FONT_HERSHEY_SIMPLEX, 0.35 * scale / 2, colour, 1, cv2.LINE_AA)
    if label:
        cv2.putText(img, label, (4, 12 * scale // 2 + 2), cv2.FONT_HERSHEY_SIMPLEX,
                    0.4 * scale / 2, (255, 255, 255), 1, cv2.LINE_AA)
    return img


def write_overlay(result, path, *, n_frames: int = 6) -> Path:
    """Write a PNG strip of ``n_frames`` annotated frames of a processed recording.

    Parameters
    ----------
    result : ProcessResult
        From :func:`rbcvision.process_video` (its ``detections`` hold the outlines
        of the first processed frames).
    path : str or Path
        ``.png`` file to write.
    """
    import cv2

    from .reading import open_recording

    path = Path(path)
    det = result.detections
    frames = pick_frames(det, n_frames) if len(det) else np.zeros(0, np.int64)
    with open_recording(result.summary["input"], params=result.read_params) as rec:
        if len(frames) == 0:   # nothing detected: show the first frames as they are
            frames = rec.frame_indices[:min(n_frames, 2)]
        images = rec.read(frames) if len(frames) else np.zeros((0,) + rec.shape)
    cl = result.clusters
    kinds = {}
    if len(cl):
        for f in frames:
            sub = cl[cl["frame"] == f]
            kinds[int(f)] = dict(zip(zip(sub["channel"], sub["cluster"], strict=True),
                                     sub["kind"], strict=True))
    scale = 2 if images.shape[-1] <= 1200 else 1
    tiles = []
    for f, img in zip(frames, images, strict=True):
        rows = det[det["frame"] == f] if len(det) else det
        tiles.append(annotate(img, rows, result.channels, kinds=kinds.get(int(f)),
                              scale=scale, label=f"frame {int(f)}"))
    if not tiles:
        raise RbcVisionError("no frame to draw in the overlay")
    sep = np.full((4, tiles[0].shape[1], 3), 40, np.uint8)
    strip = np.concatenate([x for t in tiles for x in (t, sep)][:-1])
    ok, buf = cv2.imencode(".png", strip)
    if not ok:
        raise RbcVisionError(f"cannot encode the overlay of {path}")
    path.write_bytes(buf.tobytes())
    return path
