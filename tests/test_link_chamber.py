"""Linking cells in a chamber with the velocity-field predictor; planar velocities."""

from __future__ import annotations

import chamber_scenes as cs
import numpy as np
import pandas as pd
import pytest

from rbcvision.errors import RbcVisionError
from rbcvision.link_chamber import (
    ChamberLinker,
    ChamberParams,
    cell_size,
    link_chamber,
    planar_velocities,
    track_planar_velocities,
)
from rbcvision.motion import VelocityField, estimate_motion

DIAMETER = 24.0
FIELDS = {
    # displacement per frame: 1.0 and 0.3 cell diameters, a shear 0.2-0.95, a rotation
    "uniform_1.0": cs.uniform(22.0, 10.0),
    "uniform_0.3": cs.uniform(7.0, -2.0),
    "shear": cs.shear(14.0, 0.08, 256),
    "rotation": cs.rotation(0.12, 256, 256),
}


def _detections(truth: pd.DataFrame, seed: int) -> pd.DataFrame:
    """The true centroids with 0.7 px of noise, as detections (true id kept aside)."""
    rng = np.random.default_rng(seed)
    det = truth.rename(columns={"particle": "true_id"}).copy()
    det["x"] += rng.normal(0.0, 0.7, len(det))
    det["y"] += rng.normal(0.0, 0.7, len(det))
    det["length"] = det["width"] = DIAMETER
    return det


def _same_id_share(linked: pd.DataFrame) -> float:
    """Share of a true cell's consecutive detections that keep one (valid) id."""
    d = linked.sort_values(["true_id", "frame"])
    g = d.groupby("true_id")
    nxt, nf = g["particle"].shift(-1), g["frame"].shift(-1)
    step = nf.notna() & (nf == d["frame"] + 1)
    return float(((nxt[step] == d["particle"][step]) & (d["particle"][step] >= 0)).mean())


@pytest.fixture(scope="module", params=list(FIELDS))
def linked_scene(request):
    truth_field = FIELDS[request.param]
    frames, truth = cs.scene(truth_field, diameter=DIAMETER, n_frames=30, seed=2)
    field = estimate_motion(frames, cell_size_px=DIAMETER, noise=0.01)
    det = _detections(truth, 5)
    return request.param, det, link_chamber(det, field)


def test_same_id_links(linked_scene):
    name, det, linked = linked_scene
    step = np.hypot(det["vx"], det["vy"]) / DIAMETER
    assert step.max() >= {"uniform_1.0": 0.95, "uniform_0.3": 0.3, "shear": 0.9,
                          "rotation": 0.7}[name]
    assert _same_id_share(linked) >= 0.99


def test_cell_velocities(linked_scene):
    _, det, linked = linked_scene
    v = planar_velocities(linked)
    # truth at each cell: the mean of its steps into and out of the frame (a centred fit)
    d = det.assign(px=linked["particle"]).sort_values(["true_id", "frame"])
    prev = d.groupby("true_id")[["vx", "vy"]].shift(1)
    tx = (d["vx"] + prev["vx"].fillna(d["vx"])) / 2
    ty = (d["vy"] + prev["vy"].fillna(d["vy"])) / 2
    err = np.hypot(v.loc[d.index, "vx"] - tx, v.loc[d.index, "vy"] - ty)
    assert err.notna().mean() >= 0.95
    assert err.median() <= 0.3            # px/frame; 0.7 px centroid noise
    # away from its track's ends a cell's window is centred on it; at an end the window
    # lies on one side, and a curved path's chord there turns by two frames' rotation
    g = d.groupby("px")["frame"]
    inner = (d["frame"] - g.transform("min") >= 2) & (g.transform("max") - d["frame"] >= 2)
    assert err[inner.to_numpy()].quantile(0.95) <= 1.0
    np.testing.assert_allclose(v["speed"], np.hypot(v["vx"], v["vy"]))


def test_track_velocities_of_a_uniform_flow():
    frames, truth = cs.scene(FIELDS["uniform_1.0"], diameter=DIAMETER, n_frames=30, seed=2)
    field = estimate_motion(frames, cell_size_px=DIAMETER, noise=0.01)
    linked = link_chamber(_detections(truth, 6), field)
    tracks = track_planar_velocities(linked)
    n = linked.groupby("particle").size().reindex(tracks["particle"]).to_numpy()
    long = tracks[n >= 5]
    assert len(long) >= 20
    # 0.7 px of centroid noise: a 5-frame slope's standard error is 0.22 px/frame
    assert np.abs(long["vx"] - 22.0).max() <= 0.7
    assert np.abs(long["vy"] - 10.0).max() <= 0.7
    assert np.abs(long["vx"] - 22.0).median() <= 0.15
    np.testing.assert_allclose(long["speed"], np.hypot(long["vx"], long["vy"]))


def test_linking_beats_the_field_free_search():
    # one cell diameter per frame: a zero field (no prediction for a new track) links
    # nothing right at the first step; the estimated field does
    frames, truth = cs.scene(FIELDS["uniform_1.0"], diameter=DIAMETER, n_frames=12, seed=4)
    det = _detections(truth, 7)
    zero = link_chamber(det, VelocityField.uniform(0.0, 0.0))
    field = link_chamber(det, estimate_motion(frames, cell_size_px=DIAMETER, noise=0.01))
    assert _same_id_share(field) >= 0.99 > _same_id_share(zero) + 0.3


