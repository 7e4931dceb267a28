import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rbcvision.geometry import (
    Channel,
    densify,
    edge_distance,
    horizontal_channel,
    line_crossings,
    min_distance,
    on_border,
    outline_area,
    outline_mask,
    polygon_area,
    polygon_centroid,
    shift_clip,
    to_axis_nb,
)

angles = st.floats(-math.pi, math.pi, allow_nan=False)
coords = st.floats(-500, 500, allow_nan=False)


def ellipse(cx, cy, a, b, n=400):
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return np.c_[cx + a * np.cos(t), cy + b * np.sin(t)]


@settings(max_examples=50, deadline=None)
@given(angles, coords, coords, coords, coords)
def test_axis_coordinates_round_trip(theta, ox, oy, x, y):
    ch = Channel(0, (ox, oy), (math.cos(theta), math.sin(theta)), 10.0, 100.0)
    s, off = ch.to_axis(x, y)
    back = ch.from_axis(s, off)
    assert back[0] == pytest.approx(x, abs=1e-7) and back[1] == pytest.approx(y, abs=1e-7)
    rev = ch.reversed()
    s2, off2 = rev.to_axis(x, y)
    assert s2 == pytest.approx(ch.length_px - s, abs=1e-7)
    assert off2 == pytest.approx(-off, abs=1e-7)


def test_offset_is_positive_to_the_left_of_downstream_on_screen():
    right = horizontal_channel(0, y_axis=40, half_width_px=20, width_px=200)
    assert right.to_axis(50, 30)[1] == pytest.approx(10)  # above the axis on screen
    assert right.to_axis(-0.5, 40)[0] == pytest.approx(0)  # s = 0 at the upstream border
    left = horizontal_channel(0, y_axis=40, half_width_px=20, width_px=200, flow=-1)
    assert left.to_axis(50, 30)[1] == pytest.approx(-10)
    assert left.to_axis(199.5, 40)[0] == pytest.approx(0)
    down = Channel(0, (30, -0.5), (0, 1), 10, 100)  # flow down the screen
    # facing down the screen, an observer's left hand points to the screen's right
    assert down.to_axis(35, 10)[1] == pytest.approx(5)


@settings(max_examples=30, deadline=None)
@given(coords, coords, st.floats(1, 50), st.floats(1, 50))
def test_polygon_area_and_centroid_of_ellipse(cx, cy, a, b):
    xy = ellipse(cx, cy, a, b)
    assert polygon_area(xy) == pytest.approx(math.pi * a * b, rel=1e-3)
    assert polygon_area(xy[::-1]) == pytest.approx(-math.pi * a * b, rel=1e-3)
    c = polygon_centroid(xy)
    assert c[0] == pytest.approx(cx, abs=1e-6 * (1 + abs(cx)))
    assert c[1] == pytest.approx(cy, abs=1e-6 * (1 + abs(cy)))


def test_line_crossings_of_an_ellipse():
    xy = ellipse(10, 0, 4, 2, n=2000)
    s, off = xy[:, 0], -xy[:, 1]
    np.testing.assert_allclose(line_crossings(s, off, 0.0), [6, 14], atol=1e-4)
    half = 4 * math.sqrt(1 - 0.25)
    np.testing.assert_allclose(line_crossings(s, off, 1.0), [10 - half, 10 + half], atol=1e-3)
    assert line_crossings(s, off, 3.0).size == 0


@pytest.mark.parametrize("gap", [0.0, 0.3, 2.0])
def test_min_distance_between_ellipses(gap):
    a = ellipse(0, 0, 4, 2, n=3000)
    b = ellipse(8 + gap, 0, 4, 2, n=3000)
    assert min_distance(a, b) == pytest.approx(gap, abs=2e-3)
    overlapping = ellipse(7, 0, 4, 2)
    assert min_distance(a, overlapping) == 0.0


@pytest.mark.parametrize("angle_deg", [0.0, 17.0, 45.0])
def test_min_distance_of_disjoint_rectangles_with_collinear_edges(angle_deg):
    # two boxes side by side along x, sharing the lines y = 0 and y = 2, 0.5 apart
    a = np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 2.0], [0.0, 2.0]])
    b = a + (3.5, 0.0)
    t = math.radians(angle_deg)
    rot = np.array([[math.cos(t), -math.sin(t)], [math.sin(t), math.cos(t)]])
    assert min_distance(a @ rot.T, b @ rot.T) == pytest.approx(0.5, abs=1e-9)
    assert min_distance(a @ rot.T, (a + (1.0, 0.5)) @ rot.T) == 0.0


