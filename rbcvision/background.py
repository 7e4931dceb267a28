"""Background model: what does not move (walls, dust, stuck debris).

Stage not built yet: only its parameters are defined (see the measurement issue).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class BackgroundParams:
    """Parameters of this stage; every field is a TOML key of its table."""

    n_samples: int = 64
    """Frames sampled for the temporal median."""
