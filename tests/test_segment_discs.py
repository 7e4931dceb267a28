"""Touching round cells read off their joint outline as circles (segment/discs.py).

Truth: outlines of unions of discs and of crescents traced by OpenCV from masks drawn
with known centres and radii (px), so the outline is the pixel-centre contour (its
circles' radii are ~0.5 px short of the drawn ones).
"""

import math
from dataclasses import replace

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rbcvision.segment.discs import (
    DiscParams,
    arc_cover,
    centre_fit,
    circle_outline,
    inward_normals,
    outline_circles,
    resample,
)


def _traced(mask: np.ndarray) -> np.ndarray:
    contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL,
                                   cv2.CHAIN_APPROX_NONE)
    return max(contours, key=cv2.contourArea).reshape(-1, 2).astype(np.float64)


def _discs(circles, shape=(160, 220)) -> np.ndarray:
    mask = np.zeros(shape, np.uint8)
    for cx, cy, r in circles:
        cv2.circle(mask, (int(round(cx * 16)), int(round(cy * 16))), int(round(r * 16)), 1,
                   -1, lineType=cv2.LINE_8, shift=4)
    return mask


def _matched(found, truth, tol_centre, tol_radius):
    """Whether each true circle has one found circle within the tolerances."""
    if len(found) != len(truth):
        return False
    used = set()
    for cx, cy, r in truth:
        best = min((i for i in range(len(found)) if i not in used),
                   key=lambda i: math.hypot(found[i][0] - cx, found[i][1] - cy))
        fx, fy, fr = found[best]
        if math.hypot(fx - cx, fy - cy) > tol_centre or abs(fr - r) > tol_radius:
            return False
        used.add(best)
    return True


def test_resampled_outline_is_even_and_normals_point_inward():
    xy = circle_outline(50, 40, 15)[::-1]   # either orientation
    pts = resample(xy, 1.0)
    step = np.hypot(*np.diff(np.vstack([pts, pts[:1]]), axis=0).T)
    assert np.allclose(step, step.mean(), rtol=0.02) and abs(step.mean() - 1.0) < 0.05
    n = inward_normals(pts)
    towards = np.array([50, 40]) - pts
    cos = (n * towards).sum(axis=1) / np.hypot(*towards.T)
    assert cos.min() > 0.99


def test_lone_disc_is_one_circle():
    found = outline_circles(_traced(_discs([(80, 70, 18)])), 18.0)
    assert _matched(found, [(80, 70, 18)], 0.3, 0.7)


@pytest.mark.parametrize("apart", [1.5, 1.8, 2.0])
def test_touching_pair_is_two_circles(apart):
    truth = [(70, 80, 18), (70 + apart * 18 * math.cos(0.4), 80 + apart * 18 * math.sin(0.4),
                           17)]
    found = outline_circles(_traced(_discs(truth)), 17.5)
    assert _matched(found, truth, 1.0, 1.0)


def test_chain_of_three_is_three_circles():
    truth = [(50, 80, 17), (82, 72, 17), (112, 86, 18)]
    found = outline_circles(_traced(_discs(truth)), 17.0)
    assert _matched(found, truth, 1.0, 1.0)


def test_long_cluster_is_all_its_cells():
    # a zigzag of 12 touching cells (a chamber's cluster along a wall): more circles
    # than a small cap would allow, each found
    truth = [(30 + 27 * i, 60 + (12 if i % 2 else 0), 16 + (i % 3) * 0.5) for i in range(12)]
    found = outline_circles(_traced(_discs(truth, (140, 400))), 16.5)
    assert _matched(found, truth, 1.2, 1.2)


def test_joined_crescents_are_their_cells():
    # two overlapping cells seen as the dark crescents of their rims (relief: the
    # other sides faint), joined where one's crescent ends on the other's: an
    # S-shaped outline whose outer arcs are the cells' (the real four-slits frames)
    truth = [(80, 60, 18), (100, 82, 18)]
    mask = np.zeros((160, 220), np.uint8)
    cv2.ellipse(mask, (80, 60), (15, 15), 0, 90, 360, 1, thickness=6)
    cv2.ellipse(mask, (100, 82), (15, 15), 0, -150, 90, 1, thickness=6)
    assert cv2.connectedComponents(mask)[0] == 2   # one region and the background
    found = outline_circles(_traced(mask), 18.0)
    assert _matched(found, truth, 1.0, 1.0)


def test_arc_inside_a_found_circle_is_not_a_second_cell():
    # one cell's crescent with a bulge: its inner arcs must not become a second cell
    mask = np.zeros((160, 220), np.uint8)
    cv2.ellipse(mask, (90, 80), (15, 15), 0, -100, 100, 1, thickness=7)
    cv2.circle(mask, (98, 80), 6, 1, -1)
    assert len(outline_circles(_traced(mask), 18.0)) == 1


