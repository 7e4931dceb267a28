"""End-to-end speed of ``process_video`` against trackpy used as a user would.

    /work/venv/bin/python benchmarks/process_speed.py [--frames 2000] [--repeat 3]
        [--sizes] [--cells] [--memory] [--profile] [--tiff]

Main measurement (the measurement issue's target: >= 500 frames/s and >= 10x
trackpy): a rendered 960x88 8-bit AVI of RBCs at 30 fps / 1.39 mm/s, processed
by ``process_video`` and, in the same process, by trackpy: ``trackpy.batch``
(``processes=1``, ``diameter`` = the cell size rounded up to odd, ``minmass`` set
so that it finds the cells) on frames read with OpenCV, then
``NearestVelocityPredict().link_df`` (search range 1.2x the displacement per
frame, adaptive). Prints medians over ``--repeat`` runs and
the ratio, and the pipeline's own time per stage. Reading is compared with
baselines in the same process: OpenCV's sequential ``VideoCapture.read`` and a
bare PyAV decode loop, against ``Recording.iter_chunks`` in the caller's
thread and with the reader thread (``prefetch=1``, as the pipeline runs it;
there the caller only waits for frames, while it computes the next chunk is
decoded). The background's sampled reads are timed as ``read(indices)`` and
as the pipeline reads them (moved to keyframes, ``Recording.cheap_indices``).

``--tiff``: the same frames as a zlib multi-page TIFF (pipeline and reading
against ``tifffile.imread`` of every page).

``--sizes``: frames/s against frame size (up to 2048x2048, several channels);
``--cells``: against cells per frame; ``--memory``: peak RSS (child processes)
against video length, which must stay flat.
"""

from __future__ import annotations

import argparse
import math
import statistics
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

UM_PER_PX = 0.25
FPS = 30.0


def render(path: Path, *, n_frames: int, width: int = 960, height: int = 88,
           n_channels: int = 1, velocity_um_s: float = 1390.0, spacing_um=(25.0, 60.0),
           seed: int = 0) -> Path:
    """Render a recording of trains of cells (singles and pairs) into ``path``."""
    from rbcvision.render import ChannelSpec, SceneSpec, render_recording, write_recording
    from rbcvision.render.scene import random_train

    rng = np.random.default_rng(seed)
    if n_channels == 1:
        chans = (ChannelSpec(),) if width >= height else (ChannelSpec("vertical"),)
    else:
        pitch = height / n_channels
        chans = tuple(ChannelSpec(axis_px=(k + 0.5) * pitch) for k in range(n_channels))
    groups = []
    for k in range(len(chans)):
        groups += random_train(rng, view_length_um=width * UM_PER_PX,
                               duration_s=n_frames / FPS, velocity_um_s=velocity_um_s,
                               channel=k, spacing_um=spacing_um,
                               mix={"single": 0.6, "hydrodynamic": 0.3, "adhering": 0.1})
    spec = SceneSpec(width_px=width, height_px=height, um_per_px=UM_PER_PX, fps=FPS,
                     n_frames=n_frames, channels=chans, groups=tuple(groups))
    frames = np.lib.format.open_memmap(path.with_suffix(".npy"), "w+", np.uint8,
                                       (n_frames, height, width))
    _, truth, _ = render_recording(spec, seed=seed + 1, frames_out=frames)
    out = write_recording(frames, path, um_per_px=UM_PER_PX, fps=FPS)
    del frames
    path.with_suffix(".npy").unlink()
    cells = truth["cells"]
    return out, float(len(cells) / n_frames), float(np.median(cells["length_um"]))


def time_pipeline(path: Path):
    from rbcvision.pipeline import process_video

    t = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = process_video(path)
    return time.perf_counter() - t, res


def time_trackpy(path: Path, *, diameter: int, minmass: float, search_range: float):
    """trackpy as a user would run it; returns (seconds, features per frame)."""
    import cv2
    import trackpy

    t = time.perf_counter()
    cap = cv2.VideoCapture(str(path))
    frames = []
    while True:
        ok, f = cap.read()
        if not ok:
            break
        frames.append(255 - cv2.cvtColor(f, cv2.COLOR_BGR2GRAY))  # cells dark: invert
    cap.release()
    frames = np.stack(frames)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        f = trackpy.batch(frames, diameter, minmass=minmass, processes=1)
        trackpy.predict.NearestVelocityPredict().link_df(f, search_range, memory=1,
                                                         adaptive_stop=5.0, adaptive_step=0.9)
    return time.perf_counter() - t, len(f) / len(frames)


