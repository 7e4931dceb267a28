"""Read frames lazily from videos, multi-page TIFFs, camera files and image folders.

:func:`open_recording` returns a :class:`Recording` that hands out grey frames
in chunks (``(n, H, W)`` arrays of the file's own dtype), so a long video is
never held in memory. One reader class per format, each in its own module,
fulfils the contract of :class:`~rbcvision.reading.base.Recording`:

- :class:`~rbcvision.reading.video.VideoRecording`: AVI/MP4/MOV/MKV... through
  PyAV (FFmpeg), which keeps 16-bit grey and counts frames exactly; a video
  whose end is missing is read up to the last whole frame, with a warning and
  :attr:`Recording.truncated_at` set;
- :class:`~rbcvision.reading.tiff.TiffRecording`: multi-page TIFF (tifffile),
  memory-mapped when the pages are stored contiguously and uncompressed, page by
  page otherwise; calibration from the resolution tags and ImageJ metadata;
- :class:`~rbcvision.reading.cine.CineRecording`: Phantom ``.cine`` files (through
  the optional package pims), frame rate from the header;
- :class:`~rbcvision.reading.mraw.MrawRecording`: Photron ``.mraw`` with its ``.cih``
  or ``.cihx`` header (8, 12-bit packed or 16-bit), memory-mapped, frame rate from
  the header;
- :class:`~rbcvision.reading.folder.FolderRecording`: a folder of PNG/TIFF/JPEG/BMP
  images in natural sort order (``frame_2`` before ``frame_10``).

:mod:`~rbcvision.reading.registry` chooses the reader of a path by suffix and
priority; adding a format is adding one class (decorated with
:func:`~rbcvision.reading.registry.register`) and its row in
:data:`~rbcvision.reading.formats.BUILTIN_FORMATS`.
``iter_chunks(prefetch=k)`` decodes ``k`` chunks ahead in a reader thread.

Names load on first use, so that ``--help`` can list the formats
(:func:`~rbcvision.reading.formats.format_phrase`) without importing numpy.
"""

from __future__ import annotations

import importlib

from .formats import BUILTIN_FORMATS, IMAGE_SUFFIXES, format_phrase

#: public name -> the module of this package that defines it
_LAZY = {
    "Recording": "base",
    "ReadParams": "params",
    "describe_formats": "registry",
    "open_recording": "registry",
    "reader_for": "registry",
    "readers": "registry",
    "register": "registry",
    "VideoRecording": "video",
    "TIFF_SUFFIXES": "tiff",
    "TiffRecording": "tiff",
    "CineRecording": "cine",
    "MrawRecording": "mraw",
    "FolderRecording": "folder",
    "natural_key": "folder",
}

__all__ = ["BUILTIN_FORMATS", "IMAGE_SUFFIXES", "format_phrase", *_LAZY]


def __getattr__(name):
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_LAZY))
