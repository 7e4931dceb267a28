"""The phase optics' inset at several pixel sizes (rbcvision.segment.optics.CellOptics).

Truth from the renderer's wave model (``defocus_above``): lone round cells of 7.8 um
at 0.2, 0.25 and 0.35 um/px, no channel, the background from empty frames. With the
pixel size known the inset is 1.2 px plus a physical length, so the cells' size holds
across pixel sizes (a fixed 4.8 px was +0.31 um at 0.2 and -0.60 um at 0.35 um/px in
diameter).
"""

import math

import numpy as np
import pytest

from rbcvision.background import background_from_samples
from rbcvision.render import optics_preset
from rbcvision.render.optics import render_frame
from rbcvision.segment import detect_cells
from rbcvision.segment.optics import CellOptics

DIAMETER_UM = 7.8


def _circle(cx, cy, r, k=96):
    t = np.linspace(0, 2 * math.pi, k, endpoint=False)
    return np.column_stack([cx + r * np.cos(t), cy + r * np.sin(t)])


@pytest.mark.parametrize("um", [0.2, 0.25, 0.35])
def test_defocused_cells_keep_their_size_at_any_pixel_size(um):
    rng = np.random.default_rng(1)
    optics = optics_preset("defocus_above", um_per_px=um)
    shape = (int(60 / um), int(80 / um))
    r = DIAMETER_UM / um / 2
    empty = np.array([render_frame([], shape, optics=optics, seed=50 + f) for f in range(6)],
                     np.float32)
    frames = []
    for f in range(6):
        centres = [(0.25 * shape[1] + rng.uniform(-3, 3), 0.3 * shape[0] + rng.uniform(-3, 3)),
                   (0.7 * shape[1] + rng.uniform(-3, 3), 0.7 * shape[0] + rng.uniform(-3, 3))]
        frames.append(render_frame([_circle(x, y, r) for x, y in centres], shape,
                                   optics=optics, seed=f))
    bg = background_from_samples(empty, np.arange(len(empty)))
    fg = bg.foreground(np.asarray(frames, np.float32), 0)
    det = detect_cells(fg, 0, [], optics=CellOptics(kind="defocus"), noise=bg.noise,
                       um_per_px=um)
    assert len(det) == 12
    diameter = 2 * np.sqrt(det["area"].to_numpy() / np.pi) * um
    assert abs(np.median(diameter) - DIAMETER_UM) <= 0.2


def test_inset_is_pixels_without_a_pixel_size_and_mostly_length_with_one():
    assert CellOptics(kind="defocus").inset_px == pytest.approx(4.8)
    assert CellOptics(kind="defocus", um_per_px=0.25).inset_px == pytest.approx(4.8)
    # 1.2 px + 0.9 um
    assert CellOptics(kind="defocus", um_per_px=0.2).inset_px == pytest.approx(1.2 + 4.5)
    assert CellOptics(kind="relief", um_per_px=0.5).inset_px == pytest.approx(1.2 + 1.35)
    assert CellOptics(kind="dark", um_per_px=0.2).inset_px == 0.0
