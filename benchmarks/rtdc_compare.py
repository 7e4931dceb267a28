"""Compare rbcvision's outlines with an RT-DC instrument's masks (dcnum test data).

``../shared/real/rtdc_dcnum/cytoshot_events.tif`` holds 40 event images (80 x 400 px,
0.2645 um/px, flow along x) and ``cytoshot_masks/eNNN.png`` the instrument software's mask
of each event's one object (a watershed, not a human: agreement, not truth). rbcvision's
stages (background, channel, segmentation) run on the 40 images as one recording; per
event, the detection whose filled outline overlaps the mask most is its match. Printed:
per event the mask's and the detection's length along the flow (x-extent, um) and their
IoU; then the medians and the share of events with IoU >= 0.8.

Usage::

    python benchmarks/rtdc_compare.py [--data DIR] [--kinds single_rbc,...]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pandas as pd

REPO = Path(__file__).resolve().parents[1]
DATA = REPO.parent / "shared" / "real" / "rtdc_dcnum"
UM_PER_PX = 0.2645


def detect(tif: Path) -> pd.DataFrame:
    """rbcvision's detections (with outlines) on every image of ``tif``."""
    from rbcvision.background import estimate_background
    from rbcvision.channel import find_channels
    from rbcvision.reading import open_recording
    from rbcvision.segment import detect_cells

    with open_recording(tif) as rec:
        bg = estimate_background(rec)
        chs = find_channels(bg)
        parts = [detect_cells(bg.foreground(c, s), s, chs, noise=bg.noise, um_per_px=UM_PER_PX)
                 for s, c in rec.iter_chunks(20)]
    return pd.concat(parts, ignore_index=True)


def outline_mask(outline: np.ndarray, shape) -> np.ndarray:
    """Filled (H, W) bool mask of an (n, 2) outline of x, y pixel coordinates."""
    from skimage.draw import polygon2mask

    return polygon2mask(shape, np.asarray(outline)[:, ::-1])


def x_length_px(mask: np.ndarray) -> float:
    """Extent of a mask along x (the flow), px (0 for an empty mask)."""
    cols = np.flatnonzero(mask.any(axis=0))
    return float(cols[-1] - cols[0] + 1) if len(cols) else 0.0


def compare(data: Path = DATA, detections: pd.DataFrame | None = None) -> pd.DataFrame:
    """One row per event: kind, mask_length_um, det_length_um, iou (NaN: no detection)."""
    from PIL import Image

    events = pd.read_csv(data / "cytoshot_events.csv")
    det = detect(data / "cytoshot_events.tif") if detections is None else detections
    rows = []
    for e in events.itertuples():
        mask = np.asarray(Image.open(data / "cytoshot_masks" / f"e{e.event:03d}.png")) > 127
        best, best_iou = None, 0.0
        for d in det[det.frame == e.Index].itertuples():
            m = outline_mask(d.outline, mask.shape)
            union = (m | mask).sum()
            iou = (m & mask).sum() / union if union else 0.0
            if iou > best_iou:
                best, best_iou = m, iou
        rows.append({"event": e.event, "kind": e.kind_heuristic,
                     "mask_length_um": x_length_px(mask) * UM_PER_PX,
                     "det_length_um": x_length_px(best) * UM_PER_PX if best is not None
                     else np.nan,
                     "iou": best_iou if best is not None else np.nan})
    return pd.DataFrame(rows)


def summarise(table: pd.DataFrame) -> dict:
    """Medians of the lengths, of their difference and of IoU; share with IoU >= 0.8."""
    matched = table.dropna(subset=["iou"])
    return {"events": len(table), "matched": len(matched),
            "mask_length_um": float(table.mask_length_um.median()),
            "det_length_um": float(matched.det_length_um.median()),
            "length_diff_um": float((matched.det_length_um - matched.mask_length_um).median()),
            "iou": float(table.iou.fillna(0).median()),
            "iou_ge_0.8": float((table.iou.fillna(0) >= 0.8).mean())}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=DATA)
    ap.add_argument("--per-event", action="store_true", help="print every event's row")
    a = ap.parse_args(argv)
    table = compare(a.data)
    if a.per_event:
        print(table.to_string(index=False, float_format=lambda v: f"{v:.2f}"))
    for name, sub in [("all events", table)] + list(table.groupby("kind")):
        s = summarise(sub)
        print(f"{name:<24} n={s['events']:>2} matched={s['matched']:>2}  length mask "
              f"{s['mask_length_um']:.2f} um, detection {s['det_length_um']:.2f} um "
              f"(median diff {s['length_diff_um']:+.2f})  IoU median {s['iou']:.2f}, "
              f">= 0.8: {s['iou_ge_0.8']:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
