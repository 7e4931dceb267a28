"""Cost of the chamber's velocity field and linking, per frame pair / per frame.

Discs of 40 px (the real four-slits cells) moving 0.6 diameters per frame in a
512x512 view at 20 % cover: the velocity field (``MotionEstimator.add`` per pair,
``result``) and the chamber linker (per frame), medians of ``--repeat`` runs, and the
field-free search of ``link.py`` on the same detections for comparison. Prints the
1-minute load: on a shared machine the times scale with it.

    python benchmarks/chamber_motion.py --repeat 5
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))


def main(argv=None) -> int:
    import chamber_scenes as cs

    from rbcvision.link import link_tracks
    from rbcvision.link_chamber import link_chamber
    from rbcvision.motion import MotionEstimator

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--frames", type=int, default=41)
    args = ap.parse_args(argv)
    d = 40.0
    frames, truth = cs.scene(cs.uniform(22.0, 8.0), width=512, height=512, diameter=d,
                             n_frames=args.frames, seed=0)
    det = truth.assign(length=d, width=d, channel=-1, s=np.nan, offset=np.nan)
    add, res, link, free = [], [], [], []
    for _ in range(args.repeat):
        est = MotionEstimator(frames.shape[1:], d, noise=0.01)
        t0 = time.perf_counter()
        est.add(frames, np.arange(len(frames)))
        t1 = time.perf_counter()
        field = est.result()
        t2 = time.perf_counter()
        link_chamber(det, field)
        t3 = time.perf_counter()
        link_tracks(det, [], {})
        t4 = time.perf_counter()
        add.append((t1 - t0) / est.n_pairs)
        res.append(t2 - t1)
        link.append((t3 - t2) / len(frames))
        free.append((t4 - t3) / len(frames))
    print(f"load {os.getloadavg()[0]:.1f}; {len(frames)} frames 512x512, "
          f"{len(truth) / len(frames):.0f} cells/frame, tiles {field.to_dict()['grid']}")
    print(f"velocity field: {1e3 * np.median(add):.1f} ms per frame pair, "
          f"result {1e3 * np.median(res):.0f} ms")
    print(f"chamber linking: {1e3 * np.median(link):.2f} ms per frame "
          f"(field-free search of link.py: {1e3 * np.median(free):.2f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
