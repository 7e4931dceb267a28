"""``rbcvision batch MANIFEST --out DIR``: many recordings on dask.distributed."""


def add_arguments(p):
    p.add_argument("manifest", help="CSV: path, um_per_px, fps[, solution, dp_mbar, ...]")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--scheduler", default=None,
                   help="address (tcp://host:8786) or scheduler file (.json) of an existing "
                   "dask scheduler; 'sync' runs here without dask (default: a LocalCluster)")
    p.add_argument("--workers", type=int, default=None,
                   help="LocalCluster worker processes, one thread each (default: one per core)")
    p.add_argument("--config", default=None, help="TOML pipeline config for every recording")
    p.add_argument("--format", choices=("parquet", "csv"), default="parquet",
                   help="table format of every recording's outputs (default parquet)")
    p.add_argument("--retries", type=int, default=2,
                   help="extra attempts of a recording after an unexpected error (default 2)")
    p.add_argument("--split-frames", type=int, default=None, metavar="N",
                   help="run recordings longer than 1.5 N frames as chunks of about N frames "
                   "on several workers, tracks stitched across chunk borders (default: off)")
    p.add_argument("--chunk-overlap", type=int, default=16, metavar="FRAMES",
                   help="frames each chunk reads into its neighbours, to stitch (default 16)")


def run(args):
    import contextlib
    import logging
    import sys

    from ..batch import BatchParams, run_batch
    from ..batch.tasks import import_distributed
    from ..errors import RbcVisionError

    if args.workers is not None and args.workers < 1:
        raise RbcVisionError(f"--workers must be at least 1, got {args.workers}")
    if args.verbose < 2:  # dask's INFO lines (workers starting, closing) drown ours
        with contextlib.suppress(RbcVisionError):  # its import sets its loggers' levels
            import_distributed()
        logging.getLogger("distributed").setLevel(logging.WARNING)
    params = BatchParams(retries=args.retries, fmt=args.format, split_frames=args.split_frames,
                         chunk_overlap=args.chunk_overlap)
    # run_batch reads the manifest and the config before any cluster starts.
    report = run_batch(args.manifest, args.out, config=args.config, params=params,
                       scheduler=args.scheduler, workers=args.workers, progress=not args.quiet)
    c = report.record["counts"]
    print(f"{c['recordings']} recordings: {c['done']} done, {c['skipped']} already done, "
          f"{c['failed']} failed; {report.record['frames_per_s']:.1f} frames/s; "
          f"results in {report.out_dir}")
    if c["failed"]:
        print(f"rbcvision batch: {c['failed']} recording(s) failed, reasons in "
              f"{report.out_dir / 'failures.csv'}", file=sys.stderr)
        return 1
    return 0
