"""A rendered wide chamber through ``process_video``: no channel is found, the cells are
linked with the velocity field and get their velocities in the image plane.

Four flow paths across a chamber (no walls): two left to right, two right to left, at
1.0, 0.5, 0.7 and 0.35 cell diameters per frame, cells spaced 1.6-3 diameters apart at
random (an evenly spaced train would correlate as well at a shift by one spacing); two
cells stuck in the paths for the whole recording.
"""

from __future__ import annotations

import warnings

import numpy as np
import pandas as pd
import pytest
from scipy.spatial import cKDTree

from rbcvision import process_video
from rbcvision.link import link_tracks
from rbcvision.pipeline.tables import internal_cells
from rbcvision.render import ChannelSpec, GroupSpec, SceneSpec, render_recording, write_recording
from rbcvision.render.shapes import default_shape

UM, FPS, N_FRAMES = 0.25, 100.0, 30
CELL_UM = 6.0                   # the round shape's diameter: 24 px
#: (row of the path in px, +1 left to right / -1, displacement in diameters per frame)
PATHS = ((40.0, 1, 1.0), (100.0, 1, 0.5), (160.0, -1, 0.7), (220.0, -1, 0.35))
#: stuck cells (path, s in um): (x, y) = (120, 100) and (119.5, 220) px
STUCK = ((1, 30.0), (3, 70.0))


@pytest.fixture(scope="module")
def chamber(tmp_path_factory):
    rng = np.random.default_rng(0)
    cell = default_shape("round")
    channels, groups = [], []
    for i, (row, flow, diameters) in enumerate(PATHS):
        channels.append(ChannelSpec(axis_px=row, flow=flow, chamber=True, width_um=14.0))
        v = diameters * CELL_UM * FPS
        s0 = 100.0
        while s0 > -v / FPS * N_FRAMES - 20:
            groups.append(GroupSpec(float(s0), float(v), (cell,), channel=i))
            s0 -= rng.uniform(1.6, 3.0) * CELL_UM
    stuck = tuple(GroupSpec(s, 0.0, (cell,), channel=i) for i, s in STUCK)
    spec = SceneSpec(width_px=400, height_px=260, um_per_px=UM, fps=FPS, n_frames=N_FRAMES,
                     channels=tuple(channels), groups=tuple(groups), stuck=stuck)
    frames, truth, _ = render_recording(spec, seed=0)
    path = write_recording(frames, tmp_path_factory.mktemp("chamber") / "chamber.tif",
                           um_per_px=UM, fps=FPS)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = process_video(path, threads=False)
    return truth["cells"], result


def _matched(truth: pd.DataFrame, cells: pd.DataFrame) -> pd.DataFrame:
    """Each true cell with the detection within 4 px of it (``particle`` -2 if none)."""
    rows = []
    for f, a in truth.groupby("frame"):
        b = cells[cells["frame"] == f]
        if len(b) == 0:
            continue
        d, i = cKDTree(np.c_[b["x_px"], b["y_px"]]).query(np.c_[a["x_px"], a["y_px"]])
        hit = d < 4.0
        det = b.iloc[i]
        sign = np.where(a["y_px"].to_numpy() < 130, 1.0, -1.0)   # the paths' directions
        rows.append(pd.DataFrame({
            "frame": f, "true_id": a["particle"].to_numpy(), "edge": a["edge"].to_numpy(),
            "hit": hit, "particle": np.where(hit, det["particle"].to_numpy(), -2),
            "vx": det["vx_px_frame"].to_numpy(), "vy": det["vy_px_frame"].to_numpy(),
            "vx_um_s": det["vx_um_s"].to_numpy(),
            "true_vx": sign * a["velocity_px_frame"].to_numpy()}))
    return pd.concat(rows, ignore_index=True)


def _same_id(m: pd.DataFrame) -> tuple[float, int]:
    m = m.sort_values(["true_id", "frame"])
    g = m.groupby("true_id")
    nxt, nf = g["particle"].shift(-1), g["frame"].shift(-1)
    step = (nf == m["frame"] + 1) & (m["particle"] >= 0) & (nxt >= 0)
    return float((nxt[step] == m["particle"][step]).mean()), int(step.sum())


def test_no_channel_and_a_measured_field(chamber):
    _, result = chamber
    assert result.channels == []
    motion = result.summary["motion"]
    assert motion["n_pairs"] == N_FRAMES - 1 and motion["tiles_at_search_limit"] == 0
    assert not any("velocity field" in n for n in result.summary["notes"])


def test_cells_keep_their_ids(chamber):
    truth, result = chamber
    m = _matched(truth, result.cells)
    assert m.loc[~m["edge"], "hit"].mean() >= 0.99
    share, steps = _same_id(m)
    assert steps >= 600
    assert share >= 0.99


def test_without_the_field_the_fastest_path_breaks(chamber):
    # the field-free search (link.py's for cells outside channels) on the same detections
    truth, result = chamber
    det = internal_cells(result.cells)
    free = link_tracks(det.drop(columns=["particle", "velocity"]), [], {})
    m = _matched(truth, result.cells.assign(particle=free["particle"].to_numpy()))
    fast = m[m["true_vx"] > 20]                       # 1.0 diameter per frame
    assert _same_id(fast)[0] < 0.9 <= _same_id(m[m["true_vx"].abs() < 14])[0]


def test_velocities_in_the_image_plane(chamber):
    truth, result = chamber
    m = _matched(truth, result.cells)
    m = m[m["hit"] & ~m["edge"] & np.isfinite(m["vx"])]
    err = (m["vx"] - m["true_vx"]).abs()
    assert err.median() <= 0.1 and err.quantile(0.95) <= 0.5      # px/frame, of 8-24
    assert m["vy"].abs().quantile(0.95) <= 0.3
    np.testing.assert_allclose(m["vx_um_s"], m["vx"] * UM * FPS)
    tracks = result.tracks[result.tracks["n_frames"] >= 5]
    assert len(tracks) >= 30
    # every track at one of the paths' speeds, and every path with tracks
    paths = np.array([d for _, _, d in PATHS]) * CELL_UM / UM
    off = np.abs(tracks["speed_px_frame"].to_numpy()[:, None] - paths[None, :])
    assert off.min(axis=1).max() <= 0.3
    assert set(off.argmin(axis=1)) == {0, 1, 2, 3}
    np.testing.assert_allclose(tracks["speed_um_s"], tracks["speed_px_frame"] * UM * FPS)


def test_stuck_cells_sit_in_the_background(chamber):
    # drawn in every frame: the background median holds them, so nothing is detected
    # there except where a moving cell passes over (their foreground is ~0)
    _, result = chamber
    cells = result.cells
    for x, y in ((120.0, 100.0), (119.5, 220.0)):
        near = np.hypot(cells["x_px"] - x, cells["y_px"] - y) < 4.0
        slow = near & (cells["speed_px_frame"].fillna(0.0) < 1.0)
        assert slow.sum() == 0
