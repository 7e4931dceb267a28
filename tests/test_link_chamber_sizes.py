"""The chamber linker's size term: a fragment of a cell next to a whole cell's predicted
position does not take the whole cell's track (truth: rows made with known ids)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from rbcvision.errors import RbcVisionError
from rbcvision.link_chamber import ChamberParams, link_chamber
from rbcvision.motion import VelocityField

SIZE = 40.0          # px, whole cell
AREA = 1000.0        # px^2, whole cell
FLOW = (20.0, 0.0)   # px/frame: half a cell per frame


def _fragmented_cells(seed: int, n_cells: int = 12, n_frames: int = 30) -> pd.DataFrame:
    """Cells in rows 2.5 sizes apart moving with FLOW; each frame every cell gives a
    whole-cell outline (centroid 5 px off at random: outlines cut at different
    edges) and a fragment a quarter of its area (a crescent: 0.3 size from the centre
    on a side of its own, 2 px of jitter), as on real bright-field frames where a
    piece of a cell is found apart from its whole outline."""
    rng = np.random.default_rng(seed)
    x0 = rng.uniform(0, 200, n_cells)
    side = rng.uniform(0, 2 * np.pi, n_cells)
    y0 = 50.0 + 2.5 * SIZE * np.arange(n_cells)
    rows = []
    for f in range(n_frames):
        x = x0 + FLOW[0] * f
        for i in range(n_cells):
            ex, ey = rng.normal(0.0, 5.0, 2)
            rows.append((f, x[i] + ex, y0[i] + ey, AREA, i, True))
            jx, jy = rng.normal(0.0, 2.0, 2)
            rows.append((f, x[i] + 0.3 * SIZE * np.cos(side[i]) + jx,
                         y0[i] + 0.3 * SIZE * np.sin(side[i]) + jy, AREA / 4, i, False))
    det = pd.DataFrame(rows, columns=["frame", "x", "y", "area", "true_id", "whole"])
    det["length"] = det["width"] = np.where(det["whole"], SIZE, SIZE / 2)
    return det


def _whole_same_id_share(linked: pd.DataFrame) -> float:
    """Share of consecutive whole-cell outlines of one true cell that keep one id."""
    d = linked[linked["whole"]].sort_values(["true_id", "frame"])
    g = d.groupby("true_id")
    nxt, nf = g["particle"].shift(-1), g["frame"].shift(-1)
    step = nf.notna() & (nf == d["frame"] + 1)
    return float(((nxt[step] == d["particle"][step]) & (d["particle"][step] >= 0)).mean())


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_fragments_do_not_take_whole_cells_tracks(seed):
    det = _fragmented_cells(seed)
    field = VelocityField.uniform(*FLOW)
    ours = _whole_same_id_share(link_chamber(det, field, cell_size_px=SIZE))
    # position alone: the fragment is the nearer in some frames (measured 0.92-0.96
    # on these seeds, as the linker did before the size term)
    blind = _whole_same_id_share(link_chamber(det, field, cell_size_px=SIZE,
                                              params=ChamberParams(size_weight=0.0)))
    assert ours >= 0.99
    assert blind <= 0.97


def test_ids_do_not_depend_on_the_row_order_within_a_frame():
    det = _fragmented_cells(4)
    field = VelocityField.uniform(*FLOW)
    a = link_chamber(det, field, cell_size_px=SIZE)
    shuffled = det.sample(frac=1.0, random_state=0).sort_values("frame", kind="stable")
    b = link_chamber(shuffled, field, cell_size_px=SIZE).loc[det.index]
    # same partition of the rows into tracks (the ids are numbered in row order)
    pairs = pd.crosstab(a["particle"], b["particle"].to_numpy())
    assert ((pairs > 0).sum(axis=1) == 1).all() and ((pairs > 0).sum(axis=0) == 1).all()


def test_rows_without_an_area_link_on_position():
    det = _fragmented_cells(5, n_cells=3, n_frames=10)
    det = det[det["whole"]].copy()
    det.loc[det.index[::4], "area"] = np.nan
    linked = link_chamber(det, VelocityField.uniform(*FLOW), cell_size_px=SIZE)
    assert _whole_same_id_share(linked) == 1.0


def test_size_weight_is_checked():
    with pytest.raises(RbcVisionError, match="size_weight"):
        ChamberParams(size_weight=-0.5)
    with pytest.raises(RbcVisionError, match="size_weight"):
        ChamberParams(size_weight=float("nan"))
