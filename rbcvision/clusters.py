"""Clusters by the 1.5-cell-length criterion, pairs and surface gaps.

Stage not built yet: only its parameters are defined (see the measurement issue).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class ClusterParams:
    """Parameters of this stage; every field is a TOML key of its table."""

    length_factor: float = 1.5
    """Consecutive cells cluster when their axial centroid distance is at most
    this times their mean length (Tomaiuolo et al. 2012)."""
    adhering_gap_um: float = 0.5
    """A pair adheres when its axial surface gap is below this (about the optical
    resolution; the paper's simulated adhered pairs sit at 0.48 um)."""
