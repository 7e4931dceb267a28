"""The four-slits annotation (tests/data/fourslits_annotation.csv) and its scorer.

The annotation is made from the real frames by benchmarks/annotate_fourslits.py and the
reviewed corrections (tests/data/fourslits_corrections.toml): these tests check that it is
consistent, that the frames and corrections reproduce it exactly, and that the scorer
(benchmarks/fourslits_score.py) scores it. Skipped where ../shared is absent (the
reproduction needs the frames; the consistency checks only need the CSV but stay with it).
"""

from __future__ import annotations

import sys

import numpy as np
import pandas as pd
import pytest
from conftest import REPO

sys.path.insert(0, str(REPO / "benchmarks"))
import annotate_fourslits as annot
import fourslits_score as scorer

pytestmark = pytest.mark.real


@pytest.fixture(scope="module")
def annotation(fourslits):
    return pd.read_csv(annot.ANNOTATION)


@pytest.fixture(scope="module")
def as_detections(annotation):
    """The annotation as a perfect result: box centres, inscribed-ellipse areas, tracks."""
    a = annotation
    return pd.DataFrame({
        "frame": a.frame, "x_px": (a.x0 + a.x1) / 2, "y_px": (a.y0 + a.y1) / 2,
        "particle": a.track,
        "area_px2": np.pi / 4 * (a.x1 - a.x0 + 1) * (a.y1 - a.y0 + 1)})


def test_every_frame_is_annotated_with_valid_boxes(annotation):
    a = annotation
    assert list(a.columns) == annot.COLUMNS
    assert sorted(a.frame.unique()) == list(range(86))
    assert (a.x0 >= 0).all() and (a.y0 >= 0).all()
    assert (a.x1 <= 511).all() and (a.y1 <= 511).all()
    assert (a.x1 > a.x0).all() and (a.y1 > a.y0).all()
    # cells are ~40 px across: no box is a speck or a crowd
    whole = a[~a.cut & ~a.in_slit]
    assert whole.eval("x1 - x0 + 1").between(15, 60).all()
    assert whole.eval("y1 - y0 + 1").between(15, 60).all()
    # cut means touching the border
    touching = (a.x0 == 0) | (a.y0 == 0) | (a.x1 == 511) | (a.y1 == 511)
    assert (a.cut == touching).all()


def test_track_ids_are_persistent(annotation):
    a = annotation
    assert not a.duplicated(["frame", "track"]).any()
    c = a.assign(cx=(a.x0 + a.x1) / 2, cy=(a.y0 + a.y1) / 2).sort_values(["track", "frame"])
    step = c.groupby("track")[["cx", "cy", "frame"]].diff().dropna()
    # a cell moves at most ~38 px between frames (per gap frame in a track's gap)
    assert (np.hypot(step.cx, step.cy) <= 45 * step.frame).all()
    assert (step.frame <= 3).all()


def test_stuck_cells_do_not_move(annotation):
    stuck = annotation[annotation.stuck]
    assert stuck.track.nunique() >= 1
    for _, g in stuck.groupby("track"):
        assert g[["x0", "y0", "x1", "y1"]].nunique().max() == 1
        assert len(g) >= 20


def test_corrections_reproduce_the_annotation(fourslits, annotation):
    frames = annot.load_frames(fourslits)
    rebuilt = annot.build(frames, annot.load_corrections())
    pd.testing.assert_frame_equal(rebuilt, annotation, check_dtype=False)


def test_every_correction_has_a_known_kind_and_a_reason(fourslits):
    for c in annot.load_corrections():
        assert c["kind"] in annot.CORRECTION_KINDS and c["reason"].strip()


def test_scorer_gives_the_annotation_a_perfect_score(annotation, as_detections):
    m = scorer.score(annotation, as_detections)
    assert m["moving_recall"] == 1.0 and m["false_per_frame"] == 0.0
    assert m["same_id_links"] == 1.0 and m["whole_cell_share"] == 1.0
    assert all(scorer.passes(m).values())


def test_scorer_counts_a_corrupted_copy(annotation, as_detections):
    rng = np.random.default_rng(20)
    det = as_detections.copy()
    moving = np.flatnonzero(~annotation.stuck.to_numpy())
    drop = rng.choice(moving, size=len(moving) // 10, replace=False)
    # half cells: a quarter of the rest keep a third of their area
    rest = np.setdiff1d(np.arange(len(det)), drop)
    halved = rng.choice(rest, size=len(rest) // 4, replace=False)
    det.loc[halved, "area_px2"] /= 3
    # a new particle id from frame 40 on for every track alive across frames 39-40
    both = (set(annotation[annotation.frame == 39].track)
            & set(annotation[annotation.frame == 40].track))
    relabel = (det.frame >= 40) & det.particle.isin(both)
    det.loc[relabel, "particle"] += 10_000
    # 2 false detections per frame, in the empty band above the channel's top wall
    extra = pd.DataFrame({"frame": np.repeat(np.arange(86), 2),
                          "x_px": np.tile([100.0, 300.0], 86),
                          "y_px": 20.0, "particle": -1, "area_px2": 900.0})
    det = pd.concat([det.drop(index=drop), extra], ignore_index=True)

    m = scorer.score(annotation, det)
    assert m["moving_recall"] == pytest.approx(1 - len(drop) / len(moving), abs=1e-9)
    assert m["false_per_frame"] == pytest.approx(2.0, abs=1e-9)
    kept_uncut = ~annotation.cut.drop(index=drop)
    n_half_uncut = int((~annotation.cut.loc[halved]).sum())
    assert m["whole_cell_share"] == pytest.approx(1 - n_half_uncut / kept_uncut.sum(), abs=1e-9)
    # broken links: pairs 39->40 of those tracks with both ends kept
    a = annotation.drop(index=drop)
    t39 = set(a[(a.frame == 39)].track) & set(a[(a.frame == 40)].track) & both
    assert m["links"] > 0
    assert m["same_id_links"] == pytest.approx(1 - len(t39) / m["links"], abs=1e-9)
    assert not scorer.passes(m)["moving_recall"] and not scorer.passes(m)["false_per_frame"]
