"""Pixel and frame units to physical units, in one place.

Stages work in pixels and frame indices; the public tables spell out physical
units. :class:`Calibration` is the only place that converts between them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .errors import RbcVisionError


@dataclass(frozen=True)
class Calibration:
    """Spatial and temporal scale of a recording.

    Parameters
    ----------
    um_per_px : float or None
        Pixel size in micrometres. ``None`` when unknown: physical lengths are NaN.
    fps : float or None
        Frame rate in frames per second. ``None`` when unknown: velocities are NaN.
    source : str
        Where the numbers came from ("cli", "sidecar", "metadata", "none").

    See Also
    --------
    rbcvision.pipeline.resolve_calibration : a recording's calibration from the
        command line, its sidecar and its metadata.
    """

    um_per_px: float | None = None
    fps: float | None = None
    source: str = "none"

    def __post_init__(self):
        for name in ("um_per_px", "fps"):
            value = getattr(self, name)
            if value is None:
                continue
            try:
                value = float(value)
            except (TypeError, ValueError):
                raise RbcVisionError(f"{name} must be a number, got {value!r}") from None
            if not math.isfinite(value) or value <= 0:
                raise RbcVisionError(
                    f"{name} must be a positive finite number, got {value!r}; "
                    "give the true calibration or leave it out to work in pixels"
                )
            object.__setattr__(self, name, value)

    @property
    def spatial(self) -> bool:
        """True when lengths can be given in micrometres."""
        return self.um_per_px is not None

    @property
    def temporal(self) -> bool:
        """True when times can be given in seconds."""
        return self.fps is not None

    def um(self, px):
        """Convert a length (scalar or array) from pixels to micrometres (NaN if unknown)."""
        return px * (self.um_per_px if self.spatial else math.nan)

    def um2(self, px2):
        """Convert an area from square pixels to square micrometres (NaN if unknown)."""
        return px2 * (self.um_per_px**2 if self.spatial else math.nan)

    def px(self, um):
        """Convert a length from micrometres to pixels (NaN if unknown)."""
        return um / (self.um_per_px if self.spatial else math.nan)

    def um_per_s(self, px_per_frame):
        """Convert a velocity from pixels per frame to micrometres per second."""
        scale = self.um_per_px * self.fps if (self.spatial and self.temporal) else math.nan
        return px_per_frame * scale

    def seconds(self, frames):
        """Convert a frame count to seconds (NaN if the frame rate is unknown)."""
        return frames / (self.fps if self.temporal else math.nan)

    def to_dict(self) -> dict:
        """``um_per_px``, ``fps`` and ``source`` (for ``summary.json``)."""
        return {"um_per_px": self.um_per_px, "fps": self.fps, "source": self.source}
