"""``rbcvision process`` options for one's own recording: frame range, pictures, re-runs."""

import json
import os
import stat

import cv2
import numpy as np
import pytest

from rbcvision.calibration import Calibration
from rbcvision.cli import main
from rbcvision.commands.process import frame_slice
from rbcvision.errors import RbcVisionError
from rbcvision.overlay import _Style, legend
from rbcvision.pipeline import process_video
from rbcvision.render import SceneSpec, render_recording, write_recording
from rbcvision.render.scene import random_train


@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    """A 40-frame 480x88 TIFF of parachutes at 30 fps, 0.25 um/px (+ sidecar)."""
    rng = np.random.default_rng(5)
    groups = random_train(rng, view_length_um=120.0, duration_s=40 / 30, velocity_um_s=600.0,
                          mix={"single": 0.5, "hydrodynamic": 0.5})
    spec = SceneSpec(width_px=480, height_px=88, n_frames=40, groups=groups)
    frames, _, _ = render_recording(spec, seed=2)
    folder = tmp_path_factory.mktemp("clip")
    return write_recording(frames, folder / "clip.tif", um_per_px=0.25, fps=30.0), frames


def _run(argv, capsys):
    code = main(argv)
    out, err = capsys.readouterr()
    assert code == 0, err
    return out, err


def test_frame_range_on_the_command_line(clip, tmp_path, capsys):
    path, _ = clip
    out = tmp_path / "r"
    _run(["process", str(path), "--out", str(out), "-q", "--first-frame", "4",
          "--last-frame", "30", "--step", "3", "--format", "csv"], capsys)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames_read"] == len(range(4, 30, 3))
    frames = np.unique(np.loadtxt(out / "cells.csv", delimiter=",", skiprows=1,
                                  usecols=0)).astype(int)
    assert set(frames) <= set(range(4, 30, 3))
    assert summary["config"]["read"] == {"chunk_frames": 256, "first_frame": 4,
                                         "last_frame": 30, "step": 3}


def test_pictures_of_chosen_frames(clip, tmp_path, capsys):
    import av

    path, _ = clip
    out = tmp_path / "r"
    _run(["process", str(path), "--out", str(out), "-q", "--overlay", "--overlay-frames",
          "5:40:10", "--overlay-video", "--quicklook"], capsys)
    png = cv2.imread(str(out / "overlay.png"))
    style = _Style.for_frame(88, 480)
    band = legend(960, style).shape[0]
    assert png.shape[0] == 4 * 176 + 4 * max(4, 3 * style.thickness) + band   # 5, 15, 25, 35
    with av.open(str(out / "overlay.mp4")) as f:
        assert sum(1 for _ in f.decode(video=0)) == 4
    assert (out / "quicklook.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["outputs"] == {"format": "parquet", "overlay": True, "overlay_video": True,
                                  "quicklook": True}


def test_a_rerun_leaves_nothing_of_the_earlier_one(clip, tmp_path, capsys):
    path, _ = clip
    out = tmp_path / "r"
    _run(["process", str(path), "--out", str(out), "-q", "--overlay", "--quicklook"], capsys)
    (out / "my_notes.txt").write_text("the user's own file")
    _run(["process", str(path), "--out", str(out), "-q", "--format", "csv"], capsys)
    assert sorted(p.name for p in out.iterdir()) == [
        "cells.csv", "clusters.csv", "config.toml", "my_notes.txt", "pairs.csv",
        "summary.json", "tracks.csv"]


def test_outputs_have_the_umask_permissions(clip, tmp_path, capsys):
    from rbcvision.files import _umask

    path, _ = clip
    out = tmp_path / "r"
    old = os.umask(0o002)
    _umask.cache_clear()
    try:
        _run(["process", str(path), "--out", str(out), "-q"], capsys)
    finally:
        os.umask(old)
        _umask.cache_clear()
    assert stat.S_IMODE(out.stat().st_mode) == 0o775
    assert {stat.S_IMODE(p.stat().st_mode) for p in out.iterdir()} == {0o664}


@pytest.mark.parametrize("argv, message", [
    (["--overlay-frames", "100:200"], "none of these frames is processed"),
    (["--overlay-frames", "a:b"], "whole numbers"),
    (["--step", "0"], "read.step must be >= 1"),
    (["--first-frame", "-1"], "read.first_frame must be >= 0"),
])
def test_bad_frame_options_are_one_line(clip, tmp_path, capsys, argv, message):
    path, _ = clip
    code = main(["process", str(path), "--out", str(tmp_path / "r"), "-q", *argv])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and message in err
    assert not (tmp_path / "r").exists()


def test_the_api_records_the_calibration_it_was_given(clip):
    path, _ = clip
    res = process_video(path, calibration=Calibration(um_per_px=0.25, fps=30.0))
    assert res.summary["calibration"]["source"] == "api"


def test_a_frame_rate_from_the_file_metadata_is_pointed_out(clip, tmp_path):
    _, frames = clip
    avi = write_recording(frames, tmp_path / "meta.avi", um_per_px=0.25, fps=30.0)
    avi.with_suffix(".json").unlink()          # no sidecar: OpenCV reads the AVI's rate
    with pytest.warns(UserWarning, match="taken from the file's metadata"):
        res = process_video(avi)
    assert res.summary["calibration"]["fps"] == pytest.approx(30.0)
    assert any("playback rate" in n for n in res.summary["notes"])


@pytest.mark.parametrize("jobs", ["1", "2"])
def test_jobs_on_the_command_line(clip, tmp_path, capsys, jobs):
    path, _ = clip
    out = tmp_path / "r"
    _run(["process", str(path), "--out", str(out), "-q", "--jobs", jobs], capsys)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames_read"] == 40
    assert (summary["parallel"]["mode"] == "serial") == (jobs == "1")


def test_bad_jobs_is_one_line(clip, tmp_path, capsys):
    path, _ = clip
    code = main(["process", str(path), "--out", str(tmp_path / "r"), "-q", "--jobs", "-1"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "jobs must be a whole number" in err


@pytest.mark.parametrize("text, n, expected", [
    ("0:10:3", 100, [0, 3, 6, 9]), (":3", 100, [0, 1, 2]), ("95:", 100, [95, 96, 97, 98, 99]),
    ("::50", 120, [0, 50, 100]), ("200:300", 100, []),
])
def test_frame_slice(text, n, expected):
    assert frame_slice(text, n).tolist() == expected


@pytest.mark.parametrize("text", ["5", "a:b", "0:10:0", "1:2:3:4"])
def test_bad_frame_range_is_one_clear_error(text):
    with pytest.raises(RbcVisionError, match="frame range"):
        frame_slice(text, 100)
