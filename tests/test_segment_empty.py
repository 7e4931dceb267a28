"""The cheap empty-frame test (rbcvision.segment.empty): frames with a cell kept,
noise-only frames dropped, the box and rows it reads."""

import numpy as np
import pytest

from rbcvision.geometry import horizontal_channel
from rbcvision.segment import EmptyFrameTest, SegmentParams, detection_rows
from rbcvision.segment.empty import _block_means


def _frames(rng, n, shape, noise):
    return rng.normal(0.0, noise, (n, *shape)).astype(np.float32)


def _add_cell(frame, cx, cy, radius, contrast):
    yy, xx = np.mgrid[0:frame.shape[0], 0:frame.shape[1]]
    frame[(xx - cx) ** 2 + (yy - cy) ** 2 <= radius ** 2] += contrast


@pytest.mark.parametrize("with_channel", [False, True])
def test_frames_with_a_cell_kept_noise_only_frames_dropped(with_channel):
    rng = np.random.default_rng(7)
    shape = (90, 160)
    channels = [horizontal_channel(0, 45.0, 12.0, shape[1])] if with_channel else []
    fg = _frames(rng, 16, shape, noise=0.01)
    with_cell = [2, 5, 11]
    for k in with_cell:
        _add_cell(fg[k], 40 + 8 * k, 45, 8, 0.15)  # a cell of 15 noise sigmas
    test = EmptyFrameTest(channels, shape, SegmentParams())
    keep = test.non_empty(fg)
    assert keep.dtype == bool and keep.shape == (16,)
    assert np.flatnonzero(keep).tolist() == with_cell


def test_a_cell_outside_the_channel_box_is_not_seen():
    rng = np.random.default_rng(3)
    shape = (120, 160)
    channels = [horizontal_channel(0, 30.0, 10.0, shape[1])]
    fg = _frames(rng, 8, shape, noise=0.01)
    _add_cell(fg[4], 80, 100, 8, 0.3)  # far below the channel's walls
    test = EmptyFrameTest(channels, shape, SegmentParams())
    y0, y1, _, _ = test.box
    assert y0 <= 30 - 10 - 4 and y1 >= 30 + 10 + 4 and y1 < 100 - 8
    assert not test.non_empty(fg).any()
    # over the whole frame it is
    whole = EmptyFrameTest(channels, shape, SegmentParams(crop_to_channels=False))
    assert whole.box == (0, 120, 0, 160)
    assert np.flatnonzero(whole.non_empty(fg)).tolist() == [4]


def test_the_contrast_floor_holds_on_noiseless_frames():
    shape = (40, 64)
    fg = np.zeros((4, *shape), np.float32)
    fg[1, 10:18, 10:18] = 0.019  # below the default floor (0.02)
    fg[2, 10:18, 10:18] = 0.05
    test = EmptyFrameTest([], shape)
    assert test.threshold == SegmentParams().min_contrast
    assert test.non_empty(fg).tolist() == [False, False, True, False]


def test_fg_rows_hold_the_box_and_the_detection_rows():
    shape = (200, 120)
    channels = [horizontal_channel(0, 60.0, 10.0, shape[1]),
                horizontal_channel(1, 140.0, 10.0, shape[1])]
    p = SegmentParams()
    test = EmptyFrameTest(channels, shape, p)
    r0, r1 = detection_rows(channels, shape, p)
    assert test.fg_rows == (min(r0, test.box[0]), max(r1, test.box[1]))
    assert test.fg_rows[0] <= 60 - 10 and test.fg_rows[1] >= 140 + 10
    assert (test.box[1] - test.box[0]) % 4 == 0 and (test.box[3] - test.box[2]) % 4 == 0
    assert EmptyFrameTest(None, shape).fg_rows == (0, 200)


def test_block_means_match_numpy():
    rng = np.random.default_rng(11)
    fg = rng.normal(0.0, 1.0, (3, 37, 50)).astype(np.float32)
    y0, y1, x0, x1, b = 5, 33, 6, 46, 4
    peak, means = _block_means(fg, y0, y1, x0, x1, b)
    ref = fg[:, y0:y1, x0:x1].reshape(3, 7, b, 10, b).mean(axis=(2, 4)).reshape(3, -1)
    np.testing.assert_allclose(means, ref, rtol=0, atol=1e-5)
    np.testing.assert_allclose(peak, ref.max(axis=1), rtol=0, atol=1e-5)
