"""The channel found under relief and defocus (rbcvision.channel.find_channels).

Truth from the renderer's wave model at 0.25 um/px: a 22-um channel with single cells
moving through it. Under these optics the darkness of a moving cell is only part of
it (a crescent, a ring), so its size from the darkness alone (``cell_size_px``) was
half a cell and the channel, four such "cells" wide, was taken for a chamber; the
background's ``blob_size_px`` measures the whole cells.
"""

import numpy as np
import pytest

from rbcvision.background import background_from_samples
from rbcvision.channel import find_channels
from rbcvision.render import ChannelSpec, SceneSpec, optics_preset, render_recording
from rbcvision.render.scene import random_train

UM = 0.25


def _background(preset: str, seed: int = 2):
    rng = np.random.default_rng(seed)
    w, n = 640, 16
    groups = random_train(rng, view_length_um=w * UM, duration_s=n / 30.0,
                          velocity_um_s=1390.0, mix={"single": 1.0}, kinds=("parachute",))
    spec = SceneSpec(width_px=w, height_px=int(round(30 / UM)), um_per_px=UM, fps=30.0,
                     n_frames=n, channels=(ChannelSpec(flow=1),), groups=groups,
                     optics=optics_preset(preset, um_per_px=UM))
    frames, _, channels = render_recording(spec, seed=seed + 1)
    return background_from_samples(frames, np.arange(n)), channels


@pytest.mark.parametrize("preset", ["dark", "relief", "defocus_above"])
def test_channel_found_under_each_optics(preset):
    bg, truth = _background(preset)
    found = find_channels(bg)
    assert len(found) == 1, f"{preset}: {found}"
    ch, true = found[0], truth[0]
    assert abs(ch.origin[1] - true.origin[1]) <= 1.0
    assert abs(ch.half_width_px - true.half_width_px) <= 1.0
    # the whole cells' size (parachutes of ~8 um in a 12-um wide channel), not their
    # dark part's: over a third of the channel's width
    assert bg.blob_size_px >= 0.35 * 2 * true.half_width_px
