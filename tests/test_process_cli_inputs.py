"""``rbcvision process``: outputs, options and bad input (one line, no traceback, no output)."""

import json
import tomllib

import numpy as np
import pandas as pd
import pytest

from rbcvision import contracts
from rbcvision.cli import main
from rbcvision.outputs import read_table
from rbcvision.pipeline import process_video, resolve_calibration
from rbcvision.render import ChannelSpec, SceneSpec, render_recording, write_recording
from rbcvision.render.scene import random_train


@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    """A 60-frame 480x88 AVI of parachutes and pairs at 30 fps, 0.25 um/px (+ sidecar)."""
    rng = np.random.default_rng(7)
    groups = random_train(rng, view_length_um=120.0, duration_s=2.0, velocity_um_s=600.0,
                          mix={"single": 0.5, "hydrodynamic": 0.5})
    spec = SceneSpec(width_px=480, height_px=88, n_frames=60, groups=groups)
    frames, truth, _ = render_recording(spec, seed=3)
    folder = tmp_path_factory.mktemp("clip")
    path = write_recording(frames, folder / "clip.avi", um_per_px=0.25, fps=30.0)
    return path, frames, truth


def run_cli(argv, capsys):
    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def test_process_writes_every_table_and_summary(clip, tmp_path, capsys):
    path, _, truth = clip
    out = tmp_path / "res"
    code, stdout, err = run_cli(["process", str(path), "--out", str(out), "-q"], capsys)
    assert code == 0, err
    for name in contracts.TABLES:
        df = read_table(out / f"{name}.parquet", name)
        assert list(df.columns[: len(contracts.SCHEMAS[name])]) == list(contracts.SCHEMAS[name])
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames_read"] == 60
    assert summary["calibration"]["source"] == "sidecar"
    assert summary["n_tracks"] >= truth["cells"]["particle"].nunique() * 0.9
    assert tomllib.loads((out / "config.toml").read_text())["clusters"]["length_factor"] == 1.5
    assert "results in" in stdout
    assert not list(tmp_path.glob(".res.partial-*"))


