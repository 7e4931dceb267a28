"""Process every recording of a manifest, one dask task each, without losing work.

Layout of the output folder::

    DIR/<key>/            exactly what ``rbcvision process`` writes (atomic, AtomicDir)
    DIR/failures.csv      key, path, reason, attempts of the recordings that failed
    DIR/batch.json        counts, durations, frames/s per recording, scheduler, versions
    DIR/.batch/done/      one done-marker per finished recording (its fingerprint)
    DIR/.batch/attempts/  one empty file per attempt of the current run

Workers write their results straight into ``DIR`` (a shared file system on a
cluster), so only small dicts travel through the scheduler. A recording is
done when its marker holds the fingerprint of its current input and settings
(:mod:`.fingerprint`); the marker is written after the outputs are in place, so
a crash in between only means the recording is redone.

Failure policy: a user-level error of the recording itself (``RbcVisionError``:
corrupt or unreadable file, no channel; a missing file) fails it at once,
since retrying cannot help. Any other exception, ``MemoryError`` included, is
retried ``retries`` times; a task whose worker dies moves to another worker
(at most ``allowed_failures`` times). What is still failing goes to
``failures.csv`` and the batch carries on.

(One module of ~600 lines: the run, its failure policy and the markers that make it
resumable read the same few records; the dask calls are in ``tasks.py``.)
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime
import functools
import logging
import math
import shutil
import sys
import time
import uuid
from collections.abc import Callable
from pathlib import Path

import pandas as pd

from .. import __version__
from ..errors import RbcVisionError
from ..outputs import versions, write_json, write_table
from . import fingerprint as fpr
from .tasks import SYNC, describe_client, map_tasks, open_client

log = logging.getLogger(__name__)

FAILURE_COLUMNS = ("key", "path", "reason", "attempts")
_FINAL_ERRORS = (RbcVisionError, FileNotFoundError, IsADirectoryError, NotADirectoryError)


@dataclasses.dataclass(frozen=True)
class BatchParams:
    """How a batch runs; none of these change the results of a recording."""

    retries: int = 2
    """Extra attempts of a recording after an unexpected exception (e.g. MemoryError)."""
    allowed_failures: int = 3
    """Worker deaths a recording may survive before it is failed (LocalCluster only)."""
    fmt: str = "parquet"
    """Table format of every recording's outputs ("parquet" or "csv")."""
    split_frames: int | None = None
    """Recordings longer than 1.5 times this many frames run as chunks of about this
    many frames on several workers, with tracks stitched across the borders
    (:mod:`.chunks`). None: one task per recording, results identical to ``process``."""
    chunk_overlap: int = 16
    """Frames each chunk reads beyond its own range on each side, to stitch tracks."""

    def __post_init__(self):
        if self.retries < 0 or self.allowed_failures < 0:
            raise RbcVisionError("retries and allowed_failures must be >= 0, got "
                                 f"{self.retries} and {self.allowed_failures}")
        if self.fmt not in ("parquet", "csv"):
            raise RbcVisionError(f"fmt must be 'parquet' or 'csv', got {self.fmt!r}")
        if self.split_frames is not None and self.split_frames < 1:
            raise RbcVisionError(f"split_frames must be >= 1 (or None), got {self.split_frames}")
        if self.chunk_overlap < 2:
            raise RbcVisionError(f"chunk_overlap must be >= 2 frames, got {self.chunk_overlap}")


@dataclasses.dataclass(frozen=True)
class RecordingJob:
    """Everything a worker needs to process one recording (picklable)."""

    key: str
    path: str
    out_dir: str
    fingerprint: str
    um_per_px: float | None
    fps: float | None
    viscosity_mPas: float | None
    config: object
    fmt: str


@dataclasses.dataclass(frozen=True)
class ChunkJob:
    """One frame chunk of a long recording (written under ``.batch/chunks/<key>/``)."""

    recording: RecordingJob
    chunk: object
    n_chunks: int

    @property
    def key(self) -> str:
        """Name of its marker and attempts (a tree apart from the recordings')."""
        return f".chunks/{self.recording.key}/chunk-{self.chunk.index}"

    @property
    def folder(self) -> Path:
        rec = self.recording
        return Path(rec.out_dir) / ".batch" / "chunks" / rec.key / f"chunk-{self.chunk.index}"

    @property
    def fingerprint(self) -> str:
        c = self.chunk
        return fpr.fingerprint(self.recording.fingerprint,
                               f"{c.own_start}:{c.own_stop}:{c.first_frame}:{c.last_frame}")


