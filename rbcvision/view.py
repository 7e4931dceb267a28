"""The part of the frames to measure: a region of interest and a mask.

Applied before every stage: the recording is cropped to the region of interest (or
to the mask's bounding box) as it is read, so the background, the channel search
and the segmentation see only that part; pixels outside the mask inside the crop
are neutral for every stage after the background (no wall, no activity, no
foreground). Positions in the output tables stay in the coordinates of the whole
frame (:meth:`View.to_frame` shifts them back).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import RbcVisionError


@dataclass(frozen=True)
class ViewParams:
    """Region of interest and mask; every field is a TOML key of ``[view]``."""

    roi: tuple[int, int, int, int] | None = None
    """``(x0, y0, x1, y1)``: columns x0..x1-1 and rows y0..y1-1 of the frame (px)."""
    mask: str | None = None
    """An image of the frame's size: non-zero pixels are measured, zero ones not."""

    def __post_init__(self):
        if self.roi is not None:
            roi = tuple(self.roi)
            if len(roi) != 4 or not all(isinstance(v, int | np.integer) for v in roi):
                raise RbcVisionError(f"view.roi must be four whole numbers X0,Y0,X1,Y1, "
                                     f"got {self.roi!r}")
            x0, y0, x1, y1 = roi
            if x0 < 0 or y0 < 0 or x1 <= x0 or y1 <= y0:
                raise RbcVisionError(f"view.roi {x0},{y0},{x1},{y1}: need 0 <= X0 < X1 and "
                                     "0 <= Y0 < Y1 (pixels; X1, Y1 exclusive)")
            object.__setattr__(self, "roi", tuple(int(v) for v in roi))


def parse_roi(text: str) -> tuple[int, int, int, int]:
    """``"X0,Y0,X1,Y1"`` -> a tuple of four ints (the command line's ``--roi``)."""
    parts = str(text).replace(" ", "").split(",")
    try:
        values = tuple(int(p) for p in parts)
    except ValueError:
        values = ()
    if len(values) != 4:
        raise RbcVisionError(f"--roi {text!r}: expected four whole numbers X0,Y0,X1,Y1 "
                             "(pixels), e.g. 0,200,1920,300")
    return ViewParams(roi=values).roi


@dataclass(frozen=True)
class View:
    """A crop box of the frame and the mask inside it.

    Attributes
    ----------
    box : tuple of int
        ``(x0, y0, x1, y1)`` of the crop in the frame.
    mask : (h, w) bool ndarray or None
        Pixels of the crop that are measured (None: all).
    """

    box: tuple[int, int, int, int]
    mask: np.ndarray | None = None

    @property
    def offset(self) -> tuple[int, int]:
        """``(x0, y0)``: add to crop coordinates to get frame coordinates."""
        return self.box[0], self.box[1]

    def crop(self, frames: np.ndarray) -> np.ndarray:
        x0, y0, x1, y1 = self.box
        return frames[..., y0:y1, x0:x1]

    def to_frame(self, det, channels):
        """Detections (``x``, ``y``, ``outline``) and channels moved to frame coordinates."""
        from dataclasses import replace

        dx, dy = self.offset
        if dx == 0 and dy == 0:
            return det, channels
        det = det.copy()
        det["x"] = det["x"] + dx
        det["y"] = det["y"] + dy
        if "outline" in det:
            det["outline"] = [o + np.array([dx, dy]) for o in det["outline"]]
        channels = [replace(c, origin=(c.origin[0] + dx, c.origin[1] + dy)) for c in channels]
        return det, channels


def make_view(params: ViewParams, shape: tuple[int, int]) -> View | None:
    """The view of frames of ``shape`` (None: the whole frame, nothing masked)."""
    h, w = shape
    if params.roi is None and params.mask is None:
        return None
    box = (0, 0, w, h)
    mask = None
    if params.mask is not None:
        full = read_mask(params.mask, shape)
        ys, xs = np.nonzero(full)
        box = (int(xs.min()), int(ys.min()), int(xs.max()) + 1, int(ys.max()) + 1)
    if params.roi is not None:
        x0, y0, x1, y1 = params.roi
        if x1 > w or y1 > h:
            raise RbcVisionError(f"view.roi {x0},{y0},{x1},{y1} reaches beyond the "
                                 f"{w}x{h} frame")
        box = (max(box[0], x0), max(box[1], y0), min(box[2], x1), min(box[3], y1))
        if box[2] <= box[0] or box[3] <= box[1]:
            raise RbcVisionError("view.roi and view.mask do not overlap")
    if params.mask is not None:
        x0, y0, x1, y1 = box
        inside = full[y0:y1, x0:x1]
        mask = None if inside.all() else inside
    return View(box, mask)


def read_mask(path, shape: tuple[int, int]) -> np.ndarray:
    """A mask image as a bool array of ``shape`` (non-zero = measured)."""
    import cv2

    path = Path(path)
    if not path.is_file():
        raise RbcVisionError(f"no such mask image: {path}")
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise RbcVisionError(f"{path}: not a readable image (PNG, TIFF, BMP or JPEG)")
    if img.ndim == 3:
        img = img.max(axis=2)
    if img.shape != tuple(shape):
        raise RbcVisionError(f"{path}: the mask is {img.shape[1]}x{img.shape[0]} px, the "
                             f"frames {shape[1]}x{shape[0]}; draw it on a frame of the "
                             "recording")
    mask = img > 0
    if not mask.any():
        raise RbcVisionError(f"{path}: the mask has no non-zero pixel: nothing to measure")
    return mask


class CroppedRecording:
    """A recording read through a :class:`View`: frames cropped to its box.

    Everything else (frame indices, calibration, bit depth, ...) is the recording's.
    """

    def __init__(self, recording, view: View):
        self._rec, self.view = recording, view

    def __getattr__(self, name):
        return getattr(self._rec, name)

    @property
    def shape(self) -> tuple[int, int]:
        x0, y0, x1, y1 = self.view.box
        return y1 - y0, x1 - x0

    def read(self, indices) -> np.ndarray:
        return np.ascontiguousarray(self.view.crop(self._rec.read(indices)))

    def iter_chunks(self, *args, **kwargs):
        for start, frames in self._rec.iter_chunks(*args, **kwargs):
            yield start, np.ascontiguousarray(self.view.crop(frames))

    def close(self):
        self._rec.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def neutralise_outside(background, mask: np.ndarray) -> None:
    """Make the background outside ``mask`` featureless for the channel search: the
    inside's median level, no activity (the foreground there is zeroed per chunk)."""
    outside = ~np.asarray(mask, bool)
    image = background.image.copy()
    image[outside] = np.median(background.image[~outside])
    background.image = image
    if getattr(background, "activity", None) is not None:
        activity = background.activity.copy()
        activity[outside] = 0.0
        background.activity = activity
