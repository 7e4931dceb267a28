"""Find the channels: walls, axis, orientation, several per view.

Stage not built yet: only its parameters are defined (see the measurement issue).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class ChannelParams:
    """Parameters of this stage; every field is a TOML key of its table."""

    max_tilt_deg: float = 5.0
    """Largest tilt of a channel from the image axes that is searched for."""
