"""End-to-end speed of ``process_video`` against trackpy used as a user would.

    /work/venv/bin/python benchmarks/process_speed.py [--frames 2000] [--repeat 3]
        [--formats raw,tiff,ffv1] [--trackpy-repeat N] [--sizes] [--cells] [--memory]
        [--profile] [--modes serial,threads,process] [--quick]

Main measurement (the measurement issue's target: >= 500 frames/s and >= 10x
trackpy): a rendered 960x88 8-bit recording of RBCs at 30 fps / 1.39 mm/s,
written in the formats users hand in: uncompressed 8-bit AVI (``raw``: rawvideo
grey, what high-speed camera software such as Photron/Phantom/pco exports), an
uncompressed multi-page TIFF (``tiff``: the other camera export) and lossless
FFV1 AVI (``ffv1``: what users get after converting). Each is processed by
``process_video`` and, in the same process on the same frames, by trackpy:
``trackpy.batch`` (``processes=1``, ``diameter`` = the cell size rounded up to
odd, ``minmass`` set so that it finds the cells) on frames read as a user would
(OpenCV ``VideoCapture`` for AVI, ``tifffile.imread`` for TIFF), then
``NearestVelocityPredict().link_df`` (search range 1.2x the displacement per
frame, adaptive). Prints, per format, medians over ``--repeat`` runs (wall and
CPU time of the whole process: the machine is shared), the ratio, and the
pipeline's time per stage. Each format is run in the three ``--modes`` of
``process_video`` (``serial``: threads=False; ``threads``: reader and two worker
threads; ``process``: reader thread and a forked worker process), interleaved,
with the 1-min load average beside each row (the machine is shared); ``--quick``
prints only that table. Then ``timings_s`` (the main thread's wall clock, where
``read`` and ``detect`` are waits for the reader and worker threads) and
``chunk_work_s`` (foreground, empty test and detection summed over the worker
threads). Reading is compared with baselines in the same process: a memcpy of
the same frames from a memory map, OpenCV's ``VideoCapture.read``, a bare PyAV
decode loop or ``tifffile.imread``, against ``Recording.iter_chunks``.

``--sizes``: frames/s against frame size (up to 2048x2048, several channels);
``--cells``: against cells per frame; ``--memory``: peak RSS (child processes)
against video length, which must stay flat.
"""

from __future__ import annotations

import argparse
import math
import os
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


FORMATS = {"raw": ("uncompressed AVI (rawvideo gray8)", "bench_raw.avi"),
           "tiff": ("multi-page TIFF (uncompressed)", "bench_raw.tif"),
           "ffv1": ("FFV1 AVI (lossless)", "bench_ffv1.avi")}


def write_raw_avi(frames: np.ndarray, path: Path, fps: float = FPS) -> Path:
    """Uncompressed 8-bit grey AVI (FourCC Y800), as camera software exports it."""
    from fractions import Fraction

    import av

    with av.open(str(path), "w", format="avi") as out:
        st = out.add_stream("rawvideo", rate=Fraction(fps).limit_denominator(1000))
        st.width, st.height, st.pix_fmt = frames.shape[2], frames.shape[1], "gray"
        for f in frames:
            for packet in st.encode(av.VideoFrame.from_ndarray(np.ascontiguousarray(f),
                                                               format="gray")):
                out.mux(packet)
        for packet in st.encode():
            out.mux(packet)
    return path


def write_formats(frames: np.ndarray, tmp: Path) -> dict[str, Path]:
    """The same frames in every format of :data:`FORMATS`, each with its sidecar."""
    import shutil

    import tifffile

    from rbcvision.render import write_recording

    paths = {k: tmp / name for k, (_, name) in FORMATS.items()}
    write_raw_avi(frames, paths["raw"])
    tifffile.imwrite(paths["tiff"], frames, imagej=True,
                     resolution=(1 / UM_PER_PX, 1 / UM_PER_PX),
                     metadata={"axes": "TYX", "unit": "um", "finterval": 1 / FPS})
    write_recording(frames, paths["ffv1"], um_per_px=UM_PER_PX, fps=FPS)
    for p in paths.values():
        if not p.with_suffix(".json").exists():
            shutil.copy(paths["ffv1"].with_suffix(".json"), p.with_suffix(".json"))
    return paths


# process_video's ways of using the cores: everything in the caller, a reader and
# two worker threads, or a reader thread and a forked worker process.
MODES = {"serial": {"threads": False}, "threads": {"processes": False},
         "process": {"processes": True}}


def time_pipeline(path: Path, mode: str = "process"):
    """(wall s, CPU s, result) of one ``process_video`` run; CPU of this process
    plus, in ``process`` mode, its worker (``RUSAGE_CHILDREN`` of reaped children)."""
    import resource

    from rbcvision.pipeline import process_video

    def cpu():
        ch = resource.getrusage(resource.RUSAGE_CHILDREN)
        return time.process_time() + ch.ru_utime + ch.ru_stime

    t, c = time.perf_counter(), cpu()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = process_video(path, **MODES[mode])
    return time.perf_counter() - t, cpu() - c, res


