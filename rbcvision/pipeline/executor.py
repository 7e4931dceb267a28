"""How the chunks are computed: in this thread, in worker threads or in a forked process.

The stage order (:mod:`rbcvision.pipeline.run`) hands :class:`ChunkExecutor` a
work callable and the frozen context it reads; the executor runs the work on
each chunk submitted, where there is a core for it, and hands back jobs whose
``result()`` the caller collects in submission order (the results are those of
a serial run). A reader thread decodes ahead; a pool of worker threads, or a
forked worker process fed through shared memory, computes chunks while the
caller collects others. :class:`CpuProbe` tells whether the machine has a core
to spare.
"""

from __future__ import annotations

import contextlib
import logging
import math
import mmap
import multiprocessing
import os
import signal
import threading
import time
import warnings
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from .work import ChunkResult

log = logging.getLogger(__name__)

# The frames of the last this-many chunks go in half-size chunks (in every mode, so
# that the tables do not depend on it): both cores then run out of work within a
# quarter chunk of each other instead of half a chunk (~0.2 s at 2.5 ms a frame).
_TAIL_CHUNKS = 2
# Auto mode computes chunks in parallel only if at least this much of a core was
# idle while the background was estimated (on one core): on a machine that other
# sessions keep busy, a second process or thread only splits our share of the CPU
# (measured: 110 frames/s in process mode against 177 serial at a load of 6).
_MIN_IDLE_CORES = 0.5
# Chunks decoded ahead by the reader thread (memory: this many chunks more).
_PREFETCH_CHUNKS = 1
# Cores this process may run on.
_CORES = max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
             else (os.cpu_count() or 1))
# Worker threads computing whole chunks (foreground, empty test, detections) at
# once, one per core up to two (or ``jobs``); as many chunks are in flight
# (memory: a foreground chunk each).
_WORKERS = min(2, _CORES)
# Process mode (``process_video(processes=...)``): detect_cells holds the GIL, so
# a second thread gains nothing; a forked worker process computes chunks while
# this process computes others and collects. Auto mode only from this many
# frames (below, the fork and pickling are not worth it) ...
_PROCESS_MIN_FRAMES = 300
# ... and the worker gets a chunk while it has fewer than this many queued, else
# this process computes the chunk itself (keeps both cores busy, whichever is
# slower); chunks in flight beyond the one collected, this many + 1.
_PROCESS_QUEUE = 2


