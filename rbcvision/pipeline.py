"""Compose the stages: from a recording to the output tables.

Stage not built yet (see the measurement-pipeline issue).
"""

from __future__ import annotations

from .errors import NotBuiltError


def process_video(path, *, calibration=None, config=None):
    """Run every stage on one recording and return its tables (not built yet)."""
    raise NotBuiltError("process_video is not built yet (the measurement-pipeline issue)")
