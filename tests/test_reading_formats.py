"""Reading frames: every format gives back the frames written, lazily and in order."""

from __future__ import annotations

import warnings

import cv2
import numpy as np
import pytest
import tifffile

from rbcvision.errors import RbcVisionError
from rbcvision.reading import ReadParams, natural_key, open_recording

T, H, W = 30, 24, 40


def _frames(dtype, seed=0, hi=None):
    rng = np.random.default_rng(seed)
    if dtype == np.float32:
        return rng.random((T, H, W), dtype=np.float32)
    hi = hi or np.iinfo(dtype).max
    return rng.integers(0, hi, (T, H, W), endpoint=True).astype(dtype)


def _all(rec, n=None):
    chunks = list(rec.iter_chunks(n))
    return [s for s, _ in chunks], np.concatenate([c for _, c in chunks])


@pytest.mark.parametrize(("dtype", "hi", "depth"), [
    (np.uint8, None, 8), (np.uint16, 4095, 12), (np.uint16, None, 16), (np.float32, None, 32)])
@pytest.mark.parametrize("compress", [None, "zlib"])
def test_tiff_roundtrip(tmp_path, dtype, hi, depth, compress):
    frames = _frames(dtype, hi=hi)
    path = tmp_path / "stack.tif"
    tifffile.imwrite(path, frames, compression=compress)
    with open_recording(path) as rec:
        assert (rec.n_frames, rec.shape, rec.dtype, rec.bit_depth) == (T, (H, W), dtype, depth)
        assert (rec._mmap is not None) == (compress is None)
        starts, got = _all(rec, 8)
        assert starts == [0, 8, 16, 24]
        np.testing.assert_array_equal(got, frames)
        np.testing.assert_array_equal(rec.read([17, 3, 17]), frames[[17, 3, 17]])


def test_tiff_imagej_calibration(tmp_path):
    path = tmp_path / "cal.tif"
    tifffile.imwrite(path, _frames(np.uint8), imagej=True, resolution=(1 / 0.27, 1 / 0.27),
                     metadata={"unit": "um", "finterval": 1 / 300, "axes": "TYX"})
    with open_recording(path) as rec:
        cal = rec.metadata_calibration
    assert cal.um_per_px == pytest.approx(0.27, rel=1e-5)
    assert cal.fps == pytest.approx(300, rel=1e-6)
    assert cal.source == "metadata"


def test_tiff_without_calibration_gives_none(tmp_path):
    path = tmp_path / "plain.tif"
    tifffile.imwrite(path, _frames(np.uint8))
    with open_recording(path) as rec:
        assert rec.metadata_calibration is None


def test_colour_tiff_warns_and_gives_luma(tmp_path):
    rng = np.random.default_rng(1)
    rgb = rng.integers(0, 255, (4, H, W, 3)).astype(np.uint8)
    path = tmp_path / "rgb.tif"
    tifffile.imwrite(path, rgb, photometric="rgb")
    with pytest.warns(UserWarning, match="colour"), open_recording(path) as rec:
        _, got = _all(rec)
    expected = rgb.astype(np.float32) @ np.array([0.299, 0.587, 0.114], np.float32)
    assert got.shape == (4, H, W)
    assert np.abs(got - expected).max() <= 0.5 + 1e-3


def test_grey_stored_as_rgb_does_not_warn(tmp_path):
    grey = _frames(np.uint8)[:3]
    for i, g in enumerate(grey):
        cv2.imwrite(str(tmp_path / f"f{i}.png"), np.dstack([g, g, g]))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with open_recording(tmp_path) as rec:
            _, got = _all(rec)
    np.testing.assert_array_equal(got, grey)


def test_folder_natural_sort_and_16bit(tmp_path):
    frames = _frames(np.uint16)[:12]
    for i, f in enumerate(frames):
        cv2.imwrite(str(tmp_path / f"frame_{i}.png"), f)
    assert sorted(["f_10", "f_2", "f_1"], key=natural_key) == ["f_1", "f_2", "f_10"]
    with open_recording(tmp_path) as rec:
        assert rec.n_frames == 12 and rec.bit_depth == 16
        _, got = _all(rec, 5)
    np.testing.assert_array_equal(got, frames)


def test_first_last_step(tmp_path):
    frames = _frames(np.uint8)
    path = tmp_path / "s.tif"
    tifffile.imwrite(path, frames)
    params = ReadParams(first_frame=3, last_frame=20, step=4, chunk_frames=2)
    with open_recording(path, params=params) as rec:
        starts, got = _all(rec)
        np.testing.assert_array_equal(rec.frame_indices, [3, 7, 11, 15, 19])
    assert starts == [3, 11, 19]
    np.testing.assert_array_equal(got, frames[3:20:4])


def _write_video(path, frames, fourcc):
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), 30, (W, H), isColor=False)
    for f in frames:
        w.write(f)
    w.release()


