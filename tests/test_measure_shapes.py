"""Measurement: outline geometry matches the truth convention; shape labels are right."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rbcvision.geometry import Channel
from rbcvision.measure import (
    MeasureParams,
    classify_shape,
    measure_cell,
    measure_outline,
    shape_descriptors,
)
from rbcvision.render.optics import Microscope, Optics
from rbcvision.render.shapes import KINDS, default_shape
from rbcvision.render.truth import measure_outline as truth_measure
from rbcvision.segment import detect_cells


def _place(xy_um, channel, s, offset, um=0.25):
    """Outline from the shape frame (um, x downstream) into the image along ``channel``."""
    x, y = channel.from_axis(s + xy_um[:, 0] / um, offset + xy_um[:, 1] / um)
    return np.stack([x, y], 1)


def _channels():
    yield Channel(0, (-0.5, 43.5), (1.0, 0.0), 24.0, 960.0)
    yield Channel(0, (959.5, 43.5), (-1.0, 0.0), 24.0, 960.0)  # flow right to left
    a = math.radians(3.5)
    yield Channel(0, (40.0, -0.5), (math.sin(a), math.cos(a)), 24.0, 700.0)  # vertical, tilted


def test_geometry_is_the_truth_convention():
    rng = np.random.default_rng(0)
    for ch in _channels():
        for kind in KINDS:
            xy = _place(default_shape(kind).scaled(rng.uniform(0.8, 1.2)).outline(),
                        ch, rng.uniform(50, 400), rng.normal(0, 3))
            got, want = measure_outline(xy, ch), truth_measure(xy, ch)
            for key, value in want.items():
                assert got[key] == pytest.approx(value, abs=1e-9), key


@pytest.mark.parametrize("kind", KINDS)
def test_true_outlines_get_their_label(kind):
    rng = np.random.default_rng(1)
    for ch in _channels():
        for _ in range(6):
            shape = default_shape(kind).scaled(rng.uniform(0.85, 1.15))
            xy = shape.outline()
            if rng.random() < 0.5:  # mirror across the axis: a slipper leaning the other way
                xy = xy[::-1] * (1, -1)
            placed = _place(xy, ch, rng.uniform(60, 300), rng.normal(0, 2))
            assert measure_cell(placed, ch)["shape"] == kind
            # the label does not need the channel oriented with the flow
            assert measure_cell(placed, ch.reversed())["shape"] == kind


def test_descriptors_order_the_kinds():
    ch = next(_channels())
    d = {k: shape_descriptors(_place(default_shape(k).outline(), ch, 200, 0), ch) for k in KINDS}
    assert d["parachute"]["cup"] > 0.08 > d["bullet"]["cup"]
    assert d["slipper"]["asymmetry"] > 0.15 > d["parachute"]["asymmetry"]
    assert d["bullet"]["elongation"] > 1.8 > d["round"]["elongation"]
    assert classify_shape({"elongation": math.nan, "cup": 0, "asymmetry": 0}) == "other"


def test_labels_off_and_without_channel():
    ch = next(_channels())
    xy = _place(default_shape("parachute").outline(), ch, 200, 0)
    assert measure_cell(xy, ch, params=MeasureParams(classify_shapes=False))["shape"] == "other"
    m = measure_cell(xy, None)
    assert m["shape"] == "other" and math.isnan(m["s"])
    assert m["length"] == pytest.approx(28.0, rel=0.01)  # principal axis = the long one


@pytest.mark.parametrize("um", [0.25, 0.3])
def test_measured_outlines_get_their_label(um):
    # rendered and segmented cells (blurred, noisy, sub-pixel outlines): >= 90 % right
    rng = np.random.default_rng(2)
    ch = Channel(0, (-0.5, 43.5), (1.0, 0.0), 24.0, 960.0)
    optics = Optics(dust=0)
    right, total = {}, {}
    for trial in range(3):
        outs, kinds = [], []
        for i, kind in enumerate(KINDS * 2):
            xy = default_shape(kind).scaled(rng.uniform(0.9, 1.1)).outline()
            if rng.random() < 0.5:
                xy = xy[::-1] * (1, -1)
            off = (1.5 if kind == "slipper" else 0.0) * rng.choice((-1, 1)) + rng.normal(0, 0.3)
            outs.append(_place(xy, ch, 60 + 105 * i, off / um, um))
            kinds.append(kind)
        mic = Microscope((88, 960), optics=optics, rng=np.random.default_rng(trial))
        fg = (1 - mic.frame(outs).astype(np.float32) / (mic.clean([]) * 255)).astype(np.float32)
        det = detect_cells(fg[None], 0, [ch if trial != 1 else ch.reversed()], noise=0.025)
        assert len(det) == len(outs)
        for r in det.itertuples():
            k = kinds[int(np.argmin([abs(r.x - o[:, 0].mean()) for o in outs]))]
            total[k] = total.get(k, 0) + 1
            right[k] = right.get(k, 0) + (r.shape == k)
    for k in KINDS:
        assert right[k] >= 0.9 * total[k], (k, right, total)


def test_the_labels_come_from_one_vocabulary():
    from rbcvision import contracts, shapes
    from rbcvision.stats.statistics import PAIR_CLASSES

    assert contracts.SHAPES == shapes.SHAPES
    assert set(shapes.CLASSIFICATION_ORDER) == set(KINDS) == set(shapes.SHAPES) - {"other"}
    # every label the classifier can give, over descriptors on and around its thresholds
    p = MeasureParams()
    grid = [math.nan, 0.0, p.cup_min, p.asym_min, p.round_max_elongation,
            p.bullet_min_elongation, 0.5, 2.0]
    given = {classify_shape({"elongation": e, "cup": c, "asymmetry": a}, params=p)
             for e in grid for c in grid for a in grid}
    assert given == set(shapes.SHAPES)
    # pair classes are spelt in the vocabulary's letters, one letter per label
    assert len(set(shapes.LETTERS.values())) == len(shapes.LETTERS)
    assert all(c == "Other" or set(c) <= set(shapes.BY_LETTER) for c in PAIR_CLASSES)
    assert all(default_shape(k).kind == k for k in KINDS)