@dataclasses.dataclass(frozen=True)
class StitchJob:
    """Merge the finished chunks of one recording into its output folder."""

    recording: RecordingJob
    chunks: tuple
    seconds: float
    """Worker time the chunks took (for frames/s)."""
    peak_rss_mb: float
    """Largest peak memory of the chunks."""

    @property
    def key(self) -> str:
        return f".chunks/{self.recording.key}/stitch"


@dataclasses.dataclass
class BatchReport:
    """What a batch did; ``record`` is the content of ``batch.json``."""

    out_dir: Path
    done: list[str]
    skipped: list[str]
    failures: pd.DataFrame
    record: dict


def process_recording(path, out_dir, *, um_per_px=None, fps=None, viscosity_mPas=None,
                      config=None, fmt="parquet") -> dict:
    """Do what ``rbcvision process`` does for one recording; the default task body.

    Parameters
    ----------
    path : str
        The recording.
    out_dir : str
        Its output folder, written atomically by :meth:`ProcessResult.write`.
    um_per_px, fps : float or None
        Calibration from the manifest (None: sidecar, then file metadata).
    viscosity_mPas : float or None
        Medium viscosity, for the capillary number.
    config : PipelineConfig
    fmt : str
        Table format.

    Returns
    -------
    dict
        ``frames``: frames processed (summary ``frames_read``).
    """
    from ..pipeline import process_video, resolve_calibration

    calibration = resolve_calibration(path, um_per_px=um_per_px, fps=fps)
    # one single-threaded worker per core: the pipeline's helper threads would only
    # oversubscribe the cores (measured: 2 workers slower than 1 on 2 cores)
    result = process_video(path, calibration=calibration, config=config,
                           viscosity_mPas=viscosity_mPas, threads=False)
    result.write(out_dir, fmt=fmt)
    return {"frames": int(result.summary.get("frames_read", 0))}


