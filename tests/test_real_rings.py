"""Real ring-shaped cells (bright centre, dark rim) get the outline of the whole cell.

RBCdataset frames (CC0, shared/real/, skipped where absent). In these bright-field
frames a cell is a dark rim, thick on one side, around a pale centre; the outline at
half the rim's contrast used to be its dark crescent only (median area ~345 px^2 on
frame 160). Hand measurement (foreground of frame 160, file frame_0160.png, printed
as numbers around the isolated cell at x ~ 266, y ~ 422): the rim's outer edge spans
columns ~247-285 and rows ~403-441, a disc of ~38 px diameter, ~1130 px^2.
"""

from __future__ import annotations

import numpy as np
import pytest

from rbcvision.background import estimate_background
from rbcvision.reading import ReadParams, open_recording
from rbcvision.segment import detect_cells
from rbcvision.segment.optics import optics_of_recording

DISC = np.pi * 19.0 ** 2  # the hand-measured cell: 38 px across

pytestmark = pytest.mark.real


@pytest.fixture(scope="module")
def frames(fourslits):
    # the background and the optics from the whole recording, as the pipeline takes
    # them: from its first 12 frames alone the cell at (266, 422) sits in most of
    # the samples (the chamber's cells barely move), and its outline depends on
    # which. The optics are recognised as relief (a dark crescent, the other side
    # faint): the phase path completes the crescent to the cell
    with open_recording(fourslits) as rec:
        bg = estimate_background(rec)
        optics = optics_of_recording(rec, bg)
    assert optics.kind == "relief"
    with open_recording(fourslits, params=ReadParams(last_frame=12)) as rec:
        start, chunk = next(rec.iter_chunks(12))
        return detect_cells(bg.foreground(chunk, start), start, [], noise=bg.noise,
                            optics=optics)


def test_isolated_ring_cell_is_outlined_whole(frames):
    det = frames[frames.frame == 9]  # frame_0160.png
    i = int(np.argmin(np.hypot(det.x - 266, det.y - 422)))
    cell = det.iloc[i]
    assert np.hypot(cell.x - 266, cell.y - 422) < 3
    assert 0.8 * DISC <= cell.area <= 1.25 * DISC
    assert 33 <= cell.width <= 44 and 33 <= cell.length <= 46


def test_cells_are_not_crescents(frames):
    # most detections are single cells of ~38 px: their outlines now enclose much
    # more than the crescent (~0.3 of the disc); touching cells' crescents stay
    # crescents (not merged), which keeps the median below the whole disc
    assert np.median(frames.area) >= 0.45 * DISC
    assert np.median(frames.area) <= 1.1 * DISC
