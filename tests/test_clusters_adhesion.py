"""Adhesion called on a linked pair's gap pooled over its frames (pool_adhesion)."""

import numpy as np
import pandas as pd
import pytest

from rbcvision.calibration import Calibration
from rbcvision.clusters import ClusterParams, find_clusters, pool_adhesion
from rbcvision.errors import RbcVisionError
from rbcvision.geometry import horizontal_channel

UM_PER_PX = 0.25
CAL = Calibration(UM_PER_PX, 30.0, source="cli")
CHANNEL = horizontal_channel(0, 40.0, 20.0, 2000)
LENGTH_PX = 32.0  # 8 um cells


def rect(s0, s1, o0=-12.0, o1=12.0, n_side=8):
    t = np.linspace(0, 1, n_side, endpoint=False)
    s = np.r_[s0 + (s1 - s0) * t, np.full(n_side, s1), s1 - (s1 - s0) * t, np.full(n_side, s0)]
    o = np.r_[np.full(n_side, o0), o0 + (o1 - o0) * t, np.full(n_side, o1), o1 - (o1 - o0) * t]
    x, y = CHANNEL.from_axis(s, o)
    return np.column_stack([x, y])


def scene(true_gaps_um, noise_um, seed):
    """Linked two-cell clusters over frames: ``true_gaps_um[name]`` is one pair's true
    gap per frame; each frame's measured gap is off by Gaussian noise."""
    rng = np.random.default_rng(seed)
    rows, truth = [], []
    for k, gaps in enumerate(true_gaps_um.values()):
        for f, g in enumerate(gaps):
            measured = (g + rng.normal(0, noise_um)) / UM_PER_PX
            s_back = 100.0 + 300.0 * k + 2.0 * f
            s_front = s_back + LENGTH_PX + measured
            rows += [(f, 0, 2 * k, rect(s_back, s_back + LENGTH_PX)),
                     (f, 0, 2 * k + 1, rect(s_front, s_front + LENGTH_PX))]
            truth.append((f, 2 * k + 1, 2 * k, g < 0.5))
    det = pd.DataFrame(rows, columns=["frame", "channel", "particle", "outline"])
    _, pairs, clusters = find_clusters(det, [CHANNEL], calibration=CAL)
    truth = pd.DataFrame(truth, columns=["frame", "front_particle", "back_particle", "true"])
    return pairs, clusters, truth


def right(pairs, truth):
    m = pairs.merge(truth, on=["frame", "front_particle", "back_particle"])
    assert len(m) == len(truth)
    return m.groupby("back_particle").apply(lambda d: float((d["adhering"] == d["true"]).mean()),
                                            include_groups=False)


def test_pooling_fixes_calls_near_the_threshold_and_keeps_a_change_of_state():
    n = 60
    gaps = {"adhered at 0.42 um": np.full(n, 0.42),
            "apart at 0.60 um": np.full(n, 0.60),
            # opens steadily through the threshold at frame 30
            "opening": np.linspace(0.2, 0.8, n)}
    pairs, clusters, truth = scene(gaps, noise_um=0.08, seed=3)
    per_frame = right(pairs, truth)
    pool_adhesion(pairs, clusters, 5)
    pooled = right(pairs, truth)
    # near the threshold each frame alone is wrong often (|0.08 / 0.08| sigma)
    assert per_frame.iloc[0] < 0.9 and per_frame.iloc[1] < 0.95
    assert pooled.iloc[0] >= 0.98 and pooled.iloc[1] >= 0.98
    # the opening pair changes state within a few frames of the true crossing
    opening = pairs[pairs["back_particle"] == 4].sort_values("frame")
    switch = opening["frame"][~opening["adhering"]].min()
    assert abs(switch - 30) <= 4
    assert pooled.iloc[2] >= per_frame.iloc[2] - 0.02
    # kinds follow the pooled calls, frame by frame
    m = clusters[clusters["n"] == 2].merge(
        pairs[["frame", "cluster", "adhering"]], on=["frame", "cluster"])
    assert ((m["kind"] == "adhering") == m["adhering"]).all()
    assert set(m["kind"]) == {"adhering", "hydrodynamic"}


def test_one_frame_is_each_frame_alone_and_unlinked_pairs_keep_their_call():
    gaps = {"adhered": np.full(30, 0.45), "apart": np.full(30, 0.55)}
    pairs, clusters, _ = scene(gaps, noise_um=0.1, seed=1)
    before = pairs["adhering"].to_numpy().copy()
    pool_adhesion(pairs, clusters, 1)
    np.testing.assert_array_equal(pairs["adhering"].to_numpy(), before)
    # a pair whose cells were not linked (-1) cannot be followed: its frame decides
    pairs.loc[pairs.index[::3], "front_particle"] = -1
    kinds = clusters["kind"].copy()
    pool_adhesion(pairs, clusters, 7)
    unlinked = pairs["front_particle"].to_numpy() < 0
    np.testing.assert_array_equal(pairs["adhering"].to_numpy()[unlinked], before[unlinked])
    assert (pairs["adhering"].to_numpy()[~unlinked] != before[~unlinked]).any()
    assert (clusters["kind"] != kinds).any()


def test_pooling_is_by_row_position_whatever_the_index():
    gaps = {"adhered": np.full(20, 0.44)}
    pairs, clusters, truth = scene(gaps, noise_um=0.08, seed=5)
    shuffled = pairs.set_axis(np.zeros(len(pairs), int)).iloc[::-1]  # duplicate labels
    plain = pairs.copy()
    pool_adhesion(plain, clusters.copy(), 5)
    pool_adhesion(shuffled, clusters, 5)
    np.testing.assert_array_equal(shuffled["adhering"].to_numpy()[::-1],
                                  plain["adhering"].to_numpy())


@pytest.mark.parametrize("bad", [0, -1, 2.5])
def test_adhesion_frames_must_be_a_whole_positive_number(bad):
    with pytest.raises(RbcVisionError, match="adhesion_frames"):
        ClusterParams(adhesion_frames=bad)


def test_pipeline_pools_by_the_configured_frames():
    # the bundled clip (hydrodynamic and adhering pairs): with one frame the call is
    # each frame's gap against 0.5 um; with the default it is the pair's running median
    import warnings
    from pathlib import Path

    from rbcvision.config import PipelineConfig
    from rbcvision.pipeline import process_video

    clip = Path(__file__).resolve().parents[1] / "sample_data" / "rbc_30fps_1p39mm_s.tif"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        one = process_video(clip, config=PipelineConfig.from_dict(
            {"clusters": {"adhesion_frames": 1}})).pairs
        five = process_video(clip).pairs
    assert one["adhering"].any() and (~one["adhering"]).any()
    np.testing.assert_array_equal(one["adhering"], one["gap_um"] < 0.5)
    np.testing.assert_array_equal(five["gap_um"], one["gap_um"])  # same measurements
    linked = (five["front_particle"] >= 0) & (five["back_particle"] >= 0)
    rolled = (five[linked].sort_values("frame", kind="stable")
              .groupby(["front_particle", "back_particle"])["gap_um"]
              .transform(lambda g: g.rolling(5, center=True, min_periods=1).median()))
    np.testing.assert_array_equal(five.loc[rolled.index, "adhering"], rolled < 0.5)
