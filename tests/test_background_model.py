"""Background: static structure removed, drift followed, cells positive in contrast units."""

from __future__ import annotations

import numpy as np
import pytest
import tifffile

from rbcvision.background import BackgroundParams, background_from_samples, estimate_background
from rbcvision.reading import ReadParams, open_recording

H, W = 60, 200


def _static(rng):
    yy, xx = np.mgrid[:H, :W].astype(np.float32)
    light = 1000 * (1 + 0.3 * xx / W - 0.1 * yy / H)  # illumination gradient
    light[18:21] *= 0.4  # walls
    light[40:43] *= 0.4
    for _ in range(6):  # dust
        y, x = rng.integers(0, H), rng.integers(0, W)
        light[max(0, y - 1):y + 2, max(0, x - 1):x + 2] *= 0.8
    return light


def _cells_mask(t, n_frames, spacing, radius=6.0, speed=7.0):
    yy, xx = np.mgrid[:H, :W].astype(np.float32)
    mask = np.zeros((H, W), np.float32)
    for x0 in np.arange(-spacing, W + spacing, spacing):
        xc = (x0 + speed * t) % (W + 2 * spacing) - spacing
        mask = np.maximum(mask, ((xx - xc) ** 2 + (yy - 30) ** 2 < radius**2))
    return mask


def _scene(n_frames, *, seed=0, spacing=40.0, contrast=0.25, drift=0.3, noise=5.0):
    rng = np.random.default_rng(seed)
    light = _static(rng)
    frames, masks = [], []
    for t in range(n_frames):
        gain = 1 + drift * t / max(n_frames - 1, 1)
        m = _cells_mask(t, n_frames, spacing)
        img = gain * light * (1 - contrast * m) + rng.normal(0, noise, (H, W))
        frames.append(np.clip(img, 0, 65535).astype(np.uint16))
        masks.append(m)
    return np.stack(frames), np.stack(masks).astype(bool)


def _check(fg, masks, contrast, noise_rel):
    # cells read +contrast, empty pixels ~0, whatever the gain drift and the walls
    empty = ~masks
    assert abs(np.median(fg[empty])) < 0.01
    assert np.percentile(np.abs(fg[empty]), 99) < 6 * noise_rel + 0.01
    assert np.median(fg[masks]) == pytest.approx(contrast, abs=0.02)


@pytest.mark.parametrize("n_windows", [1, 4])
def test_drift_walls_dust_removed(tmp_path, n_windows):
    frames, masks = _scene(120)
    path = tmp_path / "s.tif"
    tifffile.imwrite(path, frames)
    with open_recording(path) as rec:
        bg = estimate_background(rec, params=BackgroundParams(n_samples=48, n_windows=n_windows))
        fg = np.concatenate([bg.foreground(c, s) for s, c in rec.iter_chunks(32)])
    assert fg.dtype == np.float32 and fg.shape == frames.shape
    _check(fg, masks, 0.25, 5 / 1000)
    # noise of the foreground: ~read noise / light level (light is 700..1560 here)
    assert 0.002 < bg.noise < 0.01
    # moving cells are seen along their row only, and their size is about right
    assert bg.activity[30, 100] > 0.1 and bg.activity[5, 100] == 0
    assert bg.cell_size_px == pytest.approx(12, rel=0.25)


@pytest.mark.parametrize("n_samples", [8, 16, 64])
def test_noise_is_that_of_a_frame_not_sampled(n_samples):
    # the samples' own contrast against a median they are part of came out 11 % low
    # with 16 samples and 23 % with 8; the detection threshold is set on this noise
    frames, _ = _scene(160, drift=0.0, noise=20.0, seed=3)
    pick = np.unique(np.linspace(0, len(frames) - 1, n_samples).round().astype(int))
    bg = background_from_samples(frames[pick], pick)
    rest = np.setdiff1d(np.arange(len(frames)), pick)
    fg = bg.foreground(frames[rest], 0, indices=rest)
    # the same robust spread (cells included) over the frames left out
    spread = 1.4826 * np.median(np.abs(fg - np.median(fg)))
    assert bg.noise == pytest.approx(spread, rel=0.03)


def test_crowded_scene():
    # cells cover the axis ~60 % of the time: a plain median would keep them
    frames, masks = _scene(80, spacing=18.0, drift=0.0, seed=2)
    assert masks[:, 30, :].mean() > 0.55
    bg = background_from_samples(frames, np.arange(80), params=BackgroundParams())
    fg = bg.foreground(frames, 0)
    _check(fg, masks, 0.25, 5 / 1000)


def test_few_frames():
    frames, masks = _scene(5, seed=3, drift=0.0)
    # cells move 7 px/frame and are 12 px wide: each pixel is free in >= 3 of 5 frames
    bg = background_from_samples(frames, np.arange(5))
    _check(bg.foreground(frames, 0), masks, 0.25, 5 / 1000)


def test_step_and_at(tmp_path):
    frames, masks = _scene(60, drift=0.5, seed=4)
    path = tmp_path / "s.tif"
    tifffile.imwrite(path, frames)
    with open_recording(path, params=ReadParams(step=3)) as rec:
        bg = estimate_background(rec, params=BackgroundParams(n_windows=3, per_frame_gain=False))
        assert bg.step == 3
        start, chunk = next(rec.iter_chunks(10))
        fg = bg.foreground(chunk, start)
    # windows alone follow a slow linear drift to within ~2 %
    _check(fg, masks[0:30:3], 0.25, 0.02)
    ratio = bg.at(59) / bg.at(0)
    assert np.median(ratio) == pytest.approx(1.5, rel=0.1)


