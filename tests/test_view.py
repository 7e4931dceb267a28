"""A region of interest and a mask, applied before every stage."""

import cv2
import numpy as np
import pytest

from rbcvision.cli import main
from rbcvision.config import PipelineConfig
from rbcvision.errors import RbcVisionError
from rbcvision.pipeline import process_video
from rbcvision.render import SceneSpec, render_recording, write_recording
from rbcvision.render.scene import random_train
from rbcvision.view import ViewParams, make_view, parse_roi


@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    """A 30-frame 480x88 TIFF of parachutes at 30 fps, 0.25 um/px, and its results."""
    rng = np.random.default_rng(9)
    groups = random_train(rng, view_length_um=120.0, duration_s=1.0, velocity_um_s=600.0,
                          mix={"single": 0.6, "hydrodynamic": 0.4})
    frames, truth, _ = render_recording(SceneSpec(width_px=480, height_px=88, n_frames=30,
                                                  groups=groups), seed=6)
    folder = tmp_path_factory.mktemp("view")
    path = write_recording(frames, folder / "clip.tif", um_per_px=0.25, fps=30.0)
    return path, frames, process_video(path)


def _inside(cells, x0, x1, margin):
    keep = (cells["x_px"] > x0 + margin) & (cells["x_px"] < x1 - margin)
    return cells[keep & ~cells["edge"]]


def test_roi_keeps_the_whole_frames_coordinates(clip):
    path, _, whole = clip
    res = process_video(path, config=PipelineConfig(view=ViewParams(roi=(120, 0, 360, 88))))
    cells = res.cells
    assert res.summary["view"] == {"box": [120, 0, 360, 88], "masked": False}
    assert cells["x_px"].between(120, 360).all()
    # the cells well inside the region are the whole frame's, at the same positions
    ref = _inside(whole.cells, 120, 360, 30)
    got = _inside(cells, 120, 360, 30)
    assert len(ref) > 30 and len(got) == len(ref)
    m = ref.merge(got, on="frame", suffixes=("", "_roi"))
    m = m[np.hypot(m["x_px"] - m["x_px_roi"], m["y_px"] - m["y_px_roi"]) < 2]
    assert len(m) == len(ref)
    assert np.median(np.abs(m["x_px"] - m["x_px_roi"])) < 0.02
    assert np.median(np.abs(m["length_um"] - m["length_um_roi"])) < 0.02
    # the channel keeps its position in the frame: its axis lies on the whole frame's
    _, offset = whole.channels[0].to_axis(*res.channels[0].origin)
    assert abs(offset) < 0.3


def test_mask_measures_only_where_it_is_set(clip, tmp_path):
    path, frames, whole = clip
    mask = np.zeros(frames.shape[1:], np.uint8)
    mask[:, 200:] = 255
    mask_path = tmp_path / "mask.png"
    cv2.imwrite(str(mask_path), mask)
    res = process_video(path, config=PipelineConfig(view=ViewParams(mask=str(mask_path))))
    assert res.summary["view"] == {"box": [200, 0, 480, 88], "masked": False}
    assert (res.cells["x_px"] > 200).all()
    # a mask that is not a rectangle: the left half of the box is dark, unmeasured
    mask[:40, 200:260] = 0
    cv2.imwrite(str(mask_path), mask)
    res = process_video(path, config=PipelineConfig(view=ViewParams(mask=str(mask_path))))
    assert res.summary["view"]["masked"]
    inner = res.cells[(res.cells["x_px"] > 300) & ~res.cells["edge"]]
    assert len(inner) >= 0.9 * len(_inside(whole.cells, 300, 480, 0))


def test_a_dark_vignetted_corner_outside_the_mask_gives_no_detection(clip, tmp_path):
    _, frames, whole = clip
    rng = np.random.default_rng(1)
    dark = frames.astype(np.float32)
    dark[:, :, :100] *= 0.3                       # a vignetted side of the field
    dark[:, :, :100] += rng.normal(0, 12, dark[:, :, :100].shape)
    dark = np.clip(dark, 0, 255).astype(np.uint8)
    path = write_recording(dark, tmp_path / "vignette.tif", um_per_px=0.25, fps=30.0)
    mask = np.full(frames.shape[1:], 255, np.uint8)
    mask[:, :110] = 0
    cv2.imwrite(str(tmp_path / "m.png"), mask)
    res = process_video(path, config=PipelineConfig(view=ViewParams(mask=str(tmp_path / "m.png"))))
    assert (res.cells["x_px"] >= 110).all()
    assert len(res.channels) == 1


@pytest.mark.parametrize("argv, message", [
    (["--roi", "0,0,100"], "four whole numbers"),
    (["--roi", "a,b,c,d"], "four whole numbers"),
    (["--roi", "100,0,50,88"], "0 <= X0 < X1"),
    (["--roi", "0,0,900,88"], "beyond the 480x88 frame"),
    (["--mask", "nope.png"], "no such mask image"),
])
def test_bad_view_is_one_line_and_exit_2(clip, tmp_path, capsys, argv, message):
    path, _, _ = clip
    code = main(["process", str(path), "--out", str(tmp_path / "r"), "-q", *argv])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and message in err
    assert not (tmp_path / "r").exists()


def test_bad_masks(tmp_path):
    cv2.imwrite(str(tmp_path / "small.png"), np.full((10, 10), 255, np.uint8))
    cv2.imwrite(str(tmp_path / "empty.png"), np.zeros((88, 480), np.uint8))
    (tmp_path / "text.png").write_text("not an image")
    for name, match in (("small", "the mask is 10x10 px"), ("empty", "no non-zero"),
                        ("text", "not a readable image")):
        with pytest.raises(RbcVisionError, match=match):
            make_view(ViewParams(mask=str(tmp_path / f"{name}.png")), (88, 480))


def test_cli_roi_and_config_key(clip, tmp_path, capsys):
    import json

    path, _, _ = clip
    cfg = tmp_path / "c.toml"
    cfg.write_text("[view]\nroi = [100, 0, 400, 88]\n")
    assert main(["process", str(path), "--out", str(tmp_path / "a"), "-q", "--config",
                 str(cfg)]) == 0
    assert main(["process", str(path), "--out", str(tmp_path / "b"), "-q", "--roi",
                 "100,0,400,88"]) == 0
    capsys.readouterr()
    a, b = (json.loads((tmp_path / d / "summary.json").read_text()) for d in "ab")
    assert a["view"] == b["view"] == {"box": [100, 0, 400, 88], "masked": False}
    assert parse_roi(" 1, 2,3 ,4") == (1, 2, 3, 4)
