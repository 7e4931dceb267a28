"""Bootstrap coverage of the two-peak fit (paper Table 3, BS 50 mbar).

Seeded Monte Carlo: draw ``--draws`` samples of size ``--n`` from the paper's BS 50 mbar
double bi-Gaussian (weights 0.6 / 0.4, our choice), fit two peaks with bootstrap
standard errors, and count per parameter the fraction of draws with
|estimate - truth| <= 1.96 SE (nominal 95 %). Also prints the Monte-Carlo spread of the
estimates beside the median bootstrap SE, the median and largest |error| / SE, and the
CPU time per fit. Each bootstrap variant listed in ``--variants`` runs on the same draws.

    python benchmarks/peaks_coverage.py --draws 40 --n 2000 --bootstrap 100
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from rbcvision.stats.peaks import PEAK_KEYS, PeakFitParams, fit_peaks, sample_mixture

BS50 = np.array([(7.67, 1.37, 1.52, 0.6), (11.56, 1.61, 1.64, 0.4)])
NAMES = ["L1", "w1-", "w1+", "a1", "L2", "w2-", "w2+", "a2"]
VARIANTS = {   # PeakFitParams overrides; the first is the default and the baseline
    "default": {},
    "sd-only": {"se_includes_bias": False},
    "restarts5": {"bootstrap_start_quantiles": (0.2, 0.35, 0.5, 0.65, 0.8)},
    "from-best": {"bootstrap_restarts": False},
}


def run_variant(name, kwargs, samples, n_bootstrap):
    est, se, times = [], [], []
    for i, x in enumerate(samples):
        params = PeakFitParams(n_bootstrap=n_bootstrap, seed=i, **kwargs)
        t0 = time.process_time()    # CPU time: the machine is shared
        fit = fit_peaks(x, 2, params=params)
        times.append(time.process_time() - t0)
        est.append([p[k] for p in fit.peaks for k in PEAK_KEYS])
        se.append([p[k + "_se"] for p in fit.peaks for k in PEAK_KEYS])
    est, se = np.array(est), np.array(se)
    err = np.abs(est - BS50.ravel())
    cover = (err <= 1.96 * se).mean(axis=0)
    ratio = np.median(err / se, axis=0)
    print(f"\n## {name} {kwargs}  (median {np.median(times):.2f} CPU s per fit, "
          f"{len(samples)} draws, {n_bootstrap} resamples)")
    worst = np.max(err / se, axis=0)
    print("| param | truth | mean est | MC sd | median SE | median |err|/SE | max |err|/SE "
          "| coverage |")
    print("|---|---|---|---|---|---|---|---|")
    for j, nm in enumerate(NAMES):
        print(f"| {nm} | {BS50.ravel()[j]:.2f} | {est[:, j].mean():.2f} | "
              f"{est[:, j].std(ddof=1):.2f} | {np.median(se[:, j]):.2f} | {ratio[j]:.2f} | "
              f"{worst[j]:.1f} | {100 * cover[j]:.0f} % |")
    return np.median(times)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--draws", type=int, default=40)
    ap.add_argument("--n", type=int, default=2000)
    ap.add_argument("--bootstrap", type=int, default=100)
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--variants", default=",".join(VARIANTS))
    a = ap.parse_args()
    rng = np.random.default_rng(a.seed)
    samples = [sample_mixture(rng, a.n, BS50) for _ in range(a.draws)]
    fit_peaks(samples[0][:200], 2, params=PeakFitParams(n_bootstrap=2))   # numba compile
    t0 = time.perf_counter()
    medians = {v: run_variant(v, VARIANTS[v], samples, a.bootstrap)
               for v in a.variants.split(",")}
    base = next(iter(medians.values()))
    print("\nmedian CPU time per fit, ratio to the first variant: "
          + ", ".join(f"{v} {t:.2f} s ({t / base:.2f}x)" for v, t in medians.items()))
    print(f"total {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
