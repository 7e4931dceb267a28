"""Peak memory of a batch worker on a 10,000-frame recording (issue 7).

Each measurement starts a fresh single-worker LocalCluster, so the worker's
peak resident memory (``ru_maxrss``, reported per recording in batch.json) is
that of one recording. The baseline is the same worker with the pipeline
imported and nothing processed, and a recording ten times shorter: if frames
stream in chunks, the 10,000-frame peak is close to the 1,000-frame one.

    python benchmarks/batch_memory.py [--frames 10000] [--body pipeline]
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import tempfile
import threading
import time
from pathlib import Path

import cloudpickle

sys.path.insert(0, str(Path(__file__).parent))
import batch_synth

from rbcvision.batch import open_client, process_recording, run_batch
from rbcvision.config import PipelineConfig

cloudpickle.register_pickle_by_value(batch_synth)


def _idle_rss_mb(body_name: str) -> float:
    from rbcvision.batch import runner

    if body_name == "pipeline":
        import rbcvision.pipeline  # noqa: F401  (what a task imports before its first frame)
    runner._reset_peak_rss()
    return runner._peak_rss_mb()


class AnonSampler:
    """Largest anonymous (non file-backed) resident memory of a process, sampled.

    VmHWM counts the pages of a memory-mapped TIFF, which the kernel can drop at
    will; the anonymous part is what the worker really holds.
    """

    def __init__(self, pid: int, every_s: float = 0.05):
        import psutil

        self.proc, self.every, self.peak = psutil.Process(pid), every_s, 0.0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self):
        while not self._stop.is_set():
            m = self.proc.memory_info()
            self.peak = max(self.peak, (m.rss - m.shared) / 2**20)
            time.sleep(self.every)

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()


def measure(recording: Path, out: Path, body, body_name: str, config) -> dict:
    manifest = batch_synth.write_manifest(recording.parent, [recording])
    with open_client(workers=1) as client:
        idle = next(iter(client.run(_idle_rss_mb, body_name).values()))
        pid = next(iter(client.run(os.getpid).values()))
        t0 = time.perf_counter()
        with AnonSampler(pid) as anon:
            report = run_batch(manifest, out, client=client, process_one=body, config=config)
        wall = time.perf_counter() - t0
    if not report.failures.empty:
        raise SystemExit(f"{recording.name} failed: {report.failures['reason'].iloc[0]}")
    rec = report.record["recordings"][0]
    return {"frames": rec["frames"], "idle_mb": idle, "peak_mb": rec["peak_rss_mb"],
            "anon_peak_mb": anon.peak,
            "seconds": wall, "frames_per_s": rec["frames_per_s"]}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=10_000)
    ap.add_argument("--body", choices=("pipeline", "stats"), default="pipeline",
                    help="task body: the real pipeline, or a light frame-statistics pass")
    ap.add_argument("--chunk-frames", type=int, default=None,
                    help="read.chunk_frames of the pipeline config (default: its default)")
    ap.add_argument("--workdir", default=None,
                    help="keep the recordings here and reuse them on the next run")
    args = ap.parse_args(argv)
    body = process_recording if args.body == "pipeline" else batch_synth.frame_stats
    config = PipelineConfig()
    if args.chunk_frames:
        config = PipelineConfig.from_dict({"read": {"chunk_frames": args.chunk_frames}})
    with (contextlib.nullcontext(args.workdir) if args.workdir
          else tempfile.TemporaryDirectory()) as tmp:
        tmp = Path(tmp)
        results = {}
        for n in (args.frames // 10, args.frames):
            rec = tmp / f"long{n}" / f"rec{n}.tif"
            if not rec.is_file():
                t0 = time.perf_counter()
                batch_synth.write_recording(rec, n, seed=n)
                print(f"wrote {n} frames {batch_synth.SHAPE} in {time.perf_counter() - t0:.0f}"
                      f" s ({rec.stat().st_size / 2**20:.0f} MiB)", flush=True)
            with tempfile.TemporaryDirectory() as out:
                results[n] = measure(rec, Path(out), body, args.body, config)
            r = results[n]
            print(f"{n:6d} frames: worker idle {r['idle_mb']:.0f} MiB, peak {r['peak_mb']:.0f} "
                  f"MiB (VmHWM, with the memory-mapped file), anonymous peak "
                  f"{r['anon_peak_mb']:.0f} MiB, {r['frames_per_s']:.1f} frames/s", flush=True)
    short, long_ = results[args.frames // 10], results[args.frames]
    print(f"\nbody={args.body} chunk_frames={config.read.chunk_frames}")
    print(f"peak worker memory, {args.frames} frames: {long_['peak_mb']:.0f} MiB "
          f"({long_['peak_mb'] - long_['idle_mb']:.0f} MiB above the idle worker)")
    print(f"anonymous peak (what the worker holds), {args.frames} frames: "
          f"{long_['anon_peak_mb']:.0f} MiB")
    print(f"ratio peak({args.frames}) / peak({args.frames // 10}) = "
          f"{long_['peak_mb'] / short['peak_mb']:.2f} (VmHWM), "
          f"{long_['anon_peak_mb'] / short['anon_peak_mb']:.2f} (anonymous)")
    raw = args.frames * batch_synth.SHAPE[0] * batch_synth.SHAPE[1] / 2**20
    print(f"the recording itself is {raw:.0f} MiB of uint8 frames")



if __name__ == "__main__":
    main()
