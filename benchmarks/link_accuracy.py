"""Linking accuracy in crowded scenes: the linker before and after the crowded-rouleaux fixes.

    nice -n 10 python benchmarks/link_accuracy.py [--seeds 0 1 2] \
        [--crowded-frames 80] [--preset-frames 300] [--groups crowded,presets,rouleaux]
        [--speed] [--speed-frames 2000] [--repeat 7]

Each scene is processed twice in the same run, on the same detections (the
image stages are deterministic): with ``LinkParams(velocity_window=2,
pool_velocities=False, uncut_ends=False)``, which gives the ids of the linker
before the fixes exactly, and with the defaults. Prints every number of
``rbcvision validate`` for both, per scene, and the medians over the seeds.

Scenes:
- ``crowded``: the virtual experiment's crowded condition of
  ``benchmarks/tradeoffs.py`` (``BS+Dex150``, 10 mm from the entrance,
  ``--crowded-frames`` frames);
- ``presets``: the measurement issue's three accuracy scenes
  (:func:`rbcvision.render.scene.preset_scene`: ``bs_30fps``, ``dex_30fps``,
  ``fast_300fps``);
- ``rouleaux``: rendered rouleaux of 4 nested parachutes at 101 px per frame
  (the scene of ``tests/test_link_crowded.py``);
- ``stress`` (not by default): the points of ``benchmarks/stress.py``'s sweeps
  (90 frames; seed 100 + the point's index, as there; ``--seeds`` ignored).

``--speed``: only the cost of linking, in ms per frame (median of ``--repeat``,
settings interleaved): the pipeline's ``TrackLinker`` fed the detections of
``benchmarks/process_speed.py``'s video in 128-frame chunks, with the "before"
settings and with the defaults.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import warnings
from pathlib import Path

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

BEFORE = {"velocity_window": 2, "pool_velocities": False, "uncut_ends": False}
METRICS = ("precision", "recall", "centroid_err_um", "length_err_um", "gap_err_um",
           "offset_err_um", "velocity_rel_err", "cluster_n_acc", "link_acc", "adhering_acc",
           "pair_recall")
CROWDED = {"solution": "BS+Dex150", "position_mm": 10.0}


def crowded_scene(folder: Path, seed: int, frames: int):
    """The crowded virtual experiment: recording path, truth cells and pairs, um/px."""
    from scenes import make_scene

    from rbcvision.outputs import find_table, read_table

    make_scene(folder, CROWDED, frames=frames, seed=seed)
    truth = {k: read_table(find_table(folder / "truth", k), k) for k in ("cells", "pairs")}
    um = json.loads((folder / "recording.json").read_text())["um_per_px"]
    return folder / "recording.tif", truth, um


def stress_point(folder: Path, condition: dict, seed: int, frames: int):
    """One point of ``benchmarks/stress.py`` (a virtual experiment)."""
    from scenes import make_scene

    from rbcvision.outputs import find_table, read_table

    make_scene(folder, condition, frames=frames, seed=seed)
    truth = {k: read_table(find_table(folder / "truth", k), k) for k in ("cells", "pairs")}
    um = json.loads((folder / "recording.json").read_text())["um_per_px"]
    return folder / "recording.tif", truth, um


def preset(folder: Path, name: str, seed: int, frames: int):
    from rbcvision.render import render_recording, write_recording
    from rbcvision.render.scene import preset_scene

    spec = preset_scene(name, n_frames=frames, seed=seed)
    frames_, truth, _ = render_recording(spec, seed=seed + 1)
    path = write_recording(frames_, folder / f"{name}.tif", um_per_px=spec.um_per_px,
                           fps=spec.fps)
    return path, truth, spec.um_per_px


def rouleaux(folder: Path, seed: int, frames: int = 60):
    from test_link_crowded import rouleau_train

    from rbcvision.render import ChannelSpec, SceneSpec, render_recording, write_recording

    um, fps = 0.25, 30.0
    groups = rouleau_train(np.random.default_rng(seed), n_frames=frames, fps=fps,
                           velocity_um_s=760.0, view_um=1000 * um)
    spec = SceneSpec(width_px=1000, height_px=88, um_per_px=um, fps=fps, n_frames=frames,
                     channels=(ChannelSpec(),), groups=groups)
    frames_, truth, _ = render_recording(spec, seed=seed + 1)
    path = write_recording(frames_, folder / "rouleaux.tif", um_per_px=um, fps=fps)
    return path, truth, um


def score_both(path: Path, truth: dict, um: float) -> dict:
    """validate's numbers for the linker before and after (same image stages)."""
    from rbcvision.config import PipelineConfig
    from rbcvision.pipeline import process_video
    from rbcvision.validate import score_tables

    out = {}
    for name, link in (("before", BEFORE), ("after", {})):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = process_video(path, config=PipelineConfig.from_dict({"link": link}))
        out[name] = score_tables(truth["cells"], res.cells, truth_pairs=truth.get("pairs"),
                                 result_pairs=res.pairs, um_per_px=um)
    return out


