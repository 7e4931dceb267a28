"""Accuracy of the pipeline under each bright-field optics preset of the renderer.

For each preset (``rbcvision.render.optics_preset``) and pixel size, a channel scene
(single cells and hydrodynamic pairs, as scene A of tests/test_pipeline_scenes.py) is
rendered with the wave image model, processed with ``[segment] optics = "auto"`` and
scored against the truth (the physical boundary) with
:func:`rbcvision.validate.score_tables`. Prints one row per preset: the recognised
optics, every metric of ``rbcvision.validate.TARGETS`` and how many targets it
misses. A second table
runs the segmentation alone with the true channel (under relief and defocus the
channel finder does not find the channel yet, and without it touching cells are not
split): the share of true cells found by exactly one detection, the detections left
over, and the median centroid and length errors of those.

    python benchmarks/optics_accuracy.py [--presets relief,defocus_above] [--um 0.25,0.2]
        [--frames 20] [--optics auto] [--mix pairs,singles]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from rbcvision.config import PipelineConfig
from rbcvision.pipeline import process_video
from rbcvision.render import (
    ChannelSpec,
    SceneSpec,
    optics_preset,
    render_recording,
    write_recording,
)
from rbcvision.render.scene import random_train
from rbcvision.validate import TARGETS, missed_targets, score_tables

PRESETS = ("dark", "in_focus", "relief", "defocus_above", "defocus_below")
#: every target of ``validate`` (rbcvision.validate.TARGETS), in its order
METRICS = tuple(TARGETS)
#: their column heads
SHORT = {"precision": "prec", "recall": "recall", "centroid_err_um": "centr_um",
         "length_err_um": "len_um", "gap_err_um": "gap_um", "offset_err_um": "offs_um",
         "velocity_rel_err": "v_rel", "velocity_rel_err_p90": "v_rel_p90",
         "cluster_n_acc": "clust_n", "link_acc": "links", "adhering_acc": "adhering"}


MIXES = {"pairs": {"single": 0.5, "hydrodynamic": 0.5}, "singles": {"single": 1.0}}


def scene(preset: str, um: float, n_frames: int, seed: int = 0,
          mix: str = "pairs") -> SceneSpec:
    """A channel scene 240 um long under ``preset``: singles and hydrodynamic pairs
    (``mix`` "pairs") or singles only."""
    rng = np.random.default_rng(seed)
    fps, v = 30.0, 1390.0
    w = int(round(240 / um))
    groups = random_train(rng, view_length_um=w * um, duration_s=n_frames / fps,
                          velocity_um_s=v, mix=MIXES[mix],
                          kinds=("parachute",))
    return SceneSpec(width_px=w, height_px=int(round(22 / um)), um_per_px=um, fps=fps,
                     n_frames=n_frames, channels=(ChannelSpec(flow=1),), groups=groups,
                     optics=optics_preset(preset, um_per_px=um))


def _rendered(preset: str, um: float, n_frames: int, mix: str):
    """The scene (seed 1) and its frames, truth and channels."""
    spec = scene(preset, um, n_frames, 1, mix)
    return (spec, *render_recording(spec, seed=2))


def run_one(preset: str, um: float, n_frames: int, optics: str, folder: Path,
            mix: str = "pairs") -> dict:
    """Render, process and score one preset at one pixel size."""
    spec, frames, truth, _ = _rendered(preset, um, n_frames, mix)
    path = write_recording(frames, folder / f"{preset}_{um}.tif", um_per_px=um, fps=spec.fps)
    config = PipelineConfig.from_dict({"segment": {"optics": optics}} if optics != "auto" else {})
    t0 = time.process_time()
    res = process_video(path, config=config)
    cpu = time.process_time() - t0
    s = score_tables(truth["cells"], res.cells, truth_pairs=truth.get("pairs"),
                     result_pairs=res.pairs, um_per_px=um)
    s["optics"] = res.summary.get("optics", {}).get("kind", "?")
    s["cpu_s"] = cpu
    return s


def segment_only(preset: str, um: float, n_frames: int, mix: str = "pairs") -> dict:
    """The segmentation alone (``detect_cells``) given the true channel and the
    recognised optics: found-once share, median centroid and length errors (um)."""
    from rbcvision.background import background_from_samples
    from rbcvision.segment import detect_cells
    from rbcvision.segment.optics import recognise_optics

    _, frames, truth, channels = _rendered(preset, um, n_frames, mix)
    bg = background_from_samples(frames, np.arange(len(frames)))
    fg = bg.foreground(frames.astype(np.float32), 0)
    optics = recognise_optics(fg[::2])
    det = detect_cells(fg, 0, channels, optics=optics, noise=bg.noise, um_per_px=um)
    cells, once, dc, dl = found_once(det, truth, um)
    return {"optics": optics.kind, "found_once": once / max(len(cells), 1),
            "extra": len(det) - once, "centroid_err_um": float(np.median(dc)) if dc else np.nan,
            "length_err_um": float(np.median(np.abs(dl))) if dl else np.nan,
            "n_truth": len(cells)}


def found_once(det, truth, um: float):
    """The truth's whole cells, how many have exactly one detection within a quarter
    of their length, and those detections' centroid errors and signed length errors
    (um; lists)."""
    cells = truth["cells"][~truth["cells"]["edge"]]
    once, dc, dl = 0, [], []
    for f, t in cells.groupby("frame"):
        d = det[det["frame"] == f]
        for _, row in t.iterrows():
            dist = np.hypot(d["x"] - row["x_px"], d["y"] - row["y_px"]).to_numpy()
            near = dist < 0.25 * row["length_px"]
            if near.sum() == 1:
                once += 1
                j = np.flatnonzero(near)[0]
                dc.append(dist[j] * um)
                dl.append(d["length"].to_numpy()[j] * um - row["length_um"])
    return cells, once, dc, dl


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--presets", default=",".join(PRESETS))
    ap.add_argument("--um", default="0.25")
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--optics", default="auto")
    ap.add_argument("--mix", default="pairs,singles")
    args = ap.parse_args(argv)
    head = f"{'preset':14s} {'mix':8s} {'um/px':>5s} {'found':8s} " + " ".join(
        f"{SHORT[m]:>9s}" for m in METRICS) + f" {'n_truth':>7s} {'cpu_s':>6s} missed"
    print(head)
    with tempfile.TemporaryDirectory() as tmp:
        for um in (float(u) for u in args.um.split(",")):
            for mix in args.mix.split(","):
                for preset in args.presets.split(","):
                    s = run_one(preset, um, args.frames, args.optics, Path(tmp), mix)
                    missed = missed_targets(s)
                    print(f"{preset:14s} {mix:8s} {um:5.2f} {s['optics']:8s} " + " ".join(
                        f"{s.get(m, np.nan):9.3f}" for m in METRICS) + f" {s['n_truth']:7d} "
                        f"{s['cpu_s']:6.1f} {len(missed)}", flush=True)
    print("\nsegmentation alone, true channel (the channel finder may miss it):")
    print(f"{'preset':14s} {'mix':8s} {'um/px':>5s} {'found':8s} {'found_once':>10s} "
          f"{'extra':>5s} {'centroid_um':>11s} {'length_um':>9s} {'n_truth':>7s}")
    for um in (float(u) for u in args.um.split(",")):
        for mix in args.mix.split(","):
            for preset in args.presets.split(","):
                s = segment_only(preset, um, args.frames, mix)
                print(f"{preset:14s} {mix:8s} {um:5.2f} {s['optics']:8s} "
                      f"{s['found_once']:10.3f} {s['extra']:5d} {s['centroid_err_um']:11.3f} "
                      f"{s['length_err_um']:9.3f} {s['n_truth']:7d}", flush=True)


if __name__ == "__main__":
    main()