@pytest.mark.parametrize(("fourcc", "suffix", "tol"), [("FFV1", "avi", 0), ("MJPG", "avi", 12)])
def test_video_frames_exact_and_random_access(tmp_path, fourcc, suffix, tol):
    # smooth content so lossy MJPG stays close to the truth
    yy, xx = np.mgrid[:H, :W]
    frames = np.stack([(128 + 60 * np.sin(xx / 5 + t / 3) * np.cos(yy / 7)).astype(np.uint8)
                       for t in range(T)])
    path = tmp_path / f"v.{suffix}"
    _write_video(path, frames, fourcc)
    with open_recording(path) as rec:
        assert (rec.n_frames, rec.shape, rec.bit_depth, rec.truncated_at) == (T, (H, W), 8, None)
        assert rec.metadata_calibration.fps == pytest.approx(30)
        starts, got = _all(rec, 16)
        assert starts == [0, 16]
        assert np.abs(got.astype(int) - frames).max() <= tol
        # random access returns exactly the frames of the sequential pass
        np.testing.assert_array_equal(rec.read([25, 2, 9]), got[[25, 2, 9]])


def test_video_16bit_ffv1(tmp_path):
    import av

    frames = _frames(np.uint16)[:10]
    path = tmp_path / "v16.mkv"
    with av.open(str(path), "w") as c:
        st = c.add_stream("ffv1", rate=30)
        st.width, st.height, st.pix_fmt = W, H, "gray16le"
        for f in frames:
            for p in st.encode(av.VideoFrame.from_ndarray(f, format="gray16le")):
                c.mux(p)
        for p in st.encode():
            c.mux(p)
    with open_recording(path) as rec:
        assert rec.dtype == np.uint16 and rec.bit_depth == 16
        _, got = _all(rec)
    np.testing.assert_array_equal(got, frames)


