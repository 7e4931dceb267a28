"""The phase path's compiled grey-level morphology against scikit-image's:
fill_basins (reconstruction by erosion from the border) and h_maxima."""

import numpy as np
import pytest
from skimage.morphology import h_maxima as skimage_h_maxima
from skimage.morphology import reconstruction

from rbcvision.segment.morphology import fill_basins, h_maxima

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


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_h_maxima_same_as_scikit_image(dtype):
    # random sizes, plateaus, smooth images and distance transforms of touching
    # ellipses (what the split gives it), h from 1 % to 30 % of the range
    import cv2

    rng = np.random.default_rng(5)
    for k in range(200):
        h, w = rng.integers(1, 50, 2)
        img = rng.random((h, w))
        if k % 4 == 1:
            img = cv2.GaussianBlur(img, (0, 0), 2.0)
        elif k % 4 == 2:
            img = np.round(img * 8) / 8
        elif k % 4 == 3 and min(h, w) > 10:
            mask = np.zeros((h, w), np.uint8)
            for _ in range(2):
                centre = (int(rng.integers(0, w)), int(rng.integers(0, h)))
                axes = (int(rng.integers(2, w // 2 + 3)), int(rng.integers(2, h // 2 + 3)))
                cv2.ellipse(mask, centre, axes, 0, 0, 360, 1, -1)
            img = cv2.distanceTransform(mask, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
        img = img.astype(dtype)
        depth = float(rng.uniform(0.01, 0.3)) * (float(np.ptp(img)) + 1e-9)
        np.testing.assert_array_equal(h_maxima(img, depth), skimage_h_maxima(img, depth))


def test_h_maxima_of_two_peaks_apart_and_one_too_shallow():
    img = np.zeros((20, 40), np.float32)
    img[10, 10], img[10, 30], img[10, 20] = 5.0, 4.0, 0.5
    got = h_maxima(img, 1.0)
    assert got.dtype == np.uint8 and got.sum() == 2 and got[10, 10] and got[10, 30]
    assert not h_maxima(img, 6.0).any()
