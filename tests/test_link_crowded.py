"""Linking in crowded rouleaux: ids kept through misplaced splits and at the view's ends.

Failure modes seen in the crowded virtual experiments (Dex150 rouleaux 10 mm from
the entrance, ~101 px per frame, cells 28 px long and 24 px apart inside a
rouleau): a wrong split inside a rouleau of 4 puts a centroid 5-6 px off for a
frame or two, and a cell cut by an end of the view has its visible centroid up to
half a length behind (leaving) or ahead (entering) of its true one. Detections
here are drawn with both, with the true cell of each row known.
"""

import warnings
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from rbcvision.errors import RbcVisionError
from rbcvision.flow import ChannelFlow
from rbcvision.geometry import horizontal_channel
from rbcvision.link import LinkParams, TrackLinker, link_tracks
from rbcvision.pipeline import process_video
from rbcvision.render import ChannelSpec, SceneSpec, render_recording, write_recording
from rbcvision.render.scene import GroupSpec
from rbcvision.render.shapes import default_shape
from rbcvision.validate import score_tables

#: what the linker did before these fixes: last-step velocity, visible centroids (and
#: neither the search widened by the spread of velocities, pooling limited to
#: touching cells, a dearer unlinked track nor links kept in order, which came later)
BEFORE = LinkParams(velocity_window=2, pool_velocities=False, uncut_ends=False,
                    spread_search=False, pool_reach=2.0, unlinked_cost=1.0, keep_order=False,
                    chain_starts=False)
LENGTH, VIEW, V = 28.0, 1000.0, 101.3


def rouleaux(rng, *, n_frames, n_cells=4, missplit=0.0, spacing=0.86, cut=True):
    """Detections of rouleaux of ``n_cells`` crossing the view at ``V`` px per frame.

    Cells sit ``spacing`` lengths apart (centre to centre) inside a rouleau,
    rouleaux 2-6 lengths apart (rear to front); each rouleau moves at its own
    speed within 1 % of ``V``. With probability ``missplit`` per detection a wrong
    split starts: the centroid is misplaced by 4.5-6.5 px along the axis (the
    length grown by twice that), and in the next frame by as much the other way
    (the split line flips to the cell's other end, as seen in the crowded scenes).
    With ``cut``, a cell that overlaps an end of the view
    is seen as its part inside: centroid in the middle of that part (``edge``
    True); else cells are seen only while whole. The true id is ``true_id``.
    """
    rows = []
    cell = 0
    t0 = -VIEW / V
    while t0 < n_frames:
        vg = V * (1 + rng.uniform(-0.01, 0.01))
        offset = rng.uniform(-1.0, 1.0)
        for k in range(n_cells):
            size = LENGTH * (1 + rng.normal(0, 0.03))
            flip = 0.0
            for f in range(max(0, int(np.floor(t0))), n_frames):
                s = vg * (f - t0) - k * spacing * LENGTH + rng.normal(0, 0.15)
                rear, front = s - 0.45 * size, s + 0.55 * size   # parachute: nose-heavy
                if rear >= VIEW or front <= 0:
                    continue
                edge = rear < 0 or front > VIEW
                if edge and not cut:
                    continue
                length = size
                if edge:
                    rear, front = max(rear, 0.0), min(front, VIEW)
                    s, length = 0.5 * (rear + front), front - rear
                elif flip or rng.random() < missplit:
                    err = -np.sign(flip) * rng.uniform(4.5, 6.5) if flip else \
                        rng.choice([-1, 1]) * rng.uniform(4.5, 6.5)
                    flip = 0.0 if flip else err
                    s, length = s + err, length + 2 * abs(err)
                    rear, front = s - 0.45 * length, s + 0.55 * length
                rows.append((f, s, offset + rng.normal(0, 0.15), length, front, rear, edge,
                             cell, vg))
            cell += 1
        gap = rng.uniform(2, 6) * LENGTH
        t0 += ((n_cells - 1) * spacing * LENGTH + LENGTH + gap) / V
    df = pd.DataFrame(rows, columns=["frame", "s", "offset", "length", "front", "rear", "edge",
                                     "true_id", "true_v"])
    df["channel"] = 0
    df["width"] = 0.8 * LENGTH
    df["area"] = 0.6 * LENGTH * df["length"]
    df["x"], df["y"] = df["s"], 44.0 - df["offset"]
    return df.sort_values(["frame", "s"]).reset_index(drop=True)


def kept(linked, rows=None):
    """Share of consecutive detections of one true cell (within ``rows``) with one id."""
    d = linked if rows is None else linked[rows]
    d = d.sort_values(["true_id", "frame"])
    same = (np.diff(d["true_id"].to_numpy()) == 0) & (np.diff(d["frame"].to_numpy()) == 1)
    p = d["particle"].to_numpy()
    return float(((p[1:] == p[:-1]) & (p[1:] >= 0))[same].mean())


