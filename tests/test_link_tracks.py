"""link_tracks keeps each cell's id and recovers its velocity on simulated detections."""

import numpy as np
import pandas as pd
import pytest

from rbcvision.errors import RbcVisionError
from rbcvision.flow import ChannelFlow
from rbcvision.geometry import horizontal_channel
from rbcvision.link import LinkParams, TrackLinker, link_tracks, summarize_tracks, track_velocity


def passing_groups(rng, *, n_frames, v, spread, length, view, noise=0.15, drop=0.0):
    """Detections of clusters of 1-3 cells crossing a view of ``view`` px.

    Each group moves at its own velocity v * (1 + U(-spread, spread)); its cells
    sit 0.9-1.4 lengths apart (centre to centre). Returns the detections and the
    true cell id and velocity of each row.
    """
    rows = []
    cell = 0
    t0 = -view / v
    while t0 < n_frames:
        n = rng.integers(1, 4)
        vg = v * (1 + rng.uniform(-spread, spread))
        offsets = rng.uniform(-8, 8)
        s_rel = -np.cumsum(np.r_[0, rng.uniform(0.9, 1.4, n - 1)]) * length
        for k in range(n):
            for f in range(max(0, int(np.floor(t0))), n_frames):
                s = s_rel[k] + vg * (f - t0)
                if s > view:
                    break
                if s < 0 or rng.random() < drop:
                    continue
                rows.append((f, s + rng.normal(0, noise), offsets + rng.normal(0, noise),
                             length * (1 + rng.normal(0, 0.02)), cell, vg))
            cell += 1
        # The next group arrives 3-8 lengths behind this one's last cell, plus
        # what it may gain by the far end of the view (single file: no overtaking).
        t0 += (n * 1.4 * length + rng.uniform(3, 8) * length + 2.5 * spread * view) / v
    df = pd.DataFrame(rows, columns=["frame", "s", "offset", "length", "true_id", "true_v"])
    df["channel"] = 0
    df["width"] = 0.8 * length
    df["area"] = 0.6 * length**2
    df["x"], df["y"] = df["s"], 44.0 - df["offset"]
    df["shape"] = "parachute"
    return df.sort_values(["frame", "s"]).reset_index(drop=True)


def id_scores(linked):
    """Fraction of consecutive detections of one true cell that keep one id, and purity."""
    d = linked.sort_values(["true_id", "frame"])
    same_cell = d["true_id"].to_numpy()[1:] == d["true_id"].to_numpy()[:-1]
    kept = (d["particle"].to_numpy()[1:] == d["particle"].to_numpy()[:-1])[same_cell]
    d = linked.sort_values(["particle", "frame"])
    same_id = d["particle"].to_numpy()[1:] == d["particle"].to_numpy()[:-1]
    pure = (d["true_id"].to_numpy()[1:] == d["true_id"].to_numpy()[:-1])[same_id]
    return kept.mean(), pure.mean()


SCENES = {
    # 1.39 mm/s at 30 fps, 0.25 um/px: 185 px/frame, 8 um cells = 32 px
    "30fps_1.39mm_s": {"v": 185.3, "length": 32.0, "view": 960.0},
    # 0.9 mm/s at 30 fps, 0.3 um/px: 100 px/frame, 8 um = 26.7 px
    "30fps_0.9mm_s": {"v": 100.0, "length": 26.7, "view": 800.0},
    # 15.75 mm/s at 300 fps, 0.2 um/px: 262 px/frame, 9 um slippers = 45 px
    "300fps_15.75mm_s": {"v": 262.5, "length": 45.0, "view": 960.0},
}


@pytest.mark.parametrize("spread", [0.03, 0.06])
@pytest.mark.parametrize("name", list(SCENES))
def test_ids_kept_and_velocities_recovered(name, spread):
    # spread: groups move up to this fraction faster or slower than the mean flow
    rng = np.random.default_rng(11)
    sc = dict(SCENES[name], spread=spread)
    det = passing_groups(rng, n_frames=600, drop=0.003, **sc)
    ch = horizontal_channel(0, 44.0, 20.0, int(sc["view"]))
    flow = {0: ChannelFlow(0, sc["v"] * 1.01, 2.0, 100, 0.9)}   # flow 1 % off
    linked = link_tracks(det, [ch], flow)
    kept, pure = id_scores(linked)
    assert kept >= 0.995, f"{name}: {kept:.4f} of consecutive detections kept their id"
    assert pure >= 0.995, f"{name}: {pure:.4f} of id steps stayed on one cell"
    err = np.abs(linked["velocity"] / linked["true_v"] - 1)
    assert np.nanmedian(err) <= 0.01 and np.nanpercentile(err, 95) <= 0.01


