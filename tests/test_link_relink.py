"""A channel linked again where its new tracks were predicted at a pace the tracks missed."""

import numpy as np

from rbcvision.link.relink import relink_end, splice, track_pace


def test_pace_is_the_median_slope_of_established_tracks_near_each_frame():
    frame = np.array([0, 1, 2, 3, 0, 1, 2, 3, 0, 1, 2, 3, 2, 3])
    particle = np.array([0, 0, 0, 0, 1, 1, 1, 1, 3, 3, 3, 3, 2, 2])
    slope = np.array([10.0] * 4 + [20.0] * 4 + [30.0] * 4 + [99.0] * 2)  # 2: two detections
    pace = track_pace(frame, particle, slope, np.array([0, 3, 9]), reach=1)
    np.testing.assert_allclose(pace[:2], 20.0)
    assert np.isnan(pace[2])                                # no detection within reach
    # fewer than three established tracks measure no pace
    two = particle != 3
    assert np.isnan(track_pace(frame[two], particle[two], slope[two], np.array([1]), 1)).all()


def test_relink_ends_a_margin_past_the_last_missed_prior():
    def pace(t):
        return np.where(t < 5, 30.0, 0.0)

    # the flow (0) before tracks are established at a pace of 30, then a lagging
    # running median: last miss at frame 6
    priors = [(t, 0.0 if t < 4 else (20.0 if t < 7 else 1.0)) for t in range(1, 12)]
    assert relink_end(priors, pace, 5.0, 3) == 9
    # the prior was right throughout (or no pace was measured): nothing to link again
    assert relink_end([(t, 0.0) for t in range(1, 12)], lambda t: 0 * t, 5.0, 3) is None
    assert relink_end([(t, 9.0) for t in range(1, 5)], lambda t: t * np.nan, 5.0, 3) is None


def test_splice_joins_the_second_pass_to_the_first_at_the_seam():
    # rows: frame, first-pass id, second-pass id (end = 2, memory 1)
    rows = np.array([
        (0, 5, 0), (1, 6, 0), (2, 7, 0), (3, 7, -1),      # second pass mends 5-6-7
        (0, 8, 1), (1, 8, 1),                              # a track that ends early
        (1, 9, 2), (3, 9, -1),                             # missed at the seam (memory)
        (4, 7, -1),
    ])
    frame, first, second = rows.T
    out = splice(first, second, frame, 2, 1)
    assert out[0] == out[1] == out[2] == out[3] == out[8] == 7
    assert out[4] == out[5] and out[4] not in (7, 9)
    assert out[6] == out[7] == 9
    assert len({out[0], out[4], out[6]}) == 3