def speed(frames: int, repeat: int) -> None:
    """ms per frame of TrackLinker (chunks of 128 frames) with each setting."""
    import statistics
    import time

    from process_speed import render

    from rbcvision.flow import ChannelFlow
    from rbcvision.link import LinkParams, TrackLinker
    from rbcvision.pipeline import process_video

    with tempfile.TemporaryDirectory() as tmp:
        path, cpf, _ = render(Path(tmp) / "speed.avi", n_frames=frames)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = process_video(path)
    c = res.cells
    det = pd.DataFrame({"frame": c["frame"], "channel": c["channel"], "x": c["x_px"],
                        "y": c["y_px"], "s": c["s_px"], "offset": c["offset_px"],
                        "length": c["length_px"], "width": c["width_px"],
                        "area": c["area_px2"], "front": c["front_px"], "rear": c["rear_px"],
                        "edge": c["edge"]}).sort_values("frame", kind="stable")
    flow = {int(k): ChannelFlow(int(k), f["displacement_px_frame"], f["uncertainty_px_frame"],
                                f["n_pairs"], f["peak_correlation"])
            for k, f in res.summary["flow"].items()}
    frame = det["frame"].to_numpy()
    settings = {"before": LinkParams(**BEFORE), "after (defaults)": LinkParams()}
    times = {k: [] for k in settings}
    for _ in range(repeat):
        for k, params in settings.items():
            t0 = time.perf_counter()
            linker = TrackLinker(res.channels, flow, params=params, reference=det[frame < 400])
            for a in range(0, int(frame.max()) + 1, 128):
                linker.add(det[(frame >= a) & (frame < a + 128)])
            linker.particles()
            times[k].append(time.perf_counter() - t0)
    med = {k: 1e3 * statistics.median(v) / frames for k, v in times.items()}
    print(f"linking, {frames} frames, {len(det) / frames:.1f} cells/frame (ms/frame, median of "
          f"{repeat}): " + ", ".join(f"{k} {v:.4f}" for k, v in med.items())
          + f"; after - before {med['after (defaults)'] - med['before']:+.4f}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, nargs="*", default=[0, 1, 2])
    ap.add_argument("--crowded-frames", type=int, default=80)
    ap.add_argument("--preset-frames", type=int, default=300)
    ap.add_argument("--groups", default="crowded,presets,rouleaux")
    ap.add_argument("--speed", action="store_true", help="only time the linking")
    ap.add_argument("--stress-frames", type=int, default=90)
    ap.add_argument("--speed-frames", type=int, default=2000)
    ap.add_argument("--repeat", type=int, default=7)
    args = ap.parse_args(argv)
    if args.speed:
        speed(args.speed_frames, args.repeat)
        return 0
    groups = args.groups.split(",")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for seed in args.seeds:
            scenes = []
            if "crowded" in groups:
                scenes.append(("crowded: Dex150, 10 mm", lambda f, s=seed:
                               crowded_scene(f, s, args.crowded_frames)))
            if "presets" in groups:
                for name in ("bs_30fps", "dex_30fps", "fast_300fps"):
                    scenes.append((name, lambda f, n=name, s=seed:
                                   preset(f, n, s, args.preset_frames)))
            if "rouleaux" in groups:
                scenes.append(("rendered rouleaux of 4", lambda f, s=seed: rouleaux(f, s)))
            if "stress" in groups and seed == args.seeds[0]:
                from stress import SWEEPS

                for sweep, points in SWEEPS.items():
                    for i, cond in enumerate(points):
                        scenes.append((f"stress {sweep} {i}", lambda f, c=cond, i=i:
                                       stress_point(f, c, 100 + i, args.stress_frames)))
            for k, (name, build) in enumerate(scenes):
                folder = tmp / f"{seed}-{k}"
                folder.mkdir()
                scores = score_both(*build(folder))
                for when, sc in scores.items():
                    rows.append({"scene": name, "seed": seed, "linker": when,
                                 **{m: sc[m] for m in METRICS}})
                b, a = scores["before"]["link_acc"], scores["after"]["link_acc"]
                print(f"{name:24s} seed {seed}: link_acc {b:.4f} -> {a:.4f}", flush=True)
    df = pd.DataFrame(rows)
    pd.set_option("display.width", 200)
    print("\nper scene (before / after):")
    print(df.to_string(index=False, float_format=lambda v: f"{v:.4g}"))
    med = df.groupby(["scene", "linker"], sort=False)[list(METRICS)].median()
    print(f"\nmedians over seeds {args.seeds}:")
    print(med.to_string(float_format=lambda v: f"{v:.4g}"))
    wide = df.pivot_table(index=["scene", "seed"], columns="linker", values=list(METRICS))
    worse = []
    for m in METRICS:
        d = wide[m]["after"] - wide[m]["before"]
        sign = -1 if m.endswith("_um") or m == "velocity_rel_err" else 1
        bad = d[sign * d < -1e-12]
        worse += [f"{m} {i}: {wide[m]['before'][i]:.5g} -> {wide[m]['after'][i]:.5g}"
                  for i in bad.index]
    print("\nworse after than before: " + ("; ".join(worse) if worse else "none"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
