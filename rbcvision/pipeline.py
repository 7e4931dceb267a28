"""Compose the stages: from a recording to the output tables.

::

    reading -> background -> channel -> [per chunk: foreground -> empty-frame test
    -> flow (first chunks) -> detect (segment + measure) -> clusters]
    -> orient channels with the flow -> link -> cluster tracks -> public tables

Frames are streamed in chunks sized to a fixed memory budget, so peak memory
does not grow with the video's length (only the tables do). The flow is
measured on the first chunks; their detections wait (with their outlines) until
the channels are oriented, after which each chunk is reduced to table rows and
its outlines are dropped. A reader thread decodes ahead, and a forked worker
process (or, for short videos and where forking is unsafe, two worker threads)
computes the foreground, empty test and detections of chunks while this process
computes others, adds the flow and clusters the chunks in order (the results
are those of a serial run). Everything inside is in pixels and frames;
:class:`ProcessResult` converts to physical units with the one
:class:`~rbcvision.calibration.Calibration`.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import mmap
import multiprocessing
import os
import signal
import threading
import time
import warnings
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
from numba import njit

from . import contracts
from .calibration import Calibration
from .errors import RbcVisionError
from .outputs import versions

log = logging.getLogger(__name__)

# Foreground bytes per chunk (float32); bounds memory whatever the frame size.
_CHUNK_BYTES = 48 * 2**20
# The frames of the last this-many chunks go in half-size chunks (in every mode, so
# that the tables do not depend on it): both cores then run out of work within a
# quarter chunk of each other instead of half a chunk (~0.2 s at 2.5 ms a frame).
_TAIL_CHUNKS = 2
# Auto mode computes chunks in parallel only if at least this much of a core was
# idle while the background was estimated (on one core): on a machine that other
# sessions keep busy, a second process or thread only splits our share of the CPU
# (measured: 110 frames/s in process mode against 177 serial at a load of 6).
_MIN_IDLE_CORES = 0.5
# Side of the blocks averaged by the cheap empty-frame test (px), and its
# threshold in block-noise sigmas (the max of ~10^4 noise blocks stays below 4.5).
_EMPTY_BLOCK = 4
_EMPTY_SIGMA = 7.0
# The flow is finalised after this many frames at most, even if not every channel
# has all its pairs, so that buffered detections stay bounded.
_FLOW_MAX_FRAMES = 1024
# Chunks decoded ahead by the reader thread (memory: this many chunks more).
_PREFETCH_CHUNKS = 1
# Worker threads computing whole chunks (foreground, empty test, detections) at
# once, one per core up to two; as many chunks are in flight (memory: a
# foreground chunk each).
_WORKERS = max(1, min(2, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
                      else (os.cpu_count() or 1)))
# Process mode (``process_video(processes=...)``): detect_cells holds the GIL, so
# a second thread gains nothing; a forked worker process computes chunks while
# this process computes others and collects. Auto mode only from this many
# frames (below, the fork and pickling are not worth it) ...
_PROCESS_MIN_FRAMES = 300
# ... and the worker gets a chunk while it has fewer than this many queued, else
# this process computes the chunk itself (keeps both cores busy, whichever is
# slower); chunks in flight beyond the one collected, this many + 1.
_PROCESS_QUEUE = 2
# Detections with outlines kept for the overlay.
_OVERLAY_FRAMES = 60


@dataclass
class _Chunk:
    """What the per-chunk work hands back to the collecting thread."""

    index: np.ndarray          # input frame index of each row of the chunk
    keep: np.ndarray           # rows that passed the cheap empty test
    det: pd.DataFrame          # their detections, ``frame`` = row among the kept
    stats: dict                # detect_cells' counters
    fg: np.ndarray | None      # the foreground, while the flow may need it
    work_s: dict               # seconds per stage


@dataclass
class ProcessResult:
    """The tables of one recording (public contract columns) and its summary.

    Attributes
    ----------
    cells, pairs, clusters, tracks : DataFrame
        The output tables (:mod:`rbcvision.contracts`), in physical units where
        the calibration allows, with ``_px`` twins.
    summary : dict
        What ``summary.json`` holds.
    channels : list of Channel
        The channels, oriented with the flow (``s`` increases downstream).
    detections : DataFrame
        The first frames' detections in pixels with their outlines (for overlays).
    """

    cells: pd.DataFrame
    pairs: pd.DataFrame
    clusters: pd.DataFrame
    tracks: pd.DataFrame
    summary: dict
    channels: list
    detections: pd.DataFrame = field(default_factory=pd.DataFrame, repr=False)
    read_params: object = field(default=None, repr=False)

    def write(self, out_dir, *, fmt: str = "parquet", overlay: bool = False) -> Path:
        """Write the four tables, ``summary.json`` and ``config.toml`` atomically.

        Parameters
        ----------
        out_dir : str or Path
            Output folder (created; files in it are replaced only once all are written).
        fmt : {"parquet", "csv"}
        overlay : bool
            Also write ``overlay.png``, an annotated strip of processed frames.

        Returns
        -------
        Path
            ``out_dir``.
        """
        from .outputs import AtomicDir, dumps_json, table_path, write_table

        if fmt not in ("parquet", "csv"):
            raise RbcVisionError(f"unknown table format {fmt!r}; expected 'parquet' or 'csv'")
        t0 = time.perf_counter()
        out_dir = Path(out_dir)
        with AtomicDir(out_dir) as stage:
            for name in contracts.TABLES:
                write_table(getattr(self, name), table_path(stage, name, fmt), fmt)
            if overlay:
                from .overlay import write_overlay

                write_overlay(self, stage / "overlay.png")
            summary = dict(self.summary)
            summary["timings_s"] = dict(summary.get("timings_s", {}),
                                        write=time.perf_counter() - t0)
            summary["outputs"] = {"format": fmt, "overlay": bool(overlay)}
            (stage / "config.toml").write_text(_config_toml(summary.get("config", {})))
            (stage / "summary.json").write_text(dumps_json(summary) + "\n")
        return out_dir


def resolve_calibration(path, *, um_per_px=None, fps=None, metadata=None) -> Calibration:
    """Calibration of a recording: flags > sidecar ``<stem>.json`` > file metadata > none.

    Each of ``um_per_px`` and ``fps`` is taken from the first source that has it.

    Parameters
    ----------
    path : str or Path
        The recording.
    um_per_px, fps : float, optional
        From the command line; zero or negative values are refused.
    metadata : Calibration, optional
        The file's own calibration if already read (else the file is opened).

    Returns
    -------
    Calibration
        ``source`` names where the numbers came from, e.g. ``"cli+sidecar"``.
    """
    path = Path(path)
    flags = Calibration(um_per_px=um_per_px, fps=fps, source="cli")  # validates
    sources = [("cli", flags.um_per_px, flags.fps)]
    side = _sidecar(path)
    if side is not None:
        sources.append(("sidecar", side.um_per_px, side.fps))
    if metadata is None and (flags.um_per_px is None or flags.fps is None):
        metadata = _metadata_calibration(path)
    if metadata is not None:
        sources.append(("metadata", metadata.um_per_px, metadata.fps))
    um = next(((n, u) for n, u, _ in sources if u is not None), (None, None))
    fr = next(((n, f) for n, _, f in sources if f is not None), (None, None))
    names = [n for n in dict.fromkeys([um[0], fr[0]]) if n is not None]
    return Calibration(um_per_px=um[1], fps=fr[1], source="+".join(names) or "none")


def _sidecar(path: Path) -> Calibration | None:
    side = path.with_suffix(".json") if path.suffix else path.parent / f"{path.name}.json"
    if not side.is_file():
        return None
    try:
        data = json.loads(side.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise RbcVisionError(f"{side}: sidecar is not valid JSON ({exc}); fix or remove it") \
            from None
    if not isinstance(data, dict):
        raise RbcVisionError(f"{side}: sidecar must be a JSON object with um_per_px and fps")
    try:
        return Calibration(um_per_px=data.get("um_per_px"), fps=data.get("fps"),
                           source="sidecar")
    except RbcVisionError as exc:
        raise RbcVisionError(f"{side}: {exc}") from None


def _metadata_calibration(path: Path) -> Calibration | None:
    from .reading import open_recording

    try:
        with open_recording(path) as rec:
            return rec.metadata_calibration
    except RbcVisionError:
        return None    # process_video reports the unreadable file itself


def process_video(path, *, calibration: Calibration | None = None, config=None,
                  viscosity_mPas: float | None = None, progress: bool = False,
                  threads: bool = True, processes: bool | None = None) -> ProcessResult:
    """Run every stage on one recording and return its tables.

    Parameters
    ----------
    path : str or Path
        AVI/MP4, multi-page TIFF or a folder of PNG/TIFF frames.
    calibration : Calibration, optional
        Pixel size and frame rate; default :func:`resolve_calibration` (sidecar,
        then file metadata). Without a pixel size the ``_um`` columns are NaN.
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
        ``_PROCESS_MIN_FRAMES`` frames, no other thread in this process
        (forking then is safe) and the other core was idle while the
        background was estimated; with the machine busy (other sessions'
        jobs: Linux shares the CPU per session, so a second process of ours
        only splits our share) the chunks are computed serially instead,
        which is then faster (summary ``parallel``). ``True``: whenever possible, with a warning
        where it is not (no 'fork' on the platform, other threads running, a
        daemonic process), falling back to threads. ``False``: threads only.
        Ignored without ``threads`` (batch workers must never fork).

    Returns
    -------
    ProcessResult
    """
    from .config import PipelineConfig

    config = config or PipelineConfig()
    if not isinstance(config, PipelineConfig):
        raise RbcVisionError(f"config must be a PipelineConfig, got {type(config).__name__}")
    if viscosity_mPas is not None and not (math.isfinite(viscosity_mPas) and viscosity_mPas > 0):
        raise RbcVisionError(f"viscosity must be a positive number of mPa s, got "
                             f"{viscosity_mPas!r}")
    path = Path(path)
    if processes not in (None, True, False):
        raise RbcVisionError(f"processes must be True, False or None (auto), got "
                             f"{processes!r}")
    run = _Run(path, config, progress, threads=threads, processes=processes)
    run.execute(calibration)
    return run.result(viscosity_mPas)


class _Run:
    """State of one :func:`process_video` call (stages in order, timings, notes)."""

    def __init__(self, path: Path, config, progress: bool, *, threads: bool = True,
                 processes: bool | None = None):
        self.path = path
        self.config = config
        self.progress = progress
        self.threads = threads
        self.processes = processes
        self.idle_cores: float | None = None   # from the CPU probe (None: unknown)
        self.parallel: dict = {}               # how the chunks were computed
        self.timings: dict[str, float] = {}
        self.notes: list[str] = []
        self.skipped = {"empty_frames": 0, "single_cell_pairs": 0, "cheap_test": 0}

    def _time(self, stage: str, t0: float) -> float:
        now = time.perf_counter()
        self.timings[stage] = self.timings.get(stage, 0.0) + now - t0
        return now

    # --- the stages -----------------------------------------------------
    def execute(self, calibration):
        from .background import estimate_background
        from .channel import find_channels
        from .reading import open_recording

        t = time.perf_counter()
        with open_recording(self.path, params=self.config.read) as rec:
            self.n_input = rec.n_frames
            self.shape = rec.shape
            self.bit_depth = rec.bit_depth
            if calibration is None:
                calibration = resolve_calibration(self.path,
                                                  metadata=rec.metadata_calibration)
            self.calibration = calibration
            t = self._time("open", t)
            probe = _CpuProbe()   # how busy the machine is while we use one core
            self.background = estimate_background(rec, params=self.config.background)
            t = self._time("background", t)
            self.found_channels = find_channels(self.background, params=self.config.channel)
            self._time("channels", t)
            self.idle_cores = probe.idle_cores()
            self._stream(rec)
            self.truncated_at = rec.truncated_at
        if self.truncated_at is not None:
            msg = (f"{self.path}: the video is damaged from frame {self.truncated_at}; "
                   f"processed the {self.frames_read} readable frames before it")
            warnings.warn(msg, stacklevel=3)
            self.notes.append(msg)
        self._link_and_cluster()

    def _stream(self, rec):
        from .flow import FlowEstimator

        flow = self.config.flow
        h, w = rec.shape
        chunk = int(max(4, min(self.config.read.chunk_frames, _CHUNK_BYTES // (4 * h * w))))
        self.flow_est = FlowEstimator(self.found_channels, (h, w),
                                      max_fraction=flow.max_fraction, max_pairs=flow.pairs)
        self._setup_empty_test((h, w))
        self.detect_stats: dict = {}
        self.work_s: dict[str, float] = {}   # per-chunk work, on whichever thread
        self.channels = None            # oriented, once the flow is final
        self.pending: list[pd.DataFrame] = []
        self.linker = None             # TrackLinker, from the first flush on
        self.parts: dict[str, list] = {"cells": [], "pairs": [], "clusters": []}
        self.overlay_parts: list[pd.DataFrame] = []
        self.frames_read = 0
        self.next_row = 0
        t = time.perf_counter()
        # Forked before any thread of ours starts (reader, pool, tqdm's monitor),
        # with everything the chunk work reads already set (background, channels,
        # config, empty-test box): the child inherits them and the compiled numba
        # kernels, so starting costs ~15 ms and nothing is pickled but the chunks.
        worker = (self._start_worker(len(rec.frame_indices), chunk * h * w * 8)
                  if self.threads else None)
        if worker is None and self.threads and self.processes is None and self._busy():
            self.threads = False   # neither a process nor threads would get a core
        self.parallel = {"mode": "process" if worker is not None else
                         "threads" if self.threads else "serial",
                         "idle_cores": self.idle_cores}
        t = self._time("process_start", t) if worker is not None else t
        bar = _progress_bar(len(rec.frame_indices)) if self.progress else None
        # With threads: a reader thread decodes ahead, and a pool of _WORKERS
        # threads computes foreground, empty test and detections of whole chunks
        # (OpenCV, decoding and nogil kernels run on both cores), while this
        # thread adds the flow and clusters the chunks in their order. "read" and
        # "detect" then time only the waits for them. With a worker process
        # instead of the pool, this thread computes the chunks the worker has no
        # room for (see _submit_chunk).
        pool = ThreadPoolExecutor(_WORKERS, thread_name_prefix="rbcvision-detect") \
            if self.threads and worker is None else None
        # chunks in flight beyond the one collected
        depth = _PROCESS_QUEUE + 1 if worker is not None else _WORKERS if self.threads else 0
        jobs: deque = deque()
        ok = False
        source = None
        try:
            prefetch = _PREFETCH_CHUNKS if self.threads else 0
            source = rec.iter_chunks(chunk, prefetch=prefetch)
            chunks = _split_tail(source, len(rec.frame_indices), chunk, rec.params.step)
            for start, frames in chunks:
                t = self._time("read", t)
                index = start + rec.params.step * np.arange(len(frames))
                # the flow needs the foreground only until it is final (decided in order
                # at collection; a chunk sent before then keeps it just in case)
                jobs.append(self._submit_chunk(pool, frames, index,
                                               keep_fg=self.channels is None, worker=worker))
                del frames
                while len(jobs) > depth:
                    t = self._collect(jobs.popleft(), t, bar)
            while jobs:
                t = self._collect(jobs.popleft(), t, bar)
            ok = True
        finally:
            if source is not None:
                # joins the reader thread now: an exception's traceback would keep
                # the generator, and the thread, alive for as long as it is held
                source.close()
            if pool is not None:
                pool.shutdown(wait=True, cancel_futures=True)
            if worker is not None:
                worker.close(abort=not ok)
                self.work_s["chunks_in_process"] = worker.n_sent
        if bar is not None:
            bar.close()
        if self.channels is None:
            self._finalise_flow()
            t = self._time("flow", t)
        self._flush_pending()
        self._time("clusters", t)
        if self.frames_read == 0:
            raise RbcVisionError(f"{self.path}: no frame could be read")
        # Frames without cells: dropped by the cheap test, or found empty by the segmenter.
        self.skipped["empty_frames"] = (self.skipped["cheap_test"]
                                        + int(self.detect_stats.get("empty_frames", 0)))

    def _setup_empty_test(self, shape):
        """Blocks of the cheap empty-frame test: 4x4 means over the channels' box.

        A 4x4 mean cuts white noise 4-fold while a cell (>= ~20 px across) keeps
        its contrast, so a frame whose every block stays below the threshold has
        nothing the segmenter would keep. The threshold is the segmenter's
        contrast floor, or ``_EMPTY_SIGMA`` block-noise sigmas if higher, with
        the block noise measured per chunk (robust spread of the block means:
        the noise of real and rendered frames is not white, so ``noise / 4``
        would be too optimistic).
        """
        h, w = shape
        b = _EMPTY_BLOCK
        y0, y1, x0, x1 = 0, h, 0, w
        if self.found_channels and self.config.segment.crop_to_channels:
            boxes = [_channel_box(c, shape, margin=4.0) for c in self.found_channels]
            y0, x0 = min(bx[0] for bx in boxes), min(bx[2] for bx in boxes)
            y1, x1 = max(bx[1] for bx in boxes), max(bx[3] for bx in boxes)
        ny, nx = max((y1 - y0) // b, 1), max((x1 - x0) // b, 1)
        self.empty_box = (y0, min(y0 + ny * b, h), x0, min(x0 + nx * b, w))
        from .segment import detection_rows

        r0, r1 = detection_rows(self.found_channels, shape, self.config.segment)
        self.fg_rows = (min(r0, self.empty_box[0]), max(r1, self.empty_box[1]))
        self.threshold = float(getattr(self.config.segment, "min_contrast", 0.02))

    def _non_empty(self, fg: np.ndarray) -> np.ndarray:
        y0, y1, x0, x1 = self.empty_box
        peak, means = _block_means(fg, y0, y1, x0, x1, _EMPTY_BLOCK)
        # Block noise from every 4th frame (the median is the costly part).
        sample = means[::4].ravel()
        centre = np.median(sample)
        spread = 1.4826 * float(np.median(np.abs(sample - centre)))
        return peak > max(self.threshold, _EMPTY_SIGMA * spread)

    def _start_worker(self, n_frames: int, slot_bytes: int):
        """The forked chunk worker if process mode applies and it starts, else None."""
        want = self.processes
        if want is False or (want is None and (n_frames < _PROCESS_MIN_FRAMES
                                               or _WORKERS < 2 or self._busy())):
            return None
        why = _fork_unsafe()
        if why is None:
            try:
                return _ChunkProcess(self, slot_bytes)
            except (OSError, RuntimeError, AssertionError) as exc:  # start-up failure
                why = f"the worker process did not start ({exc})"
        if want:
            warnings.warn(f"processes=True: {why}; computing the chunks on threads instead",
                          stacklevel=5)
        else:
            log.info("no worker process: %s", why)
        return None

    def _busy(self) -> bool:
        """Less than ``_MIN_IDLE_CORES`` core was idle while the background was estimated."""
        idle = self.idle_cores
        return idle is not None and _WORKERS >= 2 and idle < _MIN_IDLE_CORES

    def _submit_chunk(self, pool, frames: np.ndarray, index: np.ndarray, *, keep_fg: bool,
                      worker=None):
        """Start the per-chunk work (in ``pool`` or ``worker``, or now in this thread)."""
        if worker is not None and worker.queued() < _PROCESS_QUEUE:
            return worker.submit(frames, index, keep_fg)
        if pool is None:
            return self._chunk_work(frames, index, keep_fg)
        return pool.submit(self._chunk_work, frames, index, keep_fg)

    def _chunk_work(self, frames: np.ndarray, index: np.ndarray, keep_fg: bool) -> _Chunk:
        """Foreground, cheap empty test and detections of one chunk (thread-safe).

        Reads only what is fixed before streaming (background, channels, config);
        returns its timings instead of adding them, for the caller to keep.
        """
        from .segment import detect_cells

        t0 = time.perf_counter()
        # Once the flow is final only the band of rows the detection reads is needed.
        fg = self.background.foreground(frames, int(index[0]),
                                        rows=None if keep_fg else self.fg_rows)
        t1 = time.perf_counter()
        keep = self._non_empty(fg)
        t2 = time.perf_counter()
        stats: dict = {}
        # Rows are numbered 0.. and mapped back: skipped frames leave holes.
        det = detect_cells(fg if keep.all() else fg[keep], 0, self.found_channels,
                           segment=self.config.segment, measure=self.config.measure,
                           frame_step=1, noise=self.background.noise,
                           um_per_px=self.calibration.um_per_px, stats=stats)
        t3 = time.perf_counter()
        return _Chunk(index, keep, det, stats, fg if keep_fg else None,
                      {"foreground": t1 - t0, "empty_test": t2 - t1, "detect": t3 - t2})

    def _collect(self, job, t: float, bar=None) -> float:
        """Wait for a chunk's results, then add its flow, number, buffer and flush them."""
        res = job.result() if hasattr(job, "result") else job
        t = self._time("detect", t)
        for key, v in res.work_s.items():   # work done, on whichever thread
            self.work_s[key] = self.work_s.get(key, 0.0) + v
        if not self.threads:   # serial: the waits are the work
            self.timings["detect"] -= res.work_s["foreground"] + res.work_s["empty_test"]
            for key in ("foreground", "empty_test"):
                self.timings[key] = self.timings.get(key, 0.0) + res.work_s[key]
        index = res.index
        self.frames_read += len(index)
        if self.channels is None:
            self.flow_est.add(res.fg, index)
            t = self._time("flow", t)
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
        if self.channels is None and (self.flow_est.full
                                      or self.frames_read >= _FLOW_MAX_FRAMES):
            self._finalise_flow()
            t = self._time("flow", t)
        if self.channels is not None:
            self._flush_pending()
            t = self._time("clusters", t)
        if bar is not None:
            bar.update(len(index))
        return t

    def _finalise_flow(self):
        from .flow import orient_channels
        from .quality import flow_notes

        flow = self.flow_est.result()
        self.flow_raw = flow
        self.channels, self.flow, self.flipped = orient_channels(self.found_channels, flow)
        self.notes += flow_notes(self.channels, self.flow, params=self.config.quality,
                                 max_fraction=self.config.flow.max_fraction)
        self.flow_est = None

    def _flush_pending(self):
        """Orient, cluster, link and shrink the buffered detections (drop outlines)."""
        from .clusters import find_clusters
        from .link import TrackLinker

        if self.linker is None and self.pending:
            # the search ranges come from the cells seen until the flow was final
            ref = _concat([d[["channel", "x", "y", "length", "width", "area"]]
                           for d in self.pending])
            self.linker = TrackLinker(self.channels, self.flow, params=self.config.link,
                                      reference=ref)
        for det in self.pending:
            det = _orient_detections(det, self.channels, self.flipped)
            det["edge"] = _touches_border(det, self.shape)
            if len(self.overlay_parts) < _OVERLAY_FRAMES and len(det):
                frames = np.unique(det["frame"])
                take = frames[:_OVERLAY_FRAMES - sum(p["frame"].nunique()
                                                     for p in self.overlay_parts)]
                self.overlay_parts.append(det[det["frame"].isin(take)].copy())
            if self.channels:
                cells, pairs, clusters = find_clusters(det, self.channels,
                                                       params=self.config.clusters,
                                                       calibration=self.calibration)
                self.skipped["single_cell_pairs"] += int((clusters["n"] == 1).sum())
            else:
                cells = det.assign(cluster=-1, cluster_n=-1)
                pairs = clusters = None
            cells = cells.drop(columns=["outline"], errors="ignore")
            # linked now, while the worker detects the next chunks (frames in order)
            self.linker.add(cells)
            self.parts["cells"].append(cells)
            if pairs is not None:
                self.parts["pairs"].append(pairs)
                self.parts["clusters"].append(clusters)
        self.pending = []

    def _link_and_cluster(self):
        from .clusters import cluster_tracks, empty_clusters, empty_pairs, pool_adhesion
        from .link import link_tracks, summarize_tracks, with_tracks

        t = time.perf_counter()
        cells = _concat(self.parts["cells"])
        if not self.channels:
            self.notes.append("no single-file channel found (wide chamber?): cells detected "
                              "and linked in image coordinates; cluster stage skipped")
        if self.linker is None:
            linked = link_tracks(cells, self.channels, self.flow, params=self.config.link)
        else:
            linked = with_tracks(cells, self.linker.particles(), self.channels)
            if self.linker.dense_frames:
                self.notes.append(
                    f"{self.linker.dense_frames} frames too crowded to link (more cells "
                    "within one search range of each other than can be solved): tracks "
                    "restart there")
        t = self._time("link", t)
        pairs = _concat(self.parts["pairs"]) if self.parts["pairs"] else empty_pairs()
        clusters = (_concat(self.parts["clusters"]) if self.parts["clusters"]
                    else empty_clusters())
        if len(pairs):
            particle = linked["particle"]
            pairs["front_particle"] = particle.reindex(pairs["front_index"]).to_numpy()
            pairs["back_particle"] = particle.reindex(pairs["back_index"]).to_numpy()
            pool_adhesion(pairs, clusters, self.config.clusters.adhesion_frames)
        clusters["cluster_track"] = cluster_tracks(linked, clusters)
        self.linked, self.pairs_px, self.clusters_px = linked, pairs, clusters
        self.tracks_px = summarize_tracks(linked)
        self._check_tracks()
        self.quality = self._check_image()
        self._time("clusters", t)

    def _check_tracks(self):
        """Flag a recording whose cells could not be followed from frame to frame."""
        from .quality import track_notes

        self.notes += track_notes(self.tracks_px, params=self.config.quality)

    def _check_image(self) -> dict:
        """The image's quality (summary ``image_quality``); warn where it is too poor."""
        from .quality import image_notes, image_quality

        st = self.detect_stats
        quality = image_quality(st, self.background.noise, self.calibration.um_per_px)
        self.notes += image_notes(quality, contrast_cells=st.get("contrast_cells", 0),
                                  frames_read=self.frames_read, params=self.config.quality)
        return quality

    # --- outputs --------------------------------------------------------
    def result(self, viscosity_mPas) -> ProcessResult:
        t = time.perf_counter()
        cal = self.calibration
        if not cal.spatial:
            msg = ("no pixel size (give --um-per-px or a sidecar <stem>.json): _um columns "
                   "are NaN; use the _px columns")
            warnings.warn(msg, stacklevel=3)
            self.notes.append(msg)
        if not cal.temporal:
            msg = "no frame rate (give --fps or a sidecar): velocities in um/s are NaN"
            warnings.warn(msg, stacklevel=3)
            self.notes.append(msg)
        cells = public_cells(self.linked, cal)
        pairs = public_pairs(self.pairs_px, cal)
        clusters = public_clusters(self.clusters_px, cal)
        tracks = public_tracks(self.tracks_px, cal)
        self._time("tables", t)
        summary = self._summary(cells, clusters, tracks, viscosity_mPas)
        overlay = _concat(self.overlay_parts) if self.overlay_parts else pd.DataFrame()
        if len(overlay):
            cols = ["particle", "cluster", "cluster_n"]
            overlay = overlay.drop(columns=cols, errors="ignore").join(self.linked[cols])
        return ProcessResult(cells, pairs, clusters, tracks, summary, list(self.channels),
                             overlay, self.config.read)

    def _summary(self, cells, clusters, tracks, viscosity_mPas) -> dict:
        cal = self.calibration
        moving = tracks[(tracks["n_frames"] >= 2) & (tracks["channel"] >= 0)]
        v_px = float(moving["velocity_px_frame"].mean()) if len(moving) else math.nan
        v_um = float(cal.um_per_s(v_px))
        ca = None
        if viscosity_mPas is not None:
            from .stats.physics import capillary_number

            ca = float(capillary_number(viscosity_mPas, v_um / 1000.0))
            if not math.isfinite(ca):
                self.notes.append("capillary number needs the pixel size and the frame rate")
        multi = clusters[clusters["n"] >= 2]
        total = sum(self.timings.values())
        return {
            "input": str(self.path.resolve()),
            "calibration": cal.to_dict(),
            "frames_in_input": int(self.n_input),
            "frames_read": int(self.frames_read),
            "frames_skipped": int(self.skipped["empty_frames"]),
            "skipped": {"empty_frames": int(self.skipped["empty_frames"]),
                        "empty_frames_cheap_test": int(self.skipped["cheap_test"]),
                        "pair_measurements_for_single_cells": int(
                            self.skipped["single_cell_pairs"]),
                        "cluster_stage": not bool(self.channels)},
            "truncated_at": self.truncated_at,
            "frame_shape": list(self.shape),
            "bit_depth": int(self.bit_depth),
            "n_cells": int(len(cells)),
            "n_tracks": int(len(tracks)),
            "n_clusters": int(len(multi)),
            "n_cluster_tracks": int(multi.loc[multi["cluster_track"] >= 0,
                                              "cluster_track"].nunique()),
            "mean_velocity_um_s": v_um,
            "mean_velocity_px_frame": v_px,
            "viscosity_mPas": viscosity_mPas,
            "capillary_number": ca,
            "channels": [dict(c.to_dict(), flipped=c.id in self.flipped)
                         for c in self.channels],
            "flow": {str(k): f.to_dict() for k, f in self.flow.items()},
            "timings_s": dict(self.timings, total=total),
            "chunk_work_s": dict(getattr(self, "work_s", {})),
            "parallel": dict(self.parallel),
            "frames_per_s": self.frames_read / total if total > 0 else None,
            "image_quality": dict(self.quality),
            "notes": list(self.notes),
            "config": self.config.to_dict(),
            "versions": versions(),
        }


