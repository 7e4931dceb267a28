"""The segmentation's settings: one frozen, validated dataclass (the ``[segment]`` table).

Why each default has its value (the measurements behind them) is in
docs/image_stages.md, "Segmentation settings: where the defaults come from".
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from ..errors import RbcVisionError


@dataclass(frozen=True)
class SegmentParams:
    """Parameters of this stage; every field is a TOML key of its table."""

    subpixel: bool = True
    """Refine outlines to sub-pixel edges (False: contours of the pixel mask)."""
    smooth_px: float = 1.0
    """Gaussian smoothing of the foreground before thresholding (sigma, px; >= 0)."""
    detect_sigma: float = 4.5
    """Detection threshold in noise sigmas of the smoothed foreground (> 0)."""
    min_contrast: float = 0.02
    """Detection threshold floor (contrast units, >= 0)."""
    edge_level: float = 0.5
    """Outline at this fraction of the cell's interior contrast (in (0, 1); 0.5 = true edge)."""
    core_px: float = 4.0
    """Pixels this far inside a region give its interior contrast (px)."""
    min_area_px: float = 40.0
    """Smaller outlines are noise or dust (px^2)."""
    min_area_fraction: float = 0.25
    """Outlines of one region smaller than this fraction of its largest cell (a piece,
    once touching cells are split) are dropped (0-1)."""
    fill_rings: bool = True
    """Outline ring-shaped cells (real bright field: dark rim, pale centre) whole, not
    just the dark crescent of their rim (the ``ring_*`` and ``crescent_*`` keys)."""
    ring_hole_fraction: float = 0.05
    """A region whose closed mask has holes of at least this fraction of its filled
    area may be a ring cell ... (0-1)"""
    ring_cover: float = 0.7
    """... if its half-contrast outlines cover less than this fraction of that area (0-1)."""
    ring_cover_alone: float = 0.45
    """Without holes, a region is a ring cell if its outlines cover less than this
    fraction of it (an absorbing cell's cover only its blur fringe: >= 0.5) ... (0-1)"""
    ring_solidity: float = 0.85
    """... and if that area fills at least this fraction of its convex hull (one cell,
    not touching ones; 0-1)."""
    crescent_hull_ratio: float = 1.8
    """An outline whose convex hull is this many times its area (and with one pocket) is
    the dark crescent of a ring cell whose pale side stays below the threshold: its
    hull is the cell (> 1)."""

    split: bool = True
    """Split touching cells at the narrowing of their union outline (outside every
    channel: at the saddles of the distance to its edge, a watershed)."""
    split_method: Literal["notch", "watershed"] = "notch"
    """``"notch"``: cut at the width minima of the outline along its channel, along the
    shape of the cluster's free rear; ``"watershed"``: a distance-transform watershed
    (the textbook method, knows nothing of the axis; see docs/image_stages.md)."""
    notch_depth: float = 0.1
    """Width dip that marks a contact between cells (fraction of the widest width, 0-1)."""
    min_piece_widths: float = 0.45
    """A split piece must be at least this many cell widths long."""
    min_border_piece_widths: float = 0.1
    """... or this many at an end cut by the image border (part of a cell shows)."""
    corner_search_widths: float = 0.15
    """How far ahead of a width minimum the corners of the cell ahead are looked for on
    the union outline (cell widths)."""
    corner_max_skew: float = 0.1
    """Cups whose two corners lie further apart along the axis than this fraction of the
    width (slippers) are fitted to the union outline instead of placed at its corners."""
    channel_margin_px: float = 3.0
    """Cells whose centroid lies this far outside a channel's walls still belong to it (px)."""
    crop_to_channels: bool = True
    """Detect cells only inside the channels (their box, and their inside grown by
    ``channel_margin_px`` + 2 px); False: over the whole frame, cells outside every
    channel kept with ``channel`` -1."""
    correct_neighbours: bool = True
    """Correct the facing ends of nearly touching cells for each other's blur and halo
    (deblending)."""
    deblend_iterations: int = 2
    """Most re-tracings of a chain of nearly touching cells, each with a fit step (>= 1)."""
    deblend_tol_px: float = 0.02
    """Re-tracing stops once no outline of the chain moved an extreme point (left,
    right, top, bottom) by more than this (px, >= 0)."""
    neighbour_gap_px: tuple[float, float] = (1.0, 10.0)
    """Apparent gaps between which the correction applies (px): below, the cells touch;
    above, they are apart."""
    fit_outlines: bool = True
    """Fit outlines to the frame through the measured optics (chains of close cells and
    pieces of cut clusters; not cells on the border, not ring cells)."""
    fit_alone: bool | Literal["auto"] = "auto"
    """Fit also cells with no close neighbour; ``"auto"``: in the chunks whose cells'
    edges are wider than ``fit_alone_edge_um`` (needs the pixel size; off without it)."""
    fit_alone_edge_um: float = 0.3
    """Edge width (25-75 % rise, :func:`edge_width_px`) above which ``fit_alone = "auto"``
    fits lone cells (um, > 0)."""
    min_contrast_to_noise: float = 3.5
    """Deprecated: :class:`rbcvision.quality.QualityParams` ``min_contrast_to_noise``
    (``[quality]``) holds it; a value set here is carried there with a FutureWarning."""
    max_edge_um: float = 0.72
    """Deprecated: ``QualityParams.max_edge_um`` (``[quality]``); carried there with a
    FutureWarning."""
    max_edge_px: float = 3.0
    """Deprecated: ``QualityParams.max_edge_px`` (``[quality]``); carried there with a
    FutureWarning."""
    fit_steps: int = 1
    """Fit steps of a cell with no close neighbour (>= 1; in a chain each re-tracing is one)."""
    optics: Literal["auto", "dark", "relief", "defocus"] = "auto"
    """How cells look: ``"auto"`` recognises it per recording from the background's
    sample frames (:func:`rbcvision.segment.optics.recognise_optics`, in summary.json
    ``optics``); ``"dark"``: absorbing cells darker than the background; ``"relief"``
    (oblique light) and ``"defocus"`` (rings): cells traced as one blob of contrast of
    either sign (docs/image_stages.md, "Cells under other optics")."""

    def __post_init__(self):
        if not 0 < self.edge_level < 1:
            raise RbcVisionError(f"segment.edge_level must lie in (0, 1), got {self.edge_level}")
        if self.smooth_px < 0 or self.detect_sigma <= 0:
            raise RbcVisionError("segment.smooth_px must be >= 0 and detect_sigma > 0")
        if self.fit_alone not in (True, False, "auto"):
            raise RbcVisionError(f"segment.fit_alone must be true, false or \"auto\", got "
                                 f"{self.fit_alone!r}")
        for name in ("fit_alone_edge_um", "min_contrast_to_noise", "max_edge_um",
                     "max_edge_px"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise RbcVisionError(f"segment.{name} must be a positive number, got {value!r}")
        if self.fit_steps < 1:
            raise RbcVisionError(f"segment.fit_steps must be >= 1, got {self.fit_steps}")
        if self.split_method not in ("notch", "watershed"):
            raise RbcVisionError("segment.split_method must be \"notch\" or \"watershed\", "
                                 f"got {self.split_method!r}")
        if self.optics not in ("auto", "dark", "relief", "defocus"):
            raise RbcVisionError("segment.optics must be \"auto\", \"dark\", \"relief\" or "
                                 f"\"defocus\", got {self.optics!r}")
        if self.deblend_iterations < 1 or not self.deblend_tol_px >= 0:
            raise RbcVisionError("segment.deblend_iterations must be >= 1 and "
                                 f"deblend_tol_px >= 0, got {self.deblend_iterations} and "
                                 f"{self.deblend_tol_px}")
