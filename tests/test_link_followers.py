"""A follower much faster than its leader keeps its id when it stops behind it."""

import numpy as np
import pandas as pd
import pytest

from rbcvision.flow import ChannelFlow
from rbcvision.link import link_tracks
from rbcvision.render.motion import MotionSpec
from rbcvision.render.scene import ChannelSpec, GroupSpec, SceneSpec, render_recording

UM, FPS = 0.3, 30.0


def leaders_and_followers(dv_px, gaps_px):
    """True detections of single cells at 100 px/frame, each followed by one ``dv_px``
    px/frame faster that closes its ``gaps_px`` surface gap and stops 1 um behind."""
    groups, s = [], 0.0
    for gap in gaps_px:
        groups.append(GroupSpec(s0_um=s, velocity_um_s=100 * UM * FPS))
        groups.append(GroupSpec(s0_um=s - gap * UM - 8.0, velocity_um_s=(100 + dv_px) * UM * FPS))
        s -= 900 * UM
    spec = SceneSpec(width_px=800, height_px=73, um_per_px=UM, fps=FPS,
                     n_frames=int(-s / (100 * UM)) + 10, channels=(ChannelSpec(),),
                     groups=tuple(groups), motion=MotionSpec(min_gap_um=1.0))
    _, truth, channels = render_recording(spec, seed=1)
    det = truth["detections"].copy()
    det["s"] += np.random.default_rng(0).normal(0, 0.1, len(det))
    return det, channels


@pytest.mark.parametrize("gap_px", [60, 100, 140, 180, 220])
def test_a_follower_40_px_per_frame_faster_keeps_its_id_through_its_stop(gap_px):
    # the leader at the flow; the follower enters 40 % faster, closes the gap in 1.5-5.5
    # frames and stops: its own line fit would throw it 40 px into its leader
    det, channels = leaders_and_followers(40.0, [gap_px])
    out = link_tracks(det.drop(columns=["particle", "velocity"]), channels,
                      {0: ChannelFlow(0, 100.0, 5.0, 50, 0.8)})
    d = pd.DataFrame({"tp": det["particle"], "f": det["frame"], "v": det["velocity"],
                      "rp": out["particle"]}).sort_values(["tp", "f"])
    step = d["tp"].diff().eq(0).to_numpy()
    kept = (d["rp"].diff().eq(0) & (d["rp"] >= 0)).to_numpy()
    held = (d["tp"] == 1).to_numpy() & (d["v"] < 120).to_numpy()     # from its stop on
    stop = step & held & ~np.r_[False, held[:-1]]
    assert stop.sum() == 1 and kept[step & held].all()
    assert kept[step & (d["tp"] == 0).to_numpy()].all()             # the leader
