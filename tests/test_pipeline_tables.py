"""The public tables from the stages' tables, and back (pipeline/tables.py)."""

import numpy as np
import pandas as pd
import pytest

from rbcvision import contracts
from rbcvision.calibration import Calibration
from rbcvision.pipeline import internal_cells, public_cells

STAGE_COLUMNS = ["x", "y", "s", "offset", "length", "width", "front", "rear", "area",
                 "velocity"]


def _linked(n=12, seed=0):
    rng = np.random.default_rng(seed)
    df = pd.DataFrame({c: rng.uniform(1, 50, n) for c in STAGE_COLUMNS})
    df["frame"] = np.repeat(np.arange(n // 3), 3)
    df["channel"] = np.tile([0, 0, 1], n // 3)
    df["particle"] = rng.integers(-1, 5, n)
    df["cluster"] = rng.integers(0, 3, n)
    df["cluster_n"] = rng.integers(1, 4, n)
    df["shape"] = rng.choice(["parachute", "slipper"], n)
    df["blob"] = rng.integers(0, 9, n)
    df["edge"] = rng.random(n) < 0.2
    return df


@pytest.mark.parametrize("cal", [Calibration(um_per_px=0.25, fps=30.0), Calibration()])
def test_internal_cells_inverts_public_cells(cal):
    linked = _linked()
    cells = public_cells(linked, cal)
    assert set(contracts.empty("cells").columns) <= set(cells.columns)
    back = internal_cells(cells)
    order = linked.sort_values(["frame", "channel", "s"], kind="stable").reset_index(drop=True)
    for col in [*STAGE_COLUMNS, "frame", "channel", "particle", "cluster", "cluster_n",
                "blob", "edge"]:
        np.testing.assert_array_equal(back[col].to_numpy(), order[col].to_numpy(), err_msg=col)
    assert back["shape"].astype(str).tolist() == order["shape"].tolist()
    assert not [c for c in back.columns if c.endswith(("_um", "_um2", "_um_s"))]
    pd.testing.assert_index_equal(back.index, cells.index)
