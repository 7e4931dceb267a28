"""Linking in order along the axis: trains one spacing off the flow, cells side by side."""

import numpy as np
import pandas as pd
import pytest

from rbcvision.flow import ChannelFlow
from rbcvision.geometry import horizontal_channel
from rbcvision.link import LinkParams, link_tracks

LENGTH, VIEW = 27.0, 800.0


def train(rng, *, n_cells, v, offsets=(0.0,), n_frames=12, noise=0.1):
    """Detections of a train of touching cells (one length apart, centre to centre)
    entering the view from upstream at ``v`` px/frame; with several ``offsets``
    one train per offset (lanes side by side), the k-th lane shifted by k/3 length."""
    rows = []
    cell = 0
    for lane, off in enumerate(offsets):
        for k in range(n_cells):
            s0 = -(k + lane / 3.0) * LENGTH
            for f in range(n_frames):
                s = s0 + v * (f + 1)
                if 0 <= s <= VIEW:
                    rows.append((f, s + rng.normal(0, noise), off + rng.normal(0, noise), cell))
            cell += 1
    df = pd.DataFrame(rows, columns=["frame", "s", "offset", "true_id"])
    df["channel"], df["length"], df["width"] = 0, LENGTH, 0.9 * LENGTH
    df["area"] = 0.6 * LENGTH**2
    df["x"], df["y"] = df["s"], 44.0 - df["offset"]
    return df.sort_values(["frame", "s"]).reset_index(drop=True)


def kept(linked):
    d = linked.sort_values(["true_id", "frame"])
    same = d["true_id"].diff().eq(0)
    return float((d["particle"].diff().eq(0) & (d["particle"] >= 0))[same].mean())


@pytest.mark.parametrize("lag", [1.0, -1.0])
def test_train_one_spacing_off_the_flow_keeps_its_ids(lag):
    # the train moves one cell spacing per frame slower (faster) than the flow: cell
    # by cell, each new detection is as near its neighbour's prediction as its own
    rng = np.random.default_rng(2)
    flow_v = 100.0
    det = train(rng, n_cells=8, v=flow_v - lag * LENGTH)
    ch = horizontal_channel(0, 44.0, 20.0, int(VIEW))
    flow = {0: ChannelFlow(0, flow_v, 2.0, 100, 0.9)}
    assert kept(link_tracks(det, [ch], flow)) == 1.0


def test_cells_side_by_side_are_not_forced_into_one_file():
    # two lanes a cell width apart, moving together: the order along the axis
    # interleaves them, and each lane's cells keep their own ids
    rng = np.random.default_rng(4)
    det = train(rng, n_cells=5, v=100.0, offsets=(-13.0, 13.0))
    ch = horizontal_channel(0, 44.0, 40.0, int(VIEW))
    flow = {0: ChannelFlow(0, 100.0, 2.0, 100, 0.9)}
    for keep_order in (True, False):
        linked = link_tracks(det, [ch], flow, params=LinkParams(keep_order=keep_order))
        assert kept(linked) == 1.0, keep_order


@pytest.mark.parametrize(("lead0", "follow0", "v_follow"), [(250.0, 30.0, 123.0),
                                                         (200.0, 30.0, 120.0)])
def test_followers_that_catch_up_and_are_held_keep_their_ids(lead0, follow0, v_follow):
    # a pair at ~120 px/frame catches up with a pair at 88 (flow 102) and is held one
    # length behind it from then on: the followers' line fits still carry the fast
    # steps (without holding them behind their leaders: 0.85-0.88 of the links kept)
    rng = np.random.default_rng(6)
    rows = []
    for f in range(14):
        lead = lead0 + 88.0 * f
        follow = min(follow0 + v_follow * f, lead - 2 * LENGTH - 1.0)
        for cell, s in enumerate((lead, lead - LENGTH, follow + LENGTH, follow)):
            if 0 <= s <= VIEW:
                rows.append((f, s + rng.normal(0, 0.1), rng.normal(0, 0.5), cell))
    det = pd.DataFrame(rows, columns=["frame", "s", "offset", "true_id"])
    det["channel"], det["length"], det["width"] = 0, LENGTH, 0.9 * LENGTH
    det["area"] = 0.6 * LENGTH**2
    det["x"], det["y"] = det["s"], 44.0 - det["offset"]
    ch = horizontal_channel(0, 44.0, 20.0, int(VIEW))
    flow = {0: ChannelFlow(0, 102.0, 2.0, 100, 0.9)}
    assert kept(link_tracks(det, [ch], flow)) == 1.0