def run_batch(manifest, out_dir, *, config=None, params: BatchParams = BatchParams(),
              client=None, scheduler: str | None = None, workers: int | None = None,
              process_one: Callable | None = None, progress: bool = False,
              on_result: Callable[[dict], None] | None = None) -> BatchReport:
    """Process every recording of a manifest on dask.distributed.

    Parameters
    ----------
    manifest : str, Path or DataFrame
        The manifest CSV, or the table :func:`rbcvision.manifest.read_manifest` returns.
    out_dir : str or Path
        Output folder (created); see the module docstring for its layout.
    config : PipelineConfig, str or Path, optional
        Settings for every recording (a TOML path is read); default: the defaults.
    params : BatchParams
        Retries, worker deaths allowed, table format.
    client : distributed.Client, optional
        Run on this client; otherwise one is opened from ``scheduler``/``workers``
        (:func:`~rbcvision.batch.tasks.open_client`; ``scheduler="sync"`` runs here).
    process_one : callable, optional
        ``process_one(path, out_dir, *, um_per_px, fps, viscosity_mPas, config, fmt)
        -> dict`` that writes ``out_dir`` atomically and returns at least
        ``frames``. Default: :func:`process_recording` (the real pipeline).
    progress : bool
        tqdm bar (for the command line).
    on_result : callable, optional
        Called here with each recording's record (dict with ``key``, ``status``,
        ...) as it arrives.

    Returns
    -------
    BatchReport
    """
    from ..config import PipelineConfig
    from ..manifest import read_manifest

    started = time.time()
    table = manifest if isinstance(manifest, pd.DataFrame) else read_manifest(manifest)
    if config is None:
        config = PipelineConfig()
    elif not isinstance(config, PipelineConfig):
        config = PipelineConfig.from_toml(config)
    process_one = process_one or process_recording
    out = Path(out_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)

    records: dict[str, dict] = {}
    jobs = []
    for row in table.itertuples(index=False):
        planned, early = _plan(row, out, config, params, process_one)
        if early is not None:
            records[row.key] = early
        else:
            jobs.extend(planned)
    for key, rec in records.items():
        _report(rec, on_result)
        log.info("%s: %s", key, rec["status"] if rec["status"] == "skipped"
                 else f"failed: {rec['reason']}")
    for job in jobs:
        _reset(out, job)

    task = functools.partial(_run_job, process_one=process_one)
    interrupted = True
    nothing_to_do = not jobs and client is None
    with (contextlib.nullcontext(client) if client is not None or scheduler == SYNC
          or nothing_to_do else open_client(scheduler, workers=workers,
                                            allowed_failures=params.allowed_failures)) as active:
        scheduler_info = (describe_client(active) if not nothing_to_do else
                          {"kind": "none (nothing to do)", "address": "", "workers": 0,
                           "threads": 0})
        if active is not None and process_one is process_recording:
            # Import the stages on every worker now, so that no recording's frames/s
            # carries the import time.
            active.run(_import_stages)
        chunks_done: dict[str, list] = {}
        run = functools.partial(map_tasks, task, client=active,
                                scheduler=SYNC if active is None else None,
                                retries=params.retries, progress=progress)

        def collect(outcome):
            if isinstance(outcome.item, ChunkJob):
                _collect_chunk(outcome, out, chunks_done, records, on_result)
                return
            rec = _record(outcome, out)
            records[rec["key"]] = rec
            _log_line(rec)
            _report(rec, on_result)

        try:
            run(jobs, on_done=collect, description="recordings")
            stitches = [_stitch_job(parts) for key, parts in chunks_done.items()
                        if key not in records]
            if stitches:
                run(stitches, on_done=collect, description="stitching")
            interrupted = False
        finally:
            report = _finish(table, records, out, started, interrupted, scheduler_info,
                             params, config, manifest)
    return report


def _import_stages() -> None:
    import trackpy

    from .. import background, channel, clusters, flow, link, measure, pipeline, reading, segment

    del background, channel, clusters, flow, link, measure, pipeline, reading, segment, trackpy


def _collect_chunk(outcome, out: Path, chunks_done: dict, records: dict, on_result) -> None:
    """Keep a finished chunk; a failed chunk fails its recording (once)."""
    job: ChunkJob = outcome.item
    key = job.recording.key
    if key in records:  # an earlier chunk of it failed already
        return
    value = outcome.value if outcome.ok else {"status": "failed", "reason": outcome.error}
    if value["status"] == "failed":
        c = job.chunk
        rec = _failure(key, job.recording.path, f"chunk {c.index} (frames {c.own_start}-"
                       f"{c.own_stop}): {value['reason']}", _count_attempts(out, job.key))
        records[key] = rec
        _log_line(rec)
        _report(rec, on_result)
        return
    parts = chunks_done.setdefault(key, [])
    parts.append((job, value))


def _stitch_job(parts) -> StitchJob:
    parts = sorted(parts, key=lambda p: p[0].chunk.index)
    first = parts[0][0]
    if len(parts) != first.n_chunks:
        raise AssertionError(f"{first.recording.key}: {len(parts)} of {first.n_chunks} chunks")
    return StitchJob(first.recording, tuple(j.chunk for j, _ in parts),
                     float(sum(v.get("seconds", 0.0) for _, v in parts)),
                     float(max(v.get("peak_rss_mb", math.nan) for _, v in parts)))


