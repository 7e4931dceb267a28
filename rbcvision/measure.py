"""Per-cell geometry and shape labels from outlines.

Stage not built yet: only its parameters are defined (see the measurement issue).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class MeasureParams:
    """Parameters of this stage; every field is a TOML key of its table."""

    classify_shapes: bool = True
    """Assign parachute/slipper/bullet/round/other labels."""
