"""Synthetic recordings and their truth (rbcvision.render.scene, truth)."""

import json
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from rbcvision import contracts
from rbcvision.errors import RbcVisionError
from rbcvision.render import (
    ChannelSpec,
    GroupSpec,
    Optics,
    SceneSpec,
    render_recording,
    render_single_frame,
    write_recording,
)
from rbcvision.render.optics import Microscope
from rbcvision.render.scene import random_train, wall_polygons
from rbcvision.render.shapes import default_shape, place_cluster

QUIET = Optics(noise=0.0, photons=0.0, dust=0, gradient=0.0, drift=0.0, halo=0.0,
               blur_px=0.0, bit_depth=32, contrast_sd=0.0)


@pytest.mark.parametrize(("cs", "origin", "direction"), [
    (ChannelSpec(), (-0.5, 43.5), (1.0, 0.0)),
    (ChannelSpec(flow=-1), (199.5, 43.5), (-1.0, 0.0)),
    (ChannelSpec(orientation="vertical", axis_px=50.0), (50.0, -0.5), (0.0, 1.0)),
    (ChannelSpec(orientation="vertical", axis_px=50.0, flow=-1), (50.0, 87.5), (0.0, -1.0)),
])
def test_channel_spec_geometry(cs, origin, direction):
    ch = cs.channel(0, (88, 200), 0.25)
    assert ch.origin == pytest.approx(origin)
    assert ch.direction == pytest.approx(direction)
    assert ch.half_width_px == pytest.approx(11.9 / 2 / 0.25)


def test_tilted_channel_enters_at_the_upstream_border():
    ch = ChannelSpec(tilt_deg=2.0).channel(0, (88, 400), 0.25)
    assert ch.origin[0] == pytest.approx(-0.5)
    assert ch.angle_deg == pytest.approx(2.0)
    end = ch.from_axis(ch.length_px, 0.0)
    assert end[0] == pytest.approx(399.5)
    with pytest.raises(RbcVisionError, match="tilt"):
        ChannelSpec(tilt_deg=45)


def _scene(**kw):
    groups = (GroupSpec(10.0, 300.0, (default_shape("parachute"),), (), (0.5,)),
              GroupSpec(-12.0, 300.0, (default_shape("bullet"),) * 2, (0.1,), None, 0.8))
    base = {"width_px": 240, "height_px": 64, "um_per_px": 0.25, "fps": 100.0,
            "n_frames": 12, "groups": groups, "optics": QUIET}
    return SceneSpec(**{**base, **kw})


def test_truth_moves_with_the_velocity_and_follows_the_contract():
    frames, truth, channels = render_recording(_scene(), seed=0)
    assert frames.shape == (12, 64, 240) and frames.dtype == np.float32
    cells = truth["cells"]
    assert list(cells.columns[:len(contracts.CELLS)]) == list(contracts.CELLS)
    assert contracts.conform(cells, "cells").shape == cells.shape
    one = cells[cells.particle == 0].sort_values("frame")
    # 300 um/s at 100 fps: 3 um per frame along the axis, offset kept
    assert np.diff(one.s_um).tolist() == pytest.approx([3.0] * (len(one) - 1), abs=1e-9)
    assert one.offset_um.to_numpy() == pytest.approx(0.5, abs=1e-9)
    assert one.velocity_um_s.to_numpy() == pytest.approx(300.0)
    assert one.length_um.iloc[0] == pytest.approx(7.0, abs=0.02)
    assert set(cells.particle) == {0, 1, 2}
    assert (cells["shape"] == np.where(cells.particle == 0, "parachute", "bullet")).all()
    # the adhering pair enters across the left border: flagged as edge there
    edge = cells[cells.particle == 2].sort_values("frame").edge.to_numpy()
    assert edge[0] and not edge[-1]
    tracks = truth["tracks"]
    assert tracks.set_index("particle").loc[0, "n_frames"] == len(one)
    assert tracks.velocity_um_s.to_numpy() == pytest.approx(300.0)


