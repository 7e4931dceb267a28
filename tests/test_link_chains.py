"""Track starts from chains of detections the linker did not continue (a cell far off the pace)."""

import numpy as np
import pytest
from test_link_predict import _Point

from rbcvision.link import LinkParams
from rbcvision.link.chains import (
    chain_steps,
    continued_from_before,
    entering,
    unexplained_ends,
)
from rbcvision.link.predict import _TrackVelocityPredictor

LENGTH = 24.0
KW = {"step_tol_px": 6.0, "offset_tol_px": 4.0, "max_departure_px": 4 * LENGTH,
      "pace_px": 80.0, "margin_px": LENGTH, "max_gap": 1}


def test_a_fast_cell_whose_detections_were_not_continued_forms_a_chain():
    # frames 0-4: a cell at the pace (80 px/frame), continued by its track; a cell at
    # 160 px/frame (+-2 px) whose every detection started a new track; births at the
    # upstream end (entering cells, one per frame: not in view the frame before)
    t = np.arange(5)
    fast = 100.0 + 160.0 * t + np.array([0.0, 2.0, -1.0, 1.0, 0.0])
    paced = 50.0 + 80.0 * t
    enter = 10.0 + 20.0 * t                      # s - pace <= margin: the view explains them
    frame = np.r_[t, t, t]
    s = np.r_[fast, paced, enter]
    offset = np.r_[np.zeros(5), np.full(5, 1.0), np.full(5, -1.0)]
    particle = np.r_[10 + t, np.zeros(5, int), 20 + t]
    continued = continued_from_before(frame, particle)
    assert continued.tolist() == [False] * 5 + [False] + [True] * 4 + [False] * 5
    assert entering(enter, 80.0, LENGTH).all() and not entering(fast[1:], 80.0, LENGTH).any()
    hint = chain_steps(frame, s, offset, continued, **KW)
    np.testing.assert_allclose(hint[:5], (fast[-1] - fast[0]) / 4)
    assert np.isnan(hint[5:]).all()


@pytest.mark.parametrize(("steps", "offsets", "found"), [
    ((160.0, 160.0, 161.0), (0.0, 0.5, 0.0, 1.0), True),
    ((160.0, 175.0, 160.0), (0.0, 0.0, 0.0, 0.0), False),   # the step changes by 15 px
    ((160.0, 160.0, 160.0), (0.0, 6.0, 12.0, 18.0), False),  # drifts across the channel
    ((-60.0, -60.0, -60.0), (0.0, 0.0, 0.0, 0.0), False),    # upstream
    ((190.0, 190.0, 190.0), (0.0, 0.0, 0.0, 0.0), False),    # > 4 lengths off the pace
])
def test_a_chain_steps_downstream_by_a_nearly_constant_step_at_one_offset(steps, offsets,
                                                                         found):
    s = 300.0 + np.r_[0.0, np.cumsum(steps)]
    hint = chain_steps(np.arange(4), s, np.asarray(offsets), np.zeros(4, bool), **KW)
    assert (np.isfinite(hint).all() if found else np.isnan(hint).all()), hint


def test_a_chain_bridges_a_missed_frame_and_two_detections_are_no_chain():
    frame = np.array([0, 1, 3, 4])
    s = 100.0 + 150.0 * frame
    hint = chain_steps(frame, s, np.zeros(4), np.zeros(4, bool), **KW)
    np.testing.assert_allclose(hint, 150.0)
    assert np.isnan(chain_steps(frame[:2], s[:2], np.zeros(2), np.zeros(2, bool), **KW)).all()


def test_unexplained_ends_count_tracks_broken_in_the_middle_of_the_view():
    # view 800 px, pace 80: track 0 crosses it whole; track 1 starts mid-view at frame 3;
    # track 2 enters at frame 2; track 3 ends mid-view at frame 2; -1 rows are tracks
    frame = np.r_[np.arange(10), np.arange(3, 6), np.arange(2, 5), np.arange(0, 3), 4]
    s = np.r_[5 + 80.0 * np.arange(10), 400 + 80.0 * np.arange(3), 10 + 80.0 * np.arange(3),
              100 + 80.0 * np.arange(3), 300.0]
    particle = np.r_[np.zeros(10, int), np.ones(3, int), np.full(3, 2), np.full(3, 3), -1]
    slope = np.where(particle >= 0, 80.0, np.nan)
    n = unexplained_ends(frame, s, particle, slope, pace_px=80.0, view_px=800.0,
                         margin_px=LENGTH, frames=(0, 9))
    # track 1: start and end; track 2: its end (at 170 px, frame 4); track 3: its end;
    # the unlinked row: start and end
    assert n == 2 + 1 + 1 + 2


def test_a_track_seen_once_at_a_hinted_detection_is_predicted_at_its_hint():
    # de-flowed coordinates: two tracks seen once at frame 0, touching (10 px apart),
    # one far off; the first at a hinted detection (+70 px per frame off the flow)
    points = [_Point(0, 0, (100.0, 0.0)), _Point(1, 0, (90.0, 0.5)), _Point(2, 0, (400.0, 0.0))]
    hints = {(0, 100.0, 0.0): 70.0}
    plain = _TrackVelocityPredictor(2, 25.0, 5, True)
    hinted = _TrackVelocityPredictor(2, 25.0, 5, True, hints=hints)
    np.testing.assert_allclose(plain(1, points)[:, 0], [100.0, 90.0, 400.0])
    # its touching neighbour, with no fitted track near, moves with it (one rouleau)
    np.testing.assert_allclose(hinted(1, points)[:, 0], [170.0, 160.0, 400.0])


def test_a_cell_far_faster_than_the_others_keeps_its_track():
    # 20 % spread at 30 fps, seed 6: a pair moving at 161 px per frame in the first
    # frames (the pace: 77) lies beyond any search of its new tracks, so each of its
    # detections started a new track (kept 0.985 without the chains)
    from test_link_velocity import link_scores, spread_detections

    det, channels = spread_detections(0.2, 30.0, 90, seed=6)
    kept, med, p90 = link_scores(det, channels, 30.0)
    assert kept >= 0.995 and med <= 0.01 and p90 <= 0.03, (kept, med, p90)
    without, _, _ = link_scores(det, channels, 30.0, params=LinkParams(chain_starts=False))
    assert without < 0.99, without