def _plan(row, out: Path, config, params: BatchParams, process_one):
    """Build the job of one manifest row, or its record if it needs no task."""
    um, fps, visc = (_opt(row.um_per_px), _opt(row.fps), _opt(row.viscosity_mPas))
    settings = {"config": config.to_dict(), "um_per_px": um, "fps": fps,
                "viscosity_mPas": visc, "fmt": params.fmt, "rbcvision": __version__,
                "process_one": _qualname(process_one)}
    try:
        input_sum = fpr.input_checksum(row.path)
    except OSError as exc:
        return None, _failure(row.key, row.path, f"{type(exc).__name__}: cannot read "
                              f"{row.path} ({exc.strerror})", attempts=0)
    fp = fpr.fingerprint(input_sum, fpr.settings_hash(settings))
    if fpr.is_done(out, row.key, fp):
        marker = fpr.read_marker(out, row.key) or {}
        return None, {**_pick(marker), "key": row.key, "path": row.path, "status": "skipped"}
    job = RecordingJob(key=row.key, path=row.path, out_dir=str(out), fingerprint=fp,
                       um_per_px=um, fps=fps, viscosity_mPas=visc, config=config,
                       fmt=params.fmt)
    chunks = _chunks_of(row.path, config, params) if params.split_frames else []
    if len(chunks) > 1:
        return [ChunkJob(job, c, len(chunks)) for c in chunks], None
    return [job], None


def _chunks_of(path, config, params: BatchParams) -> list:
    """The chunks of a long recording (here, to plan; reading only its frame count)."""
    from ..reading import open_recording
    from .chunks import plan_chunks

    try:
        with open_recording(path, params=config.read) as rec:
            n = rec.n_frames
    except RbcVisionError:
        return []  # the task reports what is wrong with the file
    return plan_chunks(n, read=config.read, split_frames=params.split_frames,
                       overlap=params.chunk_overlap)


def _reset(out: Path, job) -> None:
    """Before a recording is (re)done: drop its marker, stale partial folders, attempts.

    Finished chunks of a long recording keep their markers: a rerun after an
    interruption reuses them.
    """
    key = job.recording.key if isinstance(job, ChunkJob) else job.key
    fpr.clear_marker(out, key)
    for final in (out / key, job.folder if isinstance(job, ChunkJob) else None):
        if final is not None and final.parent.is_dir():
            for stale in final.parent.glob(f".{final.name}.partial-*"):
                shutil.rmtree(stale, ignore_errors=True)
    for k in (job.key, f".chunks/{key}/stitch"):
        shutil.rmtree(_attempts_dir(out, k), ignore_errors=True)


def _attempts_dir(out: Path, key: str) -> Path:
    # ".d" keeps the attempts of "a" apart from those of a recording "a/b".
    return out / ".batch" / "attempts" / f"{key}.d"


def _run_job(job, *, process_one: Callable) -> dict:
    """Task body, on a worker: a recording, a chunk of one, or the stitching of its chunks."""
    try:
        if isinstance(job, ChunkJob):
            return _run_chunk(job, process_one)
        if isinstance(job, StitchJob):
            return _run_stitch(job, process_one)
        return _run_recording(job, process_one)
    except _FINAL_ERRORS as exc:
        return {"status": "failed", "reason": f"{type(exc).__name__}: {exc}"}


def _note_attempt(out: Path, key: str) -> int:
    """Count one more start of ``key`` (a file per attempt: workers share no memory)."""
    attempts = _attempts_dir(out, key)
    attempts.mkdir(parents=True, exist_ok=True)
    (attempts / uuid.uuid4().hex).touch()
    return _count_attempts(out, key)


def _run_recording(job: RecordingJob, process_one: Callable) -> dict:
    out = Path(job.out_dir)
    if fpr.is_done(out, job.key, job.fingerprint):
        # An earlier attempt finished but its result was lost with its worker.
        return {**_pick(fpr.read_marker(out, job.key) or {}), "status": "done"}
    attempt = _note_attempt(out, job.key)
    _reset_peak_rss()
    t0 = time.perf_counter()
    info = process_one(job.path, str(out / job.key), um_per_px=job.um_per_px, fps=job.fps,
                       viscosity_mPas=job.viscosity_mPas, config=job.config,
                       fmt=job.fmt) or {}
    return _mark_done(job, int(info.get("frames", 0)), time.perf_counter() - t0, attempt)


def _mark_done(job: RecordingJob, frames: int, seconds: float, attempt: int,
               **extra) -> dict:
    stats = {"seconds": seconds, "frames": frames,
             "frames_per_s": frames / seconds if seconds > 0 else math.nan,
             "peak_rss_mb": _peak_rss_mb(), "attempt": attempt, "finished": _now_iso()}
    stats.update(extra)
    fpr.write_marker(job.out_dir, job.key, job.fingerprint, stats)
    return {**stats, "status": "done"}


