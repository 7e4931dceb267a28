"""Score an rbcvision result on the four-slits frames against our annotation.

The annotation (``tests/data/fourslits_annotation.csv``, made by
``benchmarks/annotate_fourslits.py``) has a box per cell per frame, a track id and the
flags ``stuck``, ``cut`` and ``in_slit``. The targets (issue 20, part 8):

- moving-cell recall >= 0.95: share of boxes of cells that are not stuck with a matched
  detection;
- false detections <= 0.5 per frame: detections matched to no box (a detection on a
  stuck cell is matched, so it is not false; a second detection on one cell is false);
- same-id links >= 0.99: over consecutive frames of one annotated track with both boxes
  matched, the share whose two detections carry one ``particle`` id;
- whole cells: every matched detection (on boxes not cut by the border) has an area
  >= 75 % of the box's inscribed ellipse and its centre within 3 px of the box's.

A detection matches a box when its centre lies inside the box; each box takes at most one
detection and each detection one box (a Hungarian assignment on the centre distance).

Usage::

    rbcvision process /path/to/rbcdataset_fourslits --out RESULT
    python benchmarks/fourslits_score.py RESULT [--annotation CSV]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.optimize import linear_sum_assignment

REPO = Path(__file__).resolve().parents[1]
ANNOTATION = REPO / "tests" / "data" / "fourslits_annotation.csv"
TARGETS = {"moving_recall": (">=", 0.95), "false_per_frame": ("<=", 0.5),
           "same_id_links": (">=", 0.99), "whole_cell_share": (">=", 1.0)}


def load_annotation(path: Path = ANNOTATION) -> pd.DataFrame:
    """The annotation table (columns frame, x0, y0, x1, y1, track, stuck, cut, in_slit)."""
    return pd.read_csv(path)


def load_detections(result_dir: Path) -> pd.DataFrame:
    """The cells table of an rbcvision result folder (frame, x_px, y_px, particle, area_px2)."""
    cells = pd.read_parquet(Path(result_dir) / "cells.parquet")
    return cells[["frame", "x_px", "y_px", "particle", "area_px2"]].reset_index(drop=True)


def match(annotation: pd.DataFrame, detections: pd.DataFrame) -> pd.DataFrame:
    """One row per annotated box with the index of its matched detection (``det``, -1: none).

    Parameters
    ----------
    annotation : DataFrame
        Boxes: frame, x0, y0, x1, y1 (px, inclusive pixel centres), track, flags.
    detections : DataFrame
        frame, x_px, y_px (px), any other columns.

    Returns
    -------
    DataFrame
        ``annotation`` with a column ``det``: the row label in ``detections`` or -1.
    """
    out = annotation.copy()
    out["det"] = -1
    by_frame = dict(tuple(detections.groupby("frame")))
    for f, boxes in annotation.groupby("frame"):
        det = by_frame.get(f)
        if det is None or det.empty:
            continue
        cx = ((boxes.x0 + boxes.x1) / 2).to_numpy()[:, None]
        cy = ((boxes.y0 + boxes.y1) / 2).to_numpy()[:, None]
        x, y = det.x_px.to_numpy()[None, :], det.y_px.to_numpy()[None, :]
        inside = ((x >= boxes.x0.to_numpy()[:, None] - 0.5)
                  & (x <= boxes.x1.to_numpy()[:, None] + 0.5)
                  & (y >= boxes.y0.to_numpy()[:, None] - 0.5)
                  & (y <= boxes.y1.to_numpy()[:, None] + 0.5))
        cost = np.where(inside, np.hypot(x - cx, y - cy), 1e6)
        bi, di = linear_sum_assignment(cost)
        ok = cost[bi, di] < 1e6
        out.loc[boxes.index[bi[ok]], "det"] = det.index[di[ok]]
    return out


def score(annotation: pd.DataFrame, detections: pd.DataFrame) -> dict:
    """The part-8 metrics of ``detections`` on ``annotation`` (see the module docstring).

    Returns
    -------
    dict
        ``moving_recall``, ``false_per_frame``, ``same_id_links``, ``whole_cell_share``
        (shares in [0, 1], NaN when undefined), the counts behind them (``moving_boxes``,
        ``false``, ``false_on_cells`` = unmatched detections inside some box, ``links``,
        ``whole_checked``), and ``stuck_detected`` (share of stuck boxes matched).
    """
    m = match(annotation, detections)
    hit = m.det >= 0
    moving = ~m.stuck.astype(bool)
    n_frames = annotation.frame.nunique()
    matched = set(m.det[hit])
    unmatched = detections.loc[~detections.index.isin(matched)]
    on_cells = 0
    for f, d in unmatched.groupby("frame"):
        b = annotation[annotation.frame == f]
        ins = ((d.x_px.to_numpy()[:, None] >= b.x0.to_numpy()[None, :])
               & (d.x_px.to_numpy()[:, None] <= b.x1.to_numpy()[None, :])
               & (d.y_px.to_numpy()[:, None] >= b.y0.to_numpy()[None, :])
               & (d.y_px.to_numpy()[:, None] <= b.y1.to_numpy()[None, :]))
        on_cells += int(ins.any(axis=1).sum())

    # links: consecutive frames of one annotated track, both matched
    mm = m[hit].sort_values(["track", "frame"])
    pid = detections.particle.reindex(mm.det.to_numpy()).to_numpy()
    mm = mm.assign(pid=pid)
    nxt = mm.groupby("track").shift(-1)
    pair = (nxt.frame == mm.frame + 1).to_numpy()
    same = (mm.pid.to_numpy() == nxt.pid.to_numpy()) & ~pd.isna(mm.pid.to_numpy())
    n_links = int(pair.sum())

    # whole cells: area and centre against the box, boxes not cut by the border
    w = m[hit & ~m.cut.astype(bool)]
    d = detections.loc[w.det.to_numpy()]
    ellipse = np.pi / 4 * (w.x1 - w.x0 + 1).to_numpy() * (w.y1 - w.y0 + 1).to_numpy()
    off = np.hypot(d.x_px.to_numpy() - ((w.x0 + w.x1) / 2).to_numpy(),
                   d.y_px.to_numpy() - ((w.y0 + w.y1) / 2).to_numpy())
    whole = (d.area_px2.to_numpy() >= 0.75 * ellipse) & (off <= 3.0)

    def share(a, n):
        return float(a) / n if n else float("nan")

    return {
        "moving_recall": share((hit & moving).sum(), moving.sum()),
        "false_per_frame": len(unmatched) / n_frames if n_frames else float("nan"),
        "same_id_links": share((pair & same).sum(), n_links),
        "whole_cell_share": share(whole.sum(), len(whole)),
        "moving_boxes": int(moving.sum()),
        "detections": len(detections),
        "false": len(unmatched),
        "false_on_cells": on_cells,
        "links": n_links,
        "whole_checked": len(whole),
        "area_ratio_median": float(np.median(d.area_px2.to_numpy() / ellipse)) if len(w) else
        float("nan"),
        "stuck_detected": share((hit & ~moving).sum(), (~moving).sum()),
    }


def passes(metrics: dict) -> dict:
    """Whether each target of :data:`TARGETS` is met (NaN: not met)."""
    out = {}
    for k, (op, t) in TARGETS.items():
        v = metrics[k]
        out[k] = bool(v >= t) if op == ">=" else bool(v <= t)
    return out


def table(metrics: dict) -> str:
    """The targets as a printable table."""
    ok = passes(metrics)
    lines = [f"{'metric':<18} {'value':>8} {'target':>8}  met"]
    for k, (op, t) in TARGETS.items():
        lines.append(f"{k:<18} {metrics[k]:8.3f} {op}{t:>6}  {'yes' if ok[k] else 'NO'}")
    lines.append(f"(moving boxes {metrics['moving_boxes']}, detections {metrics['detections']}, "
                 f"false {metrics['false']} of which {metrics['false_on_cells']} on an annotated "
                 f"cell, links {metrics['links']}, whole-cell checks {metrics['whole_checked']}, "
                 f"median area / inscribed ellipse {metrics['area_ratio_median']:.2f}, "
                 f"stuck boxes detected {metrics['stuck_detected']:.2f})")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("result", type=Path, help="an rbcvision result folder (cells.parquet)")
    ap.add_argument("--annotation", type=Path, default=ANNOTATION)
    a = ap.parse_args(argv)
    print(table(score(load_annotation(a.annotation), load_detections(a.result))))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
