"""Run time of ``fit_peaks`` as ``rbcvision fit-peaks`` runs it (n = 2000, auto, 200
bootstrap resamples), CPU and wall seconds, median of ``--repeat`` runs, beside the
bootstrap variants of benchmarks/peaks_coverage.py run in the same process.

    python benchmarks/peaks_speed.py --repeat 3
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from peaks_coverage import BS50, VARIANTS, draw

from rbcvision.stats.peaks import PeakFitParams, fit_peaks


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=2000)
    ap.add_argument("--bootstrap", type=int, default=200)
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    x = draw(np.random.default_rng(11), a.n, BS50)
    fit_peaks(x[:200], 2, params=PeakFitParams(n_bootstrap=2))   # numba compile
    rows = {}
    for name, kw in VARIANTS.items():
        cpu, wall = [], []
        for _ in range(a.repeat):
            t0, c0 = time.perf_counter(), time.process_time()
            fit_peaks(x, "auto", params=PeakFitParams(n_bootstrap=a.bootstrap, **kw))
            wall.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
        rows[name] = (np.median(cpu), np.median(wall))
    base = rows["default"][0]
    print(f"n = {a.n}, auto, {a.bootstrap} resamples, median of {a.repeat}")
    print("| variant | CPU s | wall s | CPU ratio to default |")
    print("|---|---|---|---|")
    for name, (c, w) in rows.items():
        print(f"| {name} | {c:.2f} | {w:.2f} | {c / base:.2f} |")


if __name__ == "__main__":
    main()
