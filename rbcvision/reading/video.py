"""Videos through PyAV (FFmpeg).

PyAV keeps 16-bit grey and counts frames exactly where OpenCV's
``CAP_PROP_FRAME_COUNT`` only reads the header; a video whose end is missing is
read up to the last whole frame, with a warning and
:attr:`~rbcvision.reading.Recording.truncated_at` set. Frames are decoded in
order; random access seeks only when a keyframe lies between the decoder and the
target, and :meth:`VideoRecording.cheap_indices` moves samples to keyframes.
"""

from __future__ import annotations

import logging
import warnings
from pathlib import Path

import numpy as np

from ..calibration import Calibration
from ..errors import RbcVisionError
from .base import Recording, error_reason
from .params import ReadParams
from .registry import describe_formats, register

log = logging.getLogger(__name__)


@register
class VideoRecording(Recording):
    """A video through PyAV (FFmpeg), grey or as the luma of colour frames.

    Claims any file no other reader does: FFmpeg probes the content, and reads
    more containers than the ``suffixes`` named in messages.
    """

    label = "a video"
    suffixes = (".avi", ".mp4", ".mov", ".mkv", ".m4v", ".wmv", ".mpg", ".mpeg")
    priority = 0

    @classmethod
    def claims(cls, path: Path) -> bool:
        return not path.is_dir()

    def __init__(self, path: Path, params: ReadParams):
        super().__init__(path, params)
        if path.stat().st_size == 0:
            raise RbcVisionError(f"{path} is empty (0 bytes); expected {describe_formats()}")
        import av

        try:
            self._container = av.open(str(path))
            self._stream = self._container.streams.video[0]
        except (av.error.FFmpegError, IndexError, UnicodeDecodeError) as exc:
            reason = ("it holds no video stream" if isinstance(exc, IndexError)
                      else error_reason(exc))
            raise RbcVisionError(f"{path} is not a readable video ({reason}); expected "
                                 f"{describe_formats()}") from None
        st = self._stream
        st.thread_type = "AUTO"
        self._fmt, self.dtype, self._colour = _pick_format(st.codec_context.pix_fmt or "")
        self._palette = self._lut = None
        if (st.codec_context.pix_fmt or "") == "pal8":
            self._setup_palette(st.codec_context.extradata)
        self.shape = (int(st.codec_context.height), int(st.codec_context.width))
        declared = int(st.frames or 0)
        self._pts = self._count_packets()
        self.n_frames = len(self._pts)
        self._opening = True  # damage found while opening is reported once, below
        self._pos = None  # index of the next frame the decoder will give
        self._iter = None
        rate = st.average_rate or st.guessed_rate
        fps = float(rate) if rate else None
        self.metadata_calibration = (Calibration(fps=fps, source="metadata")
                                     if fps and 0 < fps < 1e6 else None)
        if self.n_frames:
            first = self._read_sorted(np.array([0]))
            if len(first) == 0:
                raise RbcVisionError(f"{path}: no frame could be decoded; the file is corrupt")
            self._set_bit_depth(first)
            self._check_chroma()
            self._check_tail()
        self._opening = False
        if declared and self.n_frames < declared and self.truncated_at is None:
            self.truncated_at = self.n_frames
        if self.truncated_at is not None:
            warnings.warn(f"{path}: video truncated, {self.n_frames} of {declared or '?'} "
                          "frames readable; processing those", stacklevel=3)

    def _check_tail(self, tries: int = 8):
        """Make ``n_frames`` the count of *decodable* frames at the end of the file.

        A cut file often ends in a partial packet: it counts, but does not decode.
        Decoding the last frames (a seek each) finds that before any stage asks.
        """
        for _ in range(tries):
            last = self.n_frames - 1
            if last <= 0 or len(self._read_sorted(np.array([last]))) == 1:
                return
            # _note_damage has lowered n_frames to `last`: try the frame before

    def _check_chroma(self):
        """Warn when a YUV stream's first frame carries colour (its luma is used)."""
        if self._colour or not self._stream.codec_context.pix_fmt.startswith(("yuv", "yuvj")):
            return
        self._decode_from(0)
        item = self._next_frame()
        if item is None:
            return
        try:
            rgb = item[1].to_ndarray(format="rgb24")
        except ValueError:
            return
        spread = np.abs(rgb.astype(np.int16) - rgb[..., 1:2].astype(np.int16)).max()
        if spread > 8:  # lossy codecs leave a few levels of chroma noise in grey video
            warnings.warn(f"{self.path}: colour video, using its luma as grey", stacklevel=4)

    def _count_packets(self) -> np.ndarray:
        """Presentation times of every whole video packet, in display order.

        Also sets ``_keys``: the display indices of the keyframes (where a seek
        lands), so that :meth:`_decode_from` can tell decoding on from seeking.
        """
        import av

        pts, key = [], []
        try:
            for packet in self._container.demux(self._stream):
                t = packet.pts if packet.pts is not None else packet.dts
                if packet.size and t is not None:
                    pts.append(t)
                    key.append(packet.is_keyframe)
        except av.error.FFmpegError as exc:
            log.debug("demux stopped: %s", exc)
        self._container.seek(0, stream=self._stream) if pts else None
        pts, first = np.unique(np.asarray(pts, dtype=np.int64), return_index=True)
        key = np.asarray(key, dtype=bool)[first] if len(key) else np.zeros(0, bool)
        self._keys = np.flatnonzero(key) if key.any() else np.zeros(0, np.int64)
        return pts

    def cheap_indices(self, indices) -> np.ndarray:
        want = super().cheap_indices(indices)
        keys = np.intersect1d(self._keys, self.frame_indices)
        if len(want) < 2 or len(keys) == 0 or len(keys) == len(self.frame_indices):
            return want
        reach = np.diff(want) / 2  # half the gap to each neighbour
        reach = np.minimum(np.r_[reach[:1], reach], np.r_[reach, reach[-1:]])
        pos = np.clip(np.searchsorted(keys, want), 1, len(keys) - 1)
        lo, hi = keys[pos - 1], keys[pos]
        near = np.where(np.abs(want - lo) <= np.abs(hi - want), lo, hi)
        if len(keys) == 1:
            near = np.full_like(want, keys[0])
        ok = np.abs(near - want) <= reach
        ok &= ~np.isin(near, want[~ok])        # never collide with an index kept as is
        _, first = np.unique(near[ok], return_index=True)   # one index per keyframe
        take = np.flatnonzero(ok)[first]
        out = want.copy()
        out[take] = near[take]
        return np.unique(out) if len(np.unique(out)) == len(want) else want

    def _decode_from(self, index: int):
        """Position the decoder so that the next frame yielded is ``index``.

        Decoding on from the current position is cheaper than a seek whenever no
        keyframe lies between it and ``index`` (a seek restarts at the keyframe
        before ``index``): sorted reads of sampled frames then decode each
        group of pictures at most once. Without keyframe flags, decode on for up
        to 64 frames.
        """
        pos = self._pos
        if pos is not None and pos <= index:
            if len(self._keys):
                k = int(self._keys[max(np.searchsorted(self._keys, index, "right") - 1, 0)])
                if k <= pos:
                    return
            elif index < pos + 64:
                return
        self._container.seek(int(self._pts[index]), stream=self._stream, backward=True)
        self._iter = self._container.decode(self._stream)
        self._pos = None

    def _next_frame(self):
        """Next decoded frame as (index, grey ndarray) or None at the end/damage."""
        import av

        try:
            frame = next(self._iter)
        except (StopIteration, av.error.FFmpegError):
            return None
        if frame.pts is None:
            idx = self._pos if self._pos is not None else 0
        else:
            idx = int(np.searchsorted(self._pts, frame.pts))
        self._pos = idx + 1
        return idx, frame

    def _read_sorted(self, indices):
        out = np.empty((len(indices), *self.shape), self.dtype)
        n_ok = 0
        for k, target in enumerate(indices):
            target = int(target)
            self._decode_from(target)
            got = None
            while True:
                item = self._next_frame()
                if item is None:
                    break
                idx, frame = item
                if idx == target:
                    got = frame
                    break
                if idx > target:  # seek overshot (non-keyframe target): restart earlier
                    break
            if got is None:
                self._note_damage(target)
                break
            out[k] = self._frame_array(got)
            n_ok += 1
        return out[:n_ok]

    def _setup_palette(self, extradata):
        """Palette of an 8-bit indexed stream (uncompressed AVI with a palette).

        The AVI header's palette (RGBQUAD: blue, green, red, 0) is kept: the
        demuxer attaches it to the first packet only, so after a seek frames
        decode with an empty palette. A grey palette makes the frames grey
        (no colour conversion, no warning).
        """
        pal = np.frombuffer(bytes(extradata or b""), np.uint8)
        if len(pal) >= 4 and len(pal) % 4 == 0:
            self._set_palette(pal.reshape(-1, 4))
        self._colour = False   # decided by the palette, per frame if need be

    def _set_palette(self, bgra: np.ndarray):
        """Lookup table index -> grey (luma for a colour palette) from (n, 4) BGRA."""
        pal = np.zeros((256, 4), np.uint8)
        pal[: min(len(bgra), 256)] = bgra[:256]
        b, g, r = (pal[:, k].astype(np.float32) for k in range(3))
        grey = (b == g).all() and (g == r).all()
        if not grey and not self._colour_warned:
            self._warn(f"{self.path}: colour frames converted to grey "
                       "(luma 0.299 R + 0.587 G + 0.114 B)", stacklevel=4)
            self._colour_warned = True
        lut = pal[:, 0].copy() if grey else np.rint(0.299 * r + 0.587 * g + 0.114 * b
                                                     ).astype(np.uint8)
        self._palette = pal
        self._lut = None if np.array_equal(lut, np.arange(256)) else lut  # None: identity

    def _indexed_array(self, frame) -> np.ndarray:
        """Grey frame of a ``pal8`` frame: its index plane through the palette."""
        idx = self._plane(frame)
        pal = np.frombuffer(frame.planes[1], np.uint8).reshape(-1, 4)[:256]
        if pal.any() and (self._palette is None or not np.array_equal(pal, self._palette)):
            self._set_palette(pal)   # the file's palette changed (or the header had none)
        return idx if self._lut is None else self._lut[idx]

    def _plane(self, frame) -> np.ndarray:
        """View of the first plane (rows padded to line_size), without a copy."""
        plane = frame.planes[0]
        h, w = self.shape
        item = self.dtype.itemsize
        return np.frombuffer(plane, self.dtype.newbyteorder("<")).reshape(
            h, plane.line_size // item)[:, :w]

    def _frame_array(self, frame) -> np.ndarray:
        if frame.format.name == "pal8":
            return self._indexed_array(frame)
        if self._colour:
            rgb = frame.to_ndarray(format="rgb24")
            return self._to_grey(rgb[None])[0]
        if frame.format.name != self._fmt:
            return frame.to_ndarray(format=self._fmt).astype(self.dtype, copy=False)
        # grey already (FFV1, rawvideo Y800/gray16): view the plane instead of
        # to_ndarray, which costs as much again as the copy into the chunk. For
        # uncompressed video the decoder hands out the packet's own bytes, so this
        # read is one memcpy per frame (an own RIFF parser with np.memmap would
        # save nothing more and lose FFmpeg's handling of damaged files).
        return self._plane(frame)

    def _note_damage(self, index: int):
        if self.truncated_at is None or index < self.truncated_at:
            self.truncated_at = index
            if not self._opening:
                self._warn(f"{self.path}: frame {index} could not be decoded; "
                           "stopping there (truncated or damaged video)", stacklevel=4)
        self.n_frames = min(self.n_frames, index)

    def close(self):
        self._container.close()


def _pick_format(pix_fmt: str):
    """PyAV output format, dtype, and whether the stream may carry colour."""
    pf = pix_fmt.lower()
    if pf.startswith("gray") or pf.startswith("grey") or pf in ("y8", "y16"):
        if "16" in pf or "12" in pf or "10" in pf:
            return "gray16le", np.dtype(np.uint16), False
        return "gray", np.dtype(np.uint8), False
    if pf.startswith(("yuv", "yuvj", "nv12", "nv21")):
        # luma is the grey image; chroma checked on decode only for RGB formats
        deep = any(t in pf for t in ("10", "12", "16"))
        return ("gray16le" if deep else "gray"), np.dtype(np.uint16 if deep else np.uint8), False
    return "gray", np.dtype(np.uint8), True