@pytest.mark.parametrize("per_frame_gain", [True, False])
def test_foreground_of_a_band_of_rows(tmp_path, per_frame_gain):
    # the band is the whole computation's rows, bit for bit (the gain still comes
    # from the whole frame), and zero elsewhere
    frames, _ = _scene(40, drift=0.4, seed=5)
    path = tmp_path / "s.tif"
    tifffile.imwrite(path, frames)
    with open_recording(path) as rec:
        bg = estimate_background(rec, params=BackgroundParams(n_windows=3,
                                                              per_frame_gain=per_frame_gain))
        start, chunk = next(rec.iter_chunks(40))
    full = bg.foreground(chunk, start)
    band = bg.foreground(chunk, start, rows=(15, 45))
    np.testing.assert_array_equal(band[:, 15:45], full[:, 15:45])
    assert not band[:, :15].any() and not band[:, 45:].any()
    np.testing.assert_array_equal(bg.foreground(chunk, start, rows=(-5, H + 5)), full)


@pytest.mark.parametrize("sigma_levels", [0.4, 0.5, 0.7, 1.0, 1.5, 2.0, 3.0])
def test_noise_of_quantised_frames(sigma_levels):
    # 8-bit frames whose noise is about a grey level: the plain robust spread of
    # differences on a few levels jumped from level to level (0 up to 0.7 levels,
    # 37 % high at 1, 25 % low at 2); the threshold and the contrast to noise use it
    rng = np.random.default_rng(int(10 * sigma_levels))
    level = 150.0
    frames = np.round(level + rng.normal(0, sigma_levels, (48, 64, 200))).astype(np.uint8)
    pick = np.arange(0, 48, 3)  # the default 16 samples
    bg = background_from_samples(frames[pick], pick)
    rest = np.setdiff1d(np.arange(48), pick)
    fg = bg.foreground(frames[rest], 0, indices=rest)
    assert bg.noise == pytest.approx(np.std(fg), rel=0.1)


def test_noise_below_a_grey_level_is_bounded_not_zero():
    frames = np.round(150 + np.random.default_rng(2).normal(0, 0.2, (48, 64, 200)))
    bg = background_from_samples(frames.astype(np.uint8)[::3], np.arange(0, 48, 3))
    assert 0.3 / 150 <= bg.noise <= 0.5 / 150  # what the step lets one say


def test_quantum_is_the_grey_level_step():
    from rbcvision.background import _quantum

    x = np.random.default_rng(0).normal(100, 3, 5000)
    assert _quantum(np.round(x)) == 1.0
    assert _quantum(np.round(x) * 257) == 257.0
    assert _quantum(x) < 1e-2


def test_grouped_spread_against_brute_force():
    # the robust spread of quantised values spread over their steps, by bisection,
    # against the median of many evenly spread copies of each value
    from rbcvision.background import _robust_std

    rng = np.random.default_rng(4)
    x = np.round(rng.normal(0, 0.8, 4000))
    q = np.full_like(x, 1.0)
    spread = (x[:, None] + (np.arange(200) + 0.5)[None] / 200 - 0.5).ravel()
    brute = 1.4826 * np.median(np.abs(spread - np.median(spread)))
    assert _robust_std(x, q) == pytest.approx(brute, rel=0.01)
    assert _robust_std(x) != pytest.approx(brute, rel=0.1)  # (plain: on a level)


@pytest.mark.parametrize("n", [2, 3, 4, 5, 16, 17])
def test_leave_one_out_medians_from_the_sorted_samples(n):
    # integer grey levels: ties everywhere; against medians of the others, brute force
    from rbcvision.background import _loo_noise, _robust_std

    x = np.random.default_rng(n).integers(90, 110, size=(n, 3000)).astype(np.float32)
    others = np.stack([np.median(np.delete(x, i, axis=0), axis=0) for i in range(n)])
    assert _loo_noise(np.sort(x.T, axis=1), x) == pytest.approx(_robust_std(1 - x / others),
                                                                rel=1e-6)
    # and spread over the grey-level steps (1 level, in contrast units against them)
    assert _loo_noise(np.sort(x.T, axis=1), x, 1.0) == pytest.approx(
        _robust_std(1 - x / others, 1.0 / others), rel=1e-6)


class _CountingReads:
    """A recording that counts the frames read through it."""

    def __init__(self, rec):
        self._rec, self.read_frames = rec, 0

    def __getattr__(self, name):
        return getattr(self._rec, name)

    def read(self, idx):
        self.read_frames += len(np.atleast_1d(idx))
        return self._rec.read(idx)


def test_optics_take_the_background_samples_instead_of_reading(tmp_path):
    import pickle

    from rbcvision.segment.optics import optics_of_recording

    frames, _ = _scene(40)
    path = tmp_path / "s.tif"
    tifffile.imwrite(path, frames)
    with open_recording(path) as rec:
        counted = _CountingReads(rec)
        bg = estimate_background(counted)
        assert pickle.loads(pickle.dumps(bg)).take_samples() is None   # not shipped
        before = counted.read_frames
        handed = optics_of_recording(counted, bg)
        assert counted.read_frames == before          # nothing read again
        assert bg.take_samples() is None              # handed over once
        read = optics_of_recording(counted, bg)       # now read: same optics
        assert counted.read_frames > before
    assert handed == read