def test_rendered_darkness_sits_where_the_truth_says():
    # absorption only, no blur/noise: darkening / contrast is the coverage
    frames, truth, _ = render_recording(_scene(channels=(ChannelSpec(wall_um=0.0),)), seed=0)
    cells = truth["cells"]
    k = 6
    mic = Microscope((64, 240), optics=QUIET, rng=np.random.default_rng(0))
    cov = 1 - frames[k] / mic.illumination
    cov /= QUIET.contrast
    row = cells[(cells.frame == k) & (cells.particle == 0)].iloc[0]
    yy, xx = np.mgrid[0:64, 0:240]
    near = np.hypot(xx - row.x_px, yy - row.y_px) < row.length_px * 0.8
    w = cov * near
    cx, cy = (w * xx).sum() / w.sum(), (w * yy).sum() / w.sum()
    assert (cx, cy) == pytest.approx((row.x_px, row.y_px), abs=0.05)
    assert w.sum() == pytest.approx(row.area_um2 / 0.25**2, rel=0.01)


def test_truth_pairs_and_clusters_from_the_cluster_stage():
    pytest.importorskip("rbcvision.clusters").find_clusters  # noqa: B018
    _, truth, _ = render_recording(_scene(), seed=0)
    pairs, cells = truth["pairs"], truth["cells"]
    assert list(pairs.columns[:len(contracts.PAIRS)]) == list(contracts.PAIRS)
    adh = pairs[(pairs.front_particle == 1) & (pairs.back_particle == 2)]
    assert len(adh) > 0
    assert adh.gap_um.to_numpy() == pytest.approx(0.1, abs=0.01)
    assert adh.adhering.all()
    both = cells[cells.particle.isin([1, 2])]
    both = both[both.groupby("frame").particle.transform("size") == 2]
    assert len(both) and (both.cluster_n == 2).all()
    assert (cells[cells.particle == 0].cluster_n == 1).all()
    assert set(truth["clusters"].kind) <= {"single", "adhering"}


def test_motion_blur_and_reversed_vertical_flow():
    spec = _scene(channels=(ChannelSpec(orientation="vertical", flow=-1),), width_px=64,
                  height_px=240, optics=Optics(exposure_s=0.005))
    frames, truth, channels = render_recording(spec, seed=1)
    assert frames.dtype == np.uint8
    cells = truth["cells"]
    one = cells[cells.particle == 0].sort_values("frame")
    assert np.all(np.diff(one.y_px) < 0)  # flowing up the image
    assert np.all(np.diff(one.s_um) > 0)  # but downstream in channel terms
    assert channels[0].direction == pytest.approx((0.0, -1.0))


def test_single_frame_helper_and_empty_scene():
    outs = place_cluster([default_shape("parachute")] * 2, [0.2])
    frame, det, ch = render_single_frame(outs, shape=(64, 160), optics=QUIET)
    assert frame.shape == (64, 160) and len(det) == 2
    assert det.s.iloc[0] > det.s.iloc[1]  # the front cell first
    frames, truth, _ = render_recording(
        _scene(groups=(), channels=(ChannelSpec(wall_um=0.0),)), seed=0)
    assert len(truth["cells"]) == 0 and list(truth["cells"].columns)[:3] == ["frame", "x_px",
                                                                             "y_px"]
    assert frames.std() < 1e-6


def test_random_train_keeps_groups_apart():
    rng = np.random.default_rng(5)
    groups = random_train(rng, view_length_um=240, duration_s=2.0, velocity_um_s=1390,
                          kinds=("parachute", "slipper", "bullet"))
    assert len(groups) > 20
    fronts = [g.s0_um + max(o[:, 0].max() for o in g.outlines_um()) for g in groups]
    rears = [g.s0_um + min(o[:, 0].min() for o in g.outlines_um()) for g in groups]
    gaps = np.array(rears[:-1]) - np.array(fronts[1:])
    assert gaps.min() >= 25.0 - 1e-9
    assert rears[-1] < -1390 * 2.0