def pure(linked):
    """Share of consecutive detections of one id that stay on one true cell."""
    d = linked.sort_values(["particle", "frame"])
    same = np.diff(d["particle"].to_numpy()) == 0
    return float((np.diff(d["true_id"].to_numpy()) == 0)[same].mean())


def channel_and_flow():
    ch = horizontal_channel(0, 44.0, 20.0, int(VIEW))
    return [ch], {0: ChannelFlow(0, V * 1.005, 0.5, 100, 0.9)}   # flow 0.5 % off


def test_misplaced_splits_inside_rouleaux_keep_ids():
    # The last-step velocity doubles a misplaced centroid's error in the next
    # prediction, and a split line flipping the other way the frame after makes
    # it three times the error (17 px, beyond the 14-px search range). Measured
    # kept (seed 3): 0.971 before, 0.988 with the 5-frame fit alone, 0.998 with
    # the pooled velocity alone, 0.999 with both.
    rng = np.random.default_rng(3)
    det = rouleaux(rng, n_frames=300, missplit=0.03, cut=False)
    channels, flow = channel_and_flow()
    after = link_tracks(det, channels, flow)
    assert kept(after) >= 0.995 and pure(after) >= 0.995, (kept(after), pure(after))
    before = kept(link_tracks(det, channels, flow, params=BEFORE))
    assert before < 0.99, f"the failure mode is not reproduced: {before:.4f}"
    for alone in (LinkParams(pool_velocities=False), LinkParams(velocity_window=2)):
        assert before < kept(link_tracks(det, channels, flow, params=alone)) < kept(after) + 1e-9


def test_cells_cut_by_the_view_ends_keep_their_ids():
    # Leaving, a cell's visible centroid lags by up to half a length, beyond the
    # 14-px search range (entering, it leads): linked at its visible centroid
    # it starts a new track, and its neighbour may take it. Measured on the cut
    # cells' steps (seed 4): 0.973 before, 0.981 without uncut ends, 1.0 with.
    rng = np.random.default_rng(4)
    det = rouleaux(rng, n_frames=300, missplit=0.0, cut=True)
    channels, flow = channel_and_flow()
    after = link_tracks(det, channels, flow)
    assert kept(after) >= 0.995 and pure(after) >= 0.995, (kept(after), pure(after))
    cut_cells = det["true_id"].isin(det.loc[det["edge"], "true_id"])
    earlier = {"spread_search": False, "pool_reach": 2.0, "unlinked_cost": 1.0,
               "keep_order": False, "chain_starts": False}
    for params in (BEFORE, LinkParams(uncut_ends=False, **earlier)):
        got = kept(link_tracks(det, channels, flow, params=params), cut_cells)
        assert got < 0.99, f"not reproduced: {got:.4f}"
    # velocities from the whole detections only: cut ones do not bias them
    err = np.abs(after["velocity"] / after["true_v"] - 1)
    assert np.nanmedian(err) <= 0.002 and np.nanpercentile(err, 99) <= 0.01


def test_crowded_rouleaux_chunk_by_chunk_give_the_same_ids():
    # the pipeline's streaming linker, fed in chunks, keeps link_tracks' ids with
    # the new predictor state and the cut-end estimate (set from the first chunk)
    rng = np.random.default_rng(5)
    det = rouleaux(rng, n_frames=240, missplit=0.03, cut=True)
    channels, flow = channel_and_flow()
    whole = link_tracks(det, channels, flow)
    frame = det["frame"].to_numpy()
    cuts = [0, *np.searchsorted(frame, np.arange(41, 240, 64)), len(det)]
    linker = TrackLinker(channels, flow, reference=det[frame < 100])
    for a, b in zip(cuts[:-1], cuts[1:], strict=True):
        linker.add(det.iloc[a:b])
    np.testing.assert_array_equal(linker.particles(), whole["particle"].to_numpy())


def test_a_channel_starting_in_a_later_chunk_does_not_reuse_ids():
    # trackpy restarts its class-wide track counter when a Linker starts; a
    # channel whose first cells come in a later chunk made the other channel's
    # next tracks reuse ids it held (two cells under one id)
    rng = np.random.default_rng(6)
    a = rouleaux(rng, n_frames=60, n_cells=2, missplit=0.0, cut=False)
    b = rouleaux(rng, n_frames=60, n_cells=2, missplit=0.0, cut=False)
    b = b[b["frame"] >= 20].assign(channel=1, true_id=b["true_id"] + 10_000,
                                   y=b["y"] + 60.0)
    det = pd.concat([a, b]).sort_values(["frame", "channel"], kind="stable")
    det = det.reset_index(drop=True)
    channels = [horizontal_channel(0, 44.0, 20.0, int(VIEW)),
                horizontal_channel(1, 104.0, 20.0, int(VIEW))]
    flow = {c: ChannelFlow(c, V, 0.5, 100, 0.9) for c in (0, 1)}
    linker = TrackLinker(channels, flow, reference=det)
    frame = det["frame"].to_numpy()
    for lo, hi in [(0, 10), (10, 30), (30, 60)]:
        linker.add(det[(frame >= lo) & (frame < hi)])
    det["particle"] = linker.particles()
    assert pure(det) == 1.0 and kept(det) == 1.0
    np.testing.assert_array_equal(det["particle"].to_numpy(),
                                  link_tracks(det, channels, flow)["particle"].to_numpy())


