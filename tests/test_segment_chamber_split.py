"""Touching cells split outside every channel (a chamber), under the wave optics.

Truth from the renderer (rbcvision.render.render_frame): round cells of 7.8 um at
0.25 um/px, in touching pairs (centres 0.85-0.95 diameters apart, any orientation)
and alone, scattered over a view with no channel; the background from empty frames of
the same optics.
"""

import math

import numpy as np
import pytest

from rbcvision.background import background_from_samples
from rbcvision.render import optics_preset
from rbcvision.render.optics import render_frame
from rbcvision.segment import detect_cells
from rbcvision.segment.optics import CellOptics, _disc_split, _shallow_split, crescent_cell

UM = 0.25
DIAMETER_PX = 7.8 / UM
SHAPE = (200, 280)


def _circle(cx, cy, r, k=96):
    t = np.linspace(0, 2 * math.pi, k, endpoint=False)
    return np.column_stack([cx + r * np.cos(t), cy + r * np.sin(t)])


def _layout(rng):
    """Centres (x, y) px of two touching pairs and two lone cells, apart from each
    other and from the border."""
    r = DIAMETER_PX / 2
    slots = [(60, 55), (200, 55), (70, 145), (210, 145)]
    centres = []
    for k, (sx, sy) in enumerate(slots):
        sx, sy = sx + rng.uniform(-6, 6), sy + rng.uniform(-6, 6)
        if k < 2:
            a = rng.uniform(0, math.pi)
            d = rng.uniform(0.85, 0.95) * 2 * r
            u = np.array([math.cos(a), math.sin(a)]) * d / 2
            centres += [(sx - u[0], sy - u[1]), (sx + u[0], sy + u[1])]
        else:
            centres.append((sx, sy))
    return np.array(centres)


def _frames(preset: str, seed: int, n: int = 8):
    rng = np.random.default_rng(seed)
    optics = optics_preset(preset, um_per_px=UM)
    empty = [render_frame([], SHAPE, optics=optics, seed=seed * 100 + 50 + f) for f in range(n)]
    frames, truth = [], []
    for f in range(n):
        c = _layout(rng)
        outlines = [_circle(x, y, DIAMETER_PX / 2) for x, y in c]
        frames.append(render_frame(outlines, SHAPE, optics=optics, seed=seed * 100 + f))
        truth.append(c)
    return np.asarray(frames, np.float32), truth, np.asarray(empty, np.float32)


@pytest.mark.parametrize("seed", [3, 4])
@pytest.mark.parametrize("preset,kind", [
    # relief: the energy of touching cells fills their neck (a shallow saddle); an
    # outline of two cells' size is split there when both pieces are cell-sized
    ("relief", "relief"), ("defocus_above", "defocus"), ("in_focus", "dark")])
def test_touching_cells_in_a_chamber_split(preset, kind, seed):
    frames, truth, empty = _frames(preset, seed=seed)
    bg = background_from_samples(empty, np.arange(len(empty)))
    fg = bg.foreground(frames, 0)
    det = detect_cells(fg, 0, [], optics=CellOptics(kind=kind), noise=bg.noise,
                       um_per_px=UM)
    once = 0
    n = 0
    for f, centres in enumerate(truth):
        d = det[det["frame"] == f]
        for x, y in centres:
            dist = np.hypot(d["x"] - x, d["y"] - y)
            once += int((dist < 0.25 * DIAMETER_PX).sum() == 1)
            n += 1
    assert once >= 0.95 * n, f"{preset}: {once} of {n} cells found once"
    assert len(det) <= 1.05 * n, f"{preset}: {len(det)} detections of {n} cells"


def test_crescent_completed_to_its_cell():
    # the dark half-ring of a round cell (outer arc r = 16 px over 200 degrees, 5 px
    # thick): completed, the centre within 1 px and the radius within 1 px
    r, t = 16.0, np.radians(np.linspace(-100, 100, 60))
    outer = np.column_stack([50 + r * np.cos(t), 40 + r * np.sin(t)])
    inner = np.column_stack([50 + (r - 5) * np.cos(t[::-1]), 40 + (r - 5) * np.sin(t[::-1])])
    xy = crescent_cell(np.vstack([outer, inner]))
    centre = xy.mean(axis=0)
    radius = np.hypot(*(xy - centre).T).mean()
    assert np.hypot(*(centre - (50, 40))) < 1.0 and abs(radius - r) < 1.0


def _arc(cx, cy, r, deg0, deg1, k):
    t = np.radians(np.linspace(deg0, deg1, k))
    return np.column_stack([cx + r * np.cos(t), cy + r * np.sin(t)])


