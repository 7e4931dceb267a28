"""The phase path's grey-level morphology: scikit-image's against our compiled kernels.

    python benchmarks/phase_morphology_speed.py ["optics: relief" ...] [--no-real]

The phase path (relief and defocus optics) fills the enclosed basins of its contrast
energy (``segment.morphology.fill_basins``: a priority flood from the border) and marks
the markers of the cells it splits (``segment.morphology.h_maxima``: Vincent's hybrid
reconstruction by dilation); both give scikit-image's results pixel for pixel
(``tests/test_phase_morphology.py``). For each trade-off condition named (default:
the three phase-path presets of ``benchmarks/tradeoffs.py``; 200 frames, seed 1) and
for the real four-slits frames (``../shared/real``, where present), ``process_video``
runs serially with our kernels and with scikit-image's ``reconstruction`` and
``h_maxima`` in their place, interleaved, three rounds (two for the real frames);
prints the best CPU seconds of each and their ratio (process time: the machine may
be shared).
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
from skimage.morphology import h_maxima as skimage_h_maxima
from skimage.morphology import reconstruction

import rbcvision.segment.optics as optics
from rbcvision.calibration import Calibration
from rbcvision.pipeline import process_video

PHASE_PRESETS = ("optics: relief", "optics: defocus_above", "optics: defocus_below")
FOURSLITS = Path(__file__).resolve().parents[2] / "shared" / "real" / "rbcdataset_fourslits"
CROSS = np.array([[0, 1, 0], [1, 1, 1], [0, 1, 0]], bool)
OURS = (optics.fill_basins, optics.h_maxima)


def by_reconstruction(img):
    seed = np.full_like(img, img.max())
    seed[0], seed[-1], seed[:, 0], seed[:, -1] = img[0], img[-1], img[:, 0], img[:, -1]
    return reconstruction(seed, img, method="erosion", footprint=CROSS)


def compare(label: str, path: Path, rounds: int, **kwargs) -> None:
    times = {"scikit-image": [], "ours": []}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        process_video(path, threads=False, **kwargs)      # warm: kernels, page cache
        for _ in range(rounds):
            for name, kernels in (("scikit-image", (by_reconstruction, skimage_h_maxima)),
                                  ("ours", OURS)):
                optics.fill_basins, optics.h_maxima = kernels
                t0 = time.process_time()
                res = process_video(path, threads=False, **kwargs)
                times[name].append(time.process_time() - t0)
    optics.fill_basins, optics.h_maxima = OURS
    a, b = min(times["scikit-image"]), min(times["ours"])
    print(f"{label}: serial, best of {rounds}, CPU s: scikit-image {a:.2f}, ours {b:.2f}, "
          f"{a / b:.2f}x; {len(res.cells)} cells", flush=True)


def main(argv) -> None:
    names = [a for a in argv if not a.startswith("--")] or PHASE_PRESETS
    for name in names:
        with tempfile.TemporaryDirectory() as tmp:
            folder = make_scene(Path(tmp) / "scene", tradeoffs.CONDITIONS[name], frames=200,
                                seed=1)
            path = next(p for p in sorted(Path(folder).iterdir())
                        if p.suffix in (".tif", ".tiff", ".avi"))
            compare(f"{name} (200 frames)", path, 3)
    if "--no-real" not in argv and FOURSLITS.is_dir():
        compare("four-slits frames (86, 512x512, chamber)", FOURSLITS, 2,
                calibration=Calibration(um_per_px=None, fps=None))


if __name__ == "__main__":
    main(sys.argv[1:])
