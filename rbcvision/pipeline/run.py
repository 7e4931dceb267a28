"""The stage order: from a recording to the output tables.

::

    reading -> background -> channel -> [per chunk: foreground -> empty-frame test
    -> detect (segment + measure)]  (work.py, on whichever core: executor.py)
    -> [in order: flow (first chunks) -> orient channels and detections
    -> clusters per frame -> link] -> clusters over tracks -> public tables

Frames are streamed in chunks sized to a fixed memory budget, so peak memory
does not grow with the video's length (only the tables do). The flow is
measured on the first chunks; their detections wait (with their outlines) until
the channels are oriented, after which each chunk is reduced to table rows and
its outlines are dropped. The chunks' work runs on the cores the executor finds
(:mod:`rbcvision.pipeline.executor`) while this thread adds the flow, clusters
and links the chunks in order (the results are those of a serial run).
Everything inside is in pixels and frames; :mod:`rbcvision.pipeline.tables`
converts to physical units with the one :class:`~rbcvision.calibration.Calibration`.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import time
import warnings
from collections import deque
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from ..calibration import Calibration
from ..errors import RbcVisionError, RecordingNote
from ..segment.empty import EmptyFrameTest
from . import diagnostics, executor
from .calibration import resolve_calibration
from .result import OUTPUT_FILES, ProcessResult  # noqa: F401  (re-exported)
from .tables import public_cells, public_clusters, public_pairs, public_tracks
from .work import ChunkContext, chunk_work, touches_border

if TYPE_CHECKING:
    pass

# Foreground bytes per chunk (float32); bounds memory whatever the frame size.
_CHUNK_BYTES = 48 * 2**20
# The flow is finalised after this many frames at most, even if not every channel
# has all its pairs, so that buffered detections stay bounded.
_FLOW_MAX_FRAMES = 1024
# Detections with outlines kept for the overlay (without ``outline_frames``).
_OVERLAY_FRAMES = 60
def process_video(path, *, calibration: Calibration | None = None, config=None,
                  viscosity_mPas: float | None = None, progress: bool = False,
                  threads: bool = True, processes: bool | None = None,
                  outline_frames=None, jobs: int | None = None) -> ProcessResult:
    """Run every stage on one recording and return its tables.

    Parameters
    ----------
    path : str or Path
        AVI/MP4, multi-page TIFF or a folder of PNG/TIFF frames.
    calibration : Calibration, optional
        Pixel size and frame rate; default
        :func:`~rbcvision.pipeline.calibration.resolve_calibration` (sidecar, then
        file metadata). Without a pixel size the ``_um`` columns are NaN.
    config : PipelineConfig, optional
        Parameters of every stage (default: the documented defaults).
    viscosity_mPas : float, optional
        Viscosity of the suspending medium, for the capillary number.
    progress : bool
        Show a tqdm bar over the frames (the CLI turns it on).
    threads : bool
        Decode in a reader thread and compute chunks (foreground, empty test,
        detections) in a pool of worker threads, one per core up to two, while
        this thread clusters them (same results as a serial run). Turn off where
        other processes already use every core, e.g. one batch worker per core.
    processes : bool, optional
        With ``threads``, compute chunks also in a second, forked worker
        process (the detection holds the GIL, so threads cannot share it out);
        same results. ``None`` (default): when there are two cores, at least
        300 frames, no other thread in this process
        (forking then is safe) and the other core was idle while the
        background was estimated; with the machine busy (other sessions'
        jobs: Linux shares the CPU per session, so a second process of ours
        only splits our share) the chunks are computed serially instead,
        which is then faster (summary ``parallel``). ``True``: whenever possible, with a warning
        where it is not (no 'fork' on the platform, other threads running, a
        daemonic process), falling back to threads. ``False``: threads only.
        Ignored without ``threads`` (batch workers must never fork).
    outline_frames : array of int, optional
        Frames (input indices) whose detections keep their outlines in the result
        (``ProcessResult.detections``, for overlays); default the first 60 frames
        with cells. Outlines cost memory: ask for the frames to draw.
    jobs : int, optional
        Cores the run may use, at most those this process may run on: 1 computes
        every chunk in this thread (as ``threads=False``); 2 or more in parallel
        whatever the machine's load (a forked worker process unless ``processes``
        is False or forking is unsafe, else worker threads); 0 automatic, as
        ``processes`` describes. None (default): the config's ``[run] jobs``.
        Ignored without ``threads``. Same results whatever the value.

    Returns
    -------
    ProcessResult
    """
    config, jobs = _validate(config, viscosity_mPas, processes, jobs)
    if calibration is not None and calibration.source == "none" and (
            calibration.spatial or calibration.temporal):
        calibration = dataclasses.replace(calibration, source="api")   # given by the caller
    with _notes_of_warnings() as notes:
        return _process(Path(path), calibration, config, viscosity_mPas, notes,
                        threads=threads, processes=processes, progress=progress,
                        outline_frames=outline_frames, jobs=jobs)


def _process(path: Path, calibration, config, viscosity_mPas, notes: list, *, threads,
             processes, progress, outline_frames, jobs) -> ProcessResult:
    """The body of :func:`process_video` on validated arguments; ``notes`` collects
    the summary's notes."""
    from ..background import estimate_background
    from ..channel import find_channels
    from ..quality import image_notes, image_quality, track_notes
    from ..reading import open_recording
    from ..segment.optics import optics_of_recording
    from ..view import CroppedRecording, make_view, neutralise_outside

    timer = _Timer()
    t = time.perf_counter()
    with open_recording(path, params=config.read) as whole:
        view = make_view(config.view, whole.shape)
        rec = whole if view is None else CroppedRecording(whole, view)
        n_input, shape, bit_depth = rec.n_frames, whole.shape, rec.bit_depth
        if calibration is None:
            calibration = resolve_calibration(path, metadata=rec.metadata_calibration)
        t = timer.lap("open", t)
        probe = executor.CpuProbe()   # how busy the machine is while we use one core
        background = estimate_background(rec, params=config.background)
        if view is not None and view.mask is not None:
            neutralise_outside(background, view.mask)
        t = timer.lap("background", t)
        found = find_channels(background, params=config.channel)
        t = timer.lap("channels", t)
        optics = optics_of_recording(rec, background, config.segment.optics,
                                     None if view is None else view.mask)
        timer.lap("optics", t)
        col = _stream(path, rec, background, found, calibration, config, timer, notes,
                      threads=threads, processes=processes, idle_cores=probe.idle_cores(),
                      progress=progress, outline_frames=outline_frames,
                      mask=None if view is None else view.mask, jobs=jobs, optics=optics)
        info = diagnostics.RecordingInfo(path, n_input, shape, bit_depth, rec.truncated_at)
    diagnostics.warn_truncation(info, col.frames_read)
    linked, pairs_px, clusters_px, tracks_px, t = _link_and_cluster(col, config, notes, timer)
    channels = list(col.channels)
    if view is not None:   # positions back in the whole frame's coordinates
        linked, channels = view.to_frame(linked, channels)
    notes += track_notes(tracks_px, params=config.quality)
    fragments = _fragments(linked)
    if fragments.warning:
        warnings.warn(fragments.warning, RecordingNote, stacklevel=2)
    quality = image_quality(col.detect_stats, background.noise, calibration.um_per_px)
    notes += image_notes(quality, contrast_cells=col.detect_stats.get("contrast_cells", 0),
                         frames_read=col.frames_read, params=config.quality)
    t = timer.lap("clusters", t)

    if col.field is not None:
        from ..motion import motion_notes

        notes += motion_notes(col.field)
    diagnostics.warn_calibration(calibration)
    cells = public_cells(linked, calibration)
    pairs = public_pairs(pairs_px, calibration, linked)
    clusters = public_clusters(clusters_px, calibration)
    tracks = public_tracks(tracks_px, calibration)
    timer.lap("tables", t)
    summary = diagnostics.summary(
        info=info, calibration=calibration, cells=cells, clusters=clusters, tracks=tracks,
        viscosity_mPas=viscosity_mPas, frames_read=col.frames_read, skipped=col.skipped,
        channels=channels, flipped=col.flipped, flow=col.flow, timings=timer.timings,
        work_s=col.work_s, parallel=col.parallel, quality=quality, notes=notes,
        config=config)
    summary["fragments"] = fragments.to_dict()
    # as detect_cells used them: its inset in um where the pixel size is known
    summary["optics"] = dataclasses.replace(
        optics, um_per_px=calibration.um_per_px or math.nan).to_dict()
    summary["view"] = (None if view is None else
                       {"box": list(view.box), "masked": view.mask is not None})
    if col.field is not None:
        summary["motion"] = col.field.to_dict()
    overlay = _concat(col.overlay_parts) if col.overlay_parts else pd.DataFrame()
    if len(overlay):
        cols = ["particle", "cluster", "cluster_n"]
        overlay = overlay.drop(columns=cols, errors="ignore").join(linked[cols])
        if view is not None:
            overlay, _ = view.to_frame(overlay, [])
    return ProcessResult(cells, pairs, clusters, tracks, summary, channels, overlay,
                         config.read)


