"""Compose the stages: from a recording to the output tables.

One room per job:

- :mod:`~rbcvision.pipeline.run`: the stage order (:func:`process_video`);
- :mod:`~rbcvision.pipeline.result`: what a run gives and how it is written
  (:class:`ProcessResult`);
- :mod:`~rbcvision.pipeline.work`: the work on one chunk of frames (foreground,
  the segmentation's cheap empty-frame test, detections);
- :mod:`~rbcvision.pipeline.executor`: where the chunks are computed (threads, a
  forked worker process with shared memory, the CPU probe);
- :mod:`~rbcvision.pipeline.tables`: the public tables and their inverse;
- :mod:`~rbcvision.pipeline.diagnostics`: the summary and its notes;
- :mod:`~rbcvision.pipeline.calibration`: where the calibration comes from.
"""

from __future__ import annotations

from .calibration import resolve_calibration
from .run import ProcessResult, process_video
from .tables import internal_cells, public_cells, public_clusters, public_pairs, public_tracks

__all__ = ["ProcessResult", "internal_cells", "process_video", "public_cells",
           "public_clusters", "public_pairs", "public_tracks", "resolve_calibration"]