def reading_benchmark(path: Path, n_samples: int = 64):
    """ms per frame of the readers (medians of 3) and of the background's sampled reads."""
    import av
    import cv2

    from rbcvision.reading import open_recording

    def cv_loop():
        cap = cv2.VideoCapture(str(path))
        n = 0
        while cap.read()[0]:
            n += 1
        cap.release()
        return n

    def av_loop():
        with av.open(str(path)) as c:
            return sum(1 for f in c.decode(c.streams.video[0]) if f.to_ndarray() is not None)

    def tiff_all():
        import tifffile

        return len(tifffile.imread(path))

    def ours(prefetch):
        def f():
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                with open_recording(path) as rec:
                    # the caller's 'work' here is nil: with prefetch this is the wait
                    return sum(len(fr) for _, fr in rec.iter_chunks(256, prefetch=prefetch))
        return f

    def median_ms(fn):
        runs = []
        for _ in range(3):
            t = time.perf_counter()
            n = fn()
            runs.append(1e3 * (time.perf_counter() - t) / n)
        return statistics.median(runs)

    video = path.suffix.lower() == ".avi"
    base = {"OpenCV VideoCapture.read": cv_loop, "PyAV decode + to_ndarray": av_loop} \
        if video else {"tifffile.imread (all pages)": tiff_all}
    print(f"reading {path.name} (ms/frame, median of 3):")
    for name, fn in {**base, "Recording.iter_chunks": ours(0),
                     "Recording.iter_chunks(prefetch=1)": ours(1)}.items():
        print(f"  {name:36s} {median_ms(fn):6.3f}")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with open_recording(path) as rec:
            idx = rec.frame_indices
            pick = idx[np.unique(np.linspace(0, len(idx) - 1, n_samples).round().astype(int))]
            for name, sel in [("read(samples)", pick),
                              ("read(cheap_indices(samples))", rec.cheap_indices(pick))]:
                t = time.perf_counter()
                rec.read(sel)
                dt = time.perf_counter() - t
                print(f"  background {name:28s} {dt:6.3f} s  "
                      f"({1e3 * dt / len(idx):.3f} ms per frame of video)")


def pick_minmass(path: Path, diameter: int, cells_per_frame: float) -> float:
    """The largest minmass at which trackpy still finds about the true cell count."""
    import cv2
    import trackpy

    cap = cv2.VideoCapture(str(path))
    sample = []
    for _ in range(40):
        ok, f = cap.read()
        if not ok:
            break
        sample.append(255 - cv2.cvtColor(f, cv2.COLOR_BGR2GRAY))
    cap.release()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        f = trackpy.batch(np.stack(sample), diameter, processes=1)
    per_frame = len(f) / len(sample)
    if per_frame <= cells_per_frame:
        return 0.0
    # keep the brightest ~cells_per_frame features per frame
    return float(np.quantile(f["mass"], 1 - cells_per_frame / per_frame))


def main_benchmark(args, tmp: Path):
    path, cpf, length_um = render(tmp / "bench.avi", n_frames=args.frames)
    size_mb = path.stat().st_size / 2**20
    print(f"video: {args.frames} frames 960x88 uint8 AVI ({size_mb:.1f} MB), "
          f"{cpf:.1f} cells/frame, median cell length {length_um:.1f} um")
    diameter = int(math.ceil(length_um / UM_PER_PX)) | 1
    minmass = pick_minmass(path, diameter, cpf)
    search = 1390.0 / FPS / UM_PER_PX * 1.2
    time_pipeline(path)   # warm-up: imports, numba caches
    ours, theirs = [], []
    res = None
    for _ in range(args.repeat):
        dt, res = time_pipeline(path)
        ours.append(dt)
        dt, tp_cpf = time_trackpy(path, diameter=diameter, minmass=minmass, search_range=search)
        theirs.append(dt)
    o, t = statistics.median(ours), statistics.median(theirs)
    print(f"rbcvision process_video: {args.frames / o:8.1f} frames/s (median of "
          f"{args.repeat}: {o:.2f} s; {res.summary['n_cells'] / args.frames:.1f} cells/frame)")
    print(f"trackpy batch+predict  : {args.frames / t:8.1f} frames/s (median: {t:.2f} s; "
          f"diameter {diameter}, minmass {minmass:.0f}, {tp_cpf:.1f} features/frame)")
    print(f"ratio rbcvision / trackpy: {t / o:.1f}x")
    timings = res.summary["timings_s"]
    total = timings["total"]
    print("where the time goes (last run):")
    for k, v in sorted(timings.items(), key=lambda kv: -kv[1]):
        if k != "total":
            print(f"  {k:12s} {v:7.3f} s  {100 * v / total:5.1f} %  "
                  f"{1e3 * v / args.frames:6.3f} ms/frame")
    reading_benchmark(path)
    if args.tiff:
        tif = tmp / "bench.tif"
        from rbcvision.reading import open_recording
        from rbcvision.render import write_recording

        with open_recording(path) as rec:
            write_recording(np.concatenate([f for _, f in rec.iter_chunks()]), tif,
                            um_per_px=UM_PER_PX, fps=FPS)
        time_pipeline(tif)
        runs = [time_pipeline(tif) for _ in range(args.repeat)]
        dt = statistics.median(r[0] for r in runs)
        print(f"rbcvision process_video on the zlib TIFF: {args.frames / dt:8.1f} frames/s "
              f"({trackpy_ratio_note(t, dt)})")
        reading_benchmark(tif)
    if args.profile:
        import cProfile
        import pstats

        cProfile.runctx("time_pipeline(path)", globals(), {"path": path}, str(tmp / "p.prof"))
        pstats.Stats(str(tmp / "p.prof")).sort_stats("tottime").print_stats(15)


