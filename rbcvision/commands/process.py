"""``rbcvision process VIDEO --out DIR``: the main job on one recording."""


def add_arguments(p):
    # the formats are named by the readers (rbcvision.reading.describe_formats), which
    # `--help` does not import: it stays free of numpy and FFmpeg
    p.add_argument("video", help="the recording: a video file, a TIFF stack or a folder of "
                   "images (a missing or unreadable one lists the formats)")
    p.add_argument("--out", required=True, help="folder for the output tables")
    p.add_argument("--um-per-px", type=float, default=None, help="pixel size in micrometres")
    p.add_argument("--fps", type=float, default=None, help="frame rate in frames per second")
    p.add_argument("--config", default=None, help="TOML file, one table per stage")
    p.add_argument("--format", choices=("parquet", "csv"), default="parquet",
                   help="table format (default parquet)")
    p.add_argument("--viscosity-mpas", type=float, default=None,
                   help="suspending-medium viscosity, for the capillary number")
    p.add_argument("--overlay", action="store_true",
                   help="also write an annotated video/PNG strip of what was measured")


def run(args):
    import logging
    import math
    from pathlib import Path

    from ..config import PipelineConfig
    from ..errors import RbcVisionError
    from ..pipeline import process_video, resolve_calibration
    from ..reading import describe_formats

    log = logging.getLogger("rbcvision.process")
    video = Path(args.video)
    if not video.exists():
        raise RbcVisionError(f"no such recording: {video}; give {describe_formats()}")
    if args.viscosity_mpas is not None and not (
            math.isfinite(args.viscosity_mpas) and args.viscosity_mpas > 0):
        raise RbcVisionError(f"--viscosity-mpas must be a positive number, got "
                             f"{args.viscosity_mpas}")
    config = PipelineConfig.from_toml(args.config) if args.config else PipelineConfig()
    # (tifffile's own log lines about a damaged file are filtered by the reader)
    calibration = resolve_calibration(video, um_per_px=args.um_per_px, fps=args.fps)
    result = process_video(video, calibration=calibration, config=config,
                           viscosity_mPas=args.viscosity_mpas,
                           progress=not getattr(args, "quiet", False))
    out = result.write(args.out, fmt=args.format, overlay=args.overlay)
    s = result.summary
    for note in s["notes"]:
        log.info("note: %s", note)
    v = s["mean_velocity_um_s"]
    speed = (f"mean velocity {v:.0f} um/s" if v is not None and math.isfinite(v)
             else f"mean velocity {s['mean_velocity_px_frame']:.2f} px/frame")
    print(f"{s['frames_read']} frames ({s['frames_skipped']} without cells): "
          f"{s['n_cells']} cells, {s['n_tracks']} tracks, {s['n_clusters']} cluster "
          f"observations, {speed}; results in {out}")
    return 0