class _CpuProbe:
    """Idle CPU of the whole machine over a stretch of time (Linux ``/proc/stat``)."""

    def __init__(self):
        self.t0, self.idle0 = time.perf_counter(), _idle_jiffies()

    def idle_cores(self) -> float | None:
        """Cores idle on average since the probe started (None: unknown or too short)."""
        idle1, dt = _idle_jiffies(), time.perf_counter() - self.t0
        if idle1 is None or self.idle0 is None or dt < 0.05:
            return None
        return (idle1 - self.idle0) / (os.sysconf("SC_CLK_TCK") * dt)


def _idle_jiffies() -> int | None:
    """Idle + I/O-wait clock ticks of all CPUs since boot (None off Linux)."""
    try:
        with open("/proc/stat") as f:
            fields = f.readline().split()
        return int(fields[4]) + int(fields[5])
    except (OSError, ValueError, IndexError):
        return None


def _split_tail(chunks, n_frames: int, chunk: int, step: int):
    """``chunks`` as read, but those within ``_TAIL_CHUNKS`` chunks of the end halved."""
    seen = 0
    for start, frames in chunks:
        seen += len(frames)
        if n_frames - seen + len(frames) > _TAIL_CHUNKS * chunk or len(frames) < 32:
            yield start, frames
            continue
        half = (len(frames) + 1) // 2
        yield start, frames[:half]
        yield start + step * half, frames[half:]