def _run_chunk(job: ChunkJob, process_one: Callable) -> dict:
    from .chunks import chunk_config

    rec, out = job.recording, Path(job.recording.out_dir)
    if fpr.is_done(out, job.key, job.fingerprint, folder=job.folder):
        return {**_pick(fpr.read_marker(out, job.key) or {}), "status": "done"}
    _note_attempt(out, job.key)
    _reset_peak_rss()
    t0 = time.perf_counter()
    info = process_one(rec.path, str(job.folder), um_per_px=rec.um_per_px, fps=rec.fps,
                       viscosity_mPas=rec.viscosity_mPas,
                       config=chunk_config(rec.config, job.chunk), fmt="parquet") or {}
    seconds = time.perf_counter() - t0
    stats = {"seconds": seconds, "frames": int(info.get("frames", 0)),
             "peak_rss_mb": _peak_rss_mb(), "finished": _now_iso()}
    fpr.write_marker(out, job.key, job.fingerprint, stats)
    return {**stats, "status": "done"}


def _run_stitch(job: StitchJob, process_one: Callable) -> dict:
    from .chunks import check_channels, read_chunk, stitch

    rec, out = job.recording, Path(job.recording.out_dir)
    if fpr.is_done(out, rec.key, rec.fingerprint):
        return {**_pick(fpr.read_marker(out, rec.key) or {}), "status": "done"}
    attempt = _note_attempt(out, job.key)
    folders = [ChunkJob(rec, c, len(job.chunks)).folder for c in job.chunks]
    _reset_peak_rss()
    t0 = time.perf_counter()
    parts = [read_chunk(f, c) for f, c in zip(folders, job.chunks, strict=True)]
    why = check_channels(parts)
    if why is None:
        result = stitch(parts, viscosity_mPas=rec.viscosity_mPas, config=rec.config)
        result.write(out / rec.key, fmt=rec.fmt)
        frames, note = int(result.summary["frames_read"]), ""
        seconds = job.seconds + time.perf_counter() - t0
    else:  # chunks disagree on the channels: their tracks cannot be joined
        log.warning("%s: %s; processing it whole instead", rec.key, why)
        _reset_peak_rss()
        t0 = time.perf_counter()
        info = process_one(rec.path, str(out / rec.key), um_per_px=rec.um_per_px, fps=rec.fps,
                           viscosity_mPas=rec.viscosity_mPas, config=rec.config,
                           fmt=rec.fmt) or {}
        frames, note = int(info.get("frames", 0)), f"not stitched ({why}): processed whole"
        seconds = job.seconds + time.perf_counter() - t0
    stats = _mark_done(rec, frames, seconds, attempt, chunks=len(job.chunks),
                       peak_rss_mb=max(job.peak_rss_mb, _peak_rss_mb()),
                       **({"note": note} if note else {}))
    for f, c in zip(folders, job.chunks, strict=True):
        shutil.rmtree(f, ignore_errors=True)
        fpr.clear_marker(out, ChunkJob(rec, c, len(job.chunks)).key)
    return stats


def _record(outcome, out: Path) -> dict:
    job = outcome.item
    attempts = _count_attempts(out, job.key)
    if isinstance(job, StitchJob):
        job = job.recording
    if not outcome.ok:
        return _failure(job.key, job.path, outcome.error, attempts)
    value = dict(outcome.value)
    if value["status"] == "failed":
        return _failure(job.key, job.path, value["reason"], attempts)
    return {**value, "key": job.key, "path": job.path, "attempts": attempts,
            "worker": outcome.worker}


def _count_attempts(out: Path, key: str) -> int:
    d = _attempts_dir(out, key)
    return sum(1 for p in d.iterdir() if p.is_file()) if d.is_dir() else 0


def _failure(key, path, reason, attempts) -> dict:
    return {"key": key, "path": path, "status": "failed", "reason": reason,
            "attempts": int(attempts)}


