"""How the paper run's numbers converge with the frames per recording.

    python pipelines/paper/convergence.py DIR [--frames 375 750 1500 3000]

Reads a finished ``pipelines/paper/run.py`` output (``DIR/manifest.csv`` and
``DIR/results``), keeps only the first N frames of every recording (cells,
pairs and clusters with ``frame < N``; tracks that end before N) and prints,
for each N, the statistics the report compares with the paper: mean velocity
(Table 1), median n = 2 cluster length (Table "median"), the number of
hydrodynamic n = 2 clusters that feed the double-peak fit and the fitted peak
centres (Table 3). The last N is the reference: a number that still moves
between the two largest N is not converged. No rendering or processing is
redone, so this costs a few seconds per N.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

import numpy as np
import pandas as pd


def truncate(results: dict, frames: int) -> dict:
    """The result tables as if every recording had only its first ``frames`` frames."""
    out = {}
    for name, df in results.items():
        if "frame" in df.columns:
            out[name] = df[df["frame"] < frames]
        elif "last_frame" in df.columns:
            out[name] = df[df["last_frame"] < frames]
        else:
            out[name] = df
    return out


def summary(stats: dict) -> pd.DataFrame:
    """One row per (solution, dp_mbar): the compared numbers of one truncation."""
    t1 = stats["table1"].set_index(["solution", "dp_mbar"])["v_mean_mm_s"].rename("v_mm_s")
    med = stats["median"]
    med2 = med[med["n"] == 2].set_index(["solution", "dp_mbar"])
    passing = stats["passing"]
    hyd = passing[(passing["n"] == 2) & (passing["kind"] == "hydrodynamic")]
    n_hyd = hyd.groupby(["solution", "dp_mbar"]).size().rename("n2_hydro")
    n_all = passing[passing["n"] == 2].groupby(["solution", "dp_mbar"]).size().rename("n2")
    parts = [t1, med2["median_um"].rename("median_n2_um") if "median_um" in med2 else None,
             n_all, n_hyd]
    t3 = stats["table3"]
    if len(t3):
        def centres(r):
            c = [r[k] for k in ("L1_um", "L2_um") if np.isfinite(r[k])]
            return "/".join(f"{v:.2f}" for v in c) or "-"

        parts.append(t3.set_index(["solution", "dp_mbar"]).apply(centres, axis=1)
                     .rename("peaks_um"))
    return pd.concat([p for p in parts if p is not None], axis=1)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run_dir", help="output folder of pipelines/paper/run.py")
    ap.add_argument("--frames", type=int, nargs="+", default=[375, 750, 1500, 3000])
    args = ap.parse_args(argv)
    from rbcvision.manifest import read_manifest
    from rbcvision.stats.results import load_results
    from rbcvision.stats.statistics import paper_statistics

    run = Path(args.run_dir)
    results = load_results(read_manifest(run / "manifest.csv"), run / "results")
    rows = []
    for n in sorted(args.frames):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            s = summary(paper_statistics(truncate(results, n)))
        rows.append(s.assign(frames=n).reset_index())
    table = pd.concat(rows, ignore_index=True)
    wide = table.pivot_table(index=["solution", "dp_mbar"], columns="frames",
                             values=[c for c in ("v_mm_s", "median_n2_um", "n2", "n2_hydro")
                                     if c in table], aggfunc="first")
    with pd.option_context("display.width", 200, "display.max_columns", 40):
        print(wide.round(3).to_string())
        if "peaks_um" in table:
            print(table.pivot_table(index=["solution", "dp_mbar"], columns="frames",
                                    values="peaks_um", aggfunc="first").to_string())
    ref = table[table["frames"] == max(args.frames)].set_index(["solution", "dp_mbar"])
    for n in sorted(args.frames)[:-1]:
        cur = table[table["frames"] == n].set_index(["solution", "dp_mbar"])
        dv = ((cur["v_mm_s"] / ref["v_mm_s"] - 1).abs().max() * 100)
        dm = (cur.get("median_n2_um") - ref.get("median_n2_um")).abs().max() \
            if "median_n2_um" in cur else np.nan
        print(f"{n} frames: max |v - v_ref| {dv:.2f} %, max |median n2 - ref| {dm:.3f} um")
    return 0


if __name__ == "__main__":
    sys.exit(main())