def test_write_recording_tiff_and_avi(tmp_path):
    import tifffile

    frames, _, _ = render_recording(_scene(optics=Optics(bit_depth=12)), seed=0)
    p = write_recording(frames, tmp_path / "clip.tif", um_per_px=0.25, fps=100.0,
                        extra={"note": "x"})
    back = tifffile.imread(p)
    assert back.dtype == np.uint16 and np.array_equal(back, frames)
    side = json.loads((tmp_path / "clip.json").read_text())
    assert side["um_per_px"] == 0.25 and side["fps"] == 100.0 and side["note"] == "x"
    from rbcvision.reading import open_recording

    with open_recording(p) as rec:
        assert rec.n_frames == 12 and rec.bit_depth == 12
        cal = rec.metadata_calibration
        assert cal.um_per_px == pytest.approx(0.25) and cal.fps == pytest.approx(100.0)
    f32, _, _ = render_recording(_scene(), seed=0)  # QUIET: float32
    p = write_recording(f32, tmp_path / "clip32.tif", um_per_px=0.25, fps=100.0)
    with open_recording(p) as rec:
        assert rec.bit_depth == 32 and np.array_equal(rec.read(range(12)), f32)
    f8, _, _ = render_recording(_scene(optics=Optics()), seed=0)
    p = write_recording(f8, tmp_path / "clip8.avi", fps=100.0)
    with open_recording(p) as rec:
        got = rec.read(range(12))
    assert np.array_equal(got, f8)  # FFV1 is lossless
    p = write_recording(frames, tmp_path / "clip12.avi", fps=100.0)
    with open_recording(p) as rec:
        assert np.array_equal(rec.read(range(12)), frames)
    with pytest.raises(RbcVisionError, match="uint8"):
        write_recording(frames.astype(np.float32), tmp_path / "x.avi")
    with pytest.raises(RbcVisionError, match=".tif"):
        write_recording(frames, tmp_path / "x.mp4")


def test_walls_lie_outside_the_channel():
    ch = ChannelSpec().channel(0, (88, 200), 0.25)
    for poly in wall_polygons(ch, ChannelSpec(), 0.25):
        _, off = ch.to_axis(poly[:, 0], poly[:, 1])
        assert np.abs(off).min() == pytest.approx(ch.half_width_px)


def test_scene_is_validated():
    with pytest.raises(RbcVisionError, match="channel"):
        SceneSpec(groups=(GroupSpec(0.0, channel=3),))
    with pytest.raises(RbcVisionError, match="um_per_px"):
        SceneSpec(um_per_px=0)
    assert isinstance(pd.DataFrame(), pd.DataFrame)


def test_vectorised_truth_matches_the_per_outline_geometry():
    from rbcvision.render.truth import measure_outline, measure_outlines

    rng = np.random.default_rng(4)
    ch = ChannelSpec(tilt_deg=3.0, flow=-1).channel(0, (88, 300), 0.25)
    outs = place_cluster([default_shape(k) for k in ("parachute", "slipper", "bullet")],
                         [0.1, 2.0], offsets_um=[0.3, -1.0, 0.5])
    xy = np.stack([np.stack(ch.from_axis(100 + o[:, 0] * 4 + rng.uniform(-2, 2),
                                         o[:, 1] * 4), 1) for o in outs])
    many = measure_outlines(xy, ch)
    for i in range(len(xy)):
        one = measure_outline(xy[i], ch)
        for key, v in one.items():
            assert many[key][i] == pytest.approx(v, abs=1e-9), key


