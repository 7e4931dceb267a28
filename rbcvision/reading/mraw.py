"""Photron ``.mraw`` recordings with their ``.cih`` text header, memory-mapped.

The ``.cih`` header is ``Key : Value`` lines (the ``.cihx`` of newer Photron
software holds the same values as XML, mapped to the same keys); the keys read are
``Record Rate(fps)`` (the acquisition rate), ``Image Width``, ``Image Height``,
``Total Frame``, ``Color Type``, ``Color Bit`` (bits per pixel as stored: 8, 12 or
16), ``EffectiveBit Depth``/``EffectiveBit Side`` (which bits of a 16-bit word hold
the data) and ``File Format`` (``MRaw``). The ``.mraw`` file is the frames one after
another with no header, rows top to bottom: 8-bit bytes, 16-bit little-endian words,
or 12-bit packed (two pixels in three bytes, most significant bits first).

Written here rather than through pyMRAW, the reader on PyPI: pyMRAW is GPL-3
(this package is BSD-3, so an import of it would bind redistributions), loads a
12-bit file into memory whole, and requires the retired ``nose``. The format is
small enough to read with :func:`numpy.memmap` directly.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from ..calibration import Calibration
from ..errors import RbcVisionError
from .base import Recording
from .params import ReadParams
from .registry import register

_REQUIRED = ("Image Width", "Image Height", "Total Frame", "Color Bit")


def read_cih(path: Path) -> dict[str, str]:
    """The ``Key : Value`` lines of a ``.cih`` header (comments and other lines skipped).

    Parameters
    ----------
    path : Path
        The ``.cih`` file.

    Returns
    -------
    dict of str to str
        Values as written, stripped; the first occurrence of a key wins.
    """
    try:
        text = path.read_bytes().decode("utf-8", errors="replace")
    except OSError as exc:
        raise RbcVisionError(f"{path} cannot be read ({exc.strerror or exc}); check the "
                             "file and its permissions") from None
    header: dict[str, str] = {}
    for line in text.splitlines():
        key, sep, value = line.partition(" : ")
        if sep and not key.startswith("#"):
            header.setdefault(key.strip(), value.strip())
    return header


#: .cihx element path (under <cih>) -> the .cih key of the same value
_CIHX_KEYS = {
    "recordInfo/recordRate": "Record Rate(fps)",
    "frameInfo/totalFrame": "Total Frame",
    "imageDataInfo/resolution/width": "Image Width",
    "imageDataInfo/resolution/height": "Image Height",
    "imageDataInfo/colorInfo/type": "Color Type",
    "imageDataInfo/colorInfo/bit": "Color Bit",
    "imageDataInfo/effectiveBit/depth": "EffectiveBit Depth",
    "imageDataInfo/effectiveBit/side": "EffectiveBit Side",
    "imageFileInfo/fileFormat": "File Format",
}


def read_cihx(path: Path) -> dict[str, str]:
    """The values of a ``.cihx`` header (XML after a binary prefix) under ``.cih`` keys.

    Parameters
    ----------
    path : Path
        The ``.cihx`` file.

    Returns
    -------
    dict of str to str
        Only the keys of :data:`_CIHX_KEYS` that the file has.
    """
    import xml.etree.ElementTree as ET

    try:
        data = path.read_bytes()
    except OSError as exc:
        raise RbcVisionError(f"{path} cannot be read ({exc.strerror or exc}); check the "
                             "file and its permissions") from None
    start, end = data.find(b"<cih>"), data.rfind(b"</cih>")
    try:
        if start < 0 or end < start:
            raise ET.ParseError("no <cih> element")
        root = ET.fromstring(data[start:end + len(b"</cih>")].decode("utf-8", "replace"))
    except ET.ParseError:
        raise RbcVisionError(f"{path} is not a readable .cihx header (no <cih> XML); "
                             "expected the header Photron software writes beside a .mraw"
                             ) from None
    found = {key: root.findtext(where) for where, key in _CIHX_KEYS.items()}
    return {k: v.strip() for k, v in found.items() if v is not None and v.strip()}


def unpack_12bit(packed: np.ndarray) -> np.ndarray:
    """Pixels of 12-bit packed data: each 3 bytes hold two pixels, high bits first.

    Parameters
    ----------
    packed : (..., 3k) uint8 ndarray

    Returns
    -------
    (..., 2k) uint16 ndarray
        Values 0..4095.
    """
    b = packed.reshape((*packed.shape[:-1], -1, 3)).astype(np.uint16)
    out = np.empty((*b.shape[:-1], 2), np.uint16)
    out[..., 0] = (b[..., 0] << 4) | (b[..., 1] >> 4)
    out[..., 1] = ((b[..., 1] & 0x0F) << 8) | b[..., 2]
    return out.reshape((*packed.shape[:-1], -1))


@register
class MrawRecording(Recording):
    """A Photron MRAW recording: give the ``.cih``/``.cihx`` header or the ``.mraw``.

    Monochrome 8-bit, 12-bit packed and 16-bit data; the frame rate of the header is
    the recording's :attr:`metadata_calibration`. A ``.mraw`` shorter than the header
    says is read up to its last whole frame, with a warning.
    """

    label = "a Photron MRAW recording"
    suffixes = (".cih", ".cihx", ".mraw")
    priority = 10

    def __init__(self, path: Path, params: ReadParams):
        super().__init__(path, params)
        self._raw = None
        given_raw = path.suffix.lower() == ".mraw"
        cih = _header_of(path) if given_raw else path
        raw = path if given_raw else _sibling(path, ".mraw")
        if not cih.is_file():
            raise RbcVisionError(f"{path}: its header {cih.name} is missing; an MRAW "
                                 "recording needs the .cih (or .cihx) file beside the .mraw")
        header = read_cihx(cih) if cih.suffix.lower() == ".cihx" else read_cih(cih)
        width, height, total, bits = (_int(header, cih, k) for k in _REQUIRED)
        if not raw.is_file():
            raise RbcVisionError(f"{path}: its frames {raw.name} are missing; keep the "
                                 ".mraw file beside the .cih")
        fmt = header.get("File Format", "MRaw")
        if fmt.lower() != "mraw":
            raise RbcVisionError(f"{cih}: File Format is {fmt!r}; only MRaw recordings are "
                                 "read (export the frames as TIFF otherwise)")
        if header.get("Color Type", "Mono").lower() not in ("mono", "monochrome"):
            raise RbcVisionError(f"{cih}: Color Type {header['Color Type']!r}; only "
                                 "monochrome MRAW recordings are read")
        if bits not in (8, 12, 16):
            raise RbcVisionError(f"{cih}: Color Bit {bits}; expected 8, 12 or 16")
        if width < 1 or height < 1:
            raise RbcVisionError(f"{cih}: image size {width}x{height}; expected positive")
        if bits == 12 and (width * height) % 2:
            raise RbcVisionError(f"{cih}: 12-bit packed frames need an even pixel count, "
                                 f"got {width}x{height}")
        self.shape = (height, width)
        self.dtype = np.dtype(np.uint8 if bits == 8 else np.uint16)
        self._bits = bits
        effective = int(header.get("EffectiveBit Depth", bits) or bits)
        self.bit_depth = bits if not 0 < effective <= bits else effective
        # data in the high bits of 16-bit words: shift them down to the pixel value
        high = header.get("EffectiveBit Side", "Lower").lower() == "higher"
        self._shift = 16 - self.bit_depth if bits == 16 and high else 0
        self._frame_bytes = width * height * bits // 8
        self._open_frames(raw, total)
        self.metadata_calibration = _fps_calibration(header, cih)

    def _open_frames(self, raw: Path, total: int):
        whole = raw.stat().st_size // self._frame_bytes
        self.n_frames = min(total, whole)
        if self.n_frames < total:
            self.truncated_at = self.n_frames
            warnings.warn(f"{raw}: {self.n_frames} of {total} frames are in the file (it is "
                          "shorter than its header says); processing those", stacklevel=4)
        if self.n_frames == 0:
            return
        h, w = self.shape
        if self._bits == 8:
            dtype, shape = np.uint8, (self.n_frames, h, w)
        elif self._bits == 16:
            dtype, shape = np.dtype("<u2"), (self.n_frames, h, w)
        else:
            dtype, shape = np.uint8, (self.n_frames, self._frame_bytes)
        self._raw = np.memmap(raw, dtype=dtype, mode="r", shape=shape)

    def _read_sorted(self, indices):
        if len(indices) == 0:
            return np.empty((0, *self.shape), self.dtype)
        raw = np.asarray(self._raw[indices])
        if self._bits == 12:
            return unpack_12bit(raw).reshape((len(indices), *self.shape))
        if self._bits == 16:
            raw = raw.astype(np.uint16, copy=False)   # native byte order
            return raw >> self._shift if self._shift else raw
        return raw

    def close(self):
        self._raw = None


def _sibling(path: Path, suffix: str) -> Path:
    """``path`` with ``suffix``, in whichever letter case exists on disk."""
    for candidate in (path.with_suffix(suffix), path.with_suffix(suffix.upper())):
        if candidate.is_file():
            return candidate
    return path.with_suffix(suffix)


def _header_of(raw: Path) -> Path:
    """The header beside a ``.mraw``: its ``.cih``, else its ``.cihx`` (``.cih`` if neither)."""
    cih = _sibling(raw, ".cih")
    if cih.is_file():
        return cih
    cihx = _sibling(raw, ".cihx")
    return cihx if cihx.is_file() else cih


def _int(header: dict, cih: Path, key: str) -> int:
    value = header.get(key)
    if value is None:
        raise RbcVisionError(f"{cih} is not a readable {cih.suffix.lower()} header: no "
                             f"{key!r}; expected the header Photron software writes beside "
                             "a .mraw")
    try:
        return int(float(value))
    except ValueError:
        raise RbcVisionError(f"{cih}: {key} is {value!r}; expected a number") from None


def _fps_calibration(header: dict, cih: Path) -> Calibration | None:
    value = header.get("Record Rate(fps)")
    if value is None:
        return None
    try:
        return Calibration(fps=float(value), source="metadata")
    except (ValueError, RbcVisionError):
        warnings.warn(f"{cih}: ignoring unusable Record Rate(fps) {value!r}", stacklevel=5)
        return None
