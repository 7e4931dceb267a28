"""Many recordings, and any other list of tasks, on dask.distributed.

:func:`run_batch` processes every recording of a manifest (``rbcvision batch``);
:func:`map_tasks` is the generic one-task-per-item layer that the simulator's
paper sweep and the benchmarks use, so that only this subpackage imports dask.
"""

from .runner import BatchParams, BatchReport, process_recording, run_batch
from .tasks import SYNC, TaskOutcome, as_mapper, default_workers, map_tasks, open_client

__all__ = ["SYNC", "BatchParams", "BatchReport", "TaskOutcome", "as_mapper", "default_workers",
           "map_tasks", "open_client", "process_recording", "run_batch"]
