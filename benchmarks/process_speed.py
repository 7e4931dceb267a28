"""End-to-end speed of ``rbcvision process`` against trackpy, each run as a user runs it.

    python benchmarks/process_speed.py [--frames 2400] [--repeat 3]
        [--formats ffv1,raw,tiff] [--jobs N] [--growth] [--profile] [--quick]

Main measurement (the speed issue's targets: >= 500 frames/s end to end and >= 10x
trackpy on two cores): a rendered 960x88 8-bit recording of trains of RBCs (30 fps,
1.39 mm/s), written as lossless FFV1 AVI (``ffv1``), uncompressed 8-bit AVI
(``raw``: rawvideo grey, what high-speed camera software exports) and an
uncompressed multi-page TIFF (``tiff``). Per format, interleaved ``--repeat`` times
(the load drifts alike for all) and each a shell command in a fresh process
(imports, reading and writing the results included):

- ``rbcvision process FILE --out DIR -q`` (through the console script's own entry,
  ``rbcvision.cli.main``, which also prints the process's peak RSS);
- decoding alone: the same reader (``open_recording(...).iter_chunks``), one thread;
- trackpy as a user sets it up: the frames read by the same reader, a median
  background (of 100 frames spread over the recording) subtracted so the cells are
  bright, ``trackpy.batch(diameter=<one cell length, odd px>, minmass=<the largest
  that still finds about the true cells per frame>, processes=1)``, then
  ``NearestVelocityPredict(initial_guess_vels=<the flow velocity>).link_df`` with a
  ``search_range`` of one cell length (the predictor carries the displacement).

Printed: medians of wall time as frames/s, CPU ms/frame (the command and its
children), the ratio to trackpy, features and cells per frame, and the 1-min load
average (the machine may be shared). In-process figures (``summary.json``
``timings_s['total']``) are shown beside, labelled so.

``--growth``: how the cost grows, end to end on uncompressed AVI: frame size
(960x88, 1920x176 with 2 channels, 512x512 with 4), density (0.2-1 % tube
hematocrit) and recording length (300 to 30,000 frames; the fixed start-up is
fitted on its own, from the shortest and longest: wall = start-up + frames / rate),
with peak RSS. ``--profile``: a pyinstrument profile of one in-process serial run
of the first format. ``--quick``: a smoke run (600 frames, 1 repeat; with
``--growth``, lengths 300 and 1,200 only).
"""

from __future__ import annotations

import argparse
import json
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
VELOCITY_UM_S = 1390.0
ROOT = Path(__file__).resolve().parents[1]
# RBC volume and the channel's cross-section, for the tube hematocrit of a scene
_RBC_VOLUME_UM3 = 90.0
_CHANNEL_AREA_UM2 = math.pi * (11.9 / 2) ** 2

FORMATS = {"ffv1": ("FFV1 AVI (lossless)", "bench_ffv1.avi"),
           "raw": ("uncompressed AVI (rawvideo gray8)", "bench_raw.avi"),
           "tiff": ("multi-page TIFF (uncompressed)", "bench_raw.tif")}


def render(path: Path, *, n_frames: int, width: int = 960, height: int = 88,
           n_channels: int = 1, spacing_um=(25.0, 60.0), seed: int = 0):
    """Render trains of cells into the ``.npy`` memory map ``path``.

    Returns the frames (memory-mapped), truth cells per frame, the median cell
    length (um) and the tube hematocrit (cells per um of channel x an RBC's volume
    over the channel's cross-section).
    """
    from rbcvision.render import ChannelSpec, SceneSpec, render_recording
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
                               duration_s=n_frames / FPS, velocity_um_s=VELOCITY_UM_S,
                               channel=k, spacing_um=spacing_um,
                               mix={"single": 0.6, "hydrodynamic": 0.3, "adhering": 0.1})
    spec = SceneSpec(width_px=width, height_px=height, um_per_px=UM_PER_PX, fps=FPS,
                     n_frames=n_frames, channels=chans, groups=tuple(groups))
    frames = np.lib.format.open_memmap(path, "w+", np.uint8, (n_frames, height, width))
    _, truth, _ = render_recording(spec, seed=seed + 1, frames_out=frames)
    cells = truth["cells"]
    per_frame = len(cells) / n_frames
    hematocrit = (per_frame / len(chans) / (width * UM_PER_PX) * _RBC_VOLUME_UM3
                  / _CHANNEL_AREA_UM2)
    return frames, per_frame, float(np.median(cells["length_um"])), hematocrit


