"""Where does the pipeline break? The envelope of the accuracy targets.

    python benchmarks/stress.py [--frames 90] [--out benchmarks/out]

Sweeps one recording condition at a time away from a good scene (0.25 um/px,
30 fps, Dex70 at 100 mbar, 2 mm from the entrance): noise, contrast, defocus
(PSF width), crowding (hematocrit, and a dense train of clusters), and the
velocity up to 20 mm/s at 30 fps (displacements of 2.6 views per frame).
For each point it prints every score of ``rbcvision validate`` against the
targets of the measurement issue, whether all targets hold, and the notes the
pipeline wrote into summary.json — a failure outside the envelope must be
flagged there, not be silently wrong — with the image-quality figures the
flags are drawn from (contrast to noise, edge width). The last line says
whether every failing point was flagged and which passing ones were too.
Writes ``OUT/stress.csv``.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import pandas as pd
from scenes import make_scene, measure

TARGETS = {"precision": (">=", 0.99), "recall": (">=", 0.99),
           "centroid_err_um": ("<=", 0.1), "length_err_um": ("<=", 0.2),
           "offset_err_um": ("<=", 0.15), "velocity_rel_err": ("<=", 0.01),
           "cluster_n_acc": (">=", 0.98), "link_acc": (">=", 0.995),
           "gap_err_um": ("<=", 0.25), "adhering_acc": (">=", 0.95)}

SWEEPS = {
    "noise": [{"optics": {"noise": v}} for v in (0.008, 0.02, 0.04, 0.08, 0.16)],
    "contrast": [{"optics": {"contrast": v}} for v in (0.12, 0.06, 0.03, 0.015)],
    "defocus": [{"optics": {"blur_px": v}} for v in (0.9, 1.5, 2.5, 4.0)],
    "hematocrit": [{"hematocrit_pct": v} for v in (0.4, 0.6, 0.8)],
    "velocity at 30 fps": [{"velocity_mm_s": v, "fps": 30.0}
                           for v in (1.0, 2.5, 5.0, 10.0, 20.0)],
}


def holds(scores: dict) -> list[str]:
    """Names of the targets that fail (NaN scores, e.g. no pairs, are not failures)."""
    bad = []
    for name, (op, bound) in TARGETS.items():
        v = scores.get(name)
        if v is None or v != v:
            continue
        if (op == ">=" and v < bound) or (op == "<=" and v > bound):
            bad.append(name)
    return bad


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=90)
    ap.add_argument("--out", default="benchmarks/out")
    ap.add_argument("--sweeps", nargs="*", default=list(SWEEPS))
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for sweep in args.sweeps:
            for i, cond in enumerate(SWEEPS[sweep]):
                folder = make_scene(Path(tmp) / f"{sweep}-{i}", cond, frames=args.frames,
                                    seed=100 + i)
                s = measure(folder, {}, repeat=1)
                failed = holds(s)
                label = ", ".join(f"{k}={v}" for k, v in _flat(cond).items())
                rows.append({"sweep": sweep, "condition": label, **s,
                             "targets_hold": not failed, "failed": " ".join(failed),
                             "flagged": bool(s["notes"])})
                print(f"{sweep:18s} {label:34s} {'ok  ' if not failed else 'FAIL'} "
                      f"{' '.join(failed):40s} cnr {s['contrast_to_noise']:5.2f} edge "
                      f"{s['edge_width_um']:.2f} um  notes: {s['notes'] or '-'}", flush=True)
    df = pd.DataFrame(rows)
    df.to_csv(out / "stress.csv", index=False)
    cols = ["sweep", "condition", "precision", "recall", "centroid_err_um", "length_err_um",
            "gap_err_um", "velocity_rel_err", "cluster_n_acc", "link_acc", "adhering_acc",
            "contrast_to_noise", "edge_width_um", "targets_hold", "flagged"]
    print()
    print(df[cols].to_string(index=False, float_format=lambda v: f"{v:.3g}"))
    silent = df[~df["targets_hold"] & ~df["flagged"]]
    alarms = df[df["targets_hold"] & df["flagged"]]
    print(f"\nfailing points not flagged: {len(silent)} of {int((~df['targets_hold']).sum())}"
          + "".join(f"\n  {r.sweep}: {r.condition}" for r in silent.itertuples()))
    print(f"passing points flagged: {len(alarms)} of {int(df['targets_hold'].sum())}"
          + "".join(f"\n  {r.sweep}: {r.condition}" for r in alarms.itertuples()))
    print(f"\ntable: {out / 'stress.csv'}")
    return 0


def _flat(cond: dict) -> dict:
    out = {}
    for k, v in cond.items():
        out.update(_flat(v) if isinstance(v, dict) else {k: v})
    return out


if __name__ == "__main__":
    sys.exit(main())