def trackpy_ratio_note(trackpy_s: float, ours_s: float) -> str:
    return f"{trackpy_s / ours_s:.1f}x the trackpy run on the AVI"


def _streaming_s(res) -> float:
    """Seconds of the per-frame stages (all but the one-off background/channel work)."""
    t = res.summary["timings_s"]
    return t["total"] - sum(t.get(k, 0.0) for k in ("open", "background", "channels"))


def _warm_median(path: Path) -> tuple[float, float]:
    """Median wall time of 2 runs after a warm-up run, total and per-frame stages only."""
    time_pipeline(path)
    runs = [time_pipeline(path) for _ in range(2)]
    return (statistics.median(r[0] for r in runs),
            statistics.median(_streaming_s(r[1]) for r in runs))


def sizes_benchmark(args, tmp: Path):
    print("frames/s against frame size (200 frames; channels 22 um apart):")
    for w, h, n_ch in [(960, 88, 1), (1024, 256, 3), (1024, 1024, 8), (2048, 2048, 12)]:
        n = 200 if w * h < 2**21 else 60
        path, cpf, _ = render(tmp / f"size_{w}x{h}.tif", n_frames=n, width=w, height=h,
                              n_channels=n_ch)
        dt, stream = _warm_median(path)
        print(f"  {w:5d}x{h:<5d} {n_ch:2d} channels {cpf:5.1f} cells/frame: {n / dt:8.1f} "
              f"frames/s  {n * w * h / dt / 1e6:7.1f} Mpx/s  (per-frame stages only: "
              f"{n / stream:8.1f} frames/s)")


def cells_benchmark(args, tmp: Path):
    print("frames/s against cells per frame (960x88, 300 frames):")
    for spacing in [(150.0, 250.0), (60.0, 120.0), (25.0, 60.0), (12.0, 25.0)]:
        path, cpf, _ = render(tmp / f"cells_{int(spacing[0])}.tif", n_frames=300,
                              spacing_um=spacing)
        dt, stream = _warm_median(path)
        print(f"  {cpf:5.1f} cells/frame: {300 / dt:8.1f} frames/s  (per-frame stages only: "
              f"{300 / stream:8.1f} frames/s)")


def memory_benchmark(args, tmp: Path):
    print("peak RSS against video length (960x88, each in a fresh process):")
    # VmHWM, not ru_maxrss: the latter survives exec and would report the parent's peak.
    code = ("import sys, warnings; warnings.simplefilter('ignore');"
            "from rbcvision.pipeline import process_video; process_video(sys.argv[1]);"
            "print([l.split()[1] for l in open('/proc/self/status') "
            "if l.startswith('VmHWM')][0])")
    for n in (500, 1000, 2000, 4000):
        path, _, _ = render(tmp / f"len_{n}.avi", n_frames=n)
        out = subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True,
                             text=True, check=True)
        print(f"  {n:5d} frames: peak RSS {int(out.stdout.split()[-1]) / 1024:7.1f} MB")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=2000)
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--sizes", action="store_true")
    p.add_argument("--cells", action="store_true")
    p.add_argument("--memory", action="store_true")
    p.add_argument("--profile", action="store_true")
    p.add_argument("--tiff", action="store_true")
    p.add_argument("--skip-main", action="store_true")
    args = p.parse_args(argv)
    import trackpy

    trackpy.quiet()   # a script may set trackpy's logging; library code never does
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        if not args.skip_main:
            main_benchmark(args, tmp)
        if args.sizes:
            sizes_benchmark(args, tmp)
        if args.cells:
            cells_benchmark(args, tmp)
        if args.memory:
            memory_benchmark(args, tmp)


if __name__ == "__main__":
    main()
