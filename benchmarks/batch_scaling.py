"""Batch throughput against the number of workers on this machine (issue 7).

Runs the same small study (``--recordings`` x ``--frames``) with 1 and 2
single-threaded workers, ``--repeats`` times each, on a LocalCluster started
once per worker count (its start-up is reported apart). Prints the median
throughput in frames/s, the speed-up against 1 worker measured in the same
process, and an estimate for a 1,000-recording study on a cluster.

    python benchmarks/batch_scaling.py [--body pipeline] [--recordings 8]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import cloudpickle

sys.path.insert(0, str(Path(__file__).parent))
import batch_synth

from rbcvision.batch import open_client, process_recording, run_batch

cloudpickle.register_pickle_by_value(batch_synth)


def run(manifest: Path, out: Path, body, workers: int, repeats: int) -> dict:
    t0 = time.perf_counter()
    with open_client(workers=workers) as client:
        startup = time.perf_counter() - t0
        walls, per_rec, frames = [], [], 0
        for r in range(repeats):
            t0 = time.perf_counter()
            report = run_batch(manifest, out / f"w{workers}-r{r}", client=client,
                               process_one=body)
            walls.append(time.perf_counter() - t0)
            if not report.failures.empty:
                raise SystemExit(f"failed: {report.failures['reason'].iloc[0]}")
            frames = report.record["frames_processed"]
            per_rec += [x["frames_per_s"] for x in report.record["recordings"]]
    wall = statistics.median(walls)
    return {"workers": workers, "startup_s": startup, "wall_s": wall,
            "frames_per_s": frames / wall, "per_worker_frames_per_s": statistics.median(per_rec)}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--body", choices=("pipeline", "stats"), default="pipeline")
    ap.add_argument("--recordings", type=int, default=8)
    ap.add_argument("--frames", type=int, default=400)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--shape", default="96x480", help="frame size HxW in pixels")
    ap.add_argument("--max-workers", type=int, default=2)
    ap.add_argument("--study-recordings", type=int, default=1000)
    ap.add_argument("--study-frames", type=int, default=3000,
                    help="frames per recording of the study to estimate")
    ap.add_argument("--cluster-workers", type=int, default=64,
                    help="single-threaded workers (cores) of the cluster to estimate")
    ap.add_argument("--figure", default="benchmarks/out/batch_scaling.png",
                    help="where to draw throughput against workers")
    args = ap.parse_args(argv)
    body = process_recording if args.body == "pipeline" else batch_synth.frame_stats
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        shape = tuple(int(v) for v in args.shape.lower().split("x"))
        recs = [batch_synth.write_recording(tmp / "data" / f"rec{i:03d}.tif", args.frames,
                                            seed=i, shape=shape)
                for i in range(args.recordings)]
        manifest = batch_synth.write_manifest(tmp / "data", recs)
        rows = [run(manifest, tmp / "out", body, w, args.repeats)
                for w in range(1, args.max_workers + 1)]
    base = rows[0]["frames_per_s"]
    print(f"\nbody={args.body}: {args.recordings} recordings x {args.frames} frames "
          f"{shape}, median of {args.repeats}")
    print("workers  startup_s  wall_s  frames/s  speed-up  per-recording frames/s")
    for r in rows:
        print(f"{r['workers']:7d}  {r['startup_s']:9.1f}  {r['wall_s']:6.2f}  "
              f"{r['frames_per_s']:8.1f}  {r['frames_per_s'] / base:8.2f}  "
              f"{r['per_worker_frames_per_s']:10.1f}")
    eff = rows[-1]["frames_per_s"] / base / len(rows)
    per_worker = rows[0]["per_worker_frames_per_s"]
    total = args.study_recordings * args.study_frames
    hours = total / (per_worker * args.cluster_workers * min(eff, 1.0)) / 3600
    print(f"\nparallel efficiency at {len(rows)} workers: {eff:.2f}")
    per_recording_min = args.study_frames / per_worker / 60
    print(f"estimate: {args.study_recordings} recordings x {args.study_frames} frames on "
          f"{args.cluster_workers} workers at {per_worker:.0f} frames/s each "
          f"({per_recording_min:.1f} min per recording) and efficiency {min(eff, 1.0):.2f}: "
          f"{hours:.2f} h")
    plot(rows, Path(args.figure), title=f"{args.recordings} recordings x {args.frames} "
         f"frames {shape[0]}x{shape[1]} px ({args.body})")
    print(f"figure: {args.figure}")


def plot(rows: list[dict], path: Path, *, title: str) -> None:
    """Throughput against workers, with the ideal linear scaling for reference."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    w = [r["workers"] for r in rows]
    fps = [r["frames_per_s"] for r in rows]
    fig, ax = plt.subplots(figsize=(4.5, 3.4), constrained_layout=True)
    ax.plot(w, fps, "o-", label="measured (median)")
    ax.plot(w, [fps[0] * k for k in w], "k--", lw=0.8, label="linear from 1 worker")
    ax.set_xticks(w)
    ax.set_xlabel("dask workers (1 thread each)")
    ax.set_ylabel("throughput (frames/s)")
    ax.set_title(title, fontsize=8)
    ax.legend(fontsize=8)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=130)


if __name__ == "__main__":
    main()
