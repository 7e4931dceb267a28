"""Optics recognition and the phase-optics segmentation path (rbcvision.segment.optics).

Truth from the renderer's wave image model (rbcvision.render.optics_preset) at
0.25 um/px: the recognised kind per preset, one detection per isolated cell under
relief, and the dark path untouched by the new code.
"""

import math

import numpy as np
import pytest

from rbcvision.background import background_from_samples
from rbcvision.channel import find_channels
from rbcvision.errors import RbcVisionError
from rbcvision.render import ChannelSpec, SceneSpec, optics_preset, render_recording
from rbcvision.render.scene import random_train
from rbcvision.segment import SegmentParams, detect_cells
from rbcvision.segment.optics import (
    CellOptics,
    inset_outline,
    inset_pieces,
    recognise_optics,
    resolve_optics,
)

UM = 0.25


def _scene(preset: str, *, mix=None, n_frames: int = 16, seed: int = 2):
    rng = np.random.default_rng(seed)
    w = 640
    groups = random_train(rng, view_length_um=w * UM, duration_s=n_frames / 30.0,
                          velocity_um_s=1390.0, mix=mix or {"single": 1.0},
                          kinds=("parachute",))
    spec = SceneSpec(width_px=w, height_px=int(round(22 / UM)), um_per_px=UM, fps=30.0,
                     n_frames=n_frames, channels=(ChannelSpec(flow=1),), groups=groups,
                     optics=optics_preset(preset, um_per_px=UM))
    frames, truth, channels = render_recording(spec, seed=seed + 1)
    bg = background_from_samples(frames, np.arange(n_frames))
    return frames, truth, bg, channels


@pytest.fixture(scope="module", params=["dark", "relief", "defocus_above"])
def rendered(request):
    return request.param, *_scene(request.param)


def test_optics_recognised_per_preset(rendered):
    preset, frames, _, bg, _ = rendered
    fg = bg.foreground(frames[::2].astype(np.float32), 0, indices=np.arange(0, 16, 2))
    found = recognise_optics(fg)
    expected = {"dark": "dark", "relief": "relief", "defocus_above": "defocus"}[preset]
    assert found.kind == expected, found
    assert found.cells >= 3 and not found.forced
    d = found.to_dict()
    assert d["kind"] == expected and set(d) >= {"dark_cover", "dark_offset", "inset_px"}


def _found_once(det, truth) -> tuple[int, int]:
    """True cells (not on the border) with exactly one detection within a quarter of
    their length, and how many true cells."""
    cells = truth["cells"][~truth["cells"]["edge"]]
    found = 0
    for f, t in cells.groupby("frame"):
        d = det[det["frame"] == f]
        for _, row in t.iterrows():
            dist = np.hypot(d["x"] - row["x_px"], d["y"] - row["y_px"])
            found += int((dist < 0.25 * row["length_px"]).sum() == 1)
    return found, len(cells)


@pytest.mark.parametrize("where", ["outside channels", "in the channel"])
def test_relief_cells_one_detection_each(rendered, where):
    # isolated cells (singles only): every true cell found once, no extra pieces; the
    # channel is found under relief since the background measures whole cells'
    # size, so both paths are tested (this test ran outside channels before)
    preset, frames, truth, bg, _ = rendered
    if preset != "relief":
        pytest.skip("relief only")
    fg = bg.foreground(frames.astype(np.float32), 0)
    channels = find_channels(bg)
    assert len(channels) == 1
    det = detect_cells(fg, 0, channels if where == "in the channel" else [],
                       optics=CellOptics(kind="relief"), um_per_px=UM)
    found, n = _found_once(det, truth)
    assert found >= 0.95 * n, f"{found} of {n} cells found once"
    assert len(det) <= 1.1 * n


@pytest.mark.parametrize("preset,kind", [("relief", "relief"), ("defocus_above", "defocus")])
def test_pairs_in_a_channel_split(preset, kind):
    # hydrodynamic pairs (nose in the cup ahead, ~1.7 um apart): split along the
    # channel's axis; the true channel is given (the channel finder is not under test)
    frames, truth, bg, channels = _scene(preset, mix={"single": 0.5, "hydrodynamic": 0.5})
    fg = bg.foreground(frames.astype(np.float32), 0)
    det = detect_cells(fg, 0, channels, optics=CellOptics(kind=kind), um_per_px=UM)
    found, n = _found_once(det, truth)
    assert found >= 0.95 * n, f"{found} of {n} cells found once"


def test_dark_optics_leave_the_dark_path_unchanged():
    rng = np.random.default_rng(3)
    fg = rng.normal(0, 0.01, (2, 60, 120)).astype(np.float32)
    yy, xx = np.mgrid[0:60, 0:120]
    fg[:, (xx - 40) ** 2 + (yy - 30) ** 2 < 100] += 0.3
    a = detect_cells(fg, 0, [], noise=0.01)
    b = detect_cells(fg, 0, [], noise=0.01, optics=CellOptics(kind="dark"))
    assert len(a) == len(b) == 2
    assert np.array_equal(a[["x", "y", "area"]].to_numpy(), b[["x", "y", "area"]].to_numpy())