def test_truncated_video_reads_what_is_there(tmp_path):
    frames = _frames(np.uint8)
    full = tmp_path / "full.avi"
    _write_video(full, frames, "FFV1")
    cut = tmp_path / "cut.avi"
    data = full.read_bytes()
    cut.write_bytes(data[: len(data) * 2 // 3])
    with pytest.warns(UserWarning, match="truncated"), open_recording(cut) as rec:
        _, got = _all(rec, 8)
        assert rec.truncated_at is not None and 5 < rec.truncated_at < T
        assert len(got) == rec.truncated_at == rec.n_frames
    np.testing.assert_array_equal(got, frames[: len(got)])


@pytest.mark.parametrize("fraction", [0.6, 0.61, 0.62])
def test_cut_video_counts_only_decodable_frames(tmp_path, fraction):
    # a cut often ends inside a packet: it counts, but must not be handed out
    yy, xx = np.mgrid[:H, :W]
    frames = np.stack([(100 + 50 * np.sin(xx / 4 + t) * np.cos(yy / 3)).astype(np.uint8)
                       for t in range(T)])
    full = tmp_path / "full.avi"
    _write_video(full, frames, "FFV1")
    cut = tmp_path / "cut.avi"
    data = full.read_bytes()
    cut.write_bytes(data[: int(len(data) * fraction)])
    with pytest.warns(UserWarning, match="truncated"), open_recording(cut) as rec:
        n = rec.n_frames
        assert rec.truncated_at == n and 0 < n < T
        np.testing.assert_array_equal(rec.read(np.arange(n)), frames[:n])


@pytest.mark.parametrize("kind", ["missing", "empty", "text", "garbage_tif", "empty_dir"])
def test_bad_input_raises_one_clear_error(tmp_path, kind):
    path = {"missing": tmp_path / "nope.avi", "empty": tmp_path / "e.avi",
            "text": tmp_path / "notes.mp4", "garbage_tif": tmp_path / "g.tif",
            "empty_dir": tmp_path / "d"}[kind]
    if kind == "empty":
        path.write_bytes(b"")
    elif kind == "text":
        path.write_text("this is not a video\n" * 50)
    elif kind == "garbage_tif":
        path.write_bytes(np.random.default_rng(0).bytes(5000))
    elif kind == "empty_dir":
        path.mkdir()
    with pytest.raises(RbcVisionError):
        open_recording(path)


def test_params_are_validated():
    with pytest.raises(RbcVisionError, match="step"):
        ReadParams(step=0)
    with pytest.raises(RbcVisionError, match="last_frame"):
        ReadParams(first_frame=5, last_frame=5)


def _write_gop_video(path, frames, gop):
    """FFV1 with a keyframe every ``gop`` frames: a random frame needs the ones before it."""
    import av

    with av.open(str(path), "w", format="avi") as c:
        st = c.add_stream("ffv1", rate=30)
        st.width, st.height, st.pix_fmt = W, H, "gray"
        st.codec_context.gop_size = gop
        for f in frames:
            for p in st.encode(av.VideoFrame.from_ndarray(f, format="gray")):
                c.mux(p)
        for p in st.encode():
            c.mux(p)


def test_video_sparse_reads_exact_across_groups_of_pictures(tmp_path):
    frames = _frames(np.uint8, seed=3)
    path = tmp_path / "gop.avi"
    _write_gop_video(path, frames, gop=6)
    rng = np.random.default_rng(4)
    with open_recording(path) as rec:
        assert rec.n_frames == T
        np.testing.assert_array_equal(rec._keys, np.arange(0, T, 6))
        for idx in ([1, 4, 5, 11, 13, 29], [29, 0, 7, 7, 3], rng.integers(0, T, 40)):
            np.testing.assert_array_equal(rec.read(idx), frames[np.asarray(idx)])
        _, seq = _all(rec, 7)
        np.testing.assert_array_equal(seq, frames)


def test_cheap_indices_moves_samples_to_nearby_keyframes(tmp_path):
    frames = _frames(np.uint8, seed=5)
    path = tmp_path / "gop.avi"
    _write_gop_video(path, frames, gop=6)
    want = np.array([0, 7, 14, 22, 29])
    with open_recording(path) as rec:
        got = rec.cheap_indices(want)
        assert len(got) == len(want) and np.all(np.diff(got) > 0)
        np.testing.assert_array_equal(got, [0, 6, 12, 24, 29])  # 29: no keyframe near
        # a keyframe is never taken by two samples, nor does a sample move past half a gap
        np.testing.assert_array_equal(rec.cheap_indices([12, 13]), [12, 13])
        np.testing.assert_array_equal(rec.read(got), frames[got])
    tif = tmp_path / "s.tif"
    tifffile.imwrite(tif, frames)
    with open_recording(tif) as rec:     # page by page: every frame is cheap
        np.testing.assert_array_equal(rec.cheap_indices(want), want)


@pytest.mark.parametrize("suffix", ["avi", "tif"])
def test_prefetch_gives_the_same_chunks(tmp_path, suffix):
    frames = _frames(np.uint8, seed=6)
    path = tmp_path / f"v.{suffix}"
    if suffix == "avi":
        _write_gop_video(path, frames, gop=5)
    else:
        tifffile.imwrite(path, frames, compression="zlib")
    params = ReadParams(first_frame=2, last_frame=27, step=2)
    with open_recording(path, params=params) as rec:
        plain = list(rec.iter_chunks(4))
        ahead = list(rec.iter_chunks(4, prefetch=2))
    assert [s for s, _ in ahead] == [s for s, _ in plain] == [2, 10, 18, 26]
    np.testing.assert_array_equal(np.concatenate([c for _, c in ahead]), frames[2:27:2])


def test_prefetch_stops_its_thread_and_raises_in_the_caller(tmp_path):
    import threading

    path = tmp_path / "v.tif"
    tifffile.imwrite(path, _frames(np.uint8))
    with open_recording(path) as rec:
        for _ in rec.iter_chunks(4, prefetch=1):
            break                      # consumer stops early: the reader must end
        assert not any(t.name == "rbcvision-reader" for t in threading.enumerate())

        def damaged(indices, _read=rec._read_sorted):
            if indices[0] >= 8:
                raise RbcVisionError("page 8 is damaged")
            rec._warn(f"read {indices[0]}", stacklevel=2)
            return _read(indices)

        rec._read_sorted = damaged
        got = []
        with pytest.warns(UserWarning) as caught, \
                pytest.raises(RbcVisionError, match="page 8"):
            for start, _ in rec.iter_chunks(4, prefetch=1):
                got.append(start)
        assert got == [0, 4]
        assert [str(w.message) for w in caught] == ["read 0", "read 4"]
        assert rec._deferred is None   # warnings go straight out again


def test_tifffile_log_lines_become_one_warning_and_logger_is_restored(tmp_path, caplog):
    import logging

    full = tmp_path / "full.tif"
    tifffile.imwrite(full, _frames(np.uint8), imagej=True)
    data = full.read_bytes()
    cut = tmp_path / "cut.tif"
    cut.write_bytes(data[: len(data) // 2])
    logger = logging.getLogger("tifffile")
    level, filters = logger.level, list(logger.filters)
    with caplog.at_level(logging.DEBUG), pytest.warns(UserWarning, match="damaged TIFF"), \
            open_recording(cut) as rec:
        assert 0 < rec.n_frames < T
    assert not [r for r in caplog.records if r.name.startswith("tifffile")]
    assert (logger.level, logger.filters) == (level, filters)
    with warnings.catch_warnings():
        warnings.simplefilter("error")   # an intact stack: no warning at all
        with open_recording(full) as rec:
            assert rec.n_frames == T
