"""The real four-slits frames (a wide chamber) through the pipeline: the velocity field
and the field-predicted linking (skipped where ../shared is absent).

What is known about the clip (shared/real/README.md): ~40-px cells moving ~21 px per
frame on median (up to ~38), left to right, some stuck. Many detections there are
still parts of cells (the segmentation's issue), which cuts tracks whatever the
linker; what holds is asserted: the field and the tracks' speeds match what is known,
and the tracks are longer than with the field-free search on the same detections.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from rbcvision import process_video
from rbcvision.calibration import Calibration
from rbcvision.config import PipelineConfig
from rbcvision.link import link_tracks
from rbcvision.pipeline.tables import internal_cells
from rbcvision.reading import ReadParams
from rbcvision.segment import SegmentParams

pytestmark = pytest.mark.real


@pytest.fixture(scope="module")
def result(fourslits):
    # The dark path's detections (cells in pieces, the harder case for linking: what the
    # field's linker was measured on); on the relief path's whole-cell blobs both
    # linkers give tracks 13 frames long on median over these frames.
    config = PipelineConfig(read=ReadParams(last_frame=48), segment=SegmentParams(optics="dark"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")   # no calibration: the usual notes
        return process_video(fourslits, calibration=Calibration(um_per_px=None, fps=None),
                             config=config, threads=False)


def test_velocity_field_is_the_known_flow(result):
    motion = result.summary["motion"]
    assert motion["n_pairs"] == 47
    rows, cols = motion["grid"]
    assert motion["tiles_measured"] >= 0.5 * rows * cols
    assert motion["tiles_at_search_limit"] == 0
    assert 15.0 <= motion["median_vx_px_frame"] <= 25.0     # left to right, ~21 px/frame
    assert abs(motion["median_vy_px_frame"]) <= 3.0


def test_tracks_move_like_the_cells(result):
    tracks = result.tracks
    long = tracks[tracks["n_frames"] >= 5]
    assert len(long) >= 50
    assert 15.0 <= long["speed_px_frame"].median() <= 25.0
    assert long["speed_px_frame"].max() <= 45.0               # up to ~38 px/frame
    assert abs(long["vy_px_frame"].median()) <= 2.0
    cells = result.cells[result.cells["particle"] >= 0]
    assert cells["speed_px_frame"].notna().mean() >= 0.9
    assert np.isnan(result.cells["vx_um_s"]).all()            # no calibration


def _median_lengths(cells) -> tuple[float, float]:
    """Median track length (frames) over all tracks and over those of whole-cell-sized
    detections (median area >= 300 px^2; a whole cell is 700-1,100)."""
    g = cells[cells["particle"] >= 0].groupby("particle").agg(n=("frame", "size"),
                                                               area=("area", "median"))
    return float(g["n"].median()), float(g.loc[g["area"] >= 300, "n"].median())


def test_tracks_are_longer_than_without_the_field(result):
    det = internal_cells(result.cells)
    free = link_tracks(det.drop(columns=["particle", "velocity"]), [], {})
    ours, ours_whole = _median_lengths(det)
    theirs, theirs_whole = _median_lengths(free)
    # measured on these 48 frames: 5 against 4 frames (all tracks), 11 against 9
    assert ours > theirs
    assert ours_whole >= theirs_whole + 1