def _pick(marker: dict) -> dict:
    keys = ("seconds", "frames", "frames_per_s", "peak_rss_mb", "finished", "chunks", "note")
    return {k: marker[k] for k in keys if k in marker}


def _report(rec: dict, on_result) -> None:
    if on_result is not None:
        on_result(rec)


def _log_line(rec: dict) -> None:
    if rec["status"] == "done":
        log.info("%s: %d frames in %.1f s (%.1f frames/s, attempt %d, %s)", rec["key"],
                 rec.get("frames", 0), rec.get("seconds", math.nan),
                 rec.get("frames_per_s", math.nan), rec.get("attempts", 1),
                 rec.get("worker", ""))
    else:
        log.warning("%s: failed after %d attempt(s): %s", rec["key"], rec.get("attempts", 0),
                    rec.get("reason", ""))


def _finish(table, records, out: Path, started, interrupted, scheduler_info, params,
            config, manifest) -> BatchReport:
    """Write failures.csv and batch.json (also after an interruption)."""
    ordered = [records[k] for k in table["key"] if k in records]
    failed = [r for r in ordered if r["status"] == "failed"]
    failures = pd.DataFrame([{c: r.get(c) for c in FAILURE_COLUMNS} for r in failed],
                            columns=list(FAILURE_COLUMNS))
    write_table(failures, out / "failures.csv", fmt="csv")
    wall = time.time() - started
    done = [r["key"] for r in ordered if r["status"] == "done"]
    skipped = [r["key"] for r in ordered if r["status"] == "skipped"]
    frames = sum(int(records[k].get("frames", 0)) for k in done)
    record = {
        "manifest": str(manifest) if not isinstance(manifest, pd.DataFrame) else None,
        "out": str(out),
        "started": _iso(started),
        "finished": _now_iso(),
        "wall_s": wall,
        "interrupted": interrupted,
        "counts": {"recordings": len(table), "done": len(done), "skipped": len(skipped),
                   "failed": len(failed), "not_run": len(table) - len(ordered)},
        "frames_processed": frames,
        "frames_per_s": frames / wall if wall > 0 else math.nan,
        "recordings": [{k: r.get(k) for k in ("key", "status", "frames", "seconds",
                                               "frames_per_s", "attempts", "worker",
                                               "peak_rss_mb", "chunks", "note", "reason")
                        if k in r}
                       for r in ordered],
        "scheduler": scheduler_info,
        "params": dataclasses.asdict(params),
        "config": config.to_dict(),
        "versions": versions("dask", "distributed"),
    }
    write_json(record, out / "batch.json")
    return BatchReport(out_dir=out, done=done, skipped=skipped, failures=failures,
                       record=record)


def _opt(value) -> float | None:
    try:
        value = float(value)
    except (TypeError, ValueError):
        return None
    return value if math.isfinite(value) else None


def _qualname(fn) -> str:
    fn = getattr(fn, "func", fn)  # functools.partial
    return f"{getattr(fn, '__module__', '')}.{getattr(fn, '__qualname__', repr(fn))}"


def _reset_peak_rss() -> None:
    """Restart this process's peak-memory count (Linux), so each recording gets its own."""
    with contextlib.suppress(OSError):
        Path("/proc/self/clear_refs").write_text("5")


def _peak_rss_mb() -> float:
    """Peak resident memory of this (worker) process since the last reset, in MiB.

    ``VmHWM`` on Linux (``ru_maxrss`` would include the peak of the process that
    spawned the worker); ``ru_maxrss`` elsewhere (peak of the worker's life).
    """
    with contextlib.suppress(OSError, ValueError, StopIteration):
        status = Path("/proc/self/status").read_text().splitlines()
        line = next(x for x in status if x.startswith("VmHWM:"))
        return int(line.split()[1]) / 1024
    try:
        import resource
    except ImportError:  # Windows
        return math.nan
    kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return kb / 1024 if sys.platform != "darwin" else kb / 2**20


def _now_iso() -> str:
    return _iso(time.time())


def _iso(t: float) -> str:
    return datetime.datetime.fromtimestamp(t, tz=datetime.UTC).isoformat(timespec="seconds")
