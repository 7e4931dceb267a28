"""find_clusters on hand-built outlines whose gaps and clusters are known exactly."""

import numpy as np
import pandas as pd
import pytest

from rbcvision.calibration import Calibration
from rbcvision.clusters import ClusterParams, axial_gap, find_clusters
from rbcvision.errors import RbcVisionError
from rbcvision.geometry import Channel, horizontal_channel


def rect(channel, s0, s1, o0, o1, n_side=8):
    """Rectangle [s0, s1] x [o0, o1] in channel coordinates, as an x, y outline."""
    t = np.linspace(0, 1, n_side, endpoint=False)
    s = np.r_[s0 + (s1 - s0) * t, np.full(n_side, s1), s1 - (s1 - s0) * t, np.full(n_side, s0)]
    o = np.r_[np.full(n_side, o0), o0 + (o1 - o0) * t, np.full(n_side, o1), o1 - (o1 - o0) * t]
    x, y = channel.from_axis(s, o)
    return np.column_stack([x, y])


def ellipse(channel, s, o, a, b, n=64):
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    x, y = channel.from_axis(s + a * np.cos(t), o + b * np.sin(t))
    return np.column_stack([x, y])


def table(rows):
    return pd.DataFrame(rows, columns=["frame", "channel", "particle", "outline"])


@pytest.fixture(params=["right", "left", "tilted"])
def channel(request):
    if request.param == "right":
        return horizontal_channel(0, 40.0, 20.0, 400)
    if request.param == "left":
        return horizontal_channel(0, 40.0, 20.0, 400, flow=-1)
    return Channel(0, (3.0, 10.0), (np.cos(0.05), np.sin(0.05)), 20.0, 400.0)


def test_chain_criterion_and_gaps(channel):
    # Four 30-px rectangles: gaps 10, 10 (joined: 40 <= 1.5 * 30), then 20 (50 > 45).
    # Same half-widths: the rectangles' long edges are collinear, a case that
    # must not read as crossing (min gap 10, not 0).
    edges = [(0, 30), (40, 70), (80, 110), (130, 160)]
    rows = [(5, 0, p, rect(channel, a, b, -8, 8)) for p, (a, b) in enumerate(edges)]
    cells, pairs, clusters = find_clusters(table(rows), [channel])
    assert cells["cluster_n"].tolist() == [3, 3, 3, 1]
    assert cells["cluster"].tolist() == [0, 0, 0, 1]
    assert len(pairs) == 2
    np.testing.assert_allclose(pairs["gap_px"], [10, 10], atol=1e-9)
    np.testing.assert_allclose(pairs["min_gap_px"], [10, 10], atol=1e-9)
    np.testing.assert_allclose(pairs["center_distance_px"], [40, 40], atol=1e-9)
    assert pairs["front_particle"].tolist() == [1, 2]
    assert pairs["back_particle"].tolist() == [0, 1]
    assert clusters["n"].tolist() == [3, 1]
    np.testing.assert_allclose(clusters["length_px"], [80, 0], atol=1e-9)
    assert clusters["kind"].tolist() == ["hydrodynamic", "single"]


def test_criterion_boundary_is_inclusive(channel):
    # Distance exactly 1.5 x length clusters; a hair more does not.
    rows = [(0, 0, 0, rect(channel, 0, 20, -5, 5)), (0, 0, 1, rect(channel, 30, 50, -5, 5)),
            (1, 0, 0, rect(channel, 0, 20, -5, 5)), (1, 0, 1, rect(channel, 30.01, 50.01, -5, 5))]
    cells, _, _ = find_clusters(table(rows), [channel])
    assert cells["cluster_n"].tolist() == [2, 2, 1, 1]


def test_length_factor_is_configurable(channel):
    rows = [(0, 0, 0, rect(channel, 0, 20, -5, 5)), (0, 0, 1, rect(channel, 35, 55, -5, 5))]
    assert find_clusters(table(rows), [channel])[0]["cluster_n"].tolist() == [1, 1]
    cells, _, _ = find_clusters(table(rows), [channel], params=ClusterParams(length_factor=2.0))
    assert cells["cluster_n"].tolist() == [2, 2]