def read_for_trackpy(path: Path) -> np.ndarray:
    """Every frame, inverted (cells bright), read the way a trackpy user would."""
    if path.suffix.lower() in (".tif", ".tiff"):
        import tifffile

        return 255 - tifffile.imread(path)
    import cv2

    cap = cv2.VideoCapture(str(path))
    frames = []
    while True:
        ok, f = cap.read()
        if not ok:
            break
        frames.append(255 - cv2.cvtColor(f, cv2.COLOR_BGR2GRAY))  # cells dark: invert
    cap.release()
    return np.stack(frames)


def time_trackpy(path: Path, *, diameter: int, minmass: float, search_range: float):
    """trackpy as a user would run it; returns (seconds, features per frame)."""
    import trackpy

    t = time.perf_counter()
    frames = read_for_trackpy(path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        f = trackpy.batch(frames, diameter, minmass=minmass, processes=1)
        trackpy.predict.NearestVelocityPredict().link_df(f, search_range, memory=1,
                                                         adaptive_stop=5.0, adaptive_step=0.9)
    return time.perf_counter() - t, len(f) / len(frames)


def reading_benchmark(path: Path, raw: np.ndarray | None = None, n_samples: int = 64):
    """ms per frame of the readers (medians of 3) and of the background's sampled reads.

    ``raw``: the same frames memory-mapped, for the memcpy baseline.
    """
    import av
    import cv2

    from rbcvision.reading import open_recording

    def memcpy():
        out = np.empty((256, *raw.shape[1:]), raw.dtype)
        for a in range(0, len(raw), 256):
            m = min(256, len(raw) - a)
            np.copyto(out[:m], raw[a:a + m])
        return len(raw)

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
    base = {"memcpy from a memory map": memcpy} if raw is not None else {}
    base.update({"OpenCV VideoCapture.read": cv_loop, "PyAV decode + to_ndarray": av_loop}
                if video else {"tifffile.imread (all pages)": tiff_all})
    print(f"reading {path.name} (ms/frame, median of 3):")
    for name, fn in {**base, "Recording.iter_chunks (open + read)": ours(0),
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


def cpu_per_stage(path: Path) -> tuple[dict, int]:
    """CPU seconds per stage of one serial run (``threads=False``).

    The pipeline times its stages with ``time.perf_counter``; with that clock
    swapped for the process CPU clock (for this run only) a serial run gives the
    CPU each stage costs, which other processes on a loaded machine inflate far
    less than wall time. Returns the timings and the frames read.
    """
    from rbcvision.pipeline import process_video

    wall = time.perf_counter
    time.perf_counter = time.process_time
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = process_video(path, threads=False)
    finally:
        time.perf_counter = wall
    return res.summary["timings_s"], res.summary["frames_read"]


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
    ffv1, cpf, length_um = render(tmp / "render.avi", n_frames=args.frames)
    from rbcvision.reading import open_recording

    raw = np.lib.format.open_memmap(tmp / "frames.npy", "w+", np.uint8,
                                    (args.frames, 88, 960))
    with open_recording(ffv1) as rec:
        for start, f in rec.iter_chunks():
            raw[start:start + len(f)] = f
    paths = write_formats(raw, tmp)
    ffv1.unlink()
    print(f"video: {args.frames} frames 960x88 uint8, {cpf:.1f} cells/frame, median cell "
          f"length {length_um:.1f} um")
    diameter = int(math.ceil(length_um / UM_PER_PX)) | 1
    minmass = pick_minmass(paths["raw"], diameter, cpf)
    search = 1390.0 / FPS / UM_PER_PX * 1.2
    n_tp = args.trackpy_repeat or args.repeat
    modes = args.modes.split(",")
    rows, last = [], {}
    for key in args.formats.split(","):
        path = paths[key]
        for mode in modes:
            time_pipeline(path, mode)   # warm-up: imports, numba caches, page cache
        wall = {m: [] for m in modes}
        cpu = {m: [] for m in modes}
        theirs = []
        load = []
        for k in range(max(args.repeat, n_tp)):
            if k < args.repeat:
                for mode in modes:      # interleaved: the load drifts alike for all
                    dt, c, res = time_pipeline(path, mode)
                    wall[mode].append(dt)
                    cpu[mode].append(c)
                    last[key, mode] = res
            if k < n_tp:
                theirs.append(time_trackpy(path, diameter=diameter, minmass=minmass,
                                           search_range=search))
            load.append(os.getloadavg()[0])
        t = statistics.median(r[0] for r in theirs)
        for mode in modes:
            o = statistics.median(wall[mode])
            rows.append((FORMATS[key][0], mode, path.stat().st_size / 2**20,
                         args.frames / o, 1e3 * statistics.median(cpu[mode]) / args.frames,
                         args.frames / t, t / o, theirs[-1][1],
                         last[key, mode].summary["n_cells"] / args.frames,
                         statistics.median(load)))
    print(f"\nframes/s (median of {args.repeat} runs per mode; trackpy median of {n_tp}: "
          f"diameter {diameter}, minmass {minmass:.0f}); CPU = CPU time of the process and "
          "its worker over both cores; load = 1-min load average during the runs (2 cores)")
    print(f"  {'format':36s} {'mode':>7s} {'MB':>6s} {'rbcvision':>10s} {'CPU ms/fr':>9s} "
          f"{'trackpy':>8s} {'ratio':>6s} {'tp feat/fr':>10s} {'cells/fr':>8s} {'load':>5s}")
    for name, mode, mb, ours_fps, cpu_ms, tp_fps, ratio, tp_cpf, our_cpf, ld in rows:
        print(f"  {name:36s} {mode:>7s} {mb:6.1f} {ours_fps:10.1f} {cpu_ms:9.2f} "
              f"{tp_fps:8.1f} {ratio:5.1f}x {tp_cpf:10.1f} {our_cpf:8.1f} {ld:5.2f}")
    if "serial" in modes:
        print("\nspeed-up over serial (same run): " + "; ".join(
            f"{r[0].split()[0]} {r[1]} {r[3] / s[3]:.2f}x" for r in rows
            for s in rows if s[0] == r[0] and s[1] == "serial" and r[1] != "serial"))
    print("\nlinker (summary.json timings_s['link'], last runs), ms/frame: " + "; ".join(
        f"{FORMATS[key][0].split()[0]} {mode} "
        f"{1e3 * res.summary['timings_s'].get('link', float('nan')) / args.frames:.3f}"
        for (key, mode), res in last.items()))
    if args.quick:
        return
    for (key, mode), res in last.items():
        timings, work = res.summary["timings_s"], res.summary.get("chunk_work_s", {})
        total = timings["total"]
        print(f"\nwhere the time goes, {FORMATS[key][0]}, {mode} (last run, ms/frame):")
        print("  main thread (wall; read/detect = waits for the reader/worker threads):")
        for k, v in sorted(timings.items(), key=lambda kv: -kv[1]):
            if k != "total":
                print(f"    {k:12s} {1e3 * v / args.frames:7.3f}  {100 * v / total:5.1f} %")
        print("  chunk work (summed over worker threads / both processes):")
        for k, v in work.items():
            if k.startswith("chunks_"):
                print(f"    {k:12s} {v}")
            else:
                print(f"    {k:12s} {1e3 * v / args.frames:7.3f}")
    print("\nCPU per stage, serial run (threads=False), ms/frame:")
    cpu = {key: cpu_per_stage(paths[key]) for key in args.formats.split(",")}
    stages = sorted({k for t, _ in cpu.values() for k in t if k != "total"},
                    key=lambda k: -max(t.get(k, 0.0) for t, _ in cpu.values()))
    print("  " + f"{'stage':12s}" + "".join(f"{key:>9s}" for key in cpu))
    for k in [*stages, "total"]:
        print("  " + f"{k:12s}" + "".join(f"{1e3 * t.get(k, 0.0) / n:9.3f}"
                                          for t, n in cpu.values()))
    print()
    for key in args.formats.split(","):
        reading_benchmark(paths[key], raw)
    if args.profile:
        import cProfile
        import pstats

        first = paths[args.formats.split(",")[0]]
        cProfile.runctx("time_pipeline(path)", globals(), {"path": first},
                        str(tmp / "p.prof"))
        pstats.Stats(str(tmp / "p.prof")).sort_stats("tottime").print_stats(25)


def _streaming_s(res) -> float:
    """Seconds of the per-frame stages (all but the one-off background/channel work)."""
    t = res.summary["timings_s"]
    return t["total"] - sum(t.get(k, 0.0) for k in ("open", "background", "channels"))


def _warm_median(path: Path) -> tuple[float, float]:
    """Median wall time of 2 runs after a warm-up run, total and per-frame stages only."""
    time_pipeline(path)
    runs = [time_pipeline(path) for _ in range(2)]
    return (statistics.median(r[0] for r in runs),
            statistics.median(_streaming_s(r[2]) for r in runs))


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
    p.add_argument("--frames", type=int, default=None, help="default 2000 (600 --quick)")
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--sizes", action="store_true")
    p.add_argument("--cells", action="store_true")
    p.add_argument("--memory", action="store_true")
    p.add_argument("--profile", action="store_true")
    p.add_argument("--formats", default="raw,tiff,ffv1",
                   help="comma-separated, of: " + ", ".join(FORMATS))
    p.add_argument("--trackpy-repeat", type=int, default=0,
                   help="trackpy runs per format (default: --repeat)")
    p.add_argument("--skip-main", action="store_true")
    p.add_argument("--modes", default="serial,threads,process",
                   help="comma-separated, of: " + ", ".join(MODES))
    p.add_argument("--quick", action="store_true",
                   help="600 frames (unless --frames), 2 repeats, 1 trackpy run, the "
                        "frames/s table only")
    args = p.parse_args(argv)
    if args.quick:
        args.repeat, args.trackpy_repeat = 2, 1
    args.frames = args.frames or (600 if args.quick else 2000)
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