def spacing_for(hematocrit: float) -> tuple[float, float]:
    """Free gaps between groups (um) giving about ``hematocrit`` (tube) with the mix
    of :func:`render` (~1.4 cells and ~11 um of cells per group)."""
    centre = 1.4 * _RBC_VOLUME_UM3 / (hematocrit * _CHANNEL_AREA_UM2)
    gap = max(centre - 11.0, 15.0)
    return 0.6 * gap, 1.4 * gap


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


def write_formats(frames: np.ndarray, tmp: Path, keys) -> dict[str, Path]:
    """The same frames in each format of ``keys``, each with its calibration sidecar."""
    import tifffile

    from rbcvision.render import write_recording

    paths = {}
    for key in keys:
        path = tmp / FORMATS[key][1]
        if key == "ffv1":
            write_recording(frames, path, um_per_px=UM_PER_PX, fps=FPS)
        elif key == "raw":
            write_raw_avi(frames, path)
        else:
            tifffile.imwrite(path, frames, imagej=True,
                             resolution=(1 / UM_PER_PX, 1 / UM_PER_PX),
                             metadata={"axes": "TYX", "unit": "um", "finterval": 1 / FPS})
        path.with_suffix(".json").write_text(json.dumps({"um_per_px": UM_PER_PX,
                                                         "fps": FPS}))
        paths[key] = path
    return paths


# -- shell commands ---------------------------------------------------------------------

# The console script's body (``rbcvision = rbcvision.cli:main``), and the peak RSS of
# the process on stderr at exit: ru_maxrss from the parent would carry this
# script's own peak over the exec.
_CLI = ("import sys\nfrom rbcvision.cli import main\nrc = main(sys.argv[1:])\n"
        "print('VmHWM', [l.split()[1] for l in open('/proc/self/status') "
        "if l.startswith('VmHWM')][0], file=sys.stderr)\nsys.exit(rc)\n")


def _env() -> dict:
    env = dict(os.environ)
    env.setdefault("PYTHONPATH", str(ROOT))
    return env


