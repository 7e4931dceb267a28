"""Channels at any angle: found, measured in channel coordinates, the same targets."""

import math

import numpy as np
import pytest

from rbcvision.pipeline import process_video
from rbcvision.render import ChannelSpec, SceneSpec, render_recording, write_recording
from rbcvision.render.scene import random_train
from rbcvision.validate import missed_targets, score_tables

UM, FPS, V = 0.25, 30.0, 1390.0


@pytest.mark.slow
@pytest.mark.parametrize("tilt", [12.0, 30.0])
def test_a_tilted_channel_meets_the_targets(tilt, tmp_path):
    w, h = 720, 420
    a = math.radians(tilt)
    view_um = min(w / math.cos(a), h / math.sin(a)) * UM
    rng = np.random.default_rng(int(tilt))
    groups = random_train(rng, view_length_um=view_um, duration_s=45 / FPS, velocity_um_s=V,
                          mix={"single": 0.5, "hydrodynamic": 0.3, "adhering": 0.2},
                          kinds=("parachute",))
    spec = SceneSpec(width_px=w, height_px=h, um_per_px=UM, fps=FPS, n_frames=45,
                     channels=(ChannelSpec(tilt_deg=tilt),), groups=groups)
    frames, truth, channels = render_recording(spec, seed=2)
    res = process_video(write_recording(frames, tmp_path / "tilted.tif", um_per_px=UM,
                                        fps=FPS))
    assert len(res.channels) == 1
    found = math.degrees(math.atan2(res.channels[0].direction[1], res.channels[0].direction[0]))
    assert found == pytest.approx(tilt, abs=0.05)
    scores = score_tables(truth["cells"], res.cells, truth_pairs=truth["pairs"],
                          result_pairs=res.pairs, um_per_px=UM)
    assert scores["n_matched"] > 200
    assert missed_targets(scores) == [], scores
