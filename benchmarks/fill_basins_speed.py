"""The phase path's basin filling: scikit-image's reconstruction against our priority flood.

    python benchmarks/fill_basins_speed.py ["optics: relief" ...]

Renders the trade-off conditions named (default: the three phase-path presets of
``benchmarks/tradeoffs.py``; 200 frames, seed 1) and runs ``process_video`` on each,
serially, with ``segment.optics.fill_basins`` as it is and as
``skimage.morphology.reconstruction`` (border seed, 4-connected: the same result,
tests/test_fill_basins.py), interleaved, three rounds; prints the best CPU seconds
of each and their ratio (process time: the machine may be shared).
"""

from __future__ import annotations

import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np
import tradeoffs
from scenes import make_scene
from skimage.morphology import reconstruction

import rbcvision.segment.optics as optics
from rbcvision.pipeline import process_video

PHASE_PRESETS = ("optics: relief", "optics: defocus_above", "optics: defocus_below")
CROSS = np.array([[0, 1, 0], [1, 1, 1], [0, 1, 0]], bool)


def by_reconstruction(img):
    seed = np.full_like(img, img.max())
    seed[0], seed[-1], seed[:, 0], seed[:, -1] = img[0], img[-1], img[:, 0], img[:, -1]
    return reconstruction(seed, img, method="erosion", footprint=CROSS)


def main(names) -> None:
    ours = optics.fill_basins
    for name in names:
        with tempfile.TemporaryDirectory() as tmp:
            folder = make_scene(Path(tmp) / "scene", tradeoffs.CONDITIONS[name], frames=200,
                                seed=1)
            path = next(p for p in sorted(Path(folder).iterdir())
                        if p.suffix in (".tif", ".tiff", ".avi"))
            times = {"reconstruction": [], "priority flood": []}
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                process_video(path, threads=False)      # warm: kernels, page cache
                for _ in range(3):
                    for label, fill in (("reconstruction", by_reconstruction),
                                        ("priority flood", ours)):
                        optics.fill_basins = fill
                        t0 = time.process_time()
                        res = process_video(path, threads=False)
                        times[label].append(time.process_time() - t0)
            optics.fill_basins = ours
            a, b = min(times["reconstruction"]), min(times["priority flood"])
            print(f"{name}: 200 frames, serial, best of 3, CPU s: reconstruction {a:.2f}, "
                  f"priority flood {b:.2f}, {a / b:.2f}x; {len(res.cells)} cells")


if __name__ == "__main__":
    main(sys.argv[1:] or PHASE_PRESETS)