@pytest.mark.parametrize("clockwise", [False, True])
def test_inset_outline_moves_a_circle_inward(clockwise):
    t = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    t = t[::-1] if clockwise else t
    xy = np.column_stack([50 + 10 * np.cos(t), 40 + 10 * np.sin(t)])
    # eroded in a mask at 4x supersampling: within a quarter pixel
    r = np.hypot(*(inset_outline(xy, 2.0) - [50, 40]).T)
    assert np.allclose(r, 8.0, atol=0.25)
    # relief: the dark side (along u = +x) in by 1 px, the bright side by 3, y kept
    moved = inset_outline(xy, 0.0, along=0.0, dark_px=1.0, bright_px=3.0)
    assert np.allclose([moved[:, 0].min(), moved[:, 0].max()], [43.0, 59.0], atol=0.05)
    assert np.allclose([moved[:, 1].min(), moved[:, 1].max()], [30.0, 50.0], atol=0.05)


def test_inset_keeps_every_piece_a_thin_bridge_leaves():
    # two discs (r = 15 and 12 px) joined by a bridge 4 px wide: the inset by 3 px
    # cuts the bridge; both discs are pieces, the larger first
    import cv2

    mask = np.zeros((80, 140), np.uint8)
    cv2.circle(mask, (40, 40), 15, 1, -1)
    cv2.circle(mask, (100, 40), 12, 1, -1)
    mask[38:42, 40:100] = 1
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    xy = contours[0].reshape(-1, 2).astype(np.float64)
    pieces = inset_pieces(xy, 3.0)
    assert len(pieces) == 2
    centres = [q.mean(axis=0) for q in pieces]
    assert np.allclose(centres[0], [40, 40], atol=0.5)
    assert np.allclose(centres[1], [100, 40], atol=0.5)
    assert np.array_equal(inset_outline(xy, 3.0), pieces[0])
    assert len(CellOptics(kind="relief").inset_pieces(xy)) == 2


def test_forced_optics_and_bad_setting():
    forced = resolve_optics("relief", CellOptics())
    assert forced.kind == "relief" and forced.forced and forced.inset_px > 0
    assert resolve_optics("auto", CellOptics()).kind == "dark"
    assert math.isnan(CellOptics().dark_cover)
    with pytest.raises(RbcVisionError, match="segment.optics"):
        SegmentParams(optics="phase")


def test_the_summary_records_the_optics_as_detection_used_them(tmp_path):
    # the inset the summary reports is the one detect_cells applied: in um where the
    # recording's pixel size is known (0.35 um/px: fewer pixels than at 0.25)
    from rbcvision.pipeline import process_video
    from rbcvision.render import write_recording

    um = 0.35
    rng = np.random.default_rng(4)
    groups = random_train(rng, view_length_um=480 * um, duration_s=16 / 30.0,
                          velocity_um_s=1390.0, mix={"single": 1.0}, kinds=("parachute",))
    spec = SceneSpec(width_px=480, height_px=int(round(22 / um)), um_per_px=um, fps=30.0,
                     n_frames=16, channels=(ChannelSpec(flow=1),), groups=groups,
                     optics=optics_preset("defocus_above", um_per_px=um))
    frames, _, _ = render_recording(spec, seed=5)
    path = write_recording(frames, tmp_path / "defocus.tif", um_per_px=um, fps=30.0)
    s = process_video(path).summary["optics"]
    assert s["kind"] == "defocus" and s["um_per_px"] == um
    assert s["inset_px"] == pytest.approx(CellOptics(kind="defocus", um_per_px=um).inset_px)
    assert s["inset_px"] < CellOptics(kind="defocus").inset_px


@pytest.mark.parametrize("preset, kind", [("relief", "relief"), ("defocus_above", "defocus"),
                                          ("dark", "dark")])
@pytest.mark.parametrize("um", [0.2, 0.35])
def test_optics_recognised_at_the_ends_of_the_pixel_range(preset, kind, um, tmp_path):
    # the recognition's smoothing follows the cells' size in pixels (no calibration
    # needed): with 2.5 px at 0.35 um/px defocus and relief were taken for dark
    from rbcvision.background import estimate_background
    from rbcvision.reading import open_recording
    from rbcvision.render import write_recording
    from rbcvision.segment.optics import optics_of_recording

    rng = np.random.default_rng(2)
    groups = random_train(rng, view_length_um=480 * um, duration_s=16 / 30.0,
                          velocity_um_s=1390.0, mix={"single": 0.5, "hydrodynamic": 0.5},
                          kinds=("parachute",))
    spec = SceneSpec(width_px=480, height_px=int(round(22 / um)), um_per_px=um, fps=30.0,
                     n_frames=16, channels=(ChannelSpec(flow=1),), groups=groups,
                     optics=optics_preset(preset, um_per_px=um))
    frames, _, _ = render_recording(spec, seed=3)
    path = write_recording(frames, tmp_path / "rec.tif")   # no calibration
    with open_recording(path) as rec:
        assert optics_of_recording(rec, estimate_background(rec)).kind == kind
