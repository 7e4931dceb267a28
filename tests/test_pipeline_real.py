"""process_video on real frames (shared/real: a wide chamber with slits, 86 frames).

Known about the clip (its README): cells ~40 px across, moving cells travel ~21 px
per frame on median (up to ~38 px), some cells are stuck, no single-file channel.
"""

import numpy as np
import pytest

from rbcvision.config import PipelineConfig
from rbcvision.pipeline import process_video
from rbcvision.reading import ReadParams

pytestmark = pytest.mark.real


@pytest.fixture(scope="module")
def real(fourslits):
    folder = fourslits
    # the first 50 frames keep the test short (detection on 512x512 dominates)
    config = PipelineConfig(read=ReadParams(last_frame=50))
    with pytest.warns(UserWarning, match="no pixel size"), \
            pytest.warns(UserWarning, match="no frame rate"):
        return process_video(folder, config=config)


def test_wide_chamber_skips_the_cluster_stage_with_a_note(real):
    s = real.summary
    assert s["frames_read"] == 50
    assert real.channels == [] and len(real.clusters) == 0 and len(real.pairs) == 0
    assert any("cluster stage skipped" in n for n in s["notes"])
    assert (real.cells["cluster_n"] == -1).all()


def test_moving_cells_are_linked_with_plausible_steps(real):
    c = real.cells.sort_values(["particle", "frame"])
    d = c.groupby("particle")[["x_px", "y_px", "frame"]].diff()
    step = np.hypot(d["x_px"], d["y_px"])[d["frame"] == 1]
    moving = step[step > 5]
    # the README's ~21 px median step of moving cells, and nothing beyond ~1 cell size
    assert 15 <= np.median(moving) <= 27
    assert np.quantile(step, 0.99) <= 45
    long_tracks = real.tracks[real.tracks["n_frames"] >= 10]
    assert len(long_tracks) >= 25      # ~20 cells in view, crossing in ~25 frames
