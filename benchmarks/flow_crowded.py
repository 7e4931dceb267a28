"""The flow in crowded views: the estimator before and after the crowded signal test.

    nice -n 10 python benchmarks/flow_crowded.py [--seeds 0 1 2] \
        [--frames 120] [--groups crowded,sparse,link,speed] [--video PATH] [--repeat 7]

"before" is ``FlowEstimator(crowded_sigma=inf)``: the sparse-cell signal test
alone, which gives the displacements of the estimator before the fix exactly (the
second-peak check added with it changes no displacement). Both run in the same
process on the same foreground (computed once per scene, as the pipeline does).

Groups:
- ``crowded``: rendered Dex150 rouleaux of 4, 8-30 um apart (~2/3 of the axis
  covered), at 30 fps / 0.76 mm/s and 300 fps / 8.75 mm/s; and the virtual
  experiment ``BS+Dex150`` 10 mm from the entrance at hematocrit 0.8 %, at
  100 mbar / 30 fps and 1000 mbar / 300 fps (``rbcvision synth``, parametric cells);
- ``sparse``: the measurement issue's scenes A, B, C of ``tests/test_pipeline_scenes.py``;
- ``link``: ``process_video`` on the rendered rouleaux with each estimator:
  ``rbcvision validate``'s link_acc and velocity error;
- ``speed``: ms per frame of the flow (``FlowEstimator.add`` over the pipeline's
  chunks until it has its 400 pairs, divided by the video's frame count), median
  of ``--repeat``, settings interleaved, on ``--video`` (default
  ``/tmp/speed3/raw.avi`` if it exists, else ``benchmarks/process_speed.py``'s
  2000-frame 960x88 video rendered to a temporary folder).
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

SETTINGS = {"before": {"crowded_sigma": math.inf}, "after": {}}


def foreground(path: Path, max_frames: int | None = None):
    """Foreground frames, their indices and the channels, as the pipeline computes them."""
    from rbcvision.background import estimate_background
    from rbcvision.channel import find_channels
    from rbcvision.reading import open_recording

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rec = open_recording(path)
        bg = estimate_background(rec)
        channels = find_channels(bg)
        h, w = rec.shape
        chunk = int(max(4, min(rec.params.chunk_frames, 48 * 2**20 // (4 * h * w))))
        fgs, idx = [], []
        for start, frames in rec.iter_chunks(chunk):
            fgs.append(bg.foreground(frames, int(start)))
            idx.append(start + rec.params.step * np.arange(len(frames)))
            if max_frames and sum(map(len, idx)) >= max_frames:
                break
    return fgs, idx, channels, (h, w)


def flows(fgs, idx, channels, shape) -> dict:
    """Channel-0 ChannelFlow of each setting on the same foreground chunks."""
    from rbcvision.flow import FlowEstimator

    out = {}
    for name, kw in SETTINGS.items():
        est = FlowEstimator(channels, shape, **kw)
        for fg, index in zip(fgs, idx, strict=True):
            est.add(fg, index)
            if est.full:
                break
        out[name] = est.result()[channels[0].id]
    return out


def rouleaux_scene(folder: Path, seed: int, fps: float, v_um_s: float, frames: int):
    from test_flow_crowded import rendered_rouleaux

    from rbcvision.render import ChannelSpec, SceneSpec, render_recording, write_recording

    um = 0.25
    groups = rendered_rouleaux(np.random.default_rng(seed), n_frames=frames, fps=fps,
                               velocity_um_s=v_um_s, view_um=1000 * um)
    spec = SceneSpec(width_px=1000, height_px=88, um_per_px=um, fps=fps, n_frames=frames,
                     channels=(ChannelSpec(),), groups=groups)
    rendered, truth, _ = render_recording(spec, seed=seed + 1)
    path = write_recording(rendered, folder / "rouleaux.tif", um_per_px=um, fps=fps)
    return path, truth["cells"], v_um_s / fps / um, um


def virtual_scene(folder: Path, seed: int, dp_mbar: float, frames: int):
    from rbcvision.outputs import find_table, read_table
    from rbcvision.synth.config import SynthConfig
    from rbcvision.synth.experiment import run_experiment, write_experiment

    rec = {"solution": "BS+Dex150", "dp_mbar": dp_mbar, "position_mm": 10.0,
           "hematocrit_pct": 0.8, "frames": frames, "seed": seed}
    cfg = SynthConfig.from_dict({"recording": rec, "train": {"shapes": "parametric"}})
    write_experiment(run_experiment(cfg), folder)
    cells = read_table(find_table(folder / "truth", "cells"), "cells")
    um = json.loads((folder / "recording.json").read_text())["um_per_px"]
    return folder / "recording.tif", cells, float(np.median(cells["velocity_px_frame"])), um


def sparse_scene(folder: Path, name: str, seed: int):
    from test_pipeline_scenes import SCENES, build

    path, truth, _, spec = build(name, folder, seed=seed)
    sc = SCENES[name]
    return path, truth["cells"], sc["flow"] * sc["v"] / sc["fps"] / sc["um"], spec.um_per_px


def coverage(cells, width: int) -> float:
    return float((cells.groupby("frame")["length_px"].sum() / width).median())


def fmt(f, true: float) -> str:
    if not f.measured:
        return f"{'not measured':>26}"
    return (f"{f.displacement_px:8.3f} ({100 * (abs(f.displacement_px) / abs(true) - 1):+.3f} %)"
            f" n {f.n_pairs:3d}")


def accuracy(groups, seeds, frames, tmp: Path) -> list[dict]:
    scenes = []
    for seed in seeds:
        if "crowded" in groups:
            for fps, v in ((30.0, 760.0), (300.0, 8750.0)):
                scenes.append((f"rouleaux 8-30 um, {fps:g} fps", seed, lambda f, s=seed, a=fps, b=v:
                               rouleaux_scene(f, s, a, b, frames)))
            for dp in (100, 1000):
                scenes.append((f"Dex150 10 mm Ht 0.8 %, {dp} mbar", seed, lambda f, s=seed, d=dp:
                               virtual_scene(f, s, d, frames)))
        if "sparse" in groups:
            for name in ("A", "B", "C"):
                scenes.append((f"issue scene {name}", seed, lambda f, s=seed, n=name:
                               sparse_scene(f, n, s)))
    rows = []
    print(f"{'scene':34s} seed cover  {'true px/frame':>13s} | {'before':>26s} | {'after':>26s}"
          " | after/before - 1")
    for k, (name, seed, build) in enumerate(scenes):
        folder = tmp / f"acc{k}"
        folder.mkdir()
        path, cells, true, _ = build(folder)
        fgs, idx, channels, shape = foreground(path)
        res = flows(fgs, idx, channels, shape)
        b, a = res["before"], res["after"]
        rel = (a.displacement_px / b.displacement_px - 1) if b.measured and a.measured \
            else math.nan
        width = shape[1] if abs(channels[0].direction[0]) > 0.5 else shape[0]
        print(f"{name:34s} {seed:4d} {coverage(cells, width):5.2f} {true:13.3f} | "
              f"{fmt(b, true)} | {fmt(a, true)} | {100 * rel:+.4f} %  second peak "
              f"{a.second_peak:.2f}")
        rows.append({"scene": name, "seed": seed, "true": true, "before": b, "after": a})
    return rows


def linking(seeds, frames, tmp: Path) -> None:
    """link_acc and velocity error of process_video with each estimator (rendered rouleaux)."""
    import functools

    import rbcvision.flow as flow_mod
    from rbcvision.pipeline import process_video
    from rbcvision.validate import score_tables

    original = flow_mod.FlowEstimator
    print("\nprocess_video on rendered rouleaux 8-30 um apart: link_acc, velocity_rel_err, notes")
    for seed in seeds:
        for fps, v in ((30.0, 760.0), (300.0, 8750.0)):
            folder = tmp / f"link{seed}-{fps:g}"
            folder.mkdir()
            path, cells, _, um = rouleaux_scene(folder, seed, fps, v, frames)
            line = []
            for name, kw in SETTINGS.items():
                flow_mod.FlowEstimator = functools.partial(original, **kw)
                try:
                    with warnings.catch_warnings():
                        warnings.simplefilter("ignore")
                        res = process_video(path)
                finally:
                    flow_mod.FlowEstimator = original
                sc = score_tables(cells, res.cells, um_per_px=um)
                notes = [n.split(":")[1].split("(")[0].strip() for n in res.summary["notes"]
                         if "flow" in n]
                line.append(f"{name}: link_acc {sc['link_acc']:.3f} velocity_rel_err "
                            f"{sc['velocity_rel_err']:.4f} notes {notes}")
            print(f"  {fps:g} fps seed {seed}: " + " | ".join(line))


def speed(video: Path | None, repeat: int, tmp: Path) -> None:
    from rbcvision.flow import FlowEstimator

    if video is None:
        from process_speed import render

        video, _, _ = render(tmp / "speed.avi", n_frames=2000)
    from rbcvision.reading import open_recording

    n_video = len(open_recording(video).frame_indices)
    fgs, idx, channels, shape = foreground(video, max_frames=1024)
    times = {k: [] for k in SETTINGS}
    pairs = {}
    for _ in range(repeat):
        for name, kw in SETTINGS.items():
            t0 = time.perf_counter()
            est = FlowEstimator(channels, shape, **kw)
            for fg, index in zip(fgs, idx, strict=True):
                est.add(fg, index)
                if est.full:
                    break
            f = est.result()
            times[name].append(time.perf_counter() - t0)
            pairs[name] = {k: (round(v.displacement_px, 3), v.n_pairs) for k, v in f.items()}
    med = {k: 1e3 * statistics.median(v) / n_video for k, v in times.items()}
    print(f"\nflow cost on {video} ({n_video} frames, {len(channels)} channel(s)), ms per video "
          f"frame, median of {repeat}: " + ", ".join(f"{k} {v:.4f}" for k, v in med.items())
          + f"; after - before {med['after'] - med['before']:+.4f}")
    print("  displacement, pairs per channel: " + "; ".join(f"{k} {v}" for k, v in pairs.items()))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, nargs="*", default=[0, 1, 2])
    ap.add_argument("--frames", type=int, default=120)
    ap.add_argument("--groups", default="crowded,sparse,link,speed")
    ap.add_argument("--video", type=Path, default=None)
    ap.add_argument("--repeat", type=int, default=7)
    args = ap.parse_args(argv)
    groups = args.groups.split(",")
    video = args.video
    if video is None and Path("/tmp/speed3/raw.avi").exists():
        video = Path("/tmp/speed3/raw.avi")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        if {"crowded", "sparse"} & set(groups):
            accuracy(groups, args.seeds, args.frames, tmp)
        if "link" in groups:
            linking(args.seeds, args.frames, tmp)
        if "speed" in groups:
            speed(video, args.repeat, tmp)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
