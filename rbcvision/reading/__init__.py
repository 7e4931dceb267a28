"""Read frames lazily from videos, multi-page TIFFs and image folders.

:func:`open_recording` returns a :class:`Recording` that hands out grey frames
in chunks (``(n, H, W)`` arrays of the file's own dtype), so a long video is
never held in memory. One reader class per format, each in its own module,
fulfils the contract of :class:`~rbcvision.reading.base.Recording`:

- :class:`~rbcvision.reading.tiff.TiffRecording`: multi-page TIFF (tifffile),
  memory-mapped when the pages are stored contiguously and uncompressed, page by
  page otherwise; calibration from the resolution tags and ImageJ metadata;
- :class:`~rbcvision.reading.folder.FolderRecording`: a folder of PNG/TIFF/JPEG/BMP
  images in natural sort order (``frame_2`` before ``frame_10``);
- :class:`~rbcvision.reading.video.VideoRecording`: AVI/MP4/MOV/MKV... through
  PyAV (FFmpeg), which keeps 16-bit grey and counts frames exactly; a video
  whose end is missing is read up to the last whole frame, with a warning and
  :attr:`Recording.truncated_at` set.

:mod:`~rbcvision.reading.registry` chooses the reader of a path by suffix and
priority; adding a format is adding one class (decorated with
:func:`~rbcvision.reading.registry.register`) and importing its module here.
``iter_chunks(prefetch=k)`` decodes ``k`` chunks ahead in a reader thread.
"""

from __future__ import annotations

from .base import Recording
from .params import ReadParams
from .registry import describe_formats, open_recording, reader_for, readers, register

# the readers register themselves on import; messages list them in this order
from .video import VideoRecording  # isort: skip
from .tiff import TIFF_SUFFIXES, TiffRecording  # isort: skip
from .folder import IMAGE_SUFFIXES, FolderRecording, natural_key  # isort: skip

__all__ = ["IMAGE_SUFFIXES", "TIFF_SUFFIXES", "FolderRecording", "ReadParams", "Recording",
           "TiffRecording", "VideoRecording", "describe_formats", "natural_key",
           "open_recording", "reader_for", "readers", "register"]
