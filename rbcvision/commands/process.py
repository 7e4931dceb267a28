"""``rbcvision process VIDEO --out DIR``: the main job on one recording."""


def add_arguments(p):
    from ..reading.formats import format_phrase  # a plain table: no numpy at --help time

    p.add_argument("video", help=f"the recording: {format_phrase()}; a Photron recording by "
                   "its .cih/.cihx header or its .mraw (a missing or unreadable one lists the "
                   "formats)")
    p.add_argument("--out", required=True, help="folder for the output tables")
    p.add_argument("--um-per-px", type=float, default=None, help="pixel size in micrometres")
    p.add_argument("--fps", type=float, default=None, help="frame rate in frames per second")
    p.add_argument("--config", default=None, help="TOML file, one table per stage")
    p.add_argument("--format", choices=("parquet", "csv"), default="parquet",
                   help="table format (default parquet)")
    p.add_argument("--viscosity-mpas", type=float, default=None,
                   help="suspending-medium viscosity, for the capillary number")
    p.add_argument("--jobs", type=int, default=None, metavar="N",
                   help="cores the run may use: 1 serial, 2 or more in parallel, 0 automatic "
                   "(default: the config's [run] jobs, 0)")
    frames = p.add_argument_group("frames to process (default all)")
    frames.add_argument("--first-frame", type=int, default=None, metavar="N",
                        help="first frame to process, 0-based ([read] first_frame)")
    frames.add_argument("--last-frame", type=int, default=None, metavar="N",
                        help="frame to stop before ([read] last_frame)")
    frames.add_argument("--step", type=int, default=None, metavar="K",
                        help="process every K-th frame ([read] step)")
    where = p.add_argument_group("part of the frame to measure (default all)")
    where.add_argument("--roi", default=None, metavar="X0,Y0,X1,Y1",
                       help="measure only columns X0..X1-1 and rows Y0..Y1-1 (pixels; "
                       "[view] roi); positions stay in the whole frame's coordinates")
    where.add_argument("--mask", default=None, metavar="IMAGE",
                       help="an image of the frame's size: measure only where it is non-zero "
                       "([view] mask)")
    look = p.add_argument_group("pictures to check the result by eye")
    look.add_argument("--overlay", action="store_true",
                      help="write overlay.png: annotated frames one under the other (outlines "
                      "coloured by cluster kind, track ids, shape letters, channel axis, "
                      "legend)")
    look.add_argument("--overlay-frames", default=None, metavar="START:STOP:STEP",
                      help="the frames to draw in overlay.png/overlay.mp4 (input indices, "
                      "Python slice rules, e.g. 0:3000:500); default: 6 of the first 60 "
                      "frames with cells (PNG), those 60 (video)")
    look.add_argument("--overlay-video", action="store_true",
                      help="write overlay.mp4: the same annotation as an H.264 video")
    look.add_argument("--quicklook", action="store_true",
                      help="write quicklook.png: velocity, span-wise offset, cluster sizes, "
                      "gaps, cells per frame and shapes of this recording")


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
    config = _frame_range(config, args)
    config = _view(config, args)
    # (tifffile's own log lines about a damaged file are filtered by the reader)
    calibration = resolve_calibration(video, um_per_px=args.um_per_px, fps=args.fps)
    outline_frames = _overlay_frames(video, config, args.overlay_frames)
    result = process_video(video, calibration=calibration, config=config,
                           viscosity_mPas=args.viscosity_mpas,
                           progress=not getattr(args, "quiet", False),
                           outline_frames=outline_frames, jobs=args.jobs)
    out = result.write(args.out, fmt=args.format, overlay=args.overlay,
                       overlay_frames=outline_frames, overlay_video=args.overlay_video,
                       quicklook=args.quicklook)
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


def _frame_range(config, args):
    """The config with the command line's frame range (which wins over the file's)."""
    import dataclasses

    given = {k: v for k, v in (("first_frame", args.first_frame),
                               ("last_frame", args.last_frame), ("step", args.step))
             if v is not None}
    return config.replace(read=dataclasses.replace(config.read, **given)) if given else config


def frame_slice(text: str, n_frames: int):
    """Frame indices (an int array) of a ``START:STOP:STEP`` range of ``n_frames``
    frames (Python slice rules; parts optional), as ``--overlay-frames`` takes it.

    >>> frame_slice("10:20:5", 100), frame_slice("::40", 100), frame_slice("-2:", 100)
    (array([10, 15]), array([ 0, 40, 80]), array([98, 99]))
    """
    import numpy as np

    from ..errors import RbcVisionError

    parts = str(text).split(":")
    if len(parts) > 3 or len(parts) < 2:
        raise RbcVisionError(f"frame range {text!r}: expected START:STOP[:STEP], e.g. 0:300:50")
    try:
        values = [int(p) if p.strip() else None for p in parts]
    except ValueError:
        raise RbcVisionError(f"frame range {text!r}: START, STOP and STEP must be "
                             "whole numbers") from None
    if len(values) == 3 and values[2] is not None and values[2] <= 0:
        raise RbcVisionError(f"frame range {text!r}: STEP must be positive")
    return np.arange(n_frames)[slice(*values)]


def _overlay_frames(video, config, text):
    """Input indices of ``--overlay-frames`` among the frames processed, or None."""
    import numpy as np

    from ..errors import RbcVisionError
    from ..reading import open_recording

    if text is None:
        return None
    with open_recording(video, params=config.read) as rec:
        processed = rec.frame_indices
        wanted = frame_slice(text, rec.n_frames)
    frames = np.intersect1d(wanted, processed)
    if not len(frames):
        raise RbcVisionError(f"--overlay-frames {text}: none of these frames is processed "
                             f"(frames {processed[0]}..{processed[-1]} step "
                             f"{config.read.step} of {rec.n_frames})")
    return frames


def _view(config, args):
    """The config with the command line's region of interest and mask."""
    import dataclasses

    from ..view import parse_roi

    given = {}
    if args.roi is not None:
        given["roi"] = parse_roi(args.roi)
    if args.mask is not None:
        given["mask"] = args.mask
    return config.replace(view=dataclasses.replace(config.view, **given)) if given else config
