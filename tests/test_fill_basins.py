"""fill_basins: grey-level reconstruction by erosion from the border, compiled."""

import numpy as np
import pytest
from skimage.morphology import reconstruction

from rbcvision.segment.optics import fill_basins

CROSS = np.array([[0, 1, 0], [1, 1, 1], [0, 1, 0]], bool)


def by_reconstruction(img):
    seed = np.full_like(img, img.max())
    seed[0], seed[-1], seed[:, 0], seed[:, -1] = img[0], img[-1], img[:, 0], img[:, -1]
    return reconstruction(seed, img, method="erosion", footprint=CROSS)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_same_as_scikit_image_reconstruction(dtype):
    # random sizes down to one row or column, with plateaus (rounded values) and
    # smooth basins (blurred noise)
    rng = np.random.default_rng(3)
    for k in range(200):
        h, w = rng.integers(1, 40, 2)
        img = rng.normal(size=(h, w))
        if k % 3 == 0:
            img = np.round(img * 2) / 2
        elif k % 3 == 1 and min(h, w) > 4:
            from scipy.ndimage import gaussian_filter

            img = gaussian_filter(img, 2.0)
        img = img.astype(dtype)
        got = fill_basins(img)
        assert got.dtype == dtype
        np.testing.assert_array_equal(got, by_reconstruction(img))


def test_a_ring_fills_to_its_lowest_rim_and_an_open_valley_keeps_its_values():
    img = np.zeros((30, 60), np.float32)
    yy, xx = np.mgrid[:30, :60]
    r = np.hypot(yy - 15, xx - 15)
    img[(r >= 6) & (r < 9)] = 2.0
    img[15, 5:10] = 1.5                     # the lowest way through the rim
    img[5:25, 40:43] = 3.0                  # two walls with a valley between, open
    img[5:25, 47:50] = 3.0                  # at both ends
    out = fill_basins(img)
    assert (out[r < 6] == 1.5).all()
    np.testing.assert_array_equal(out[:, 43:47], img[:, 43:47])
    np.testing.assert_array_equal(out[r >= 9], img[r >= 9])


def test_empty_image():
    assert fill_basins(np.zeros((0, 5), np.float32)).shape == (0, 5)
