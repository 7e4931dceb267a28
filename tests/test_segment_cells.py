"""Segmentation recovers the renderer's true cells: counts, outlines, adhering splits."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from rbcvision.background import background_from_samples
from rbcvision.channel import find_channels
from rbcvision.render.optics import Optics
from rbcvision.render.scene import (
    ChannelSpec,
    GroupSpec,
    SceneSpec,
    render_recording,
    render_single_frame,
)
from rbcvision.render.shapes import default_shape, place_cluster
from rbcvision.segment import DETECTION_COLUMNS, SegmentParams, detect_cells


def _segment(frames, true_channels=(), **kw):
    """Background, channels (oriented like the true ones, as the pipeline does from the
    flow), detections."""
    idx = np.arange(len(frames))
    bg = background_from_samples(frames, idx)
    chs = find_channels(bg)
    for i, (ch, true) in enumerate(zip(chs, true_channels, strict=False)):
        if np.dot(ch.direction, true.direction) < 0:
            chs[i] = ch.reversed()
    stats = {}
    det = detect_cells(bg.foreground(frames, 0), 0, chs, noise=bg.noise, stats=stats, **kw)
    return det, chs, stats


def _match(truth, det, shape=None):
    """Pairs (truth row, detection row) per frame within half a true length."""
    pairs, missed, extra = [], 0, 0
    for frame, t in truth.groupby("frame"):
        d = det[det.frame == frame]
        inner = ~t.edge.to_numpy()
        if len(d) == 0:
            missed += int(inner.sum())
            continue
        dist = np.hypot(t.x.to_numpy()[:, None] - d.x.to_numpy()[None],
                        t.y.to_numpy()[:, None] - d.y.to_numpy()[None])
        r, c = linear_sum_assignment(dist)
        ok = dist[r, c] < 0.5 * t.length.to_numpy()[r]
        hit_t, hit_d = set(r[ok]), set(c[ok])
        pairs += [(t.iloc[i], d.iloc[j]) for i, j in zip(r[ok], c[ok], strict=True)
                  if inner[i]]
        missed += sum(1 for i in range(len(t)) if inner[i] and i not in hit_t)
        # a detection of a cell cut by the border counts neither way
        extra += sum(1 for j in range(len(d))
                     if j not in hit_d and not _on_border(d.iloc[j], shape))
    return pairs, missed, extra


def _on_border(row, shape=None):
    xy = row.outline
    return xy[:, 0].min() < 0.5 or xy[:, 1].min() < 0.5 or (
        shape is not None and (xy[:, 0].max() > shape[1] - 1.5 or xy[:, 1].max() > shape[0] - 1.5))


def _errors(pairs, um):
    t = lambda k: np.array([p[0][k] for p in pairs])  # noqa: E731
    d = lambda k: np.array([p[1][k] for p in pairs])  # noqa: E731
    return {"centroid": np.median(np.hypot(d("x") - t("x"), d("y") - t("y"))) * um,
            "length": np.median(np.abs(d("length") - t("length"))) * um,
            "offset": np.median(np.abs(d("offset") - t("offset"))) * um,
            "width": np.median(np.abs(d("width") - t("width"))) * um}


def _train(kinds, *, um=0.25, n_frames=16, seed=0, channel=None, shape=(88, 960),
           optics=None, clusters=((1, 0.0),)):
    """Groups of ``n`` cells with surface gap ``gap`` (um), spaced along the channel."""
    channel = channel or ChannelSpec()
    optics = optics or Optics()
    groups, s0 = [], shape[1] * um - 10.0
    rng = np.random.default_rng(seed)
    for i, (n, gap) in enumerate(clusters * 8):
        kind = kinds[i % len(kinds)]
        cells = tuple(default_shape(kind).scaled(float(rng.uniform(0.92, 1.08)))
                      for _ in range(n))
        offs = tuple(float(v) for v in rng.normal(0, 0.3, n))
        g = GroupSpec(s0, 240.0, cells, (gap,) * (n - 1), offs, 0.8 if gap < 0.5 else 0.0)
        groups.append(g)
        s0 -= sum(c.length_um for c in cells) + 30.0
    spec = SceneSpec(width_px=shape[1], height_px=shape[0], um_per_px=um, fps=30.0,
                     n_frames=n_frames, channels=(channel,), groups=tuple(groups),
                     optics=optics)
    frames, truth, chans = render_recording(spec, seed=seed)
    return frames, truth["detections"], chans


@pytest.mark.parametrize(("um", "kinds"), [(0.25, ("parachute", "bullet", "round")),
                                           (0.35, ("parachute", "slipper"))])
def test_single_cells_accurate(um, kinds):
    frames, truth, chans = _train(kinds, um=um, seed=1)
    det, chs, _ = _segment(frames, chans)
    pairs, missed, extra = _match(truth, det, frames.shape[-2:])
    n_inner = int((~truth.edge).sum())
    assert n_inner > 60 and missed == 0 and extra == 0
    err = _errors(pairs, um)
    assert err["centroid"] <= 0.1
    assert err["length"] <= 0.2
    assert err["offset"] <= 0.15
    assert err["width"] <= 0.2


@pytest.mark.parametrize("kind", ["bullet", "parachute"])
def test_adhering_clusters_are_split(kind):
    # adhering clusters of 2-5 cells (gap 25-300 nm: one blob in the image)
    clusters = ((2, 0.025), (3, 0.1), (4, 0.3), (5, 0.05), (1, 0.0))
    frames, truth, chans = _train((kind,), seed=2, clusters=clusters, n_frames=16)
    det, chs, stats = _segment(frames, chans)
    pairs, missed, extra = _match(truth, det, frames.shape[-2:])
    n_inner = int((~truth.edge).sum())
    assert missed <= 0.01 * n_inner and extra <= 0.01 * n_inner
    assert stats["splits"] > 0
    err = _errors(pairs, 0.25)
    assert err["centroid"] <= 0.1
    assert err["length"] <= 0.2
    # cells split from one blob share its id; every true group is one blob
    for frame, d in det.groupby("frame"):
        t = truth[truth.frame == frame]
        inner = t[~t.edge]
        for _g, members in inner.groupby("group"):
            if members.group.iloc[0] % 5 == 2:  # 0.3 um gaps may show in the image
                continue
            near = [int(d.blob.iloc[np.argmin(np.hypot(d.x - r.x, d.y - r.y))])
                    for r in members.itertuples()]
            assert len(set(near)) == 1


@pytest.mark.parametrize(("kind", "max_length_um"), [("bullet", 0.2), ("slipper", 0.25)])
def test_watershed_split_recovers_touching_cells(kind, max_length_um):
    # the alternative split (segment.split_method = "watershed") on the adhering
    # clusters above: no cell lost or made up, errors within the targets the notch split
    # meets on these scenes (slippers' lengths: 0.20-0.22 um with either); nested parachutes
    # are where it fails (cups filled by noses leave no dip: benchmarks/tradeoffs.py)
    clusters = ((2, 0.025), (3, 0.1), (4, 0.3), (5, 0.05), (1, 0.0))
    frames, truth, chans = _train((kind,), seed=2, clusters=clusters, n_frames=16)
    det, chs, stats = _segment(frames, chans, segment=SegmentParams(split_method="watershed"))
    pairs, missed, extra = _match(truth, det, frames.shape[-2:])
    n_inner = int((~truth.edge).sum())
    assert n_inner > 200 and missed <= 0.01 * n_inner and extra <= 0.01 * n_inner
    assert stats["splits"] > 0
    err = _errors(pairs, 0.25)
    assert err["centroid"] <= 0.1
    assert err["length"] <= max_length_um


def test_split_method_is_checked():
    from rbcvision.config import PipelineConfig
    from rbcvision.errors import RbcVisionError

    assert PipelineConfig.from_dict(
        {"segment": {"split_method": "watershed"}}).segment.split_method == "watershed"
    with pytest.raises(RbcVisionError, match="split_method"):
        SegmentParams(split_method="voronoi")


def test_hydrodynamic_gap_keeps_cells_apart():
    clusters = ((2, 1.0), (2, 2.5))
    frames, truth, chans = _train(("parachute",), seed=3, clusters=clusters, n_frames=8)
    det, _, stats = _segment(frames, chans)
    pairs, missed, extra = _match(truth, det, frames.shape[-2:])
    assert missed == 0 and extra == 0
    assert _errors(pairs, 0.25)["length"] <= 0.2


@pytest.mark.parametrize("bit_depth", [8, 12, 16, 32])
def test_bit_depths_give_the_same_cells(bit_depth):
    frames, truth, chans = _train(("parachute",), seed=4, n_frames=8,
                              optics=Optics(bit_depth=bit_depth))
    assert frames.dtype == Optics(bit_depth=bit_depth).dtype
    det, _, _ = _segment(frames, chans)
    pairs, missed, extra = _match(truth, det, frames.shape[-2:])
    assert missed == 0 and extra == 0
    assert _errors(pairs, 0.25)["centroid"] <= 0.1


def test_vertical_tilted_reversed_channel():
    ch = ChannelSpec(orientation="vertical", tilt_deg=-2.5, flow=-1)
    frames, truth, chans = _train(("bullet", "parachute"), seed=5, channel=ch,
                                  shape=(700, 88), n_frames=12,
                                  clusters=((1, 0.0), (2, 0.05)))
    det, chs, _ = _segment(frames, chans)
    assert len(chs) == 1
    pairs, missed, extra = _match(truth, det, frames.shape[-2:])
    n_inner = int((~truth.edge).sum())
    assert missed <= 0.01 * n_inner and extra <= 0.01 * n_inner
    err = _errors(pairs, 0.25)
    assert err["centroid"] <= 0.1 and err["length"] <= 0.2


def test_empty_frames_give_empty_table_with_schema():
    frames, _, chans = _train(("parachute",), seed=6, n_frames=4)
    bg = background_from_samples(frames, np.arange(4))
    empty = np.zeros((3, *frames.shape[1:]), np.float32)
    stats = {}
    det = detect_cells(empty, 10, chans, noise=bg.noise, stats=stats)
    assert list(det.columns) == list(DETECTION_COLUMNS) and len(det) == 0
    assert det["frame"].dtype == np.int64 and det["x"].dtype == np.float64
    assert stats["empty_frames"] == 3


def test_frame_numbers_follow_start_and_step():
    frames, truth, chans = _train(("parachute",), seed=7, n_frames=6)
    bg = background_from_samples(frames, np.arange(6))
    fg = bg.foreground(frames[[0, 2, 4]], 0, indices=[0, 2, 4])
    det = detect_cells(fg, 100, chans, noise=bg.noise, frame_step=2)
    assert set(det.frame) == {100, 102, 104}


def _still(outlines_um, centres_um, *, channel):
    """One rendered frame and its exact foreground (the renderer's own empty view)."""
    optics = Optics()
    frame, truth, ch = render_single_frame(outlines_um, shape=(88, 240), channel=channel,
                                           centres_um=centres_um, optics=optics, seed=3)
    empty, _, _ = render_single_frame([], shape=(88, 240), channel=channel, optics=optics,
                                      seed=3)
    # same seed: same dust; the noise differs, which is what a background would remove
    mic_bg = empty.astype(np.float32)
    fg = (1 - frame.astype(np.float32) / np.maximum(mic_bg, 1)).astype(np.float32)[None]
    return fg, truth, ch


def test_cell_on_the_border_is_closed_inside_the_image():
    out = place_cluster([default_shape("parachute")], ())
    fg, truth, ch = _still(out, [(-28.5, 0.0)], channel=ChannelSpec())
    det = detect_cells(fg, 0, [ch], noise=0.03)
    assert len(det) == 1 and truth.edge.iloc[0]
    xy = det.outline.iloc[0]
    assert xy[:, 0].min() >= -0.5 - 1e-9
    assert xy[:, 0].min() < 0.5  # it reaches the border


def test_no_channel_still_detects():
    out = place_cluster([default_shape("round"), default_shape("round")], (3.0,))
    fg, truth, _ = _still(out, None, channel=None)
    det = detect_cells(fg, 0, [], noise=0.03)
    assert len(det) == 2
    assert (det.channel == -1).all() and det.s.isna().all() and (det["shape"] == "other").all()
    pairs, missed, extra = _match(truth, det, fg.shape[-2:])
    assert missed == 0 and _errors(pairs, 0.25)["centroid"] <= 0.1


def test_params_validated():
    with pytest.raises(ValueError, match="edge_level"):
        SegmentParams(edge_level=1.5)
    with pytest.raises(ValueError, match="deblend"):
        SegmentParams(deblend_tol_px=-0.1)
    with pytest.raises(ValueError, match="deblend"):
        SegmentParams(deblend_iterations=0)


@pytest.mark.parametrize("gap_um", [0.3, 0.7, 1.0])
def test_gap_of_nearly_touching_cells(gap_um):
    # the half-contrast edges of two close cells are pushed apart by each other's blur
    # and halo; the facing-edge correction brings the gap back (bullets, 0.25 um/px)
    from rbcvision.geometry import line_crossings

    out = place_cluster([default_shape("bullet"), default_shape("bullet")], (gap_um,))
    fg, truth, ch = _still(out, None, channel=ChannelSpec(wall_um=0.0))

    def gap(a, b):
        sa, oa = ch.to_axis(a[:, 0], a[:, 1])
        sb, ob = ch.to_axis(b[:, 0], b[:, 1])
        if sa.mean() < sb.mean():
            sa, oa, sb, ob = sb, ob, sa, oa
        at = 0.5 * (oa.mean() + ob.mean())
        return line_crossings(sa, oa, at).min() - line_crossings(sb, ob, at).max()

    true = gap(*truth.outline) * 0.25
    found = {}
    for key, seg in {False: SegmentParams(correct_neighbours=False), True: SegmentParams(),
                     "all": SegmentParams(deblend_tol_px=0.0)}.items():
        det = detect_cells(fg, 0, [ch], noise=0.03, segment=seg)
        assert len(det) == 2
        found[key] = gap(*det.outline) * 0.25
    assert abs(found[True] - true) <= 0.1
    assert abs(found[True] - true) < abs(found[False] - true) or abs(found[False] - true) < 0.05
    # stopping the re-tracing once the ends moved < deblend_tol_px (0.02 px) changes
    # the gap by about that much at most (each re-tracing moves them ~10x less)
    assert abs(found[True] - found["all"]) <= 2 * 0.02 * 0.25


def test_options_split_and_subpixel():
    out = place_cluster([default_shape("bullet"), default_shape("bullet")], (0.05,),
                        nest_um=0.8)
    fg, truth, ch = _still(out, None, channel=ChannelSpec(wall_um=0.0))
    assert len(detect_cells(fg, 0, [ch], noise=0.03)) == 2
    whole = detect_cells(fg, 0, [ch], noise=0.03, segment=SegmentParams(split=False))
    assert len(whole) == 1
    assert whole.length.iloc[0] == pytest.approx(truth.length.sum(), rel=0.05)
    # pixel-mask outlines: same cells, coarser edges
    coarse = detect_cells(fg, 0, [ch], noise=0.03, segment=SegmentParams(subpixel=False))
    fine = detect_cells(fg, 0, [ch], noise=0.03)
    assert len(coarse) == 2
    assert np.allclose(coarse.sort_values("x").x, fine.sort_values("x").x, atol=0.5)


def test_compiled_helpers_match_the_library_references():
    """The compiled per-frame helpers give what OpenCV / numpy / geometry give."""
    import cv2

    from rbcvision.geometry import Channel, line_crossings
    from rbcvision.segment import _facing_gap, _interior_contrast, _label_boxes, _region_crop

    rng = np.random.default_rng(7)
    img = cv2.GaussianBlur(rng.random((60, 300)).astype(np.float32), (0, 0), 3.0)
    mask = (img > np.quantile(img, 0.6)).view(np.uint8)
    n_lab, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8,
                                                                ltype=cv2.CV_32S)
    assert n_lab > 3
    boxes = _label_boxes(labels, n_lab)
    np.testing.assert_array_equal(boxes[1:], stats[1:])
    # a region's interior median from its own crop = from the whole frame's distances
    dist = cv2.distanceTransform(np.pad(mask, 1), cv2.DIST_L2, 3)[1:-1, 1:-1]
    for lab in range(1, n_lab):
        x, y, w, h, _ = boxes[lab]
        crop = _region_crop(img, labels, lab, y, x, h, w, 2)
        med = _interior_contrast(crop, 2.0)
        v = np.sort(img[(labels == lab) & (dist >= 2.0)])
        assert (np.isnan(med) if v.size < 5 else med == v[v.size // 2]), lab
    # facing gap of two ellipses along a tilted channel
    ch = Channel(origin=(0.0, 30.0), direction=(np.cos(0.05), np.sin(0.05)),
                 half_width_px=20.0, length_px=300.0, id=0)
    t = np.linspace(0, 2 * np.pi, 80, endpoint=False)
    back = np.c_[100 + 15 * np.cos(t), 33 + 8 * np.sin(t)]
    ahead = np.c_[136 + 15 * np.cos(t), 35 + 8 * np.sin(t)]
    at = 1.0
    sb, ob = ch.to_axis(back[:, 0], back[:, 1])
    sa, oa = ch.to_axis(ahead[:, 0], ahead[:, 1])
    want = line_crossings(sa, oa, at).min() - line_crossings(sb, ob, at).max()
    got = _facing_gap(back, ahead, *ch.origin, *ch.direction, at)
    assert abs(got - want) < 1e-9 and 4.0 < got < 8.0
    assert _facing_gap(back, ahead, *ch.origin, *ch.direction, 50.0) == np.inf



@pytest.mark.parametrize("gap_um", [0.12, 0.15])
def test_cell_touching_a_rouleau_only_at_the_threshold_is_kept(gap_um):
    # A slipper rouleau of four (0.05 um gaps) whose leader at the other wall has its
    # rear 0.12-0.15 um from the rouleau's front: one region at the detection threshold,
    # two outlines at half contrast; the leader's is a quarter of the rouleau's, which
    # once made it a "speck" (dropped: the cluster came out one cell short).
    um = 0.35
    sl = default_shape("slipper").outline()
    outlines = place_cluster([sl * [1, -1], sl, sl, sl, sl], (gap_um, 0.05, 0.05, 0.05),
                             offsets_um=(-1.45, 1.45, 1.45, 1.45, 1.45), nest_um=2.0)
    frame, truth, ch = render_single_frame(outlines, shape=(63, 300), um_per_px=um, seed=1)
    empty, _, _ = render_single_frame([], shape=(63, 300), um_per_px=um, seed=2)
    bg = background_from_samples(np.stack([empty] * 3 + [frame]), np.arange(4))
    det = detect_cells(bg.foreground(frame[None], 0), 0, [ch], noise=bg.noise)
    assert det["blob"].nunique() == 1  # one region: the case this test is about
    pairs, missed, extra = _match(truth.assign(frame=0), det, frame.shape)
    assert missed == 0 and extra == 0
    # the leader itself: where the truth has it (one frame: no optics kernel to deblend)
    t, d = max(pairs, key=lambda p: p[0]["y"])
    assert math.hypot(d["x"] - t["x"], d["y"] - t["y"]) * um <= 0.2


def test_a_measured_noise_of_zero_is_kept():
    # quantised frames whose empty pixels repeat exactly have a robust spread of 0: the
    # threshold is then the contrast floor, not the chunk's own spread (cells included)
    from rbcvision.segment import _smoothed_noise

    work = np.random.default_rng(0).normal(0, 0.02, (2, 40, 60)).astype(np.float32)
    assert _smoothed_noise(work, 0.0, 1.0) == 0.0
    assert _smoothed_noise(work, None, 1.0) == pytest.approx(0.02, rel=0.1)
    assert _smoothed_noise(work, 0.02, 1.0) == pytest.approx(0.02 / (2 * np.sqrt(np.pi)))


def test_crop_to_channels_off_looks_at_the_whole_frame():
    frames, truth, chans = _train(("parachute",), seed=5, n_frames=8)
    frames = frames.copy()
    top = 2                          # rows 2-11: 9 px and more outside the wall
    speck = frames[3, top:top + 10, 400:424].astype(np.float32) * 0.6
    frames[3, top:top + 10, 400:424] = speck.astype(frames.dtype)  # in one frame only
    cropped, chs, _ = _segment(frames, chans)
    whole, _, _ = _segment(frames, chans, segment=SegmentParams(crop_to_channels=False))
    extra = whole[whole.channel < 0]
    assert len(extra) == 1 and extra.frame.iloc[0] == 3 and not (cropped.channel < 0).any()
    assert abs(extra.y.iloc[0] - (top + 4.5)) < 1.5
    inside = whole[whole.channel >= 0].reset_index(drop=True)
    assert len(inside) == len(cropped)                      # the channel's cells alike
    np.testing.assert_allclose(inside[["x", "y", "length"]], cropped[["x", "y", "length"]],
                               atol=1e-3)
