"""Settings of the linking stage (the ``[link]`` table of the configuration)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..errors import RbcVisionError


@dataclass(frozen=True)
class LinkParams:
    """Settings of the linking; every field is a TOML key of its ``[link]`` table.

    Only what linking reads: the flow estimate's settings are
    :class:`rbcvision.flow.FlowParams`, the limits of the summary's warnings
    :class:`rbcvision.quality.QualityParams`.
    """

    memory: int = 1
    """Frames a cell may vanish for and keep its id."""
    velocity_window: int = 5
    """Latest detections of a track whose line fit predicts its next position (2:
    the last step's velocity, trackpy's ``NearestVelocityPredict``). A longer fit
    keeps one misplaced detection from throwing the next prediction twice as far."""
    pool_velocities: bool = True
    """Predict each track with the median fitted velocity of the tracks within
    ``pool_reach`` median cell lengths (its rouleau, itself included) rather than
    its own: a cluster's cells move together, and a young track's own velocity carries a
    misplaced detection's full error. Channels only (not cells outside them)."""
    cell_velocity_frames: int = 0
    """Detections of a track in the local fit that gives each cell its own velocity
    (centred on the cell's frame, shifted inside the track at its ends); >= 2, or
    0: chosen per track from its displacement per frame, about 150 px of travel
    within 5-21 detections (:func:`rbcvision.link.velocity.adaptive_windows`: 5 at
    ~100 px per frame, 15 at ~10)."""
    pool_reach: float = 1.25
    """Tracks pooled by ``pool_velocities``: those within this many median cell
    lengths (touching cells: one rouleau, one pace), > 0."""
    spread_search: bool = True
    """Widen the axial search range to four times the spread of velocities between
    tracks (robust, from the established tracks; at least ``velocity_spread``) when
    that is larger: a track without a velocity of its own yet is predicted at the
    flow. Channels only."""
    velocity_spread: float = 0.1
    """Least spread of velocities between cells assumed by ``spread_search``, as a
    fraction of the flow velocity (the paper's Table 1: about +-10 %), before (and
    while) the tracks measure a larger one; >= 0."""
    relink: bool = True
    """Once a channel is linked, link it again where a track without a velocity of its
    own was predicted at a pace the tracks did not move at (its first frames: the
    flow; a train entering at its own pace), now at the pace the tracks measured
    around each frame (:mod:`rbcvision.link.relink`). Channels only."""
    chain_starts: bool = True
    """Once a channel is linked, find chains of detections it did not continue (three
    or more in consecutive frames, stepping downstream by a nearly constant distance
    at one offset: a cell far off the pace whose every detection started a new track)
    and link the channel again with each chain's step as the velocity of a track
    seen once there, keeping the result where fewer tracks start or end in the
    middle of the view (:mod:`rbcvision.link.chains`). Channels only."""
    max_search_fraction: float = 1.6
    """Largest axial search range the spread may ask for, as a fraction of the
    median cell length, > 0."""
    unlinked_cost: float = 2.0
    """Distance (in search ranges) that trackpy charges for a track it leaves
    unlinked in a frame (trackpy: 1); >= 1. Above 1, a train of touching cells
    that enters at a pace of its own is not linked one cell spacing off (one track
    dropped, the others on their neighbours' detections) rather than each cell
    on its own detection, a fraction of a search range away. Channels only."""
    keep_order: bool = True
    """Link the cells of a channel in their order along the axis where the cells
    within reach of each other are not side by side (their offsets span less than
    the median cell width): no cell overtakes another between two frames, and a
    track born downstream of a continuing one costs ``unlinked_cost`` as a lost
    track does (:mod:`rbcvision.link.single_file`). Channels only."""
    uncut_ends: bool = True
    """Link a cell cut by an end of the view (leaving or entering) at its uncut end
    plus the whole cells' median end-to-centroid distance, not at its visible
    centroid, which lags (leads) by up to half a length."""
    search_fraction: float = 0.5
    """Search range along the axis, as a fraction of the median cell length,
    around the predicted position (cells in a cluster are about one length apart)."""
    offset_search_fraction: float = 0.4
    """Search range across the axis, as a fraction of the median cell width."""
    stitch_fraction: float = 0.25
    """After linking, a track that starts where another ended (within ``memory`` + 1
    frames) continues it when the gap, bridged with the tracks' fitted velocities,
    is below this fraction of the median cell length. It mends the first step of a
    cell whose speed departs from the flow by more than the search range."""
    free_search_fraction: float = 0.9
    """Cells outside every channel (a wide chamber: no flow axis to de-flow along)
    are linked in x, y with this fraction of the median cell size as search range."""

    def __post_init__(self):
        if not isinstance(self.memory, int) or self.memory < 0:
            raise RbcVisionError(f"link.memory must be an integer >= 0, got {self.memory!r}")
        if not isinstance(self.velocity_window, int) or self.velocity_window < 2:
            raise RbcVisionError(f"link.velocity_window must be an integer >= 2 (frames), "
                                 f"got {self.velocity_window!r}")
        frames = self.cell_velocity_frames
        if not isinstance(frames, int) or isinstance(frames, bool) or frames == 1 or frames < 0:
            raise RbcVisionError(f"link.cell_velocity_frames must be an integer >= 2 "
                                 f"(detections), or 0 (chosen per track), got {frames!r}")
        if not (math.isfinite(self.velocity_spread) and self.velocity_spread >= 0):
            raise RbcVisionError(f"link.velocity_spread must be a number >= 0, got "
                                 f"{self.velocity_spread!r}")
        if not (math.isfinite(self.unlinked_cost) and self.unlinked_cost >= 1):
            raise RbcVisionError(f"link.unlinked_cost must be a number >= 1, got "
                                 f"{self.unlinked_cost!r}")
        for name in ("search_fraction", "offset_search_fraction", "stitch_fraction",
                     "free_search_fraction", "pool_reach", "max_search_fraction"):
            value = getattr(self, name)
            if not math.isfinite(value) or value <= 0:
                raise RbcVisionError(f"link.{name} must be a positive number, got {value!r}")
