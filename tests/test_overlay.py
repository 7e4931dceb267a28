"""Overlays a person can read: chosen frames, sizes that scale, a legend, a video."""

import numpy as np
import pytest

from rbcvision.errors import RbcVisionError
from rbcvision.overlay import (
    KIND_COLOURS,
    _Style,
    annotate,
    legend,
    write_overlay,
    write_overlay_video,
)
from rbcvision.pipeline import process_video
from rbcvision.render import SceneSpec, render_recording, write_recording
from rbcvision.render.scene import random_train


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    rng = np.random.default_rng(11)
    groups = random_train(rng, view_length_um=120.0, duration_s=1.0, velocity_um_s=600.0,
                          mix={"single": 0.5, "hydrodynamic": 0.5})
    spec = SceneSpec(width_px=480, height_px=88, n_frames=30, groups=groups)
    frames, _, _ = render_recording(spec, seed=4)
    path = write_recording(frames, tmp_path_factory.mktemp("ov") / "clip.tif",
                           um_per_px=0.25, fps=30.0)
    return process_video(path)


def test_lines_and_text_grow_with_the_frame():
    small, hd, large = (_Style.for_frame(88, 960), _Style.for_frame(1080, 1920),
                        _Style.for_frame(2048, 4096))
    assert small.scale == 2 and hd.scale == 1
    assert small.thickness <= hd.thickness < large.thickness
    assert small.font_scale <= hd.font_scale < large.font_scale


def test_cells_in_no_cluster_are_not_grey(result):
    det = result.detections
    f = int(det["frame"].iloc[0])
    rows = det[det["frame"] == f]
    img = annotate(np.full((88, 480), 128, np.uint8), rows, result.channels, kinds={})
    colours = {tuple(c) for c in img.reshape(-1, 3)[::7]}
    assert KIND_COLOURS[""] in colours and KIND_COLOURS[""] != (200, 200, 200)


def test_strip_of_chosen_frames_with_a_legend(result, tmp_path):
    import cv2

    path = write_overlay(result, tmp_path / "o.png", frames=[2, 5, 9])
    img = cv2.imread(str(path))
    style = _Style.for_frame(88, 480)
    band = legend(480 * style.scale, style)
    sep = max(4, style.thickness * 3)
    assert img.shape == (3 * 88 * 2 + 3 * sep + band.shape[0], 480 * 2, 3)
    np.testing.assert_array_equal(img[-band.shape[0]:], band)


def test_video_has_every_frame_asked_for(result, tmp_path):
    import av

    frames = np.arange(0, 20, 2)
    path = write_overlay_video(result, tmp_path / "o.mp4", frames=frames)
    with av.open(str(path)) as f:
        stream = f.streams.video[0]
        decoded = [fr.to_ndarray(format="bgr24") for fr in f.decode(stream)]
        rate = float(stream.average_rate)
    assert len(decoded) == len(frames)
    assert decoded[0].shape[1] == 960 and decoded[0].shape[0] > 176   # frame + legend
    assert rate == pytest.approx(30.0)


def test_video_without_frames_is_refused(result, tmp_path):
    with pytest.raises(RbcVisionError, match="no frame"):
        write_overlay_video(result, tmp_path / "o.mp4", frames=[])
