"""High-speed camera files: Phantom .cine and Photron .mraw/.cih, written here to their
published layouts and read back through :func:`rbcvision.reading.open_recording`."""

from __future__ import annotations

import importlib.util
import struct
import sys

import numpy as np
import pytest

from rbcvision.errors import RbcVisionError
from rbcvision.reading import ReadParams, open_recording, reader_for

#: Cine files are read through pims, the optional extra ``rbcvision[cameras]``.
needs_pims = pytest.mark.skipif(importlib.util.find_spec("pims") is None,
                                reason="the cameras extra (pims) is not installed")


# --- Phantom Cine, after Vision Research's "Cine file format" ---------------------------
#: Byte offsets of the SETUP fields written here (the structure is packed, 1-byte aligned).
SETUP_OFFSETS = {"FrameRate16": 0, "Mark": 140, "Length": 142, "ImWidth": 737,
                 "ImHeight": 739, "FrameRate": 768, "bEnableColor": 788,
                 "SoftwareVersion": 800, "CFA": 808, "RealBPP": 896}
#: sizeof(SETUP) of current software (the last field, CineName[256], ends here).
SETUP_LENGTH = 7240
CINE_HEADER = struct.Struct("<2sHHHiIiIIIIQ")   # CINEFILEHEADER, 44 bytes
BITMAP_HEADER = struct.Struct("<IiiHHIIiiII")   # BITMAPINFOHEADER, 40 bytes
BI_PACKED_12 = 1024                            # biCompression of 12-bit packed frames


def pack_12bit(frames: np.ndarray) -> np.ndarray:
    """Two 12-bit pixels in three bytes, the first pixel's high 8 bits first."""
    flat = frames.reshape(len(frames), -1, 2).astype(np.uint16)
    a, b = flat[..., 0], flat[..., 1]
    out = np.stack([a >> 4, ((a & 0xF) << 4) | (b >> 8), b & 0xFF], axis=-1)
    return out.astype(np.uint8).reshape(len(frames), -1)


