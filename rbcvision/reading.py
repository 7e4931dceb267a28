"""Read frames lazily from videos, multi-page TIFFs and image folders.

Stage not built yet: only its parameters are defined (see the measurement issue).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class ReadParams:
    """Parameters of this stage; every field is a TOML key of its table."""

    chunk_frames: int = 256
    """Frames read and processed together; bounds memory."""
    first_frame: int = 0
    """First frame to process (0-based)."""
    last_frame: int | None = None
    """Frame to stop before; None reads to the end."""
    step: int = 1
    """Process every ``step``-th frame (frame skipping for speed)."""