def test_chord_cut_disc_completed_to_its_cell():
    # a disc (r = 19 px) cut by a straight chord over 110 degrees of its rim (the
    # faint side of a real ring cell, closed straight by the fill): convex, so not a
    # crescent by its hull, but completed by its long straight side
    xy = _arc(60, 50, 19.0, 125, 375, 120)
    out = crescent_cell(xy)
    centre = out.mean(axis=0)
    radius = np.hypot(*(out - centre).T).mean()
    assert np.hypot(*(centre - (60, 50))) < 0.5 and abs(radius - 19.0) < 0.5


def test_chord_cut_square_not_completed():
    # a straight side with an arc that is no ellipse's (three sides of a square)
    side = np.linspace(0, 30, 31)
    xy = np.vstack([np.column_stack([side, np.zeros(31)]),
                    np.column_stack([np.full(31, 30.0), side]),
                    np.column_stack([side[::-1], np.full(31, 30.0)]),
                    np.column_stack([np.zeros(31), side[::-1]])])
    assert np.array_equal(crescent_cell(xy), xy)


def test_completion_clipped_to_the_image():
    # the crescent of a cell whose centre is 6 px inside the image's left edge
    outer = _arc(6, 40, 16.0, -100, 100, 60)
    inner = _arc(6, 40, 11.0, 100, -100, 60)
    xy = np.vstack([outer, inner])
    free = crescent_cell(xy)
    clipped = crescent_cell(xy, shape=(80, 60))
    assert free[:, 0].min() < -8
    assert clipped[:, 0].min() == -0.5 and clipped[:, 0].max() <= 59.5
    assert np.array_equal(clipped[free[:, 0] > -0.5], free[free[:, 0] > -0.5])


def test_disc_split_of_touching_discs_and_not_of_an_oval():
    # two touching discs (centres 1.7 radii apart) are two circles; one oval of the
    # same area has no neck (convex) and stays whole
    t = np.linspace(0, 2 * math.pi, 400, endpoint=False)
    a, b = _circle(60, 60, 18, 400), _circle(60 + 1.7 * 18, 60, 18, 400)
    union = np.vstack([a[np.hypot(*(a - (60 + 1.7 * 18, 60)).T) > 18],
                       b[np.hypot(*(b - (60, 60)).T) > 18]])
    union = union[np.argsort(np.arctan2(union[:, 1] - 60, union[:, 0] - 75.3))]
    typical = math.pi * 18 ** 2
    pieces = _disc_split(union, typical, 18.0, None)
    assert len(pieces) == 2
    centres = sorted(q.mean(axis=0)[0] for q in pieces)
    assert abs(centres[0] - 60) < 1 and abs(centres[1] - 90.6) < 1
    oval = np.column_stack([75 + 28 * np.cos(t), 60 + 21 * np.sin(t)])
    kept = _disc_split(oval, typical, 18.0, None)
    assert len(kept) == 1 and kept[0] is oval


def test_round_outline_not_completed():
    xy = _circle(30, 30, 12)
    assert crescent_cell(xy) is not None and np.array_equal(crescent_cell(xy), xy)



def _union(c1, r1, c2, r2, k=240):
    """Outline of the union of two overlapping discs (star-shaped about the point
    between their centres)."""
    pts = [p for c, r, (o, ro) in ((c1, r1, (c2, r2)), (c2, r2, (c1, r1)))
           for p in _circle(*c, r, k) if np.hypot(*(p - o)) >= ro]
    pts = np.array(pts)
    mid = 0.5 * (np.asarray(c1) + np.asarray(c2))
    return pts[np.argsort(np.arctan2(pts[:, 1] - mid[1], pts[:, 0] - mid[0]))]


def test_shallow_split_cuts_two_cells_not_a_cell_and_a_piece():
    # the shallow split (outlines of >= 1.5 typical cells): a lone disc is not
    # looked at; two touching discs 0.9 diameters apart become two cell-sized pieces;
    # a disc with a bump attached (its saddle cuts off 0.45 of a cell, under 0.6)
    # stays whole
    r = 15.0
    typical = math.pi * r * r
    assert len(_shallow_split(_circle(50, 50, r), typical, 0.45)) == 1
    pieces = _shallow_split(_union((40, 50), r, (40 + 1.8 * r, 50), r), typical, 0.45)
    assert len(pieces) == 2
    for q, cx in zip(sorted(pieces, key=lambda q: q[:, 0].mean()), (40, 40 + 1.8 * r),
                     strict=True):
        assert abs(q[:, 0].mean() - cx) < 3
    bump = _union((40, 50), 1.1 * r, (40 + 1.6 * r, 50), 0.67 * r)
    assert len(_shallow_split(bump, typical, 0.45)) == 1
