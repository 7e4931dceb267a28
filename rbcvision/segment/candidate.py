"""One traced cell on its way to the detections table, and how it was found."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np


@dataclass(frozen=True, slots=True)
class Candidate:
    """A cell's outline and measurements, and the facts the outline refinement needs.

    Parameters
    ----------
    outline : (K, 2) float64
        ``x, y`` in image px (closed, no repeated vertex).
    measures : dict
        :func:`rbcvision.measure.measure_cell` of ``outline`` (the table's columns).
    channel : int
        Channel id, -1 outside every channel.
    row : int
        Row of the chunk the cell is in.
    frame : int
        Input frame index of that row.
    blob : int
        Index of its labelled region in the frame (cells split from one region share it).
    cut : bool
        A piece of a region split into several cells.
    tilted : bool
        Cut along a tilted contact line (slippers' lopsided cups).
    border : bool
        The outline reaches the image border.
    ring : bool
        Traced as a ring cell (not an absorbing cell's image: never fitted).
    level : float
        Contrast level its outline was traced at.
    """

    outline: np.ndarray
    measures: dict
    channel: int
    row: int
    frame: int
    blob: int
    cut: bool
    tilted: bool
    border: bool
    ring: bool
    level: float

    @property
    def whole(self) -> bool:
        """Its image is one absorbing cell's: alone in its region, not on the border,
        not a ring."""
        return not (self.cut or self.border or self.ring)

    def moved(self, outline: np.ndarray, measures: dict) -> Candidate:
        """The same cell with a refined outline and its measurements."""
        return replace(self, outline=outline, measures=measures)

    def table_row(self) -> dict:
        """Its row of the detections table."""
        return {**self.measures, "channel": self.channel, "outline": self.outline,
                "frame": self.frame, "blob": self.blob}
