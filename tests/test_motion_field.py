"""The velocity field of a chamber from its foreground frames: known fields recovered."""

from __future__ import annotations

import chamber_scenes as cs
import numpy as np
import pytest

from rbcvision.errors import RbcVisionError
from rbcvision.motion import (
    MotionEstimator,
    MotionParams,
    VelocityField,
    estimate_motion,
    motion_notes,
)

DIAMETER = 24.0


def _errors(field: VelocityField, truth: cs.Field) -> np.ndarray:
    """Error norm (px/frame) of the field at every tile centre."""
    gx, gy = np.meshgrid(field.x_px, field.y_px)
    tx, ty = truth(gx, gy)
    return np.hypot(field.vx - tx, field.vy - ty)


@pytest.fixture(scope="module")
def uniform_scene():
    truth = cs.uniform(14.0, 5.0)   # 0.62 cell diameters per frame
    frames, _ = cs.scene(truth, diameter=DIAMETER, n_frames=30, seed=1)
    return truth, frames


def test_uniform_field(uniform_scene):
    truth, frames = uniform_scene
    field = estimate_motion(frames, cell_size_px=DIAMETER, noise=0.01)
    assert field.ok and field.n_pairs == 29
    assert motion_notes(field) == [] and field.at_limit == 0
    assert field.measured.mean() >= 0.8
    err = _errors(field, truth)
    assert np.median(err) <= 0.3     # px/frame, of 14.9
    # the tiles on the border where cells leave the view read up to ~1 px short:
    # the cells' images there are cut in the second frame of each pair
    assert err.max() <= 1.5
    mx, my = field.median_px
    assert abs(mx - 14.0) <= 0.2 and abs(my - 5.0) <= 0.2


def test_linear_shear():
    truth = cs.shear(12.0, 0.06, 256)   # 4.3 (top) to 19.7 px/frame (bottom)
    frames, _ = cs.scene(truth, diameter=DIAMETER, n_frames=30, seed=1)
    field = estimate_motion(frames, cell_size_px=DIAMETER, noise=0.01)
    assert field.measured.mean() >= 0.8
    err = _errors(field, truth)
    assert np.median(err) <= 0.3
    assert err.max() <= 2.0


def test_rotation():
    # rigid rotation about the centre, 0.1 rad/frame: 0 to ~15 px/frame at the corners
    truth = cs.rotation(0.1, 256, 256)
    frames, _ = cs.scene(truth, diameter=DIAMETER, n_frames=30, seed=1)
    field = estimate_motion(frames, cell_size_px=DIAMETER, noise=0.01)
    assert field.measured.mean() >= 0.8
    err = _errors(field, truth)
    assert np.median(err) <= 0.5
    assert err.max() <= 3.0          # the corners, where cells enter and leave the view


def test_at_interpolates_a_linear_field_exactly():
    x = np.array([10.0, 50.0, 90.0])
    y = np.array([20.0, 60.0])
    gx, gy = np.meshgrid(x, y)
    field = VelocityField(x, y, 1.0 + 0.1 * gx - 0.05 * gy, 2.0 + 0.02 * gx,
                          np.ones((2, 3), bool), n_pairs=1)
    px = np.array([0.0, 33.3, 99.0, 70.0])
    py = np.array([0.0, 41.0, 79.0, 20.0])
    vx, vy = field.at(px, py)
    np.testing.assert_allclose(vx, 1.0 + 0.1 * px - 0.05 * py, atol=1e-12)
    np.testing.assert_allclose(vy, 2.0 + 0.02 * px, atol=1e-12)
    ux, uy = VelocityField.uniform(3.0, -1.0).at(px, py)
    assert np.all(ux == 3.0) and np.all(uy == -1.0)


def test_empty_tiles_are_filled_from_the_measured_ones(uniform_scene):
    truth, frames = uniform_scene
    frames = frames.copy()
    rng = np.random.default_rng(3)
    frames[:, :, :110] = rng.normal(0.0, 0.01, frames[:, :, :110].shape)   # no cell there
    field = estimate_motion(frames, cell_size_px=DIAMETER, noise=0.01)
    left = field.x_px < 60
    assert not field.measured[:, left].any()
    err = _errors(field, truth)
    assert err.max() <= 1.5


def test_no_cells_gives_an_unmeasured_zero_field():
    rng = np.random.default_rng(0)
    frames = rng.normal(0.0, 0.01, (6, 128, 128)).astype(np.float32)
    field = estimate_motion(frames, cell_size_px=DIAMETER, noise=0.01)
    assert not field.ok and field.n_pairs == 0
    assert np.all(field.vx == 0) and np.all(field.vy == 0)
    assert field.to_dict()["tiles_measured"] == 0
    assert "no velocity field measured" in motion_notes(field)[0]


def test_chunks_and_frame_step(uniform_scene):
    truth, frames = uniform_scene
    whole = estimate_motion(frames, cell_size_px=DIAMETER, noise=0.01)
    est = MotionEstimator(frames.shape[1:], DIAMETER, noise=0.01)
    est.add(frames[:11], np.arange(11))
    est.add(frames[11:], np.arange(11, 30))    # the pair across the chunks is kept
    chunked = est.result()
    assert chunked.n_pairs == whole.n_pairs
    np.testing.assert_allclose(chunked.vx, whole.vx, atol=1e-6)
    # frames two input frames apart: displacement per input frame
    stepped = estimate_motion(frames, cell_size_px=DIAMETER, noise=0.01,
                              frame_index=2 * np.arange(30))
    np.testing.assert_allclose(stepped.vx, whole.vx / 2, atol=1e-6)


def test_pairs_limit(uniform_scene):
    _, frames = uniform_scene
    est = MotionEstimator(frames.shape[1:], DIAMETER, MotionParams(pairs=5), noise=0.01)
    est.add(frames, np.arange(30))
    assert est.full and est.result().n_pairs == 5


def test_bad_settings_and_input():
    with pytest.raises(RbcVisionError, match="tile_cells"):
        MotionParams(tile_cells=0.5)
    with pytest.raises(RbcVisionError, match="min_match"):
        MotionParams(min_match=0.0)
    with pytest.raises(RbcVisionError, match="pairs"):
        MotionParams(pairs=0)
    with pytest.raises(RbcVisionError, match="cell_size_px"):
        MotionEstimator((64, 64), float("nan"))
    with pytest.raises(RbcVisionError, match="foreground"):
        estimate_motion(np.zeros((64, 64)), cell_size_px=10.0)
    with pytest.raises(RbcVisionError, match="foreground"):
        MotionEstimator((64, 64), 10.0).add(np.zeros((2, 32, 32)), np.arange(2))


def test_displacements_beyond_the_search_are_flagged():
    # 1.4 cell sizes per frame with a search of 0.8: every peak lands on the edge
    frames, _ = cs.scene(cs.uniform(34.0, 0.0), diameter=DIAMETER, n_frames=12, seed=2)
    field = estimate_motion(frames, cell_size_px=DIAMETER, noise=0.01,
                            params=MotionParams(search_cells=0.8))
    assert field.at_limit > 0
    assert "edge of the" in " ".join(motion_notes(field))


@pytest.mark.parametrize("shape, cell", [((2048, 2048), 20.0), ((4096, 4096), 12.0)])
def test_memory_stays_bounded_on_large_views(shape, cell):
    # coarser blocks, then tiles without overlap: the summed spectra stay under 96 MB
    est = MotionEstimator(shape, cell)
    assert est.nbytes <= 96 * 2**20