def test_parallel_channels_and_a_wide_chamber():
    P = default_shape("parachute")
    spec = SceneSpec(width_px=200, height_px=120, um_per_px=0.25, fps=100.0, n_frames=6,
                     channels=(ChannelSpec(axis_px=30.0), ChannelSpec(axis_px=90.0, flow=-1)),
                     groups=(GroupSpec(10.0, 200.0, (P,), channel=0),
                             GroupSpec(20.0, 200.0, (P,), channel=1)), optics=QUIET)
    frames, truth, channels = render_recording(spec, seed=0)
    cells = truth["cells"]
    assert [c.id for c in channels] == [0, 1]
    assert set(cells.channel) == {0, 1}
    c1 = cells[cells.channel == 1].sort_values("frame")
    assert np.all(np.diff(c1.x_px) < 0) and np.all(np.diff(c1.s_um) > 0)
    assert c1.y_px.to_numpy() == pytest.approx(90.0, abs=1e-9)
    chamber = SceneSpec(width_px=200, height_px=120, um_per_px=0.25, fps=100.0, n_frames=4,
                        channels=(ChannelSpec(chamber=True, width_um=30.0),),
                        groups=(GroupSpec(10.0, 200.0, (P,)),), optics=QUIET)
    frames, truth, channels = render_recording(chamber, seed=0)
    cells = truth["cells"]
    assert channels == [] and len(cells) == 4
    assert (cells.channel == -1).all() and cells.s_um.isna().all()
    assert cells.length_um.to_numpy() == pytest.approx(7.0, abs=0.02)
    assert frames.std() > 0 and np.ptp(frames[0][:, 150]) == 0  # no wall lines
    assert (cells.cluster_n == -1).all() and len(truth.get("pairs", [])) == 0


def test_render_cells_from_given_outlines_matches_the_group_renderer():
    # the same moving pair, once as a group and once as per-frame outlines
    spec = _scene(optics=Optics(exposure_s=0.004))
    f_groups, t_groups, _ = render_recording(spec, seed=3)
    g = spec.groups[1]
    outs = g.outlines_um(spec.n_points)
    rows = []
    for k in range(spec.n_frames):
        s_front = g.s0_um + g.velocity_um_s * k / spec.fps
        for j, o in enumerate(outs):
            rows.append({"frame": k, "particle": 1 + j, "channel": 0,
                         "outline_um": o + (s_front, 0.0), "shape": "bullet", "group": 1})
    g0 = spec.groups[0]
    o0 = g0.outlines_um(spec.n_points)[0]
    for k in range(spec.n_frames):
        rows.append({"frame": k, "particle": 0, "channel": 0, "shape": "parachute", "group": 0,
                     "outline_um": o0 + (g0.s0_um + g0.velocity_um_s * k / spec.fps, 0.0)})
    cells_in = pd.DataFrame(rows)
    from rbcvision.render import render_cells

    f_cells, t_cells, _ = render_cells(spec, cells_in, seed=3)
    assert np.allclose(f_cells, f_groups, atol=1e-5)
    a = t_groups["cells"].sort_values(["frame", "particle"]).reset_index(drop=True)
    b = t_cells["cells"].sort_values(["frame", "particle"]).reset_index(drop=True)
    cols = ["frame", "particle", "x_px", "y_px", "s_um", "offset_um", "length_um",
            "velocity_um_s", "cluster_n", "edge"]
    # velocity: from the centroid track (central differences of a straight line)
    pd.testing.assert_frame_equal(a[cols], b[cols], rtol=1e-9, atol=1e-9)
    with pytest.raises(RbcVisionError, match="missing"):
        render_cells(spec, cells_in.drop(columns="outline_um"))
    with pytest.raises(RbcVisionError, match="frame"):
        render_cells(spec, cells_in.assign(frame=99))


@pytest.mark.parametrize("name", ["bs_30fps", "dex_30fps", "fast_300fps"])
def test_presets_of_the_accuracy_scenes(name):
    from rbcvision.render.scene import PRESETS, preset_scene

    spec = preset_scene(name, n_frames=20, um_per_px=0.3, width_px=400, height_px=64)
    p = PRESETS[name]
    frames, truth, channels = render_recording(spec, seed=0)
    cells = truth["cells"]
    assert len(cells) > 10
    assert cells.velocity_um_s.to_numpy() == pytest.approx(p["velocity_um_s"])
    assert channels[0].direction[0] == pytest.approx(p["flow"], abs=1e-3)
    assert set(cells["shape"]) <= set(p["kinds"]) | set(p["adhering_kinds"] or ())
    if name == "fast_300fps":
        assert cells.offset_um.abs().median() > 1.0  # slippers sit off-axis
    with pytest.raises(RbcVisionError, match="preset"):
        preset_scene("nope")