def _fork_unsafe() -> str | None:
    """Why forking a chunk worker here is not safe (None: it is)."""
    if "fork" not in multiprocessing.get_all_start_methods():
        return "no 'fork' start method on this platform"
    if multiprocessing.current_process().daemon:
        return "this is a daemonic process, which may not have children"
    if threading.active_count() > 1:
        # a lock held by another thread at the fork would stay held in the child
        return f"{threading.active_count() - 1} other thread(s) running"
    return None


class _ChunkProcess:
    """A forked worker process computing :meth:`_Run._chunk_work` of chunks sent to it.

    Why fork: the child inherits the run's background, channels, config and
    compiled kernels for ~15 ms, where 'spawn' would import everything again
    (~1 s) and pickle the background. Per chunk, the frames go in through one
    of ``_PROCESS_QUEUE`` shared-memory slots (one memcpy; through the pipe,
    pickled, they cost ~0.3 ms/frame for 8-bit 960x88 frames on a loaded
    machine) and the :class:`_Chunk` comes back pickled over a pipe (small),
    with the foreground, while the flow needs it, in a shared slot too
    (``fg_slots``: pickled, the first chunks' foregrounds cost ~0.3 ms/frame of
    CPU over a 2,000-frame run). Results arrive in
    submission order; the child's warnings are re-raised here with their chunk,
    its exceptions raised here at collection.
    """

    def __init__(self, run: _Run, slot_bytes: int):
        ctx = multiprocessing.get_context("fork")
        self.conn, child = ctx.Pipe()
        # anonymous MAP_SHARED maps, inherited by the child; pages used when touched.
        # Frames in, and the foreground (float32, half a frame slot) back.
        self.slots = [mmap.mmap(-1, max(slot_bytes, 1)) for _ in range(_PROCESS_QUEUE)]
        self.fg_slots = [mmap.mmap(-1, max(slot_bytes // 2, 1))
                         for _ in range(_PROCESS_QUEUE)]
        self.proc = ctx.Process(target=_worker_loop,
                                args=(run, child, self.slots, self.fg_slots),
                                daemon=True, name="rbcvision-detect")
        import cv2

        # OpenCV's thread pool does not survive a fork: the child would wait on
        # (or, reconfiguring it, destroy) the parent's pool and hang. Fork with
        # OpenCV single-threaded (the child then runs OpenCV in its own thread,
        # one core each) and give this process its setting back.
        n_cv = cv2.getNumThreads()
        cv2.setNumThreads(1)
        try:
            self.proc.start()
        finally:
            cv2.setNumThreads(n_cv)
            child.close()
        self.n_sent = 0
        self.n_received = 0
        self.done: dict[int, tuple] = {}

    def queued(self) -> int:
        """Chunks sent whose results have not arrived yet (reads what has arrived)."""
        while self.n_received < self.n_sent and self.conn.poll():
            self._receive()
        return self.n_sent - self.n_received

    def submit(self, frames: np.ndarray, index: np.ndarray, keep_fg: bool) -> _PendingChunk:
        """Send a chunk; only while fewer than ``_PROCESS_QUEUE`` are queued."""
        # The queued chunks are the newest ones (results come in order), so this
        # slot's previous chunk is done with.
        frames = _to_slot(self.slots, self.n_sent % len(self.slots), frames)
        self.conn.send((self.n_sent, frames, index, keep_fg))
        self.n_sent += 1
        return _PendingChunk(self, self.n_sent - 1)

    def _receive(self):
        try:
            msg = self.conn.recv()
        except EOFError:
            raise RuntimeError(f"the chunk worker process died (exit code "
                               f"{self.proc.exitcode})") from None
        res = msg[1]
        if res is not None and isinstance(res.fg, tuple):
            # copied out now: the slot is the child's again once we send more
            res.fg = _from_slot(self.fg_slots, res.fg).copy()
        self.done[msg[0]] = msg[1:]
        self.n_received += 1

    def result(self, seq: int) -> _Chunk:
        while seq not in self.done:
            self._receive()
        res, exc, caught = self.done.pop(seq)
        for message, category in caught:
            warnings.warn(message, category, stacklevel=2)
        if exc is not None:
            raise exc
        return res

    def close(self, *, abort: bool = False):
        """End the child: asked to when all went well, terminated otherwise."""
        if not abort and self.proc.is_alive():
            with contextlib.suppress(OSError):   # a child that died is terminated below
                self.conn.send(None)
            self.proc.join(5.0)
        if self.proc.is_alive():
            self.proc.terminate()
        self.proc.join()
        self.conn.close()
        for m in (*self.slots, *self.fg_slots):
            m.close()


@dataclass
class _PendingChunk:
    """A chunk sent to the worker process; ``result()`` waits for it."""

    worker: _ChunkProcess
    seq: int

    def result(self) -> _Chunk:
        return self.worker.result(self.seq)


def _worker_loop(run: _Run, conn, slots: list, fg_slots: list):
    """Body of the forked worker: compute the chunks received until told to stop.

    Chunks are received and results sent by threads of their own (they wait on
    the pipe without the GIL): else the parent's send of the next chunk would
    block until this loop finished the current one (the pipe's buffer is far
    smaller than a chunk), serialising the two processes; and a parent blocked
    sending while this process is blocked sending a result would deadlock.
    """
    import queue

    # Ctrl-C reaches the whole process group: the parent handles it and ends us.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    out: queue.SimpleQueue = queue.SimpleQueue()
    inbox: queue.SimpleQueue = queue.SimpleQueue()
    sender = threading.Thread(target=_send_results, args=(conn, out), daemon=True)
    receiver = threading.Thread(target=_receive_chunks, args=(conn, inbox), daemon=True)
    sender.start()
    receiver.start()
    while (msg := inbox.get()) is not None:
        seq, frames, index, keep_fg = msg
        if isinstance(frames, tuple):   # in a shared slot
            frames = _from_slot(slots, frames)
        res = exc = None
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")   # the parent's filters decide
            try:
                res = run._chunk_work(frames, index, keep_fg)
            except Exception as e:  # handed to the parent
                exc = e
        del frames, msg
        if res is not None and res.fg is not None:
            res.fg = _to_slot(fg_slots, seq % len(fg_slots), res.fg)
        out.put((seq, res, exc, [(str(w.message), w.category) for w in caught]))
    out.put(None)
    sender.join()


def _to_slot(slots: list, slot: int, a: np.ndarray):
    """Copy ``a`` into a shared slot and return its reference, or ``a`` if too big."""
    if a.nbytes > len(slots[slot]):
        return a
    np.frombuffer(slots[slot], a.dtype, a.size).reshape(a.shape)[...] = a
    return slot, a.shape, a.dtype.str


def _from_slot(slots: list, ref: tuple) -> np.ndarray:
    """The array (a view of the shared slot) that :func:`_to_slot` referenced."""
    slot, shape, dtype = ref
    return np.frombuffer(slots[slot], dtype, math.prod(shape)).reshape(shape)


def _receive_chunks(conn, inbox):
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):   # the parent is gone
            msg = None
        inbox.put(msg)
        if msg is None:
            return


def _send_results(conn, out):
    while (msg := out.get()) is not None:
        seq, _, exc, found = msg
        try:
            conn.send(msg)
        except OSError:   # the parent is gone
            return
        except Exception as e:  # e.g. an exception that does not pickle
            err = exc or e
            conn.send((seq, None, RuntimeError(f"chunk worker: {type(err).__name__}: {err}"),
                       found))


def _orient_detections(det: pd.DataFrame, channels, flipped: set) -> pd.DataFrame:
    """Move the channel coordinates of detections in reversed channels to the new frame."""
    if not flipped or len(det) == 0:
        return det
    det = det.copy()
    lengths = {c.id: c.length_px for c in channels}
    for cid in flipped:
        m = det["channel"].to_numpy() == cid
        if not m.any():
            continue
        L = lengths[cid]
        front = det.loc[m, "front"].to_numpy(float, copy=True)
        rear = det.loc[m, "rear"].to_numpy(float, copy=True)
        det.loc[m, "s"] = L - det.loc[m, "s"].to_numpy(float, copy=True)
        det.loc[m, "offset"] = -det.loc[m, "offset"].to_numpy(float, copy=True)
        det.loc[m, "front"] = L - rear
        det.loc[m, "rear"] = L - front
    return det


@njit(cache=True, nogil=True)
def _block_means(fg, y0, y1, x0, x1, b):
    """Per frame: the largest ``b`` x ``b`` block mean in the box, and all block means.

    One pass over the pixels; numpy's reshape-mean over strided axes is ~10x slower.
    """
    n = fg.shape[0]
    ny, nx = max((y1 - y0) // b, 1), max((x1 - x0) // b, 1)
    xe = min(x0 + nx * b, x1)
    peak = np.empty(n, np.float32)
    means = np.empty((n, ny * nx), np.float32)
    rows = np.empty(xe - x0, np.float32)
    scale = np.float32(1.0 / (b * b))
    for i in range(n):
        best = -np.inf
        for by in range(ny):
            rows[:] = 0.0
            for y in range(y0 + by * b, min(y0 + (by + 1) * b, y1)):
                rows += fg[i, y, x0:xe]      # contiguous: vectorised
            for bx in range(nx):
                v = rows[bx * b:(bx + 1) * b].sum() * scale
                means[i, by * nx + bx] = v
                best = max(best, v)
        peak[i] = best
    return peak, means


def _channel_box(ch, shape, margin: float):
    """(y0, y1, x0, x1) pixel box holding a channel's walls, clipped to the frame."""
    h, w = shape
    s = np.array([0.0, ch.length_px, 0.0, ch.length_px])
    o = np.array([-1.0, -1.0, 1.0, 1.0]) * (ch.half_width_px + margin)
    x, y = ch.from_axis(s, o)
    return (int(max(0, np.floor(y.min()))), int(min(h, np.ceil(y.max()) + 1)),
            int(max(0, np.floor(x.min()))), int(min(w, np.ceil(x.max()) + 1)))


def _touches_border(det: pd.DataFrame, shape, margin_px: float = 1.0) -> np.ndarray:
    """True for detections whose outline reaches the image border (cut by it)."""
    h, w = shape
    if len(det) == 0:
        return np.zeros(0, bool)
    outlines = [np.asarray(o, np.float64) for o in det["outline"].to_numpy()]
    sizes = np.array([len(o) for o in outlines])
    xy = np.concatenate(outlines)
    start = np.r_[0, np.cumsum(sizes)[:-1]]
    lo = np.minimum.reduceat(xy, start, axis=0)
    hi = np.maximum.reduceat(xy, start, axis=0)
    return ((lo[:, 0] < margin_px - 0.5) | (lo[:, 1] < margin_px - 0.5)
            | (hi[:, 0] > w - 0.5 - margin_px) | (hi[:, 1] > h - 0.5 - margin_px))


def _concat(parts: list) -> pd.DataFrame:
    parts = [p for p in parts if p is not None]
    nonempty = [p for p in parts if len(p)]
    if not nonempty:
        return parts[0].iloc[:0].copy() if parts else pd.DataFrame()
    return pd.concat(nonempty) if len(nonempty) > 1 else nonempty[0].copy()


def public_cells(linked: pd.DataFrame, cal: Calibration) -> pd.DataFrame:
    """The ``cells`` table from linked, clustered detections (pixels)."""
    if len(linked) == 0 or "s" not in linked:
        return contracts.empty("cells")
    g = linked
    df = pd.DataFrame({
        "frame": g["frame"].to_numpy(), "x_px": g["x"].to_numpy(), "y_px": g["y"].to_numpy(),
        "particle": g["particle"].to_numpy(), "channel": g["channel"].to_numpy(),
        "s_um": cal.um(g["s"].to_numpy(float)), "offset_um": cal.um(g["offset"].to_numpy(float)),
        "length_um": cal.um(g["length"].to_numpy(float)),
        "width_um": cal.um(g["width"].to_numpy(float)),
        "area_um2": cal.um2(g["area"].to_numpy(float)),
        "velocity_um_s": cal.um_per_s(g["velocity"].to_numpy(float)),
        "cluster": g["cluster"].to_numpy(), "cluster_n": g["cluster_n"].to_numpy(),
        "shape": g["shape"].astype(str).to_numpy(),
        "s_px": g["s"].to_numpy(float), "offset_px": g["offset"].to_numpy(float),
        "length_px": g["length"].to_numpy(float), "width_px": g["width"].to_numpy(float),
        "front_px": g["front"].to_numpy(float), "rear_px": g["rear"].to_numpy(float),
        "velocity_px_frame": g["velocity"].to_numpy(float),
        "area_px2": g["area"].to_numpy(float), "blob": g["blob"].to_numpy(),
        "edge": (g["edge"].to_numpy(bool) if "edge" in g else np.zeros(len(g), bool)),
    })
    df = df.sort_values(["frame", "channel", "s_px"], kind="stable")
    return contracts.conform(df.reset_index(drop=True), "cells")


def public_pairs(p: pd.DataFrame, cal: Calibration) -> pd.DataFrame:
    if len(p) == 0:
        return contracts.conform(contracts.empty("pairs").assign(min_gap_px=[]), "pairs")
    df = pd.DataFrame({
        "frame": p["frame"].to_numpy(), "channel": p["channel"].to_numpy(),
        "cluster": p["cluster"].to_numpy(),
        "front_particle": p["front_particle"].to_numpy(),
        "back_particle": p["back_particle"].to_numpy(),
        "center_distance_um": cal.um(p["center_distance_px"].to_numpy(float)),
        "gap_um": cal.um(p["gap_px"].to_numpy(float)),
        "min_gap_um": cal.um(p["min_gap_px"].to_numpy(float)),
        "adhering": p["adhering"].to_numpy(bool),
        "center_distance_px": p["center_distance_px"].to_numpy(float),
        "gap_px": p["gap_px"].to_numpy(float), "min_gap_px": p["min_gap_px"].to_numpy(float),
    })
    return contracts.conform(df, "pairs")


def public_clusters(c: pd.DataFrame, cal: Calibration) -> pd.DataFrame:
    if len(c) == 0:
        return contracts.conform(contracts.empty("clusters").assign(mean_offset_px=[]),
                                 "clusters")
    df = pd.DataFrame({
        "frame": c["frame"].to_numpy(), "channel": c["channel"].to_numpy(),
        "cluster": c["cluster"].to_numpy(), "cluster_track": c["cluster_track"].to_numpy(),
        "n": c["n"].to_numpy(), "length_um": cal.um(c["length_px"].to_numpy(float)),
        "kind": c["kind"].astype(str).to_numpy(),
        "mean_offset_um": cal.um(c["mean_offset_px"].to_numpy(float)),
        "length_px": c["length_px"].to_numpy(float),
        "mean_offset_px": c["mean_offset_px"].to_numpy(float),
    })
    return contracts.conform(df, "clusters")


def public_tracks(t: pd.DataFrame, cal: Calibration) -> pd.DataFrame:
    if len(t) == 0:
        return contracts.conform(contracts.empty("tracks").assign(mean_offset_px=[]), "tracks")
    df = pd.DataFrame({
        "particle": t["particle"].to_numpy(), "channel": t["channel"].to_numpy(),
        "first_frame": t["first_frame"].to_numpy(), "last_frame": t["last_frame"].to_numpy(),
        "n_frames": t["n_frames"].to_numpy(),
        "velocity_um_s": cal.um_per_s(t["velocity"].to_numpy(float)),
        "mean_offset_um": cal.um(t["mean_offset"].to_numpy(float)),
        "shape": t["shape"].astype(str).to_numpy(),
        "velocity_px_frame": t["velocity"].to_numpy(float),
        "mean_offset_px": t["mean_offset"].to_numpy(float),
    })
    return contracts.conform(df, "tracks")


def _progress_bar(total: int):
    from tqdm import tqdm

    return tqdm(total=total, unit="frame", desc="process", leave=False)


def _config_toml(config: dict) -> str:
    from .config import dumps_toml

    return dumps_toml(config)