def test_memory_bridges_a_missed_frame_and_reversed_order():
    rng = np.random.default_rng(5)
    det = passing_groups(rng, n_frames=200, v=50.0, length=30.0, view=600.0, spread=0.0,
                         drop=0.05)
    ch = horizontal_channel(0, 44.0, 20.0, 600)
    flow = {0: ChannelFlow(0, 50.0, 1.0, 50, 0.9)}
    shuffled = det.sample(frac=1.0, random_state=3)
    shuffled.index = np.zeros(len(shuffled), int)     # duplicate labels must not matter
    linked = link_tracks(shuffled, [ch], flow)
    assert (linked.index == shuffled.index).all()
    kept, pure = id_scores(linked)
    assert kept >= 0.995 and pure >= 0.995
    none = link_tracks(det, [ch], flow, params=LinkParams(memory=0))
    assert id_scores(none)[0] < kept   # without memory a missed frame breaks tracks


def test_tracks_table_and_edge_cases():
    rng = np.random.default_rng(6)
    det = passing_groups(rng, n_frames=100, v=40.0, length=30.0, view=500.0, spread=0.02)
    ch = horizontal_channel(0, 44.0, 20.0, 500)
    linked = link_tracks(det, [ch], {0: ChannelFlow(0, 40.0, 1.0, 50, 0.9)})
    tracks = summarize_tracks(linked)
    assert tracks["particle"].is_unique
    assert len(tracks) == linked["particle"].nunique()
    assert (tracks["n_frames"] == linked.groupby("particle").size().to_numpy()).all()
    assert (tracks["shape"] == "parachute").all()
    empty = link_tracks(det.iloc[:0], [ch], {})
    assert len(empty) == 0 and "particle" in empty and "velocity" in empty
    assert len(summarize_tracks(empty)) == 0


def test_track_velocity_is_a_line_fit():
    df = pd.DataFrame({"frame": [0, 1, 2, 3, 5, 6], "s": [0.0, 2.0, 4.0, 6.0, 1.0, 1.0],
                       "particle": [0, 0, 0, 0, 1, -1]})
    v = track_velocity(df)
    np.testing.assert_allclose(v[:4], 2.0)
    assert np.isnan(v[4]) and np.isnan(v[5])


def test_cells_outside_channels_are_linked_in_xy():
    f = np.repeat(np.arange(20), 2)
    x = np.tile([100.0, 300.0], 20) + 3.0 * f
    det = pd.DataFrame({"frame": f, "x": x, "y": 50.0, "channel": -1, "s": np.nan,
                        "offset": np.nan, "length": 20.0, "width": 15.0, "area": 300.0})
    linked = link_tracks(det, [], {})
    assert linked["particle"].nunique() == 2
    assert linked["velocity"].isna().all()


def test_params_refuse_nonsense():
    with pytest.raises(RbcVisionError):
        LinkParams(memory=-1)
    with pytest.raises(RbcVisionError):
        LinkParams(search_fraction=0)
    for frames in (1, -1, 2.5, True):
        with pytest.raises(RbcVisionError, match="or 0"):
            LinkParams(cell_velocity_frames=frames)
    assert LinkParams(cell_velocity_frames=0).cell_velocity_frames == 0   # per track


def test_linking_chunk_by_chunk_gives_the_whole_tables_tracks():
    # the pipeline links each chunk as it is collected, with the search ranges set
    # from the cells seen so far; frames without cells in a chunk count for memory
    rng = np.random.default_rng(9)
    det = passing_groups(rng, n_frames=400, drop=0.01, spread=0.04, **SCENES["30fps_0.9mm_s"])
    ch = horizontal_channel(0, 44.0, 20.0, 800)
    flow = {0: ChannelFlow(0, 101.0, 2.0, 100, 0.9)}
    whole = link_tracks(det, [ch], flow)
    frame = det["frame"].to_numpy()
    cuts = [0, *np.searchsorted(frame, np.arange(37, 400, 53)), len(det)]
    linker = TrackLinker([ch], flow, reference=det[frame < 150])
    for a, b in zip(cuts[:-1], cuts[1:], strict=True):
        linker.add(det.iloc[a:b])
    np.testing.assert_array_equal(linker.particles(), whole["particle"].to_numpy())
    with pytest.raises(RbcVisionError, match="whole frames"):
        linker.add(det.iloc[cuts[-2]:])     # frames already linked


def test_new_tracks_follow_the_tracks_pace_when_the_flow_estimate_is_off():
    # a flow estimate 25 % low (a train's spacing can alias the cross-correlation by
    # one spacing): new tracks are predicted at the established tracks' running median
    # velocity instead (with the flow as prior alone: 0.947 of the links kept)
    rng = np.random.default_rng(11)
    det = passing_groups(rng, n_frames=300, v=100.0, spread=0.06, length=26.7, view=800.0,
                         drop=0.003)
    ch = horizontal_channel(0, 44.0, 20.0, 800)
    linked = link_tracks(det, [ch], {0: ChannelFlow(0, 75.0, 2.0, 100, 0.9)})
    kept, pure = id_scores(linked)
    assert kept >= 0.995 and pure >= 0.995, (kept, pure)
