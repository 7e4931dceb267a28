"""Run one function over many items on dask.distributed, keeping every outcome.

:func:`map_tasks` is the generic layer the batch runner, the simulator's paper
sweep and the benchmarks share: one task per item, retried on exceptions, moved
to another worker when its worker dies, and an outcome per item whatever
happened, so one bad item never stops the others. Callers hand it a plain
function; only this module imports dask.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import math
import os
import time
import uuid
from collections.abc import Callable, Iterable, Iterator
from typing import Any

from ..errors import RbcVisionError

log = logging.getLogger(__name__)

SYNC = "sync"
"""Scheduler name that runs every task in this process, one after another (no dask)."""


@dataclasses.dataclass
class TaskOutcome:
    """What became of one item.

    Attributes
    ----------
    index : int
        Position of the item in the input.
    item : object
        The item itself.
    value : object
        ``fn(item)`` when it succeeded, else None.
    error : str or None
        ``"ExceptionType: message"`` of the last failure when every attempt failed
        (``KilledWorker`` when its workers kept dying), else None.
    seconds : float
        Wall time of the successful attempt on its worker (NaN if none).
    worker : str
        Address of the worker that ran the successful attempt ("" if none).
    """

    index: int
    item: Any
    value: Any = None
    error: str | None = None
    seconds: float = math.nan
    worker: str = ""

    @property
    def ok(self) -> bool:
        return self.error is None


def default_workers() -> int:
    """Number of CPU cores this process may use (one single-threaded worker each)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def import_distributed():
    """Import dask.distributed, or say how to install it."""
    try:
        import distributed
    except ImportError:
        raise RbcVisionError("dask.distributed is not installed; install it with "
                             "pip install 'rbcvision[dask]' or use scheduler='sync'") from None
    return distributed


@contextlib.contextmanager
def open_client(scheduler: str | None = None, *, workers: int | None = None,
                memory_limit: str | float | None = "auto",
                allowed_failures: int = 3, timeout: float = 30.0) -> Iterator[Any]:
    """Connect to a dask scheduler, or start a LocalCluster sized to this machine.

    Parameters
    ----------
    scheduler : str or None
        Address of a running scheduler (``tcp://host:8786``), or a scheduler
        file (``*.json``, as written by ``dask scheduler --scheduler-file``);
        None starts a LocalCluster, :data:`SYNC` yields None (run in-process).
    workers : int or None
        LocalCluster worker processes (default: one per core). Each has one
        thread: the stages are CPU-bound numpy/numba code that holds the GIL in
        places, so processes scale and threads would not.
    memory_limit : str, float or None
        Per-worker memory limit of the LocalCluster ("auto": RAM / workers). A
        worker above 95 % of it is restarted by its nanny and its task moved on.
    allowed_failures : int
        Worker deaths a task may survive before it is failed as ``KilledWorker``
        (LocalCluster only; an external scheduler uses its own setting).
    timeout : float
        Seconds to wait for an external scheduler.

    Yields
    ------
    distributed.Client or None
    """
    if scheduler == SYNC:
        yield None
        return
    distributed = import_distributed()
    if scheduler:
        kwargs = ({"scheduler_file": scheduler} if str(scheduler).endswith(".json")
                  else {"address": scheduler})
        try:
            client = distributed.Client(**kwargs, timeout=f"{timeout}s")
        except OSError as exc:
            raise RbcVisionError(f"cannot reach the dask scheduler {scheduler!r} ({exc}); "
                                 "check the address or leave --scheduler out to run "
                                 "on this machine") from None
        with client:
            yield client
        return
    import dask

    n = workers or default_workers()
    if n < 1:
        raise RbcVisionError(f"workers must be at least 1, got {n}")
    # The scheduler reads these when it starts; the settings are scoped. Saturation 1.0:
    # a worker holds only the task it runs (tasks are long, prefetching gains nothing),
    # so a worker that dies takes no queued bystander down with it.
    with dask.config.set({"distributed.scheduler.allowed-failures": allowed_failures,
                          "distributed.scheduler.worker-saturation": 1.0}):
        cluster = distributed.LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                           memory_limit=memory_limit,
                                           dashboard_address="127.0.0.1:0")
    with cluster, distributed.Client(cluster) as client:
        yield client


def describe_client(client) -> dict:
    """Scheduler address and worker count/threads, for the batch record."""
    if client is None:
        return {"kind": SYNC, "address": "", "workers": 1, "threads": 1}
    info = client.scheduler_info()
    workers = info.get("workers", {})
    return {"kind": type(getattr(client, "cluster", None)).__name__ if client.cluster
            else "external",
            "address": str(client.scheduler.address),
            "workers": len(workers),
            "threads": int(sum(w.get("nthreads", 0) for w in workers.values()))}


def _timed_call(fn: Callable, item):
    """Run ``fn(item)`` where the task landed; return its value, wall time and worker."""
    t0 = time.perf_counter()
    value = fn(item)
    return value, time.perf_counter() - t0, _worker_address()


def _worker_address() -> str:
    try:
        from distributed import get_worker

        return get_worker().address
    except (ImportError, ValueError):
        return "local"