@contextlib.contextmanager
def _notes_of_warnings():
    """Collect, in order, every :class:`~rbcvision.errors.RecordingNote` warned inside
    (by any stage, or re-raised from a worker process) as a note of the summary; each
    is still shown as a warning. Always shown: every recording's notes matter, also
    when the same line warned for an earlier recording of this process."""
    notes: list[str] = []
    with warnings.catch_warnings():
        warnings.simplefilter("always", RecordingNote)
        shown = warnings.showwarning

        def show(message, category, filename, lineno, file=None, line=None):
            if issubclass(category, RecordingNote):
                notes.append(str(message))
            shown(message, category, filename, lineno, file, line)

        warnings.showwarning = show
        yield notes


def _fragments(linked: pd.DataFrame):
    """Signs that cells were detected in parts (:mod:`rbcvision.fragments`)."""
    from ..fragments import check_fragments

    edge = linked["edge"].to_numpy(bool) if "edge" in linked else None
    return check_fragments(linked["frame"], linked["x"], linked["y"], linked["area"],
                           linked["particle"], edge=edge)


def _validate(config, viscosity_mPas, processes, jobs):
    """The config (defaults if None) and the cores to use, checked with the other
    arguments."""
    from ..config import PipelineConfig, RunParams

    config = config or PipelineConfig()
    if not isinstance(config, PipelineConfig):
        raise RbcVisionError(f"config must be a PipelineConfig, got {type(config).__name__}")
    if viscosity_mPas is not None and not (math.isfinite(viscosity_mPas) and viscosity_mPas > 0):
        raise RbcVisionError(f"viscosity must be a positive number of mPa s, got "
                             f"{viscosity_mPas!r}")
    if processes not in (None, True, False):
        raise RbcVisionError(f"processes must be True, False or None (auto), got "
                             f"{processes!r}")
    if jobs is None:
        jobs = config.run.jobs
    else:   # the [run] table's check, with the argument's name
        try:
            RunParams(jobs=jobs)
        except RbcVisionError:
            raise RbcVisionError(f"jobs must be a whole number of cores >= 0 (0: automatic),"
                                 f" got {jobs!r}") from None
    if jobs == 1 and processes:
        raise RbcVisionError("processes=True needs a second core: give jobs >= 2 or 0")
    return config, jobs