def test_no_circle_on_a_short_outline_or_without_radius():
    assert outline_circles(np.zeros((4, 2)), 10.0) == []
    assert outline_circles(circle_outline(30, 30, 10), 0.0) == []


def test_cover_threshold_decides():
    # a sixth of a circle closed through its centre: 17 % of its circumference (the
    # circle lies outside the outline's hull, which is not what is tested here)
    t = np.radians(np.linspace(0, 60, 40))
    arc = np.column_stack([60 + 20 * np.cos(t), 60 + 20 * np.sin(t)])
    xy = np.vstack([arc, [[60, 60]]])
    anywhere = DiscParams(max_outside=1.0)
    assert outline_circles(xy, 20.0, anywhere) == []
    found = outline_circles(xy, 20.0, replace(anywhere, min_cover=0.12))
    assert _matched(found, [(60, 60, 20)], 0.5, 0.5)


def test_circle_bulging_out_of_the_outline_is_not_kept():
    # the same sixth of a circle closed through its centre: the circle lies 5/6
    # outside the outline's hull
    t = np.radians(np.linspace(0, 60, 40))
    xy = np.vstack([np.column_stack([60 + 20 * np.cos(t), 60 + 20 * np.sin(t)]), [[60, 60]]])
    assert outline_circles(xy, 20.0, DiscParams(min_cover=0.12)) == []
    assert len(outline_circles(xy, 20.0, DiscParams(min_cover=0.12, max_outside=1.0))) == 1


def test_hull_share_ignores_the_image_beyond_its_border():
    # two touching discs cut by the image's left border at x = 0
    truth = [(6, 60, 18), (42, 60, 18)]
    xy = _traced(_discs(truth))
    assert len(outline_circles(xy, 18.0, DiscParams(max_outside=0.1))) < 2
    found = outline_circles(xy, 18.0, DiscParams(max_outside=0.1), image_shape=(160, 220))
    assert _matched(found, truth, 1.5, 1.5)


@settings(max_examples=30, deadline=None, derandomize=True)
@given(r=st.floats(8, 25), span=st.floats(60, 180), start=st.floats(0, 360),
       seed=st.integers(0, 10_000))
def test_centre_fit_of_a_short_noisy_arc(r, span, start, seed):
    rng = np.random.default_rng(seed)
    t = np.radians(start + np.linspace(0, span, 60))
    xy = np.column_stack([30 + r * np.cos(t), -12 + r * np.sin(t)])
    xy += rng.normal(0, 0.2, xy.shape)
    mid = np.radians(start + span / 2)
    cx, cy = centre_fit(xy, r, (30 + 0.3 * r * np.cos(mid), -12 + 0.3 * r * np.sin(mid)))
    assert math.hypot(cx - 30, cy + 12) < 0.6


def test_arc_cover_counts_the_arc_not_the_points():
    t = np.radians(np.linspace(0, 90, 200, endpoint=False))
    arc = np.column_stack([10 + 15 * np.cos(t), 20 + 15 * np.sin(t)])
    assert arc_cover(arc, (10, 20, 15)) == pytest.approx(0.25, abs=0.02)
    assert arc_cover(np.vstack([arc, arc]), (10, 20, 15)) == arc_cover(arc, (10, 20, 15))
    # 30 points along a 6-px stretch tangent to the circle cover only 6 px of it
    line = np.column_stack([np.linspace(22, 28, 30), np.full(30, 5.0)])
    assert arc_cover(line, (25, 20, 15)) < 8 / (2 * math.pi * 15)


@pytest.mark.parametrize("small", [11.5, 12.0, 12.5])
def test_chain_cell_below_the_radii_searched_is_found(small):
    # the third cell of a chain is 0.72-0.78 of the typical radius, below the
    # searched 0.8: its rim's free fit is out of range, the refit at 0.8 keeps it
    truth = [(60, 60, 16), (91, 62, 16), (119, 64, small)]
    found = outline_circles(_traced(_discs(truth)), 16.0)
    assert len(found) == 3
    assert _matched(found, truth, 1.5, 3.5)


@settings(max_examples=25, deadline=None, derandomize=True)
@given(r=st.floats(12, 22), apart=st.floats(1.5, 2.0), angle=st.floats(0, math.pi),
       ratio=st.floats(0.85, 1.15))
def test_any_touching_pair_is_found(r, apart, angle, ratio):
    r2 = r * ratio
    d = apart * 0.5 * (r + r2)
    truth = [(90, 80, r), (90 + d * math.cos(angle), 80 + d * math.sin(angle), r2)]
    found = outline_circles(_traced(_discs(truth, (200, 240))), 0.5 * (r + r2))
    assert _matched(found, truth, 1.2, 1.2)