def test_gap_on_the_line_through_the_mean_offset(channel):
    # Two ellipses (a=15, b=10) at offsets +4 and -4: the line through offset 0
    # crosses each at s = centre +- a*sqrt(1 - (4/10)^2).
    a, b, d = 15.0, 10.0, 36.0
    rows = [(0, 0, 7, ellipse(channel, 100, 4, a, b, n=2000)),
            (0, 0, 8, ellipse(channel, 100 + d, -4, a, b, n=2000))]
    _, pairs, clusters = find_clusters(table(rows), [channel])
    half = a * np.sqrt(1 - 0.16)
    assert pairs["gap_px"].iloc[0] == pytest.approx(d - 2 * half, abs=1e-3)
    assert pairs["line_offset_px"].iloc[0] == pytest.approx(0.0, abs=1e-6)
    assert pairs["min_gap_px"].iloc[0] < pairs["gap_px"].iloc[0]
    assert clusters["mean_offset_px"].iloc[0] == pytest.approx(0.0, abs=1e-6)


def test_overlap_gives_negative_gap_and_zero_min_gap(channel):
    rows = [(0, 0, 0, rect(channel, 0, 30, -5, 5)), (0, 0, 1, rect(channel, 27, 57, -5, 5))]
    _, pairs, clusters = find_clusters(table(rows), [channel])
    assert pairs["gap_px"].iloc[0] == pytest.approx(-3.0)
    assert pairs["min_gap_px"].iloc[0] == pytest.approx(0.0, abs=1e-9)
    assert bool(pairs["adhering"].iloc[0])
    assert clusters["kind"].iloc[0] == "adhering"


def test_adhering_threshold_in_um_and_kinds(channel):
    # 0.25 um/px: threshold 0.5 um = 2 px. Gaps 1 px (adhering), 5 px (not).
    rows = [(0, 0, 0, rect(channel, 0, 30, -5, 5)), (0, 0, 1, rect(channel, 31, 61, -5, 5)),
            (0, 0, 2, rect(channel, 66, 96, -5, 5))]
    cal = Calibration(um_per_px=0.25, fps=30)
    _, pairs, clusters = find_clusters(table(rows), [channel], calibration=cal)
    assert pairs["adhering"].tolist() == [True, False]
    assert clusters["kind"].tolist() == ["mixed"]
    cal = Calibration(um_per_px=2.0, fps=30)  # threshold 0.25 px: neither adheres
    _, pairs, clusters = find_clusters(table(rows), [channel], calibration=cal)
    assert pairs["adhering"].tolist() == [False, False]
    assert clusters["kind"].tolist() == ["hydrodynamic"]


def test_pixel_fallback_threshold_is_relative_to_cell_length(channel):
    # No calibration: threshold = 0.0625 x 32 px = 2 px.
    rows = [(0, 0, 0, rect(channel, 0, 32, -5, 5)), (0, 0, 1, rect(channel, 33.5, 65.5, -5, 5)),
            (0, 0, 2, rect(channel, 68, 100, -5, 5))]
    _, pairs, _ = find_clusters(table(rows), [channel], calibration=Calibration())
    assert pairs["adhering"].tolist() == [True, False]


def test_channels_frames_and_outside_cells_are_separate():
    ch0 = horizontal_channel(0, 20.0, 10.0, 300)
    ch1 = horizontal_channel(1, 60.0, 10.0, 300, flow=-1)
    rows = [(0, 0, 0, rect(ch0, 0, 20, -5, 5)), (0, 1, 1, rect(ch1, 25, 45, -5, 5)),
            (1, 0, 2, rect(ch0, 25, 45, -5, 5)), (0, -1, 3, rect(ch0, 25, 45, -5, 5)),
            (0, 0, 4, rect(ch0, 25, 45, -5, 5))]
    cells, pairs, clusters = find_clusters(table(rows), [ch0, ch1])
    assert cells["cluster_n"].tolist() == [2, 1, 1, -1, 2]
    assert cells["cluster"].tolist()[3] == -1
    assert len(pairs) == 1 and pairs["channel"].iloc[0] == 0
    got = clusters[["frame", "channel", "n"]].sort_values(["frame", "channel"])
    assert got.to_numpy().tolist() == [[0, 0, 2], [0, 1, 1], [1, 0, 1]]


