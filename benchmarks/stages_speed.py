"""CPU time per frame of the image stages (foreground, detect_cells) on rendered scenes.

    python benchmarks/stages_speed.py [--preset dex_30fps] [--frames 200]
        [--um-per-px 0.25] [--repeat 5] [--chunk 100] [--profile] [--threads]

Renders one of the accuracy presets (960x88, 8-bit), estimates the background and
the channel from it, then times per chunk (CPU time, ``time.process_time``: the
machine is shared) and prints medians in ms per frame of

- ``foreground``: ``Background.foreground`` of the chunk;
- ``detect``: ``detect_cells`` with the defaults (deblending of close cells on);
- ``detect_nodeblend``: the same with ``correct_neighbours=False``;
- ``baseline``: one ``np.sort`` along the last axis of the same foreground chunk,
  a fixed amount of compiled work run in the same process, so the ratios
  ``detect / baseline`` compare across loads and machines;

and the ratios. The budget of the measurement issue is ~1 ms/frame for detection
(>= 500 frames/s end to end). ``--profile`` prints a pyinstrument profile of
``detect_cells`` over all chunks; ``--threads`` also compares the wall time of the
chunks' detection run one after another and on two threads.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np


def scene(preset: str, n_frames: int, um_per_px: float, seed: int):
    """Frames (uint8), background and channels of a rendered preset."""
    from rbcvision.background import BackgroundParams, estimate_background
    from rbcvision.channel import ChannelParams, find_channels
    from rbcvision.reading import open_recording
    from rbcvision.render.scene import preset_scene, render_recording, write_recording

    spec = preset_scene(preset, n_frames=n_frames, um_per_px=um_per_px, seed=seed)
    frames, truth, _ = render_recording(spec, seed=seed)
    with tempfile.TemporaryDirectory() as tmp, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        path = write_recording(frames, Path(tmp) / "scene.tif", um_per_px=um_per_px,
                               fps=spec.fps)
        with open_recording(path) as rec:
            frames = np.concatenate([f for _, f in rec.iter_chunks()])
            bg = estimate_background(rec, params=BackgroundParams())
    channels = find_channels(bg, params=ChannelParams())
    return frames, bg, channels, len(truth["cells"]) / n_frames


def cpu_ms(fn, n_frames: int) -> tuple[float, object]:
    t = time.process_time()
    out = fn()
    return 1e3 * (time.process_time() - t) / n_frames, out


def two_threads(sequential, chunks, fgs, channels, segment, measure, noise, repeat) -> str:
    """Wall time per frame of the chunks' detection one after another and on two
    threads (chunks dealt alternately); detect_cells is thread-safe, its compiled
    kernels release the GIL."""
    from concurrent.futures import ThreadPoolExecutor

    from rbcvision.segment import detect_cells

    def half(k):
        for (s, _), fg in list(zip(chunks, fgs, strict=True))[k::2]:
            detect_cells(fg, s, channels, segment=segment, measure=measure, noise=noise)

    n = sum(len(fg) for fg in fgs)
    seq, par = [], []
    with ThreadPoolExecutor(2) as pool:
        for _ in range(repeat):
            t = time.perf_counter()
            sequential()
            seq.append(time.perf_counter() - t)
            t = time.perf_counter()
            list(pool.map(half, (0, 1)))
            par.append(time.perf_counter() - t)
    a, b = statistics.median(seq), statistics.median(par)
    return (f"detect, wall ms/frame: sequential {1e3 * a / n:.3f}, two threads "
            f"{1e3 * b / n:.3f} ({a / b:.2f}x; needs >= 2 chunks and an idle second core)")


def main(argv=None):
    from rbcvision.measure import MeasureParams
    from rbcvision.segment import SegmentParams, detect_cells

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="dex_30fps")
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--um-per-px", type=float, default=0.25)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--chunk", type=int, default=100)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--profile", action="store_true")
    ap.add_argument("--threads", action="store_true",
                    help="also time the chunks' detection on two threads (wall time)")
    args = ap.parse_args(argv)

    frames, bg, channels, cells_pf = scene(args.preset, args.frames, args.um_per_px,
                                           args.seed)
    print(f"{args.preset} {frames.shape[1]}x{frames.shape[2]} {args.um_per_px} um/px, "
          f"{len(frames)} frames, {cells_pf:.1f} cells/frame (truth), "
          f"{len(channels)} channel(s)")
    on, off = SegmentParams(), replace(SegmentParams(), correct_neighbours=False)
    m = MeasureParams()
    chunks = [(s, frames[s:s + args.chunk]) for s in range(0, len(frames), args.chunk)]
    fgs = [bg.foreground(f, s) for s, f in chunks]
    # warm up the compiled kernels (numba cache) before timing
    detect_cells(fgs[0][:5], 0, channels, segment=on, measure=m, noise=bg.noise)

    def run_detect(params):
        return lambda: [detect_cells(fg, s, channels, segment=params, measure=m,
                                     noise=bg.noise)
                        for (s, _), fg in zip(chunks, fgs, strict=True)]

    cases = {
        "baseline": lambda: [np.sort(fg, axis=-1) for fg in fgs],
        "foreground": lambda: [bg.foreground(f, s) for s, f in chunks],
        "detect": run_detect(on),
        "detect_nodeblend": run_detect(off),
    }
    times: dict[str, list[float]] = {k: [] for k in cases}
    n_det = {}
    for _ in range(args.repeat):
        for name, fn in cases.items():  # interleaved: load changes hit all alike
            ms, out = cpu_ms(fn, len(frames))
            times[name].append(ms)
            if name.startswith("detect"):
                n_det[name] = sum(len(d) for d in out) / len(frames)
    med = {k: statistics.median(v) for k, v in times.items()}
    print(f"{'stage':<18}{'ms/frame (CPU, median)':>24}{'x baseline':>12}{'cells/frame':>13}")
    for name, v in med.items():
        extra = f"{n_det[name]:>13.2f}" if name in n_det else ""
        print(f"{name:<18}{v:>24.3f}{v / med['baseline']:>12.2f}{extra}")
    print(f"deblending share of detect: {1 - med['detect_nodeblend'] / med['detect']:.0%}; "
          f"foreground + detect: {med['foreground'] + med['detect']:.3f} ms/frame "
          f"(budget ~1 ms/frame for detect)")
    if args.threads:
        print(two_threads(run_detect(on), chunks, fgs, channels, on, m, bg.noise,
                          args.repeat))
    if args.profile:
        from pyinstrument import Profiler

        prof = Profiler(interval=0.0005)
        prof.start()
        run_detect(on)()
        prof.stop()
        print(prof.output_text(unicode=False, color=False, show_all=False))


if __name__ == "__main__":
    main()
