"""Run time against error: the pipeline's settings and the recording conditions.

    python benchmarks/tradeoffs.py [--frames 150] [--repeat 3] [--out benchmarks/out]

Conditions run one after another, or as dask tasks with ``--scheduler`` (each
task times its settings against each other in its own process). For each
recording condition (pixel size 0.15-0.5 um, noise, 30 vs 300 fps) a
virtual experiment with known truth is rendered (``rbcvision.synth``,
parametric cells so that the benchmark does not wait for the simulator); each
pipeline setting that trades speed for accuracy (background frames sampled,
sub-pixel refinement, splitting of touching cells, frame skipping) processes
it. Prints a table of frames/s (median of ``--repeat`` runs) against every
error of ``rbcvision validate`` and, per condition, which settings lie on the
Pareto front of (frames/s, centroid error, length error, gap error); draws the
fronts to ``OUT/tradeoffs.png``. The defaults must sit on the front.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd
from scenes import make_scene, measure

SETTINGS = {
    "default": {},
    "background 8 frames": {"background": {"n_samples": 8}},
    "background 16 frames": {"background": {"n_samples": 16}},
    "background 256 frames": {"background": {"n_samples": 256}},
    "no sub-pixel edges": {"segment": {"subpixel": False}},
    "no splitting": {"segment": {"split": False}},
    "every 2nd frame": {"read": {"step": 2}},
    "no shape labels": {"measure": {"classify_shapes": False}},
}

CONDITIONS = {
    "0.25 um/px, 30 fps": {},
    "0.15 um/px": {"um_per_px": 0.15, "width_px": 1600, "height_px": 140},
    "0.35 um/px": {"um_per_px": 0.35, "width_px": 720, "height_px": 64},
    "0.5 um/px": {"um_per_px": 0.5, "width_px": 500, "height_px": 48},
    "noise x3": {"optics": {"noise": 0.024}},
    "300 fps, 15.75 mm/s": {"dp_mbar": 1000, "fps": 300.0},
}

ERRORS = ("centroid_err_um", "length_err_um", "gap_err_um", "offset_err_um",
          "velocity_rel_err")


def pareto(df: pd.DataFrame, cols=("centroid_err_um", "length_err_um", "gap_err_um")):
    """Boolean mask of rows that no other row beats on speed and on every error.

    Missed and false detections count as errors too (``1 - recall``,
    ``1 - precision``), so a fast setting that loses cells is not "better".
    """
    speed = df["frames_per_s"].to_numpy()
    err = np.c_[df[list(cols)].fillna(np.inf).to_numpy(), 1 - df["recall"].to_numpy(),
                1 - df["precision"].to_numpy()]
    front = np.ones(len(df), bool)
    for i in range(len(df)):
        better = (speed >= speed[i]) & np.all(err <= err[i], axis=1)
        strictly = (speed > speed[i]) | np.any(err < err[i], axis=1)
        front[i] = not np.any(better & strictly)
    return front


def plot(df: pd.DataFrame, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    conds = list(dict.fromkeys(df["condition"]))
    fig, axes = plt.subplots(1, 3, figsize=(13, 4.2), constrained_layout=True)
    for ax, err in zip(axes, ("centroid_err_um", "length_err_um", "gap_err_um"), strict=True):
        for c in conds:
            d = df[df["condition"] == c].sort_values("frames_per_s")
            line, = ax.plot(d["frames_per_s"], d[err], "o", alpha=0.5, label=c)
            f = d[d["pareto"]].sort_values("frames_per_s")
            ax.plot(f["frames_per_s"], f[err], "-", color=line.get_color())
            dflt = d[d["setting"] == "default"]
            ax.plot(dflt["frames_per_s"], dflt[err], "*", ms=12, color=line.get_color(),
                    mec="k")
        ax.set_xscale("log")
        ax.set_xlabel("frames per second")
        ax.set_ylabel(err.replace("_err_um", " error (µm, median)"))
    axes[0].legend(fontsize=7)
    fig.suptitle("rbcvision: run time against error (lines: Pareto fronts, stars: defaults)")
    fig.savefig(path, dpi=130)


def run_condition(job) -> list[dict]:
    """Render one condition's scene and measure every setting on it (one task)."""
    ci, name, frames, repeat = job
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        folder = make_scene(Path(tmp) / "scene", CONDITIONS[name], frames=frames, seed=ci)
        for setting, overrides in SETTINGS.items():
            s = measure(folder, overrides, repeat=repeat)
            rows.append({"condition": name, "setting": setting, **s})
            print(f"{name:22s} {setting:24s} {s['frames_per_s']:8.0f} frames/s  "
                  f"recall {s['recall']:.3f}  centroid {s['centroid_err_um']:.3f}  "
                  f"length {s['length_err_um']:.3f}  gap {s['gap_err_um']:.3f} um",
                  flush=True)
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=150)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", default="benchmarks/out")
    ap.add_argument("--conditions", nargs="*", default=list(CONDITIONS))
    ap.add_argument("--scheduler", default=None,
                    help="run the conditions on dask: an address, or 'local' (a LocalCluster)")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    jobs = [(ci, name, args.frames, args.repeat) for ci, name in enumerate(args.conditions)]
    if args.scheduler is None:
        parts = [run_condition(job) for job in jobs]
    else:  # one task per condition; each times its settings against each other in-process
        from rbcvision.batch import as_mapper

        address = None if args.scheduler == "local" else args.scheduler
        parts = as_mapper(scheduler=address, progress=True, description="conditions")(
            run_condition, jobs)
        failed = [p for p in parts if isinstance(p, str)]
        if failed:
            print(f"{len(failed)} conditions failed: {failed[0]}", file=sys.stderr)
        parts = [p for p in parts if not isinstance(p, str)]
    rows = [row for part in parts for row in part]
    df = pd.DataFrame(rows)
    df["pareto"] = False
    for c in df["condition"].unique():
        sel = df["condition"] == c
        df.loc[sel, "pareto"] = pareto(df[sel])
    cols = ["condition", "setting", "frames_per_s", "precision", "recall", *ERRORS,
            "cluster_n_acc", "link_acc", "adhering_acc", "pareto"]
    table = df[[c for c in cols if c in df]]
    print()
    print(table.to_string(index=False, float_format=lambda v: f"{v:.4g}"))
    table.to_csv(out / "tradeoffs.csv", index=False)
    plot(df, out / "tradeoffs.png")
    off = df[(df["setting"] == "default") & ~df["pareto"]]["condition"].tolist()
    print(f"\ndefaults on the Pareto front in {len(df['condition'].unique()) - len(off)} of "
          f"{len(df['condition'].unique())} conditions" + (f"; off: {off}" if off else ""))
    print(f"table: {out / 'tradeoffs.csv'}, plot: {out / 'tradeoffs.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
