"""Settings of frame reading: which frames, and how many at a time."""

from __future__ import annotations

from dataclasses import dataclass

from ..errors import RbcVisionError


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

    def __post_init__(self):
        if self.chunk_frames < 1:
            raise RbcVisionError(f"read.chunk_frames must be >= 1, got {self.chunk_frames}")
        if self.first_frame < 0:
            raise RbcVisionError(f"read.first_frame must be >= 0, got {self.first_frame}")
        if self.step < 1:
            raise RbcVisionError(f"read.step must be >= 1, got {self.step}")
        if self.last_frame is not None and self.last_frame <= self.first_frame:
            raise RbcVisionError(
                f"read.last_frame ({self.last_frame}) must be after first_frame "
                f"({self.first_frame}); leave it out to read to the end")

