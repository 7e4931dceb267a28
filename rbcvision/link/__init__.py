"""Link detections into tracks with trackpy, using the estimated flow.

A cell moves several cell spacings per frame (1.39 mm/s at 30 fps is 46 um per
frame; cells in a cluster sit 5-8 um apart), so nearest-neighbour linking in
image coordinates would pair a cell with its neighbour. Each channel is linked
in de-flowed coordinates ``(s - v * frame, offset)``, where ``v`` is the
channel's displacement per frame from :mod:`rbcvision.flow`: what is left is
each cell's small departure from the mean flow, which a per-track velocity
predictor (passed to trackpy's ``Linker``) learns as the track grows: a line
fit over the track's latest detections, its slope pooled over the cells of its
rouleau, so that one misplaced split does not throw the next prediction onto a
neighbour. Cells cut by an end of the view are linked at their uncut end. The
search range is a fraction of the measured cell length, so it scales with the
pixel size without assuming one.
"""

from .channel import search_ranges
from .linker import TrackLinker, link_tracks, with_tracks
from .params import LinkParams
from .tracks import summarize_tracks
from .velocity import cell_velocities, track_velocity

__all__ = ["LinkParams", "TrackLinker", "cell_velocities", "link_tracks", "search_ranges",
           "summarize_tracks", "track_velocity", "with_tracks"]