class _Timer:
    """Seconds per stage on the collecting thread (summary ``timings_s``)."""

    def __init__(self):
        self.timings: dict[str, float] = {}

    def lap(self, stage: str, t0: float) -> float:
        """Add the time since ``t0`` to ``stage``; return now."""
        now = time.perf_counter()
        self.timings[stage] = self.timings.get(stage, 0.0) + now - t0
        return now

    def add(self, stage: str, seconds: float) -> None:
        self.timings[stage] = self.timings.get(stage, 0.0) + seconds


def _stream(path: Path, rec, background, found: list, calibration: Calibration, config,
            timer: _Timer, notes: list, *, threads: bool, processes: bool | None,
            idle_cores: float | None, progress: bool, outline_frames=None,
            mask=None, jobs: int = 0, optics=None) -> _Collector:
    """Every chunk through the work and, in order, through flow, clusters and linking."""
    from ..flow import FlowEstimator

    h, w = rec.shape
    chunk = int(max(4, min(config.read.chunk_frames, _CHUNK_BYTES // (4 * h * w))))
    flow_est = FlowEstimator(found, (h, w), max_fraction=config.flow.max_fraction,
                             max_pairs=config.flow.pairs)
    context = ChunkContext(background, found, config.segment, config.measure,
                           calibration.um_per_px, EmptyFrameTest(found, (h, w), config.segment),
                           mask, optics)
    t = time.perf_counter()
    ex = executor.ChunkExecutor(chunk_work, context, threads=threads, processes=processes,
                                n_frames=len(rec.frame_indices), slot_bytes=chunk * h * w * 8,
                                idle_cores=idle_cores, jobs=jobs)
    col = _Collector(found, (h, w), flow_est, config, calibration, timer, notes,
                     threaded=ex.mode != "serial", parallel=ex.parallel,
                     outline_frames=outline_frames, noise=background.noise)
    t = timer.lap("process_start", t) if ex.mode == "process" else t
    bar = _progress_bar(len(rec.frame_indices)) if progress else None
    # "read" and "detect" time only this thread's waits for the reader and the workers.
    jobs: deque = deque()
    ok = False
    source = None
    try:
        source = rec.iter_chunks(chunk, prefetch=ex.prefetch)
        chunks = executor.split_tail(source, len(rec.frame_indices), chunk, rec.params.step)
        for start, frames in chunks:
            t = timer.lap("read", t)
            index = start + rec.params.step * np.arange(len(frames))
            # the flow needs the foreground only until it is final (decided in order
            # at collection; a chunk sent before then keeps it just in case)
            jobs.append(ex.submit(frames, index, keep_fg=col.channels is None))
            del frames
            while len(jobs) > ex.depth:
                t = col.collect(jobs.popleft(), t, bar)
        while jobs:
            t = col.collect(jobs.popleft(), t, bar)
        ok = True
    finally:
        if source is not None:
            # joins the reader thread now: an exception's traceback would keep
            # the generator, and the thread, alive for as long as it is held
            source.close()
        ex.close(abort=not ok)
        if ex.mode == "process":
            col.work_s["chunks_in_process"] = ex.chunks_in_process
    if bar is not None:
        bar.close()
    if col.channels is None:
        col.finalise_flow()
        t = timer.lap("flow", t)
    timer.lap("clusters", t)
    col.flush()
    if col.frames_read == 0:
        raise RbcVisionError(f"{path}: no frame could be read")
    # Frames without cells: dropped by the cheap test, or found empty by the segmenter.
    col.skipped["empty_frames"] = (col.skipped["cheap_test"]
                                   + int(col.detect_stats.get("empty_frames", 0)))
    return col


class _Collector:
    """The chunks' results in order: flow until final, then orient, cluster and link.

    Detections wait (with their outlines) until the flow is final and the
    channels are oriented; each chunk is then clustered frame by frame, fed to
    the streaming linker and reduced to table rows.
    """

    def __init__(self, found: list, shape, flow_est, config, calibration: Calibration,
                 timer: _Timer, notes: list, *, threaded: bool, parallel: dict,
                 outline_frames=None, noise: float | None = None):
        self.found, self.shape, self.flow_est = found, shape, flow_est
        self.config, self.calibration, self.timer, self.notes = config, calibration, timer, notes
        self.threaded, self.parallel = threaded, parallel
        self.channels: list | None = None     # oriented, once the flow is final
        self.flow: dict = {}
        self.flipped: set = set()
        # no channel found (a chamber): a 2D velocity field predicts the linking
        self.motion = None                    # MotionEstimator, from the first cells on
        self.background_noise = noise
        self.field = None                     # VelocityField, once final
        self.pending: list[pd.DataFrame] = []
        self.linker = None                    # TrackLinker, from the first flush on
        self.parts: dict[str, list] = {"cells": [], "pairs": [], "clusters": []}
        self.overlay_parts: list[pd.DataFrame] = []
        self.outline_frames = (None if outline_frames is None
                               else np.unique(np.asarray(outline_frames, np.int64)))
        self.frames_read = 0
        self.next_row = 0
        self.detect_stats: dict = {}
        self.work_s: dict[str, float] = {}    # per-chunk work, on whichever thread
        self.skipped = {"empty_frames": 0, "single_cell_pairs": 0, "cheap_test": 0}

    def collect(self, job, t: float, bar=None) -> float:
        """Wait for a chunk's results, then add its flow, number, buffer and flush them."""
        res = executor.ChunkExecutor.result(job)
        t = self.timer.lap("detect", t)
        for key, v in res.work_s.items():   # work done, on whichever thread
            self.work_s[key] = self.work_s.get(key, 0.0) + v
        if not self.threaded:   # serial: the waits are the work
            self.timer.timings["detect"] -= res.work_s["foreground"] + res.work_s["empty_test"]
            for key in ("foreground", "empty_test"):
                self.timer.add(key, res.work_s[key])
        index = res.index
        self.frames_read += len(index)
        if self.channels is None:
            self.flow_est.add(res.fg, index)
            if not self.found:
                self._add_motion(res)
            t = self.timer.lap("flow", t)
        res.fg = None
        self.skipped["cheap_test"] += int(len(res.keep) - res.keep.sum())
        for key, v in res.stats.items():
            self.detect_stats[key] = self.detect_stats.get(key, 0) + v
        det = res.det
        if len(det):
            det["frame"] = index[res.keep][det["frame"].to_numpy(np.int64)]
        det.index = pd.RangeIndex(self.next_row, self.next_row + len(det))
        self.next_row += len(det)
        self.pending.append(det)
        if self.channels is None and ((self.flow_est.full and self._motion_full)
                                      or self.frames_read >= _FLOW_MAX_FRAMES):
            self.finalise_flow()
            t = self.timer.lap("flow", t)
        if self.channels is not None:
            self.timer.lap("clusters", t)
            self.flush()
            t = time.perf_counter()
        if bar is not None:
            bar.update(len(index))
        return t

    @property
    def _motion_full(self) -> bool:
        """Channels, or the velocity field has all its frame pairs."""
        return bool(self.found) or (self.motion is not None and self.motion.full)

    def _add_motion(self, res) -> None:
        """A chamber: add the chunk's foreground to the velocity field (its tiles sized
        from the first cells detected)."""
        from ..link_chamber import cell_size
        from ..motion import MotionEstimator

        if self.motion is None:
            size = cell_size(res.det) if len(res.det) else math.nan
            if not math.isfinite(size):
                return
            self.motion = MotionEstimator(self.shape, size, params=self.config.motion,
                                          noise=self.background_noise)
        self.motion.add(res.fg, res.index)

    def finalise_flow(self):
        """The flow from the frames so far; orient the channels with it."""
        from ..flow import orient_channels
        from ..motion import VelocityField
        from ..quality import flow_notes

        if not self.found:
            self.field = (self.motion.result() if self.motion is not None
                          else VelocityField.uniform(0.0, 0.0))
            self.motion = None
        self.channels, self.flow, self.flipped = orient_channels(self.found,
                                                                 self.flow_est.result())
        self.notes += flow_notes(self.channels, self.flow, params=self.config.quality,
                                 max_fraction=self.config.flow.max_fraction)
        self.flow_est = None

    def flush(self):
        """Orient, cluster, link and shrink the buffered detections (drop outlines);
        timed as ``clusters`` and ``link`` (the linker as each chunk comes)."""
        from ..clusters import find_clusters
        from ..flow import orient_detections
        from ..link import TrackLinker
        from ..link_chamber import ChamberLinker, cell_size

        t = time.perf_counter()
        if self.linker is None and self.pending:
            # the search ranges come from the cells seen until the flow was final
            ref = _concat([d[["channel", "x", "y", "length", "width", "area"]]
                           for d in self.pending])
            size = cell_size(ref) if self.field is not None else math.nan
            if math.isfinite(size):   # a chamber: the velocity field predicts
                self.linker = ChamberLinker(self.field, size, params=self.config.chamber)
            else:
                self.linker = TrackLinker(self.channels, self.flow, params=self.config.link,
                                          reference=ref)
        for det in self.pending:
            det = orient_detections(det, self.channels, self.flipped)
            det["edge"] = touches_border(det, self.shape)
            self._keep_outlines(det)
            if self.channels:
                cells, pairs, clusters = find_clusters(det, self.channels,
                                                       params=self.config.clusters,
                                                       calibration=self.calibration)
                self.skipped["single_cell_pairs"] += int((clusters["n"] == 1).sum())
            else:
                cells = det.assign(cluster=-1, cluster_n=-1)
                pairs = clusters = None
            cells = cells.drop(columns=["outline"], errors="ignore")
            t = self.timer.lap("clusters", t)
            # linked now, while the workers detect the next chunks (frames in order)
            self.linker.add(cells)
            t = self.timer.lap("link", t)
            self.parts["cells"].append(cells)
            if pairs is not None:
                self.parts["pairs"].append(pairs)
                self.parts["clusters"].append(clusters)
        self.pending = []


    def _keep_outlines(self, det: pd.DataFrame) -> None:
        """Keep the rows (with outlines) of the frames asked for, for the overlays."""
        if not len(det):
            return
        if self.outline_frames is not None:
            keep = np.isin(det["frame"].to_numpy(np.int64), self.outline_frames)
            if keep.any():
                self.overlay_parts.append(det[keep].copy())
            return
        kept = sum(p["frame"].nunique() for p in self.overlay_parts)
        if kept < _OVERLAY_FRAMES:
            take = np.unique(det["frame"])[:_OVERLAY_FRAMES - kept]
            self.overlay_parts.append(det[det["frame"].isin(take)].copy())


def _link_and_cluster(col: _Collector, config, notes: list, timer: _Timer):
    """The tracks of the linked cells, and the clusters followed over them (pixels)."""
    from ..clusters import empty_clusters, empty_pairs, track_clusters
    from ..link import link_tracks, summarize_tracks, with_tracks
    from ..link_chamber import add_planar_velocities

    t = time.perf_counter()
    cells = _concat(col.parts["cells"])
    if not col.channels:
        notes.append(diagnostics.no_channel_note())
    if col.linker is None:
        linked = link_tracks(cells, col.channels, col.flow, params=config.link)
    else:
        linked = with_tracks(cells, col.linker.particles(), col.channels,
                             window=config.link.cell_velocity_frames)
        notes += diagnostics.dense_frames_note(col.linker.dense_frames)
    t = timer.lap("link", t)
    pairs = _concat(col.parts["pairs"]) if col.parts["pairs"] else empty_pairs()
    clusters = (_concat(col.parts["clusters"]) if col.parts["clusters"]
                else empty_clusters())
    pairs, clusters = track_clusters(linked, pairs, clusters, params=config.clusters)
    tracks = summarize_tracks(linked)
    add_planar_velocities(linked, tracks)   # in the image plane, for every linked cell
    return linked, pairs, clusters, tracks, t


def _concat(parts: list) -> pd.DataFrame:
    """Row-wise concatenation that keeps the schema of empty parts."""
    parts = [p for p in parts if p is not None]
    nonempty = [p for p in parts if len(p)]
    if not nonempty:
        return parts[0].iloc[:0].copy() if parts else pd.DataFrame()
    return pd.concat(nonempty) if len(nonempty) > 1 else nonempty[0].copy()


def _progress_bar(total: int):
    from tqdm import tqdm

    return tqdm(total=total, unit="frame", desc="process", leave=False)