def write_cine(path, frames: np.ndarray, *, fps: int, real_bpp: int, packed: bool = False):
    """A monochrome .cine: headers, SETUP, tagged blocks, offsets table, annotated frames."""
    n, h, w = frames.shape
    bit_count = 8 if frames.dtype == np.uint8 else 16
    if packed:
        images = [row.tobytes() for row in pack_12bit(frames)]   # rows top to bottom
    else:   # a DIB with positive biHeight: rows bottom to top, little-endian words
        images = [f[::-1].astype(f.dtype.newbyteorder("<")).tobytes() for f in frames]
    off_image_header = CINE_HEADER.size
    off_setup = off_image_header + BITMAP_HEADER.size
    setup = bytearray(SETUP_LENGTH)
    struct.pack_into("<H", setup, SETUP_OFFSETS["FrameRate16"], min(fps, 65535))
    setup[140:142] = b"ST"
    struct.pack_into("<H", setup, SETUP_OFFSETS["Length"], SETUP_LENGTH)
    struct.pack_into("<HH", setup, SETUP_OFFSETS["ImWidth"], w, h)
    struct.pack_into("<I", setup, SETUP_OFFSETS["FrameRate"], fps)
    struct.pack_into("<i", setup, SETUP_OFFSETS["bEnableColor"], 0)
    struct.pack_into("<I", setup, SETUP_OFFSETS["SoftwareVersion"], 720)
    struct.pack_into("<I", setup, SETUP_OFFSETS["CFA"], 0)   # grey sensor
    struct.pack_into("<I", setup, SETUP_OFFSETS["RealBPP"], real_bpp)
    # tagged blocks after the SETUP: image times (1002) and exposures (1003); the
    # reserved word is 1 on each block but the last
    times = [(1_700_000_000 + k // fps) << 32 | (k % fps) * (2**32 // fps) for k in range(n)]
    tags = (struct.pack("<IHH", 8 + 8 * n, 1002, 1) + struct.pack(f"<{n}Q", *times)
            + struct.pack("<IHH", 8 + 4 * n, 1003, 0) + struct.pack(f"<{n}I", *[2**22] * n))
    off_offsets = off_setup + SETUP_LENGTH + len(tags)
    first_image = off_offsets + 8 * n
    annotation = b"rbcvision test frame"
    block = [struct.pack("<I", 8 + len(annotation)) + annotation
             + struct.pack("<I", len(img)) + img for img in images]
    offsets = np.cumsum([first_image] + [len(b) for b in block[:-1]])
    image_size = len(images[0])
    with open(path, "wb") as f:
        f.write(CINE_HEADER.pack(b"CI", CINE_HEADER.size, 0, 1, 0, n, 0, n, off_image_header,
                                 off_setup, off_offsets, 0))
        f.write(BITMAP_HEADER.pack(BITMAP_HEADER.size, w, h, 1, bit_count,
                                   BI_PACKED_12 if packed else 0, image_size, 50000, 50000,
                                   0, 0))
        f.write(setup)
        f.write(tags)
        f.write(struct.pack(f"<{n}q", *offsets))
        for b in block:
            f.write(b)


# --- Photron MRAW/CIH -------------------------------------------------------------------
def write_mraw(stem, frames: np.ndarray, *, fps: float, bits: int, effective: int | None = None,
               side: str = "Lower", total: int | None = None):
    """A .cih text header and the raw .mraw frames (8-bit, 12-bit packed, 16-bit LE)."""
    n, h, w = frames.shape
    lines = ["#Camera Information Header", "Camera Type : FASTCAM test",
             f"Record Rate(fps) : {fps:g}", "Shutter Speed(s) : 1/100000",
             f"Total Frame : {total if total is not None else n}", "Start Frame : 0",
             f"Image Width : {w}", f"Image Height : {h}", "Color Type : Mono",
             f"Color Bit : {bits}", "File Format : MRaw",
             f"EffectiveBit Depth : {effective or bits}", f"EffectiveBit Side : {side}",
             "", "END"]
    stem.with_suffix(".cih").write_text("\r\n".join(lines) + "\r\n")
    if bits == 12:
        data = pack_12bit(frames).tobytes()
    elif bits == 16:
        stored = frames.astype(np.uint16) << (16 - effective if side == "Higher" else 0)
        data = stored.astype("<u2").tobytes()
    else:
        data = frames.astype(np.uint8).tobytes()
    stem.with_suffix(".mraw").write_bytes(data)


def write_cihx(stem, frames: np.ndarray, *, fps: float, bits: int, effective: int,
               side: str = "Lower"):
    """Turn the .cih of :func:`write_mraw` into the XML .cihx of newer Photron software."""
    n, h, w = frames.shape
    xml = (f"<cih><fileInfo><date>2026/12/24</date></fileInfo>"
           f"<recordInfo><recordRate>{fps:g}</recordRate><shutterSpeed>100000</shutterSpeed>"
           f"</recordInfo><frameInfo><totalFrame>{n}</totalFrame><recordedFrame>{n}"
           f"</recordedFrame></frameInfo><imageDataInfo><resolution><width>{w}</width>"
           f"<height>{h}</height></resolution><colorInfo><type>Mono</type><bit>{bits}</bit>"
           f"</colorInfo><effectiveBit><depth>{effective}</depth><side>{side}</side>"
           f"</effectiveBit></imageDataInfo><imageFileInfo><fileFormat>MRaw</fileFormat>"
           f"</imageFileInfo></cih>")
    # the file starts with a binary block before the XML
    stem.with_suffix(".cihx").write_bytes(b"\x00\x01cihx\x00" * 8 + xml.encode("utf-8"))
    stem.with_suffix(".cih").unlink()


def random_frames(bits: int, n=9, h=6, w=10, seed=0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    dtype = np.uint8 if bits == 8 else np.uint16
    return rng.integers(0, 2**bits, (n, h, w)).astype(dtype)


def read_all(path, **params) -> tuple[np.ndarray, object]:
    with open_recording(path, params=ReadParams(chunk_frames=4, **params)) as rec:
        chunks = [c for _, c in rec.iter_chunks()]
        return np.concatenate(chunks), rec


@needs_pims
@pytest.mark.parametrize(("bits", "real", "packed"), [(8, 8, False), (12, 12, False),
                                                      (16, 16, False), (12, 12, True)])
def test_cine_frames_rate_and_depth(tmp_path, bits, real, packed):
    frames = random_frames(bits)
    path = tmp_path / "run.cine"
    write_cine(path, frames, fps=25000, real_bpp=real, packed=packed)
    got, rec = read_all(path)
    np.testing.assert_array_equal(got, frames)
    assert got.dtype == (np.uint8 if bits == 8 else np.uint16)
    assert (rec.n_frames, rec.shape, rec.bit_depth) == (9, (6, 10), real)
    assert rec.metadata_calibration.fps == 25000
    assert rec.metadata_calibration.um_per_px is None


@pytest.mark.parametrize(("bits", "effective", "side"), [(8, 8, "Lower"), (12, 12, "Lower"),
                                                         (16, 12, "Lower"), (16, 12, "Higher"),
                                                         (16, 16, "Lower")])
@pytest.mark.parametrize("given", [".cih", ".mraw"])
def test_mraw_frames_rate_and_depth(tmp_path, bits, effective, side, given):
    frames = random_frames(effective, seed=bits + effective)
    write_mraw(tmp_path / "run", frames, fps=7500, bits=bits, effective=effective, side=side)
    got, rec = read_all((tmp_path / "run").with_suffix(given))
    np.testing.assert_array_equal(got, frames)
    assert got.dtype == (np.uint8 if bits == 8 else np.uint16)
    assert (rec.n_frames, rec.shape, rec.bit_depth) == (9, (6, 10), effective)
    assert rec.metadata_calibration.fps == 7500


@pytest.mark.parametrize(("bits", "effective", "side"), [(12, 12, "Lower"),
                                                         (16, 12, "Higher"), (8, 8, "Lower")])
@pytest.mark.parametrize("given", [".cihx", ".mraw"])
def test_mraw_with_an_xml_header(tmp_path, bits, effective, side, given):
    frames = random_frames(effective, seed=bits)
    stem = tmp_path / "run"
    write_mraw(stem, frames, fps=20000, bits=bits, effective=effective, side=side)
    write_cihx(stem, frames, fps=20000, bits=bits, effective=effective, side=side)
    got, rec = read_all(stem.with_suffix(given))
    np.testing.assert_array_equal(got, frames)
    assert (rec.n_frames, rec.shape, rec.bit_depth) == (9, (6, 10), effective)
    assert rec.metadata_calibration.fps == 20000


@pytest.mark.parametrize("fmt", [pytest.param("cine", marks=needs_pims), "mraw"])
@pytest.mark.parametrize(("first", "last", "step"), [(2, None, 1), (1, 8, 3), (0, 5, 2)])
def test_frame_subsets(tmp_path, fmt, first, last, step):
    frames = random_frames(12, n=11, seed=4)
    if fmt == "cine":
        path = tmp_path / "sub.cine"
        write_cine(path, frames, fps=1000, real_bpp=12)
    else:
        write_mraw(tmp_path / "sub", frames, fps=1000, bits=12)
        path = tmp_path / "sub.cih"
    got, rec = read_all(path, first_frame=first, last_frame=last, step=step)
    np.testing.assert_array_equal(got, frames[first:last:step])
    np.testing.assert_array_equal(rec.frame_indices, np.arange(11)[first:last:step])
    with open_recording(path) as rec:
        np.testing.assert_array_equal(rec.read([7, 0, 3]), frames[[7, 0, 3]])


def test_the_frame_rate_is_a_calibration_source(tmp_path):
    from rbcvision.pipeline import resolve_calibration

    write_mraw(tmp_path / "rate", random_frames(8), fps=12500, bits=8)
    cal = resolve_calibration(tmp_path / "rate.cih")
    assert (cal.fps, cal.um_per_px, cal.source) == (12500, None, "metadata")


def test_a_short_mraw_reads_its_whole_frames(tmp_path):
    frames = random_frames(16, n=9)
    write_mraw(tmp_path / "cut", frames, fps=500, bits=16, total=15)
    with pytest.warns(UserWarning, match="9 of 15 frames"):
        got, rec = read_all(tmp_path / "cut.cih")
    np.testing.assert_array_equal(got, frames)
    assert rec.truncated_at == 9


@needs_pims
def test_a_short_cine_reads_its_whole_frames(tmp_path):
    frames = random_frames(8, n=9)
    path = tmp_path / "cut.cine"
    write_cine(path, frames, fps=500, real_bpp=8)
    data = path.read_bytes()
    path.write_bytes(data[:len(data) - 70])   # into the last frame's pixels
    with pytest.warns(UserWarning, match="8 of 9 frames"):
        got, rec = read_all(path)
    np.testing.assert_array_equal(got, frames[:8])


def test_mraw_without_its_pair_says_which_file_is_missing(tmp_path):
    write_mraw(tmp_path / "lone", random_frames(8), fps=500, bits=8)
    (tmp_path / "lone.mraw").unlink()
    with pytest.raises(RbcVisionError, match=r"lone\.mraw are missing"):
        open_recording(tmp_path / "lone.cih")
    (tmp_path / "other.mraw").write_bytes(b"\0" * 60)
    with pytest.raises(RbcVisionError, match=r"other\.cih is missing"):
        open_recording(tmp_path / "other.mraw")


def test_a_missing_extra_names_the_install_command(tmp_path, monkeypatch):
    path = tmp_path / "run.cine"
    write_cine(path, random_frames(8), fps=100, real_bpp=8)
    monkeypatch.setitem(sys.modules, "pims", None)
    monkeypatch.setitem(sys.modules, "pims.cine", None)
    with pytest.raises(RbcVisionError) as err:
        open_recording(path)
    msg = str(err.value)
    assert "pip install 'rbcvision[cameras]'" in msg and "\n" not in msg


@pytest.mark.parametrize("name", [pytest.param("junk.cine", marks=needs_pims), "junk.cih",
                                  "junk.cihx"])
def test_garbage_camera_files_are_one_clear_line(tmp_path, name):
    path = tmp_path / name
    path.write_bytes(np.random.default_rng(1).bytes(3000))
    with pytest.raises(RbcVisionError) as err:
        open_recording(path)
    msg = str(err.value)
    assert "\n" not in msg and "Errno" not in msg and name in msg


def test_camera_suffixes_choose_their_readers(tmp_path):
    from rbcvision.reading import CineRecording, MrawRecording

    for name, cls in [("a.cine", CineRecording), ("a.CIH", MrawRecording),
                      ("a.cihx", MrawRecording), ("a.mraw", MrawRecording)]:
        (tmp_path / name).write_bytes(b"x")
        assert reader_for(tmp_path / name) is cls
