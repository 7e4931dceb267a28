"""Synthetic recordings for the batch benchmarks: long TIFF stacks written frame by frame.

Bright-field-like frames of one horizontal single-file channel: a bright
background, two dark walls, and dark elliptic cells entering upstream and
moving downstream at a steady speed with a little noise. Good enough to load
the pipeline realistically (cells to segment, link and cluster); the truth
tests use the project's renderer instead.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import tifffile

SHAPE = (96, 480)
"""Default frame size (H, W): a 12 um channel at 0.4 um/px in a 190 um wide view."""


def write_recording(path, n_frames: int, *, shape=SHAPE, speed_px=6.0, spacing_px=45.0,
                    seed=0, um_per_px=0.4, fps=300.0, block=500) -> Path:
    """Write an ``n_frames`` uint8 TIFF stack and its calibration sidecar.

    Parameters
    ----------
    path : str or Path
        ``.tif`` file to write (contiguous uncompressed pages).
    n_frames : int
    shape : (H, W)
        Frame size in pixels; the channel runs along x through the middle.
    speed_px : float
        Cell speed in px/frame (downstream = +x).
    spacing_px : float
        Mean distance between consecutive cells (exponential gaps, >= 24 px).
    seed : int
    um_per_px, fps : float
        Written to the ``<stem>.json`` sidecar.
    block : int
        Frames generated at once (bounds the writer's memory).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    h, w = shape
    total = speed_px * n_frames + w + 100
    gaps = np.maximum(24.0, rng.exponential(spacing_px, int(total / 24) + 10))
    starts = -np.cumsum(gaps)  # cell positions at frame 0, all upstream of the view...
    starts = starts + total  # ...shifted so cells keep entering for the whole recording
    offsets = rng.normal(0, 1.5, starts.size)
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    cy = h / 2
    base = np.full((h, w), 190, np.float32)
    base[np.abs(yy - cy) > 16] = 150  # outside the walls
    base[np.abs(np.abs(yy - cy) - 16) < 1.5] = 70  # the walls
    with tifffile.TiffWriter(path) as tif:
        for b0 in range(0, n_frames, block):
            frames = np.empty((min(block, n_frames - b0), h, w), np.uint8)
            for j in range(frames.shape[0]):
                x = starts - total + speed_px * (b0 + j) + w
                img = base.copy()
                for xc, oc in zip(x[(x > -15) & (x < w + 15)],
                                  offsets[(x > -15) & (x < w + 15)], strict=True):
                    r2 = ((xx - xc) / 10.0) ** 2 + ((yy - cy - oc) / 8.5) ** 2
                    img -= 90.0 * (r2 < 1)
                img += rng.normal(0, 4, img.shape).astype(np.float32)
                frames[j] = np.clip(img, 0, 255)
            for frame in frames:
                tif.write(frame, contiguous=True, photometric="minisblack")
    path.with_suffix(".json").write_text(json.dumps({"um_per_px": um_per_px, "fps": fps}))
    return path


def write_manifest(folder, recordings) -> Path:
    """``manifest.csv`` listing ``recordings`` (calibration from their sidecars)."""
    folder = Path(folder)
    lines = ["path,um_per_px,fps"] + [f"{Path(r).relative_to(folder).as_posix()},,"
                                      for r in recordings]
    manifest = folder / "manifest.csv"
    manifest.write_text("\n".join(lines) + "\n")
    return manifest


def frame_stats(path, out_dir, *, um_per_px=None, fps=None, viscosity_mPas=None, config=None,
                fmt="parquet"):
    """Light task body (no pipeline): stream the frames, write per-frame statistics."""
    import pandas as pd

    from rbcvision.outputs import AtomicDir, write_json, write_table

    rows = []
    with tifffile.TiffFile(path) as tif:
        for i, page in enumerate(tif.pages):
            a = page.asarray()
            rows.append((i, float(a.mean()), int((a < 120).sum())))
    with AtomicDir(out_dir) as stage:
        write_table(pd.DataFrame(rows, columns=["frame", "mean", "dark"]),
                    stage / f"frames.{fmt}", fmt=fmt)
        write_json({"frames_read": len(rows)}, stage / "summary.json")
    return {"frames": len(rows)}