def test_each_cell_keeps_its_own_darkness():
    P = default_shape("round")
    groups = tuple(GroupSpec(10.0 + 15 * i, 100.0, (P,)) for i in range(4))
    spec = _scene(groups=groups, optics=replace(QUIET, contrast_sd=0.3),
                  channels=(ChannelSpec(wall_um=0.0),), n_frames=3)
    frames, truth, _ = render_recording(spec, seed=2)
    cells = truth["cells"]
    dark = {}
    for (k, pid), row in cells.set_index(["frame", "particle"]).iterrows():
        d = 1 - frames[k][int(round(row.y_px)), int(round(row.x_px))] / 0.55
        dark.setdefault(pid, []).append(d / QUIET.contrast)
    per_cell = np.array([np.mean(v) for v in dark.values()])
    assert all(np.ptp(v) < 1e-6 for v in dark.values())  # the same in every frame
    assert np.ptp(per_cell) > 0.1 and (per_cell >= 0.5).all() and (per_cell <= 1.5).all()


def test_truth_cluster_parameters_can_be_chosen():
    from rbcvision.clusters import ClusterParams

    _, default, _ = render_recording(_scene(), seed=0)
    _, strict, _ = render_recording(_scene(), seed=0,
                                    cluster_params=ClusterParams(adhering_gap_um=0.05))
    assert default["pairs"].adhering.all() and not strict["pairs"].adhering.any()


def test_stuck_cells_are_drawn_but_not_in_the_truth():
    stuck = (GroupSpec(40.0, 0.0, (default_shape("round"),), (), (2.0,)),)
    spec = _scene(stuck=stuck, channels=(ChannelSpec(wall_um=0.0),))
    frames, truth, _ = render_recording(spec, seed=0)
    plain, truth0, _ = render_recording(_scene(channels=(ChannelSpec(wall_um=0.0),)), seed=0)
    d = plain - frames  # darker where the stuck cell sits, the same in every frame
    x, y = 40.0 / 0.25 - 0.5, 31.5 - 2.0 / 0.25
    assert d[:, int(y), int(x)].min() > 0.5 * QUIET.contrast * 0.55
    assert np.ptp(d[:, int(y), int(x)]) < 1e-6
    pd.testing.assert_frame_equal(truth["cells"], truth0["cells"])


def test_the_example_in_docs_rendering_runs():
    import re
    from pathlib import Path

    doc = Path(__file__).resolve().parents[1] / "docs" / "rendering.md"
    code = re.search(r"```python\n(.*?)```", doc.read_text(), re.S).group(1)
    scope = {}
    exec(code, scope)  # our own documentation
    assert scope["frames"].shape == (100, 88, 960)
    assert set(scope["truth"]["clusters"].kind) >= {"single", "adhering", "hydrodynamic"}


def test_blur_halo_and_motion_keep_the_darkness_centred_on_the_truth():
    # Gaussian PSF and halo (a difference of Gaussians, zero net mass) preserve the
    # first moment, and motion blur is centred on the frame time: the darkening's
    # centroid is the outline's centroid, its mass contrast x area
    optics = replace(QUIET, halo=0.8, blur_px=1.2, exposure_s=0.01)
    spec = _scene(optics=optics, channels=(ChannelSpec(wall_um=0.0, tilt_deg=2.0),))
    frames, truth, _ = render_recording(spec, seed=0)
    mic = Microscope((64, 240), optics=optics, rng=np.random.default_rng(0))
    cells = truth["cells"]
    yy, xx = np.mgrid[0:64, 0:240]
    k = 5
    dark = 1 - frames[k] / mic.illumination
    row = cells[(cells.frame == k) & (cells.particle == 0)].iloc[0]
    near = np.hypot(xx - row.x_px, yy - row.y_px) < 0.5 * row.length_px + 12
    w = dark * near
    assert w.sum() == pytest.approx(optics.contrast * row.area_um2 / 0.25**2, rel=0.01)
    cx, cy = (w * xx).sum() / w.sum(), (w * yy).sum() / w.sum()
    assert (cx, cy) == pytest.approx((row.x_px, row.y_px), abs=0.05)
