"""The speed benchmark's scenes are what its tables say they are."""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import process_speed


@pytest.mark.parametrize("target", [0.002, 0.01])
def test_the_density_scenes_have_the_hematocrit_asked(tmp_path, target):
    frames, per_frame, length_um, hematocrit = process_speed.render(
        tmp_path / "f.npy", n_frames=240, spacing_um=process_speed.spacing_for(target),
        seed=3)
    assert frames.shape == (240, 88, 960) and frames.dtype == np.uint8
    assert 6.0 < length_um < 9.0
    # cells per um of channel x RBC volume / cross-section, from the truth
    assert hematocrit == pytest.approx(per_frame / 240.0 * 90.0 / (np.pi * 5.95 ** 2))
    assert hematocrit == pytest.approx(target, rel=0.35)


def test_trackpy_sees_bright_cells_on_a_flat_background(tmp_path):
    frames, *_ = process_speed.render(tmp_path / "f.npy", n_frames=120, seed=4)
    path = process_speed.write_formats(frames, tmp_path, ["raw"])["raw"]
    sub = process_speed.trackpy_frames(path)
    assert sub.shape == frames.shape and sub.dtype == np.float32 and sub.min() >= 0
    # the median background takes the cells out: most pixels near 0, the cells bright
    assert np.median(sub) < 2.0 and np.percentile(sub, 99.9) > 20.0
