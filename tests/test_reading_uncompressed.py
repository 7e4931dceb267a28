"""Uncompressed AVI, as high-speed camera software and ImageJ export it: grey
(Y800) and 8-bit indexed (a palette) frames come back exactly, cheaply."""

from __future__ import annotations

import warnings
from fractions import Fraction

import cv2
import numpy as np
import pytest

from rbcvision.reading import open_recording

T, H, W = 30, 24, 40


def _frames(seed=0):
    return np.random.default_rng(seed).integers(0, 255, (T, H, W), endpoint=True,
                                                dtype=np.uint8)


def _write_indexed(path, index_frames, palette_rgb):
    """8-bit indexed rawvideo AVI (BI_RGB with a palette) through PyAV."""
    import av

    bgra = np.zeros((256, 4), np.uint8)
    bgra[:, :3] = palette_rgb[:, ::-1]
    bgra[:, 3] = 255
    with av.open(str(path), "w", format="avi") as out:
        st = out.add_stream("rawvideo", rate=Fraction(30))
        st.width, st.height, st.pix_fmt = W, H, "pal8"
        for f in index_frames:
            vf = av.VideoFrame(W, H, "pal8")
            rows = np.zeros((H, vf.planes[0].line_size), np.uint8)
            rows[:, :W] = f
            vf.planes[0].update(rows.tobytes())
            vf.planes[1].update(bgra.tobytes())
            for p in st.encode(vf):
                out.mux(p)
        for p in st.encode():
            out.mux(p)


def _assert_reads_exactly(path, frames):
    """Every frame, and sparse reads in any order, exactly as written; no warning."""
    meta, got, sparse, caught = _read_all(path)
    assert meta == (T, (H, W), np.uint8, 8)
    np.testing.assert_array_equal(got, frames)
    np.testing.assert_array_equal(sparse, frames[[25, 2, 9, 2]])
    assert caught == []


def _read_all(path):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with open_recording(path) as rec:
            meta = (rec.n_frames, rec.shape, rec.dtype, rec.bit_depth)
            got = np.concatenate([c for _, c in rec.iter_chunks(8)])
            sparse = rec.read([25, 2, 9, 2])
    return meta, got, sparse, [str(w.message) for w in caught]


def test_grey_uncompressed_avi_is_exact(tmp_path):
    frames = _frames()
    path = tmp_path / "raw.avi"
    w = cv2.VideoWriter(str(path), 0, 30, (W, H), isColor=False)   # fourcc 0: uncompressed
    for f in frames:
        w.write(f)
    w.release()
    _assert_reads_exactly(path, frames)


def test_grey_palette_avi_is_exact_after_seeks(tmp_path):
    # the demuxer attaches the palette to the first packet only: frames read
    # after a seek (the frame count, random reads) must still use it
    frames = _frames(1)
    path = tmp_path / "pal.avi"
    _write_indexed(path, frames, np.repeat(np.arange(256, dtype=np.uint8)[:, None], 3, 1))
    _assert_reads_exactly(path, frames)


def test_inverted_grey_palette_maps_indices_to_grey(tmp_path):
    index = _frames(2)
    path = tmp_path / "inv.avi"
    _write_indexed(path, index, np.repeat(255 - np.arange(256, dtype=np.uint8)[:, None], 3, 1))
    _, got, _, caught = _read_all(path)
    np.testing.assert_array_equal(got, 255 - index)
    assert caught == []


def test_colour_palette_warns_once_and_gives_luma(tmp_path):
    index = _frames(3)
    palette = np.random.default_rng(4).integers(0, 255, (256, 3), endpoint=True,
                                                dtype=np.uint8)
    path = tmp_path / "colour.avi"
    _write_indexed(path, index, palette)
    _, got, _, caught = _read_all(path)
    r, g, b = (palette[:, k].astype(np.float32) for k in range(3))
    luma = np.rint(0.299 * r + 0.587 * g + 0.114 * b).astype(np.uint8)
    np.testing.assert_array_equal(got, luma[index])
    assert len(caught) == 1 and "colour frames converted to grey" in caught[0]


def test_truncated_uncompressed_avi_reads_the_whole_frames(tmp_path):
    frames = _frames(5)
    full = tmp_path / "full.avi"
    w = cv2.VideoWriter(str(full), 0, 30, (W, H), isColor=False)
    for f in frames:
        w.write(f)
    w.release()
    cut = tmp_path / "cut.avi"
    data = full.read_bytes()
    cut.write_bytes(data[: len(data) * 2 // 3])
    with pytest.warns(UserWarning, match="truncated"), open_recording(cut) as rec:
        got = np.concatenate([c for _, c in rec.iter_chunks(8)])
        assert rec.truncated_at is not None and 5 < rec.truncated_at < T
        assert len(got) == rec.truncated_at == rec.n_frames
    np.testing.assert_array_equal(got, frames[: len(got)])