def test_stuck_cells_keep_their_ids():
    # stuck cells are not in the foreground (the background model holds them), but a
    # detection on one is a cell: it links with its own zero motion after one step
    frames, truth = cs.scene(FIELDS["uniform_0.3"], diameter=DIAMETER, n_frames=20, seed=3,
                             stuck=4)
    field = estimate_motion(frames, cell_size_px=DIAMETER, noise=0.01)
    det = _detections(truth, 8)
    linked = link_chamber(det, field)
    stuck = linked[linked["stuck"]]
    assert stuck["true_id"].nunique() == 4
    # each stuck cell is one track from its second frame on (the first step follows the
    # field, 7.3 px, within the search range of 19 px)
    assert stuck.groupby("true_id")["particle"].nunique().max() <= 2
    v = planar_velocities(linked)[linked["stuck"].to_numpy()]
    assert v["speed"].median() <= 0.5


def test_chunks_give_the_whole_table_ids():
    frames, truth = cs.scene(FIELDS["shear"], diameter=DIAMETER, n_frames=16, seed=1)
    field = estimate_motion(frames, cell_size_px=DIAMETER, noise=0.01)
    det = _detections(truth, 9).sort_values("frame", kind="stable")
    whole = link_chamber(det, field, cell_size_px=DIAMETER)
    linker = ChamberLinker(field, DIAMETER)
    for lo in range(0, 16, 5):
        linker.add(det[(det["frame"] >= lo) & (det["frame"] < lo + 5)])
    np.testing.assert_array_equal(linker.particles(), whole["particle"].to_numpy())


def test_frames_must_come_in_order_and_settings_are_checked():
    linker = ChamberLinker(VelocityField.uniform(1.0, 0.0), 10.0)
    linker.add(pd.DataFrame({"frame": [3, 3], "x": [5.0, 40.0], "y": [5.0, 5.0]}))
    with pytest.raises(RbcVisionError, match="after the last one"):
        linker.add(pd.DataFrame({"frame": [2], "x": [5.0], "y": [5.0]}))
    with pytest.raises(RbcVisionError, match="sorted by frame"):
        linker.add(pd.DataFrame({"frame": [5, 4], "x": [5.0, 6.0], "y": [5.0, 5.0]}))
    with pytest.raises(RbcVisionError, match="search_fraction"):
        ChamberParams(search_fraction=0.0)
    with pytest.raises(RbcVisionError, match="memory"):
        ChamberParams(memory=-1)
    with pytest.raises(RbcVisionError, match="cell_size_px"):
        ChamberLinker(VelocityField.uniform(0.0, 0.0), 0.0)


def test_gaps_use_memory_and_unfinite_rows_are_unlinked():
    field = VelocityField.uniform(10.0, 0.0)
    det = pd.DataFrame({"frame": [0, 1, 3, 3], "x": [0.0, 10.0, 30.5, np.nan],
                        "y": [5.0, 5.0, 5.0, 1.0], "length": 10.0, "width": 10.0})
    linked = link_chamber(det, field)
    assert linked["particle"].tolist() == [0, 0, 0, -1]


def test_planar_velocities_on_a_hand_made_track():
    # x = 2 + 3 t, y = 1 - t; a border-cut row (biased centroid) is left out of the fit
    t = np.arange(8.0)
    df = pd.DataFrame({"frame": t.astype(int), "x": 2 + 3 * t, "y": 1 - t, "particle": 4,
                       "edge": False})
    df.loc[7, "x"] += 5.0
    df.loc[7, "edge"] = True
    df = pd.concat([df, pd.DataFrame({"frame": [0], "x": [1.0], "y": [1.0], "particle": [-1],
                                      "edge": [False]})], ignore_index=True)
    v = planar_velocities(df, window=3)
    np.testing.assert_allclose(v["vx"].iloc[:7], 3.0)
    np.testing.assert_allclose(v["vy"].iloc[:8], -1.0)
    assert np.isnan(v["vx"].iloc[8])
    tr = track_planar_velocities(df)
    assert tr["particle"].tolist() == [4]
    np.testing.assert_allclose(tr[["vx", "vy"]].to_numpy(), [[3.0, -1.0]])
    with pytest.raises(RbcVisionError, match="window"):
        planar_velocities(df, window=1)


def test_empty_and_sizes():
    empty = pd.DataFrame({"frame": pd.Series(dtype="int64"), "x": pd.Series(dtype=float),
                          "y": pd.Series(dtype=float), "particle": pd.Series(dtype="int64")})
    assert len(link_chamber(empty.drop(columns="particle"), VelocityField.uniform(0, 0))) == 0
    assert len(planar_velocities(empty)) == 0
    assert list(track_planar_velocities(empty).columns) == ["particle", "vx", "vy", "speed"]
    assert cell_size(pd.DataFrame({"length": [30.0, 40.0], "width": [20.0, 44.0]})) == 37.0
    assert cell_size(pd.DataFrame({"area": [100.0]})) == 10.0
    assert np.isnan(cell_size(pd.DataFrame({"x": [1.0]})))