def rouleau_train(rng, *, n_frames, fps, velocity_um_s, view_um, n_cells=4, nest_um=1.5,
                  spacing_um=(20.0, 60.0)):
    """Render groups: adhering rouleaux of ``n_cells`` nested parachutes, one after another."""
    groups, rear = [], view_um - 20.0          # the first rouleau is in view at frame 0
    end = -velocity_um_s * n_frames / fps - 20.0
    while rear > end:
        shapes = tuple(default_shape("parachute").scaled(
            float(np.clip(1 + 0.04 * rng.standard_normal(), 0.9, 1.1))) for _ in range(n_cells))
        off = 0.3 * rng.standard_normal()
        g = GroupSpec(0.0, velocity_um_s, shapes, tuple(rng.uniform(0.03, 0.3, n_cells - 1)),
                      tuple(off + 0.1 * rng.standard_normal(n_cells)), nest_um)
        outlines = g.outlines_um()
        front = max(o[:, 0].max() for o in outlines)
        s0 = rear - float(rng.uniform(*spacing_um)) - front if groups else rear
        groups.append(replace(g, s0_um=s0))
        rear = s0 + min(o[:, 0].min() for o in outlines)
    return tuple(groups)


def test_rendered_rouleaux_of_four_keep_their_ids(tmp_path):
    # The whole pipeline on rendered frames: rouleaux of 4 crossing a 250-um view
    # at 101 px per frame (0.76 mm/s, 30 fps, 0.25 um/px) enter and leave it cut
    # (3 % of the detections: the visible part's centroid is 3+ px from the whole
    # cell's; 0.1 % of the others). link_acc measured (seeds 0-3): 0.948 / 0.966 /
    # 0.990 / 0.975 with the linker before these fixes, 1.0 on each with them.
    um, fps, n = 0.25, 30.0, 60
    rng = np.random.default_rng(0)
    groups = rouleau_train(rng, n_frames=n, fps=fps, velocity_um_s=760.0, view_um=1000 * um)
    spec = SceneSpec(width_px=1000, height_px=88, um_per_px=um, fps=fps, n_frames=n,
                     channels=(ChannelSpec(),), groups=groups)
    frames, truth, _ = render_recording(spec, seed=1)
    path = write_recording(frames, tmp_path / "rouleaux.tif", um_per_px=um, fps=fps)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = process_video(path)
    scores = score_tables(truth["cells"], res.cells, um_per_px=um)
    assert scores["recall"] >= 0.99, scores      # prerequisite: the cells were found
    assert scores["link_acc"] >= 0.995, scores["link_acc"]


def test_velocity_window_must_span_two_frames():
    with pytest.raises(RbcVisionError, match="velocity_window"):
        LinkParams(velocity_window=1)


def test_a_frame_too_crowded_to_link_restarts_its_tracks_quickly():
    # 30 detections in two frames within one search range of each other: trackpy's
    # exhaustive subnet search can take minutes on such frames; bounded, they are not
    # linked, their tracks restart with new ids, and the summary can say so

    rng = np.random.default_rng(3)
    det = rouleaux(rng, n_frames=30, n_cells=4, missplit=0.0, cut=False)
    crowds = []
    s14 = float(det.loc[det["frame"] == 14, "s"].iloc[0])
    for f in (14, 15):   # moving with the flow, closer than the adaptive search can split
        crowd = det[det["frame"] == f].iloc[[0] * 30].copy()
        crowd["s"] = s14 + (f - 14) * V * 1.005 + rng.uniform(-0.02, 0.02, 30)
        crowd["offset"] = rng.uniform(-0.02, 0.02, 30)
        crowd["x"], crowd["y"] = crowd["s"], 44.0 + crowd["offset"]
        crowd["true_id"] = -1 - np.arange(30) - 100 * f
        crowds.append(crowd)
    det = pd.concat([det[~det["frame"].isin([14, 15])], *crowds])
    det = det.sort_values("frame", kind="stable").reset_index(drop=True)
    channels, flow = channel_and_flow()
    linker = TrackLinker(channels, flow, reference=det)
    frame = det["frame"].to_numpy()
    for lo in range(0, 30, 10):
        linker.add(det[(frame >= lo) & (frame < lo + 10)])
    # the crowd took the bounded path (tracks end and restart), not trackpy's exhaustive
    # search, which takes minutes on such a frame
    assert linker.dense_frames >= 1
    det["particle"] = linker.particles()
    # one id per detection in a frame, and no id shared by cells before and after
    assert not det.duplicated(["frame", "particle"]).any()
    before = set(det.loc[det["frame"] < 14, "particle"])
    assert not before & set(det.loc[det["frame"] == 15, "particle"])
    assert kept(det[det["frame"] < 14]) == 1.0   # the rest is linked as ever
