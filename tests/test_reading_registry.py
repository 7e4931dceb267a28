"""The reader registry: one class per format, chosen by suffix and priority."""

from __future__ import annotations

import numpy as np
import pytest
import tifffile

from rbcvision.errors import RbcVisionError
from rbcvision.reading import (
    FolderRecording,
    Recording,
    TiffRecording,
    VideoRecording,
    describe_formats,
    open_recording,
    reader_for,
    readers,
    register,
    registry,
)


class _NpyRecording(Recording):
    """A stand-in format: a ``.npy`` array of frames, as a new reader would be written."""

    label = "a NumPy stack"
    suffixes = (".npy",)
    priority = 10

    def __init__(self, path, params):
        super().__init__(path, params)
        self._frames = np.load(path, mmap_mode="r")
        self.n_frames = len(self._frames)
        self.shape = self._frames.shape[1:]
        self.dtype = self._frames.dtype
        self._set_bit_depth(self._frames[:1])

    def _read_sorted(self, indices):
        return np.asarray(self._frames[indices])

    def close(self):
        self._frames = None


@pytest.fixture
def npy_reader(monkeypatch):
    """Register the stand-in reader for one test only."""
    monkeypatch.setattr(registry, "_READERS", list(registry._READERS))
    return register(_NpyRecording)


def test_each_suffix_has_its_reader(tmp_path):
    tif = tmp_path / "a.TIFF"
    tif.write_bytes(b"x")
    avi = tmp_path / "a.avi"
    avi.write_bytes(b"x")
    other = tmp_path / "a.unknown"   # FFmpeg probes files no other reader claims
    other.write_bytes(b"x")
    assert reader_for(tif) is TiffRecording
    assert reader_for(avi) is VideoRecording
    assert reader_for(other) is VideoRecording
    assert reader_for(tmp_path) is FolderRecording
    assert readers()[-1] is VideoRecording  # the fallback has the lowest priority


def test_a_new_format_is_one_class(tmp_path, npy_reader):
    rng = np.random.default_rng(3)
    frames = rng.integers(0, 4096, (7, 5, 6)).astype(np.uint16)
    path = tmp_path / "stack.npy"
    np.save(path, frames)
    assert reader_for(path) is npy_reader
    assert "a NumPy stack (.npy)" in describe_formats()
    with open_recording(path) as rec:
        assert (rec.n_frames, rec.shape, rec.bit_depth) == (7, (5, 6), 12)
        got = np.concatenate([c for _, c in rec.iter_chunks(3)])
        np.testing.assert_array_equal(got, frames)
        np.testing.assert_array_equal(rec.read([4, 1]), frames[[4, 1]])


def test_every_message_names_every_format(tmp_path):
    text = describe_formats()
    for cls in readers():
        assert cls.label in text
        assert all(s in text for s in cls.suffixes)
    with pytest.raises(RbcVisionError, match="multi-page TIFF"):
        open_recording(tmp_path / "missing.avi")
    empty = tmp_path / "empty.mp4"
    empty.write_bytes(b"")
    with pytest.raises(RbcVisionError, match="folder of images"):
        open_recording(empty)


def test_the_contract_is_abstract():
    class Half(Recording):  # no _read_sorted, no close
        label = "half"

    with pytest.raises(TypeError):
        Half(None, None)
    with pytest.raises(TypeError, match="subclass Recording"):
        register(object)


def test_a_reader_that_sets_too_little_is_refused(tmp_path, monkeypatch):
    class Lazy(_NpyRecording):
        suffixes = (".lazy",)

        def __init__(self, path, params):
            Recording.__init__(self, path, params)  # sets none of the frame attributes

    monkeypatch.setattr(registry, "_READERS", list(registry._READERS))
    register(Lazy)
    path = tmp_path / "a.lazy"
    path.write_bytes(b"x")
    with pytest.raises(TypeError, match="n_frames, shape, dtype, bit_depth"):
        open_recording(path)


def test_tiff_still_reads_through_the_registry(tmp_path):
    frames = np.random.default_rng(0).integers(0, 255, (4, 8, 9)).astype(np.uint8)
    tifffile.imwrite(tmp_path / "s.tif", frames, photometric="minisblack")
    with open_recording(tmp_path / "s.tif") as rec:
        assert isinstance(rec, TiffRecording)
        np.testing.assert_array_equal(rec.read(range(4)), frames)


def test_the_plain_format_table_agrees_with_the_readers():
    from rbcvision.reading import BUILTIN_FORMATS, format_phrase

    by_module = {c.__module__.rsplit(".", 1)[-1]: c for c in readers()
                 if c.__module__.startswith("rbcvision.reading.")}
    assert {m for m, _, _ in BUILTIN_FORMATS} == set(by_module)
    for module, label, suffixes in BUILTIN_FORMATS:
        assert (by_module[module].label, by_module[module].suffixes) == (label, suffixes)
    assert format_phrase() == describe_formats()
    registry.check_builtin_table()


def test_a_reader_that_disagrees_with_the_table_is_refused(monkeypatch):
    monkeypatch.setattr(TiffRecording, "suffixes", (".tif", ".tiff", ".tf8"))
    with pytest.raises(TypeError, match="make them agree"):
        registry.check_builtin_table()


def test_the_format_table_imports_nothing_heavy():
    import subprocess
    import sys

    code = ("import sys; from rbcvision.reading.formats import format_phrase; "
            "phrase = format_phrase(); "
            "heavy = {'numpy', 'tifffile', 'av', 'cv2', 'pims'}; "
            "print(sorted(heavy & set(sys.modules)), '.cine' in phrase, '.cih' in phrase)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.split() == ["[]", "True", "True"]
