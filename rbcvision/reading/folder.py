"""A folder of PNG/TIFF/JPEG/BMP images, one frame each, in natural sort order."""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import numpy as np

from ..errors import RbcVisionError
from .base import Recording, _native_dtype, error_reason
from .formats import IMAGE_SUFFIXES
from .params import ReadParams
from .registry import register
from .tiff import TIFF_SUFFIXES, _quiet_tifffile

__all__ = ["IMAGE_SUFFIXES", "FolderRecording", "natural_key"]


def natural_key(name: str):
    """Sort key that orders ``frame_2`` before ``frame_10``."""
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", name)]


@register
class FolderRecording(Recording):
    """A folder of images, one frame each, in natural sort order of their names.

    Only the most common kind of image is read (a stray file of another kind is
    left out, with a warning); every image must have the first one's size.
    """

    label = "a folder of images"
    suffixes = IMAGE_SUFFIXES
    priority = 10

    @classmethod
    def claims(cls, path: Path) -> bool:
        return path.is_dir()

    def __init__(self, path: Path, params: ReadParams):
        super().__init__(path, params)
        with _quiet_tifffile():
            self._open(path)

    def _open(self, path: Path):
        files = [f for f in path.iterdir()
                 if f.is_file() and f.suffix.lower() in IMAGE_SUFFIXES]
        if not files:
            raise RbcVisionError(f"folder {path} holds no image ({', '.join(IMAGE_SUFFIXES)}); "
                                 "give a folder of frames")
        # one kind of file: a folder with frames as .png and a stray .tif reads the frames
        by_kind: dict[str, list[Path]] = {}
        for f in files:
            by_kind.setdefault(f.suffix.lower().replace("jpeg", "jpg").replace("tiff", "tif"),
                               []).append(f)
        kind = max(by_kind, key=lambda k: len(by_kind[k]))
        if len(by_kind) > 1:
            warnings.warn(f"{path}: mixed image types; reading the {len(by_kind[kind])} "
                          f"{kind} files only", stacklevel=4)
        self._files = sorted(by_kind[kind], key=lambda f: natural_key(f.name))
        self.n_frames = len(self._files)
        first = self._load(self._files[0])
        self.shape = first.shape[:2]
        self.dtype = _native_dtype(first.dtype)
        self._set_bit_depth(self._to_grey(first[None].astype(self.dtype, copy=False)))
        self.metadata_calibration = None

    def _load(self, f: Path) -> np.ndarray:
        import cv2

        if f.suffix.lower() in TIFF_SUFFIXES:
            import tifffile
            try:
                with _quiet_tifffile():
                    img = tifffile.imread(f)
            except Exception as exc:
                raise RbcVisionError(f"{f} is not a readable image ({error_reason(exc)}); "
                                     "remove it from the folder") from None
        else:
            img = cv2.imread(str(f), cv2.IMREAD_UNCHANGED)
            if img is None:
                raise RbcVisionError(f"{f} is not a readable image; remove it from the folder")
            if img.ndim == 3:  # OpenCV gives BGR(A); the grey conversion expects RGB
                img = img[..., [2, 1, 0]] if img.shape[2] >= 3 else img
        return img

    def _read_sorted(self, indices):
        out = np.empty((len(indices), *self.shape), self.dtype)
        for k, i in enumerate(indices):
            img = self._load(self._files[int(i)])
            if img.shape[:2] != self.shape:
                raise RbcVisionError(f"{self._files[int(i)]} is {img.shape[:2]}, the first "
                                     f"image is {self.shape}; all frames must match")
            out[k] = self._to_grey(img[None].astype(self.dtype, copy=False))[0]
        return out

    def close(self):
        """Nothing to release: each image is opened and closed as it is read."""
