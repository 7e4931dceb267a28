"""process_video options and notes: frame step and range, too-fast flows, progress."""

import numpy as np
import pytest

from rbcvision.config import PipelineConfig
from rbcvision.errors import RbcVisionError
from rbcvision.pipeline import process_video
from rbcvision.reading import ReadParams
from rbcvision.render import SceneSpec, render_recording, write_recording
from rbcvision.render.scene import random_train


def clip(tmp_path, *, v_um_s, n_frames=60, width=480, seed=4):
    tmp_path.mkdir(exist_ok=True)
    rng = np.random.default_rng(seed)
    groups = random_train(rng, view_length_um=width * 0.25, duration_s=n_frames / 30.0,
                          velocity_um_s=v_um_s, mix={"single": 0.6, "hydrodynamic": 0.4})
    spec = SceneSpec(width_px=width, height_px=88, n_frames=n_frames, groups=groups)
    frames, truth, _ = render_recording(spec, seed=seed)
    return write_recording(frames, tmp_path / "clip.tif", um_per_px=0.25, fps=30.0), truth


def test_frame_step_and_range_keep_input_indices_and_velocities(tmp_path):
    path, truth = clip(tmp_path, v_um_s=450.0)     # 60 px per input frame
    config = PipelineConfig(read=ReadParams(first_frame=10, last_frame=58, step=2))
    res = process_video(path, config=config)
    assert res.summary["frames_read"] == 24
    assert set(res.cells["frame"]) <= set(range(10, 58, 2))
    assert res.summary["flow"]["0"]["displacement_px_frame"] == pytest.approx(60.0, rel=0.01)
    v = res.tracks.loc[res.tracks["n_frames"] >= 3, "velocity_um_s"]
    assert len(v) >= 5 and np.abs(v / 450.0 - 1).max() <= 0.01


def test_too_fast_flow_is_flagged_in_the_summary(tmp_path):
    path, _ = clip(tmp_path, v_um_s=1500.0, n_frames=40)   # 200 px/frame in a 480 px view
    res = process_video(path)
    assert any("too fast to link" in n for n in res.summary["notes"])
    assert res.summary["flow"]["0"]["displacement_px_frame"] == pytest.approx(200.0, rel=0.01)
    assert not res.summary["flow"]["0"]["at_search_limit"]
    # beyond the search (50 % of the view per frame) the value is unreliable, but the
    # scene is still flagged as too fast
    faster, _ = clip(tmp_path / "f", v_um_s=1800.0, n_frames=40)
    res = process_video(faster)
    assert any("too fast to link" in n or "edge of the search" in n
               for n in res.summary["notes"])


def test_bad_arguments_refused(tmp_path):
    path, _ = clip(tmp_path, v_um_s=450.0, n_frames=10)
    with pytest.raises(RbcVisionError, match="viscosity"):
        process_video(path, viscosity_mPas=0.0)
    with pytest.raises(RbcVisionError, match="PipelineConfig"):
        process_video(path, config={"link": {}})


@pytest.mark.parametrize("velocity_mm_s", [5.0, 20.0])
def test_cells_faster_than_the_view_are_flagged_not_silently_wrong(tmp_path, velocity_mm_s):
    # 30 fps, 0.25 um/px, a 600-px view: 5 mm/s is 667 px per frame, 20 mm/s 2667 px
    from rbcvision.synth.config import SynthConfig
    from rbcvision.synth.experiment import run_experiment, write_experiment

    cfg = SynthConfig.from_dict({
        "recording": {"solution": "BS", "dp_mbar": 100, "velocity_mm_s": velocity_mm_s,
                      "fps": 30.0, "frames": 45, "width_px": 600, "hematocrit_pct": 0.8,
                      "seed": 3},
        "train": {"shapes": "parametric"}})
    write_experiment(run_experiment(cfg), tmp_path / "exp")
    res = process_video(tmp_path / "exp" / "recording.tif")
    notes = " ".join(res.summary["notes"])
    assert "too large to link" in notes, notes


def test_linkable_scene_has_no_linking_flag(tmp_path):
    path, _ = clip(tmp_path, v_um_s=450.0, n_frames=40)
    notes = " ".join(process_video(path).summary["notes"])
    assert "too large to link" not in notes and "unreliable" not in notes
