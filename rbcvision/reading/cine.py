"""Phantom ``.cine`` files (Vision Research high-speed cameras), through pims.

pims (the reader package of trackpy's authors) parses the file: the
CINEFILEHEADER, the BITMAPINFOHEADER, the SETUP block with the acquisition
``FrameRate``, the table of image offsets and, before each frame, its
annotation. 8-bit, 16-bit (10-14 significant bits, ``RealBPP``) and 10/12-bit
packed monochrome frames are read; colour (interpolated) frames as their luma.
The frame rate of the SETUP is the recording's :attr:`metadata_calibration`;
the file stores the sensor's pixel pitch, not the pixel size in the sample, so
``um_per_px`` stays unset.

pims is an optional extra: ``pip install 'rbcvision[cameras]'``.
"""

from __future__ import annotations

import struct
import warnings
from pathlib import Path

import numpy as np

from ..calibration import Calibration
from ..errors import RbcVisionError
from .base import Recording, error_reason
from .params import ReadParams
from .registry import register

INSTALL = "pip install 'rbcvision[cameras]'"


def _pims_cine():
    """The Cine reader class of pims, or a one-line error saying how to install it."""
    try:
        from pims.cine import Cine
    except ImportError:
        raise RbcVisionError(f"reading Phantom .cine files needs the optional package pims; "
                             f"install it with: {INSTALL}") from None
    return Cine


@register
class CineRecording(Recording):
    """A Phantom Cine file; a file cut short is read up to its last whole frame."""

    label = "a Phantom Cine file"
    suffixes = (".cine",)
    priority = 10

    def __init__(self, path: Path, params: ReadParams):
        super().__init__(path, params)
        with open(path, "rb") as f:
            magic = f.read(2)
        if magic != b"CI":
            raise RbcVisionError(f"{path} is not a Phantom Cine file (it does not start with "
                                 "'CI'); expected a .cine saved by the camera software")
        cine_class = _pims_cine()
        try:
            self._cine = cine_class(str(path))
            n_declared = len(self._cine)
            offsets = np.asarray(self._cine.image_locations, dtype=np.int64).ravel()
            setup = self._cine.setup_fields_dict
            bitmap = self._cine.bitmapinfo_dict
        except Exception as exc:  # pims raises struct, key and attribute errors on bad files
            self._cine = None
            reason = ("header incomplete" if isinstance(exc, struct.error)
                      else error_reason(exc, "header incomplete or damaged"))
            raise RbcVisionError(f"{path} is not a readable Phantom Cine file ({reason}); "
                                 "expected a .cine saved by the camera software") from None
        self.shape = (abs(int(bitmap["bi_height"])), int(bitmap["bi_width"]))
        self.dtype = np.dtype(np.uint8 if int(bitmap["bi_bit_count"]) in (8, 24) else np.uint16)
        self.n_frames = self._whole_frames(path, offsets[:n_declared])
        if self.n_frames < n_declared:
            self.truncated_at = self.n_frames
            warnings.warn(f"{path}: {self.n_frames} of {n_declared} frames are whole (the "
                          "file is cut short); processing those", stacklevel=3)
        if self.n_frames:
            first = self._read_sorted(np.array([0]))
            real = int(setup.get("real_bpp") or 0)
            if self.dtype == np.uint16 and 8 < real <= 16:
                self.bit_depth = real
            else:
                self._set_bit_depth(first)
        rate = setup.get("frame_rate")
        self.metadata_calibration = (Calibration(fps=float(rate), source="metadata")
                                     if rate and 0 < float(rate) < 1e9 else None)

    def _whole_frames(self, path: Path, offsets: np.ndarray) -> int:
        """Frames whose annotation and pixels lie within the file, counted from the first.

        Every frame has the size of the first (its annotation and image size), as the
        camera writes them.
        """
        size = path.stat().st_size
        if len(offsets) == 0 or offsets[0] + 8 > size:
            return 0
        with open(path, "rb") as f:
            f.seek(int(offsets[0]))
            annotation = int.from_bytes(f.read(4), "little")
            f.seek(int(offsets[0]) + max(annotation, 8) - 4)
            image = int.from_bytes(f.read(4), "little")
        end = offsets + max(annotation, 8) + image
        whole = end <= size
        return int(np.argmin(whole)) if not whole.all() else len(offsets)

    def _read_sorted(self, indices):
        out = np.empty((len(indices), *self.shape), self.dtype)
        for k, i in enumerate(indices):
            frame = np.asarray(self._cine[int(i)])
            out[k] = self._to_grey(frame[None].astype(self.dtype, copy=False))[0]
        return out

    def close(self):
        if self._cine is not None:
            self._cine.close()
            self._cine = None
