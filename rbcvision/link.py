"""Link detections into tracks with trackpy, using the estimated flow.

Stage not built yet: only its parameters are defined (see the measurement issue).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class LinkParams:
    """Parameters of this stage; every field is a TOML key of its table."""

    memory: int = 1
    """Frames a cell may vanish for and keep its id."""