def test_csv_config_viscosity_and_overlay(clip, tmp_path, capsys):
    path, _, _ = clip
    cfg = tmp_path / "c.toml"
    cfg.write_text("[clusters]\nlength_factor = 1.2\n[link]\nmemory = 2\n")
    out = tmp_path / "res"
    code, _, err = run_cli(["process", str(path), "--out", str(out), "--format", "csv",
                            "--config", str(cfg), "--viscosity-mpas", "1.2", "--overlay",
                            "--um-per-px", "0.25", "--fps", "30", "-q"], capsys)
    assert code == 0, err
    assert (out / "cells.csv").is_file() and not (out / "cells.parquet").exists()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["config"]["clusters"]["length_factor"] == 1.2
    assert summary["config"]["link"]["memory"] == 2
    assert summary["calibration"]["source"] == "cli"
    v = summary["mean_velocity_um_s"]
    assert v == pytest.approx(600.0, rel=0.01)
    # Ca = eta v a^2 / kappa with a = 3 um, kappa = 4e-19 J
    assert summary["capillary_number"] == pytest.approx(1.2e-3 * v * 1e-6 * 9e-12 / 4e-19)
    png = (out / "overlay.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 1000


def test_without_calibration_px_columns_filled_um_nan(clip, tmp_path):
    path, frames, _ = clip
    bare = write_recording(frames, tmp_path / "bare.avi")   # sidecar without numbers
    with pytest.warns(UserWarning, match="no pixel size"):
        res = process_video(bare)
    assert res.cells["s_um"].isna().all() and res.cells["s_px"].notna().all()
    assert res.pairs["gap_um"].isna().all() and res.pairs["gap_px"].notna().all()
    assert res.summary["mean_velocity_um_s"] is None or np.isnan(res.summary["mean_velocity_um_s"])
    assert res.summary["mean_velocity_px_frame"] == pytest.approx(600 / 30 / 0.25, rel=0.01)


@pytest.mark.parametrize("case", ["missing", "empty", "text", "corrupt_tiff", "folder"])
def test_bad_input_one_line_no_output(case, tmp_path, capsys):
    path = tmp_path / {"missing": "nope.avi", "empty": "empty.avi", "text": "notes.avi",
                       "corrupt_tiff": "bad.tif", "folder": "frames"}[case]
    if case == "empty":
        path.write_bytes(b"")
    elif case == "text":
        path.write_text("this is not a video\n" * 50)
    elif case == "corrupt_tiff":
        path.write_bytes(b"II*\x00" + np.random.default_rng(0).bytes(5000))
    elif case == "folder":
        path.mkdir()
        (path / "readme.txt").write_text("no frames here")
    out = tmp_path / "res"
    code, stdout, err = run_cli(["process", str(path), "--out", str(out)], capsys)
    assert code != 0
    lines = [x for x in err.splitlines() if x.strip()]
    assert len(lines) == 1 and lines[0].startswith("rbcvision process: error:"), err
    assert "Traceback" not in err
    assert not out.exists() and not list(tmp_path.glob(".res*"))


@pytest.mark.parametrize("flag", [["--um-per-px", "0"], ["--um-per-px", "-0.2"],
                                  ["--fps", "0"], ["--fps", "nan"], ["--viscosity-mpas", "-1"]])
def test_bad_calibration_refused(clip, flag, tmp_path, capsys):
    path, _, _ = clip
    code, _, err = run_cli(["process", str(path), "--out", str(tmp_path / "r"), *flag], capsys)
    assert code == 2 and "error:" in err and "Traceback" not in err
    assert not (tmp_path / "r").exists()


def test_truncated_video_processes_readable_frames(clip, tmp_path):
    path, _, _ = clip
    data = path.read_bytes()
    cut = tmp_path / "cut.avi"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    with pytest.warns(UserWarning):
        res = process_video(cut)
    s = res.summary
    assert 10 <= s["frames_read"] < 60
    assert s["truncated_at"] is not None and s["truncated_at"] <= 60
    assert any("damaged" in n for n in s["notes"])
    assert res.cells["frame"].max() < s["frames_read"]


def test_no_cells_gives_empty_tables_with_schema(tmp_path):
    rng = np.random.default_rng(1)
    spec = SceneSpec(width_px=320, height_px=88, n_frames=20, channels=(ChannelSpec(),))
    frames, _, _ = render_recording(spec, seed=rng.integers(1000))
    path = write_recording(frames, tmp_path / "empty.tif", um_per_px=0.25, fps=30.0)
    res = process_video(path)
    out = res.write(tmp_path / "res", fmt="csv")
    for name in contracts.TABLES:
        df = read_table(out / f"{name}.csv", name)
        assert len(df) == 0
    assert res.summary["n_cells"] == 0 and res.summary["frames_skipped"] == 20


def test_resolve_calibration_precedence(tmp_path):
    video = tmp_path / "v.avi"
    video.write_bytes(b"")
    (tmp_path / "v.json").write_text(json.dumps({"um_per_px": 0.3, "fps": 100}))
    cal = resolve_calibration(video, um_per_px=0.2)
    assert (cal.um_per_px, cal.fps, cal.source) == (0.2, 100.0, "cli+sidecar")
    cal = resolve_calibration(video)
    assert (cal.um_per_px, cal.fps, cal.source) == (0.3, 100.0, "sidecar")
    (tmp_path / "v.json").write_text("{broken")
    with pytest.raises(Exception, match="not valid JSON"):
        resolve_calibration(video)
    none = resolve_calibration(tmp_path / "w.avi", um_per_px=0.25, fps=30)
    assert none.source == "cli"


def test_write_is_atomic_and_replaces_old_results(clip, tmp_path):
    path, _, _ = clip
    res = process_video(path)
    out = res.write(tmp_path / "res")
    first = pd.read_parquet(out / "cells.parquet")
    (out / "keep.txt").write_text("user file")
    res.write(out)
    assert (out / "keep.txt").is_file()
    pd.testing.assert_frame_equal(first, pd.read_parquet(out / "cells.parquet"))