@settings(max_examples=30, deadline=None)
@given(coords, coords, st.floats(1, 80), st.floats(1, 80))
def test_outline_area_is_the_polygon_area_magnitude(cx, cy, a, b):
    for xy in (ellipse(cx, cy, a, b, n=60), ellipse(cx, cy, a, b, n=60)[::-1]):
        assert outline_area(xy) == pytest.approx(abs(polygon_area(xy)), rel=1e-9, abs=1e-9)


def test_densify_keeps_the_outline_and_shortens_its_edges():
    square = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 4.0], [0.0, 4.0]])
    dense = densify(square, 1.0)
    assert len(dense) == 10 + 4 + 10 + 4
    edges = np.hypot(*(np.roll(dense, -1, axis=0) - dense).T)
    assert edges.max() <= 1.0 + 1e-12
    assert polygon_area(dense) == pytest.approx(polygon_area(square), abs=1e-12)
    assert np.array_equal(dense[[0, 10, 14, 24]], square)   # the corners kept, in order


def test_outline_mask_covers_the_outline_grown_by_a_pixel():
    xy = ellipse(20.0, 15.0, 8.0, 5.0)
    mask = outline_mask(xy, (30, 40))
    assert mask.dtype == np.float32 and set(np.unique(mask)) <= {0.0, 1.0}
    yy, xx = np.mgrid[0:30, 0:40]
    r = ((xx - 20.0) / 8.0) ** 2 + ((yy - 15.0) / 5.0) ** 2
    assert mask[r <= 1.0].all()                      # every pixel inside
    assert not mask[((xx - 20.0) / 10.5) ** 2 + ((yy - 15.0) / 7.5) ** 2 > 1.0].any()


def test_shift_clip_and_on_border():
    xy = np.array([[-3.0, 2.0], [5.0, 2.0], [5.0, 12.0], [-3.0, 12.0]])
    out = shift_clip(xy, 1.0, -1.0, 20, 10)
    assert np.array_equal(out, [[-0.5, 1.0], [6.0, 1.0], [6.0, 9.5], [-0.5, 9.5]])
    assert on_border(out, 20, 10)
    assert not on_border(np.array([[0.0, 0.0], [19.0, 0.0], [19.0, 9.0]]), 20, 10)
    assert on_border(np.array([[0.0, 0.0], [19.01, 0.0], [19.0, 9.0]]), 20, 10)


@settings(max_examples=30, deadline=None)
@given(angles, coords, coords)
def test_to_axis_nb_is_channel_to_axis(theta, ox, oy):
    ch = Channel(0, (ox, oy), (math.cos(theta), math.sin(theta)), 10.0, 100.0)
    xy = ellipse(ox + 5.0, oy - 3.0, 9.0, 4.0, n=50)
    s, off = to_axis_nb(xy, *ch.origin, *ch.direction)
    s_ref, off_ref = ch.to_axis(xy[:, 0], xy[:, 1])
    np.testing.assert_allclose(s, s_ref, rtol=0, atol=1e-9)
    np.testing.assert_allclose(off, off_ref, rtol=0, atol=1e-9)


def test_edge_distance_is_exact_and_the_same_on_every_call():
    # the distance to the nearest zero pixel of blobs of any shape, against
    # scipy's exact transform, and one answer over repeated calls (OpenCV's own
    # changed in its last digits from call to call on the same input)
    from scipy import ndimage as ndi

    rng = np.random.default_rng(5)
    mask = (ndi.gaussian_filter(rng.random((140, 90)), 4) > 0.5).astype(np.uint8)
    mask[0], mask[-1], mask[:, 0], mask[:, -1] = 0, 0, 0, 0
    d = edge_distance(mask)
    assert np.array_equal(d, ndi.distance_transform_edt(mask).astype(np.float32))
    for _ in range(50):
        rng.random(rng.integers(10, 5000))   # other allocations between the calls
        assert np.array_equal(edge_distance(mask), d)
