"""Segment every cell with its outline and split adhering cells.

Stage not built yet: only its parameters are defined (see the measurement issue).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class SegmentParams:
    """Parameters of this stage; every field is a TOML key of its table."""

    subpixel: bool = True
    """Refine outlines to sub-pixel edges."""