def shell(cmd: list[str]) -> dict:
    """Run ``cmd``; its wall and CPU seconds (with its children), stdout, peak RSS."""
    t = time.perf_counter()
    proc = subprocess.Popen(cmd, env=_env(), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    out, err = proc.communicate()
    wall = time.perf_counter() - t
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed:\n{err}")
    # (communicate has reaped it: its CPU and its children's is in RUSAGE_CHILDREN)
    rss = [float(line.split()[1]) / 1024 for line in err.splitlines()
           if line.startswith("VmHWM")]
    return {"wall_s": wall, "stdout": out, "rss_mb": rss[0] if rss else math.nan}


def _children_cpu() -> float:
    import resource

    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def timed(cmd: list[str]) -> dict:
    c = _children_cpu()
    res = shell(cmd)
    res["cpu_s"] = _children_cpu() - c
    return res


def ours_cmd(path: Path, out: Path, jobs: int | None) -> list[str]:
    cmd = [sys.executable, "-c", _CLI, "process", str(path), "--out", str(out), "-q"]
    return cmd + ([] if jobs is None else ["--jobs", str(jobs)])


def decode_cmd(path: Path) -> list[str]:
    return [sys.executable, __file__, "--child-decode", str(path)]


def trackpy_cmd(path: Path, tp: dict) -> list[str]:
    return [sys.executable, __file__, "--child-trackpy", str(path), json.dumps(tp)]


def child_decode(path: Path) -> None:
    """Read every frame with the pipeline's reader, in this one thread."""
    from rbcvision.reading import open_recording

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with open_recording(path) as rec:
            n = sum(len(f) for _, f in rec.iter_chunks(256, prefetch=0))
    print(json.dumps({"frames": n}))


def trackpy_frames(path: Path, n: int | None = None) -> np.ndarray:
    """Frames read by the pipeline's reader, a median background subtracted (cells
    bright, float32): what a trackpy user hands ``trackpy.batch``. ``n``: only that
    many frames, spread over the recording (the first frames may hold fewer cells)."""
    from rbcvision.reading import open_recording

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with open_recording(path) as rec:
            idx = rec.frame_indices
            pick = idx[np.unique(np.linspace(0, len(idx) - 1, 100).round().astype(int))]
            background = np.median(rec.read(pick), axis=0).astype(np.float32)
            spread = idx[np.unique(np.linspace(0, len(idx) - 1, n or 1).round().astype(int))]
            frames = rec.read(spread) if n else np.concatenate(
                [f for _, f in rec.iter_chunks(256, prefetch=0)])
    return np.clip(background - frames, 0, None, dtype=np.float32)


def child_trackpy(path: Path, tp: dict) -> None:
    """trackpy locate + link as a user runs it (see the module docstring)."""
    import trackpy

    trackpy.quiet()   # a script may set trackpy's logging; library code never does
    frames = trackpy_frames(path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        f = trackpy.batch(frames, tp["diameter"], minmass=tp["minmass"], processes=1)
        first = f[f["frame"] == f["frame"].min()]
        pred = trackpy.predict.NearestVelocityPredict(
            initial_guess_positions=first[["y", "x"]].to_numpy(),
            initial_guess_vels=np.tile([0.0, tp["velocity_px"]], (len(first), 1)),
            pos_columns=["y", "x"])
        linked = pred.link_df(f, tp["search_range"], memory=1)
    print(json.dumps({"features_per_frame": len(f) / len(frames),
                      "tracks": int(linked["particle"].nunique())}))


def pick_minmass(path: Path, diameter: int, cells_per_frame: float) -> float:
    """The largest minmass at which trackpy still finds about the true cells per frame."""
    import trackpy

    trackpy.quiet()
    sample = trackpy_frames(path, 60)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        f = trackpy.batch(sample, diameter, processes=1)
    per_frame = len(f) / len(sample)
    if per_frame <= cells_per_frame:
        return 0.0
    return float(np.quantile(f["mass"], 1 - cells_per_frame / per_frame))


def _summary(out: Path) -> dict:
    return json.loads((out / "summary.json").read_text())


def _load() -> float:
    return os.getloadavg()[0]


# -- the main measurement ---------------------------------------------------------------

def main_benchmark(args, tmp: Path) -> None:
    frames, cpf, length_um, ht = render(tmp / "frames.npy", n_frames=args.frames)
    keys = args.formats.split(",")
    paths = write_formats(frames, tmp, keys)
    del frames
    diameter = int(math.ceil(length_um / UM_PER_PX)) | 1
    tp = {"diameter": diameter, "minmass": pick_minmass(paths[keys[0]], diameter, cpf),
          "velocity_px": VELOCITY_UM_S / FPS / UM_PER_PX, "search_range": float(diameter)}
    print(f"video: {args.frames} frames 960x88 uint8, {cpf:.1f} cells/frame (truth), tube "
          f"hematocrit {100 * ht:.2f} %, median cell length {length_um:.1f} um; trackpy "
          f"diameter {diameter} px, minmass {tp['minmass']:.0f}, search_range "
          f"{diameter} px, velocity {tp['velocity_px']:.1f} px/frame; {os.cpu_count()} "
          f"cores; jobs {args.jobs if args.jobs is not None else 'default (automatic)'}")
    runs = {(k, w): [] for k in keys for w in ("ours", "decode", "trackpy")}
    load = []
    out = tmp / "out"
    for key in keys:   # warm-up: numba caches, page cache
        shell(ours_cmd(paths[key], out, args.jobs))
    for rep in range(args.repeat):
        for key in keys:      # interleaved: the load drifts alike for all
            load.append(_load())
            r = timed(ours_cmd(paths[key], out, args.jobs))
            r["summary"] = _summary(out)
            runs[key, "ours"].append(r)
            runs[key, "decode"].append(timed(decode_cmd(paths[key])))
            if rep < args.trackpy_repeat:
                r = timed(trackpy_cmd(paths[key], tp))
                r.update(json.loads(r["stdout"]))
                runs[key, "trackpy"].append(r)
    load.append(_load())
    n = args.frames
    print(f"\nend to end, each a shell command in a fresh process (median of {args.repeat}; "
          f"trackpy of {min(args.repeat, args.trackpy_repeat)}); frames/s of wall time; CPU ms "
          f"per frame of the command and its children; load = 1-min load average, "
          f"{min(load):.1f}-{max(load):.1f} during the runs")
    print(f"  {'format':34s} {'MB':>6s} {'rbcvision':>9s} {'CPU ms':>6s} {'RSS MB':>6s} "
          f"{'decode':>7s} {'trackpy':>7s} {'CPU ms':>6s} {'ratio':>6s} {'x decode':>8s} "
          f"{'in-proc':>7s} {'tp/fr':>5s} {'ours/fr':>7s}")
    for key in keys:
        o, d, t = (runs[key, w] for w in ("ours", "decode", "trackpy"))
        ow = statistics.median(r["wall_s"] for r in o)
        dw = statistics.median(r["wall_s"] for r in d)
        tw = statistics.median(r["wall_s"] for r in t) if t else math.nan
        inproc = statistics.median(r["summary"]["timings_s"]["total"] for r in o)
        print(f"  {FORMATS[key][0]:34s} {paths[key].stat().st_size / 2**20:6.1f} "
              f"{n / ow:9.1f} {1e3 * statistics.median(r['cpu_s'] for r in o) / n:6.2f} "
              f"{statistics.median(r['rss_mb'] for r in o):6.0f} {n / dw:7.1f} "
              f"{n / tw:7.1f} "
              f"{1e3 * statistics.median(r['cpu_s'] for r in t) / n if t else math.nan:6.2f} "
              f"{tw / ow:5.1f}x {ow / dw:7.2f}x {n / inproc:7.1f} "
              f"{t[-1]['features_per_frame'] if t else math.nan:5.1f} "
              f"{o[-1]['summary']['n_cells'] / n:7.1f}")
    print("  (decode: our reader alone, one thread, as a command; x decode: rbcvision's wall "
          "over decoding's; in-proc: frames/s over process_video's own time, "
          "summary.json timings_s['total'], labelled in-process; tp/fr, ours/fr: "
          "features and cells per frame)")
    link = {key: statistics.median(r["summary"]["timings_s"].get("link", math.nan)
                                   for r in runs[key, "ours"]) for key in keys}
    print("  linker (timings_s['link']: each chunk as it comes and the pass after the "
          "stream; median of the runs), ms/frame: "
          + ", ".join(f"{key} {1e3 * v / n:.2f}" for key, v in link.items()))
    last = runs[keys[0], "ours"][-1]["summary"]
    print(f"  how the last {FORMATS[keys[0]][0]} run computed its chunks: "
          f"{last['parallel']}; its timings_s (main thread, ms/frame): " + ", ".join(
              f"{k} {1e3 * v / n:.2f}" for k, v in last["timings_s"].items()))


# -- how the cost grows -----------------------------------------------------------------

def _one(path: Path, tmp: Path, repeat: int, jobs: int | None) -> dict:
    """Median wall, CPU and peak RSS of ``repeat`` commands (after a warm-up)."""
    out = tmp / "out"
    shell(ours_cmd(path, out, jobs))
    runs = [timed(ours_cmd(path, out, jobs)) for _ in range(repeat)]
    return {k: statistics.median(r[k] for r in runs) for k in ("wall_s", "cpu_s", "rss_mb")}


def _scene(tmp: Path, name: str, **kw) -> tuple[Path, float, float]:
    frames, cpf, _, ht = render(tmp / f"{name}.npy", **kw)
    path = write_raw_avi(frames, tmp / f"{name}.avi")
    path.with_suffix(".json").write_text(json.dumps({"um_per_px": UM_PER_PX, "fps": FPS}))
    del frames
    (tmp / f"{name}.npy").unlink()
    return path, cpf, ht


def growth_benchmark(args, tmp: Path) -> None:
    n = 600 if args.quick else 2400
    print(f"\nhow the cost grows: end to end on uncompressed AVI, shell commands (median of "
          f"{args.repeat}), load {_load():.1f} at start")
    print(f"  {'scene':34s} {'frames':>6s} {'cells/fr':>8s} {'Ht %':>5s} {'frames/s':>8s} "
          f"{'Mpx/s':>6s} {'CPU ms/fr':>9s} {'RSS MB':>6s}")

    def row(label, path, frames, cpf, ht, px):
        r = _one(path, tmp, args.repeat, args.jobs)
        print(f"  {label:34s} {frames:6d} {cpf:8.1f} {100 * ht:5.2f} "
              f"{frames / r['wall_s']:8.1f} {frames * px / r['wall_s'] / 1e6:6.1f} "
              f"{1e3 * r['cpu_s'] / frames:9.2f} {r['rss_mb']:6.0f}")
        path.unlink()
        return r

    for w, h, ch in [(960, 88, 1), (1920, 176, 2), (512, 512, 4)]:
        path, cpf, ht = _scene(tmp, f"size{w}", n_frames=n, width=w, height=h, n_channels=ch)
        row(f"frame {w}x{h}, {ch} channel(s)", path, n, cpf, ht, w * h)
    for target in (0.002, 0.005, 0.01):
        path, cpf, ht = _scene(tmp, f"ht{target}", n_frames=n, spacing_um=spacing_for(target))
        row(f"960x88, hematocrit ~{100 * target:.1f} %", path, n, cpf, ht, 960 * 88)
    lengths = (300, 1200) if args.quick else (300, 3000, 30000)
    walls = {}
    for k in lengths:
        path, cpf, ht = _scene(tmp, f"len{k}", n_frames=k)
        walls[k] = row(f"960x88, {k} frames", path, k, cpf, ht, 960 * 88)["wall_s"]
    a, b = lengths[0], lengths[-1]
    rate = (b - a) / (walls[b] - walls[a])
    print(f"  fitted from {a} and {b} frames: fixed start-up {walls[a] - a / rate:.2f} s "
          f"(imports, reading the metadata, background, channels, writing), then "
          f"{rate:.1f} frames/s; frames/s beyond the start-up per length: " + ", ".join(
              f"{k}: {(k - a) / (walls[k] - walls[a]):.1f}" for k in lengths[1:]))


def profile(args, tmp: Path) -> None:
    """A pyinstrument profile of one serial in-process run (the hot path's shares)."""
    from pyinstrument import Profiler

    from rbcvision.pipeline import process_video

    frames, *_ = render(tmp / "prof.npy", n_frames=args.frames)
    key = args.formats.split(",")[0]
    path = write_formats(frames, tmp, [key])[key]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        process_video(path, threads=False)   # warm: page cache, kernels
        prof = Profiler(interval=0.002)
        prof.start()
        process_video(path, threads=False)
        prof.stop()
    print(f"\nprofile, one serial in-process run of {FORMATS[key][0]} ({args.frames} frames):")
    print(prof.output_text(unicode=False, color=False, show_all=False))


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=None, help="default 2400 (600 --quick)")
    p.add_argument("--repeat", type=int, default=None, help="default 3 (1 --quick)")
    p.add_argument("--trackpy-repeat", type=int, default=None,
                   help="trackpy runs per format (default: --repeat)")
    p.add_argument("--formats", default="ffv1,raw,tiff",
                   help="comma-separated, of: " + ", ".join(FORMATS))
    p.add_argument("--jobs", type=int, default=None,
                   help="rbcvision process --jobs (default: the command's default)")
    p.add_argument("--growth", action="store_true", help="the growth table")
    p.add_argument("--skip-main", action="store_true")
    p.add_argument("--profile", action="store_true")
    p.add_argument("--quick", action="store_true", help="a smoke run")
    p.add_argument("--child-decode", type=Path, help=argparse.SUPPRESS)
    p.add_argument("--child-trackpy", nargs=2, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.child_decode:
        return child_decode(args.child_decode)
    if args.child_trackpy:
        return child_trackpy(Path(args.child_trackpy[0]), json.loads(args.child_trackpy[1]))
    args.frames = args.frames or (600 if args.quick else 2400)
    args.repeat = args.repeat or (1 if args.quick else 3)
    args.trackpy_repeat = args.repeat if args.trackpy_repeat is None else args.trackpy_repeat
    print(f"command: {' '.join(['python', 'benchmarks/process_speed.py', *(argv or sys.argv[1:])])}"
          f"  ({time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())})")
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        if not args.skip_main:
            main_benchmark(args, tmp)
        if args.growth:
            growth_benchmark(args, tmp)
        if args.profile:
            profile(args, tmp)


if __name__ == "__main__":
    main()