class ChunkExecutor:
    """Runs ``work(context, frames, index, keep_fg)`` on chunks where there is a core.

    Parameters
    ----------
    work : callable
        The per-chunk work (:func:`rbcvision.pipeline.work.chunk_work`); thread-safe
        and reading nothing but ``context`` and its arguments.
    context : object
        What ``work`` reads (frozen; a forked worker inherits it, unpickled).
    threads : bool
        Use worker threads or a worker process (False: every chunk here, serially).
    processes : bool or None
        Fork a worker process: True whenever possible (with a warning where not),
        False never, None (auto) when there are two cores, at least
        ``_PROCESS_MIN_FRAMES`` frames and the other core was idle.
    n_frames : int
        Frames to be processed (auto mode forks only for enough of them).
    slot_bytes : int
        Bytes of one shared-memory slot for a chunk's frames.
    idle_cores : float or None
        Idle cores measured by a :class:`CpuProbe` (None: unknown).
    jobs : int
        Cores the run may use (capped at the cores this process may run on): 1
        serial, with OpenCV single-threaded until :meth:`close`; 2 or more in
        parallel (a worker process where ``processes`` allows and forking is safe,
        else that many worker threads) however busy the machine; 0 (default)
        automatic, as described under ``processes``.

    Attributes
    ----------
    mode : {"process", "threads", "serial"}
        How the chunks are computed.
    depth : int
        Chunks to keep in flight beyond the one being collected.
    prefetch : int
        Chunks for the reader thread to decode ahead.
    """

    def __init__(self, work: Callable, context, *, threads: bool, processes: bool | None,
                 n_frames: int, slot_bytes: int, idle_cores: float | None, jobs: int = 0):
        self.work, self.context, self.idle_cores = work, context, idle_cores
        self.jobs = min(jobs, _CORES)   # 0: automatic
        threads = threads and self.jobs != 1
        # Forked before any thread of ours starts (reader, pool, tqdm's monitor): the
        # child inherits the context and the compiled numba kernels, so starting costs
        # ~15 ms and nothing is pickled but the chunks.
        self.process = self._start_process(processes, n_frames, slot_bytes) \
            if threads else None
        if self.process is None and threads and processes is None and self._busy():
            threads = False   # neither a process nor threads would get a core
        self.mode = ("process" if self.process is not None else
                     "threads" if threads else "serial")
        # With threads and no process: a pool of workers computes whole chunks
        # (OpenCV, decoding and nogil kernels run on both cores). With a worker
        # process instead, the caller's thread computes the chunks it has no room for.
        workers = self.jobs or _WORKERS
        self.pool = (ThreadPoolExecutor(workers, thread_name_prefix="rbcvision-detect")
                     if threads and self.process is None else None)
        self.depth = (_PROCESS_QUEUE + 1 if self.process is not None
                      else workers if threads else 0)
        self.prefetch = _PREFETCH_CHUNKS if threads else 0
        self.chunks_in_process = 0
        # jobs=1 means one core: OpenCV's own pool (a worker per core) would use the
        # other one inside blurs and labelling. Given back at close.
        self._cv_threads = _limit_opencv(1) if self.jobs == 1 else None

    @property
    def parallel(self) -> dict:
        """How the chunks are computed (summary ``parallel``)."""
        return {"mode": self.mode, "idle_cores": self.idle_cores}

    def submit(self, frames: np.ndarray, index: np.ndarray, keep_fg: bool):
        """Start the work on a chunk (in the process, the pool, or now in this thread).

        Returns
        -------
        job
            A :class:`ChunkResult` or something whose ``result()`` waits for one.
        """
        if self.process is not None and self.process.queued() < _PROCESS_QUEUE:
            return self.process.submit(frames, index, keep_fg)
        if self.pool is None:
            return self.work(self.context, frames, index, keep_fg)
        return self.pool.submit(self.work, self.context, frames, index, keep_fg)

    @staticmethod
    def result(job) -> ChunkResult:
        """Wait for a job returned by :meth:`submit`."""
        return job.result() if hasattr(job, "result") else job

    def close(self, *, abort: bool = False):
        """Stop the pool and end the worker process (terminated when ``abort``)."""
        if self.pool is not None:
            self.pool.shutdown(wait=True, cancel_futures=True)
        if self.process is not None:
            self.process.close(abort=abort)
            self.chunks_in_process = self.process.n_sent
        if self._cv_threads is not None:
            import cv2

            cv2.setNumThreads(self._cv_threads)
            self._cv_threads = None

    def _start_process(self, want: bool | None, n_frames: int, slot_bytes: int):
        """The forked chunk worker if process mode applies and it starts, else None."""
        if want is False or (want is None and not self.jobs and (
                n_frames < _PROCESS_MIN_FRAMES or _WORKERS < 2 or self._busy())):
            return None
        why = _fork_unsafe()
        if why is None:
            try:
                return _ChunkProcess(self.work, self.context, slot_bytes)
            except (OSError, RuntimeError, AssertionError) as exc:  # start-up failure
                why = f"the worker process did not start ({exc})"
        if want:   # (asked for by processes=True; jobs >= 2 allows threads as well)
            warnings.warn(f"processes=True: {why}; computing the chunks on threads instead",
                          stacklevel=5)
        else:
            log.info("no worker process: %s", why)
        return None

    def _busy(self) -> bool:
        """Automatic mode and less than ``_MIN_IDLE_CORES`` core was idle while the
        background was estimated."""
        idle = self.idle_cores
        return (not self.jobs and idle is not None and _WORKERS >= 2
                and idle < _MIN_IDLE_CORES)


class CpuProbe:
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


def split_tail(chunks, n_frames: int, chunk: int, step: int):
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


def _limit_opencv(n: int) -> int:
    """Let OpenCV use ``n`` threads; return its setting before."""
    import cv2

    before = cv2.getNumThreads()
    cv2.setNumThreads(n)
    return before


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
    """A forked worker process computing ``work(context, ...)`` of chunks sent to it.

    Why fork: the child inherits the context (background, channels, settings) and
    the compiled kernels, where 'spawn' would import everything again and pickle
    the background. Per chunk, the frames go in through one of ``_PROCESS_QUEUE``
    shared-memory slots (one memcpy, where pickling them through the pipe made
    the process mode slower than serial) and the :class:`ChunkResult` comes back
    pickled over a pipe (small), with the foreground, while the flow needs it, in
    a shared slot too (``fg_slots``). Results arrive in submission order; the
    child's warnings are re-raised here with their chunk, its exceptions raised
    here at collection. Measured costs: docs/pipeline.md.

    Parameters
    ----------
    work : callable
        ``work(context, frames, index, keep_fg) -> ChunkResult``.
    context : object
        What ``work`` reads (inherited by the child through the fork).
    slot_bytes : int
        Bytes of each frame slot (the foreground slots are half as large).
    """

    def __init__(self, work: Callable, context, slot_bytes: int):
        ctx = multiprocessing.get_context("fork")
        self.conn, child = ctx.Pipe()
        # anonymous MAP_SHARED maps, inherited by the child; pages used when touched.
        # Frames in, and the foreground (float32, half a frame slot) back.
        self.slots = [mmap.mmap(-1, max(slot_bytes, 1)) for _ in range(_PROCESS_QUEUE)]
        self.fg_slots = [mmap.mmap(-1, max(slot_bytes // 2, 1))
                         for _ in range(_PROCESS_QUEUE)]
        self.proc = ctx.Process(target=_worker_loop,
                                args=(work, context, child, self.slots, self.fg_slots),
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

    def result(self, seq: int) -> ChunkResult:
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

    def result(self) -> ChunkResult:
        return self.worker.result(self.seq)


def _worker_loop(work: Callable, context, conn, slots: list, fg_slots: list):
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
                res = work(context, frames, index, keep_fg)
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
