"""Damaged inputs: a TIFF stack cut short is read up to its last whole frame, and a file
that is no recording gives one clear line (no errno numbers, no byte dumps)."""

from __future__ import annotations

import numpy as np
import pytest
import tifffile

from rbcvision.errors import RbcVisionError
from rbcvision.reading import ReadParams, open_recording

T, H, W = 240, 24, 40


def _cut(path, fraction=0.6):
    """Truncate ``path`` to ``fraction`` of its bytes, as an interrupted copy leaves it."""
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * fraction)])


def _frames(dtype, seed=0):
    rng = np.random.default_rng(seed)
    top = 255 if dtype == np.uint8 else 4000
    return rng.integers(0, top, (T, H, W)).astype(dtype)


@pytest.mark.parametrize(("dtype", "options"), [
    (np.uint8, {}),                                   # tifffile's own shaped stack
    (np.uint16, {}),
    (np.uint16, {"byteorder": ">"}),
    (np.uint8, {"imagej": True}),
    (np.uint8, {"bigtiff": True}),
    (np.uint8, {"compression": "zlib"}),              # pages read one by one
], ids=["u8", "u16", "u16-big-endian", "imagej", "bigtiff", "zlib"])
def test_a_cut_stack_reads_the_frames_that_are_there(tmp_path, dtype, options):
    frames = _frames(dtype)
    path = tmp_path / "cut.tif"
    tifffile.imwrite(path, frames, **options)
    _cut(path)
    with pytest.warns(UserWarning, match=r"damaged TIFF .*frame\(s\) readable"), \
            open_recording(path, params=ReadParams(chunk_frames=64)) as rec:
        n = rec.n_frames
        # the frames are whole: at least half of them survive 60 % of the bytes
        assert T // 2 < n < T
        assert rec.truncated_at == n
        got = np.concatenate([c for _, c in rec.iter_chunks()])
        np.testing.assert_array_equal(got, frames[:n])
        np.testing.assert_array_equal(rec.read([n - 1, 0]), frames[[n - 1, 0]])


def test_the_count_is_the_whole_frames_in_the_bytes(tmp_path):
    frames = _frames(np.uint16, seed=2)
    path = tmp_path / "cut.tif"
    tifffile.imwrite(path, frames)
    with tifffile.TiffFile(path) as tif:
        offset = tif.series[0].dataoffset
    frame_bytes = H * W * 2
    keep = offset + 100 * frame_bytes + frame_bytes // 2   # 100 frames and a half
    path.write_bytes(path.read_bytes()[:keep])
    with pytest.warns(UserWarning, match=r"100 of 240 frame\(s\) readable"), \
            open_recording(path) as rec:
        assert rec.n_frames == 100
        np.testing.assert_array_equal(rec.read(range(95, 100)), frames[95:100])


def test_a_cut_stack_with_a_frame_range(tmp_path):
    frames = _frames(np.uint8, seed=3)
    path = tmp_path / "cut.tif"
    tifffile.imwrite(path, frames)
    _cut(path)
    params = ReadParams(first_frame=10, last_frame=200, step=3, chunk_frames=16)
    with pytest.warns(UserWarning, match="damaged TIFF"), open_recording(path,
                                                                           params=params) as rec:
        idx = rec.frame_indices
        assert idx[0] == 10 and idx[-1] < rec.n_frames
        got = np.concatenate([c for _, c in rec.iter_chunks()])
        np.testing.assert_array_equal(got, frames[idx])


def test_an_intact_stack_is_not_touched(tmp_path, recwarn):
    frames = _frames(np.uint16, seed=4)
    path = tmp_path / "whole.tif"
    tifffile.imwrite(path, frames, compression="zlib")
    with open_recording(path) as rec:
        assert (rec.n_frames, rec.truncated_at) == (T, None)
        np.testing.assert_array_equal(rec.read([0, T - 1]), frames[[0, T - 1]])
    assert not [w for w in recwarn if "damaged" in str(w.message)]


def test_the_pipeline_processes_a_cut_stack(tmp_path):
    from rbcvision.calibration import Calibration
    from rbcvision.pipeline import process_video
    from rbcvision.render import SceneSpec, render_recording
    from rbcvision.render.scene import random_train

    rng = np.random.default_rng(11)
    groups = random_train(rng, view_length_um=80.0, duration_s=2.0, velocity_um_s=500.0,
                          mix={"single": 1.0})
    spec = SceneSpec(width_px=320, height_px=88, n_frames=60, groups=groups)
    frames, _, _ = render_recording(spec, seed=5)
    path = tmp_path / "cut.tif"
    tifffile.imwrite(path, frames)
    _cut(path)
    calibration = Calibration(um_per_px=0.25, fps=30.0, source="cli")
    with pytest.warns(UserWarning, match="damaged"):
        res = process_video(path, calibration=calibration, processes=False)
    s = res.summary
    assert 30 < s["frames_read"] < 60
    assert s["truncated_at"] == s["frames_read"]
    assert res.cells.empty or res.cells["frame"].max() < s["frames_read"]


@pytest.mark.parametrize("name", ["junk.avi", "junk.mp4", "junk.mkv", "junk.tif", "junk.cih"])
def test_a_garbage_file_is_one_clear_line(tmp_path, name):
    path = tmp_path / name
    path.write_bytes(np.random.default_rng(9).bytes(4096))
    with pytest.raises(RbcVisionError) as err:
        open_recording(path)
    msg = str(err.value)
    assert msg.count(str(path)) == 1, msg            # the path once, not again in the reason
    assert "\n" not in msg and "Errno" not in msg and "\\x" not in msg and "b'" not in msg
    assert "expected" in msg
