"""Writing synthetic recordings: multi-page TIFF or lossless AVI, with a sidecar JSON.

The sidecar ``<stem>.json`` carries ``um_per_px`` and ``fps``, which
``rbcvision process`` reads when no calibration is given on the command line.
"""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

import numpy as np

from ..errors import RbcVisionError


def write_recording(frames: np.ndarray, path, *, um_per_px: float | None = None,
                    fps: float | None = None, extra: dict | None = None) -> Path:
    """Write frames as a compressed multi-page TIFF or an AVI, with a sidecar JSON.

    Parameters
    ----------
    frames : (T, H, W) ndarray
        uint8, uint16 or float32 (AVI: uint8 or uint16, lossless FFV1).
    path : str or Path
        ``.tif``/``.tiff`` or ``.avi``.
    um_per_px, fps : float, optional
        Calibration, written to ``<stem>.json`` (and the TIFF's resolution tags).
    extra : dict, optional
        More sidecar entries (e.g. the scene).

    Returns
    -------
    Path
        The recording.
    """
    from ..files import atomic_path, write_json

    path = Path(path)
    frames = np.asarray(frames)
    if frames.ndim != 3:
        raise RbcVisionError(f"frames must be (T, H, W), got shape {frames.shape}")
    suffix = path.suffix.lower()
    with atomic_path(path) as tmp:
        if suffix in (".tif", ".tiff"):
            _write_tiff(frames, tmp, um_per_px, fps)
        elif suffix == ".avi":
            _write_avi(frames, tmp, fps)
        else:
            raise RbcVisionError(f"{path}: expected a .tif, .tiff or .avi name")
    side = {"um_per_px": um_per_px, "fps": fps, "n_frames": int(frames.shape[0]),
            "height_px": int(frames.shape[1]), "width_px": int(frames.shape[2]),
            "dtype": str(frames.dtype), **(extra or {})}
    write_json(side, path.with_suffix(".json"))
    return path


def _write_tiff(frames, tmp, um_per_px, fps):
    import tifffile

    kw = {}
    meta = {"axes": "TYX"}
    if um_per_px:
        kw["resolution"] = (1.0 / um_per_px, 1.0 / um_per_px)
        meta["unit"] = "um"
    if fps:
        meta["finterval"] = 1.0 / fps
    # zlib level 1: half the time of level 6 on rendered frames for 1.6 % more bytes
    # (200 frames of 1000x88: 0.43 s against 0.85 s, 11.6 MB against 11.4 MB)
    tifffile.imwrite(tmp, frames, imagej=frames.dtype != np.float64, metadata=meta,
                     compression="zlib", compressionargs={"level": 1}, **kw)


def _write_avi(frames, tmp, fps):
    """Lossless FFV1 in AVI through PyAV (8-bit grey, or 16-bit grey for uint16)."""
    from fractions import Fraction

    import av

    pix = {np.dtype(np.uint8): "gray", np.dtype(np.uint16): "gray16le"}.get(frames.dtype)
    if pix is None:
        raise RbcVisionError(f"AVI output needs uint8 or uint16 frames, got {frames.dtype}; "
                             "write a .tif for float frames")
    h, w = frames.shape[1:]
    with av.open(str(tmp), "w", format="avi") as out:
        st = out.add_stream("ffv1", rate=Fraction(fps or 30.0).limit_denominator(1000))
        st.width, st.height, st.pix_fmt = w, h, pix
        for f in frames:
            for packet in st.encode(av.VideoFrame.from_ndarray(np.ascontiguousarray(f),
                                                               format=pix)):
                out.mux(packet)
        for packet in st.encode():
            out.mux(packet)


def spec_to_dict(spec) -> dict:
    """JSON-able description of a scene (for the sidecar)."""
    return json.loads(json.dumps(asdict(spec), default=str))
