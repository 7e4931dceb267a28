"""Channel finder: walls, axis, tilt and orientation recovered from rendered backgrounds."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rbcvision.background import background_from_samples
from rbcvision.channel import ChannelParams, find_channels
from rbcvision.render.optics import Microscope, Optics


def _band(p0, d, n_lo, n_hi, length):
    """Polygon of the band between offsets n_lo..n_hi across the line p0 + t d."""
    d = np.asarray(d, float) / np.hypot(*d)
    nrm = np.array([-d[1], d[0]])
    p0 = np.asarray(p0, float)
    a, b = p0 - length * d, p0 + length * d
    return np.array([a + n_lo * nrm, b + n_lo * nrm, b + n_hi * nrm, a + n_hi * nrm])


def _disc(c, r=9.0):
    t = np.linspace(0, 2 * np.pi, 48, endpoint=False)
    return np.asarray(c) + r * np.stack([np.cos(t), np.sin(t)], 1)


def _view(shape, axes, half_width, angle_deg, *, vertical=False, wall_px=None, seed=0,
          n_frames=24, cells=True):
    """Frames of channels (axes: offsets of the axis from the image centre line)."""
    h, w = shape
    a = math.radians(angle_deg)
    d = np.array([math.cos(a), math.sin(a)])
    if vertical:
        d = d[::-1]
    centre = np.array([(w - 1) / 2, (h - 1) / 2])
    nrm = np.array([-d[1], d[0]])
    walls, true = [], []
    big = 4 * max(h, w)
    for off in axes:
        p = centre + off * nrm
        true.append(p)
        thick = wall_px or 4 * max(h, w)
        walls.append(_band(p, d, half_width, half_width + thick, big))
        walls.append(_band(p, d, -half_width - thick, -half_width, big))
    rng = np.random.default_rng(seed)
    mic = Microscope(shape, optics=Optics(bit_depth=16, dust=6, drift=0.0), walls=walls,
                     rng=rng)
    frames = []
    length = max(h, w)
    for t in range(n_frames):
        outs = []
        if cells:
            for p in true:
                for s0 in np.arange(-length, length, 60.0):
                    s = (s0 + 17 * t) % (2 * length) - length
                    outs.append(_disc(p + s * d))
        frames.append(mic.frame(outs))
    return np.stack(frames), true, d


def _check(channels, true, d, half_width, tol_px=0.15, tol_deg=0.1):
    assert len(channels) == len(true)
    for ch, p in zip(channels, true, strict=True):
        # the true axis point p lies on the found axis
        s, off = ch.to_axis(*p)
        assert abs(off) < tol_px
        assert abs(abs(np.dot(ch.direction, d)) - 1) < 1 - math.cos(math.radians(tol_deg))
        # walls are found at the inner edges (half contrast)
        assert ch.half_width_px == pytest.approx(half_width, abs=2 * tol_px)


@pytest.mark.parametrize(("angle", "vertical"), [(0.0, False), (2.3, False), (-3.7, True)])
def test_single_channel_tilt_orientation(angle, vertical):
    shape = (300, 88) if vertical else (88, 300)
    frames, true, d = _view(shape, [0.0], 24.0, angle, vertical=vertical)
    bg = background_from_samples(frames, np.arange(len(frames)))
    channels = find_channels(bg, params=ChannelParams())
    _check(channels, true, d, 24.0)
    ch = channels[0]
    # the axis spans the view from border to border
    assert ch.length_px == pytest.approx(shape[0 if vertical else 1] / abs(
        d[1 if vertical else 0]), rel=0.02) or ch.length_px > 0.9 * max(shape)


def test_parallel_channels_in_order_with_thin_walls():
    frames, true, d = _view((200, 400), [-60.0, 0.0, 60.0], 20.0, 1.2, wall_px=6.0)
    bg = background_from_samples(frames, np.arange(len(frames)))
    channels = find_channels(bg)
    _check(channels, true, d, 20.0)
    assert [c.id for c in channels] == [0, 1, 2]
    ys = [c.from_axis(c.length_px / 2, 0)[1] for c in channels]
    assert ys == sorted(ys)


def test_walls_without_cells_in_the_samples():
    frames, true, d = _view((88, 300), [0.0], 22.0, 0.5, cells=False, n_frames=6)
    bg = background_from_samples(frames, np.arange(len(frames)))
    assert bg.activity.max() == 0
    _check(find_channels(bg), true, d, 22.0)


def test_wide_chamber_gives_no_channel():
    # cells 18 px across in a 200-px wide chamber: not single file
    frames, _, _ = _view((260, 300), [0.0], 100.0, 0.0)
    bg = background_from_samples(frames, np.arange(len(frames)))
    assert bg.cell_size_px == pytest.approx(18, rel=0.3)
    assert find_channels(bg) == []


def test_no_walls_gives_no_channel():
    rng = np.random.default_rng(5)
    mic = Microscope((88, 300), optics=Optics(bit_depth=16), rng=rng)
    frames = np.stack([mic.frame([_disc((20 + 15 * t, 44))]) for t in range(12)])
    bg = background_from_samples(frames, np.arange(12))
    assert find_channels(bg) == []


def test_forced_orientation():
    frames, true, d = _view((88, 300), [0.0], 24.0, 1.0)
    bg = background_from_samples(frames, np.arange(len(frames)))
    _check(find_channels(bg, params=ChannelParams(orientation="horizontal")), true, d, 24.0)
    assert find_channels(bg, params=ChannelParams(orientation="vertical")) == []
    with pytest.raises(ValueError, match="orientation"):
        ChannelParams(orientation="diagonal")


@pytest.mark.parametrize("angle", [8.0, -12.0, 30.0, 44.0, 60.0, -75.0, 90.0])
def test_channels_at_any_angle(angle):
    frames, true, d = _view((320, 320), [0.0], 20.0, angle)
    bg = background_from_samples(frames, np.arange(len(frames)))
    _check(find_channels(bg), true, d, 20.0)


@pytest.mark.parametrize("angle, expected", [(33.0, 33.0), (-20.0, -20.0), (0.4, 0.4),
                                             (80.0, 80.0), (-89.0, -89.0)])
def test_dominant_direction(angle, expected):
    from rbcvision.channel import dominant_direction

    frames, _, _ = _view((320, 320), [0.0], 20.0, angle, cells=False, n_frames=3)
    found, prominence = dominant_direction(np.median(frames, axis=0))
    assert prominence > 4
    assert (found - expected + 90) % 180 - 90 == pytest.approx(0, abs=1.0)


def test_a_tilt_beyond_the_search_limit_is_reported():
    frames, true, d = _view((320, 320), [0.0], 20.0, 12.0)
    bg = background_from_samples(frames, np.arange(len(frames)))
    with pytest.warns(UserWarning, match=r"12\.\d deg from the horizontal axis, beyond "
                                         r"channel.max_tilt_deg = 5"):
        find_channels(bg, params=ChannelParams(max_tilt_deg=5.0))
