"""Multi-page TIFF stacks (tifffile).

Memory-mapped when the pages are stored contiguously and uncompressed, page by
page otherwise; calibration from the resolution tags and ImageJ metadata
(``unit``, ``finterval``, ``fps``).
"""

from __future__ import annotations

import contextlib
import logging
import warnings
from pathlib import Path

import numpy as np

from ..calibration import Calibration
from ..errors import RbcVisionError
from .base import Recording, _native_dtype, error_reason
from .params import ReadParams
from .registry import register

TIFF_SUFFIXES = (".tif", ".tiff")


@contextlib.contextmanager
def _quiet_tifffile():
    """Keep tifffile's log lines off the application's handlers for the block.

    A filter on tifffile's logger, removed afterwards (its level and handlers
    belong to the application and are left alone). Yields the list of the
    dropped warnings and errors, so that the reader can say once, as a warning, what a
    damaged file lost.
    """
    logger = logging.getLogger("tifffile")
    dropped: list[str] = []

    def drop(record: logging.LogRecord) -> bool:
        if record.levelno >= logging.WARNING:
            dropped.append(record.getMessage())
        return False

    logger.addFilter(drop)
    try:
        yield dropped
    finally:
        logger.removeFilter(drop)


@register
class TiffRecording(Recording):
    """A (multi-page) TIFF stack; colour pages are read as their luma."""

    label = "a multi-page TIFF"
    suffixes = TIFF_SUFFIXES
    priority = 10

    def __init__(self, path: Path, params: ReadParams):
        super().__init__(path, params)
        self._pages = None   # the pages read one by one when the series is damaged
        with _quiet_tifffile() as dropped:
            self._open(path, damaged=dropped)
        if dropped:  # e.g. a cut stack: tifffile reads the pages before the damage
            declared = self._declared
            count = (f"{self.n_frames} of {declared} frame(s) readable" if declared
                     else f"{self.n_frames} frame(s) readable")
            warnings.warn(f"{path}: damaged TIFF ({dropped[0].split('> ')[-1]}); {count}; "
                          "processing those", stacklevel=3)

    def _open(self, path: Path, damaged: list[str]):
        import tifffile

        try:
            self._tif = tifffile.TiffFile(path)
            series = self._tif.series[0]
        except Exception as exc:  # tifffile raises many types on corrupt files
            raise RbcVisionError(f"{path} is not a readable TIFF ({error_reason(exc)}); "
                                 "expected a (multi-page) TIFF stack") from None
        shape, axes = tuple(series.shape), series.axes
        colour = axes.endswith("S") and shape[-1] in (3, 4)
        frame_shape = shape[-3:-1] if colour else shape[-2:]
        if len(frame_shape) != 2 or min(frame_shape) == 0:
            raise RbcVisionError(f"{path}: series of shape {shape} ({axes}) is not a stack "
                                 "of 2D images")
        self.shape = (int(frame_shape[0]), int(frame_shape[1]))
        self._frame_item = shape[-3:] if colour else shape[-2:]
        self.n_frames = int(np.prod(shape[:len(shape) - len(self._frame_item)]))
        self._series = series
        self._mmap = None
        try:
            self._mmap = tifffile.memmap(path, mode="r").reshape(
                (self.n_frames, *self._frame_item))
        except Exception:  # compressed or scattered pages: read page by page
            self._mmap = None
        self.dtype = _native_dtype(series.dtype)
        self._pages_per_frame = max(1, len(series.pages) // max(self.n_frames, 1))
        self._declared = None
        if damaged or self._mmap is None:
            self._recover(path, series, damaged=bool(damaged))
        first = self._read_sorted(np.array([0]))
        self._set_bit_depth(first)
        self.metadata_calibration = self._calibration()

    # --- a stack cut short ------------------------------------------------------------
    def _data_past_end(self, series) -> bool:
        """Whether the contiguous data of ``series`` run past the end of the file."""
        offset = series.dataoffset
        return offset is not None and offset + series.nbytes > self.path.stat().st_size

    def _recover(self, path: Path, series, damaged: bool):
        """Count and map the frames a damaged stack still holds (``n_frames`` and readers).

        A stack that tifffile writes keeps the first page's directory at the start and
        the others after the data, so a cut file loses every directory but the first,
        while its metadata (tifffile's shape, ImageJ's ``images``) still count every
        frame. Contiguous uncompressed data: the frames whose bytes lie in the file,
        memory-mapped. Otherwise: the pages whose directories survive and decode. A
        stack found whole keeps the reading chosen in :meth:`_open`.
        """
        declared = self.n_frames
        ij = self._tif.imagej_metadata or {}
        page = self._tif.pages[0]
        offset = series.dataoffset
        if len(self._frame_item) == 2 and int(ij.get("images", 0) or 0) > declared:
            declared = int(ij["images"])   # ImageJ's count of grey planes
            if offset is None and page.is_contiguous:   # ImageJ writes the data contiguous
                offset = page.is_contiguous[0]
        if self._mmap is not None and declared == self.n_frames:
            return
        if offset is not None and page.compression == 1:
            item = np.dtype(series.dtype).newbyteorder(self._tif.byteorder)
            frame_bytes = int(np.prod(self._frame_item)) * item.itemsize
            n = int(min(declared, (path.stat().st_size - offset) // frame_bytes))
            if n == self.n_frames and not damaged:
                return
            if n >= 1:
                self._mmap = np.memmap(path, dtype=item, mode="r", offset=offset,
                                       shape=(n, *self._frame_item))
                self._settle(n, declared)
            return
        if self._pages_per_frame != 1:
            return
        pages = [p for p in self._tif.pages if getattr(p, "shape", None) == page.shape]
        if not damaged and len(pages) <= self.n_frames and not self._data_past_end(series):
            return   # the series holds every page there is
        self._mmap, self._pages = None, pages
        n = len(pages)
        while n > 1 and not self._decodes(n - 1):   # a last page cut inside its data
            n -= 1
        self._pages = pages[:n]
        self._settle(n, declared if declared > n else None)

    def _decodes(self, index: int) -> bool:
        try:
            self._pages[index].asarray()
        except Exception:  # tifffile raises many types on a cut page
            return False
        return True

    def _settle(self, n: int, declared: int | None):
        """``n`` frames readable of ``declared`` (None: of an unknown count, more than ``n``)."""
        self.n_frames = n
        if declared is None or n < declared:
            self.truncated_at = n
            self._declared = declared

    def _read_sorted(self, indices):
        if len(indices) == 0:
            return np.empty((0, *self.shape), self.dtype)
        with _quiet_tifffile():
            return self._read_pages(indices)

    def _read_pages(self, indices):
        if self._mmap is not None:
            raw = self._mmap[indices]
        elif self._pages is not None:
            raw = np.stack([self._pages[int(i)].asarray() for i in indices])
        else:
            raw = self._series.asarray(key=[int(i) * self._pages_per_frame for i in indices]
                                       ) if self._pages_per_frame == 1 else np.stack(
                [self._series.asarray(key=int(i)) for i in indices])
            raw = np.asarray(raw).reshape((len(indices), *self._frame_item))
        raw = raw.astype(self.dtype, copy=False) if raw.dtype != self.dtype else raw
        return self._to_grey(np.asarray(raw))

    def _calibration(self) -> Calibration | None:
        page = self._tif.pages[0]
        ij = self._tif.imagej_metadata or {}
        um_per_px = None
        tag = page.tags.get("XResolution")
        if tag is not None:
            num, den = tag.value
            px_per_unit = num / den if den else 0.0
            unit_tag = page.tags.get("ResolutionUnit")
            unit = int(unit_tag.value) if unit_tag is not None else 1
            ij_unit = str(ij.get("unit", "")).lower().replace("\\u00b5", "u")
            if px_per_unit > 0 and not (px_per_unit == 1 and unit == 1):
                if ij_unit in ("micron", "um", "µm", "microns", "micrometer"):
                    um_per_px = 1.0 / px_per_unit
                elif ij_unit in ("nm", "nanometer"):
                    um_per_px = 1e-3 / px_per_unit
                elif ij_unit in ("mm", "millimeter"):
                    um_per_px = 1e3 / px_per_unit
                elif unit == 3:  # centimetre
                    um_per_px = 1e4 / px_per_unit
                elif unit == 2 and px_per_unit not in (72.0, 96.0, 300.0):  # inch, not DPI
                    um_per_px = 25400.0 / px_per_unit
        fps = None
        if ij.get("finterval"):
            fps = 1.0 / float(ij["finterval"])
        elif ij.get("fps"):
            fps = float(ij["fps"])
        if um_per_px is None and fps is None:
            return None
        try:
            return Calibration(um_per_px=um_per_px, fps=fps, source="metadata")
        except RbcVisionError:
            warnings.warn(f"{self.path}: ignoring unusable calibration metadata "
                          f"(um_per_px={um_per_px}, fps={fps})", stacklevel=4)
            return None

    def close(self):
        self._mmap = None
        self._tif.close()

