"""Which cells the image border cuts: the ``edge`` flag against the renderer's truth."""

import numpy as np
import pandas as pd
import pytest

from rbcvision.background import background_from_samples
from rbcvision.pipeline.work import touches_border
from rbcvision.render import SceneSpec, render_cells, render_recording
from rbcvision.render.optics import Optics
from rbcvision.render.shapes import default_shape, outline
from rbcvision.segment import detect_cells

W, H, UM = 240, 64, 0.25
#: how far (px) each frame's cell ends inside the image's right extent (negative: beyond)
CUT = (-3.0, -1.0, -0.5, -0.3, -0.15)
WHOLE = (0.7, 1.0, 1.5, 2.0, 4.0)


def _edge_flags(optics):
    """Per frame: the truth's edge flag and the pipeline's, one parachute per frame
    ending ``CUT + WHOLE`` px inside the right extent."""
    reach = CUT + WHOLE
    spec = SceneSpec(width_px=W, height_px=H, um_per_px=UM, fps=100.0,
                     n_frames=len(reach), groups=(), optics=optics)
    o = outline(default_shape("parachute"))
    rows = [{"frame": k, "particle": k, "channel": 0, "velocity_um_s": 0.0,
             "outline_um": o + ((W - r) * UM - o[:, 0].max(), 0.0)}
            for k, r in enumerate(reach)]
    frames, truth, channels = render_cells(spec, pd.DataFrame(rows), seed=1)
    empty, _, _ = render_recording(spec, seed=1)
    bg = background_from_samples(empty, np.arange(len(empty)))
    det = detect_cells(bg.foreground(frames, 0), 0, channels, noise=bg.noise, um_per_px=UM)
    assert (det.groupby("frame").size() == 1).all() and det["frame"].nunique() == len(reach)
    det = det.sort_values("frame")
    true = truth["detections"].sort_values("frame")["edge"].to_numpy()
    return true, touches_border(det, (H, W))


@pytest.mark.parametrize("blur_px", [0.9, 2.5])
@pytest.mark.parametrize("halo", [0.7, 0.0])
def test_only_cells_the_border_cuts_are_flagged_edge(blur_px, halo):
    # noise as rendered by default; no gradient, drift or dust, so that an empty
    # recording of the same seed is the background
    optics = Optics(blur_px=blur_px, halo=halo, gradient=0.0, drift=0.0, dust=0,
                    contrast_sd=0.0)
    true, flagged = _edge_flags(optics)
    assert true.tolist() == [True] * len(CUT) + [False] * len(WHOLE)
    assert flagged.tolist() == true.tolist()
