"""The background's empty level under cells with a bright halo (defocus, phase optics).

Cells that darken their inside and brighten a ring outside it pass over each pixel
near their path: the empty level is the pixel's group of noise-like samples, not
the bright group the halos make (which biased the background upwards and left dark
ghost rims in every frame's foreground).
"""

from __future__ import annotations

import numpy as np
import pytest

from rbcvision.background import BackgroundParams, background_from_samples
from rbcvision.errors import RbcVisionError
from rbcvision.render import ChannelSpec, SceneSpec, optics_preset, render_recording
from rbcvision.render.scene import _setup, random_train

H, W = 60, 240
NOISE = 5.0  # grey levels, on a light of ~1000


def _light():
    yy, xx = np.mgrid[:H, :W].astype(np.float32)
    light = 1000 * (1 + 0.3 * xx / W - 0.1 * yy / H)
    light[10:13] *= 0.4  # walls
    light[48:51] *= 0.4
    return light


def _halo_scene(n_frames, *, seed, spacing=60.0, contrast=0.25, halo=0.2):
    """Disks (radius 6 px, darkened by ``contrast``) in a bright ring (``halo`` at
    their edge, fading out linearly by 4 px) along the row y = 30, at random places
    in each frame (fast flow: cells move by more than their spacing between frames);
    the frames, the true light and the cells' masks (disks and rings)."""
    rng = np.random.default_rng(seed)
    light = _light()
    yy, xx = np.mgrid[:H, :W].astype(np.float32)
    frames, cells = [], []
    for _ in range(n_frames):
        r = np.full((H, W), np.inf, np.float32)
        for xc in np.arange(-spacing, W + spacing, spacing) + rng.uniform(0, spacing):
            r = np.minimum(r, np.hypot(xx - xc, yy - 30))
        ring = halo * np.clip(1 - (r - 6) / 4, 0, 1)
        factor = np.where(r < 6, 1 - contrast, 1 + ring)
        frames.append(np.clip(light * factor + rng.normal(0, NOISE, (H, W)), 0, 65535)
                      .astype(np.uint16))
        cells.append(r < 10)
    return np.stack(frames), light, np.stack(cells)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_bright_halos_are_not_the_empty_level(seed):
    frames, light, cells = _halo_scene(80, seed=seed)
    pick = np.unique(np.linspace(0, 79, 16).round().astype(int))  # the default 16
    bg = background_from_samples(frames[pick], pick)
    # halos pass a pixel beside the path in ~1/4 of the samples (up to 22 % on
    # average); the background within 2 noise sigmas of a frame at 99.9 % of the
    # pixels (the median of 16 samples has ~0.3 sigma), ~40 before
    err = np.abs(bg.image - light) / NOISE
    assert np.percentile(err, 99.9) < 2.0
    assert np.mean(err > 2.0) < 1e-3  # (3-4 % of the pixels before)
    # so no ghosts: empty pixels of every frame read ~0 within the noise (the
    # noise is up to 1.2 % on the walls)
    fg = bg.foreground(frames, 0)
    assert np.percentile(np.abs(fg[~cells]), 99.99) < 0.05


@pytest.mark.parametrize("seed", [0, 1])
def test_crowded_dark_cells_still_give_the_empty_level(seed):
    # dark cells (no halo) over the path in ~60 % of the samples: the brighter
    # group is the empty channel, though the cells' group is the larger
    frames, light, _ = _halo_scene(80, seed=seed, spacing=20.0, halo=0.0)
    pick = np.unique(np.linspace(0, 79, 16).round().astype(int))
    assert (frames[pick][:, 30] < 0.9 * light[30]).mean() > 0.55  # cells on the axis
    bg = background_from_samples(frames[pick], pick)
    err = np.abs(bg.image - light) / NOISE
    assert np.percentile(err, 99.9) < 2.0 and err.max() < 4.0


def test_crowded_share_is_validated():
    with pytest.raises(RbcVisionError, match="crowded_share"):
        BackgroundParams(crowded_share=0.0)


def _rendered(preset: str, um: float, seed: int = 1):
    """A 20-frame channel scene of singles and hydrodynamic pairs (as
    benchmarks/optics_accuracy.py), its frames and its true empty view."""
    rng = np.random.default_rng(seed)
    w = int(round(240 / um))
    groups = random_train(rng, view_length_um=w * um, duration_s=20 / 30.0,
                          velocity_um_s=1390.0, mix={"single": 0.5, "hydrodynamic": 0.5},
                          kinds=("parachute",))
    spec = SceneSpec(width_px=w, height_px=int(round(22 / um)), um_per_px=um, fps=30.0,
                     n_frames=20, channels=(ChannelSpec(flow=1),), groups=groups,
                     optics=optics_preset(preset, um_per_px=um))
    frames, _, _ = render_recording(spec, seed=seed + 1)
    _, microscope, _ = _setup(spec, seed + 1, None)
    return frames, microscope.clean([])


@pytest.mark.parametrize("preset,um", [("defocus_below", 0.25), ("defocus_below", 0.35),
                                       ("dark", 0.25)])
def test_rendered_background_is_the_empty_view(preset, um):
    # the wave model's defocus_below: a bright halo outside each cell, up to +50 %
    # of the light; the background within 3 noise sigmas of the true empty view
    frames, empty = _rendered(preset, um)
    pick = np.unique(np.linspace(0, len(frames) - 1, 16).round().astype(int))
    bg = background_from_samples(frames[pick], pick)
    rel = bg.image / empty
    rel = rel / np.median(rel) - 1  # (the light level's drift: the gain follows it)
    off = np.abs(rel) > 3 * bg.noise
    assert off.mean() < 5e-4, off.mean()  # was 3 % of the pixels under defocus_below


@pytest.mark.parametrize("n", [4, 5, 16, 17])
def test_mode_group_against_brute_force(n):
    # the compiled two-pointer counts and the settling medians, against all pairs
    from rbcvision.background import _GROUP_SIGMAS, _SETTLE_STEPS, _mode_group

    rng = np.random.default_rng(n)
    p = 2000
    empty = rng.random((p, 1)) < 0.7
    x = np.where(empty, 1.0, rng.choice([0.75, 1.15], (p, 1))) + rng.normal(0, 0.01, (p, n))
    x[:, : n // 3] = np.where(rng.random((p, 1)) < 0.5, x[:, : n // 3],
                              rng.uniform(0.6, 1.4, (p, n // 3)))  # outliers of either sign
    rows = np.sort(x, axis=1).astype(np.float32)
    b0 = np.median(rows, axis=1).astype(np.float32)
    rel = np.full(p, 0.01)
    params = BackgroundParams()
    got = _mode_group(rows, b0, rel, params)
    half = (_GROUP_SIGMAS * rel * b0).astype(np.float32)
    count = (np.abs(rows[:, :, None] - rows[:, None, :]) <= half[:, None, None]).sum(axis=2)
    need = np.maximum(max(2, int(np.ceil(n / 4))),
                      np.ceil(params.crowded_share * count.max(axis=1)))
    for i in range(p):
        ok = np.flatnonzero(count[i] >= need[i])
        if not len(ok):
            assert got[i] == rows[i, int(round(params.reference_quantile * (n - 1)))]
            continue
        level = rows[i, ok[-1]]
        for _ in range(_SETTLE_STEPS):
            inside = rows[i][(rows[i] >= level - half[i]) & (rows[i] <= level + half[i])]
            level = np.float32(np.median(inside)) if len(inside) else level
        assert got[i] == pytest.approx(level, abs=1e-6)