def map_tasks(fn: Callable[[Any], Any], items: Iterable, *, client=None,
              scheduler: str | None = None, workers: int | None = None, retries: int = 2,
              on_done: Callable[[TaskOutcome], None] | None = None, progress: bool = False,
              description: str = "tasks") -> list[TaskOutcome]:
    """Apply ``fn`` to every item as one dask task each; never lose an outcome.

    Parameters
    ----------
    fn : callable
        ``fn(item) -> value``; pickled to the workers with cloudpickle, so a
        closure or :func:`functools.partial` is fine. It should be idempotent:
        a task whose worker dies is run again elsewhere.
    items : iterable
        Picklable items.
    client : distributed.Client, optional
        Use this client; otherwise one is opened with ``scheduler``/``workers``
        (see :func:`open_client`) and closed at the end.
    scheduler, workers : optional
        Passed to :func:`open_client` when ``client`` is None. ``scheduler="sync"``
        runs the items here, one after another, with the same retry rule.
    retries : int
        Extra attempts after an exception raised by ``fn``. Worker deaths are
        counted separately by the scheduler (``allowed-failures``).
    on_done : callable, optional
        Called in this process with each :class:`TaskOutcome` as it arrives
        (log lines, progress, stopping early by raising).
    progress : bool
        Show a tqdm bar (for command-line use; off in library use).
    description : str
        Label of the bar.

    Returns
    -------
    list of TaskOutcome
        In the order of ``items``. If ``on_done`` raises or the caller is
        interrupted, the tasks still pending are cancelled and the exception
        propagates.
    """
    items = list(items)
    if retries < 0:
        raise RbcVisionError(f"retries must be >= 0, got {retries}")
    if not items:
        return []
    if client is None and scheduler != SYNC:
        with open_client(scheduler, workers=workers) as own:
            return map_tasks(fn, items, client=own, retries=retries, on_done=on_done,
                             progress=progress, description=description)
    from tqdm.auto import tqdm

    outcomes: list[TaskOutcome | None] = [None] * len(items)
    with tqdm(total=len(items), desc=description, unit="task", disable=not progress) as bar:
        stream = (_run_sync(fn, items, retries) if client is None
                  else _run_dask(client, fn, items, retries))
        for outcome in stream:
            outcomes[outcome.index] = outcome
            bar.update(1)
            if on_done is not None:
                on_done(outcome)
    return outcomes


def as_mapper(*, client=None, scheduler: str | None = None, workers: int | None = None,
              retries: int = 1, progress: bool = False, description: str = "tasks"):
    """A ``mapper(fn, items) -> list`` on dask for code that must not import dask.

    Each entry of the list is ``fn(item)``, or the ``"Type: message"`` text of an
    item whose every attempt failed (as :class:`TaskOutcome.error`). Used by the
    simulator's paper sweep (:func:`rbcvision.sim.paper.run_paper`).
    """

    def mapper(fn, items):
        outcomes = map_tasks(fn, items, client=client, scheduler=scheduler, workers=workers,
                             retries=retries, progress=progress, description=description)
        return [o.value if o.ok else o.error for o in outcomes]

    return mapper


def _run_sync(fn, items, retries) -> Iterator[TaskOutcome]:
    for i, item in enumerate(items):
        error = None
        for _ in range(retries + 1):
            try:
                value, seconds, worker = _timed_call(fn, item)
            except Exception as exc:  # any failure of fn is recorded, not raised
                error = _describe(exc)
                continue
            yield TaskOutcome(i, item, value=value, seconds=seconds, worker=worker)
            break
        else:
            yield TaskOutcome(i, item, error=error)


#: times a finished task whose result was lost with its worker is waited for again
_MAX_REQUEUE = 5


def _run_dask(client, fn, items, retries) -> Iterator[TaskOutcome]:
    from distributed import as_completed

    tag = uuid.uuid4().hex[:8]
    futures = [client.submit(_timed_call, fn, item, key=f"rbcvision-{tag}-{i}",
                             retries=retries, pure=False) for i, item in enumerate(items)]
    index = {f.key: i for i, f in enumerate(futures)}
    seen: set[int] = set()
    requeued: dict[int, int] = {}
    done = as_completed(futures)
    try:
        for future in done:
            i = index[future.key]
            if i in seen:  # reported again after its worker died holding the result
                continue
            if future.status in ("lost", "pending") and requeued.get(i, 0) < _MAX_REQUEUE:
                # finished, but its worker died (killed by another task, say) before the
                # result reached us: the scheduler computes it again, so wait for that
                requeued[i] = requeued.get(i, 0) + 1
                done.add(future)
                continue
            seen.add(i)
            if future.status == "finished":
                value, seconds, worker = future.result()
                yield TaskOutcome(i, items[i], value=value, seconds=seconds, worker=worker)
            elif future.status == "error":
                yield TaskOutcome(i, items[i], error=_describe(future.exception()))
            else:  # cancelled by the scheduler, e.g. when it lost the task's data
                yield TaskOutcome(i, items[i], error=f"task {future.status}")
            future.release()
    finally:
        pending = [f for f in futures if f.status == "pending"]
        if pending:
            client.cancel(pending)


def _describe(exc: BaseException) -> str:
    if type(exc).__name__ == "KilledWorker":
        return ("KilledWorker: every worker that ran it died (out of memory, or a crash "
                "in compiled code); see the worker logs")
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__
