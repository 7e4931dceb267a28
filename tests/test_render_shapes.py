"""Parametric RBC outlines and clusters (rbcvision.render.shapes)."""

import numpy as np
import pytest

from rbcvision.errors import RbcVisionError
from rbcvision.geometry import min_distance, polygon_area, polygon_centroid
from rbcvision.render.shapes import (
    KINDS,
    CellShape,
    area_um2,
    default_shape,
    place_cluster,
    profiles,
)


@pytest.mark.parametrize("kind", KINDS)
def test_outline_is_centred_ccw_and_sized(kind):
    sh = default_shape(kind)
    xy = sh.outline(120)
    assert xy.shape == (120, 2)
    assert polygon_area(xy) > 0  # counter-clockwise in x-y axes
    cx, cy = polygon_centroid(xy)
    assert abs(cx) < 1e-9 and abs(cy) < 1e-9
    # even resampling may cut the extreme vertices by a little
    assert np.ptp(xy[:, 0]) == pytest.approx(sh.length_um, abs=0.02)
    assert np.ptp(xy[:, 1]) == pytest.approx(sh.width_um, abs=0.02)
    # RBC-like: area near a 2D vesicle of R0 = 3 um, length 6-9 um
    assert 0.85 * np.pi * 9 < area_um2(xy) < 1.12 * np.pi * 9
    assert 6.0 <= sh.length_um <= 9.0


def _rear_at(xy, y):
    (_, _), (yr, xr) = profiles(xy)
    return np.interp(y, yr, xr)


def test_parachute_has_concave_rear_and_convex_front():
    xy = default_shape("parachute").outline()
    (yf, xf), _ = profiles(xy)
    b = np.ptp(xy[:, 1]) / 2
    # the middle of the rear sits ahead of its rim: a cup deeper than 0.5 um
    rim = xy[:, 0].min()
    assert _rear_at(xy, 0.0) - rim > 0.5
    # the front's most forward point is on the axis
    assert abs(yf[np.argmax(xf)]) < 0.1 * b


def test_bullet_has_flat_rear_and_round_is_a_disc():
    xy = default_shape("bullet").outline()
    b = np.ptp(xy[:, 1]) / 2
    y = np.linspace(-0.6 * b, 0.6 * b, 21)
    assert np.ptp(_rear_at(xy, y)) < 0.3
    disc = default_shape("round").outline(200)
    r = np.hypot(disc[:, 0], disc[:, 1])
    assert np.ptp(r) < 0.01 and r.mean() == pytest.approx(3.0, abs=0.01)


def test_slipper_is_asymmetric():
    xy = default_shape("slipper").outline()
    mirrored = xy * (1, -1)
    # the +y side trails further back than the -y side
    top = xy[xy[:, 1] > 0, 0].min()
    bottom = xy[xy[:, 1] < 0, 0].min()
    assert top < bottom - 0.5
    assert min_distance(xy, mirrored[::-1]) == 0.0  # they differ, so outlines cross


def test_shape_parameters_are_validated():
    with pytest.raises(RbcVisionError, match="kind"):
        CellShape(kind="banana")
    with pytest.raises(RbcVisionError, match="length_um"):
        CellShape(length_um=-1)
    with pytest.raises(RbcVisionError, match="cup"):
        CellShape(cup=5.0)
    with pytest.raises(RbcVisionError, match="n_points"):
        CellShape().outline(4)


def _clearance(ahead, behind):
    (_, _), (yr, xr) = profiles(ahead)
    (yf, xf), _ = profiles(behind)
    y = np.linspace(max(yr[0], yf[0]), min(yr[-1], yf[-1]), 400)
    return np.interp(y, yr, xr) - np.interp(y, yf, xf)


@pytest.mark.parametrize("gap", [0.025, 0.3, 2.5])
def test_rigid_cluster_keeps_the_given_axial_gap(gap):
    shapes = [default_shape("parachute"), default_shape("slipper"), default_shape("bullet")]
    outs = place_cluster(shapes, [gap, gap], offsets_um=[0.0, 0.8, -0.5])
    assert polygon_centroid(outs[0]) == pytest.approx((0.0, 0.0), abs=1e-9)
    for a, b, off in zip(outs[:-1], outs[1:], [0.8, -0.5], strict=True):
        assert _clearance(a, b).min() == pytest.approx(gap, abs=2e-3)
        assert polygon_centroid(b)[1] == pytest.approx(off, abs=1e-9)
        assert polygon_centroid(b)[0] < polygon_centroid(a)[0]
        assert min_distance(a, b) > 0  # never overlapping


def test_nesting_fills_the_cup_without_overlap():
    shapes = [default_shape("parachute")] * 3
    rigid = place_cluster(shapes, [0.05, 0.05])
    nested = place_cluster(shapes, [0.05, 0.05], nest_um=1.0)
    for a, b in zip(nested[:-1], nested[1:], strict=True):
        c = _clearance(a, b)
        assert c.min() > 0.05 - 2e-3
        # a wide contact zone at the gap (the nose follows the cup)
        assert np.mean(c < 0.1) > 0.3
        assert min_distance(a, b) > 0
    # nesting only moves the nose forward: area grows a little, never shrinks
    for r, n in zip(rigid[1:], nested[1:], strict=True):
        assert 1.0 <= area_um2(n) / area_um2(r) < 1.1


def test_cluster_arguments_are_validated():
    with pytest.raises(RbcVisionError, match="gaps"):
        place_cluster([CellShape()] * 2, [])
    with pytest.raises(RbcVisionError, match=">= 0"):
        place_cluster([CellShape()] * 2, [-0.1])
    with pytest.raises(RbcVisionError, match="offsets_um"):
        place_cluster([CellShape()] * 2, [1.0], offsets_um=[0.0])
    assert len(place_cluster([CellShape()], [])) == 1


def _self_intersects(xy):
    a, b = xy, np.roll(xy, -1, axis=0)
    k = len(xy)

    def orient(p, q, r):
        return np.sign((q[..., 0] - p[..., 0]) * (r[..., 1] - p[..., 1])
                       - (q[..., 1] - p[..., 1]) * (r[..., 0] - p[..., 0]))

    o1 = orient(a[:, None], b[:, None], a[None])
    o2 = orient(a[:, None], b[:, None], b[None])
    o3 = orient(a[None], b[None], a[:, None])
    o4 = orient(a[None], b[None], b[:, None])
    cross = (o1 * o2 < 0) & (o3 * o4 < 0)
    i, j = np.nonzero(cross)
    far = np.abs(i - j) % (k - 1) > 1  # neighbours share a vertex
    return bool(far.any())


def test_random_parameters_within_range_give_simple_outlines():
    rng = np.random.default_rng(8)
    for _ in range(40):
        ff = rng.uniform(0.2, 0.8)
        sh = CellShape(kind=str(rng.choice(KINDS)), length_um=rng.uniform(5, 10),
                       width_um=rng.uniform(3, 7), front_flatness=rng.uniform(1, 6),
                       rear_flatness=rng.uniform(1, 8),
                       cup=rng.uniform(0, 0.95 * (1 + ff / (1 - ff))),
                       asymmetry=rng.uniform(-0.9, 0.9), tilt_deg=rng.uniform(-30, 30),
                       front_fraction=ff)
        xy = sh.outline(96)
        assert polygon_area(xy) > 0 and not _self_intersects(xy), sh
