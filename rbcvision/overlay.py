"""Annotated frames of what ``rbcvision process`` measured.

Each cell's outline coloured by the kind of its cluster, its track id and shape
letter, the channel axes with an arrow downstream, the frame index, and a legend of
the colours and letters: as a PNG strip of chosen frames (``overlay.png``) or as an
annotated video (``overlay.mp4``, H.264 through PyAV). Line widths and text scale
with the frame, so a 960x88 strip and a full-HD chamber are both readable. Meant
for a user to check a result by eye, not for measurement.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from .contracts import SHAPES
from .errors import RbcVisionError

# BGR colours by cluster kind (OpenCV order); "" = in no cluster (outside every
# channel, cut by the border, or no cluster stage), drawn bright so it is never
# grey on grey.
KIND_COLOURS = {"single": (80, 200, 80), "hydrodynamic": (0, 200, 255),
                "adhering": (60, 60, 255), "mixed": (255, 80, 255), "": (255, 255, 0)}
_KIND_NAMES = {"single": "single", "hydrodynamic": "hydrodynamic", "adhering": "adhering",
               "mixed": "mixed", "": "no cluster"}
_AXIS_COLOUR = (255, 160, 60)
#: shape -> the letter drawn after a cell's track id
SHAPE_LETTERS = {name: name[0].upper() for name in SHAPES}
_FONT = 0  # cv2.FONT_HERSHEY_SIMPLEX


@dataclass(frozen=True)
class _Style:
    """Drawing sizes for one output size: a line ~1/500 of the larger side, text ~6x."""

    scale: int
    thickness: int
    font_scale: float

    @classmethod
    def for_frame(cls, h: int, w: int) -> _Style:
        # small frames (a 960x88 channel) are upscaled so that labels are readable
        scale = 2 if max(h, w) <= 1200 else 1
        side = max(h, w) * scale
        thickness = max(1, int(round(side / 900)))
        return cls(scale, thickness, 0.35 * max(1.0, side / 1400) * (1 + 0.25 * (thickness > 1)))

    @property
    def line_px(self) -> int:
        """Height of one line of text, px."""
        return int(round(26 * self.font_scale)) + 2 * self.thickness


def pick_frames(detections: pd.DataFrame, n: int = 6) -> np.ndarray:
    """Up to ``n`` frames to show: those with the largest clusters first, then most cells."""
    if len(detections) == 0:
        return np.zeros(0, np.int64)
    g = detections.groupby("frame")
    big = g["cluster_n"].max() if "cluster_n" in detections else g.size() * 0
    score = pd.DataFrame({"big": big, "cells": g.size()})
    score = score.sort_values(["big", "cells"], ascending=False, kind="stable")
    return np.sort(score.index.to_numpy(np.int64)[:n])


def annotate(frame: np.ndarray, detections: pd.DataFrame, channels, *, kinds=None,
             style: _Style | None = None, label: str = "") -> np.ndarray:
    """Draw one frame's detections on a grey frame.

    Parameters
    ----------
    frame : (H, W) ndarray
        Grey frame, any dtype (stretched to 8 bits between its 1st and 99.9th percentiles).
    detections : DataFrame
        That frame's rows with ``outline``, ``x``, ``y``, ``particle`` and
        optionally ``channel``, ``cluster``, ``shape``.
    channels : sequence of Channel
    kinds : dict, optional
        ``(channel, cluster) -> kind`` for the colours.
    style : _Style, optional
        Sizes; default from the frame's size.
    label : str
        Text in the top-left corner.

    Returns
    -------
    (H*scale, W*scale, 3) uint8 ndarray
        BGR image.
    """
    import cv2

    st = style or _Style.for_frame(*np.shape(frame))
    f = np.asarray(frame, np.float32)
    lo, hi = np.percentile(f, [1, 99.9])
    grey = np.clip((f - lo) / max(hi - lo, 1e-6) * 255, 0, 255).astype(np.uint8)
    img = cv2.cvtColor(cv2.resize(grey, None, fx=st.scale, fy=st.scale,
                                  interpolation=cv2.INTER_NEAREST), cv2.COLOR_GRAY2BGR)

    def px(xy):  # pixel centres at integers -> scaled drawing coordinates
        return np.round((np.asarray(xy, float) + 0.5) * st.scale - 0.5).astype(np.int32)

    for ch in channels:
        a = px(np.column_stack(ch.from_axis([0.0, ch.length_px], [0.0, 0.0])))
        cv2.line(img, tuple(a[0]), tuple(a[1]), _AXIS_COLOUR, st.thickness, cv2.LINE_AA)
        arrow = min(0.05 * ch.length_px, 3.0 * ch.half_width_px)
        tip = px(np.column_stack(ch.from_axis([ch.length_px - 1.5 * arrow,
                                               ch.length_px - 0.5 * arrow], [0.0, 0.0])))
        cv2.arrowedLine(img, tuple(tip[0]), tuple(tip[1]), _AXIS_COLOUR, st.thickness,
                        cv2.LINE_AA, tipLength=0.4)
    kinds = kinds or {}
    for row in detections.itertuples(index=False):
        kind = kinds.get((getattr(row, "channel", -1), getattr(row, "cluster", -1)), "")
        colour = KIND_COLOURS.get(kind, KIND_COLOURS[""])
        cv2.polylines(img, [px(row.outline).reshape(-1, 1, 2)], True, colour, st.thickness,
                      cv2.LINE_AA)
        pid = int(getattr(row, "particle", -1))
        text = (str(pid) if pid >= 0 else "") + SHAPE_LETTERS.get(getattr(row, "shape", ""), "")
        if text:
            _text(img, text, px([[row.x, row.y]])[0], st, colour, centre=True)
    if label:
        _text(img, label, (st.line_px // 3, st.line_px), st, (255, 255, 255))
    return img


def _text(img, text: str, at, st: _Style, colour, *, centre: bool = False) -> None:
    """Text with a dark outline, so it reads on bright and dark backgrounds alike."""
    import cv2

    x, y = int(at[0]), int(at[1])
    if centre:
        (tw, th), _ = cv2.getTextSize(text, _FONT, st.font_scale, st.thickness)
        x, y = x - tw // 2, y + th // 2
    cv2.putText(img, text, (x, y), _FONT, st.font_scale, (0, 0, 0), st.thickness + 2,
                cv2.LINE_AA)
    cv2.putText(img, text, (x, y), _FONT, st.font_scale, colour, st.thickness, cv2.LINE_AA)


def legend(width: int, style: _Style) -> np.ndarray:
    """A band of ``width`` px: the cluster-kind colours and the shape letters."""
    import cv2

    st = style
    rows = [[(colour, _KIND_NAMES[kind]) for kind, colour in KIND_COLOURS.items()],
            [((220, 220, 220), " ".join(f"{letter} {name}" for name, letter
                                        in SHAPE_LETTERS.items())
              + "   number: track id   blue line: channel axis, arrow downstream")]]
    band = np.full(((len(rows) + 1) * st.line_px, width, 3), 30, np.uint8)
    for r, items in enumerate(rows):
        x, y = st.line_px // 2, (r + 1) * st.line_px
        for colour, text in items:
            if r == 0:   # a swatch of the outline colour before the kind's name
                cv2.line(band, (x, y - st.line_px // 3), (x + st.line_px, y - st.line_px // 3),
                         colour, 2 * st.thickness)
                x += st.line_px + st.line_px // 3
            _text(band, text, (x, y), st, colour if r == 0 else (220, 220, 220))
            (tw, _), _ = cv2.getTextSize(text, _FONT, st.font_scale, st.thickness)
            x += tw + st.line_px
    return band


def _kinds_by_frame(clusters: pd.DataFrame, frames) -> dict:
    """frame -> {(channel, cluster): kind} for the frames drawn."""
    if not len(clusters):
        return {}
    sub = clusters[clusters["frame"].isin(np.asarray(frames))]
    out: dict = {}
    for f, g in sub.groupby("frame"):
        out[int(f)] = dict(zip(zip(g["channel"], g["cluster"], strict=True), g["kind"],
                               strict=True))
    return out


def _tiles(result, frames, rec, style: _Style):
    """Annotated images of ``frames`` (indices of the input), read from ``rec``."""
    det = result.detections
    kinds = _kinds_by_frame(result.clusters, frames)
    by_frame = dict(list(det.groupby("frame"))) if len(det) else {}
    empty = det.iloc[:0]
    for start in range(0, len(frames), 64):   # bounded memory on long videos
        chunk = frames[start:start + 64]
        for f, img in zip(chunk, rec.read(chunk), strict=True):
            yield annotate(img, by_frame.get(int(f), empty), result.channels,
                           kinds=kinds.get(int(f)), style=style, label=f"frame {int(f)}")


def write_overlay(result, path, *, frames=None, n_frames: int = 6) -> Path:
    """Write a PNG strip of annotated frames, one under the other, with a legend.

    Parameters
    ----------
    result : ProcessResult
        From :func:`rbcvision.process_video`; its ``detections`` hold the outlines of
        the frames it was asked to keep.
    path : str or Path
        ``.png`` file to write.
    frames : array of int, optional
        Frames (input indices) to draw; default up to ``n_frames`` of the kept ones
        with the largest clusters.
    n_frames : int
        How many frames to pick when ``frames`` is not given.
    """
    import cv2

    from .reading import open_recording

    path = Path(path)
    with open_recording(result.summary["input"], params=result.read_params) as rec:
        chosen = pick_frames(result.detections, n_frames) if frames is None else np.asarray(
            frames, np.int64)
        if len(chosen) == 0:   # nothing detected: show the first frames as they are
            chosen = rec.frame_indices[:min(n_frames, 2)]
        style = _Style.for_frame(*rec.shape)
        tiles = list(_tiles(result, chosen, rec, style))
    if not tiles:
        raise RbcVisionError("no frame to draw in the overlay")
    sep = np.full((max(4, style.thickness * 3), tiles[0].shape[1], 3), 40, np.uint8)
    strip = np.concatenate([x for t in tiles for x in (t, sep)] + [legend(tiles[0].shape[1],
                                                                         style)])
    ok, buf = cv2.imencode(".png", strip)
    if not ok:
        raise RbcVisionError(f"cannot encode the overlay of {path}")
    path.write_bytes(buf.tobytes())
    return path


def write_overlay_video(result, path, *, frames, fps: float | None = None) -> Path:
    """Write an annotated H.264 MP4 of ``frames`` with the legend under each frame.

    Parameters
    ----------
    result : ProcessResult
        From :func:`rbcvision.process_video`, asked to keep the outlines of ``frames``.
    path : str or Path
        ``.mp4`` file to write.
    frames : array of int
        Frames (input indices), in the order shown.
    fps : float, optional
        Playback rate; default the recording's frame rate, else 30 (capped at 60 so
        that players keep up with high-speed recordings).
    """
    import av

    from .reading import open_recording

    path = Path(path)
    frames = np.asarray(frames, np.int64)
    if not len(frames):
        raise RbcVisionError("no frame to draw in the overlay video")
    rate = fps or result.summary.get("calibration", {}).get("fps") or 30.0
    rate = min(float(rate), 60.0)
    with open_recording(result.summary["input"], params=result.read_params) as rec, \
            av.open(str(path), "w", format="mp4") as out:
        stream, style = None, _Style.for_frame(*rec.shape)
        for img in _tiles(result, frames, rec, style):
            if stream is None:
                band = legend(img.shape[1], style)
                h, w = img.shape[0] + band.shape[0], img.shape[1]
                stream = out.add_stream("libx264", rate=_rational(rate))
                stream.width, stream.height = w + w % 2, h + h % 2   # yuv420p: even sizes
                stream.pix_fmt = "yuv420p"
                stream.options = {"crf": "20"}
            full = np.zeros((stream.height, stream.width, 3), np.uint8)
            full[:img.shape[0], :img.shape[1]] = img
            full[img.shape[0]:h, :w] = band
            for packet in stream.encode(av.VideoFrame.from_ndarray(full, format="bgr24")):
                out.mux(packet)
        for packet in stream.encode():
            out.mux(packet)
    return path


def _rational(rate: float):
    from fractions import Fraction

    return Fraction(rate).limit_denominator(1001)
