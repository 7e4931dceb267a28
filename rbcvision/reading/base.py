"""The contract every reader fulfils: :class:`Recording`.

A reader opens one kind of input in its constructor and sets the attributes
listed in :class:`Recording`; it implements :meth:`Recording._read_sorted`
(frames at sorted input indices) and :meth:`Recording.close`. Everything else
(frame selection, chunks, prefetching, random reads, grey conversion) is shared
here. :mod:`rbcvision.reading.registry` picks the reader of a path by its
``suffixes`` and ``priority``.
"""

from __future__ import annotations

import abc
import queue
import re
import threading
import warnings
from pathlib import Path
from typing import ClassVar

import numpy as np

from ..calibration import Calibration
from ..errors import RbcVisionError
from .params import ReadParams


class Recording(abc.ABC):
    """Grey frames of one recording, read lazily: the contract of every reader.

    A reader's constructor ``Reader(path, params)`` opens the input and sets
    ``n_frames``, ``shape``, ``dtype``, ``bit_depth`` and, if the file holds
    any, ``metadata_calibration``; it raises :class:`RbcVisionError` for an
    input it cannot read. The reader implements :meth:`_read_sorted` and
    :meth:`close`; frame selection, :meth:`iter_chunks`, :meth:`read` and
    :meth:`cheap_indices` come from here.

    Class attributes
    ----------------
    label : str
        How messages name the format ("a multi-page TIFF").
    suffixes : tuple of str
        Lower-case file suffixes with the dot that the reader opens.
    priority : int
        Among readers claiming a path (:meth:`claims`) the highest wins.

    Attributes
    ----------
    path : Path
    n_frames : int
        Frames in the input (for a video: the frames actually readable).
    shape : tuple of int
        ``(H, W)`` in pixels.
    dtype : numpy.dtype
        Native dtype of the frames (uint8, uint16 or float32).
    bit_depth : int
        8, 12, 16 or 32 (float); 12 when 16-bit data never exceed 4095.
    metadata_calibration : Calibration or None
        Pixel size and frame rate stored in the file, if any.
    truncated_at : int or None
        Index of the first frame that could not be read in a damaged input (a cut
        video, TIFF stack or camera file); None when every frame is read.
    """

    label: ClassVar[str] = ""
    suffixes: ClassVar[tuple[str, ...]] = ()
    priority: ClassVar[int] = 0

    path: Path
    n_frames: int
    shape: tuple[int, int]
    dtype: np.dtype
    bit_depth: int
    metadata_calibration: Calibration | None = None
    truncated_at: int | None = None

    @classmethod
    def claims(cls, path: Path) -> bool:
        """Whether this reader opens ``path``: by default, a file with one of ``suffixes``."""
        return path.suffix.lower() in cls.suffixes and not path.is_dir()

    def __init__(self, path: Path, params: ReadParams):
        self.path = path
        self.params = params
        self._colour_warned = False
        self._deferred: list[str] | None = None  # warnings raised while prefetching

    # --- frame selection -------------------------------------------------
    @property
    def frame_indices(self) -> np.ndarray:
        """Input indices selected by the read parameters (first, last, step)."""
        p = self.params
        stop = self.n_frames if p.last_frame is None else min(p.last_frame, self.n_frames)
        return np.arange(p.first_frame, stop, p.step, dtype=np.int64)

    def iter_chunks(self, chunk_frames: int | None = None, *, prefetch: int = 0):
        """Yield ``(start_index, frames)`` over the selected frames.

        Parameters
        ----------
        chunk_frames : int, optional
            Frames per chunk (default ``params.chunk_frames``).
        prefetch : int
            Chunks decoded ahead by a reader thread while the caller works on
            the current one (0: read in the caller's thread). Decoding releases
            the GIL, so on two cores reading costs little more than nothing;
            memory grows by ``prefetch`` chunks. Warnings of the reader are
            raised in the caller's thread, with the chunk they concern.

        Yields
        ------
        start_index : int
            Input index of the chunk's first frame.
        frames : (n, H, W) ndarray
            Native dtype, grey. With ``step > 1`` consecutive rows are ``step``
            input frames apart.
        """
        chunks = self._chunks(chunk_frames or self.params.chunk_frames)
        if prefetch <= 0:
            yield from chunks
            return
        yield from self._prefetched(chunks, prefetch)

    def _chunks(self, n: int):
        idx = self.frame_indices
        for a in range(0, len(idx), n):
            sel = idx[a:a + n]
            frames = self._read_sorted(sel)
            if len(frames) == 0:
                return
            yield int(sel[0]), frames
            if len(frames) < len(sel):  # truncated video: stop at the damage
                return

    def _prefetched(self, chunks, depth: int):
        """Run the ``chunks`` generator in a thread, ``depth`` chunks ahead."""
        q: queue.Queue = queue.Queue(maxsize=depth)
        stop = threading.Event()
        done = object()

        def put(item) -> bool:
            while not stop.is_set():
                try:
                    q.put(item, timeout=0.1)
                    return True
                except queue.Full:
                    continue
            return False

        def work():
            try:
                for item in chunks:
                    if not put((item, self._take_deferred())):
                        return
                put((done, self._take_deferred()))
            except BaseException as exc:  # re-raised in the caller's thread
                put((exc, self._take_deferred()))

        self._deferred = []
        thread = threading.Thread(target=work, name="rbcvision-reader", daemon=True)
        thread.start()
        try:
            while True:
                item, messages = q.get()
                for msg in messages:
                    warnings.warn(msg, stacklevel=3)
                if item is done:
                    return
                if isinstance(item, BaseException):
                    raise item
                yield item
        finally:
            stop.set()
            thread.join()
            self._deferred = None

    def _take_deferred(self) -> list[str]:
        got, self._deferred = self._deferred or [], []
        return got

    def _warn(self, msg: str, stacklevel: int):
        """Warn now, or hand the message to the caller's thread when prefetching."""
        if self._deferred is not None:
            self._deferred.append(msg)
        else:
            warnings.warn(msg, stacklevel=stacklevel + 1)

    def read(self, indices) -> np.ndarray:
        """Frames at the given input indices, in the order given.

        Parameters
        ----------
        indices : sequence of int

        Returns
        -------
        (n, H, W) ndarray
        """
        indices = np.asarray(indices, dtype=np.int64).ravel()
        if indices.size and (indices.min() < 0 or indices.max() >= self.n_frames):
            raise RbcVisionError(f"frame indices must lie in [0, {self.n_frames}), got "
                                 f"{indices.min()}..{indices.max()}")
        order = np.unique(indices)
        frames = self._read_sorted(order)
        if len(frames) < len(order):
            raise RbcVisionError(f"{self.path}: frames from {order[len(frames)]} on are "
                                 "unreadable")
        pos = np.searchsorted(order, indices)
        return frames[pos]

    def cheap_indices(self, indices) -> np.ndarray:
        """Selected frames near ``indices`` that are cheap to read at random.

        For sampling (the background): a video decodes a random frame from the
        keyframe before it, so each index moves to the nearest selected keyframe
        when one lies within half the gap to its neighbours and no other index
        took it. Files read page by page (TIFF, folders) return ``indices``.

        Parameters
        ----------
        indices : sorted sequence of int
            Input indices among :attr:`frame_indices`.

        Returns
        -------
        (n,) int64 ndarray
            Sorted, unique, as many as given (duplicates in ``indices`` aside).
        """
        return np.unique(np.asarray(indices, dtype=np.int64))

    @abc.abstractmethod
    def _read_sorted(self, indices: np.ndarray) -> np.ndarray:
        """``(n, H, W)`` grey frames at sorted unique input ``indices`` (native dtype).

        A damaged input may return fewer rows: the frames before the first unreadable one.
        """

    # --- colour handling -------------------------------------------------
    def _to_grey(self, frames: np.ndarray) -> np.ndarray:
        """(n, H, W[, C]) -> (n, H, W), warning once when the input really is colour."""
        if frames.ndim == 3:
            return frames
        c = frames.shape[-1]
        rgb = frames[..., :3] if c >= 3 else frames[..., :1]
        if c >= 3 and not (np.array_equal(rgb[..., 0], rgb[..., 1])
                           and np.array_equal(rgb[..., 0], rgb[..., 2])):
            if not self._colour_warned:
                self._warn(f"{self.path}: colour frames converted to grey "
                           "(luma 0.299 R + 0.587 G + 0.114 B)", stacklevel=3)
                self._colour_warned = True
            grey = rgb.astype(np.float32) @ np.array([0.299, 0.587, 0.114], np.float32)
            if np.issubdtype(frames.dtype, np.integer):
                grey = np.rint(grey).astype(frames.dtype)
            return grey
        return np.ascontiguousarray(rgb[..., 0])

    def _set_bit_depth(self, sample: np.ndarray):
        if self.dtype == np.uint8:
            self.bit_depth = 8
        elif self.dtype == np.uint16:
            self.bit_depth = 12 if int(sample.max(initial=0)) < 4096 else 16
        else:
            self.bit_depth = 32

    @abc.abstractmethod
    def close(self):
        """Release the file."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __repr__(self):
        return (f"<{type(self).__name__} {self.path.name}: {self.n_frames} frames "
                f"{self.shape[0]}x{self.shape[1]} {self.bit_depth}-bit>")


def _native_dtype(dtype) -> np.dtype:
    dtype = np.dtype(dtype)
    if dtype in (np.uint8, np.uint16):
        return dtype
    if dtype.kind in "ui":  # int8/int16/uint32...: keep values, widen to float
        return np.dtype(np.float32)
    if dtype.kind == "f":
        return np.dtype(np.float32)
    if dtype.kind == "b":
        return np.dtype(np.uint8)
    raise RbcVisionError(f"unsupported pixel type {dtype}; expected 8/16-bit integers or float")



def error_reason(exc: BaseException, default: str = "damaged or of another format") -> str:
    """Why a file could not be read, as a short phrase for a one-line message.

    Library errors carry errno numbers (FFmpeg's ``[Errno 1094995529]``), the path
    again, or a repr of the bytes they found; none of that helps the reader of the
    message. An error that says nothing useful (a ``KeyError`` of a parser) gives
    ``default``.

    Parameters
    ----------
    exc : BaseException
        What the library raised.
    default : str
        The phrase for an error without a readable reason.
    """
    strerror = getattr(exc, "strerror", None)
    if isinstance(strerror, str) and strerror.strip():
        return strerror.strip()
    if isinstance(exc, (KeyError, AttributeError, TypeError, IndexError)):
        return default
    lines = str(exc).strip().splitlines()
    text = re.sub(r"\[Errno -?\d+\]\s*", "", lines[0]) if lines else ""
    text = re.sub(r"""[:,]?\s*\w*\s*=?\s*b(['"]).*?\1""", "", text).strip(" :;,")
    return text[:120] if text else default