def test_cluster_tracks_follow_members_across_frames(channel):
    # Pair (0, 1) for frames 0-2, then 1 leaves and 2 joins 0 at frame 3; 3 single.
    rows = []
    for f in range(5):
        v = 10 * f
        rows.append((f, 0, 0, rect(channel, 50 + v, 70 + v, -5, 5)))
        if f < 3:
            rows.append((f, 0, 1, rect(channel, 75 + v, 95 + v, -5, 5)))
        else:
            rows.append((f, 0, 1, rect(channel, 200 + v, 220 + v, -5, 5)))
        rows.append((f, 0, 3, rect(channel, 300 + v // 10, 320 + v // 10, -5, 5)))
    cells, _, clusters = find_clusters(table(rows), [channel])
    pair_tracks = set(clusters.loc[clusters["n"] == 2, "cluster_track"])
    assert len(pair_tracks) == 1
    single3 = cells.loc[cells["particle"] == 3]
    c3 = clusters.merge(single3[["frame", "cluster"]], on=["frame", "cluster"])
    assert c3["cluster_track"].nunique() == 1 and len(c3) == 5
    assert c3["cluster_track"].iloc[0] not in pair_tracks
    assert clusters["cluster_track"].min() >= 0


def test_unlinked_members_are_not_followed(channel):
    rows = [(f, 0, -1, rect(channel, 10 * f, 10 * f + 20, -5, 5)) for f in range(3)]
    _, _, clusters = find_clusters(table(rows), [channel])
    assert (clusters["cluster_track"] == -1).all()


def test_columns_given_are_used_and_empty_input():
    ch = horizontal_channel(0, 20.0, 10.0, 300)
    rows = table([(0, 0, 0, rect(ch, 0, 20, -5, 5)), (0, 0, 1, rect(ch, 25, 45, -5, 5))])
    rows["s"], rows["offset"], rows["length"] = [10.0, 35.0], [0.0, 0.0], [20.0, 20.0]
    cells, pairs, _ = find_clusters(rows, [ch])
    assert pairs["center_distance_px"].iloc[0] == 25.0
    empty = rows.iloc[:0]
    cells, pairs, clusters = find_clusters(empty, [ch])
    assert len(cells) == len(pairs) == len(clusters) == 0
    assert "cluster_n" in cells and "gap_px" in pairs and "cluster_track" in clusters
    cells, pairs, clusters = find_clusters(rows, [])
    assert (cells["cluster"] == -1).all() and len(clusters) == 0


def test_lines_that_miss_an_outline_move_inside_both():
    ch = horizontal_channel(0, 50.0, 30.0, 300)
    back = rect(ch, 0, 20, 0, 10)
    front = rect(ch, 24, 44, 8, 18)   # mean offset 9 is inside both; 5-ish would not be
    gap, at = axial_gap(ch, back, front, 2.0)
    assert gap == pytest.approx(4.0) and 8.0 <= at <= 10.0
    gap, at = axial_gap(ch, back, rect(ch, 24, 44, 12, 22), 11.0)
    assert gap == pytest.approx(4.0) and np.isnan(at)


def test_params_refuse_nonsense():
    with pytest.raises(RbcVisionError):
        ClusterParams(length_factor=0)
    with pytest.raises(RbcVisionError):
        ClusterParams(adhering_gap_um=-1)


def test_cluster_tracks_after_linking_match_the_direct_ones(channel):
    from rbcvision.clusters import cluster_tracks

    rows = []
    for f in range(4):
        rows.append((f, 0, 0, rect(channel, 50 + 9 * f, 70 + 9 * f, -5, 5)))
        rows.append((f, 0, 1, rect(channel, 75 + 9 * f, 95 + 9 * f, -5, 5)))
        rows.append((f, 0, 2, rect(channel, 200 + 9 * f, 220 + 9 * f, -5, 5)))
    det = table(rows)
    direct = find_clusters(det, [channel])[2]["cluster_track"].to_numpy()
    cells, pairs, clusters = find_clusters(det.drop(columns="particle"), [channel])
    assert (clusters["cluster_track"] == -1).all()
    assert (pairs["front_particle"] == -1).all()
    assert (det.loc[pairs["front_index"], "particle"].to_numpy() == 1).all()
    cells["particle"] = det["particle"]
    np.testing.assert_array_equal(cluster_tracks(cells, clusters), direct)
    assert len(set(direct)) == 2


def test_the_step_over_tracks_gives_what_clustering_linked_cells_gives(channel):
    # clusters found per frame before linking, then taken over the tracks: the pairs'
    # particles and the cluster tracks of clustering the linked cells directly
    from rbcvision.clusters import track_clusters

    rows = []
    for f in range(4):
        rows.append((f, 0, 0, rect(channel, 50 + 9 * f, 70 + 9 * f, -5, 5)))
        rows.append((f, 0, 1, rect(channel, 75 + 9 * f, 95 + 9 * f, -5, 5)))
        rows.append((f, 0, 2, rect(channel, 200 + 9 * f, 220 + 9 * f, -5, 5)))
    det = table(rows)
    single = ClusterParams(adhesion_frames=1)      # each frame's own adhesion call
    _, want_pairs, want_clusters = find_clusters(det, [channel], params=single)
    cells, pairs, clusters = find_clusters(det.drop(columns="particle"), [channel],
                                           params=single)
    cells["particle"] = det["particle"]
    before = (pairs.copy(), clusters.copy())
    got_pairs, got_clusters = track_clusters(cells, pairs, clusters, params=single)
    pd.testing.assert_frame_equal(got_pairs, want_pairs)
    pd.testing.assert_frame_equal(got_clusters, want_clusters)
    pd.testing.assert_frame_equal(pairs, before[0])       # the inputs are not changed
    pd.testing.assert_frame_equal(clusters, before[1])


def test_min_gap_agrees_with_geometry_min_distance():
    from rbcvision.geometry import min_distance

    ch = horizontal_channel(0, 40.0, 20.0, 400)
    rng = np.random.default_rng(3)
    for _ in range(30):
        a, b = rng.uniform(8, 16, 2), rng.uniform(5, 10, 2)
        d = rng.uniform(0.5, 1.6) * (a[0] + a[1])
        back = ellipse(ch, 100, rng.uniform(-3, 3), a[0], b[0], n=int(rng.integers(20, 90)))
        front = ellipse(ch, 100 + d, rng.uniform(-3, 3), a[1], b[1], n=int(rng.integers(20, 90)))
        det = table([(0, 0, 0, back), (0, 0, 1, front)])
        _, pairs, _ = find_clusters(det, [ch], params=ClusterParams(length_factor=3.0))
        assert pairs["min_gap_px"].iloc[0] == pytest.approx(min_distance(back, front), abs=1e-9)
        gap, _ = axial_gap(ch, back, front, float(pairs["line_offset_px"].iloc[0]))
        assert pairs["gap_px"].iloc[0] == pytest.approx(gap, abs=1e-9)


def test_cells_cut_by_the_image_border_join_no_cluster(channel):
    # a parachute leaving the view shows its rear's two horns side by side, which the
    # criterion joined into an "n = 2 cluster" 0.01 um long; cut cells now join none
    # and the whole cells beside them cluster among themselves
    rows = [(5, 0, 0, rect(channel, 0, 30, -8, 8)), (5, 0, 1, rect(channel, 40, 70, -8, 8)),
            (5, 0, 2, rect(channel, 380, 386, -8, -3)), (5, 0, 3, rect(channel, 380, 386, 3, 8))]
    det = table(rows)
    _, _, joined = find_clusters(det, [channel])
    assert sorted(joined["n"]) == [2, 2]  # the horns' "cluster" beside the real one
    det["edge"] = [False, False, True, True]
    cells, pairs, clusters = find_clusters(det, [channel])
    assert cells["cluster_n"].tolist() == [2, 2, -1, -1]
    assert cells["cluster"].tolist() == [0, 0, -1, -1]
    assert clusters["n"].tolist() == [2] and len(pairs) == 1


def test_a_cut_cell_showing_most_of_a_cell_joins_its_cluster(channel):
    # six whole cells 30 px long (three pairs), one at the upstream border showing
    # 27 px of itself 6 px behind a whole one, and a parachute's two horns (6 px) at
    # the downstream border: the long piece is a cell of its cluster (within ~0.7 px
    # of the border a whole cell's outline is traced to it), the horns stay out
    whole = [(100, 130), (136, 166), (200, 230), (236, 266), (300, 330), (40, 70)]
    rows = [(5, 0, p, rect(channel, a, b, -8, 8)) for p, (a, b) in enumerate(whole)]
    rows += [(5, 0, 6, rect(channel, 7, 34, -8, 8)), (5, 0, 7, rect(channel, 380, 386, -8, -3)),
             (5, 0, 8, rect(channel, 380, 386, 3, 8))]
    det = table(rows).assign(edge=[False] * 6 + [True] * 3)
    cells, pairs, _ = find_clusters(det, [channel])
    assert cells["cluster_n"].tolist() == [2, 2, 2, 2, 1, 2, 2, -1, -1]
    assert len(pairs) == 3 and 6 in set(pairs["back_particle"])
    # never (a fraction above 1), or too few uncut cells to tell what a cell's length is
    never = find_clusters(det, [channel], params=ClusterParams(edge_member_fraction=1.01))[0]
    assert never["cluster_n"].tolist()[5:7] == [1, -1]
    few = find_clusters(det.iloc[[4, 5, 6]], [channel])[0]
    assert few["cluster_n"].tolist() == [1, 1, -1]


def test_edge_member_fraction_must_be_positive():
    with pytest.raises(RbcVisionError, match="edge_member_fraction"):
        ClusterParams(edge_member_fraction=0.0)
